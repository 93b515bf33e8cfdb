"""Checkpoints and resume: what a run saves, where it is found again, and when it may continue.

The machinery is TorchRL's (:mod:`torchrl.checkpoint`); this package adds, one concept per
module:

* :mod:`~.integrity`: a save is *sealed* (every file's size and sha256, and the manifest's
  own, in its ``manifest.json``) and verified before anything is loaded
  (:func:`verify_checkpoint`);
* :mod:`~.rotation`: the run's ``checkpoints/`` folder: sealed saves published with one rename,
  the last two kept; the newest intact one found (:func:`latest_checkpoint`); a damaged one
  (a file cut short, changed or missing, as an interrupted copy of a run folder leaves) set
  aside as ``checkpoint-<episode>.damaged`` with a one-line warning, the newest damaged one
  kept for inspection and older ones pruned; with none intact, :class:`DamagedCheckpointError`
  (a :class:`~torchrl_oscar.training.errors.ConfigError`: ``oscar-train`` prints one line and
  exits 2). A checkpoint from before integrity records resumes after a check that its files
  are present, with a warning that it could not be verified;
* :mod:`~.components`: what a checkpoint holds (:class:`RunCheckpoint`: the learner, the model
  learner's own state, the sampler's generator, the replay buffers' filled rows, the counters,
  the RNG states), loaded onto the run's device;
* :mod:`~.compatibility`: *whether* a run may continue: ``resume=<run_dir>`` needs a checkpoint
  there, ``resume=auto`` continues only where one exists (:func:`resume_requested`), and a
  resumed run may not change what the run is (:func:`check_same_run`).
"""

from __future__ import annotations

from torchrl_oscar.training.checkpointing.compatibility import (
    ADDED_KEYS,
    RESUMABLE_CHANGES,
    check_same_run,
    resume_requested,
    run_config,
)
from torchrl_oscar.training.checkpointing.components import (
    GeneratorState,
    PortableRNGState,
    ReplayBufferRows,
    RunCheckpoint,
)
from torchrl_oscar.training.checkpointing.integrity import (
    INTEGRITY_KEY,
    CheckpointCheck,
    seal_checkpoint,
    verify_checkpoint,
)
from torchrl_oscar.training.checkpointing.rotation import (
    CHECKPOINT_DIR,
    CheckpointSearch,
    DamagedCheckpointError,
    SealedRotation,
    find_checkpoints,
    latest_checkpoint,
)

__all__ = [
    "ADDED_KEYS",
    "CHECKPOINT_DIR",
    "INTEGRITY_KEY",
    "RESUMABLE_CHANGES",
    "CheckpointCheck",
    "CheckpointSearch",
    "DamagedCheckpointError",
    "GeneratorState",
    "PortableRNGState",
    "ReplayBufferRows",
    "RunCheckpoint",
    "SealedRotation",
    "check_same_run",
    "find_checkpoints",
    "latest_checkpoint",
    "resume_requested",
    "run_config",
    "seal_checkpoint",
    "verify_checkpoint",
]
