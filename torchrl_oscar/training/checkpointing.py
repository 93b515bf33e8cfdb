"""Checkpoints and resume: what a run saves, where it is found again, and when it may continue.

The machinery is TorchRL's (:mod:`torchrl.checkpoint`): a :class:`~torchrl.checkpoint.Checkpoint`
of the run's components (SAC learner with its optimisers, SINDy, the ball, the sampler's
generator, the real envs' transition-noise generators, the replay buffers' filled rows
(:class:`ReplayBufferRows`), the counters, :class:`~torchrl.checkpoint.GlobalRNGState`),
saved by a :class:`~torchrl.checkpoint.RunCheckpointer` into ``<run_dir>/checkpoints/``. Each
save is staged in a hidden folder and published with one rename, and the previous checkpoint is
kept, so a kill at any moment leaves a whole checkpoint to resume from. On top of it, this module
decides *whether* a run may continue: ``resume=<run_dir>`` needs a checkpoint there,
``resume=auto`` continues only where one exists, and a resumed run may not change what the run
is (:func:`check_same_run`).
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState, RunCheckpointer
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage
from torchrl.data.replay_buffers.writers import RoundRobinWriter

from torchrl_oscar.training.config import ConfigError, flatten_config

__all__ = [
    "CHECKPOINT_DIR",
    "RESUMABLE_CHANGES",
    "ReplayBufferRows",
    "RunCheckpoint",
    "check_same_run",
    "latest_checkpoint",
    "resume_requested",
]

#: the rotation folder inside a run folder
CHECKPOINT_DIR = "checkpoints"

#: What a resumed run may change: its length, where and how it reports, and its speed knobs.
RESUMABLE_CHANGES = (
    "episodes",
    "resume",
    "run_dir",
    "progress",
    "checkpoint_every",
    "threads",
    "device",
    "logger",
    "stop_at_return",
    "stop_when_held",
    "held_return",
    "compile",
)


class _GeneratorState:
    """A ``torch.Generator`` as a checkpoint component (``state_dict`` / ``load_state_dict``)."""

    def __init__(self, generator: torch.Generator) -> None:
        self.generator = generator

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"state": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.generator.set_state(state["state"].cpu())


class ReplayBufferRows:
    """A replay buffer as a checkpoint component that holds only its filled rows.

    TorchRL's own buffer dump writes the whole preallocated storage: 10^6 rows, 35 MB for one
    MountainCar seed's real buffer however little has been collected (half of a 71 MB
    checkpoint), too big to keep anywhere but the machine that ran it. This state is the
    buffer's ``len(storage)`` rows in storage order with its writer's and sampler's states
    (cursor, write count), so a restored buffer holds the same rows at the same indices and
    samples exactly as the saved one did.

    Raises:
        TypeError: a buffer this cannot restore exactly (not a tensor storage with a
            round-robin writer, or with transforms, whose state it does not hold).
    """

    def __init__(self, buffer: ReplayBuffer) -> None:
        if not isinstance(buffer.storage, TensorStorage):
            raise TypeError(
                f"ReplayBufferRows needs a TensorStorage, got {type(buffer.storage).__name__}"
            )
        if not isinstance(buffer.writer, RoundRobinWriter):
            raise TypeError(
                f"ReplayBufferRows needs a RoundRobinWriter, got {type(buffer.writer).__name__}"
            )
        if len(buffer.transform):
            raise TypeError("ReplayBufferRows does not save a buffer's transforms; it has some")
        self.buffer = buffer

    def state_dict(self) -> dict[str, Any]:
        storage = self.buffer.storage
        return {
            "length": len(storage),
            "rows": storage[: len(storage)].to_dict(),
            "writer": self.buffer.writer.state_dict(),
            "sampler": self.buffer.sampler.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        rows = TensorDict(state["rows"], batch_size=[state["length"]])
        self.buffer.empty()
        self.buffer.extend(rows)  # into an empty buffer: storage indices 0 .. n - 1, in order
        self.buffer.writer.load_state_dict(state["writer"])
        self.buffer.sampler.load_state_dict(state["sampler"])


def _rows_name(buffer_name: str) -> str:
    """The component a buffer's filled rows are saved under (the bare name is the old dump)."""
    return f"{buffer_name}_rows"


def _remove_unfinished_saves(directory: Path) -> None:
    """Delete what a killed save left behind (TorchRL's hidden ``.checkpoint-*`` stage, backup
    and delete folders); published checkpoints are never hidden."""
    for debris in directory.glob(".checkpoint-*"):
        shutil.rmtree(debris, ignore_errors=True)


def latest_checkpoint(run_dir: Path | str) -> Path | None:
    """The newest complete checkpoint of a run folder, or ``None``."""
    return CheckpointRotation(Path(run_dir) / CHECKPOINT_DIR, keep_last=1).latest()


class RunCheckpoint:
    """The checkpoint of one run: registers its components and saves / restores them.

    Args:
        run_dir: the run folder (checkpoints go to ``run_dir/checkpoints``).
        components: the run's objects (:class:`torchrl_oscar.training.factories.Components`).
        run_state: a JSON-compatible dict (counters, the logger's run id, ...) restored in
            place.
        every: episodes between scheduled saves.
        keep_last: complete checkpoints kept. One is enough: a save is published before the
            older one is pruned, so a kill at any moment leaves a complete one.
    """

    def __init__(
        self, run_dir: Path, components: Any, run_state: dict, *, every: int, keep_last: int = 1
    ) -> None:
        c = components
        # this seed's slice of the (possibly K-seed) learner: a single-seed run's state
        parts: dict[str, Any] = {"learner": c.learner.seed(c.slot)}
        if c.sindy is not None:
            parts.update(sindy=c.sindy, ball=c.ball, sampler=_GeneratorState(c.sampler.generator))
        buffers = {"real_buffer": c.real_buffer, "imagined_buffer": c.imagined_buffer}
        envs = (c.env, c.eval_env)
        self._setup(run_dir, parts, buffers, envs, run_state, every=every, keep_last=keep_last)
        self._sindy = c.sindy

    @classmethod
    def of_parts(
        cls,
        run_dir: Path,
        parts: dict[str, Any],
        run_state: dict,
        *,
        buffers: dict[str, Any] | None = None,
        envs: tuple[Any, Any] | None = None,
        every: int,
        keep_last: int = 1,
    ) -> RunCheckpoint:
        """The checkpoint of a run made of other parts (objects with ``state_dict`` /
        ``load_state_dict``; ``buffers``: replay buffers, not saved while empty; ``envs``: the
        real and evaluation envs, whose transition-noise generators are saved), e.g. the
        DreamerV3 loop's."""
        self = cls.__new__(cls)
        self._setup(
            run_dir, parts, buffers or {}, envs or (), run_state, every=every, keep_last=keep_last
        )
        self._sindy = None
        return self

    def _setup(
        self,
        run_dir: Path,
        parts: dict[str, Any],
        buffers: dict[str, Any],
        envs: tuple[Any, ...],
        run_state: dict,
        *,
        every: int,
        keep_last: int,
    ) -> None:
        buffers = {name: buffer for name, buffer in buffers.items() if buffer is not None}
        self._buffers = buffers
        parts = {**parts, "run_state": run_state}
        for name, env in zip(("env_noise", "eval_env_noise"), envs, strict=False):
            if getattr(env, "transition_noise", None) is not None:
                parts[name] = env.transition_noise
        # saved as their filled rows (_rows_name); under the bare name (TorchRL's whole dump,
        # what checkpoints before ReplayBufferRows hold) restored, never saved (see save)
        parts.update({_rows_name(name): ReplayBufferRows(b) for name, b in buffers.items()})
        parts.update(buffers)
        self.checkpoint = Checkpoint(rng=GlobalRNGState(), **parts)
        self._run_state = run_state
        self.run_dir = Path(run_dir)
        _remove_unfinished_saves(self.run_dir / CHECKPOINT_DIR)
        latest = latest_checkpoint(self.run_dir)
        self._runner = RunCheckpointer(
            self.checkpoint,
            directory=self.run_dir / CHECKPOINT_DIR,
            interval=int(every),
            keep_last=keep_last,
            # an empty buffer is not saved; an old checkpoint holds the bare names
            optional=(*buffers, *map(_rows_name, buffers)),
            resume_path=latest,
        )
        self.resumed = False

    def restore(self, *, map_location: Any = None) -> bool:
        """Load the newest checkpoint into the components (the RNG states last); ``False``
        when there is none."""
        self.resumed = self._runner.restore(map_location=map_location)
        if self.resumed and self._sindy is not None:  # the column names SINDy was fitted with
            self._sindy.input_names = self._run_state["sindy_input_names"]
        return self.resumed

    def restore_rng(self) -> None:
        """Load the checkpoint's global RNG states again: called once everything is built, so
        what building drew does not shift the continuation's random numbers."""
        self.checkpoint.load(self._runner.resume_path, components={"rng"})

    def save(self, episode: int, *, force: bool = False) -> Path | None:
        """Save after ``episode`` when the period has passed (or ``force``, at the end)."""
        if self._sindy is not None:
            self._run_state["sindy_input_names"] = self._sindy.input_names
        self._runner.exclude = frozenset(self._buffers) | {
            _rows_name(name) for name, buffer in self._buffers.items() if not len(buffer)
        }
        return self._runner.save(episode, force=force)

    @staticmethod
    def saved_run_state(run_dir: Path) -> dict:
        """The counters of the newest checkpoint, read without building the run."""
        path = latest_checkpoint(run_dir)
        if path is None:
            raise FileNotFoundError(f"no checkpoint in {Path(run_dir) / CHECKPOINT_DIR}")
        return Checkpoint.read_component(path, "run_state")


def resume_requested(resume: str | None, run_dir: Path) -> bool:
    """Whether this run continues ``run_dir`` from its newest checkpoint.

    ``resume=<run_dir>`` (then ``run_dir`` is that folder) must hold a checkpoint;
    ``resume=auto`` continues only where one exists, so a sweep with fixed job folders
    (``conf/experiment``) rerun with the same command picks up every job where it stopped.

    Raises:
        ConfigError: a named run folder holds no complete checkpoint.
    """
    if resume is None:
        return False
    found = latest_checkpoint(run_dir) is not None
    if str(resume) == "auto":
        if not found and (run_dir / "results.csv").is_file():
            warnings.warn(
                f"resume=auto: {run_dir} has results.csv but no checkpoint; starting it afresh",
                stacklevel=2,
            )
        return found
    if not found:
        raise ConfigError(
            f"resume={str(resume)!r} is invalid: it must be a run folder holding a complete "
            f"checkpoint under {CHECKPOINT_DIR}/ (written every checkpoint_every episodes and "
            "at the end of a run)"
        )
    return True


def check_same_run(saved_config: Path, cfg: DictConfig) -> None:
    """Refuse to continue a run under different settings (its results would mix two runs).

    Raises:
        ConfigError: names every changed key with its old and new value.
    """
    if not saved_config.is_file():
        return  # a run from before config.yaml was written: nothing to compare
    before = flatten_config(OmegaConf.to_container(OmegaConf.load(saved_config)))
    now = flatten_config(OmegaConf.to_container(run_config(cfg)))
    changed = [
        f"{key}: {before.get(key, '<absent>')!r} -> {now.get(key, '<absent>')!r}"
        for key in sorted(set(before) | set(now))
        if before.get(key) != now.get(key) and key.split(".")[0] not in RESUMABLE_CHANGES
    ]
    if changed:
        raise ConfigError(
            f"resume: {saved_config.parent} was trained with other settings ({'; '.join(changed)});"
            f" a resumed run may change only {', '.join(RESUMABLE_CHANGES)}"
        )


def run_config(cfg: DictConfig) -> DictConfig:
    """The resolved run config without Hydra's own node (resolved on ``cfg`` itself, so
    ``${now:}`` in ``run_dir`` keeps the value this run uses)."""
    resolved = {}
    for key in cfg:
        if key == "hydra":
            continue
        node = cfg[key]
        resolved[key] = (
            OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
        )
    return OmegaConf.create(resolved)
