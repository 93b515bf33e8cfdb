"""The run's system, from its env config: the task and the real-env factory, each named by a
Hydra ``_target_`` (the paper's three through ``get_task`` / ``make_env``; a user's through
their own module: docs/own_system.md), and the real envs they make."""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase

from torchrl_oscar.envs import make_env
from torchrl_oscar.results import CONFIG_FILE
from torchrl_oscar.tasks import TASK_NAMES, Task, get_task
from torchrl_oscar.training.errors import ConfigError

__all__ = [
    "check_target",
    "episode_steps",
    "make_env_factory",
    "make_real_envs",
    "make_task",
    "saved_run_task",
]


def make_task(cfg: DictConfig) -> Task:
    """The run's task: ``env.task`` instantiated (a ``_target_`` returning a
    :class:`~torchrl_oscar.tasks.Task`, e.g. ``torchrl_oscar.tasks.get_task`` with the paper's
    name, or a function of your own module); a config without ``env.task`` (one saved before
    it existed) gets the paper's ``get_task(env.name)``. The task's name must be ``env.name``,
    which is what ``run.json`` and the results record.

    Raises:
        ConfigError: one line naming the key: an unknown paper task, a ``_target_`` that does
            not import or fails, one that returns no ``Task``, or a name other than ``env.name``.
    """
    name = cfg.env.name
    spec = OmegaConf.select(cfg, "env.task")
    if spec is None or _target(spec) == _GET_TASK:
        asked = name if spec is None else spec.get("name")
        if asked not in TASK_NAMES:
            key = "env.name" if spec is None or asked == name else "env.task.name"
            raise ConfigError(
                f"{key}={asked!r} is invalid: allowed: {', '.join(TASK_NAMES)} (or a task of "
                "your own: env.task._target_=my_module.my_task, docs/own_system.md)"
            )
        if spec is None:
            return get_task(name)
    task = _instantiate_target(spec, "env.task")
    target = _target(spec)
    if not isinstance(task, Task):
        raise ConfigError(
            f"env.task._target_={target!r} is invalid: it returned a {type(task).__name__}, "
            "not a torchrl_oscar.tasks.Task"
        )
    if task.name != name:
        raise ConfigError(
            f"env.name={name!r} is invalid: env.task._target_={target!r} builds the task "
            f"{task.name!r} (the two must agree: run.json records env.name)"
        )
    return task


def saved_run_task(run_dir: Path | str, env: str) -> Task:
    """The task a saved run trained on: :func:`make_task` of its ``config.yaml`` (a task of
    one's own, such as Pendulum, is named only there), or the paper's task ``env`` (its
    ``run.json``'s) for a run folder without a config. For the analysis scripts, which read
    returns and need the task's goal and bounds."""
    config = Path(run_dir) / CONFIG_FILE
    return make_task(OmegaConf.load(config)) if config.is_file() else get_task(env)


def make_env_factory(cfg: DictConfig) -> Callable[..., EnvBase]:
    """The run's real-env factory: ``env.make`` instantiated (a ``_target_`` with
    ``_partial_: true``, called as ``make(seed=..., max_steps=..., device=...[, noise=...])``),
    or, without ``env.make``, the paper's ``make_env`` with ``env.name``."""
    spec = OmegaConf.select(cfg, "env.make")
    if spec is None:
        return functools.partial(make_env, cfg.env.name)
    factory = _instantiate_target(spec, "env.make")
    if isinstance(factory, EnvBase) or not callable(factory):
        raise ConfigError(
            f"env.make._target_={_target(spec)!r} is invalid: it must give an env factory "
            f"(add _partial_: true), got a {type(factory).__name__}"
        )
    return factory


def episode_steps(cfg: DictConfig, task: Task) -> int:
    """``env.max_steps``, or the task's ``max_episode_steps`` where the config leaves it null."""
    steps = cfg.env.max_steps if cfg.env.max_steps is not None else task.max_episode_steps
    if steps is None:
        raise ConfigError(
            f"env.max_steps=None is invalid: task {task.name!r} sets no max_episode_steps, so "
            "the env config must set max_steps"
        )
    return int(steps)


def make_real_envs(cfg: DictConfig, task: Task | None = None) -> tuple[EnvBase, EnvBase]:
    """One seed's real env and its evaluation env: the same task with seed + 10000 (and, with
    transition noise, noise seed + 10000), so evaluations never replay training episodes.

    Both come from :func:`make_env_factory`; ``noise`` is passed only where the env config
    has ``env.noise``. Each env is checked against ``task`` (default :func:`make_task`): an
    ``"observation"`` of the task's width and an action of its ``action_dim``."""
    task = make_task(cfg) if task is None else task
    make = make_env_factory(cfg)
    steps = episode_steps(cfg, task)
    noise = OmegaConf.select(cfg, "env.noise")
    eval_noise = noise and {**noise, "seed": None if noise.seed is None else noise.seed + 10_000}
    envs = []
    for offset, one in ((0, noise), (10_000, eval_noise)):
        extra = {} if noise is None else {"noise": one}
        env = make(seed=cfg.seed + offset, max_steps=steps, device=cfg.device, **extra)
        _check_real_env(env, task)
        env.max_steps = steps
        envs.append(env)
    return envs[0], envs[1]


_GET_TASK = "torchrl_oscar.tasks.get_task"


def _target(spec: DictConfig) -> str | None:
    return spec.get("_target_") if isinstance(spec, DictConfig) else None


def check_target(target: object, key: str) -> None:
    """Import the dotted path ``target`` (without calling it); a :class:`ConfigError` naming
    ``key`` in one line where it is no dotted path or does not import."""
    if not isinstance(target, str) or not target:
        raise ConfigError(f"{key}={target!r} is invalid: give a dotted path (my_module.my_fn)")
    parts = target.split(".")
    error: Exception | None = None
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError as exc:
            error = error or exc
            continue
        try:
            for name in parts[cut:]:
                obj = getattr(obj, name)
        except AttributeError as exc:
            error = exc
            break
        return
    reason = f"{type(error).__name__}: {(str(error).splitlines() or [''])[0]}"
    raise ConfigError(f"{key}={target!r} is invalid: cannot import it ({reason})")


def _instantiate_target(spec: DictConfig, key: str) -> object:
    """``instantiate(spec)``; a missing, unimportable or failing ``_target_`` becomes a
    one-line :class:`ConfigError` naming ``key``."""
    target = _target(spec)
    check_target(target, f"{key}._target_")
    try:
        return instantiate(spec)
    except Exception as error:
        cause = error.__cause__ or error
        first = str(cause).splitlines()[0] if str(cause) else ""
        raise ConfigError(
            f"{key}._target_={target!r} is invalid: calling it failed "
            f"({type(cause).__name__}: {first})"
        ) from None


def _check_real_env(env: EnvBase, task: Task) -> None:
    observation = env.observation_spec.get("observation", None)
    if observation is None or tuple(observation.shape[-1:]) != (task.obs_dim,):
        shape = None if observation is None else tuple(observation.shape)
        raise ConfigError(
            f"env.make built an env whose 'observation' has shape {shape}, but task "
            f"{task.name!r} has {task.obs_dim} states ({', '.join(task.observation_names)})"
        )
    if tuple(env.action_spec.shape[-1:]) != (task.action_dim,):
        raise ConfigError(
            f"env.make built an env whose action has shape {tuple(env.action_spec.shape)}, but "
            f"task {task.name!r} has action_dim={task.action_dim}"
        )
