"""TensorDict modules of OSCAR: SINDy dynamics (pysindy or Gram fitter), ball, sampler, and
the model learner that feeds them (Algorithm 2's model step)."""

from torchrl_oscar.modules.ball import ConfidenceBall, confidence_radius
from torchrl_oscar.modules.gram import GramStatistics
from torchrl_oscar.modules.model_learner import SINDyBallLearner, one_step_error
from torchrl_oscar.modules.sampler import ModelSampler, SamplingMode
from torchrl_oscar.modules.sindy import SINDyDynamics, check_transitions

__all__ = [
    "ConfidenceBall",
    "GramStatistics",
    "ModelSampler",
    "SINDyBallLearner",
    "SINDyDynamics",
    "SamplingMode",
    "check_transitions",
    "confidence_radius",
    "one_step_error",
]
