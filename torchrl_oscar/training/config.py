"""Composing and validating run configs (Hydra + OmegaConf).

The configs live in the repository's top-level ``conf/`` folder. :func:`compose` builds the
same config as the command line would (for tests, notebooks and the ``examples``), and
:func:`validate` rejects bad values before any training starts, naming the key, the value and
what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_oscar.tasks import TASK_NAMES

__all__ = ["ALGO_NAMES", "CONF_DIR", "ConfigError", "compose", "validate"]

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
ALGO_NAMES = ("oscar", "sindy_sac", "sac")
MODEL_KINDS = {"oscar": "ensemble", "sindy_sac": "center", "sac": "none"}


def _run_dir_or_default(resume, default):
    # ``resume=auto`` (sweeps) keeps the configured folder; a named run is continued in place.
    return default if resume is None or str(resume) == "auto" else resume


if not OmegaConf.has_resolver("oscar_run_dir"):
    # ``run_dir`` defaults to a fresh folder, or to the run being resumed.
    OmegaConf.register_new_resolver("oscar_run_dir", _run_dir_or_default)


class ConfigError(ValueError):
    """A config value that cannot run: the message names the key, the value and the rule."""


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """The config the command line ``oscar-train <overrides>`` would run (``hydra.*`` kept).

    Examples:
        >>> cfg = compose(["env=swingup", "algo.ball.scale=0.3"])
        >>> cfg.env.name, cfg.algo.ball.scale, cfg.algo.imagined_batch
        ('swingup', 0.3, 256)
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name, overrides=list(overrides), return_hydra_config=True)


def _fail(key: str, value: object, rule: str) -> None:
    raise ConfigError(f"{key}={value!r} is invalid: {rule}")


def _positive_int(cfg: DictConfig, key: str, *, allow_zero: bool = False) -> None:
    value = OmegaConf.select(cfg, key)
    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        _fail(key, value, "must be an integer " + (">= 0" if allow_zero else ">= 1"))


def _positive_float(cfg: DictConfig, key: str, *, allow_zero: bool = False) -> None:
    value = OmegaConf.select(cfg, key)
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        _fail(key, value, "must be a finite number " + (">= 0" if allow_zero else "> 0"))


def validate(cfg: DictConfig) -> None:
    """Check a composed run config; raise :class:`ConfigError` on the first bad value."""
    if cfg.env.name not in TASK_NAMES:
        _fail("env.name", cfg.env.name, f"allowed: {', '.join(TASK_NAMES)}")
    if cfg.algo.name not in ALGO_NAMES:
        _fail("algo.name", cfg.algo.name, f"allowed: {', '.join(ALGO_NAMES)}")
    expected_model = MODEL_KINDS[cfg.algo.name]
    if cfg.algo.model != expected_model:
        _fail("algo.model", cfg.algo.model, f"algo {cfg.algo.name} uses {expected_model!r}")
    if cfg.algo.model_in_state and cfg.algo.model == "none":
        _fail("algo.model_in_state", True, "needs a model (algo oscar or sindy_sac)")
    _positive_int(cfg, "episodes")
    _positive_int(cfg, "threads")
    _positive_int(cfg, "checkpoint_every")
    if cfg.env.max_steps is not None:
        _positive_int(cfg, "env.max_steps")
    _positive_int(cfg, "algo.warmup_episodes", allow_zero=cfg.algo.model == "none")
    _positive_int(cfg, "algo.eval_every")
    _positive_int(cfg, "algo.eval_episodes", allow_zero=True)
    _positive_int(cfg, "algo.batch_size")
    _positive_int(cfg, "algo.real_buffer_size")
    _positive_int(cfg, "algo.updates_per_real_step", allow_zero=True)
    if cfg.algo.model != "none":
        _positive_int(cfg, "algo.imagined_batch")
        _positive_float(cfg, "algo.ball.scale", allow_zero=True)
        _positive_float(cfg, "algo.ball.ridge")
        fixed, per_step = cfg.algo.imagined_steps, cfg.algo.imagined_steps_per_real_step
        if (fixed is None) == (per_step is None):
            _fail(
                "algo.imagined_steps",
                fixed,
                "set exactly one of algo.imagined_steps and algo.imagined_steps_per_real_step "
                f"(got {fixed!r} and {per_step!r})",
            )
        if fixed is not None:
            _positive_int(cfg, "algo.imagined_steps", allow_zero=True)
        else:
            _positive_float(cfg, "algo.imagined_steps_per_real_step")
        if cfg.algo.model_env.resample not in ("step", "episode"):
            _fail("algo.model_env.resample", cfg.algo.model_env.resample, "allowed: step, episode")
    if cfg.algo.model == "center":
        _positive_int(cfg, "algo.imagined_buffer_size")
    for key in ("actor_lr", "critic_lr", "alpha_lr", "alpha_init"):
        _positive_float(cfg, f"algo.sac.{key}")
    for key in ("gamma", "tau"):
        value = cfg.algo.sac[key]
        if not (isinstance(value, int | float) and 0 < value <= 1):
            _fail(f"algo.sac.{key}", value, "must lie in (0, 1]")
    stop = cfg.stop_at_return
    if stop is not None and not (isinstance(stop, int | float) and math.isfinite(stop)):
        _fail("stop_at_return", stop, "must be null or a finite number")
    if cfg.resume is not None and str(cfg.resume) != "auto":
        path = Path(str(cfg.resume))
        if not (path / "checkpoint" / "state.pt").is_file():
            _fail(
                "resume",
                str(cfg.resume),
                "must be a run directory holding checkpoint/state.pt (written every "
                "checkpoint_every episodes and at the end of a run)",
            )
