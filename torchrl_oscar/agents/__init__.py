"""Agents: SAC on the extended state (networks and the SAC learner), and the DreamerV3
baseline assembled from TorchRL's V3 components."""

from torchrl_oscar.agents.adam import SeedStackedAdam
from torchrl_oscar.agents.dreamer import (
    BoundedNormalHead,
    DreamerV3Agent,
    DreamerV3Settings,
    make_dreamer_v3,
)
from torchrl_oscar.agents.ensemble import StackedMLP
from torchrl_oscar.agents.networks import (
    BoundedLogStdNormal,
    FlatConcatMLP,
    GaussianPolicyNet,
    make_actor,
    make_critic,
    with_in_keys,
)
from torchrl_oscar.agents.sac import SACLearner, SeedLearnerState

__all__ = [
    "BoundedLogStdNormal",
    "BoundedNormalHead",
    "DreamerV3Agent",
    "DreamerV3Settings",
    "FlatConcatMLP",
    "GaussianPolicyNet",
    "SACLearner",
    "SeedLearnerState",
    "SeedStackedAdam",
    "StackedMLP",
    "make_actor",
    "make_critic",
    "make_dreamer_v3",
    "with_in_keys",
]
