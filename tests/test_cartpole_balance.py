"""dm_control cartpole/balance, a task beyond the paper: its record against the real env on real
transitions and its library's one-step fit (away from the rail's ends)."""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDictBase

from torchrl_oscar.envs import make_dm_control_env
from torchrl_oscar.modules import SINDyDynamics
from torchrl_oscar.tasks.cartpole_balance import CARTPOLE_BALANCE
from torchrl_oscar.training import compose, validate
from torchrl_oscar.training.factories import make_components, make_task


def _rollout(seed: int, n: int, p_centring: float, high: float = 1.5) -> TensorDictBase:
    """``n`` real steps; with probability ``p_centring`` a pull towards the centre, else a
    uniform action in ``[-high, high]`` (beyond the bounds ±1 with the default)."""
    env = make_dm_control_env("cartpole", "balance", seed=seed, max_steps=1000)
    g = torch.Generator().manual_seed(seed)

    def policy(td: TensorDictBase) -> TensorDictBase:
        o = td["observation"]
        pull = (-0.5 * o[0:1] - 0.5 * o[3:4] + 2.0 * o[2:3] + 0.5 * o[4:5]).clamp(-1, 1)
        noise = (torch.rand(1, generator=g) * 2 - 1) * high
        td["action"] = torch.where(torch.rand(1, generator=g) < p_centring, pull, noise)
        return td

    return env.rollout(n, policy=policy, break_when_any_done=False)


@pytest.fixture(scope="module")
def transitions() -> TensorDictBase:
    return _rollout(seed=0, n=1500, p_centring=0.3)


def test_reward_and_termination_equal_the_real_env(transitions: TensorDictBase) -> None:
    td = transitions
    obs, action, next_obs = td["observation"], td["action"], td["next", "observation"]
    reward = CARTPOLE_BALANCE.reward(obs, action, next_obs)
    assert reward.shape == (1500, 1) and reward.dtype == torch.float32
    torch.testing.assert_close(reward, td["next", "reward"], rtol=0, atol=1e-5)
    assert (action.abs() >= 1).any() and (action.abs() < 1).any()
    assert (next_obs[:, 1] < 0.9).any()  # the pole also falls: every factor of the reward varies
    terminated = CARTPOLE_BALANCE.terminated(next_obs)
    assert not terminated.any() and torch.equal(terminated, td["next", "terminated"])
    assert td["next", "truncated"].sum() == 1  # the 1000-step limit only


def test_episodes_start_near_upright_and_real_states_lie_inside_the_limits(transitions) -> None:
    first = transitions["observation"][0]
    assert first[1] > 0.99 and first[0].abs() < 0.1  # dm_control's balance start
    assert not CARTPOLE_BALANCE.out_of_limits(transitions["next", "observation"]).any()


def test_the_library_captures_the_dynamics_far_below_next_equals_current() -> None:
    """E-SINDy (pysindy) on 3000 real transitions of uniform actions in the bounds (dm_control
    clips the control, a kink no polynomial holds), judged on held-out transitions of another
    seed where the cart stays away from the rail's ends (it hits a stop there: a contact)."""
    train, held = _rollout(0, 3000, 0.0, high=1.0), _rollout(1, 2000, 0.0, high=1.0)
    keys = ("observation", "action", ("next", "observation"))
    s, a, s_next = (train[k].double().numpy() for k in keys)
    library = CARTPOLE_BALANCE.library.double()
    assert library.n_features == 41
    sindy = SINDyDynamics(library, 5, n_models=5, fitter="pysindy", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sindy.fit(s, a, s_next)
    obs, act, nxt = (held[k].double() for k in keys)
    inner = (obs[:, 0].abs() < 1.0) & (nxt[:, 0].abs() < 1.0)
    assert inner.sum() > 500
    predicted = CARTPOLE_BALANCE.renormalize(sindy.predict(obs, act))
    error = (predicted - nxt)[inner].pow(2).mean(0).sqrt()
    stay = (obs - nxt)[inner].pow(2).mean(0).sqrt()
    ratio = (error / stay).numpy()
    assert (ratio < 0.15).all(), ratio  # measured: 0.01-0.07


def test_env_cartpole_balance_goes_through_the_public_target_path(tmp_path) -> None:
    cfg = compose(["env=cartpole_balance", "algo=sac", f"run_dir={tmp_path}"])
    validate(cfg)
    task = make_task(cfg)
    assert task is CARTPOLE_BALANCE
    c = make_components(cfg, task)
    assert c.env.max_steps == 1000
    assert c.env.observation_spec["observation"].shape == (5,)
