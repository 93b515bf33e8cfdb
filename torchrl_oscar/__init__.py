"""torchrl_oscar: OSCAR and DPCBE for model-based RL on sparse dynamical systems.

The public API::

    from torchrl_oscar import SINDyDynamics, ConfidenceBall, ModelSampler, SINDyBallLearner
    from torchrl_oscar import make_env, get_task, OscarModelEnv, Imagination
    from torchrl_oscar import Learner, LossLearner, SACLearner
    from torchrl_oscar.library import from_pysindy

The names are imported lazily (PEP 562): ``import torchrl_oscar.theory`` or the ``oscar-plot``
entry do not pay for (or need) torchrl, gymnasium and dm_control. The envs' names come from
:mod:`torchrl_oscar.envs`, whose import registers the continuous Acrobot with gymnasium.

Examples:
    >>> import torchrl_oscar
    >>> torchrl_oscar.get_task("mountaincar").name
    'mountaincar'
    >>> "make_env" in dir(torchrl_oscar)
    True
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# Public name -> the submodule that defines it (imported on first access).
_LAZY: dict[str, str] = {
    "BallCenterTransform": "torchrl_oscar.envs",
    "ConfidenceBall": "torchrl_oscar.modules",
    "Imagination": "torchrl_oscar.envs",
    "Learner": "torchrl_oscar.agents",
    "LossLearner": "torchrl_oscar.agents",
    "ModelSampler": "torchrl_oscar.modules",
    "OscarModelEnv": "torchrl_oscar.envs",
    "SACLearner": "torchrl_oscar.agents",
    "SINDyBallLearner": "torchrl_oscar.modules",
    "SINDyDynamics": "torchrl_oscar.modules",
    "Task": "torchrl_oscar.tasks",
    "get_task": "torchrl_oscar.tasks",
    "make_dm_control_env": "torchrl_oscar.envs",
    "make_env": "torchrl_oscar.envs",
    "make_gym_env": "torchrl_oscar.envs",
}

__all__ = [
    "BallCenterTransform",
    "ConfidenceBall",
    "Imagination",
    "Learner",
    "LossLearner",
    "ModelSampler",
    "OscarModelEnv",
    "SACLearner",
    "SINDyBallLearner",
    "SINDyDynamics",
    "Task",
    "__version__",
    "get_task",
    "make_dm_control_env",
    "make_env",
    "make_gym_env",
]

if TYPE_CHECKING:  # static analysers and IDEs see the eager imports
    from torchrl_oscar.agents import Learner, LossLearner, SACLearner
    from torchrl_oscar.envs import (
        BallCenterTransform,
        Imagination,
        OscarModelEnv,
        make_dm_control_env,
        make_env,
        make_gym_env,
    )
    from torchrl_oscar.modules import ConfidenceBall, ModelSampler, SINDyBallLearner, SINDyDynamics
    from torchrl_oscar.tasks import Task, get_task


def __getattr__(name: str) -> Any:
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
