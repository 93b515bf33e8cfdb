"""What a run's checkpoint holds, and the adapters that make each part save and load.

:class:`RunCheckpoint` registers one seed's components in a TorchRL
:class:`~torchrl.checkpoint.Checkpoint`: the learner (its seed's slice, with its optimisers),
the model learner (``Components.model``, through its own ``state_dict`` / ``load_state_dict``,
so a model learner of one's own is checkpointed too), the sampler's generator
(:class:`GeneratorState`), the real envs' transition-noise generators, the replay buffers'
filled rows (:class:`ReplayBufferRows`), the run's counters and the global RNG states
(:class:`PortableRNGState`). A :class:`~torchrl.checkpoint.RunCheckpointer` saves them through
the sealed rotation and restores them, tensors onto the run's device (``map_location``), so a
checkpoint written on a GPU machine resumes on a CPU one and the other way round.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint, GlobalRNGState, RunCheckpointer
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import TensorStorage
from torchrl.data.replay_buffers.writers import RoundRobinWriter

from torchrl_oscar.training.checkpointing.rotation import (
    CHECKPOINT_DIR,
    CheckpointSearch,
    SealedRotation,
    find_checkpoints,
    remove_unfinished_saves,
    set_aside_damaged,
)
from torchrl_oscar.training.errors import ConfigError

__all__ = ["GeneratorState", "PortableRNGState", "ReplayBufferRows", "RunCheckpoint"]

_log = logging.getLogger(__name__)

#: the components checkpoints held the model learner's parts under before it saved itself
#: (``model``); read into the model learner when a checkpoint has no ``model``
_LEGACY_MODEL_PARTS = ("sindy", "ball")


class GeneratorState:
    """A ``torch.Generator`` as a checkpoint component whose state names no device.

    The state is the generator's bytes as a numpy array (TorchRL records a device for every
    tensor it saves, none for numpy). A CPU generator's state (Mersenne Twister, 5056 bytes)
    and a CUDA one's (Philox seed and offset, 16 bytes) differ in kind: loaded into a generator
    of the same kind, the stream continues exactly; into the other kind (a run resumed on
    another device), the generator is re-seeded from a digest of the saved state, with a
    warning: reproducible, but not the draws the saving device would have made. Checkpoints
    from before held the state as a tensor; they load the same way.

    Examples:
        >>> generator = torch.Generator().manual_seed(0)
        >>> saved = GeneratorState(generator).state_dict()
        >>> type(saved["state"]).__name__, saved["state"].dtype
        ('ndarray', dtype('uint8'))
        >>> first = torch.rand(2, generator=generator)
        >>> GeneratorState(generator).load_state_dict(saved)
        >>> torch.equal(torch.rand(2, generator=generator), first)
        True
    """

    def __init__(self, generator: torch.Generator) -> None:
        self.generator = generator

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"state": self.generator.get_state().numpy().copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        saved = state["state"]
        if isinstance(saved, torch.Tensor):  # checkpoints before this one: a (CPU) tensor
            saved = saved.cpu().numpy()
        saved = np.ascontiguousarray(saved, dtype=np.uint8)
        live = self.generator.get_state()
        if saved.size == live.numel():
            self.generator.set_state(torch.from_numpy(saved.copy()))
            return
        seed = int.from_bytes(hashlib.sha256(saved.tobytes()).digest()[:8], "little") >> 1
        self.generator.manual_seed(seed)
        _log.warning(
            "resume: a generator saved on another kind of device (a %d-byte state; this "
            "device's %s generator holds %d bytes) continues from a seed derived from the "
            "saved state: reproducible, but its draws differ from an uninterrupted run's",
            saved.size,
            self.generator.device.type,
            live.numel(),
        )


class PortableRNGState(GlobalRNGState):
    """TorchRL's global RNG states (Python, numpy, torch CPU and accelerators), restorable on a
    machine without the accelerators that saved them: the states of accelerators it lacks
    (CUDA, XPU, MPS; CUDA devices past the ones it has) are skipped with a warning. Saved like
    :class:`~torchrl.checkpoint.GlobalRNGState`, so older checkpoints load unchanged.

    Examples:
        >>> state = PortableRNGState().state_dict()
        >>> state["torch_cuda"] = [torch.zeros(16, dtype=torch.uint8)]  # as a GPU run saves
        >>> PortableRNGState().load_state_dict(state)  # no CUDA here: skipped, with a warning
    """

    def load_state_dict(self, state_dict: Any) -> None:
        state = dict(state_dict)
        have = {
            "torch_cuda": torch.cuda.device_count() if torch.cuda.is_available() else 0,
            "torch_xpu": _xpu_count(),
            "torch_mps": 1 if _mps_available() else 0,
        }
        for key, count in have.items():
            if key not in state:
                continue
            saved = state[key]
            n_saved = len(saved) if isinstance(saved, list | tuple) else 1
            if count == 0:
                del state[key]
            elif isinstance(saved, list | tuple) and n_saved > count:
                state[key] = list(saved)[:count]
            else:
                continue
            _log.warning(
                "resume: the checkpoint holds the RNG states of %d %s device(s), this machine "
                "has %d; the missing ones' states are skipped",
                n_saved,
                key.removeprefix("torch_"),
                count,
            )
        super().load_state_dict(state)


def _xpu_count() -> int:
    xpu = getattr(torch, "xpu", None)
    return xpu.device_count() if xpu is not None and xpu.is_available() else 0


def _mps_available() -> bool:
    mps = getattr(torch.backends, "mps", None)
    return mps is not None and mps.is_available()


class ReplayBufferRows:
    """A replay buffer as a checkpoint component that holds only its filled rows.

    TorchRL's own buffer dump writes the whole preallocated storage: 10^6 rows, 35 MB for one
    MountainCar seed's real buffer however little has been collected (half of a 71 MB
    checkpoint), too big to keep anywhere but the machine that ran it. This state is the
    buffer's ``len(storage)`` rows in storage order with its writer's and sampler's states
    (cursor, write count), so a restored buffer holds the same rows at the same indices and
    samples exactly as the saved one did. Rows are saved as stored (past the buffer's
    inverse transforms, e.g. :class:`~torchrl_oscar.envs.CompactModels`' compact models) with
    the transforms' own state, and written back to the storage as they are.

    Raises:
        TypeError: a buffer this cannot restore exactly (not a tensor storage with a
            round-robin writer).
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
        self.buffer = buffer

    def state_dict(self) -> dict[str, Any]:
        storage = self.buffer.storage
        state = {
            "length": len(storage),
            "rows": storage[: len(storage)].to_dict(),
            "writer": self.buffer.writer.state_dict(),
            "sampler": self.buffer.sampler.state_dict(),
        }
        if len(self.buffer.transform):
            state["transform"] = self.buffer.transform.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        rows = TensorDict(state["rows"], batch_size=[state["length"]])
        self.buffer.empty()
        if "transform" in state:
            self.buffer.transform.load_state_dict(state["transform"])
        # the rows as stored, past the transforms: storage indices 0 .. n - 1, in order
        self.buffer.sampler.extend(self.buffer.writer.extend(rows))
        self.buffer.writer.load_state_dict(state["writer"])
        self.buffer.sampler.load_state_dict(state["sampler"])


def _rows_name(buffer_name: str) -> str:
    """The component a buffer's filled rows are saved under (the bare name is the old dump)."""
    return f"{buffer_name}_rows"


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

    Raises:
        TypeError: ``components.model`` has no ``state_dict`` / ``load_state_dict``.
    """

    def __init__(
        self, run_dir: Path, components: Any, run_state: dict, *, every: int, keep_last: int = 2
    ) -> None:
        c = components
        # this seed's slice of the (possibly K-seed) learner: a single-seed run's state
        parts: dict[str, Any] = {"learner": c.learner.seed(c.slot)}
        if c.model is not None:
            missing = [m for m in ("state_dict", "load_state_dict") if not hasattr(c.model, m)]
            if missing:
                raise TypeError(
                    f"Components.model ({type(c.model).__name__}) has no {' / '.join(missing)}:"
                    " a model learner must expose its state to be checkpointed"
                )
            parts["model"] = c.model
        if c.sampler is not None:
            parts["sampler"] = GeneratorState(c.sampler.generator)
        buffers = {"real_buffer": c.real_buffer, "imagined_buffer": c.imagined_buffer}
        envs = (c.env, c.eval_env)
        self._setup(run_dir, parts, buffers, envs, run_state, every=every, keep_last=keep_last)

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
        self._model = parts.get("model")
        parts = {**parts, "run_state": run_state}
        for name, env in zip(("env_noise", "eval_env_noise"), envs, strict=False):
            if getattr(env, "transition_noise", None) is not None:
                parts[name] = env.transition_noise
        # saved as their filled rows (_rows_name); under the bare name (TorchRL's whole dump,
        # what checkpoints before ReplayBufferRows hold) restored, never saved (see save)
        parts.update({_rows_name(name): ReplayBufferRows(b) for name, b in buffers.items()})
        parts.update(buffers)
        self.checkpoint = Checkpoint(rng=PortableRNGState(), **parts)
        self._run_state = run_state
        self.run_dir = Path(run_dir)
        remove_unfinished_saves(self.run_dir / CHECKPOINT_DIR)
        optional = [*buffers, *map(_rows_name, buffers)]  # empty buffers are not saved
        if self._model is not None:
            optional.append("model")  # older checkpoints hold its parts (_LEGACY_MODEL_PARTS)
        self._runner = RunCheckpointer(
            self.checkpoint,
            directory=None,  # saves go through the sealed rotation below
            interval=int(every),
            optional=optional,
        )
        self._runner.rotation = SealedRotation(self.run_dir / CHECKPOINT_DIR, keep_last=keep_last)
        self.resumed = False

    def restore(self, *, found: CheckpointSearch | None = None, map_location: Any = None) -> bool:
        """Load the newest intact checkpoint into the components (the RNG states last), tensors
        onto ``map_location`` (the run's device; ``None``: where they were saved); ``False``
        when there is none.

        ``found``: the run folder's checkpoints as
        :func:`~torchrl_oscar.training.checkpointing.rotation.find_checkpoints` verified them
        (a resume verifies once); verified here when not given. A damaged newer checkpoint is
        set aside as ``<name>.damaged`` with a one-line warning naming the file and what is
        wrong.

        Raises:
            DamagedCheckpointError: checkpoints exist, none of them intact.
            ConfigError: the checkpoint holds no state for the run's model learner.
        """
        found = find_checkpoints(self.run_dir) if found is None else found
        path = found.path
        if path is None:
            self.resumed = False
            return False
        set_aside_damaged(found)
        if not found.intact.sealed:
            _log.warning(
                "resume: checkpoint %s has no integrity record (written before checkpoints "
                "held sizes and sha256); its files are present but could not be verified",
                path,
            )
        self._runner.resume_path = path
        self.resumed = self._runner.restore(map_location=map_location)
        if self.resumed and self._model is not None:
            self._restore_legacy_model(path, map_location)
        return self.resumed

    def _restore_legacy_model(self, path: Path, map_location: Any) -> None:
        """A checkpoint from before the model learner saved itself holds its SINDy model and
        ball as components of their own, and SINDy's input names in the run state."""
        saved = Checkpoint.manifest(path)["components"]
        if "model" in saved:
            return
        missing = [name for name in _LEGACY_MODEL_PARTS if name not in saved]
        if missing:
            raise ConfigError(
                f"resume: checkpoint {path} holds no state for the run's model learner "
                f"({type(self._model).__name__}): no 'model' component, nor the older "
                f"{', '.join(repr(m) for m in missing)} (it holds {', '.join(sorted(saved))})"
            )
        state = {
            name: Checkpoint.read_component(path, name, map_location=map_location)
            for name in _LEGACY_MODEL_PARTS
        }
        state["input_names"] = self._run_state.pop("sindy_input_names", None)
        self._model.load_state_dict(state)

    def restore_rng(self) -> None:
        """Load the checkpoint's global RNG states again: called once everything is built, so
        what building drew does not shift the continuation's random numbers."""
        self.checkpoint.load(self._runner.resume_path, components={"rng"})

    def save(self, episode: int, *, force: bool = False) -> Path | None:
        """Save (sealed) after ``episode`` when the period has passed (or ``force``, at the
        end); the oldest checkpoints past ``keep_last`` are pruned."""
        self._runner.exclude = frozenset(self._buffers) | {
            _rows_name(name) for name, buffer in self._buffers.items() if not len(buffer)
        }
        return self._runner.save(episode, force=force)

    @staticmethod
    def saved_run_state(run_dir: Path, *, found: CheckpointSearch | None = None) -> dict:
        """The counters of the newest intact checkpoint, read without building the run
        (``found``: the folder's checkpoints, already verified).

        Raises:
            FileNotFoundError: the run folder holds no checkpoint.
            DamagedCheckpointError: it holds checkpoints, none of them intact.
        """
        path = (find_checkpoints(run_dir) if found is None else found).path
        if path is None:
            raise FileNotFoundError(f"no checkpoint in {Path(run_dir) / CHECKPOINT_DIR}")
        return Checkpoint.read_component(path, "run_state")
