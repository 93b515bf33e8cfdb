"""Cart-pole swing-up: dm_control ``cartpole/swingup`` as a :class:`~torchrl_oscar.tasks.Task`.

State ``[x, cos θ, sin θ, ẋ, θ̇]`` (dm_control's ``position`` then ``velocity``), force in
``[-1, 1]``. The reward is dm_control's smooth one (``Balance._get_reward`` with
``sparse=False``), computed from the physics *after* the step, i.e. from ``next_obs``::

    upright        = (cos θ + 1) / 2
    centered       = (1 + tolerance(x, margin=2)) / 2
    small_control  = (4 + tolerance(a, margin=1, value_at_margin=0, sigmoid="quadratic")) / 5
    small_velocity = (1 + tolerance(θ̇, margin=5)) / 2
    reward         = upright * small_control * small_velocity * centered

The task never terminates (episodes are truncated at 1000 steps).
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_oscar.tasks.base import Task, tolerance

__all__ = ["SWINGUP"]


def _terminated(next_obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(*next_obs.shape[:-1], 1, dtype=torch.bool, device=next_obs.device)


def _reward(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    s = next_obs.double()
    x, cos, theta_dot = s[..., 0:1], s[..., 1:2], s[..., 4:5]
    upright = (cos + 1) / 2
    centered = (1 + tolerance(x, margin=2)) / 2
    control = tolerance(action.double()[..., 0:1], margin=1, value_at_margin=0, sigmoid="quadratic")
    small_control = (4 + control) / 5
    small_velocity = (1 + tolerance(theta_dot, margin=5)) / 2
    return upright * small_control * small_velocity * centered


def _library() -> nn.Module:
    from torchrl_oscar.library import control_affine_library

    return control_affine_library(n_states=5, n_actions=1, degree=2)


SWINGUP = Task(
    name="swingup",
    observation_names=("x", "cos_theta", "sin_theta", "x_dot", "theta_dot"),
    action_dim=1,
    action_low=(-1.0,),
    action_high=(1.0,),
    # Table 1: |x| < 5, |ẋ| < 10, |cos|, |sin| < 1.1, |θ̇| < 10.
    limits_low=(-5.0, -1.1, -1.1, -10.0, -10.0),
    limits_high=(5.0, 1.1, 1.1, 10.0, 10.0),
    angle_pairs=((1, 2),),
    max_episode_steps=1000,
    reward_fn=_reward,
    terminated_fn=_terminated,
    library_fn=_library,
    # dm_control sets no bar; 800 of the maximal 1000 is the usual "swung up and balanced".
    solved_return=800.0,
)
