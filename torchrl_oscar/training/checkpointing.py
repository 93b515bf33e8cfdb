"""Checkpoints and resume: what a run saves, where it is found again, and when it may continue.

The machinery is TorchRL's (:mod:`torchrl.checkpoint`): a :class:`~torchrl.checkpoint.Checkpoint`
of the run's components (SAC learner with its optimisers, SINDy, the ball, the sampler's
generator, the real envs' transition-noise generators, the replay buffers' filled rows
(:class:`ReplayBufferRows`), the counters, :class:`~torchrl.checkpoint.GlobalRNGState`),
restored by a :class:`~torchrl.checkpoint.RunCheckpointer` from ``<run_dir>/checkpoints/``.

A save is *sealed*: TorchRL writes it into a hidden folder, then its ``manifest.json`` gets an
``integrity`` record (every file's size and sha256, and the sha256 of the manifest itself) and
the folder is published with one rename. The last two complete checkpoints are kept. Before
anything is loaded the newest one is verified against its record; a damaged one (a file cut
short, changed or missing, as an interrupted copy of a run folder leaves) is set aside as
``checkpoint-<episode>.damaged`` with a one-line warning naming what is wrong, and the run
continues from the previous intact one; with none intact, :class:`DamagedCheckpointError`
(a :class:`ConfigError`: ``oscar-train`` prints one line and exits 2). A checkpoint from before
integrity records (no ``integrity`` in its manifest) is resumed after a check that its files
are present, with a warning that it could not be verified.

On top of it, this module decides *whether* a run may continue: ``resume=<run_dir>`` needs a
checkpoint there, ``resume=auto`` continues only where one exists, and a resumed run may not
change what the run is (:func:`check_same_run`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import uuid
import warnings
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.checkpoint import (
    Checkpoint,
    CheckpointError,
    CheckpointOptions,
    CheckpointRotation,
    GlobalRNGState,
    RunCheckpointer,
)
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage
from torchrl.data.replay_buffers.writers import RoundRobinWriter

from torchrl_oscar.config_files import flatten_config
from torchrl_oscar.training.config import MODEL_KINDS, ConfigError

__all__ = [
    "CHECKPOINT_DIR",
    "INTEGRITY_KEY",
    "RESUMABLE_CHANGES",
    "CheckpointCheck",
    "DamagedCheckpointError",
    "ReplayBufferRows",
    "RunCheckpoint",
    "check_same_run",
    "latest_checkpoint",
    "resume_requested",
    "verify_checkpoint",
]

_log = logging.getLogger(__name__)

#: the rotation folder inside a run folder
CHECKPOINT_DIR = "checkpoints"

#: the manifest's key for the sizes and checksums of a sealed checkpoint
INTEGRITY_KEY = "integrity"

_MANIFEST = "manifest.json"
_PUBLISHED = re.compile(r"checkpoint-(\d+)")  # what TorchRL's rotation names a directory save

#: Keys added to the run config after runs were made, with the value that reproduces how
#: those runs trained: a run config without them resumes if the new config keeps that value
#: (a callable computes the value from the saved config's flat keys).
ADDED_KEYS: dict[str, Any] = {
    "algo.model": lambda saved: MODEL_KINDS.get(saved.get("algo.name")),
    "algo.loss.name": "sac",
    "algo.loss.stacked": True,
    "comparison": "paper",
    "env.task._target_": "torchrl_oscar.tasks.get_task",
    "env.task.name": lambda saved: saved.get("env.name"),
    "env.make._target_": "torchrl_oscar.envs.make_env",
    "env.make._partial_": True,
    "env.make.name": lambda saved: saved.get("env.name"),
}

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


class DamagedCheckpointError(ConfigError):
    """A run folder holds checkpoints but none intact: the message names the newest one and
    what is wrong with its files (``oscar-train`` prints it on one line and exits 2)."""


@dataclass(frozen=True)
class CheckpointCheck:
    """What :func:`verify_checkpoint` found.

    Attributes:
        path: the checkpoint folder.
        problem: what is wrong (the file and how), ``None`` when it is intact.
        sealed: whether its manifest holds an integrity record (sizes and sha256 of every
            file); a checkpoint written before them is checked only for its files' presence.
    """

    path: Path
    problem: str | None
    sealed: bool

    @property
    def intact(self) -> bool:
        return self.problem is None


def _sha256(path: Path) -> str:
    with path.open("rb") as file:
        return hashlib.file_digest(file, "sha256").hexdigest()


def _manifest_digest(manifest: Mapping[str, Any]) -> str:
    """The sha256 of a manifest's canonical JSON, its own digest left out."""
    body = dict(manifest)
    body[INTEGRITY_KEY] = {
        k: v for k, v in manifest[INTEGRITY_KEY].items() if k != "manifest_sha256"
    }
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _seal(folder: Path) -> None:
    """Record every file's size and sha256 (and the manifest's own sha256) in ``folder``'s
    manifest; ``folder`` is an unpublished save."""
    manifest_file = folder / _MANIFEST
    manifest = json.loads(manifest_file.read_text(encoding="utf-8"))
    files = {
        file.relative_to(folder).as_posix(): {"size": file.stat().st_size, "sha256": _sha256(file)}
        for file in sorted(folder.rglob("*"))
        if file.is_file() and file != manifest_file
    }
    manifest[INTEGRITY_KEY] = {"algorithm": "sha256", "files": files}
    manifest[INTEGRITY_KEY]["manifest_sha256"] = _manifest_digest(manifest)
    manifest_file.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", "utf-8")


def verify_checkpoint(path: Path | str) -> CheckpointCheck:
    """Check a checkpoint folder against its manifest's integrity record, reading every file.

    A sealed checkpoint is intact when its manifest matches its own sha256 and every file it
    records is there with the recorded size and sha256. A checkpoint from before integrity
    records is accepted when TorchRL reads its manifest and every file that lists is present.

    Examples:
        >>> import tempfile
        >>> from torchrl.checkpoint import Checkpoint
        >>> with tempfile.TemporaryDirectory() as tmpdir:
        ...     path = Checkpoint(value={"step": 1}).save(f"{tmpdir}/checkpoint-000000000001")
        ...     check = verify_checkpoint(path)
        >>> check.intact, check.sealed
        (True, False)
    """
    path = Path(path)

    def damaged(problem: str, sealed: bool = True) -> CheckpointCheck:
        return CheckpointCheck(path, problem, sealed)

    try:
        manifest = json.loads((path / _MANIFEST).read_bytes())
    except FileNotFoundError:
        return damaged(f"{_MANIFEST} is missing", sealed=False)
    except (OSError, ValueError) as error:  # undecodable bytes or JSON
        return damaged(f"{_MANIFEST} is unreadable ({type(error).__name__})", sealed=False)
    record = manifest.get(INTEGRITY_KEY) if isinstance(manifest, dict) else None
    if record is None:
        try:
            Checkpoint.manifest(path)
        except (CheckpointError, OSError, TypeError, ValueError) as error:
            return damaged(f"{_MANIFEST}: {error}", sealed=False)
        for component in manifest["components"].values():
            for name in component["files"]:
                if not (path / component["path"] / name).is_file():
                    return damaged(f"{component['path']}/{name} is missing", sealed=False)
        return CheckpointCheck(path, None, sealed=False)
    try:
        if _manifest_digest(manifest) != record["manifest_sha256"]:
            return damaged(f"{_MANIFEST} does not match its recorded sha256")
        files: dict[str, dict] = record["files"]
        for name, expected in files.items():  # sizes first: cheap, and says "cut short"
            file = path / name
            if not file.is_file():
                return damaged(f"{name} is missing")
            size = file.stat().st_size
            if size != expected["size"]:
                return damaged(
                    f"{name} holds {size} bytes, the manifest records {expected['size']}"
                )
        for name, expected in files.items():
            if _sha256(path / name) != expected["sha256"]:
                return damaged(f"{name} does not match its recorded sha256")
    except (KeyError, TypeError, AttributeError):
        return damaged(f"{_MANIFEST} holds a malformed {INTEGRITY_KEY} record")
    return CheckpointCheck(path, None, sealed=True)


def _published(directory: Path) -> list[Path]:
    """The published checkpoint folders of a rotation directory, oldest first (by episode)."""
    if not directory.is_dir():
        return []
    found = [
        (int(match[1]), path)
        for path in directory.iterdir()
        if (match := _PUBLISHED.fullmatch(path.name)) and path.is_dir()
    ]
    return [path for _, path in sorted(found)]


def _newest_intact(run_dir: Path | str) -> tuple[CheckpointCheck | None, list[CheckpointCheck]]:
    """The newest intact checkpoint of a run folder (``None`` if there is none) and the damaged
    ones newer than it, newest first."""
    damaged = []
    for path in reversed(_published(Path(run_dir) / CHECKPOINT_DIR)):
        check = verify_checkpoint(path)
        if check.intact:
            return check, damaged
        damaged.append(check)
    return None, damaged


def _no_intact_checkpoint(damaged: list[CheckpointCheck]) -> DamagedCheckpointError:
    newest, *older = damaged
    also = "".join(f"; {c.path.name}: {c.problem}" for c in older)
    return DamagedCheckpointError(
        f"resume: checkpoint {newest.path} is damaged ({newest.problem}){also}; no intact "
        f"checkpoint is left in {newest.path.parent} (restore the run folder from a copy, or "
        "start the run afresh in another run_dir)"
    )


def _remove_unfinished_saves(directory: Path) -> None:
    """Delete what a killed save left behind (its hidden ``.checkpoint-*`` folders: TorchRL's
    stage, an unsealed save, a backup or a delete; ``..checkpoint-*``: TorchRL's stage of an
    unsealed save); published checkpoints are never hidden."""
    for debris in directory.glob(".*checkpoint-*"):
        shutil.rmtree(debris, ignore_errors=True)


def latest_checkpoint(run_dir: Path | str) -> Path | None:
    """The newest intact checkpoint of a run folder (each candidate verified, newest first),
    or ``None`` when it holds none.

    Raises:
        DamagedCheckpointError: it holds checkpoints, none of them intact.
    """
    check, damaged = _newest_intact(run_dir)
    if check is None and damaged:
        raise _no_intact_checkpoint(damaged)
    return None if check is None else check.path


class _SealedRotation(CheckpointRotation):
    """TorchRL's rotation, with each save sealed (:func:`_seal`) before it is published."""

    def save(
        self,
        checkpoint: Checkpoint,
        *,
        step: int,
        metadata: Mapping[str, Any] | None = None,
        components: Collection[str] | None = None,
        component_options: Mapping[str, CheckpointOptions] | None = None,
    ) -> Path:
        self._validate_step(step)
        self.directory.mkdir(parents=True, exist_ok=True)
        destination = self._checkpoint_path(step, "directory")
        unsealed = self.directory / f".{destination.name}.unsealed-{uuid.uuid4().hex}"
        backup = self.directory / f".{destination.name}.backup-{uuid.uuid4().hex}"
        try:
            checkpoint.save(
                unsealed,
                components=components,
                component_options=component_options,
                format="directory",
                metadata=metadata,
            )
            _seal(unsealed)
            if destination.exists():  # a save of the same episode again
                os.replace(destination, backup)
            os.replace(unsealed, destination)
        finally:
            for debris in (unsealed, backup):
                shutil.rmtree(debris, ignore_errors=True)
        self.prune()
        return destination


class RunCheckpoint:
    """The checkpoint of one run: registers its components and saves / restores them.

    Args:
        run_dir: the run folder (checkpoints go to ``run_dir/checkpoints``).
        components: the run's objects (:class:`torchrl_oscar.training.factories.Components`).
        run_state: a JSON-compatible dict (counters, the logger's run id, ...) restored in
            place.
        every: episodes between scheduled saves.
        keep_last: complete checkpoints kept. Two: a save is published before the oldest is
            pruned, so a kill at any moment leaves a complete one, and a damaged newest one
            leaves the previous one to fall back to.
    """

    def __init__(
        self, run_dir: Path, components: Any, run_state: dict, *, every: int, keep_last: int = 2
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
        keep_last: int = 2,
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
        self._runner = RunCheckpointer(
            self.checkpoint,
            directory=None,  # saves go through the sealed rotation below
            interval=int(every),
            # an empty buffer is not saved; an old checkpoint holds the bare names
            optional=(*buffers, *map(_rows_name, buffers)),
        )
        self._runner.rotation = _SealedRotation(self.run_dir / CHECKPOINT_DIR, keep_last=keep_last)
        self.resumed = False

    def restore(self, *, map_location: Any = None) -> bool:
        """Verify, then load the newest intact checkpoint into the components (the RNG states
        last); ``False`` when there is none.

        A damaged newer checkpoint is set aside as ``<name>.damaged`` with a one-line warning
        naming the file and what is wrong.

        Raises:
            DamagedCheckpointError: checkpoints exist, none of them intact.
        """
        check, damaged = _newest_intact(self.run_dir)
        if check is None:
            if damaged:
                raise _no_intact_checkpoint(damaged)
            self.resumed = False
            return False
        for bad in damaged:
            aside = bad.path.with_name(f"{bad.path.name}.damaged")
            if aside.exists():
                aside = aside.with_name(f"{aside.name}-{uuid.uuid4().hex[:8]}")
            os.replace(bad.path, aside)
            _log.warning(
                "resume: checkpoint %s is damaged (%s); set aside as %s, resuming from %s",
                bad.path,
                bad.problem,
                aside.name,
                check.path.name,
            )
        if not check.sealed:
            _log.warning(
                "resume: checkpoint %s has no integrity record (written before checkpoints "
                "held sizes and sha256); its files are present but could not be verified",
                check.path,
            )
        self._runner.resume_path = check.path
        self.resumed = self._runner.restore(map_location=map_location)
        if self.resumed and self._sindy is not None:  # the column names SINDy was fitted with
            self._sindy.input_names = self._run_state["sindy_input_names"]
        return self.resumed

    def restore_rng(self) -> None:
        """Load the checkpoint's global RNG states again: called once everything is built, so
        what building drew does not shift the continuation's random numbers."""
        self.checkpoint.load(self._runner.resume_path, components={"rng"})

    def save(self, episode: int, *, force: bool = False) -> Path | None:
        """Save (sealed) after ``episode`` when the period has passed (or ``force``, at the
        end); the oldest checkpoints past ``keep_last`` are pruned."""
        if self._sindy is not None:
            self._run_state["sindy_input_names"] = self._sindy.input_names
        self._runner.exclude = frozenset(self._buffers) | {
            _rows_name(name) for name, buffer in self._buffers.items() if not len(buffer)
        }
        return self._runner.save(episode, force=force)

    @staticmethod
    def saved_run_state(run_dir: Path) -> dict:
        """The counters of the newest intact checkpoint, read without building the run.

        Raises:
            FileNotFoundError: the run folder holds no checkpoint.
            DamagedCheckpointError: it holds checkpoints, none of them intact.
        """
        path = latest_checkpoint(run_dir)
        if path is None:
            raise FileNotFoundError(f"no checkpoint in {Path(run_dir) / CHECKPOINT_DIR}")
        return Checkpoint.read_component(path, "run_state")


def resume_requested(resume: str | None, run_dir: Path) -> bool:
    """Whether this run continues ``run_dir`` from its newest intact checkpoint.

    ``resume=<run_dir>`` (then ``run_dir`` is that folder) must hold a checkpoint;
    ``resume=auto`` continues only where one exists, so a sweep with fixed job folders
    (``conf/experiment``) rerun with the same command picks up every job where it stopped.

    Raises:
        ConfigError: a named run folder holds no complete checkpoint.
        DamagedCheckpointError: the run folder holds checkpoints, none of them intact.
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
    # a run from before a key was added trained as its ADDED_KEYS value says
    added = {k: v(before) if callable(v) else v for k, v in ADDED_KEYS.items() if k in now}
    before = {**added, **before}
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
