"""Pendulum: gymnasium ``Pendulum-v1`` as a :class:`~torchrl_oscar.tasks.Task` (beyond the paper).

State ``[cos θ, sin θ, θ̇]`` (gymnasium's observation), torque ``u`` in ``[-2, 2]`` (the bounds
come from the real env's action spec, not from this record). Gymnasium's ``step`` is::

    u     = clip(u, -2, 2)
    cost  = angle_normalize(θ)² + 0.1 θ̇² + 0.001 u²       # of the state *before* the step
    θ̇'    = clip(θ̇ + (3 g / 2 l · sin θ + 3 / (m l²) · u) dt, -8, 8)     (g = 10, m = l = 1)
    θ'    = θ + θ̇' dt                                       (dt = 0.05)

and the reward is ``-cost``; no termination (200-step episodes). In ``(cos θ, sin θ, θ̇, u)`` the
velocity update is linear (``θ̇ + 0.75 sin θ + 0.15 u``) and the angle update is a rotation by
``θ̇' dt``, whose cubic Taylor polynomial leaves an error below ``(8 · 0.05)⁴ / 24 ≈ 1e-3``: the
library is the cubic polynomial of ``(cos θ, sin θ, θ̇, u)`` with bias, 35 terms
(``tests/test_pendulum.py`` measures its one-step error). The speed cap ``|θ̇| ≤ 8`` is the real
env's own clipping (``clamp_fn``) and the imagined limit on ``θ̇``, as for Acrobot.

Use it with ``env=pendulum`` (``conf/env/pendulum.yaml`` names :func:`pendulum_task` and
:func:`torchrl_oscar.envs.make_gym_env` by ``_target_``, as a user's own system is named).
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_oscar.tasks.base import Task

__all__ = ["MAX_SPEED", "MAX_TORQUE", "PENDULUM", "pendulum_task"]

MAX_SPEED = 8.0
MAX_TORQUE = 2.0


def _angle(obs: torch.Tensor) -> torch.Tensor:
    """``angle_normalize(θ)`` of the observed ``(cos θ, sin θ)``: ``atan2`` lies in ``[-π, π]``."""
    o = obs.double()
    return torch.atan2(o[..., 1:2], o[..., 0:1])


def _reward(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    # float64 like gymnasium's numpy arithmetic; Task.reward casts back.
    u = action.double()[..., 0:1].clamp(-MAX_TORQUE, MAX_TORQUE)
    theta_dot = obs.double()[..., 2:3]
    return -(_angle(obs) ** 2 + 0.1 * theta_dot**2 + 0.001 * u**2)


def _terminated(next_obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(*next_obs.shape[:-1], 1, dtype=torch.bool, device=next_obs.device)


def _clamp(next_obs: torch.Tensor) -> torch.Tensor:
    """Gymnasium's speed clipping ``|θ̇| ≤ 8``."""
    return torch.cat([next_obs[..., :2], next_obs[..., 2:3].clamp(-MAX_SPEED, MAX_SPEED)], -1)


def _library() -> nn.Module:
    from torchrl_oscar.library import PolynomialFeatures

    return PolynomialFeatures(n_inputs=4, degree=3)


PENDULUM = Task(
    name="pendulum",
    observation_names=("cos_theta", "sin_theta", "theta_dot"),
    action_dim=1,
    # |cos|, |sin| < 1.1 (as the paper's tasks), |θ̇| <= 8 (the real cap, closed bound).
    limits_low=(-1.1, -1.1, -MAX_SPEED),
    limits_high=(1.1, 1.1, MAX_SPEED),
    angle_pairs=((0, 1),),
    max_episode_steps=200,  # gymnasium's TimeLimit of Pendulum-v1
    reward_fn=_reward,
    terminated_fn=_terminated,
    library_fn=_library,
    clamp_fn=_clamp,
    # gymnasium registers no reward_threshold; -200 per 200-step episode is the usual bar of a
    # swing-up-and-hold policy (random starts cost it between 0 and about -400).
    solved_return=-200.0,
)


def pendulum_task() -> Task:
    """The Pendulum task: the ``_target_`` of ``conf/env/pendulum.yaml``'s ``task``.

    Examples:
        >>> pendulum_task().library.n_features
        35
    """
    return PENDULUM
