"""Tasks: torch rewards, goals and limits against the real environments; renormalisation."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
import torch
from dm_control.utils import rewards as dm_rewards
from tensordict import TensorDictBase

from torchrl_oscar.envs import AcrobotContinuousEnv, make_env
from torchrl_oscar.tasks import TASK_NAMES, Task, get_task, tolerance

N_TRANSITIONS = 1200


def _scripted(
    name: str, seed: int, p_scripted: float
) -> Callable[[TensorDictBase], TensorDictBase]:
    """A pumping policy mixed with uniform actions in [-1.5, 1.5] (outside the bounds too).

    MountainCar: push along the velocity. Acrobot: torque along θ̇2. Swing-up: bang-bang energy
    pumping with a pull to the centre. Each reaches its goal / the upright region in seconds.
    """
    g = torch.Generator().manual_seed(seed)

    def policy(td: TensorDictBase) -> TensorDictBase:
        o = td["observation"]
        if name == "mountaincar":
            push = torch.sign(o[1:2])
        elif name == "acrobot":
            push = torch.sign(o[5:6])
        else:
            push = (-torch.sign(o[4:5] * o[1:2]) - 0.5 * o[0:1] - 0.5 * o[3:4]).clamp(-1, 1)
        push = torch.where(push == 0, torch.ones_like(push), push)
        noise = torch.rand(1, generator=g) * 3 - 1.5
        td["action"] = torch.where(torch.rand(1, generator=g) < p_scripted, push, noise)
        return td

    return policy


@pytest.fixture(scope="module", params=TASK_NAMES)
def transitions(request: pytest.FixtureRequest) -> tuple[str, TensorDictBase]:
    name = request.param
    env = make_env(name, seed=0)
    td = env.rollout(N_TRANSITIONS, policy=_scripted(name, 0, 0.7), break_when_any_done=False)
    return name, td


def test_names_and_unknown() -> None:
    assert TASK_NAMES == ("mountaincar", "acrobot", "swingup")
    assert all(isinstance(get_task(n), Task) and get_task(n).name == n for n in TASK_NAMES)
    with pytest.raises(ValueError, match=r"'pendulum'.*mountaincar.*acrobot.*swingup"):
        get_task("pendulum")


def test_reward_and_termination_equal_real_env(transitions: tuple[str, TensorDictBase]) -> None:
    name, td = transitions
    task = get_task(name)
    obs, action, next_obs = td["observation"], td["action"], td["next", "observation"]
    assert len(td) >= 1000
    reward = task.reward(obs, action, next_obs)
    assert reward.shape == (len(td), 1) and reward.dtype == torch.float32
    torch.testing.assert_close(reward, td["next", "reward"], rtol=0, atol=1e-5)
    terminated = task.terminated(next_obs)
    assert terminated.dtype == torch.bool
    assert torch.equal(terminated, td["next", "terminated"])
    # Every branch of the reward is exercised.
    if name == "mountaincar":
        assert terminated.sum() >= 3 and (reward > 99).sum() == terminated.sum()
        assert (action.abs() > 1).any()  # the penalty uses the unclipped action
    elif name == "acrobot":
        assert terminated.sum() >= 3 and (reward == 0).sum() == terminated.sum()
    else:
        assert not terminated.any()
        assert next_obs[:, 1].max() > 0.99  # upright reached
        assert (action.abs() >= 1).any() and (action.abs() < 1).any()
        assert (next_obs[:, 4].abs() > 5).any() and (next_obs[:, 0].abs() > 0.1).any()


def test_real_states_inside_limits(transitions: tuple[str, TensorDictBase]) -> None:
    name, td = transitions
    task = get_task(name)
    if name == "swingup":
        # Bang-bang pumping spins the pole far past |θ̇| = 10 (see the test below): use uniform
        # random actions, under which the real cart-pole stays inside Table 1.
        td = make_env(name, seed=0).rollout(N_TRANSITIONS, break_when_any_done=False)
    next_obs = td["next", "observation"]
    out = task.out_of_limits(next_obs)
    assert out.shape == (len(td), 1) and out.dtype == torch.bool
    assert not task.out_of_limits(td["observation"]).any()
    if name == "mountaincar":
        # The x < 0.45 limit is the goal line: exactly the goal states leave it.
        assert torch.equal(out, td["next", "terminated"])
        assert (next_obs[:, 0] == -1.2).any()  # the left wall is inside (closed bounds)
    else:
        assert not out.any()


def test_acrobot_velocity_cap_is_inside() -> None:
    """Real θ̇1 is clamped exactly onto 4π (float32-rounded above it): still inside the limits.

    The goal usually ends an episode before the caps are reached, so this drives the raw
    gymnasium env past its goal with torque sign(θ̇2).
    """
    env = AcrobotContinuousEnv()
    obs, _ = env.reset(seed=0)
    states = []
    for _ in range(1000):
        obs, *_ = env.step(np.array([1.0 if obs[5] >= 0 else -1.0], dtype=np.float32))
        states.append(obs)
    next_obs = torch.from_numpy(np.stack(states))
    cap = torch.tensor(4 * math.pi, dtype=torch.float32)
    assert (next_obs[:, 4].abs() == cap).any()
    assert not get_task("acrobot").out_of_limits(next_obs).any()


def test_swingup_real_pole_can_exceed_table1_velocity() -> None:
    td = make_env("swingup", seed=0).rollout(1000, policy=_scripted("swingup", 0, 1.0))
    theta_dot = td["next", "observation"][:, 4]
    assert theta_dot.abs().max() > 10
    assert get_task("swingup").out_of_limits(td["next", "observation"]).any()


@pytest.mark.parametrize("name", TASK_NAMES)
def test_just_outside_each_limit(name: str) -> None:
    task = get_task(name)
    low = torch.tensor(task.limits_low, dtype=torch.float64)
    high = torch.tensor(task.limits_high, dtype=torch.float64)
    centre = torch.where(torch.isfinite(low + high), (low + high) / 2, torch.zeros_like(low))
    assert not task.out_of_limits(centre).item()
    assert not task.out_of_limits(low).item() and not task.out_of_limits(high).item()
    for i in range(task.obs_dim):
        for bound, sign in ((high, 1.0), (low, -1.0)):
            state = centre.clone()
            state[i] = bound[i] + sign * 1e-6 * max(1.0, abs(bound[i].item()))
            assert task.out_of_limits(state).item(), (task.observation_names[i], state)
            assert task.out_of_limits(state.float()).item()
        for bad in (math.nan, math.inf, -math.inf):
            state = centre.clone()
            state[i] = bad
            assert task.out_of_limits(state).item()


def test_table1_limits() -> None:
    mc, ac, su = (get_task(n) for n in TASK_NAMES)
    assert mc.limits_low == (-1.2, -0.07) and mc.limits_high == (0.45, 0.07)
    assert ac.limits_high == (1.1, 1.1, 1.1, 1.1, 4 * math.pi, 9 * math.pi)
    assert su.limits_high == (5.0, 1.1, 1.1, 10.0, 10.0)
    for task in (mc, ac, su):
        assert task.limits_low == tuple(-h for h in task.limits_high) or task is mc


@pytest.mark.parametrize("name", TASK_NAMES)
def test_batched_shapes_and_bad_input(name: str) -> None:
    task = get_task(name)
    obs = torch.randn(4, 3, task.obs_dim)
    action = torch.randn(4, 3, 1)
    assert task.reward(obs, action, obs).shape == (4, 3, 1)
    assert task.terminated(obs).shape == (4, 3, 1)
    assert task.out_of_limits(obs).shape == (4, 3, 1)
    assert task.renormalize(obs).shape == (4, 3, task.obs_dim)
    assert task.reward(obs.double(), action.double(), obs.double()).dtype == torch.float64
    with pytest.raises(ValueError, match=r"next_obs must have shape \[\.\.\., "):
        task.reward(obs, action, obs[..., :-1])
    with pytest.raises(ValueError, match="action"):
        task.reward(obs, torch.randn(4, 3, 2), obs)
    with pytest.raises(TypeError, match=r"torch\.Tensor"):
        task.terminated(obs.numpy())  # type: ignore[arg-type]


@pytest.mark.parametrize("name", TASK_NAMES)
def test_renormalize(name: str) -> None:
    task = get_task(name)
    obs = torch.randn(64, task.obs_dim, generator=torch.Generator().manual_seed(0)) * 2
    out = task.renormalize(obs)
    paired = [i for pair in task.angle_pairs for i in pair]
    others = [i for i in range(task.obs_dim) if i not in paired]
    torch.testing.assert_close(out[:, others], obs[:, others], rtol=0, atol=0)
    for c, s in task.angle_pairs:
        torch.testing.assert_close(out[:, c].hypot(out[:, s]), torch.ones(64))
        # Same angle as before.
        torch.testing.assert_close(
            torch.atan2(out[:, s], out[:, c]), torch.atan2(obs[:, s], obs[:, c])
        )
    torch.testing.assert_close(task.renormalize(out), out)
    assert task.renormalize(obs) is not obs or not task.angle_pairs
    zero = torch.zeros(task.obs_dim)
    torch.testing.assert_close(task.renormalize(zero), zero)  # no division by ~0
    assert torch.isfinite(task.renormalize(zero)).all()


def test_angle_pairs() -> None:
    assert get_task("mountaincar").angle_pairs == ()
    assert get_task("acrobot").angle_pairs == ((0, 1), (2, 3))
    assert get_task("swingup").angle_pairs == ((1, 2),)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"margin": 2.0},
        {"margin": 5.0},
        {"margin": 1.0, "value_at_margin": 0.0, "sigmoid": "quadratic"},
        {"bounds": (-0.25, 0.25), "margin": 0.5},
        {"bounds": (-0.25, 0.25)},
    ],
)
def test_tolerance_matches_dm_control(kwargs: dict) -> None:
    x = np.concatenate([np.linspace(-8, 8, 2001), [0.0, -0.25, 0.25, 1.0, -1.0]])
    expected = dm_rewards.tolerance(x, **kwargs)
    got = tolerance(torch.from_numpy(x), **kwargs)
    np.testing.assert_allclose(got.numpy(), expected, rtol=0, atol=1e-12)


def test_tolerance_errors() -> None:
    x = torch.zeros(3)
    with pytest.raises(ValueError, match="Lower bound"):
        tolerance(x, bounds=(1.0, 0.0))
    with pytest.raises(ValueError, match="margin"):
        tolerance(x, margin=-1.0)
    with pytest.raises(ValueError, match="sigmoid"):
        tolerance(x, margin=1.0, sigmoid="cosine")
    with pytest.raises(ValueError, match="value_at_margin"):
        tolerance(x, margin=1.0, value_at_margin=0.0)


def test_training_settings_are_not_part_of_a_task() -> None:
    """The paper's hyperparameters live in conf/paper only; a task keeps its episode length."""
    mc, ac, su = (get_task(n) for n in TASK_NAMES)
    assert (mc.max_episode_steps, ac.max_episode_steps, su.max_episode_steps) == (999, 500, 1000)
    assert not hasattr(mc, "hyperparameters")
    with pytest.raises(ValueError, match="max_episode_steps"):
        dataclasses.replace(mc, max_episode_steps=0)
    with pytest.raises(ValueError, match="both action bounds"):
        dataclasses.replace(mc, action_high=None)
    with pytest.raises(TypeError):
        Task("mountaincar", ("x",), 1)  # type: ignore[misc] # every field is a keyword


def test_tasks_are_frozen() -> None:
    task = get_task("swingup")
    with pytest.raises(AttributeError):
        task.name = "other"  # type: ignore[misc]


@pytest.mark.parametrize(
    ("name", "n_features"), [("mountaincar", 28), ("acrobot", 55), ("swingup", 41)]
)
def test_library(name: str, n_features: int) -> None:
    task = get_task(name)
    lib = task.library
    assert isinstance(lib, torch.nn.Module)
    assert lib.n_inputs == task.obs_dim + task.action_dim
    assert lib.n_features == n_features == len(lib.feature_names)
    assert task.library is not lib  # a fresh module per access
    x = torch.randn(7, lib.n_inputs)
    assert lib(x).shape == (7, n_features)


def test_progress_is_zero_at_rest_and_one_exactly_on_the_goal_line(
    transitions: tuple[str, TensorDictBase],
) -> None:
    name, td = transitions
    task = get_task(name)
    if name == "swingup":
        assert task.progress(td["observation"]) is None
        return
    rest = {"mountaincar": [[-math.pi / 6, 0.0]], "acrobot": [[1.0, 0.0, 1.0, 0.0, 0.0, 0.0]]}
    assert task.progress(torch.tensor(rest[name])).item() == pytest.approx(0.0, abs=1e-6)
    # on real transitions, the goal is reached exactly where progress crosses 1
    progress = task.progress(td["next", "observation"])
    terminated = td["next", "terminated"]
    assert terminated.any(), "the scripted policy should reach the goal"
    assert (progress[terminated] >= 1).all()
    if name == "acrobot":  # its goal is the height alone; MountainCar's also asks v >= 0
        assert torch.equal(progress > 1, terminated)
    else:
        assert (
            (progress[~terminated] < 1)
            .logical_or(td["next", "observation"][..., 1:2][~terminated] < 0)
            .all()
        )


@pytest.mark.parametrize("name", ["mountaincar", "acrobot"])
def test_reached_goal_tells_real_goal_episodes_from_timeouts(name: str) -> None:
    """A real episode that never reaches the goal runs to the step limit and returns at most
    ``best_return_without_goal`` (Acrobot: exactly); one that reaches it ends before the limit.
    A return above the bound on the limit's step is a goal reached on the last step."""
    task = get_task(name)
    limit = task.max_episode_steps
    bound = task.best_return_without_goal
    env = make_env(name, seed=0)

    def idle(td: TensorDictBase) -> TensorDictBase:
        td["action"] = torch.zeros(task.action_dim)  # no push: the goal stays out of reach
        return td

    timeout = env.rollout(limit + 10, policy=idle, break_when_any_done=True)
    assert len(timeout) == limit and not timeout["next", "terminated"].any()
    timeout_return = timeout["next", "reward"].sum().item()
    assert timeout_return <= bound
    if name == "acrobot":
        assert timeout_return == bound
    assert task.reached_goal(timeout_return, limit) is False

    goal = env.rollout(limit, policy=_scripted(name, 0, 1.0), break_when_any_done=True)
    assert goal["next", "terminated"][-1].item() and len(goal) < limit
    assert task.reached_goal(goal["next", "reward"].sum().item(), len(goal)) is True
    assert task.reached_goal(bound + 1.0, limit) is True
    assert get_task("swingup").reached_goal(900.0, 10) is None
