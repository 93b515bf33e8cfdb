"""Tasks as data plus batched torch functions (:class:`Task`).

:func:`get_task` knows the paper's three (:data:`TASK_NAMES`). Every other task, the package's
own :mod:`~torchrl_oscar.tasks.pendulum` and :mod:`~torchrl_oscar.tasks.cartpole_balance`
included, is reached the way a user's is: a function returning a :class:`Task`, named in the
env config (``task: {_target_: torchrl_oscar.tasks.pendulum.pendulum_task}``;
``docs/own_system.md``).

Examples:
    >>> from torchrl_oscar.tasks import TASK_NAMES, get_task
    >>> TASK_NAMES
    ('mountaincar', 'acrobot', 'swingup')
    >>> get_task("acrobot").angle_pairs
    ((0, 1), (2, 3))
"""

from __future__ import annotations

from torchrl_oscar.tasks.acrobot import ACROBOT
from torchrl_oscar.tasks.base import Task, tolerance
from torchrl_oscar.tasks.mountaincar import MOUNTAINCAR
from torchrl_oscar.tasks.swingup import SWINGUP

__all__ = ["TASK_NAMES", "Task", "get_task", "tolerance"]

_TASKS: dict[str, Task] = {task.name: task for task in (MOUNTAINCAR, ACROBOT, SWINGUP)}

#: the paper's tasks, the names :func:`get_task` and :func:`torchrl_oscar.make_env` accept
TASK_NAMES: tuple[str, ...] = tuple(_TASKS)


def get_task(name: str) -> Task:
    """The paper's :class:`Task` called ``name`` (one of :data:`TASK_NAMES`).

    Raises:
        ValueError: for an unknown name, listing the allowed ones.
    """
    try:
        return _TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"Unknown task {name!r}; expected one of {TASK_NAMES}.") from None
