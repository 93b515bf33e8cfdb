"""How the run config's keys changed since runs were made, so that an older run's
``config.yaml`` reads as the config it trained under: keys renamed (:data:`RENAMED_KEYS`) and
keys added (:data:`ADDED_KEYS`). One table for both readers of saved configs: a resume's
same-run check (:mod:`torchrl_oscar.training.checkpointing`) and grouping runs by a config key
(``oscar-plot --by``, :mod:`torchrl_oscar.analysis`). Standard library only.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["ADDED_KEYS", "RENAMED_KEYS", "saved_value"]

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


def saved_value(key: str, saved: Mapping[str, Any]) -> tuple[bool, Any, str]:
    """``(found, value, read_from)`` of ``key`` in a run whose flat config ``saved`` lacks it:
    under its old name (:data:`RENAMED_KEYS`; ``read_from`` is that name), else as the value
    runs made before the key had (:data:`ADDED_KEYS`; ``read_from`` is ``""``), else not found.

    Examples:
        >>> saved_value("algo.model_env.on_limits", {"algo.model_env.limits_terminate": True})
        (True, 'terminate', 'algo.model_env.limits_terminate')
        >>> saved_value("env.make.name", {"env.name": "acrobot"})
        (True, 'acrobot', '')
        >>> saved_value("comparison", {}), saved_value("algo.nope", {})
        ((True, 'paper', ''), (False, None, ''))
    """
    if key in RENAMED_KEYS:
        old_key, old_values = RENAMED_KEYS[key]
        if old_key in saved and saved[old_key] in old_values:
            return True, old_values[saved[old_key]], old_key
    if key in ADDED_KEYS:
        value = ADDED_KEYS[key]
        return True, value(saved) if callable(value) else value, ""
    return False, None, ""
