"""How the run config's keys changed since runs were made, so that an older run's
``config.yaml`` reads as the config it trained under: keys renamed (:data:`RENAMED_KEYS`) and
keys added (:data:`ADDED_KEYS`). One table for both readers of saved configs: a resume's
same-run check (:mod:`torchrl_oscar.training.checkpointing`) and grouping runs by a config key
(``oscar-plot --by``, :mod:`torchrl_oscar.analysis`). Standard library only.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["ADDED_KEYS", "RENAMED_KEYS", "added_value", "renamed_value"]

#: config keys renamed since runs were made: ``new key -> (old key, {old value: new value})``
#: (CHANGELOG, Breaking), so that a run made before the rename reads as the later ones
RENAMED_KEYS: dict[str, tuple[str, dict[Any, Any]]] = {
    "algo.model_env.on_limits": (
        "algo.model_env.limits_terminate",
        {True: "terminate", False: "truncate"},
    ),
}


#: ``algo.model`` of each algorithm in the runs made before that key existed (each had one
#: model then; frozen history, whatever ``training.config.MODEL_KINDS`` says now)
_MODEL_BEFORE_THE_KEY = {
    "oscar": "ensemble",
    "sindy_sac": "center",
    "sac": "none",
    "dreamerv3": "latent",
}


#: config keys added since runs were made, with the value that reproduces how those runs
#: trained: a constant, or a callable of the saved config's flat keys. ``comparison``: every
#: run before it had the paper's settings; ``algo.sampler.deviation_dtype`` (optional, set as
#: ``+algo.sampler.deviation_dtype``): a run without it drew unrounded models.
ADDED_KEYS: dict[str, Any | Callable[[Mapping[str, Any]], Any]] = {
    "algo.model": lambda saved: _MODEL_BEFORE_THE_KEY.get(saved.get("algo.name")),
    "algo.loss.name": "sac",
    "algo.loss.stacked": True,
    "algo.sampler.deviation_dtype": None,
    "comparison": "paper",
    "env.task._target_": "torchrl_oscar.tasks.get_task",
    "env.task.name": lambda saved: saved.get("env.name"),
    "env.make._target_": "torchrl_oscar.envs.make_env",
    "env.make._partial_": True,
    "env.make.name": lambda saved: saved.get("env.name"),
}


def added_value(key: str, saved: Mapping[str, Any]) -> Any:
    """The value ``key`` (in :data:`ADDED_KEYS`) had in a run whose flat config is ``saved``.

    Examples:
        >>> added_value("env.make.name", {"env.name": "acrobot"})
        'acrobot'
        >>> added_value("comparison", {})
        'paper'
    """
    value = ADDED_KEYS[key]
    return value(saved) if callable(value) else value


def renamed_value(key: str, saved: Mapping[str, Any]) -> tuple[bool, Any, str]:
    """``(found, value, old key)`` of ``key`` (in :data:`RENAMED_KEYS`) read under its old
    name in a run's flat config ``saved``; not found where the old key or value is absent.

    Examples:
        >>> renamed_value("algo.model_env.on_limits", {"algo.model_env.limits_terminate": True})
        (True, 'terminate', 'algo.model_env.limits_terminate')
    """
    old_key, old_values = RENAMED_KEYS[key]
    if old_key in saved and saved[old_key] in old_values:
        return True, old_values[saved[old_key]], old_key
    return False, None, old_key
