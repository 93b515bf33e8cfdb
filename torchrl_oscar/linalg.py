"""Numerically robust linear algebra for confidence ellipsoids.

The Gram matrices of SINDy libraries are numerically singular (``cos² + sin² = 1``
gives exact null directions), so ``Λ + αI`` has condition numbers of 1e8–1e9. These
helpers never form an inverse: they factor once (Cholesky, with escalating jitter when
needed) and solve or sample through the triangular factor, in float64.
"""

from __future__ import annotations

import warnings

import torch

__all__ = [
    "cholesky_solve_right",
    "inverse_lower_factor",
    "logdet_from_cholesky",
    "mahalanobis_sq",
    "robust_cholesky",
    "sample_gaussian_rows",
]

_warned_jitter = False


def robust_cholesky(
    matrix: torch.Tensor,
    *,
    max_tries: int = 8,
    initial_jitter: float = 1e-12,
) -> tuple[torch.Tensor, float]:
    """Lower Cholesky factor of a symmetric PSD matrix, escalating jitter until it factors.

    The jitter added on the ``k``-th retry is ``initial_jitter * 10**k`` times the mean
    diagonal. A warning is issued once per process the first time jitter is needed.

    Args:
        matrix: ``[d, d]`` symmetric positive (semi-)definite matrix.
        max_tries: number of jitter escalations before giving up.
        initial_jitter: relative jitter of the first retry.

    Returns:
        ``(L, jitter)`` with ``L @ L.T == matrix + jitter * I`` and the absolute jitter used.

    Raises:
        ValueError: if the matrix is not square or not finite.
        torch.linalg.LinAlgError: if it does not factor even with the largest jitter.

    Examples:
        >>> L, jitter = robust_cholesky(torch.eye(3, dtype=torch.float64))
        >>> jitter
        0.0
    """
    global _warned_jitter
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise ValueError(
            f"robust_cholesky expects a square matrix, got shape {tuple(matrix.shape)}"
        )
    if not torch.isfinite(matrix).all():
        raise ValueError("robust_cholesky got a matrix with NaN or Inf entries")
    sym = 0.5 * (matrix + matrix.mT)
    factor, info = torch.linalg.cholesky_ex(sym)
    if int(info) == 0:
        return factor, 0.0
    scale = float(sym.diagonal().abs().mean().clamp_min(torch.finfo(sym.dtype).tiny))
    eye = torch.eye(sym.shape[0], dtype=sym.dtype, device=sym.device)
    for k in range(max_tries):
        jitter = initial_jitter * (10.0**k) * scale
        factor, info = torch.linalg.cholesky_ex(sym + jitter * eye)
        if int(info) == 0:
            if not _warned_jitter:
                warnings.warn(
                    f"Cholesky needed jitter {jitter:.3g} (matrix numerically singular); "
                    "further jitter warnings are suppressed",
                    RuntimeWarning,
                    stacklevel=2,
                )
                _warned_jitter = True
            return factor, jitter
    raise torch.linalg.LinAlgError(
        f"matrix of size {sym.shape[0]} did not factor even with jitter {jitter:.3g}"
    )


def cholesky_solve_right(rhs: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Solve ``X A = rhs`` for ``X`` given the lower factor ``L`` of the symmetric ``A``.

    Args:
        rhs: ``[p, d]`` right-hand side (e.g. the statistic ``P``).
        factor: ``[d, d]`` lower Cholesky factor of ``A``.

    Returns:
        ``[p, d]`` solution ``rhs @ A⁻¹`` computed by two triangular solves.
    """
    # X A = B  <=>  A X^T = B^T (A symmetric)
    return torch.cholesky_solve(rhs.mT, factor).mT


def mahalanobis_sq(delta: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Row-wise squared norm ``δ_i A δ_iᵀ`` for the matrix ``A = L Lᵀ``.

    Args:
        delta: ``[..., d]`` rows.
        factor: ``[d, d]`` lower Cholesky factor ``L`` of ``A``.

    Returns:
        ``[...]`` squared ``A``-norms, computed as ``‖δ L‖²``.
    """
    return (delta @ factor).pow(2).sum(-1)


def logdet_from_cholesky(factor: torch.Tensor) -> torch.Tensor:
    """``log det(A)`` from the lower Cholesky factor of ``A``."""
    return 2.0 * factor.diagonal().log().sum()


def inverse_lower_factor(factor: torch.Tensor) -> torch.Tensor:
    """``L⁻¹`` of a lower triangular factor, by one triangular solve against ``I``.

    Sampling through ``L⁻¹`` turns every draw into one dense product (fast in float32),
    while ``A⁻¹ = L⁻ᵀ L⁻¹`` itself is never formed.
    """
    eye = torch.eye(factor.shape[-1], dtype=factor.dtype, device=factor.device)
    return torch.linalg.solve_triangular(factor, eye, upper=False)


def sample_gaussian_rows(
    mean: torch.Tensor,
    inverse_factor: torch.Tensor,
    scale: torch.Tensor,
    *,
    generator: torch.Generator | None = None,
    deviation_dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Draw ``W`` with rows ``W_i ~ N(mean_i, scale · A⁻¹)`` where ``A = L Lᵀ``.

    Uses ``W_i = mean_i + sqrt(scale) · z_i L⁻¹`` with ``z_i`` standard normal rows:
    ``Cov((z L⁻¹)ᵀ) = L⁻ᵀ L⁻¹ = (L Lᵀ)⁻¹ = A⁻¹``. Runs in the dtype of ``mean``; pass
    ``mean`` and ``inverse_factor`` already cast (e.g. float32 copies of float64 results).

    Args:
        mean: ``[p, d]`` centre.
        inverse_factor: ``[d, d]`` inverse ``L⁻¹`` of the lower Cholesky factor of ``A``
            (see :func:`inverse_lower_factor`).
        scale: ``[n]`` non-negative variance multipliers, one per sample.
        generator: optional torch generator for reproducibility.
        deviation_dtype: round each draw's deviation ``W - mean`` to this dtype (e.g.
            ``torch.float16``) before adding the mean, so ``W - mean`` is exactly what a
            compact store keeps (:class:`~torchrl_oscar.envs.CompactModels`); ``None``: no
            rounding.

    Returns:
        ``[n, p, d]`` samples.
    """
    n = scale.shape[0]
    p, d = mean.shape
    z = torch.randn(n, p, d, dtype=mean.dtype, device=mean.device, generator=generator)
    std = scale.sqrt().to(mean.dtype).view(n, 1, 1)
    deviation = std * (z @ inverse_factor)
    if deviation_dtype is not None:
        deviation = deviation.to(deviation_dtype).to(mean.dtype)
    return mean + deviation
