"""Agents: networks on the extended state, the :class:`Learner` protocol with its two
implementations (any TorchRL loss: :class:`LossLearner`; K-seed stacked SAC: :class:`SACLearner`),
and the DreamerV3 baseline assembled from TorchRL's V3 components."""

from torchrl_oscar.agents.adam import SeedStackedAdam
from torchrl_oscar.agents.dreamer import (
    BoundedNormalHead,
    DreamerV3Agent,
    DreamerV3Settings,
    make_dreamer_v3,
)
from torchrl_oscar.agents.ensemble import StackedMLP
from torchrl_oscar.agents.learner import (
    Learner,
    LossLearner,
    PerSeedLearners,
    ReadingKeys,
    loss_optimizers,
    loss_parameter_groups,
)
from torchrl_oscar.agents.networks import (
    BoundedLogStdNormal,
    FlatConcatMLP,
    GaussianPolicyNet,
    make_actor,
    make_critic,
    make_deterministic_actor,
    make_value_critic,
    with_exploration_noise,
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
    "Learner",
    "LossLearner",
    "PerSeedLearners",
    "ReadingKeys",
    "SACLearner",
    "SeedLearnerState",
    "SeedStackedAdam",
    "StackedMLP",
    "loss_optimizers",
    "loss_parameter_groups",
    "make_actor",
    "make_critic",
    "make_deterministic_actor",
    "make_dreamer_v3",
    "make_value_critic",
    "with_exploration_noise",
    "with_in_keys",
]
