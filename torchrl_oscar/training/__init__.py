"""Training: configs, factories, the Dyna loop (OSCAR, SINDy-SAC, SAC), the DreamerV3 loop,
and :func:`run`, which picks the loop ``algo`` names."""

from omegaconf import DictConfig

from torchrl_oscar.training.config import ALGO_NAMES, CONF_DIR, ConfigError, compose, validate
from torchrl_oscar.training.dreamer_loop import run_dreamer
from torchrl_oscar.training.dyna import run as run_dyna
from torchrl_oscar.training.run_record import RunSummary

__all__ = [
    "ALGO_NAMES",
    "CONF_DIR",
    "ConfigError",
    "RunSummary",
    "compose",
    "run",
    "run_dreamer",
    "run_dyna",
    "validate",
]


def run(cfg: DictConfig) -> RunSummary | list[RunSummary]:
    """Train the run a composed config describes: :func:`run_dreamer` for ``algo=dreamerv3``,
    the Dyna loop (:func:`~torchrl_oscar.training.dyna.run`) for the others."""
    return run_dreamer(cfg) if cfg.algo.name == "dreamerv3" else run_dyna(cfg)
