"""Training: configs, factories, the Dyna loop (OSCAR, SINDy-SAC, SAC), the DreamerV3 loop,
and :func:`run`, which picks the loop ``algo`` names."""

from omegaconf import DictConfig

from torchrl_oscar.training.config import (
    ALGO_NAMES,
    CONF_DIR,
    ConfigError,
    compose,
    model_kind,
    validate,
)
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
    """Train the run a composed config describes: :func:`run_dreamer` for DreamerV3's latent
    model (``algo.model=latent``), the Dyna loop (:func:`~torchrl_oscar.training.dyna.run`)
    for the others."""
    return run_dreamer(cfg) if model_kind(cfg) == "latent" else run_dyna(cfg)
