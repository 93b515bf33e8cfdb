"""SAC agents on the extended state: networks and the SAC learner."""

from torchrl_oscar.agents.adam import SeedStackedAdam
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
    "FlatConcatMLP",
    "GaussianPolicyNet",
    "SACLearner",
    "SeedLearnerState",
    "SeedStackedAdam",
    "StackedMLP",
    "make_actor",
    "make_critic",
    "with_in_keys",
]
