"""Metric loggers (TorchRL's CSV, TensorBoard, W&B) that a resumed run continues without
repeating a step.

Metrics are logged against real env steps. A run resumed from the checkpoint taken at env step
``n`` continues each backend at ``n``:

- CSV: the rows past ``n`` (written after the checkpoint, before the crash) are cut;
- TensorBoard: the new event file carries ``purge_step = n + 1``, so readers drop what the
  crashed process logged past ``n`` (:class:`ResumableTensorboardLogger`);
- W&B: the same run id, rewound to the W&B step of the checkpoint (``resume_from=
  "<id>?_step=<k>"``); offline runs carry the rewind point and the server applies it at sync.

Each W&B run also carries a group, a job type and tags (:func:`wandb_grouping`), so that a
workspace grouped by them averages the seeds of one method without hand-filtering.
"""

from __future__ import annotations

import inspect
import os
from pathlib import Path
from typing import Any

from hydra.types import RunMode
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import Logger
from torchrl.record.loggers.tensorboard import TensorboardLogger

from torchrl_oscar.config_files import flatten_config
from torchrl_oscar.results import write_text_atomically
from torchrl_oscar.training.config import model_kind

__all__ = [
    "ResumableTensorboardLogger",
    "is_wandb",
    "logger_state",
    "make_logger",
    "wandb_grouping",
]

#: the ``wandb.init`` arguments :func:`wandb_grouping` fills
WANDB_GROUPING = ("group", "job_type", "tags")


class ResumableTensorboardLogger(TensorboardLogger):
    """TorchRL's :class:`~torchrl.record.loggers.tensorboard.TensorboardLogger` with
    ``SummaryWriter``'s ``purge_step``: events at steps ``>= purge_step`` written by an earlier
    process are discarded by TensorBoard's readers.

    Args:
        exp_name: the experiment name (the folder below ``log_dir``).
        log_dir: where the event files go.
        purge_step: the first step this process logs again (``None``: a fresh run).
    """

    def __init__(
        self, exp_name: str, log_dir: str = "tb_logs", purge_step: int | None = None
    ) -> None:
        self.purge_step = purge_step
        super().__init__(exp_name=exp_name, log_dir=log_dir)

    def _create_experiment(self):
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(
            log_dir=os.path.join(self.log_dir, self.exp_name), purge_step=self.purge_step
        )

    def log_hparams(self, cfg: DictConfig | dict) -> None:
        """The config as TensorBoard hparams: dotted keys, and ``None`` or lists as text
        (``add_hparams`` takes scalars and strings only)."""
        if OmegaConf.is_config(cfg):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        flat = {
            key: value if isinstance(value, bool | int | float | str) else str(value)
            for key, value in flatten_config(cfg).items()
        }
        self.experiment.add_hparams(flat, metric_dict={}, run_name=".")


def _is(logger_target: str, name: str) -> bool:
    return logger_target.rsplit(".", 1)[-1] == name


def make_logger(
    cfg: DictConfig, run_dir: Path, *, resume_step: int | None = None, saved: dict | None = None
) -> Logger | None:
    """Instantiate ``cfg.logger`` (a TorchRL logger) writing into ``run_dir``; ``None`` if off.

    Args:
        cfg: the run config (``logger._target_`` names the class).
        run_dir: the run folder.
        resume_step: the env step of the checkpoint being resumed (``None``: a fresh run).
        saved: what :func:`logger_state` returned when that checkpoint was written.
    """
    target = OmegaConf.select(cfg, "logger._target_")
    if target is None:
        return None
    factory = instantiate(cfg.logger)
    params = inspect.signature(get_class(target).__init__).parameters
    dir_key = "log_dir" if "log_dir" in params else "save_dir"
    exp_name = f"{cfg.env.name}_{cfg.algo.name}_seed{cfg.seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    extra: dict[str, Any] = {}
    if _is(target, "WandbLogger"):
        extra["reinit"] = "create_new"  # K seeds in one process: one W&B run each
        # a resumed run keeps the grouping it started with; a key set in cfg.logger wins
        grouping = {**wandb_grouping(cfg), **_saved_grouping(saved)}
        extra.update((k, v) for k, v in grouping.items() if k not in cfg.logger)
    if _is(target, "CSVLogger"):
        # a fresh start over an earlier start's folder (resume=auto without a checkpoint)
        # rewrites results.csv: its scalars start empty too, or they would hold both starts
        _cut_csv_scalars(run_dir / exp_name / "scalars", 0 if resume_step is None else resume_step)
    elif resume_step is not None:
        if "purge_step" in params:
            extra["purge_step"] = resume_step + 1
        elif _is(target, "WandbLogger") and saved and saved.get("wandb_id"):
            extra.update(
                resume=None, resume_from=f"{saved['wandb_id']}?_step={saved['wandb_step']}"
            )
    return factory(exp_name=exp_name, **{dir_key: str(run_dir)}, **extra)


def _hydra_node(cfg: DictConfig) -> DictConfig | None:
    """Hydra's own config of the run: ``cfg.hydra`` (a composed config keeps it), else the
    running Hydra app's (``oscar-train``, in each job of a sweep); ``None`` outside Hydra."""
    node = cfg.get("hydra") if isinstance(cfg, DictConfig) else None
    if node is not None:
        return node
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.get() if HydraConfig.initialized() else None


def wandb_grouping(cfg: DictConfig) -> dict[str, Any]:
    """The W&B ``group``, ``job_type`` and ``tags`` of a run of ``cfg``.

    - ``group``: the experiment (``+experiment=<name>``), else the sweep (a multirun: the name
      of its folder, ``hydra.sweep.dir``), else ``<env>_<algo>``: the runs compared together;
    - ``job_type``: the algorithm, so the seeds of one method average within the group;
    - ``tags``: the env, the algorithm, ``lambda=<λ>`` where the algorithm samples models from
      the ball (OSCAR: λ is part of what the run is, as in ``run.json``), and the comparison
      (``paper`` or ``like_for_like``).

    Examples:
        >>> cfg = OmegaConf.create({"env": {"name": "acrobot"}, "algo": {"name": "sac"},
        ...                         "hydra": {"runtime": {"choices": {}}}})
        >>> wandb_grouping(cfg)
        {'group': 'acrobot_sac', 'job_type': 'sac', 'tags': ['acrobot', 'sac', 'paper']}
        >>> cfg.hydra.runtime.choices.experiment = "fig1b_acrobot_curves"
        >>> wandb_grouping(cfg)["group"]
        'fig1b_acrobot_curves'
    """
    env, algo = str(cfg.env.name), str(cfg.algo.name)
    group = f"{env}_{algo}"
    hydra = _hydra_node(cfg)
    if hydra is not None:
        experiment = OmegaConf.select(hydra, "runtime.choices.experiment")
        sweep_dir = OmegaConf.select(hydra, "sweep.dir")
        if experiment:
            group = str(experiment)
        elif OmegaConf.select(hydra, "mode") == RunMode.MULTIRUN and sweep_dir:
            group = Path(str(sweep_dir)).name
    tags = [env, algo]
    if model_kind(cfg) == "ensemble":
        tags.append(f"lambda={float(cfg.algo.ball.scale):g}")
    tags.append(str(cfg.get("comparison", "paper")))
    return {"group": group, "job_type": algo, "tags": tags}


def _saved_grouping(saved: dict | None) -> dict[str, Any]:
    """The grouping a checkpoint recorded (:func:`logger_state`); ``{}`` before it did."""
    return {key: saved[f"wandb_{key}"] for key in WANDB_GROUPING if f"wandb_{key}" in (saved or {})}


def is_wandb(logger: Logger | None) -> bool:
    """Whether ``logger`` is TorchRL's W&B logger (checked by name: wandb stays optional)."""
    return logger is not None and _is(type(logger).__name__, "WandbLogger")


def logger_state(logger: Logger | None) -> dict[str, Any]:
    """What a resumed run needs to continue ``logger``'s run: the W&B run id, its last step
    and its grouping (:func:`wandb_grouping`, kept by a resume whatever its command line)."""
    experiment = getattr(logger, "experiment", None)
    if not is_wandb(logger):
        return {}
    return {
        "wandb_id": experiment.id,
        "wandb_step": max(int(experiment.step) - 1, 0),
        "wandb_group": experiment.group,
        "wandb_job_type": experiment.job_type,
        "wandb_tags": list(experiment.tags),
    }


def _cut_csv_scalars(scalars_dir: Path, last_step: int) -> None:
    """Drop the rows logged past ``last_step`` from every ``<metric>.csv`` (``step,value``);
    a file left without rows goes (the logger makes it again when the metric is logged)."""
    for path in scalars_dir.rglob("*.csv"):
        lines = path.read_text().splitlines(keepends=True)
        kept = [line for line in lines if int(float(line.split(",", 1)[0])) <= last_step]
        if kept:
            write_text_atomically(path, "".join(kept))
        else:
            path.unlink()
