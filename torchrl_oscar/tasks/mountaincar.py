"""MountainCar: gymnasium ``MountainCarContinuous-v0`` as a :class:`~torchrl_oscar.tasks.Task`.

State ``[x, ẋ]``, action the force in ``[-1, 1]``. Gymnasium's rule (``step``) is: terminate when
``x >= 0.45`` and ``ẋ >= goal_velocity = 0``; reward ``100 * terminated - 0.1 * a²`` where ``a``
is the action *as sent* (the dynamics clip it to ``[-1, 1]``, the penalty does not).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_oscar.tasks.base import Task

__all__ = ["GOAL_POSITION", "GOAL_VELOCITY", "MOUNTAINCAR"]

GOAL_POSITION = 0.45
GOAL_VELOCITY = 0.0
MAX_SPEED = 0.07
MIN_POSITION = -1.2
MAX_POSITION = 0.6


def _terminated(next_obs: torch.Tensor) -> torch.Tensor:
    position, velocity = next_obs[..., 0:1], next_obs[..., 1:2]
    return (position >= GOAL_POSITION) & (velocity >= GOAL_VELOCITY)


def _progress(obs: torch.Tensor) -> torch.Tensor:
    """Position mapped so that the valley floor (x = -π/6) is 0 and the goal (0.45) is 1."""
    floor = -math.pi / 6
    return (obs[..., 0:1].double() - floor) / (GOAL_POSITION - floor)


def _reward(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    # float64 like gymnasium's python-float arithmetic; Task.reward casts back.
    control = 0.1 * action.double().pow(2).sum(dim=-1, keepdim=True)
    return 100.0 * _terminated(next_obs).double() - control


def _clamp(next_obs: torch.Tensor) -> torch.Tensor:
    """Gymnasium's clipping after its update: speed to ±0.07, position to [-1.2, 0.6], and a
    car at the left wall moving left stops (``velocity = 0``)."""
    position, velocity = next_obs[..., 0:1], next_obs[..., 1:2]
    velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED)
    position = position.clamp(MIN_POSITION, MAX_POSITION)
    velocity = torch.where((position <= MIN_POSITION) & (velocity < 0), 0.0, velocity)
    return torch.cat([position, velocity], dim=-1)


def _library() -> nn.Module:
    from torchrl_oscar.library import polynomial_fourier_library

    return polynomial_fourier_library(n_inputs=3, degree=2, n_frequencies=3)


MOUNTAINCAR = Task(
    name="mountaincar",
    observation_names=("x", "x_dot"),
    action_dim=1,
    action_low=(-1.0,),
    action_high=(1.0,),
    # Table 1: -1.2 < x < 0.45, |ẋ| < 0.07. The upper x limit is the goal position, so a real
    # goal state (x >= 0.45) is out of limits too; it is terminated anyway.
    limits_low=(MIN_POSITION, -MAX_SPEED),
    limits_high=(GOAL_POSITION, MAX_SPEED),
    angle_pairs=(),
    max_episode_steps=999,
    reward_fn=_reward,
    terminated_fn=_terminated,
    library_fn=_library,
    clamp_fn=_clamp,
    progress_fn=_progress,
    solved_return=90.0,  # gymnasium registers MountainCarContinuous-v0 with reward_threshold=90
    best_return_without_goal=0.0,  # each step costs 0.1 a² >= 0, only the goal step pays +100
)
