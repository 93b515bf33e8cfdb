"""A run's checkpoint folder, ``<run_dir>/checkpoints/``: sealed saves, the newest intact one,
damaged ones set aside.

Saves go through :class:`SealedRotation`, TorchRL's :class:`~torchrl.checkpoint.CheckpointRotation`
with each save sealed (:func:`~.integrity.seal_checkpoint`) before it is published with one
rename; the last two complete checkpoints are kept. :func:`find_checkpoints` verifies the
published checkpoints newest first until one is intact; a damaged newer one is set aside by
:func:`set_aside_damaged` as ``checkpoint-<episode>.damaged`` (only the newest damaged one is
kept, for inspection; older ones are pruned like old checkpoints).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torchrl.checkpoint import Checkpoint, CheckpointOptions, CheckpointRotation

from torchrl_oscar.training.checkpointing.integrity import (
    CheckpointCheck,
    seal_checkpoint,
    verify_checkpoint,
)
from torchrl_oscar.training.errors import ConfigError

__all__ = [
    "CHECKPOINT_DIR",
    "CheckpointSearch",
    "DamagedCheckpointError",
    "SealedRotation",
    "find_checkpoints",
    "latest_checkpoint",
    "prune_damaged",
    "published_checkpoints",
    "remove_unfinished_saves",
    "set_aside_damaged",
]

_log = logging.getLogger(__name__)

#: the rotation folder inside a run folder
CHECKPOINT_DIR = "checkpoints"

#: the name TorchRL's rotation gives a directory save of a step (``checkpoint-000000000012``;
#: pinned by tests/test_checkpoint_parts.py against ``CheckpointRotation.save``)
_PUBLISHED = re.compile(r"checkpoint-(\d+)")
#: a damaged checkpoint set aside: ``checkpoint-<step>.damaged`` (``-<hex>`` if one existed)
_DAMAGED = re.compile(r"checkpoint-(\d+)\.damaged(-[0-9a-f]+)?")


class DamagedCheckpointError(ConfigError):
    """A run folder holds checkpoints but none intact: the message names the newest one and
    what is wrong with its files (``oscar-train`` prints it on one line and exits 2)."""


def published_checkpoints(directory: Path) -> list[Path]:
    """The published checkpoint folders of a rotation directory, oldest first (by step),
    readable or not (TorchRL's ``CheckpointRotation.checkpoints`` skips those whose manifest
    it cannot read; here those are damaged ones to report)."""
    if not directory.is_dir():
        return []
    found = [
        (int(match[1]), path)
        for path in directory.iterdir()
        if (match := _PUBLISHED.fullmatch(path.name)) and path.is_dir()
    ]
    return [path for _, path in sorted(found)]


@dataclass(frozen=True)
class CheckpointSearch:
    """A run folder's checkpoints as :func:`find_checkpoints` verified them.

    Attributes:
        intact: the newest intact checkpoint, ``None`` when there is none.
        damaged: the damaged checkpoints newer than it, newest first.
    """

    intact: CheckpointCheck | None
    damaged: tuple[CheckpointCheck, ...] = field(default=())

    @property
    def path(self) -> Path | None:
        """The newest intact checkpoint's folder (``None``: none).

        Raises:
            DamagedCheckpointError: checkpoints exist, none of them intact.
        """
        if self.intact is None and self.damaged:
            newest, *older = self.damaged
            also = "".join(f"; {c.path.name}: {c.problem}" for c in older)
            raise DamagedCheckpointError(
                f"resume: checkpoint {newest.path} is damaged ({newest.problem}){also}; no "
                f"intact checkpoint is left in {newest.path.parent} (restore the run folder "
                "from a copy, or start the run afresh in another run_dir)"
            )
        return None if self.intact is None else self.intact.path


def find_checkpoints(run_dir: Path | str) -> CheckpointSearch:
    """Verify a run folder's published checkpoints newest first, until one is intact (each
    file of it read once: a resume needs no second verification)."""
    damaged = []
    for path in reversed(published_checkpoints(Path(run_dir) / CHECKPOINT_DIR)):
        check = verify_checkpoint(path)
        if check.intact:
            return CheckpointSearch(check, tuple(damaged))
        damaged.append(check)
    return CheckpointSearch(None, tuple(damaged))


def latest_checkpoint(run_dir: Path | str) -> Path | None:
    """The newest intact checkpoint of a run folder (each candidate verified, newest first),
    or ``None`` when it holds none.

    Raises:
        DamagedCheckpointError: it holds checkpoints, none of them intact.
    """
    return find_checkpoints(run_dir).path


def set_aside_damaged(search: CheckpointSearch) -> None:
    """Set the newest damaged checkpoint of ``search`` aside as ``<name>.damaged`` (for a
    look), delete the older damaged ones, prune what was set aside before
    (:func:`prune_damaged`), and warn once per damaged checkpoint, naming the file and what is
    wrong. Nothing happens without damage, or without an intact checkpoint to resume from."""
    if not search.damaged or search.intact is None:
        return
    newest, *older = search.damaged
    resuming = search.intact.path.name
    aside = newest.path.with_name(f"{newest.path.name}.damaged")
    if aside.exists():  # the same step damaged again
        aside = aside.with_name(f"{aside.name}-{uuid.uuid4().hex[:8]}")
    os.replace(newest.path, aside)
    _log.warning(
        "resume: checkpoint %s is damaged (%s); set aside as %s, resuming from %s",
        newest.path,
        newest.problem,
        aside.name,
        resuming,
    )
    for bad in older:  # pruned at once: only the newest damaged one is kept
        shutil.rmtree(bad.path, ignore_errors=True)
        _log.warning(
            "resume: checkpoint %s is damaged (%s); removed (a newer damaged one is kept), "
            "resuming from %s",
            bad.path,
            bad.problem,
            resuming,
        )
    prune_damaged(newest.path.parent)


def prune_damaged(directory: Path, keep: int = 1) -> list[Path]:
    """Delete the damaged checkpoints set aside in a rotation directory but the newest
    ``keep`` (by step, then by when they were written), as old checkpoints are pruned.
    Returns the deleted folders."""
    if not directory.is_dir():
        return []
    found = [
        ((int(match[1]), path.stat().st_mtime_ns, path.name), path)
        for path in directory.iterdir()
        if (match := _DAMAGED.fullmatch(path.name)) and path.is_dir()
    ]
    doomed = [path for _, path in sorted(found)[: max(len(found) - keep, 0)]]
    for path in doomed:
        shutil.rmtree(path, ignore_errors=True)
        _log.info("checkpoints: pruned %s (a newer damaged checkpoint is kept)", path.name)
    return doomed


def remove_unfinished_saves(directory: Path) -> None:
    """Delete what a killed save left behind (its hidden ``.checkpoint-*`` folders: our stage,
    TorchRL's stage inside it, a backup or a delete; ``..checkpoint-*``: TorchRL's stage of an
    unsealed save); published checkpoints are never hidden."""
    for debris in directory.glob(".*checkpoint-*"):
        shutil.rmtree(debris, ignore_errors=True)


class SealedRotation(CheckpointRotation):
    """TorchRL's rotation, with each save sealed before it is published.

    The save is made by TorchRL's own rotation (its public ``save``: the step's checks and the
    folder's name) into a hidden stage folder; it is sealed there and published into
    :attr:`directory` with one rename, so a kill at any moment leaves either the previous
    checkpoints or the new, complete one. Then the oldest past ``keep_last`` are pruned.
    """

    def save(
        self,
        checkpoint: Checkpoint,
        *,
        step: int,
        metadata: Mapping[str, Any] | None = None,
        components: Collection[str] | None = None,
        component_options: Mapping[str, CheckpointOptions] | None = None,
    ) -> Path:
        if checkpoint.format != "directory":
            raise ValueError(
                f"SealedRotation seals folders: checkpoint.format={checkpoint.format!r} must "
                "be 'directory'"
            )
        self.directory.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".checkpoint-stage-", dir=self.directory))
        backup = None
        try:
            unsealed = CheckpointRotation(stage, keep_last=1, prefix=self.prefix).save(
                checkpoint,
                step=step,
                metadata=metadata,
                components=components,
                component_options=component_options,
            )
            seal_checkpoint(unsealed)
            destination = self.directory / unsealed.name
            if destination.exists():  # a save of the same step again
                backup = self.directory / f".{destination.name}.backup-{uuid.uuid4().hex}"
                os.replace(destination, backup)
            os.replace(unsealed, destination)
        finally:
            for debris in (stage, backup):
                if debris is not None:
                    shutil.rmtree(debris, ignore_errors=True)
        self.prune()
        return destination

    def prune(self) -> tuple[Path, ...]:
        """TorchRL's retention (the newest ``keep_last``), and the damaged checkpoints set
        aside but the newest (:func:`prune_damaged`)."""
        return (*super().prune(), *prune_damaged(self.directory))
