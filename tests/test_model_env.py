"""OscarModelEnv: specs, rollouts, partial resets, resampling, acting models, NaN guard."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import check_env_specs

from torchrl_oscar import ConfidenceBall, ModelSampler, OscarModelEnv, get_task
from torchrl_oscar.envs import ReplayBufferStartStates, TensorStartStates


def _ball(task_name: str, seed: int = 0, noise: float = 1e-3) -> tuple:
    """A ball around a near-identity model fitted to states inside the task's limits."""
    task = get_task(task_name)
    lib = task.library
    gen = torch.Generator().manual_seed(seed)
    p = task.obs_dim
    low = torch.tensor([max(v, -1.0) for v in task.limits_low])
    high = torch.tensor([min(v, 1.0) for v in task.limits_high])
    states = low + (high - low) * torch.rand(400, p, generator=gen) * 0.5 + (high - low) * 0.25
    states = task.renormalize(states)
    actions = torch.rand(400, task.action_dim, generator=gen) * 2 - 1
    ball = ConfidenceBall(lib.n_features, p, ridge=1e-3)
    ball.update(lib(torch.cat([states, actions], -1)), states + noise)
    return task, ball, states


def _env(task_name="mountaincar", b=16, **kwargs) -> OscarModelEnv:
    task, ball, states = _ball(task_name)
    sampler = ModelSampler(ball, scale=kwargs.pop("scale", 0.1), seed=0)
    return OscarModelEnv(task, sampler, TensorStartStates(states), batch_size=b, **kwargs)


@pytest.mark.parametrize("task_name", ["mountaincar", "acrobot", "swingup"])
@pytest.mark.parametrize("resample", ["step", "episode"])
def test_check_env_specs(task_name: str, resample: str) -> None:
    check_env_specs(_env(task_name, b=4, resample=resample), seed=0)


@pytest.mark.parametrize("task_name", ["mountaincar", "swingup"])
def test_rollout_shapes_and_model_under_next(task_name: str) -> None:
    env = _env(task_name, b=8)
    p, d = env.task.obs_dim, env.library.n_features
    td = env.rollout(12, break_when_any_done=False)
    assert td.batch_size == (8, 12)
    assert td["observation"].shape == (8, 12, p)
    assert td["next", "observation"].shape == (8, 12, p)
    assert td["next", "W"].shape == (8, 12, p, d)
    assert td["W_acting"].shape == (8, 12, p, d)
    assert td["next", "reward"].shape == (8, 12, 1)
    for key in ("done", "terminated", "truncated"):
        assert td["next", key].dtype == torch.bool


def test_one_step_equals_the_hand_computation() -> None:
    env = _env("swingup", b=5)
    td = env.reset()
    td["action"] = torch.rand(5, 1) * 2 - 1
    out = env.step(td.clone())
    w = out["W"]  # the model that stepped (recorded in the input by the step)
    phi = env.library(torch.cat([td["observation"], td["action"]], -1))
    raw = (w @ phi.unsqueeze(-1)).squeeze(-1)
    c, s = raw[:, 1], raw[:, 2]
    norm = torch.sqrt(c * c + s * s)
    expected = raw.clone()
    expected[:, 1], expected[:, 2] = c / norm, s / norm
    torch.testing.assert_close(out["next", "observation"], expected, rtol=1e-5, atol=1e-6)
    task = env.task
    torch.testing.assert_close(
        out["next", "reward"], task.reward(td["observation"], td["action"], expected)
    )
    torch.testing.assert_close(out["next", "W"], w)


@pytest.mark.parametrize("resample", ["step", "episode"])
def test_done_rows_get_new_starts_and_models_others_keep_theirs(resample: str) -> None:
    task, ball, states = _ball("mountaincar")
    sampler = ModelSampler(ball, scale=10.0, seed=1)  # wide ball: many episodes end early
    env = OscarModelEnv(task, sampler, TensorStartStates(states), batch_size=64, resample=resample)
    td = env.rollout(30, break_when_any_done=False)
    done = td["next", "done"][:, :-1, 0]
    assert done.any() and (~done).any()
    nxt, root = td["next"][:, :-1], td[:, 1:]
    # continuing rows: the state carries over; done rows: a fresh start from the source
    cont = ~done
    torch.testing.assert_close(root["observation"][cont], nxt["observation"][cont])
    assert not torch.isclose(root["observation"][done], nxt["observation"][done]).all(-1).any()
    start_set = states.float()
    new = root["observation"][done]
    gap = (new.unsqueeze(1) - start_set.unsqueeze(0)).abs().amax(-1).min(-1).values
    assert (gap == 0).all()  # every new start is one of the source's states
    # models: reset rows get fresh W and W_acting; continuing rows keep W in episode mode
    assert not torch.isclose(root["W"][done], nxt["W"][done]).all(-1).all(-1).any()
    assert not torch.isclose(root["W_acting"][done], nxt["W_acting"][done]).all(-1).all(-1).any()
    if resample == "episode":
        torch.testing.assert_close(root["W"][cont], nxt["W"][cont])
        torch.testing.assert_close(root["W_acting"][cont], nxt["W_acting"][cont])
    else:
        # every step uses a fresh model: the one drawn in advance at the previous step
        torch.testing.assert_close(root["W"][cont], nxt["W_upcoming"][cont])
        assert not torch.isclose(root["W"][cont], nxt["W"][cont]).all(-1).all(-1).any()


def test_acting_model_is_a_different_model_unless_switched_off() -> None:
    on = _env(b=8).rollout(4, break_when_any_done=False)
    assert not torch.isclose(on["W_acting"], on["W"]).all(-1).all(-1).any()
    off = _env(b=8, acting_model=False).rollout(4, break_when_any_done=False)
    torch.testing.assert_close(off["W_acting"], off["W"])


def test_center_mode_is_deterministic_and_equal_to_the_ball_center() -> None:
    task, ball, states = _ball("mountaincar")
    sampler = ModelSampler(ball, scale=0.1, mode="center")
    env = OscarModelEnv(task, sampler, TensorStartStates(states), batch_size=4)
    td = env.rollout(3, break_when_any_done=False)
    torch.testing.assert_close(td["W"], ball.center.float().expand_as(td["W"]))


def test_non_finite_states_end_the_episode_and_never_leave_the_env() -> None:
    task, ball, _ = _ball("mountaincar")
    blowup = torch.tensor([[-0.5, 0.0], [1e25, 0.0]])  # x² overflows float32
    env = OscarModelEnv(
        task, ModelSampler(ball, 0.1, seed=0), TensorStartStates(blowup), batch_size=32
    )
    td = env.rollout(5, break_when_any_done=False)
    nxt = td["next"]
    assert torch.isfinite(nxt["observation"]).all() and torch.isfinite(nxt["reward"]).all()
    blown = td["observation"][..., 0] > 1e20
    assert blown.any()
    assert nxt["terminated"][blown].all() and nxt["done"][blown].all()
    assert (nxt["reward"][blown] == 0).all()  # no goal bonus for a diverged state
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    buffer.extend(td.reshape(-1))
    sample = buffer.sample(64)
    assert torch.isfinite(sample["next", "observation"]).all()


def test_non_finite_actions_end_the_episode_with_a_finite_reward() -> None:
    env = _env("mountaincar", b=4)
    td = env.reset()
    td["action"] = torch.tensor([[0.5], [float("nan")], [float("inf")], [-0.5]])
    out = env.step(td)["next"]
    assert out["done"].squeeze(-1).tolist()[1:3] == [True, True]
    assert torch.isfinite(out["observation"]).all() and torch.isfinite(out["reward"]).all()


def test_non_finite_start_states_are_rejected() -> None:
    task, ball, states = _ball("mountaincar")
    bad = states.clone()
    bad[::2, 1] = float("nan")
    env = OscarModelEnv(task, ModelSampler(ball, 0.1), TensorStartStates(bad), batch_size=64)
    with pytest.raises(ValueError, match="rows with NaN or Inf"):
        env.reset()


def test_limits_can_truncate_instead_of_terminate() -> None:
    task, ball, states = _ball("mountaincar")
    sampler = ModelSampler(ball, scale=10.0, seed=2)
    env = OscarModelEnv(
        task, sampler, TensorStartStates(states), batch_size=32, on_limits="truncate"
    )
    td = env.rollout(20, break_when_any_done=False)
    outside = task.out_of_limits(td["next", "observation"]) & ~task.terminated(
        td["next", "observation"]
    )
    assert outside.any()
    assert td["next", "truncated"][outside].all() and not td["next", "terminated"][outside].any()
    default = OscarModelEnv(task, sampler, TensorStartStates(states), batch_size=32)
    td = default.rollout(20, break_when_any_done=False)
    outside = task.out_of_limits(td["next", "observation"])
    assert td["next", "terminated"][outside].all()


def test_start_states_from_a_real_replay_buffer_and_extend_a_buffer() -> None:
    task, ball, states = _ball("mountaincar")
    real = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    with pytest.raises(RuntimeError, match="empty"):
        ReplayBufferStartStates(real)(4)
    real.extend(TensorDict({"observation": states.float()}, batch_size=[len(states)]))
    env = OscarModelEnv(task, ModelSampler(ball, 0.1), ReplayBufferStartStates(real), 16)
    td = env.rollout(10, break_when_any_done=False)
    imagined = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000))
    imagined.extend(td.reshape(-1))
    assert len(imagined) == 160
    assert imagined.sample(32)["next", "W"].shape == (32, 2, 28)


def test_seeding_reproduces_rollouts() -> None:
    def run() -> TensorDict:
        torch.manual_seed(0)
        env = _env(b=8)
        env.set_seed(3)
        return env.rollout(6, break_when_any_done=False)

    a, b = run(), run()
    torch.testing.assert_close(a["next", "observation"], b["next", "observation"])
    torch.testing.assert_close(a["W"], b["W"])


def test_bad_construction_is_rejected() -> None:
    task, ball, states = _ball("mountaincar")
    sampler = ModelSampler(ball, 0.1)
    with pytest.raises(ValueError, match="batch_size"):
        OscarModelEnv(task, sampler, TensorStartStates(states), batch_size=0)
    with pytest.raises(ValueError, match="resample"):
        OscarModelEnv(task, sampler, TensorStartStates(states), 4, resample="never")
    swing, swing_ball, _ = _ball("swingup")
    with pytest.raises(ValueError, match=r"the ball holds W of shape \[5, 41\]"):
        OscarModelEnv(task, ModelSampler(swing_ball, 0.1), TensorStartStates(states), 4)
    with pytest.raises(ValueError, match="library takes 6 inputs"):
        OscarModelEnv(task, sampler, TensorStartStates(states), 4, library=swing.library)
    env = OscarModelEnv(task, sampler, lambda n: torch.zeros(n, 3), 4)
    with pytest.raises(ValueError, match="start_states"):
        env.reset()
    with pytest.raises(ValueError, match="float32"):
        OscarModelEnv(
            task, ModelSampler(ball, 0.1, dtype=torch.float64), TensorStartStates(states), 4
        )


@pytest.mark.parametrize("name", ["acrobot", "swingup"])
def test_cos_sin_limits_never_fire_after_renormalisation(name) -> None:
    """Table 1's |cos|, |sin| < 1.1 cannot end an imagined episode: every predicted state is
    put back on the unit circle first, so only the other limits (positions, velocities) act."""
    task = get_task(name)
    generator = torch.Generator().manual_seed(0)
    states = torch.randn(10_000, task.obs_dim, generator=generator) * 100.0
    angles = [i for pair in task.angle_pairs for i in pair]
    others = [i for i in range(task.obs_dim) if i not in angles]
    low, high = torch.tensor(task.limits_low), torch.tensor(task.limits_high)
    states[:, others] = states[:, others].clamp(low[others] * 0.99, high[others] * 0.99)
    assert task.out_of_limits(states).all()  # far off the circle: outside the 1.1 box
    assert not task.out_of_limits(task.renormalize(states)).any()


@pytest.mark.parametrize("on_limits", ["terminate", "truncate"])
def test_reaching_the_goal_is_terminal_with_the_goal_reward(on_limits) -> None:
    """MountainCar with the model ``x' = x + v, v' = v``: from x = 0.44, v = 0.05 the car
    passes the goal (x ≥ 0.45) in one step: terminated (never truncated), +100 minus the action
    cost, whatever ``on_limits`` does with the Table-1 limits."""
    task = get_task("mountaincar")
    library = task.library
    names = library.feature_names
    w = torch.zeros(2, library.n_features, dtype=torch.float64)
    w[0, names.index("x0")] = w[0, names.index("x1")] = 1.0
    w[1, names.index("x1")] = 1.0
    generator = torch.Generator().manual_seed(0)
    inputs = torch.rand(4000, 3, generator=generator, dtype=torch.float64) * 2 - 1
    phi = library(inputs)
    ball = ConfidenceBall(library.n_features, 2, ridge=1e-9)
    ball.update(phi, phi @ w.mT)  # the centre is w
    start = torch.tensor([[0.44, 0.05], [-0.5, 0.0]])
    env = OscarModelEnv(
        task,
        ModelSampler(ball, scale=0.0, seed=0),
        TensorStartStates(start),
        batch_size=2,
        acting_model=False,
        on_limits=on_limits,
    )
    td = env.reset()
    td["observation"] = start
    td["action"] = torch.tensor([[0.5], [0.5]])
    out = env.step(td)["next"]
    torch.testing.assert_close(out["observation"], torch.tensor([[0.49, 0.05], [-0.5, 0.0]]))
    assert out["terminated"].squeeze(-1).tolist() == [True, False]
    assert not out["truncated"].any()
    torch.testing.assert_close(out["reward"].squeeze(-1), torch.tensor([100.0 - 0.025, -0.025]))


# ------------------------------------------------------------------ K seeds
def test_one_sampler_per_seed_gives_a_k_by_b_batch_whose_rows_use_their_own_seed() -> None:
    """Row k of a ``[K, b]`` env draws every model from seed k's ball and starts from seed
    k's states, at reset and after the partial resets of ``step_and_maybe_reset``."""
    task = get_task("mountaincar")
    balls, starts = [], []
    for k in range(3):
        _, ball, states = _ball("mountaincar", seed=k, noise=1e-3 * (k + 1))
        balls.append(ball)
        starts.append(TensorStartStates(states + 10.0 * k))  # far apart: tells seeds apart
    samplers = [ModelSampler(ball, scale=0.0, seed=k) for k, ball in enumerate(balls)]
    env = OscarModelEnv(task, samplers, starts, batch_size=5)
    assert env.batch_size == torch.Size([3, 5])
    check_env_specs(env, seed=0)
    centres = [ball.center.to(torch.float32) for ball in balls]
    td = env.reset()
    for k in range(3):
        assert torch.equal(td["W"][k], centres[k].expand(5, -1, -1))
        own = starts[k].states
        assert all(bool((own == row).all(-1).any()) for row in td["observation"][k])
    for _ in range(4):  # reset rows refill from their own seed
        td = env.rand_action(td)
        transition, td = env.step_and_maybe_reset(td)
        for k in range(3):
            assert torch.equal(transition["next", "W"][k], centres[k].expand(5, -1, -1))
            assert torch.equal(td["W_acting"][k], centres[k].expand(5, -1, -1))


def test_a_seed_list_needs_one_start_state_source_per_sampler() -> None:
    task, ball, states = _ball("mountaincar")
    samplers = [ModelSampler(ball, scale=0.1, seed=k) for k in range(2)]
    with pytest.raises(ValueError, match="one start-state source per sampler"):
        OscarModelEnv(task, samplers, [TensorStartStates(states)], batch_size=4)
