"""Acrobot with a continuous torque as a :class:`~torchrl_oscar.tasks.Task`.

State ``[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`` (gymnasium's Acrobot-v1 observation), torque
in ``[-1, 1]``. The goal is the free end above the bar: ``-cos θ1 - cos(θ1 + θ2) > 1``, written
with the observed cos/sin as ``-c1 - (c1 c2 - s1 s2) > 1`` and evaluated in float64, exactly as
:class:`torchrl_oscar.envs.acrobot_continuous.AcrobotContinuousEnv` does. Reward ``-1`` per
step, ``0`` on the goal step.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_oscar.tasks.base import Task

__all__ = ["ACROBOT", "goal_height"]

MAX_VEL_1 = 4 * math.pi
MAX_VEL_2 = 9 * math.pi


def goal_height(obs: torch.Tensor) -> torch.Tensor:
    """Height ``-cos θ1 - cos(θ1 + θ2)`` of the free end, float64 ``[..., 1]``."""
    o = obs.double()
    c1, s1, c2, s2 = o[..., 0:1], o[..., 1:2], o[..., 2:3], o[..., 3:4]
    return -c1 - (c1 * c2 - s1 * s2)


def _terminated(next_obs: torch.Tensor) -> torch.Tensor:
    return goal_height(next_obs) > 1.0


def _progress(obs: torch.Tensor) -> torch.Tensor:
    """Free-end height mapped so that hanging down (-2) is 0 and the goal line (1) is 1."""
    return (goal_height(obs) + 2.0) / 3.0


def _reward(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    return _terminated(next_obs).double() - 1.0


def _clamp(next_obs: torch.Tensor) -> torch.Tensor:
    """Gymnasium's ``bound`` of the joint velocities to ±4π and ±9π after each step."""
    caps = torch.tensor([MAX_VEL_1, MAX_VEL_2], dtype=next_obs.dtype, device=next_obs.device)
    velocities = torch.maximum(torch.minimum(next_obs[..., 4:6], caps), -caps)
    return torch.cat([next_obs[..., :4], velocities], dim=-1)


def _library() -> nn.Module:
    from torchrl_oscar.library import control_affine_library

    return control_affine_library(n_states=6, n_actions=1, degree=2)


ACROBOT = Task(
    name="acrobot",
    observation_names=(
        "cos_theta1",
        "sin_theta1",
        "cos_theta2",
        "sin_theta2",
        "theta1_dot",
        "theta2_dot",
    ),
    action_dim=1,
    action_low=(-1.0,),
    action_high=(1.0,),
    # Table 1: |cos|, |sin| < 1.1, |θ̇1| < 4π, |θ̇2| < 9π (the velocity caps of the real env).
    limits_low=(-1.1, -1.1, -1.1, -1.1, -MAX_VEL_1, -MAX_VEL_2),
    limits_high=(1.1, 1.1, 1.1, 1.1, MAX_VEL_1, MAX_VEL_2),
    angle_pairs=((0, 1), (2, 3)),
    max_episode_steps=500,
    reward_fn=_reward,
    terminated_fn=_terminated,
    library_fn=_library,
    clamp_fn=_clamp,
    progress_fn=_progress,
    solved_return=-100.0,  # gymnasium's reward_threshold of Acrobot-v1 (the discrete original)
    best_return_without_goal=-500.0,  # -1 on each of the 500 steps; -499 if the 500th reaches it
)
