"""Thompson sampling of models from the confidence ball, with posterior reshaping."""

from __future__ import annotations

import math
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_oscar.linalg import sample_gaussian_rows
from torchrl_oscar.modules.ball import ConfidenceBall

__all__ = ["DEVIATION_DTYPES", "NULL_SPACES", "ModelSampler", "NullSpace", "SamplingMode"]

SamplingMode = Literal["thompson", "fixed", "center"]
NullSpace = Literal["keep", "drop"]
NULL_SPACES: tuple[str, ...] = ("keep", "drop")
#: the compact dtypes a draw's deviation from the centre can be rounded to (by name)
DEVIATION_DTYPES: dict[str, torch.dtype] = {"float16": torch.float16, "bfloat16": torch.bfloat16}


class ModelSampler(TensorDictModuleBase):
    """Draw models ``W ~ N(Ŵ, β (Λ + αI)⁻¹)`` row-wise from a :class:`ConfidenceBall`.

    Modes:
        ``"thompson"`` (the paper, Algorithm 2 lines 19–22): ``β ~ U[0, λ]`` per model, so
        models spread over the ball rather than concentrating on its surface.
        ``"fixed"``: ``β = λ`` for every model.
        ``"center"``: the centre ``Ŵ`` only (SINDy-SAC's single model).

    Args:
        ball: the confidence ball (read at every call, so refits are picked up).
        scale: the ball scale ``λ >= 0``.
        mode: see above.
        null_space: what the draws do along the ball's unexcited directions (features no
            datum excites, :attr:`ConfidenceBall.unexcited_directions`, e.g. from
            ``cos² + sin² = 1``). ``"keep"`` (the paper's formula): the full
            ``(Λ + αI)⁻¹``, variance ``β / α`` along them, which moves (almost) no prediction
            on the data but dominates ``vec(W)`` in the networks' input. ``"drop"``: no
            noise along them (the draws differ from ``Ŵ`` only where the data constrain the
            model). Identical draws when every direction is excited. See docs/acrobot.md.
        out_key: where :meth:`forward` writes ``W`` (shape ``[*batch, p_S, d]``).
        dtype: dtype of the draws; the centre and the factor are computed in float64 by
            the ball and only cast, so float32 sampling stays accurate at cond ~1e9.
        deviation_dtype: ``None`` (the default), or ``"float16"`` / ``"bfloat16"``: each
            draw's deviation ``W - Ŵ`` is rounded to that dtype before ``Ŵ`` is added, so a
            replay buffer can store it there and re-create ``W`` from ``Ŵ`` exactly
            (:class:`~torchrl_oscar.envs.CompactModels`; float16 rounds each entry by at
            most 2⁻¹¹ of itself, or 3·10⁻⁸ below 6·10⁻⁵; bfloat16 by 2⁻⁸). The centre
            itself is never rounded; a deviation beyond float16's range (6.5·10⁴) raises.
        seed: seed of the sampler's generator (default: drawn from torch's global RNG, so
            ``torch.manual_seed`` reproduces the draws too).

    Examples:
        >>> ball = ConfidenceBall(n_features=4, n_states=2)
        >>> ball.update(torch.randn(50, 4), torch.randn(50, 2))
        >>> ModelSampler(ball, scale=0.1, seed=0).sample(8).shape
        torch.Size([8, 2, 4])
    """

    def __init__(
        self,
        ball: ConfidenceBall,
        scale: float,
        *,
        mode: SamplingMode = "thompson",
        null_space: NullSpace = "keep",
        out_key: NestedKey = "W",
        dtype: torch.dtype = torch.float32,
        deviation_dtype: str | torch.dtype | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        try:
            value = float(scale)
        except (TypeError, ValueError):
            value = math.nan
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"ball scale (lambda) must be a finite number >= 0, got {scale!r}")
        if mode not in ("thompson", "fixed", "center"):
            raise ValueError(f"mode must be 'thompson', 'fixed' or 'center', got {mode!r}")
        if null_space not in NULL_SPACES:
            raise ValueError(f"null_space must be one of {NULL_SPACES}, got {null_space!r}")
        self.ball = ball
        self.scale = value
        self.mode: SamplingMode = mode
        self.null_space: NullSpace = null_space
        self.dtype = dtype
        self.deviation_dtype = _deviation_dtype(deviation_dtype)
        self.in_keys = []
        self.out_keys = [out_key]
        self._cast: tuple[tuple, torch.Tensor, torch.Tensor] | None = None
        if seed is None:  # derive from the global RNG, so torch.manual_seed still reproduces
            seed = int(torch.randint(0, 2**62, ()))
        self.generator = torch.Generator(device=ball.gram.device).manual_seed(int(seed))

    def sample_scales(self, n: int) -> torch.Tensor:
        """The variance multipliers β for ``n`` models, float64 ``[n]``."""
        device = self.ball.gram.device
        if self.mode == "center" or self.scale == 0.0:
            return torch.zeros(n, dtype=torch.float64, device=device)
        if self.mode == "fixed":
            return torch.full((n,), self.scale, dtype=torch.float64, device=device)
        u = torch.rand(n, dtype=torch.float64, device=device, generator=self.generator)
        return self.scale * u

    def writing_to(self, out_key: NestedKey) -> TensorDictModuleBase:
        """A module writing this sampler's draws to ``out_key``: it calls *this* sampler's
        :meth:`sample` (a subclass's too), so ball, λ, mode and generator are shared."""
        return _SampleInto(self, out_key)

    def reseed(self, seed: int) -> None:
        """Re-seed the generator (shared with the samplers made by :meth:`writing_to`)."""
        self.generator.manual_seed(int(seed))

    def _center_and_inverse_factor(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The ball's centre and ``L⁻¹`` (or its excited-span version, ``null_space="drop"``),
        computed in float64, cast to ``dtype``, cached."""
        key = (self.ball.version, self.ball.gram.device)
        if self._cast is None or self._cast[0] != key:
            factor = (
                self.ball.span_inverse_factor
                if self.null_space == "drop"
                else self.ball.inverse_factor
            )
            self._cast = (key, self.ball.center.to(self.dtype), factor.to(self.dtype))
        return self._cast[1], self._cast[2]

    def current_center(self) -> torch.Tensor:
        """The centre ``Ŵ`` (in ``dtype``) that draws made now are made around: what a compact
        store subtracts from them."""
        return self._center_and_inverse_factor()[0]

    def sample(self, n: int) -> torch.Tensor:
        """``n`` models, ``[n, p_S, d]`` in ``dtype``."""
        if int(n) < 1:
            raise ValueError(f"number of models must be >= 1, got {n}")
        center, inverse_factor = self._center_and_inverse_factor()
        if self.mode == "center" or self.scale == 0.0:
            return center.unsqueeze(0).expand(int(n), -1, -1).clone()
        scales = self.sample_scales(int(n))
        models = sample_gaussian_rows(
            center,
            inverse_factor,
            scales,
            generator=self.generator,
            deviation_dtype=self.deviation_dtype,
        )
        if self.deviation_dtype is not None and not bool(torch.isfinite(models).all()):
            raise ValueError(
                f"a model's deviation from the ball centre exceeds {self.deviation_dtype}'s "
                f"range (largest finite: {torch.finfo(self.deviation_dtype).max:.4g}); use "
                "deviation_dtype='bfloat16' or None"
            )
        return models

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write one fresh model per element of the tensordict's batch under ``out_key``."""
        return _write_models(self, tensordict, self.out_keys[0])

    def extra_repr(self) -> str:
        text = f"scale={self.scale}, mode={self.mode!r}, null_space={self.null_space!r}"
        if self.deviation_dtype is not None:
            text += f", deviation_dtype={self.deviation_dtype}"
        return text


def _deviation_dtype(value: str | torch.dtype | None) -> torch.dtype | None:
    if value is None or value in DEVIATION_DTYPES.values():
        return value
    if isinstance(value, str) and value in DEVIATION_DTYPES:
        return DEVIATION_DTYPES[value]
    raise ValueError(
        f"deviation_dtype must be None or one of {sorted(DEVIATION_DTYPES)}, got {value!r}"
    )


def _write_models(sampler: ModelSampler, tensordict: TensorDictBase, key: NestedKey):
    batch = tensordict.batch_size
    n = max(1, batch.numel())
    weights = sampler.sample(n).reshape(*batch, sampler.ball.n_states, sampler.ball.n_features)
    tensordict.set(key, weights.to(tensordict.device or weights.device))
    return tensordict


class _SampleInto(TensorDictModuleBase):
    """A :class:`ModelSampler`'s draws written to another key (see ``writing_to``)."""

    def __init__(self, sampler: ModelSampler, out_key: NestedKey) -> None:
        super().__init__()
        self.sampler = sampler
        self.in_keys = []
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return _write_models(self.sampler, tensordict, self.out_keys[0])
