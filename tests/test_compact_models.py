"""CompactModels: imagined transitions stored with their models as float16 deviations from the
ball centre, against the same transitions stored whole (real Acrobot, real ball, real buffers)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint
from torchrl.envs.transforms import Compose
from training_utils import fit_ball_on_a_rollout, tiny

from torchrl_oscar import ConfidenceBall, ModelSampler
from torchrl_oscar.envs import CompactModels, Imagination
from torchrl_oscar.envs.compact_models import CENTER_INDEX_KEY, DEVIATION_KEY
from torchrl_oscar.tasks import get_task
from torchrl_oscar.training import ConfigError, compose, factories, run
from torchrl_oscar.training.checkpointing import ReplayBufferRows, latest_checkpoint
from torchrl_oscar.training.config import validate
from torchrl_oscar.training.factories import make_replay_buffer, make_seed_group

COMPACT = ("algo.imagined_buffer_size=500", "+algo.sampler.deviation_dtype=float16")


@pytest.fixture
def ball() -> ConfidenceBall:
    generator = torch.Generator().manual_seed(0)
    phi = torch.randn(300, 6, generator=generator, dtype=torch.float64)
    phi *= torch.tensor([1.0, 3.0, 0.3, 1.0, 2.0, 0.5], dtype=torch.float64)
    y = phi @ torch.randn(6, 2, generator=generator, dtype=torch.float64)
    b = ConfidenceBall(n_features=6, n_states=2, ridge=1e-2)
    b.update(phi, y)
    return b


def _rows(models: torch.Tensor) -> TensorDict:
    n = models.shape[0]
    return TensorDict(
        {"observation": torch.randn(n, 2), "W": models, ("next", "W"): models.clone()},
        batch_size=[n],
    )


def _recreated(buffer) -> torch.Tensor:
    """The stored rows' models as the buffer's sampling path re-creates them, in storage order."""
    return buffer.transform(buffer.storage[: len(buffer)])["W"]


def test_rounded_deviations_are_float16_numbers_and_keep_the_draws_moments(ball) -> None:
    lam, n = 0.5, 100_000
    sampler = ModelSampler(ball, scale=lam, deviation_dtype="float16", seed=0)
    w = sampler.sample(n)
    center = sampler.current_center()
    assert torch.equal(center + (w - center).half().float(), w)  # stored and re-created exactly
    whitened = (w.double() - ball.center) @ ball.factor  # rows ~ sqrt(β) N(0, I), β ~ U[0, λ]
    flat = whitened.reshape(-1, 6)
    cov = flat.T @ flat / flat.shape[0]
    expected = lam / 2 * torch.eye(6, dtype=torch.float64)
    assert (cov - expected).abs().max().item() < 6 * lam / math.sqrt(flat.shape[0])
    unrounded = ModelSampler(ball, scale=lam, seed=0).sample(n)
    relative = (w - unrounded).norm() / (unrounded - sampler.current_center()).norm()
    assert 0 < relative.item() < 2**-11  # the same draws, each deviation rounded to float16


def test_a_sampler_refuses_a_deviation_dtype_it_cannot_store(ball) -> None:
    with pytest.raises(ValueError, match=r"deviation_dtype must be None or one of \['bfloat16', "):
        ModelSampler(ball, scale=0.1, deviation_dtype="float32")
    with pytest.raises(ValueError, match="deviation_dtype=None, so storing its models"):
        CompactModels(ModelSampler(ball, scale=0.1))
    loose = ConfidenceBall(n_features=6, n_states=2, ridge=1e-12)  # no data: std 1e6 / entry
    with pytest.raises(ValueError, match="exceeds torch.float16's range"):
        ModelSampler(loose, scale=1.0, deviation_dtype="float16", seed=0).sample(4)
    assert torch.isfinite(ModelSampler(loose, 1.0, deviation_dtype="bfloat16").sample(4)).all()


def test_models_not_drawn_with_rounded_deviations_are_refused(ball) -> None:
    rounding = ModelSampler(ball, scale=1.0, deviation_dtype="float16", seed=0)
    buffer = make_replay_buffer(10).append_transform(CompactModels(rounding))
    unrounded = ModelSampler(ball, scale=1.0, seed=0).sample(4)  # would be stored lossily
    with pytest.raises(ValueError, match="cannot re-create these models exactly"):
        buffer.extend(_rows(unrounded))


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_models_are_recreated_as_drawn_across_refits(ball, dtype) -> None:
    sampler = ModelSampler(ball, scale=1.0, deviation_dtype=dtype, seed=0)
    plain = make_replay_buffer(100)
    compact = make_replay_buffer(100).append_transform(CompactModels(sampler))
    for phase in range(3):
        rows = _rows(sampler.sample(20))
        plain.extend(rows.clone())
        compact.extend(rows)
        extra = torch.randn(10, 6, dtype=torch.float64)
        ball.update(extra, extra[:, :2] * phase)  # a refit: the next phase's centre moves
    assert compact.transform[0].centers.shape == (3, 2, 6)  # one centre per phase
    stored = compact.storage[:60]
    assert stored[DEVIATION_KEY].dtype == getattr(torch, dtype)
    assert stored[CENTER_INDEX_KEY].tolist() == [0] * 20 + [1] * 20 + [2] * 20
    assert torch.equal(_recreated(compact), plain.storage[:60]["W"])
    torch.manual_seed(3)
    a = plain.sample(16)
    torch.manual_seed(3)
    b = compact.sample(16)
    assert torch.equal(b["W"], a["W"]) and torch.equal(b["next", "W"], a["W"])
    assert torch.equal(b["observation"], a["observation"])
    assert DEVIATION_KEY not in b


def test_a_transition_with_two_models_is_refused(ball) -> None:
    sampler = ModelSampler(ball, scale=1.0, deviation_dtype="float16", seed=0)
    buffer = make_replay_buffer(10).append_transform(CompactModels(sampler))
    rows = _rows(sampler.sample(2))
    rows.set(("next", "W"), sampler.sample(2))
    with pytest.raises(ValueError, match=r"'W' and \('next', 'W'\) differ"):
        buffer.extend(rows)


def test_a_checkpoint_restores_the_compact_rows_and_their_centres(ball, tmp_path) -> None:
    sampler = ModelSampler(ball, scale=1.0, deviation_dtype="float16", seed=0)
    saved = make_replay_buffer(50, batch_size=8).append_transform(CompactModels(sampler))
    for _ in range(2):
        saved.extend(_rows(sampler.sample(30)))  # 60 rows into 50: wrapped round
        ball.update(torch.randn(5, 6, dtype=torch.float64), torch.randn(5, 2, dtype=torch.float64))
    other = ModelSampler(ball, scale=1.0, deviation_dtype="float16", seed=1)
    restored = make_replay_buffer(50, batch_size=8).append_transform(CompactModels(other))
    Checkpoint(buffer=ReplayBufferRows(saved)).save(tmp_path / "checkpoint")
    Checkpoint(buffer=ReplayBufferRows(restored)).load(tmp_path / "checkpoint")
    assert torch.equal(restored.transform[0].centers, saved.transform[0].centers)
    assert torch.equal(_recreated(restored), _recreated(saved))
    assert restored.writer.state_dict() == saved.writer.state_dict()
    torch.manual_seed(0)
    a = saved.sample()
    torch.manual_seed(0)
    assert torch.equal(restored.sample()["W"], a["W"])


def test_imagined_acrobot_transitions_replay_with_the_models_that_made_them(tmp_path) -> None:
    """OSCAR on Acrobot with an imagined buffer: a plain buffer and a compact one are fed the same
    imagined transitions; the compact one holds under a quarter of the bytes and re-creates
    each row's model exactly (the model that stepped the row)."""
    cfg = compose(tiny("oscar", "acrobot", tmp_path, *COMPACT))
    group = make_seed_group([cfg], get_task("acrobot"))
    c = group.seeds[0]
    assert isinstance(c.imagined_buffer.transform[0], CompactModels)
    fit_ball_on_a_rollout(c)
    plain = make_replay_buffer(500)
    with_models = Imagination(
        group.model_env, group.imagine_policy, buffers=[c.imagined_buffer], batch_size=8
    ).stored  # what Imagination stores: the real keys and the models
    env, policy = group.model_env, group.imagine_policy
    td = env.reset()
    for _ in range(6):
        td = policy(td)
        transition, td = env.step_and_maybe_reset(td)
        plain.extend(transition[0].select(*with_models))
        c.imagined_buffer.extend(transition[0].select(*with_models))
    n = len(plain)
    assert n == len(c.imagined_buffer) == 48
    whole = plain.storage[:n]
    assert torch.equal(_recreated(c.imagined_buffer), whole["W"])
    compact_bytes = c.imagined_buffer.storage[:n].bytes()
    assert whole.bytes() / compact_bytes > 3.5, (whole.bytes(), compact_bytes)


@pytest.mark.integration
def test_training_from_compact_models_equals_training_from_the_same_models_stored_whole(
    tmp_path, monkeypatch
) -> None:
    """Two seeds in one process, four episodes (three refits): storing the rounded models
    compactly trains exactly as storing them whole, and resumes exactly."""
    seeds, episodes = "seed=[0,3]", "episodes=4"
    compact = run(
        compose(tiny("oscar", "acrobot", tmp_path / "compact", seeds, episodes, *COMPACT))
    )
    split = tmp_path / "split"
    run(compose(tiny("oscar", "acrobot", split, seeds, "episodes=2", *COMPACT)))
    state = Checkpoint.read_component(latest_checkpoint(split / "seed0"), "imagined_buffer_rows")
    assert DEVIATION_KEY in state["rows"] and "W" not in state["rows"]
    assert state["transform"]["transforms.0._extra_state"]["centers"].shape[0] >= 1
    resumed = run(
        compose(tiny("oscar", "acrobot", split, seeds, episodes, *COMPACT, f"resume={split}"))
    )
    monkeypatch.setattr(factories, "CompactModels", lambda sampler: Compose())  # W stored whole
    whole = run(compose(tiny("oscar", "acrobot", tmp_path / "whole", seeds, episodes, *COMPACT)))
    for k in range(2):
        assert compact[k].returns == whole[k].returns
        assert compact[k].last_metrics["loss/qvalue"] == whole[k].last_metrics["loss/qvalue"]
        assert compact[k].last_metrics["loss/actor"] == whole[k].last_metrics["loss/actor"]
        assert resumed[k].returns == compact[k].returns[2:]
        assert resumed[k].last_metrics["loss/qvalue"] == compact[k].last_metrics["loss/qvalue"]


def test_rounding_without_a_compact_store_is_refused(tmp_path) -> None:
    with pytest.raises(ConfigError, match="algo.sampler.deviation_dtype='float32' is invalid"):
        validate(
            compose(tiny("oscar", "acrobot", tmp_path, "+algo.sampler.deviation_dtype=float32"))
        )
    for extra in ([], ["algo.model_in_state=false", "algo.imagined_buffer_size=500"]):
        cfg = compose(
            tiny("oscar", "acrobot", tmp_path, "+algo.sampler.deviation_dtype=float16", *extra)
        )
        with pytest.raises(ConfigError, match="it needs algo.model_in_state=true and algo.imag"):
            validate(cfg)
