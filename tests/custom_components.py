"""A user's own components, reached by dotted path the way a user's module would be.

pytest puts ``tests/`` on ``sys.path`` (rootdir-relative imports, as for ``training_utils``), so
Hydra resolves ``_target_: custom_components.<name>`` like any importable module.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import torch

from torchrl_oscar import ModelSampler
from torchrl_oscar.library import FeatureLibrary

__all__ = ["CenterOnlySampler", "CountingSampler", "TaggedLibrary"]


class TaggedLibrary(FeatureLibrary):
    """``[1, x, tanh(x)]`` with every non-constant feature named ``usr_...``.

    No task uses such names, so they show in a run's ``equations.txt`` only if the run fitted
    SINDy on this library.
    """

    def __init__(self, n_inputs: int) -> None:
        super().__init__(n_inputs)
        self.n_features = 1 + 2 * self.n_inputs

    def _blocks(self, x: torch.Tensor) -> list[torch.Tensor]:
        return [torch.ones_like(x[..., :1]), x, torch.tanh(x)]

    def names(self, input_names: Sequence[str] | None = None) -> list[str]:
        inputs = list(input_names) if input_names else [f"x{i}" for i in range(self.n_inputs)]
        return ["1", *(f"usr_lin_{n}" for n in inputs), *(f"usr_tanh_{n}" for n in inputs)]


class CountingSampler(ModelSampler):
    """The paper's sampler, counting the models it draws; every instance is kept in
    ``CountingSampler.instances`` (clear it before use)."""

    instances: ClassVar[list[CountingSampler]] = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.drawn = 0
        CountingSampler.instances.append(self)

    def sample(self, n: int) -> torch.Tensor:
        self.drawn += int(n)
        return super().sample(n)


class CenterOnlySampler(ModelSampler):
    """A sampler whose every model is the ball's centre, whatever λ says."""

    def sample(self, n: int) -> torch.Tensor:
        return self.ball.center.to(self.dtype).unsqueeze(0).expand(int(n), -1, -1).clone()
