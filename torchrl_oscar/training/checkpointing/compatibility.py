"""Whether a run may continue: a resume needs a checkpoint, and may not change what the run is.

``resume=<run_dir>`` needs a checkpoint there, ``resume=auto`` continues only where one exists
(:func:`resume_requested`); a resumed run may change only :data:`RESUMABLE_CHANGES`
(:func:`check_same_run`), and a key added to the config after a run was made reads, for that
run, as the value it trained with, and a renamed key under its old name
(:mod:`torchrl_oscar.config_history`).
"""

from __future__ import annotations

import warnings
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_oscar.config_files import flatten_config
from torchrl_oscar.config_history import ADDED_KEYS, saved_value
from torchrl_oscar.training.checkpointing.rotation import (
    CHECKPOINT_DIR,
    CheckpointSearch,
    find_checkpoints,
)
from torchrl_oscar.training.config import ConfigError

__all__ = ["ADDED_KEYS", "RESUMABLE_CHANGES", "check_same_run", "resume_requested", "run_config"]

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


def resume_requested(
    resume: str | None, run_dir: Path, *, found: CheckpointSearch | None = None
) -> bool:
    """Whether this run continues ``run_dir`` from its newest intact checkpoint.

    ``resume=<run_dir>`` (then ``run_dir`` is that folder) must hold a checkpoint;
    ``resume=auto`` continues only where one exists, so a sweep with fixed job folders
    (``conf/experiment``) rerun with the same command picks up every job where it stopped.
    ``found``: the folder's checkpoints as :func:`~.rotation.find_checkpoints` verified them
    (verified here when not given).

    Raises:
        ConfigError: a named run folder holds no complete checkpoint.
        DamagedCheckpointError: the run folder holds checkpoints, none of them intact.
    """
    if resume is None:
        return False
    found = find_checkpoints(run_dir) if found is None else found
    has_one = found.path is not None
    if str(resume) == "auto":
        if not has_one and (run_dir / "results.csv").is_file():
            warnings.warn(
                f"resume=auto: {run_dir} has results.csv but no checkpoint; starting it afresh",
                stacklevel=2,
            )
        return has_one
    if not has_one:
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
    before = {**_as_now(before, now), **_loss_node_keys(before, now)}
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


def _as_now(before: dict, now: dict) -> dict:
    """A saved flat config read as ``now``'s keys: a key renamed since under its new name
    (:data:`~torchrl_oscar.config_history.RENAMED_KEYS`), a key added since at the value the
    run trained with (:data:`~torchrl_oscar.config_history.ADDED_KEYS`)."""
    out = dict(before)
    for key in now:
        if key in before:
            continue
        found, value, read_from = saved_value(key, before)
        if found:
            if read_from:  # renamed: the old key is gone now
                del out[read_from]
            out[key] = value
    return out


def _loss_node_keys(before: dict, now: dict) -> dict:
    """A run from before ``algo.loss`` was a loss node (no ``algo.loss.module``) that ran the
    stacked SAC learner trained as the ``algo/loss=sac`` node says: its new keys take their
    values now (any other loss of that time, TD3, had keys of its own and is compared as is)."""
    if any(k.startswith("algo.loss.module.") for k in before):
        return {}
    stacked = before.get("algo.loss.name", "sac") == "sac" and before.get("algo.loss.stacked", True)
    same = now.get("algo.loss.name") == "sac" and now.get("algo.loss.stacked") is True
    if not (stacked and same):
        return {}
    return {k: v for k, v in now.items() if k.startswith("algo.loss.") and k not in before}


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
