"""Environments: the real benchmark envs (:func:`make_env`), the generic factories for any other
gymnasium or dm_control system (:func:`make_gym_env`, :func:`make_dm_control_env`), the
continuous Acrobot, OSCAR's imagined environment (:class:`OscarModelEnv`) and the compact storage
of its models in a replay buffer (:class:`CompactModels`).

Importing this package registers ``torchrl_oscar/AcrobotContinuous-v0`` with gymnasium.
"""

from __future__ import annotations

from torchrl_oscar.envs.acrobot_continuous import ENV_ID as ACROBOT_ENV_ID
from torchrl_oscar.envs.acrobot_continuous import AcrobotContinuousEnv
from torchrl_oscar.envs.compact_models import CompactModels
from torchrl_oscar.envs.imagination import Imagination, RealRows
from torchrl_oscar.envs.model_env import (
    OscarModelEnv,
    ReplayBufferStartStates,
    StartStates,
    TensorStartStates,
)
from torchrl_oscar.envs.real import ENV_NAMES, make_dm_control_env, make_env, make_gym_env
from torchrl_oscar.envs.replay import REAL_KEYS, batch_per_seed
from torchrl_oscar.envs.transforms import BallCenterTransform

__all__ = [
    "ACROBOT_ENV_ID",
    "ENV_NAMES",
    "REAL_KEYS",
    "AcrobotContinuousEnv",
    "BallCenterTransform",
    "CompactModels",
    "Imagination",
    "OscarModelEnv",
    "RealRows",
    "ReplayBufferStartStates",
    "StartStates",
    "TensorStartStates",
    "batch_per_seed",
    "make_dm_control_env",
    "make_env",
    "make_gym_env",
]
