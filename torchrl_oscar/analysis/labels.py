"""What plots and tables call each task and algorithm (a name missing here shows as itself).

Standard library only: the readers of results import it without the training stack.
"""

from __future__ import annotations

__all__ = ["ALGO_LABELS", "ENV_LABELS"]

#: ``algo.name`` -> its name in legends; the order is the order of a table's groups
ALGO_LABELS = {"oscar": "OSCAR", "sindy_sac": "SINDy-SAC", "sac": "SAC", "dreamerv3": "DreamerV3"}
#: ``env.name`` of every task config (``conf/env/*.yaml``; tests/test_analysis.py checks) ->
#: its name in titles and tables; a system of one's own shows its ``env.name``
ENV_LABELS = {
    "mountaincar": "MountainCar",
    "acrobot": "Acrobot",
    "swingup": "Swing-up",
    "pendulum": "Pendulum",
    "cartpole_balance": "Cart-pole balance",
}
