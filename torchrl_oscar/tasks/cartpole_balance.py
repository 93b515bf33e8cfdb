"""Cart-pole balance: dm_control ``cartpole/balance`` as a :class:`~torchrl_oscar.tasks.Task`
(beyond the paper).

Why this one: it is the stabilisation counterpart of the paper's Swing-up. The physics is the
same cart-pole, whose dynamics are sparse in the paper's control-affine degree-2 library (41
terms), but every episode starts near upright (``|x| < 0.1``, ``|θ| < 0.034``) and the task is
to keep it there, so it tests OSCAR on a second dm_control system in a regime (a small region
around an unstable equilibrium) that Swing-up only reaches at its end. The reward is dm_control's
smooth one, the same function as Swing-up's (``Balance._get_reward`` with ``sparse=False``);
no termination, 1000-step episodes; limits as Swing-up's (paper Table 1).

One caveat, measured in ``tests/test_cartpole_balance.py``: where the cart hits the end of its
rail (``|x|`` near 1.8) the velocities jump (a contact), which no smooth library captures; away
from the rail the library's one-step error is far below the "next = current" predictor.

Use it with ``env=cartpole_balance`` (``conf/env/cartpole_balance.yaml``).
"""

from __future__ import annotations

from torch import nn

from torchrl_oscar.tasks.base import Task
from torchrl_oscar.tasks.swingup import SWINGUP

__all__ = ["CARTPOLE_BALANCE", "cartpole_balance_task"]


def _library() -> nn.Module:
    from torchrl_oscar.library import control_affine_library

    return control_affine_library(n_states=5, n_actions=1, degree=2)


CARTPOLE_BALANCE = Task(
    name="cartpole_balance",
    observation_names=SWINGUP.observation_names,
    action_dim=1,
    # as Swing-up (Table 1): |x| < 5, |ẋ| < 10, |cos|, |sin| < 1.1, |θ̇| < 10
    limits_low=SWINGUP.limits_low,
    limits_high=SWINGUP.limits_high,
    angle_pairs=((1, 2),),
    max_episode_steps=1000,
    reward_fn=SWINGUP.reward_fn,  # the same dm_control function of (x, cos θ, θ̇, a)
    terminated_fn=SWINGUP.terminated_fn,  # never
    library_fn=_library,
    # the maximum is 1000 (one per step); 950 is "balanced and centred" for the whole episode
    solved_return=950.0,
)


def cartpole_balance_task() -> Task:
    """The cart-pole balance task: the ``_target_`` of ``conf/env/cartpole_balance.yaml``.

    Examples:
        >>> cartpole_balance_task().library.n_features
        41
    """
    return CARTPOLE_BALANCE
