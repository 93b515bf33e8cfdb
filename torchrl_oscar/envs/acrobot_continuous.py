"""Acrobot with a continuous torque, registered with gymnasium.

Gymnasium ships Acrobot-v1 with three discrete torques only. :class:`AcrobotContinuousEnv`
keeps its dynamics (``_dsdt`` integrated by ``rk4`` over ``dt = 0.2``, angles wrapped to
``[-π, π]``, velocities capped at ``4π`` and ``9π``) and its observation
``[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]``, and takes a torque in ``[-1, 1]`` (clipped).
Reward ``-1`` per step, ``0`` and termination once ``-cos θ1 - cos(θ1 + θ2) > 1``.

The goal test is evaluated on the float32 observation, as ``-c1 - (c1 c2 - s1 s2) > 1`` in
float64, so that it equals :func:`torchrl_oscar.tasks.get_task("acrobot").terminated` bit for bit
(gymnasium's test on the float64 state can differ on the last rounding bit at the threshold).

Importing this module registers :data:`ENV_ID` (500-step limit)::

    >>> import gymnasium as gym
    >>> import torchrl_oscar.envs.acrobot_continuous  # noqa: F401
    >>> env = gym.make("torchrl_oscar/AcrobotContinuous-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space
    ((6,), Box(-1.0, 1.0, (1,), float32))
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.acrobot import AcrobotEnv, bound, rk4, wrap

__all__ = ["ENV_ID", "AcrobotContinuousEnv"]

ENV_ID = "torchrl_oscar/AcrobotContinuous-v0"
MAX_EPISODE_STEPS = 500


class AcrobotContinuousEnv(AcrobotEnv):
    """Gymnasium's Acrobot dynamics driven by a continuous torque in ``[-1, 1]``.

    Args:
        render_mode: as for gymnasium's ``AcrobotEnv``.
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(render_mode=render_mode)
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float32)

    def settle(self, state: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Make ``state`` ([θ1, θ2, θ̇1, θ̇2]) the current one as ``step`` does (angles wrapped
        to [−π, π], velocities capped); return its observation, reward and goal flag."""
        state = np.array(state[:4], dtype=np.float64)
        state[0] = wrap(state[0], -np.pi, np.pi)
        state[1] = wrap(state[1], -np.pi, np.pi)
        state[2] = bound(state[2], -self.MAX_VEL_1, self.MAX_VEL_1)
        state[3] = bound(state[3], -self.MAX_VEL_2, self.MAX_VEL_2)
        self.state = state
        obs = self._get_ob()
        terminated = bool(self._goal_reached(obs))
        return obs, 0.0 if terminated else -1.0, terminated

    def step(self, a: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Advance one ``dt`` with torque ``clip(a, -1, 1)``.

        Args:
            a: the torque, a scalar or an array of one element.
        """
        if self.state is None:
            raise RuntimeError("Call reset before using AcrobotContinuousEnv.")
        action = np.asarray(a, dtype=np.float64).reshape(-1)
        if action.shape != (1,):
            raise ValueError(f"Expected one torque value, got an action of shape {np.shape(a)}.")
        torque = float(np.clip(action[0], -1.0, 1.0))
        if self.torque_noise_max > 0:
            torque += self.np_random.uniform(-self.torque_noise_max, self.torque_noise_max)
        s_augmented = np.append(self.state, torque)
        obs, reward, terminated = self.settle(rk4(self._dsdt, s_augmented, [0, self.dt]))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, {}

    @staticmethod
    def _goal_reached(obs: np.ndarray) -> bool:
        c1, s1, c2, s2 = (np.float64(v) for v in obs[:4])
        return bool(-c1 - (c1 * c2 - s1 * s2) > 1.0)

    def _terminal(self) -> bool:
        return self._goal_reached(self._get_ob())


if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point=f"{__name__}:AcrobotContinuousEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
