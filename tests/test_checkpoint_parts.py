"""The checkpoint's parts, with real TorchRL checkpoints on disk (no training): device-free
generator states, RNG states from a machine with accelerators, the loader's ``map_location``,
the sealed rotation's use of TorchRL's public rotation, and damaged checkpoints pruned."""

from __future__ import annotations

import json
import logging
import random
from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState

from torchrl_oscar.training.checkpointing import (
    CHECKPOINT_DIR,
    GeneratorState,
    PortableRNGState,
    RunCheckpoint,
    SealedRotation,
    find_checkpoints,
    seal_checkpoint,
    verify_checkpoint,
)
from torchrl_oscar.training.checkpointing.rotation import published_checkpoints

#: a CUDA (Philox) generator's state: its seed and offset, 16 bytes
CUDA_STATE_BYTES = 16


def _schemas(checkpoint: Path) -> dict[str, str]:
    """Each component's ``state.json`` (TorchRL's state-dict schema), by component folder."""
    return {p.parent.name: p.read_text() for p in checkpoint.glob("components/*/state.json")}


def as_if_saved_on(checkpoint: Path, device: str, *, skip: tuple[str, ...] = ("rng",)) -> None:
    """Rewrite a CPU checkpoint as one written on ``device``: TorchRL records each tensor's
    device in the component's ``state.json`` and moves it there on load unless given a
    ``map_location``. The global RNG states (``skip``) are CPU tensors on any machine. The
    checkpoint is sealed again, as its writer would have sealed it."""
    for schema in checkpoint.glob("components/*/state.json"):
        if any(schema.parent.name.endswith(f"-{name}") for name in skip):
            continue
        schema.write_text(schema.read_text().replace('"device":"cpu"', f'"device":"{device}"'))
    seal_checkpoint(checkpoint)


# ------------------------------------------------------------------- generator states
def test_a_stored_generator_state_names_no_device_and_continues_the_stream(tmp_path) -> None:
    generator = torch.Generator().manual_seed(7)
    torch.rand(3, generator=generator)
    path = Checkpoint(sampler=GeneratorState(generator)).save(tmp_path / "checkpoint")
    (schema,) = _schemas(path).values()
    assert "device" not in schema  # a numpy array: TorchRL records no device for it
    expected = torch.rand(5, generator=generator)
    restored = torch.Generator().manual_seed(0)
    Checkpoint(sampler=GeneratorState(restored)).load(path, map_location="cpu")
    assert torch.equal(torch.rand(5, generator=restored), expected)


def test_a_generator_state_of_another_device_kind_reseeds_reproducibly(caplog) -> None:
    saved = {"state": np.arange(CUDA_STATE_BYTES, dtype=np.uint8)}  # what a CUDA run saves
    draws = []
    for _ in range(2):
        generator = torch.Generator().manual_seed(0)
        with caplog.at_level(logging.WARNING):
            GeneratorState(generator).load_state_dict(saved)
        draws.append(torch.rand(4, generator=generator))
    assert torch.equal(draws[0], draws[1])
    assert not torch.equal(draws[0], torch.rand(4, generator=torch.Generator().manual_seed(0)))
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2 and "saved on another kind of device (a 16-byte state" in warnings[0]


def test_a_generator_state_saved_as_a_tensor_before_still_loads_exactly() -> None:
    generator = torch.Generator().manual_seed(3)
    legacy = {"state": generator.get_state()}  # checkpoints before this one held the tensor
    expected = torch.rand(4, generator=generator)
    restored = torch.Generator().manual_seed(0)
    GeneratorState(restored).load_state_dict(legacy)
    assert torch.equal(torch.rand(4, generator=restored), expected)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without CUDA")
def test_rng_states_saved_with_cuda_load_without_it_and_restore_the_rest(caplog) -> None:
    random.seed(1)
    np.random.seed(1)
    torch.manual_seed(1)
    state = GlobalRNGState().state_dict()
    state["torch_cuda"] = [torch.zeros(CUDA_STATE_BYTES, dtype=torch.uint8)]  # a GPU run's
    expected = (random.random(), float(np.random.rand()), float(torch.rand(())))
    with pytest.raises(RuntimeError, match="CUDA is unavailable"):
        GlobalRNGState().load_state_dict(state)  # TorchRL's own refuses it here
    with caplog.at_level(logging.WARNING):
        PortableRNGState().load_state_dict(state)
    assert (random.random(), float(np.random.rand()), float(torch.rand(()))) == expected
    (warning,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert "RNG states of 1 cuda device(s), this machine has 0" in warning


# ------------------------------------------------------------------------ map_location
class _Weights(torch.nn.Module):
    """A part whose loads are recorded: the devices of the tensors it was given."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = torch.nn.Linear(3, 2)
        self.loaded_on: list[torch.device] = []

    def load_state_dict(self, state, *args, **kwargs):
        self.loaded_on += [t.device for t in state.values()]
        return super().load_state_dict(state, *args, **kwargs)


def _run_checkpoint(run_dir: Path, part: torch.nn.Module, *, keep_last: int = 2) -> RunCheckpoint:
    return RunCheckpoint.of_parts(
        run_dir, {"weights": part}, {"episode": 0}, every=1, keep_last=keep_last
    )


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without CUDA")
def test_restore_loads_onto_the_map_location_a_checkpoint_written_on_a_gpu(tmp_path) -> None:
    saved = _Weights()
    _run_checkpoint(tmp_path, saved).save(1, force=True)
    (path,) = published_checkpoints(tmp_path / CHECKPOINT_DIR)
    as_if_saved_on(path, "cuda:0")
    assert verify_checkpoint(path).intact
    (weights,) = [text for name, text in _schemas(path).items() if name.endswith("-weights")]
    assert '"device":"cuda:0"' in weights
    with pytest.raises((RuntimeError, AssertionError), match="CUDA|cuda"):
        _run_checkpoint(tmp_path, _Weights()).restore()  # as saved: onto a GPU there is not
    live = _Weights()
    assert _run_checkpoint(tmp_path, live).restore(map_location=torch.device("cpu"))
    assert live.loaded_on and set(live.loaded_on) == {torch.device("cpu")}
    assert torch.equal(live.linear.weight, saved.linear.weight)


# -------------------------------------------------------------------- sealed rotation
def test_the_sealed_rotation_names_and_lists_saves_as_torchrls_public_rotation(tmp_path) -> None:
    checkpoint = Checkpoint(value={"step": 12})
    plain = CheckpointRotation(tmp_path / "plain", keep_last=2).save(checkpoint, step=12)
    sealed_rotation = SealedRotation(tmp_path / "sealed", keep_last=2)
    sealed = sealed_rotation.save(checkpoint, step=12)
    assert sealed.name == plain.name == "checkpoint-000000000012"  # what _PUBLISHED matches
    assert verify_checkpoint(sealed).sealed and verify_checkpoint(sealed).intact
    for step in (13, 14):
        sealed_rotation.save(checkpoint, step=step)
    assert sealed_rotation.checkpoints() == tuple(published_checkpoints(tmp_path / "sealed"))
    assert sorted(p.name for p in (tmp_path / "sealed").iterdir()) == [
        "checkpoint-000000000013",
        "checkpoint-000000000014",
    ]  # pruned to two, nothing hidden left behind
    with pytest.raises(ValueError, match="step must be non-negative"):
        sealed_rotation.save(checkpoint, step=-1)  # TorchRL's own check
    with pytest.raises(ValueError, match="format='archive' must be 'directory'"):
        sealed_rotation.save(Checkpoint(format="archive", value={"step": 1}), step=15)


# ------------------------------------------------------------------ damaged checkpoints
def _damage(checkpoint: Path) -> None:
    """Cut the part's largest file short, as an interrupted copy does."""
    victim = max(checkpoint.rglob("*.memmap"), key=lambda p: p.stat().st_size)
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])


def _names(run_dir: Path) -> list[str]:
    return sorted(p.name for p in (run_dir / CHECKPOINT_DIR).iterdir())


def test_damaged_checkpoints_are_pruned_to_the_newest_one(tmp_path, caplog) -> None:
    part = _Weights()
    run = _run_checkpoint(tmp_path, part, keep_last=3)
    for episode in (1, 2, 3):
        run.save(episode, force=True)
    checkpoints = tmp_path / CHECKPOINT_DIR
    _damage(checkpoints / "checkpoint-000000000002")
    _damage(checkpoints / "checkpoint-000000000003")
    with caplog.at_level(logging.WARNING):
        assert _run_checkpoint(tmp_path, _Weights(), keep_last=3).restore()
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2 and "set aside as checkpoint-000000000003.damaged" in warnings[0]
    assert "removed (a newer damaged one is kept)" in warnings[1]
    assert _names(tmp_path) == ["checkpoint-000000000001", "checkpoint-000000000003.damaged"]
    # resumed from 1: it goes on, and a later damage replaces the one kept for inspection
    run = _run_checkpoint(tmp_path, _Weights(), keep_last=3)
    assert run.restore()
    for episode in (2, 3, 4):
        run.save(episode, force=True)
    _damage(checkpoints / "checkpoint-000000000004")
    assert _run_checkpoint(tmp_path, _Weights(), keep_last=3).restore()
    assert _names(tmp_path) == [
        "checkpoint-000000000002",
        "checkpoint-000000000003",
        "checkpoint-000000000004.damaged",
    ]


def test_older_damaged_folders_are_pruned_by_the_rotation(tmp_path) -> None:
    """Folders set aside before pruning existed (several, some with a suffix) go at the
    next save, but the newest."""
    run = _run_checkpoint(tmp_path, _Weights())
    run.save(1, force=True)
    checkpoints = tmp_path / CHECKPOINT_DIR
    for name in ("checkpoint-000000000005.damaged", "checkpoint-000000000007.damaged-0123abcd"):
        Checkpoint(value={"step": 0}).save(checkpoints / name)
    run.save(2, force=True)
    assert _names(tmp_path) == [
        "checkpoint-000000000001",
        "checkpoint-000000000002",
        "checkpoint-000000000007.damaged-0123abcd",
    ]


def test_restore_given_the_search_verifies_nothing_again(tmp_path, monkeypatch) -> None:
    import torchrl_oscar.training.checkpointing.integrity as integrity

    _run_checkpoint(tmp_path, _Weights()).save(1, force=True)
    found = find_checkpoints(tmp_path)
    assert found.intact is not None and found.intact.sealed
    hashed: list[Path] = []
    original = integrity._sha256
    monkeypatch.setattr(integrity, "_sha256", lambda p: hashed.append(p) or original(p))
    assert _run_checkpoint(tmp_path, _Weights()).restore(found=found)
    assert hashed == []
    manifest = json.loads((found.path / "manifest.json").read_text())
    assert manifest["integrity"]["algorithm"] == "sha256"
