"""The confidence ball over the coefficient matrix W (paper eqs. 9–10, Lemma 3.1)."""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_oscar.linalg import (
    cholesky_solve_right,
    inverse_lower_factor,
    logdet_from_cholesky,
    mahalanobis_sq,
    robust_cholesky,
)

__all__ = ["ConfidenceBall", "confidence_radius"]


def confidence_radius(delta: float, rho_max: float) -> float:
    """β(δ) of Theorem 3.2: ``1 + 2ρ_max + 32 log((√8 + √(1 + ρ_max)) / δ)``.

    Args:
        delta: failure probability in ``(0, 1)``.
        rho_max: the online regressor's excess-loss bound (eq. 4), ``>= 0``.
    """
    if not 0.0 < delta < 1.0:
        raise ValueError(f"delta must lie in (0, 1), got {delta}")
    if not rho_max >= 0.0:
        raise ValueError(f"rho_max must be >= 0, got {rho_max}")
    return (
        1.0 + 2.0 * rho_max + 32.0 * math.log((math.sqrt(8.0) + math.sqrt(1.0 + rho_max)) / delta)
    )


class ConfidenceBall(nn.Module):
    """Online ellipsoid ``{W : ‖W_i − Ŵ_i‖²_{Λ+αI} ≤ r}`` around the model's predictions.

    Statistics follow eqs. 9–10: ``Λ += φφᵀ`` and ``P += ŝ' φᵀ`` where ``ŝ'`` is the
    *model's prediction* for ``(s, a)`` (Algorithm 2, lines 4–6 and 12–13), accumulated in
    float64. The centre is ``Ŵ = P (Λ + αI)⁻¹``, computed by a Cholesky solve; the inverse
    of ``Λ + αI`` is never formed. ``Λ`` is numerically singular for trigonometric
    libraries, so factoring escalates jitter when needed (and warns once).

    Args:
        n_features: library width ``d``.
        n_states: state width ``p_S`` (rows of ``W``).
        ridge: the regulariser ``α > 0`` (the paper: 1e-3).

    Examples:
        >>> ball = ConfidenceBall(n_features=3, n_states=1, ridge=1e-3)
        >>> phi = torch.randn(100, 3, dtype=torch.float64)
        >>> ball.update(phi, phi @ torch.tensor([[1.0], [0.0], [2.0]], dtype=torch.float64))
        >>> expected = torch.tensor([[1.0, 0.0, 2.0]], dtype=torch.float64)
        >>> torch.allclose(ball.center, expected, atol=1e-4)
        True
    """

    gram: torch.Tensor
    cross: torch.Tensor
    count: torch.Tensor

    def __init__(self, n_features: int, n_states: int, ridge: float = 1e-3) -> None:
        super().__init__()
        if n_features < 1 or n_states < 1:
            raise ValueError(
                f"n_features and n_states must be >= 1, got {n_features} and {n_states}"
            )
        if not (math.isfinite(ridge) and ridge > 0):
            raise ValueError(f"ridge (alpha) must be a finite number > 0, got {ridge}")
        self.n_features = int(n_features)
        self.n_states = int(n_states)
        self.ridge = float(ridge)
        self.register_buffer("gram", torch.zeros(n_features, n_features, dtype=torch.float64))
        self.register_buffer("cross", torch.zeros(n_states, n_features, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))
        self._cache: dict[str, torch.Tensor] = {}
        self._cache_version = -1
        self._version = 0

    # ----------------------------------------------------------------- updates
    def update(self, features: torch.Tensor, targets: torch.Tensor) -> None:
        """Add ``(φ, ŝ')`` pairs.

        Args:
            features: ``[N, d]`` (or one row ``[d]``) library values ``φ(s, a)``.
            targets: ``[N, p]`` (or ``[p]``) the model's predicted next states ``ŝ'``.
        """
        phi = torch.as_tensor(features).to(device=self.gram.device, dtype=torch.float64)
        y = torch.as_tensor(targets).to(device=self.gram.device, dtype=torch.float64)
        if phi.ndim == 1:
            phi = phi.unsqueeze(0)
        if y.ndim == 1:
            y = y.unsqueeze(0)
        if phi.ndim != 2 or phi.shape[1] != self.n_features:
            raise ValueError(
                f"features must be [N, {self.n_features}] or [{self.n_features}], "
                f"got {tuple(features.shape)}"
            )
        if y.ndim != 2 or y.shape != (phi.shape[0], self.n_states):
            raise ValueError(
                f"targets must be [{phi.shape[0]}, {self.n_states}] to match the features, "
                f"got {tuple(targets.shape)}"
            )
        bad = int((~torch.isfinite(phi).all(1) | ~torch.isfinite(y).all(1)).sum())
        if bad:
            raise ValueError(f"{bad} of {phi.shape[0]} rows have NaN or Inf; the ball rejects them")
        self.gram += phi.mT @ phi
        self.cross += y.mT @ phi
        self.count += phi.shape[0]
        self._version += 1

    def reset(self) -> None:
        """Forget all statistics."""
        self.gram.zero_()
        self.cross.zero_()
        self.count.zero_()
        self._version += 1

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._version += 1

    # -------------------------------------------------------------- geometry
    @property
    def precision(self) -> torch.Tensor:
        """``Λ + αI`` (float64), the inverse of the ball's shape."""
        eye = torch.eye(self.n_features, dtype=torch.float64, device=self.gram.device)
        return self.gram + self.ridge * eye

    def _cached(self, name: str) -> torch.Tensor:
        """Factor, centre and inverse factor, recomputed only after the statistics change."""
        if self._cache_version != self._version:
            self._cache = {}
            self._cache_version = self._version
        if name not in self._cache:
            if name == "factor":
                self._cache[name] = robust_cholesky(self.precision)[0]
            elif name == "center":
                self._cache[name] = cholesky_solve_right(self.cross, self._cached("factor"))
            elif name == "inverse_factor":
                self._cache[name] = inverse_lower_factor(self._cached("factor"))
            elif name == "gram_eigh":
                self._cache[name] = _excited_eigh(self.gram)
            elif name == "span_inverse_factor":
                values, vectors, excited = self._cached("gram_eigh")
                if bool(excited.all()):
                    self._cache[name] = self._cached("inverse_factor")
                else:
                    weights = excited / (values + self.ridge).sqrt()
                    self._cache[name] = weights.unsqueeze(1) * vectors.T
        return self._cache[name]

    @property
    def unexcited_directions(self) -> torch.Tensor:
        """Orthonormal directions ``[d, k]`` of the feature space no datum has excited:
        ``Λ v = 0`` numerically (eigenvalue below ``UNEXCITED_RTOL`` × the largest). They come
        from identities of the library on the states the task reaches (Acrobot's
        ``cos²θ + sin²θ = 1``, exact) or near-identities on the range the data cover
        (MountainCar's ``sin v ≈ v`` for ``|v| ≤ 0.07``): every datum's features are
        (nearly) orthogonal to them, so a model's coefficients along them change (almost) no
        prediction there, and the ball's shape along them is the prior's, ``1 / α``."""
        _, vectors, excited = self._cached("gram_eigh")
        return vectors[:, excited == 0]

    @property
    def span_inverse_factor(self) -> torch.Tensor:
        """Like :attr:`inverse_factor`, restricted to the excited span: rows ``z F`` with
        ``z ~ N(0, I)`` have covariance ``(Λ + αI)⁻¹`` projected onto the range of ``Λ``
        (zero along :attr:`unexcited_directions`). Equals :attr:`inverse_factor` when every
        direction is excited."""
        return self._cached("span_inverse_factor")

    def _factor_and_center(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self._cached("factor"), self._cached("center")

    @property
    def version(self) -> int:
        """Increments whenever the statistics change (for caches built on the ball)."""
        return self._version

    @property
    def factor(self) -> torch.Tensor:
        """Lower Cholesky factor ``L`` of ``Λ + αI`` (jittered if numerically singular)."""
        return self._cached("factor")

    @property
    def inverse_factor(self) -> torch.Tensor:
        """``L⁻¹``: rows ``z L⁻¹`` with ``z ~ N(0, I)`` have covariance ``(Λ + αI)⁻¹``."""
        return self._cached("inverse_factor")

    @property
    def center(self) -> torch.Tensor:
        """``Ŵ = P (Λ + αI)⁻¹``, ``[p_S, d]`` float64."""
        return self._cached("center")

    def mahalanobis_sq(self, weights: torch.Tensor) -> torch.Tensor:
        """Per-row ``‖W_i − Ŵ_i‖²`` in the ``Λ + αI`` norm: ``[..., p, d] -> [..., p]``."""
        if weights.shape[-2:] != (self.n_states, self.n_features):
            raise ValueError(
                f"weights must be [..., {self.n_states}, {self.n_features}], "
                f"got {tuple(weights.shape)}"
            )
        factor, center = self._factor_and_center()
        return mahalanobis_sq(weights.to(torch.float64) - center, factor)

    def contains(self, weights: torch.Tensor, radius_sq: float) -> torch.Tensor:
        """Whether every row of ``W`` lies within squared radius ``radius_sq``: ``[...]`` bool."""
        if not radius_sq >= 0:
            raise ValueError(f"radius_sq must be >= 0, got {radius_sq}")
        return (self.mahalanobis_sq(weights) <= radius_sq).all(-1)

    def shape_logdet(self) -> float:
        """``log det (Λ + αI)⁻¹``: how big the ball is (it shrinks as data arrive)."""
        return float(-logdet_from_cholesky(self.factor))

    def shape_trace(self) -> float:
        """``tr (Λ + αI)⁻¹ = ‖L⁻¹‖²_F``, by one triangular solve."""
        return float(self.inverse_factor.pow(2).sum())

    @staticmethod
    def beta(delta: float, rho_max: float) -> float:
        """β(δ) of Theorem 3.2 (see :func:`confidence_radius`)."""
        return confidence_radius(delta, rho_max)

    def extra_repr(self) -> str:
        return (
            f"n_features={self.n_features}, n_states={self.n_states}, ridge={self.ridge}, "
            f"count={int(self.count)}"
        )


#: eigenvalues of Λ below this fraction of its largest eigenvalue count as zero
UNEXCITED_RTOL = 1e-9


def _excited_eigh(gram: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eigenvalues, eigenvectors (columns) and a 0/1 mask of the excited ones of ``Λ``."""
    values, vectors = torch.linalg.eigh(gram)
    largest = values.max().clamp_min(torch.finfo(values.dtype).tiny)
    return values, vectors, (values > UNEXCITED_RTOL * largest).to(values.dtype)
