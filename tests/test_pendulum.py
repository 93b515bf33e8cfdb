"""Pendulum-v1, a task beyond the paper: its record against the real env on real transitions,
its library's one-step fit, and the public ``_target_`` path it is trained through."""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import check_env_specs

from torchrl_oscar import ConfidenceBall, ModelSampler, OscarModelEnv, get_task
from torchrl_oscar.envs import TensorStartStates, make_env, make_gym_env
from torchrl_oscar.modules import SINDyDynamics
from torchrl_oscar.tasks.pendulum import MAX_SPEED, PENDULUM, pendulum_task
from torchrl_oscar.training import compose, validate
from torchrl_oscar.training.factories import make_components, make_task


def _rollout(seed: int, n: int, high: float) -> TensorDictBase:
    """``n`` real steps with uniform torques in ``[-high, high]`` (beyond ±2 too: the env and
    the reward clip them), across 200-step episodes."""
    env = make_gym_env("Pendulum-v1", seed=seed, max_steps=200)
    g = torch.Generator().manual_seed(seed)

    def policy(td: TensorDictBase) -> TensorDictBase:
        td["action"] = torch.rand(1, generator=g) * 2 * high - high
        return td

    return env.rollout(n, policy=policy, break_when_any_done=False)


@pytest.fixture(scope="module")
def transitions() -> TensorDictBase:
    return _rollout(seed=0, n=1200, high=3.0)


def test_reward_and_termination_equal_the_real_env(transitions: TensorDictBase) -> None:
    td = transitions
    obs, action, next_obs = td["observation"], td["action"], td["next", "observation"]
    reward = PENDULUM.reward(obs, action, next_obs)
    assert reward.shape == (1200, 1) and reward.dtype == torch.float32
    torch.testing.assert_close(reward, td["next", "reward"], rtol=0, atol=1e-4)
    assert (action.abs() > 2).any()  # the clipped torque is what the cost charges
    terminated = PENDULUM.terminated(next_obs)
    assert not terminated.any() and torch.equal(terminated, td["next", "terminated"])
    assert td["next", "truncated"].sum() == 6  # 200-step episodes only


def test_real_states_lie_inside_the_limits_and_the_clamp_is_the_real_one(transitions) -> None:
    td = transitions
    obs, action, next_obs = (
        x.double() for x in (td["observation"], td["action"], td["next", "observation"])
    )
    assert not PENDULUM.out_of_limits(td["next", "observation"]).any()
    assert (next_obs[:, 2].abs() == MAX_SPEED).any()  # clipped exactly onto the closed bound
    # gymnasium's velocity update before its clip, from the observed (cos, sin, θ̇) and torque
    raw = obs[:, 2:3] + 0.75 * obs[:, 1:2] + 0.15 * action.clamp(-2, 2)
    assert (raw.abs() > MAX_SPEED).any()
    clamped = PENDULUM.clamp(torch.cat([next_obs[:, :2], raw], -1))
    torch.testing.assert_close(clamped[:, 2], next_obs[:, 2], rtol=0, atol=1e-4)


def test_the_library_captures_the_dynamics_far_below_next_equals_current() -> None:
    """E-SINDy (pysindy) on 1000 real transitions; held-out transitions of other episodes."""
    train, held = _rollout(seed=0, n=1000, high=2.0), _rollout(seed=1, n=600, high=2.0)
    s, a, s_next = (
        train[k].double().numpy() for k in ("observation", "action", ("next", "observation"))
    )
    library = PENDULUM.library.double()
    assert library.n_features == 35
    sindy = SINDyDynamics(library, 3, n_models=5, fitter="pysindy", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sindy.fit(s, a, s_next)
    obs, act, nxt = (held[k].double() for k in ("observation", "action", ("next", "observation")))
    predicted = PENDULUM.clamp(PENDULUM.renormalize(sindy.predict(obs, act)))
    error = (predicted - nxt).pow(2).mean(0).sqrt()
    stay = (obs - nxt).pow(2).mean(0).sqrt()
    ratio = (error / stay).numpy()
    assert (ratio < 0.05).all(), ratio  # measured: about 0.01 on every state
    assert sindy.n_active_terms < 3 * 35  # thresholding dropped terms


def test_the_model_env_takes_its_action_spec_from_the_real_env(transitions) -> None:
    real = make_gym_env("Pendulum-v1", seed=0, max_steps=200)
    library = PENDULUM.library
    ball = ConfidenceBall(library.n_features, 3)
    states = transitions["observation"]
    ball.update(
        library(torch.cat([states, transitions["action"]], -1)), transitions["next", "observation"]
    )
    sampler = ModelSampler(ball, scale=0.1, seed=0)
    env = OscarModelEnv(PENDULUM, sampler, TensorStartStates(states), batch_size=4, env=real)
    assert env.action_spec.space.high.flatten().tolist() == [2.0] * 4
    assert env.action_spec.space.low.flatten().tolist() == [-2.0] * 4
    check_env_specs(env, seed=0)
    with pytest.raises(ValueError, match="carries no action bounds: pass the real env"):
        OscarModelEnv(PENDULUM, sampler, TensorStartStates(states), batch_size=4)
    with pytest.raises(ValueError, match=r"'observation' has shape \(2,\).*3 states"):
        OscarModelEnv(PENDULUM, sampler, TensorStartStates(states), 4, env=make_env("mountaincar"))


def test_env_pendulum_goes_through_the_public_target_path(tmp_path) -> None:
    """Nothing in the package's registry knows it: the env config names task and env."""
    with pytest.raises(ValueError, match="Unknown task 'pendulum'"):
        get_task("pendulum")
    cfg = compose(["env=pendulum", "algo=oscar", f"run_dir={tmp_path}"])
    validate(cfg)
    assert cfg.env.task._target_ == "torchrl_oscar.tasks.pendulum.pendulum_task"
    assert make_task(cfg) is pendulum_task()
    c = make_components(cfg, make_task(cfg))
    assert c.env.max_steps == 200 and c.env.action_spec.space.high.item() == 2.0
    assert c.model_env.action_spec.space.high.unique().tolist() == [2.0]
    assert c.library.n_features == 35
