"""Composing and validating run configs (Hydra + OmegaConf).

The configs live in the repository's top-level ``conf/`` folder. :func:`compose` builds the
same config as the command line would (for tests, notebooks and the ``examples``), and
:func:`validate` rejects bad values before any training starts, naming the key, the value and
what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

from torchrl_oscar.agents.sac import PRECISIONS
from torchrl_oscar.config_files import CONF_DIR
from torchrl_oscar.envs.model_env import ON_LIMITS
from torchrl_oscar.envs.noise import NoiseConfig, NoiseConfigError
from torchrl_oscar.modules.sampler import DEVIATION_DTYPES, NULL_SPACES
from torchrl_oscar.training.errors import ConfigError
from torchrl_oscar.training.loss_configs import register_loss_configs
from torchrl_oscar.training.systems import check_target, episode_steps, make_task

register_loss_configs()  # conf/algo/loss/*.yaml take their module schemas from the ConfigStore

__all__ = [
    "ALGO_NAMES",
    "CONF_DIR",
    "ConfigError",
    "compose",
    "model_kind",
    "seed_configs",
    "seed_tag",
    "seeds_of",
    "stacked_sac",
    "validate",
]

ALGO_NAMES = ("oscar", "sindy_sac", "sac", "dreamerv3")
MODEL_KINDS = {"oscar": "ensemble", "sindy_sac": "center", "sac": "none", "dreamerv3": "latent"}
#: the ``comparison`` group's options (conf/comparison): each algorithm its paper preset, or
#: every SAC-based one the task's OSCAR networks and SAC settings
COMPARISONS = ("paper", "like_for_like")


def model_kind(cfg: DictConfig) -> str:
    """The model an algorithm learns with, ``algo.model``: ``"ensemble"`` (OSCAR: models
    sampled from the ball), ``"center"`` (SINDy-SAC: the ball centre), ``"latent"``
    (DreamerV3's world model) or ``"none"``; a run config from before the key, by its
    ``algo.name``."""
    kind = OmegaConf.select(cfg, "algo.model")
    return MODEL_KINDS[cfg.algo.name] if kind is None else str(kind)


#: the losses ``algo/loss`` offers (conf/algo/loss/)


def stacked_sac(cfg: DictConfig) -> bool:
    """Whether the run trains with the stacked K-seed :class:`~torchrl_oscar.agents.SACLearner`
    (``algo/loss=sac`` with ``algo.loss.stacked``; also a run config from before the loss was a
    choice, which has no ``algo.loss``), rather than one TorchRL loss per seed."""
    loss = OmegaConf.select(cfg, "algo.loss")
    return loss is None or (loss.name == "sac" and bool(loss.get("stacked", True)))


def _run_dir_or_default(resume, default):
    # ``resume=auto`` (sweeps) keeps the configured folder; a named run is continued in place.
    return default if resume is None or str(resume) == "auto" else resume


def seed_tag(seed) -> str:
    """``seed3`` for one seed, ``seeds0-4`` for consecutive seeds, ``seeds1_5_9`` otherwise
    (the default run folder's name)."""
    if isinstance(seed, int):
        return f"seed{seed}"
    seeds = [int(s) for s in seed]
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds{seeds[0]}-{seeds[-1]}"
    return "seeds" + "_".join(str(s) for s in seeds)


if not OmegaConf.has_resolver("oscar_run_dir"):
    # ``run_dir`` defaults to a fresh folder, or to the run being resumed.
    OmegaConf.register_new_resolver("oscar_run_dir", _run_dir_or_default)
if not OmegaConf.has_resolver("oscar_seed_tag"):
    OmegaConf.register_new_resolver("oscar_seed_tag", seed_tag)


def seeds_of(cfg: DictConfig) -> list[int]:
    """The seeds a config trains: ``seed=3`` → ``[3]``; ``seed=[0,1,2]`` → K seeds in one
    process."""
    seed = cfg.seed
    return [int(seed)] if isinstance(seed, int) else [int(s) for s in seed]


def seed_configs(cfg: DictConfig) -> list[DictConfig]:
    """One single-seed config per seed of ``cfg``: ``seed`` set (so ``${seed}`` resolves per
    seed, e.g. the noise seed) and, for a list of seeds, ``run_dir=<run_dir>/seed<k>``: each
    seed's folder holds exactly what a single-seed run writes."""
    if isinstance(cfg.seed, int):
        return [cfg]
    out = []
    for seed in seeds_of(cfg):
        one = cfg.copy()
        with open_dict(one):
            one.seed = seed
            one.run_dir = str(Path(str(cfg.run_dir)) / f"seed{seed}")
            if one.resume is not None and str(one.resume) != "auto":
                one.resume = one.run_dir
        out.append(one)
    return out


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
    _check_env(cfg)
    if cfg.algo.name not in ALGO_NAMES:
        _fail("algo.name", cfg.algo.name, f"allowed: {', '.join(ALGO_NAMES)}")
    _check_paper_settings(cfg)
    comparison = cfg.get("comparison", "paper")
    if comparison not in COMPARISONS:
        _fail("comparison", comparison, f"allowed: {', '.join(COMPARISONS)}")
    if comparison == "like_for_like" and cfg.algo.name == "dreamerv3":
        _fail(
            "comparison",
            comparison,
            "DreamerV3 has networks of its own; like_for_like gives "
            "the SAC-based algorithms (oscar, sindy_sac, sac) OSCAR's networks and SAC settings",
        )
    kind = OmegaConf.select(cfg, "algo.model")
    if kind is not None and kind not in MODEL_KINDS.values():
        _fail("algo.model", kind, f"allowed: {', '.join(MODEL_KINDS.values())}")
    if (kind == "latent") != (cfg.algo.name == "dreamerv3"):
        _fail("algo.model", kind, "latent is DreamerV3's own world model: only with algo=dreamerv3")
    _check_device(cfg)
    kind = model_kind(cfg)
    if cfg.algo.model_in_state and kind == "none":
        _fail("algo.model_in_state", True, "needs a model (algo oscar or sindy_sac)")
    _check_seeds(cfg)
    for one in seed_configs(cfg):
        _check_noise(one)
    if cfg.get("precision", "fp32") not in PRECISIONS:
        _fail("precision", cfg.precision, f"allowed: {', '.join(PRECISIONS)}")
    if not isinstance(cfg.get("compile", False), bool):
        _fail("compile", cfg.compile, "must be true or false")
    _positive_int(cfg, "episodes")
    _positive_int(cfg, "threads")
    _positive_int(cfg, "checkpoint_every")
    if cfg.env.max_steps is not None:
        _positive_int(cfg, "env.max_steps")
    _positive_int(cfg, "algo.warmup_episodes", allow_zero=kind == "none")
    _positive_int(cfg, "algo.eval_every")
    _positive_int(cfg, "algo.eval_episodes", allow_zero=True)
    _positive_int(cfg, "algo.real_buffer_size")
    if kind == "latent":
        _check_dreamer(cfg)
    else:
        _check_sac_family(cfg, kind)
    for key in ("stop_at_return", "held_return"):
        bar = cfg.get(key)
        ok = isinstance(bar, int | float) and not isinstance(bar, bool) and math.isfinite(bar)
        if bar is not None and not ok:
            _fail(key, bar, "must be null or a finite number")
    if cfg.get("stop_when_held") is not None:
        _positive_int(cfg, "stop_when_held")


def _check_sac_family(cfg: DictConfig, kind: str) -> None:
    """OSCAR's, SINDy-SAC's and SAC's keys: the updates, the model and SAC."""
    _positive_int(cfg, "algo.updates_per_real_step", allow_zero=True)
    if cfg.algo.updates_per_real_step and cfg.algo.model_in_state:
        _fail(
            "algo.updates_per_real_step",
            cfg.algo.updates_per_real_step,
            "must be 0 when algo.model_in_state=true: the real replay buffer holds no model W "
            "for the networks' extended state (OSCAR trains on imagined batches only)",
        )
    if cfg.algo.updates_per_real_step or kind == "center":
        _positive_int(cfg, "algo.batch_size")
    if kind != "none":
        _positive_int(cfg, "algo.imagined_batch")
        if kind == "ensemble" and OmegaConf.select(cfg, "algo.real_fraction") is not None:
            _positive_float(cfg, "algo.real_fraction", allow_zero=True)
        if OmegaConf.select(cfg, "algo.freeze_model_after") is not None:
            _positive_int(cfg, "algo.freeze_model_after")
        _positive_float(cfg, "algo.ball.ridge")
        if kind == "ensemble":
            _positive_float(cfg, "algo.ball.scale", allow_zero=True)
            null_space = OmegaConf.select(cfg, "algo.sampler.null_space", default="keep")
            if null_space not in NULL_SPACES:
                _fail("algo.sampler.null_space", null_space, f"allowed: {', '.join(NULL_SPACES)}")
            deviation = OmegaConf.select(cfg, "algo.sampler.deviation_dtype", default=None)
            if deviation is not None and deviation not in DEVIATION_DTYPES:
                allowed = f"allowed: null, {', '.join(DEVIATION_DTYPES)}"
                _fail("algo.sampler.deviation_dtype", deviation, allowed)
            buffered = OmegaConf.select(cfg, "algo.imagined_buffer_size", default=0)
            if deviation is not None and not (cfg.algo.model_in_state and buffered):
                _fail(
                    "algo.sampler.deviation_dtype",
                    deviation,
                    "rounds the models only so that an imagined replay buffer can store them "
                    "compactly: it needs algo.model_in_state=true and algo.imagined_buffer_size"
                    " > 0",
                )
        elif OmegaConf.select(cfg, "algo.ball.scale") is not None:
            _fail("algo.ball.scale", cfg.algo.ball.scale, f"algo {cfg.algo.name} samples no models")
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
        if cfg.algo.model_env.on_limits not in ON_LIMITS:
            _fail(
                "algo.model_env.on_limits",
                cfg.algo.model_env.on_limits,
                f"allowed: {', '.join(ON_LIMITS)}",
            )
    if kind == "center":
        _positive_int(cfg, "algo.imagined_buffer_size")
    elif kind == "ensemble" and OmegaConf.select(cfg, "algo.imagined_buffer_size") is not None:
        _positive_int(cfg, "algo.imagined_buffer_size", allow_zero=True)
    for key in ("actor_lr", "critic_lr", "alpha_lr", "alpha_init"):
        _positive_float(cfg, f"algo.sac.{key}")
    for key in ("gamma", "tau"):
        value = cfg.algo.sac[key]
        if not (isinstance(value, int | float) and 0 < value <= 1):
            _fail(f"algo.sac.{key}", value, "must lie in (0, 1]")
    _check_loss(cfg)


def _check_loss(cfg: DictConfig) -> None:
    """``algo.loss``, a loss node (conf/algo/loss/sac.yaml names its parts): ``module`` a
    partial ``_target_`` that imports, ``networks`` partial network factories with an
    ``actor_network``, ``target_updater`` and ``exploration`` null or partial ``_target_``s,
    ``lr`` positive rates, ``every`` positive ints; only SAC has the stacked learner, and
    bf16 and compile need it (the loss learners run TorchRL's modules as they are)."""
    loss = OmegaConf.select(cfg, "algo.loss")
    if loss is None:
        return
    if loss.get("stacked", False) and loss.get("name") != "sac":
        _fail("algo.loss.stacked", True, "only SAC has a stacked learner (algo/loss=sac)")
    if not stacked_sac(cfg):
        if cfg.get("precision", "fp32") != "fp32":
            _fail("precision", cfg.precision, "bf16 needs algo/loss=sac, algo.loss.stacked=true")
        if cfg.get("compile", False):
            _fail("compile", cfg.compile, "needs algo/loss=sac, algo.loss.stacked=true")
    if loss.get("module") is None:
        if not stacked_sac(cfg):
            _fail("algo.loss.module", None, "a loss _target_ (see conf/algo/loss/sac.yaml)")
        return  # a config written before the loss was a node: the stacked SAC learner
    _partial_target(cfg, "algo.loss.module")
    networks = loss.get("networks")
    if not isinstance(networks, DictConfig) or "actor_network" not in networks:
        _fail("algo.loss.networks", networks, "a mapping naming at least actor_network")
    for name in networks:
        _partial_target(cfg, f"algo.loss.networks.{name}")
    for key in ("target_updater", "exploration", "optimizer"):
        if loss.get(key) is not None:
            _partial_target(cfg, f"algo.loss.{key}")
    if not isinstance(loss.get("lr"), DictConfig) or not loss.lr:
        _fail("algo.loss.lr", loss.get("lr"), "a mapping: parameter group -> learning rate")
    for group in loss.lr:
        _positive_float(cfg, f"algo.loss.lr.{group}")
    for term in loss.get("every") or {}:
        _positive_int(cfg, f"algo.loss.every.{term}")


def _partial_target(cfg: DictConfig, key: str) -> None:
    """``key`` is a node whose ``_target_`` imports and that is partial (called later with
    what only the run has: specs, networks, the loss)."""
    node = OmegaConf.select(cfg, key)
    if not isinstance(node, DictConfig):
        _fail(key, node, "must be a node with a _target_")
    check_target(node.get("_target_"), f"{key}._target_")
    if node.get("_partial_") is not True:
        _fail(f"{key}._partial_", node.get("_partial_"), "must be true")


def _check_dreamer(cfg: DictConfig) -> None:
    """DreamerV3's keys: the schedule, and ``algo.dreamer`` as :class:`DreamerV3Settings`
    takes it (every key known, every value in range)."""
    from torchrl_oscar.agents.dreamer import DreamerV3Settings  # the TorchRL V3 stack, lazily

    _positive_float(cfg, "algo.train_ratio", allow_zero=True)
    _positive_int(cfg, "algo.batch_size")
    _positive_int(cfg, "algo.batch_length")
    if cfg.get("precision", "fp32") != "fp32":
        _fail("precision", cfg.precision, "algo dreamerv3 runs in fp32")
    if cfg.get("compile", False):
        _fail("compile", cfg.compile, "algo dreamerv3 runs eagerly on this stack")
    if str(cfg.device) != "cpu":
        _fail("device", cfg.device, "algo dreamerv3 runs on cpu (its device path is untested)")
    known = {f.name for f in dataclasses.fields(DreamerV3Settings)}
    values = OmegaConf.to_container(cfg.algo.dreamer, resolve=True)
    for key in sorted(set(values) - known):
        _fail(f"algo.dreamer.{key}", values[key], f"unknown; allowed: {', '.join(sorted(known))}")
    try:
        DreamerV3Settings(**values)
    except ValueError as error:  # the message names the field: "DreamerV3Settings.<key> ..."
        raise ConfigError(f"algo.dreamer: {error}") from None


def _check_device(cfg: DictConfig) -> None:
    """``device``: a torch device this torch build and machine offer (``cpu``; ``cuda`` /
    ``cuda:N`` with a visible CUDA device N; ``mps`` where available), named with what is
    offered instead of failing deep in the first ``.to(device)``."""
    import torch

    value = cfg.get("device", "cpu")
    offered = ["cpu"]
    cuda_count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    offered += ["cuda"] * bool(cuda_count) + [f"cuda:{i}" for i in range(cuda_count)]
    if torch.backends.mps.is_available():
        offered.append("mps")
    build = f"torch {torch.__version__}"
    build += " (no CUDA in this build)" if torch.version.cuda is None else ""
    try:
        device = torch.device(str(value))
    except (RuntimeError, TypeError):
        _fail("device", value, f"not a torch device; {build} offers {', '.join(offered)}")
    if device.type == "cpu" or str(device) in offered:
        return
    _fail("device", value, f"not available here; {build} offers {', '.join(offered)}")


def _check_seeds(cfg: DictConfig) -> None:
    """``seed``: an int >= 0, or a non-empty list of distinct ints >= 0 (K seeds, one process)."""
    seed = cfg.seed
    values = [seed] if not isinstance(seed, ListConfig | list | tuple) else list(seed)
    ok = bool(values) and all(isinstance(v, int) and not isinstance(v, bool) for v in values)
    if not ok or min(values) < 0 or len(set(values)) != len(values):
        _fail(
            "seed",
            OmegaConf.to_container(seed) if isinstance(seed, ListConfig) else seed,
            "must be an integer >= 0 or a list of distinct ones (seed=[0,1,2] trains the "
            "seeds in one process; seed='range(3)' with --multirun launches one job each)",
        )


def _check_noise(cfg: DictConfig) -> None:
    """``env.noise``: the rules of :class:`~torchrl_oscar.envs.noise.NoiseConfig` (a known
    family, a finite scale >= 0 and 0 with ``none``, an int seed), reported with the key."""
    noise = OmegaConf.select(cfg, "env.noise")
    if noise is None:
        return  # a user's own env config without transition noise
    try:
        NoiseConfig.parse(OmegaConf.to_container(noise, resolve=True))
    except NoiseConfigError as error:
        _fail(f"env.noise.{error.field}", error.value, error.rule)


def _check_env(cfg: DictConfig) -> None:
    """``env``: the task (``env.task``, or the paper's ``env.name``) builds and is named
    ``env.name``; ``env.make``'s ``_target_`` imports and is partial (the env is not built
    here); the episode length is known (``env.max_steps`` or the task's)."""
    task = make_task(cfg)
    make = OmegaConf.select(cfg, "env.make")
    if make is not None:
        target = make.get("_target_") if isinstance(make, DictConfig) else None
        check_target(target, "env.make._target_")
        if make.get("_partial_") is not True:
            _fail("env.make._partial_", make.get("_partial_"), "must be true (an env factory)")
    if cfg.env.max_steps is None:
        episode_steps(cfg, task)


def _check_paper_settings(cfg: DictConfig) -> None:
    """The paper settings (``conf/paper/<env>_<algo>.yaml``, chosen by the ``env`` and ``algo``
    groups) must be those of ``env.name`` and ``algo.name``: overriding ``env.name=acrobot``
    alone would train Acrobot with MountainCar's λ, batch and learning rates."""
    loaded = OmegaConf.select(cfg, "paper_settings")
    if loaded is None:
        return  # composed without a paper file (a user's own config)
    for group, name in (("env", cfg.env.name), ("algo", cfg.algo.name)):
        chosen = loaded[group]
        if chosen != name:
            raise ConfigError(
                f"{group}.name={name!r} contradicts {group}={chosen!r}: the {group} group chose "
                f"{chosen!r} and loaded conf/paper/{loaded.env}_{loaded.algo}.yaml; choose the "
                f"{group} with {group}={name} (not {group}.name={name})"
            )
