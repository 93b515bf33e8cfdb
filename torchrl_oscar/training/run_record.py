"""A run's lifecycle and files, shared by the Dyna and DreamerV3 loops.

:func:`open_run_folders` holds the run's folders (one writer,
:func:`~torchrl_oscar.training.run_lock.hold_run_folders`) and, for a run Hydra launched, writes
Hydra's snapshot and the log there only once they are held. A :class:`SeedRecord` (a context
manager) is one seed's side of a run: its folder (``config.yaml``, ``results.csv``,
``run.json``, ``equations.txt``), its logger, its checkpoint and its counters; leaving it,
however the block ends, closes the files and finishes the logger's run.
:func:`resume_state` decides whether a run starts, continues or is already done;
:func:`stop_reason` whether a seed stops early (``stop_at_return``, ``stop_when_held``).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_oscar.results import (
    CONFIG_FILE,
    METADATA_FILE,
    ResultsWriter,
    RunMetadata,
    git_commit,
    held_for,
    read_metadata,
    write_text_atomically,
)
from torchrl_oscar.tasks import Task
from torchrl_oscar.training.checkpointing import (
    CheckpointSearch,
    RunCheckpoint,
    check_same_run,
    find_checkpoints,
    resume_requested,
    run_config,
)
from torchrl_oscar.training.config import ConfigError, model_kind
from torchrl_oscar.training.loggers import is_wandb, logger_state, make_logger
from torchrl_oscar.training.run_lock import hold_run_folders

__all__ = [
    "HYDRA_DIR",
    "Resume",
    "RunSummary",
    "SeedRecord",
    "close_logger",
    "open_run_folders",
    "resume_state",
    "run_metadata",
    "stop_reason",
]

#: where in a run folder the run writes Hydra's snapshot of each launch (``<time>/``)
HYDRA_DIR = ".hydra"

#: Hydra's default job log format (``hydra/job_logging/default.yaml``)
_HYDRA_LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"


@dataclass
class RunSummary:
    """What a loop returns per seed: where things are and the per-episode numbers."""

    run_dir: Path
    returns: list[float] = field(default_factory=list)
    first_losses: dict[str, float] = field(default_factory=dict)
    last_metrics: dict[str, float] = field(default_factory=dict)
    #: the signal (``"SIGTERM"``, ``"SIGINT"``) that stopped the run early, if any
    stopped_by: str | None = None
    #: why the run stopped before its last episode: ``"stop_at_return"`` or ``"held_goal"``
    #: (``stop_when_held``), ``None`` if it did not
    stop_reason: str | None = None


@dataclass(frozen=True)
class Resume:
    """A seed continuing from its newest intact checkpoint, as :func:`resume_state` found and
    verified it (once: the restore reads the same search)."""

    checkpoints: CheckpointSearch


def resume_state(cfg: DictConfig) -> Resume | Literal["done"] | None:
    """:class:`Resume`, ``"done"`` (a sweep rerun over a finished job) or ``None`` (fresh).

    The run folder's checkpoints are verified here, once
    (:func:`~torchrl_oscar.training.checkpointing.find_checkpoints`); nothing is written, and
    a missing folder is not created.

    Raises:
        ConfigError: a named resume without a checkpoint, a resume under other settings, or a
            fresh run into a folder that holds a run's checkpoint.
        DamagedCheckpointError: checkpoints exist, none of them intact.
    """
    run_dir = Path(str(cfg.run_dir))
    found = find_checkpoints(run_dir)
    if resume_requested(cfg.resume, run_dir, found=found):
        check_same_run(run_dir / CONFIG_FILE, cfg)
        saved_state = RunCheckpoint.saved_run_state(run_dir, found=found)
        stopped = saved_state.get("finished") and _stop_still_on(cfg, saved_state)
        if saved_state["episode"] >= cfg.episodes or stopped:
            done = f"all {saved_state['episode']} episodes done (episodes={cfg.episodes})"
            if stopped and saved_state["episode"] < cfg.episodes:
                reason = saved_state.get("stop_reason") or "stop_at_return"
                done = f"stopped after episode {saved_state['episode']} ({reason})"
            print(f"{run_dir}: {done}")
            return "done"
        return Resume(found)
    if found.path is not None:
        raise ConfigError(
            f"run_dir={str(run_dir)!r} already holds a run's checkpoint: continue it with "
            f"resume={run_dir} (or resume=auto), or choose another run_dir"
        )
    return None


def stop_reason(cfg: DictConfig, results: ResultsWriter, eval_return: float | None) -> str | None:
    """Why a seed stops after the episode ``results`` has just recorded, or ``None``:

    * ``"stop_at_return"``: its training or evaluation return reached ``stop_at_return``;
    * ``"held_goal"``: it has solved the task (a training or evaluation return reached the
      task's ``solved_return``) and its last ``stop_when_held`` training returns all reached
      ``held_return`` (default: ``solved_return``); ``run.json`` records it
      (:meth:`ResultsWriter.record_held_goal`), so the analysis can carry the run forward and
      mark it. Requiring the solve first keeps "episodes until solved" unbiased: a stopped
      seed can no longer solve.
    """
    best = max(results.returns[-1], -float("inf") if eval_return is None else eval_return)
    if cfg.stop_at_return is not None and best >= cfg.stop_at_return:
        return "stop_at_return"
    hold, solved = cfg.get("stop_when_held"), results.metadata.solved_return
    bar = solved if cfg.get("held_return") is None else cfg.held_return
    has_solved = solved is not None and results.best_return >= solved
    if has_solved and held_for(results.returns, hold, bar):
        results.record_held_goal(hold, bar, budget=int(cfg.episodes))
        return "held_goal"
    return None


def _stop_still_on(cfg: DictConfig, saved_state: dict) -> bool:
    """Whether the rule that stopped a finished run still holds in ``cfg`` (a rerun without it
    continues the run); checkpoints from before ``stop_when_held`` were stopped at a return."""
    if saved_state.get("stop_reason", "stop_at_return") == "held_goal":
        return cfg.get("stop_when_held") is not None
    return cfg.stop_at_return is not None


def run_metadata(
    cfg: DictConfig, task: Task, run_dir: Path, *, resumed_after: int | None
) -> RunMetadata:
    """What ``run.json`` records; a resume appends ``{after_episode, commit}`` to the run's."""
    commit = git_commit()
    if resumed_after is not None and (run_dir / METADATA_FILE).is_file():
        metadata = read_metadata(run_dir)
        metadata.resumes.append({"after_episode": resumed_after, "commit": commit})
        metadata.held_goal = None  # the run goes on; a later stop records itself again
        return metadata
    samples_models = model_kind(cfg) == "ensemble"  # only then is λ part of what the run is
    noise = OmegaConf.select(cfg, "env.noise") or {}
    train_ratio = OmegaConf.select(cfg, "algo.train_ratio")
    return RunMetadata(
        env=task.name,
        algo=cfg.algo.name,
        seed=int(cfg.seed),
        ball_scale=float(cfg.algo.ball.scale) if samples_models else None,
        commit=commit,
        solved_return=task.solved_return,
        noise_family=str(noise.get("family", "none")),
        noise_scale=float(noise.get("scale", 0.0)),
        train_ratio=None if train_ratio is None else float(train_ratio),
        precision=str(cfg.get("precision", "fp32")),
        comparison=str(cfg.get("comparison", "paper")),
    )


def close_logger(logger, *, failed: bool = False) -> None:
    """Flush and close the logger's backend (W&B writes its offline run at ``finish``; a run
    that ``failed`` is finished with exit code 1, so W&B marks it failed)."""
    experiment = getattr(logger, "experiment", None)
    finish = getattr(experiment, "finish", None)
    if callable(finish):
        if failed:
            try:
                finish(exit_code=1)
                return
            except TypeError:  # a backend whose finish takes no exit code
                pass
        finish()
        return
    close = getattr(experiment, "close", None)
    if callable(close):
        close()


@contextlib.contextmanager
def open_run_folders(cfg: DictConfig) -> Iterator[None]:
    """Hold the folders ``cfg`` trains into for the block
    (:func:`~torchrl_oscar.training.run_lock.hold_run_folders`: one writer); then, for a run
    Hydra launched (``oscar-train``, a sweep's job), write Hydra's snapshot into
    ``run_dir/.hydra/<time>/`` (``config.yaml``, ``hydra.yaml``, ``overrides.yaml``) and log
    into ``run_dir/<job name>.log`` (``train.log``, where Hydra's job logging has a file
    handler) until the block ends.

    Hydra itself writes nothing into ``run_dir`` (``conf/config.yaml``: ``hydra.run.dir: .``,
    ``hydra.output_subdir: null``, its file handler never opened), so a launch the lock
    refuses leaves a live run's folder byte for byte as it was, and a named resume of a
    folder that does not exist creates nothing (no lock is taken, nothing is written).

    Raises:
        RunFolderBusy: another process holds one of the folders.
    """
    with hold_run_folders(cfg) as locks:
        hydra = _hydra_app_config()
        if not locks or hydra is None:
            yield
            return
        run_dir = Path(str(cfg.run_dir))
        _write_hydra_snapshot(run_dir / HYDRA_DIR, cfg, hydra)
        with _job_log_file(run_dir, hydra.hydra):
            yield


def _hydra_app_config() -> DictConfig | None:
    """The running Hydra app's own config (``{"hydra": ...}``), ``None`` outside one (a run
    started from Python, e.g. ``run(compose(...))``)."""
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.instance().cfg if HydraConfig.initialized() else None


def _write_hydra_snapshot(folder: Path, cfg: DictConfig, hydra: DictConfig) -> Path:
    """What Hydra writes as ``output_subdir`` (the job's config, Hydra's config, the command
    line's overrides) into ``folder/<YYYYmmdd_HHMMSS>/``, a new folder per launch."""
    stamp = datetime.now().strftime("%Y%m%d_%H%M%S")
    target, n = folder / stamp, 1
    while target.exists():  # two launches within one second
        target, n = folder / f"{stamp}_{n}", n + 1
    target.mkdir(parents=True)
    job = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    files = {
        "config.yaml": job,
        "hydra.yaml": hydra,
        "overrides.yaml": OmegaConf.select(hydra, "hydra.overrides.task", default=[]),
    }
    for name, node in files.items():
        (target / name).write_text(OmegaConf.to_yaml(node), encoding="utf-8")
    return target


@contextlib.contextmanager
def _job_log_file(run_dir: Path, hydra: DictConfig) -> Iterator[None]:
    """Log the root logger's records into ``run_dir/<job name>.log`` (appended, Hydra's file
    handler's format) for the block, where Hydra's job logging declares a file handler."""
    handler_cfg = OmegaConf.select(hydra, "job_logging.handlers.file")
    if handler_cfg is None:  # a job logging without a file (hydra/job_logging=stdout, ...)
        yield
        return
    formatter = OmegaConf.select(hydra, "job_logging.handlers.file.formatter")
    fmt = _HYDRA_LOG_FORMAT
    if formatter is not None:
        fmt = OmegaConf.select(hydra, f"job_logging.formatters.{formatter}.format") or fmt
    name = OmegaConf.select(hydra, "job.name") or "train"
    handler = logging.FileHandler(run_dir / f"{name}.log", encoding="utf-8")
    handler.setFormatter(logging.Formatter(fmt))
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield
    finally:
        root.removeHandler(handler)
        handler.close()


class SeedRecord:
    """One seed's run folder, logger, checkpoint and counters (:attr:`state`, what the
    checkpoint holds besides the components), as a context manager.

    Entering restores the checkpoint (for a :class:`Resume`), writes ``config.yaml`` (or
    ``config_resumed.yaml``), opens ``results.csv`` / ``run.json`` and starts the logger's run.
    Leaving, however the block ends, closes the results file and finishes the logger's run
    (W&B: marked failed when the block raised); the rows of the finished episodes and the last
    checkpoint stay as they were written (a failed episode writes neither).

    Args:
        cfg: the seed's config (an int ``seed``).
        task: the task (for ``run.json``).
        checkpoint: builds the seed's :class:`RunCheckpoint` from ``run_dir=`` and
            ``run_state=`` (the counters it saves with the components).
        resume: :func:`resume_state`'s answer (a :class:`Resume` or ``None``).
        summary: the :class:`RunSummary` to fill.
        counters: further counters the loop keeps in :attr:`state` (and so in the checkpoint),
            with their starting values (the DreamerV3 loop: its ``updates``).

    Raises:
        TypeError: ``resume`` is neither a :class:`Resume` nor ``None``.
    """

    def __init__(
        self,
        cfg: DictConfig,
        task: Task,
        checkpoint,
        resume: Resume | None,
        summary: RunSummary,
        *,
        counters: dict[str, Any] | None = None,
    ) -> None:
        if resume is not None and not isinstance(resume, Resume):
            raise TypeError(f"resume must be a Resume or None, got {resume!r}")
        self.cfg, self.task, self.summary, self.resume = cfg, task, summary, resume
        self.run_dir = Path(str(cfg.run_dir))
        self.state: dict[str, Any] = {
            "episode": 0,
            "env_steps": 0,
            "wall_s": 0.0,
            "logger": {},
            "finished": False,
            **(counters or {}),
        }
        self.checkpoint: RunCheckpoint = checkpoint(run_dir=self.run_dir, run_state=self.state)
        self.results: ResultsWriter | None = None
        self.logger = None
        self.started = time.perf_counter()
        #: this seed has finished (solved, or all episodes done) and sits out the updates
        self.finished = False
        self._open = False

    def __enter__(self) -> SeedRecord:
        try:
            self._start()
        except BaseException:
            self.close(failed=True)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close(failed=exc_type is not None)

    def _start(self) -> None:
        cfg, run_dir, resume = self.cfg, self.run_dir, self.resume
        self._open = True
        resumed_after = None
        if resume is not None:
            # tensors load onto this run's device (a resume may change `device`, e.g. a GPU
            # run continued on a CPU machine); the RNG states are drawn again later
            device = torch.device(str(cfg.device))
            self.checkpoint.restore(found=resume.checkpoints, map_location=device)
            resumed_after = self.state["episode"]
        run_dir.mkdir(parents=True, exist_ok=True)
        name = "config_resumed.yaml" if resume else CONFIG_FILE
        OmegaConf.save(run_config(cfg), run_dir / name)
        metadata = run_metadata(cfg, self.task, run_dir, resumed_after=resumed_after)
        self.results = ResultsWriter(run_dir, metadata, resume_after=resumed_after)
        _keep_equations_up_to(run_dir, resumed_after)
        resume_step = self.state["env_steps"] if resume else None
        self.logger = make_logger(cfg, run_dir, resume_step=resume_step, saved=self.state["logger"])
        if self.logger is not None and not resume:
            self.logger.log_hparams(run_config(cfg))
        self.started = time.perf_counter() - self.state["wall_s"]

    @property
    def episode(self) -> int:
        """The next episode (0-based): episodes done so far."""
        return int(self.state["episode"])

    def write_equations(self, sindy, task: Task) -> None:
        """Append the fitted model's equations after this episode to ``equations.txt`` (and
        as a W&B table), its inputs named after the task's states and ``a0, a1, ...``."""
        observation_names = task.observation_names
        names = list(observation_names) + [f"a{i}" for i in range(task.action_dim)]
        sindy.input_names = names
        lines = sindy.equations(precision=4)
        env_steps, episode = self.state["env_steps"], self.episode
        with (self.run_dir / "equations.txt").open("a") as f:
            f.write(f"# episode {episode + 1}, env steps {env_steps}, fit {int(sindy.n_fits)}\n")
            f.write("\n".join(lines) + "\n\n")
        if is_wandb(self.logger):
            import wandb

            table = wandb.Table(columns=["episode", "state", "equation"])
            for name, line in zip(observation_names, lines, strict=True):
                table.add_data(episode + 1, name, line)
            self.logger.log_metrics({"model/equations": table}, step=env_steps)

    def finish_episode(self, length: int, metrics: dict, eval_return: float | None) -> None:
        """Write the results row and the logs of the episode just done; decide whether the seed
        stops; set what its checkpoint will hold."""
        if not self._open or self.results is None:
            raise RuntimeError(f"{self.run_dir}: SeedRecord.finish_episode outside its `with`")
        cfg, state = self.cfg, self.state
        state["episode"] += 1
        state["wall_s"] = time.perf_counter() - self.started
        episode_return = metrics["train/return"]
        self.results.write(
            {
                "episode": state["episode"],
                "env_steps": state["env_steps"],
                "return": episode_return,
                "length": length,
                "wall_s": round(state["wall_s"], 3),
                "eval_return": "" if eval_return is None else eval_return,
            }
        )
        if self.logger is not None:
            self.logger.log_metrics(metrics, step=state["env_steps"])
        summary = self.summary
        summary.returns.append(episode_return)
        summary.last_metrics = metrics
        if not summary.first_losses:
            summary.first_losses = {k: v for k, v in metrics.items() if k.startswith("loss/")}
        reason = stop_reason(cfg, self.results, eval_return)
        summary.stop_reason = reason
        self.finished = reason is not None or state["episode"] == cfg.episodes
        state["finished"] = reason is not None
        state["stop_reason"] = reason
        state["logger"] = logger_state(self.logger)

    def close(self, *, failed: bool = False) -> None:
        """Close the results file and finish the logger's run (``failed``: W&B marks it so);
        a second call does nothing."""
        if not self._open:
            return
        self._open = False
        try:
            if self.results is not None:
                self.results.close()
        finally:
            if self.logger is not None:
                close_logger(self.logger, failed=failed)


def _keep_equations_up_to(run_dir: Path, episode: int | None) -> None:
    """On resume, drop the ``equations.txt`` blocks written after the checkpoint (their
    episodes are about to be redone); a fresh run starts the file empty."""
    path = run_dir / "equations.txt"
    if episode is None or not path.is_file():
        path.unlink(missing_ok=True)
        return
    blocks = [b for b in path.read_text().split("\n\n") if b.strip()]
    kept = [b for b in blocks if int(b.split(",", 1)[0].removeprefix("# episode ")) <= episode]
    write_text_atomically(path, "".join(b + "\n\n" for b in kept))
