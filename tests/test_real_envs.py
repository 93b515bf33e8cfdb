"""The real environments behind ``make_env``: specs, seeding, episode limits, continuous Acrobot."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import check_env_specs

from torchrl_oscar.envs import ACROBOT_ENV_ID, ENV_NAMES, AcrobotContinuousEnv, make_env
from torchrl_oscar.tasks import get_task

OBS_DIMS = {"mountaincar": 2, "acrobot": 6, "swingup": 5}
DEFAULT_STEPS = {"mountaincar": 999, "acrobot": 500, "swingup": 1000}


def _replay(name: str, seed: int, actions: torch.Tensor, max_steps: int) -> TensorDictBase:
    """Roll ``actions`` (one per step) through a fresh env, resetting when an episode ends."""
    env = make_env(name, seed=seed, max_steps=max_steps)
    it = iter(actions)

    def policy(td: TensorDictBase) -> TensorDictBase:
        td["action"] = next(it)
        return td

    return env.rollout(len(actions), policy=policy, break_when_any_done=False)


def test_names() -> None:
    assert ENV_NAMES == ("mountaincar", "acrobot", "swingup")


def test_unknown_name() -> None:
    with pytest.raises(ValueError, match=r"'cartpole'.*mountaincar.*acrobot.*swingup"):
        make_env("cartpole", seed=0)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_max_steps(bad: object) -> None:
    with pytest.raises(ValueError, match="max_steps"):
        make_env("mountaincar", seed=0, max_steps=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ENV_NAMES)
def test_specs(name: str) -> None:
    env = make_env(name, seed=0)
    check_env_specs(env, seed=0)
    obs_spec = env.observation_spec["observation"]
    assert obs_spec.shape == (OBS_DIMS[name],)
    assert obs_spec.dtype == torch.float32
    assert env.action_spec.shape == (1,)
    assert env.action_spec.dtype == torch.float32
    assert env.action_spec.space.low.item() == -1.0 and env.action_spec.space.high.item() == 1.0
    assert env.reward_spec.dtype == torch.float32
    assert set(env.observation_spec.keys()) == {"observation", "step_count"}
    assert env.max_steps == DEFAULT_STEPS[name] == get_task(name).max_episode_steps


@pytest.mark.parametrize("name", ENV_NAMES)
def test_same_seed_same_trajectory(name: str) -> None:
    # Three 40-step episodes, so the seeded resets are covered as well.
    actions = torch.rand(120, 1, generator=torch.Generator().manual_seed(1)) * 2 - 1
    a = _replay(name, 3, actions, max_steps=40)
    b = _replay(name, 3, actions, max_steps=40)
    assert a["next", "truncated"].sum() == 3
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    c = _replay(name, 4, actions, max_steps=40)
    assert not torch.equal(a["observation"][0], c["observation"][0])


@pytest.mark.parametrize("name", ENV_NAMES)
def test_max_steps(name: str) -> None:
    env = make_env(name, seed=0, max_steps=7)
    assert env.max_steps == 7
    td = env.rollout(100)
    assert td.shape == (7,)
    assert td["next", "truncated"][-1].item() and not td["next", "truncated"][:-1].any()
    assert td["next", "step_count"][-1].item() == 7


def test_swingup_runs_past_dm_control_time_limit() -> None:
    # dm_control's own 10 s limit is off: max_steps alone decides.
    td = make_env("swingup", seed=0, max_steps=1010).rollout(1010)
    assert td.shape == (1010,)
    assert td["next", "truncated"].sum() == 1


def test_swingup_observation_layout() -> None:
    env = make_env("swingup", seed=0)
    td = env.rollout(20)
    physics = env.base_env._env.physics
    x, theta = physics.data.qpos
    x_dot, theta_dot = physics.data.qvel
    expected = torch.tensor(
        [x, np.cos(theta), np.sin(theta), x_dot, theta_dot], dtype=torch.float32
    )
    torch.testing.assert_close(td["next", "observation"][-1], expected, rtol=0, atol=1e-6)


def test_acrobot_gymnasium_make() -> None:
    env = gym.make(ACROBOT_ENV_ID)
    assert isinstance(env.unwrapped, AcrobotContinuousEnv)
    assert env.spec is not None and env.spec.max_episode_steps == 500
    assert env.action_space.shape == (1,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6,) and obs.dtype == np.float32


def test_acrobot_matches_discrete_gymnasium_dynamics() -> None:
    """Torques -1, 0, +1 give gymnasium's Acrobot-v1 trajectory exactly."""
    ours, theirs = gym.make(ACROBOT_ENV_ID), gym.make("Acrobot-v1")
    o1, _ = ours.reset(seed=5)
    o2, _ = theirs.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    for _ in range(200):
        k = int(rng.integers(3))
        o1, r1, t1, _, _ = ours.step(np.array([k - 1.0], dtype=np.float32))
        o2, r2, t2, _, _ = theirs.step(k)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, t1) == (r2, t2)
        if t1:
            break


def test_acrobot_clips_torque() -> None:
    a, b = gym.make(ACROBOT_ENV_ID), gym.make(ACROBOT_ENV_ID)
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(5):
        oa = a.step(np.array([7.0], dtype=np.float32))[0]
        ob = b.step(np.array([1.0], dtype=np.float32))[0]
    np.testing.assert_array_equal(oa, ob)
    with pytest.raises(ValueError, match="one torque"):
        a.step(np.zeros(2, dtype=np.float32))
