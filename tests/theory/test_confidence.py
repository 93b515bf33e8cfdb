"""Confidence sets: β(δ) and β′(δ) cover W* at rate ≥ 1 − δ, Lemma 3.1 inclusion, Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from torchrl_oscar.theory.confidence import (
    EllipsoidSet,
    beta,
    beta_misspecified,
    oful_radius_sq,
)
from torchrl_oscar.theory.noise import GaussianNoise
from torchrl_oscar.theory.seqsew import (
    OnlineRidge,
    SeqSEW,
    excess_loss,
    optimal_tau,
    seqsew_regret_bound,
)

DELTA = 0.1
REPS = 200


def _coverage_floor(delta: float, reps: int) -> float:
    """The smallest empirical coverage a true rate of ``1 - δ`` explains (3 binomial sd)."""
    return 1.0 - delta - 3.0 * math.sqrt(delta * (1.0 - delta) / reps)


def _sparse_stream(
    rng: np.random.Generator, dim: int, sparsity: int, horizon: int, xi_inf: float = 0.0
) -> tuple[np.ndarray, ...]:
    """``y_t = x_tᵀθ* + ξ(x_t) + η_t`` with ``η ~ N(0, 1)`` (1-sub-Gaussian, a bounded-variation
    density) and ``|ξ| ≤ ξ∞``; online ridge predicts each ``y_t`` before it sees it.

    ``ξ(x) = ξ∞ sign(x_0)`` is no linear function of the features but correlates with ``x_0``,
    so the learner's predictions drift away from ``x θ*`` (what misspecification does).
    """
    theta = np.zeros(dim)
    active = rng.choice(dim, sparsity, replace=False)
    theta[active] = rng.choice([-1.0, 1.0], sparsity) * rng.uniform(0.7, 1.0, sparsity)
    x = rng.uniform(-1.0, 1.0, (horizon, dim))
    y = x @ theta + xi_inf * np.sign(x[:, 0]) + GaussianNoise(1.0).sample(rng, (horizon,))
    learner = OnlineRidge(dim)
    pred = np.empty(horizon)
    for t in range(horizon):
        pred[t] = learner.predict(x[t])
        learner.update(x[t], y[t])
    return theta, x, y, pred


def test_beta_covers_the_true_model_at_rate_one_minus_delta() -> None:
    """Theorem 3.2 as a property: over independent streams, ``Σ_{s≤t}(ŷ_s − x_sᵀθ*)² ≤ β_t(δ)``
    for every ``t`` and ``θ*`` lies in the Lemma 3.1 ellipsoid of radius ``β + ‖θ*‖²`` in at
    least a ``1 − δ`` fraction of them; the set is not vacuous (it excludes ``θ*`` moved by 2
    along an inactive coordinate).

    ``ρ`` is the learner's running excess loss ``ρ_t(θ*)`` (clipped at 0) rather than a
    worst-case bound: the proof (Lattimore & Szepesvári, Thm 23.4) only uses
    ``ρ_t(θ*) ≤ ρ``, so the realised value gives the tightest radius the theorem allows.
    """
    dim, sparsity, horizon = 6, 2, 300
    covered = inside = excluded = 0
    for rep in range(REPS):
        rng = np.random.default_rng(rep)
        theta, x, y, pred = _sparse_stream(rng, dim, sparsity, horizon)
        sq_err = np.cumsum((pred - x @ theta) ** 2)
        rho = np.maximum(excess_loss(y, pred, x, theta), 0.0)
        covered += all(q <= beta(DELTA, r) for q, r in zip(sq_err, rho, strict=True))
        cset = EllipsoidSet(dim, 1)
        for t in range(horizon):
            cset.update(x[t], pred[t : t + 1])
        radius = beta(DELTA, rho[-1]) + float(theta @ theta)
        inside += bool(cset.ellipsoid_distance_sq(theta[None])[0] <= radius)
        moved = theta.copy()
        moved[np.flatnonzero(theta == 0)[0]] += 2.0
        excluded += bool(cset.ellipsoid_distance_sq(moved[None])[0] > radius)
    floor = _coverage_floor(DELTA, REPS)
    assert covered / REPS >= floor, covered
    assert inside / REPS >= floor, inside
    assert excluded / REPS >= 0.95, excluded


def test_beta_prime_covers_the_true_model_under_misspecification() -> None:
    """Theorem 3.7 as a property: with ``|ξ| ≤ ξ∞`` the inflated radius ``β′(δ)`` keeps
    ``Σ_{s≤t}(ŷ_s − x_sᵀθ*)² ≤ β′`` for every ``t ≤ K`` in at least a ``1 − δ`` fraction of the
    streams, where ``β(δ)`` alone (the misspecification ignored) fails in most of them.
    ``ρ`` is the running excess loss as above."""
    dim, sparsity, horizon, xi_inf, reps = 6, 2, 1000, 0.5, 100
    covered = covered_plain = 0
    for rep in range(reps):
        rng = np.random.default_rng(10_000 + rep)
        theta, x, y, pred = _sparse_stream(rng, dim, sparsity, horizon, xi_inf)
        sq_err = np.cumsum((pred - x @ theta) ** 2)
        rho = np.maximum(excess_loss(y, pred, x, theta), 0.0)
        covered += all(
            q <= beta_misspecified(DELTA, r, horizon, xi_inf)
            for q, r in zip(sq_err, rho, strict=True)
        )
        covered_plain += all(q <= beta(DELTA, r) for q, r in zip(sq_err, rho, strict=True))
    assert covered / reps >= _coverage_floor(DELTA, reps), covered
    assert covered_plain / reps <= 0.5, covered_plain  # the stream needs β′'s extra term
    assert beta_misspecified(DELTA, 3.0, horizon, 0.0) == beta(DELTA, 3.0)


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.0, 1.5, float("nan")])
def test_bad_delta(bad: float) -> None:
    with pytest.raises(ValueError, match="delta"):
        beta(bad, 1.0)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="rho_max"):
        beta(0.1, -1.0)
    with pytest.raises(ValueError, match="xi_inf"):
        beta_misspecified(0.1, 1.0, 10, -0.1)
    s = EllipsoidSet(3, 2)
    with pytest.raises(ValueError, match="expected phi"):
        s.update(np.zeros(4), np.zeros(2))
    with pytest.raises(ValueError, match="radius_sq"):
        s.widths(np.zeros((1, 3)), np.array([1.0, -1.0]))


def test_lemma_3_1_identity_and_inclusion() -> None:
    # ‖θ̂-θ‖²_Λ + ‖θ̂‖² + Σ(ŷ - xᵀθ̂)² = ‖θ‖² + Σ(ŷ - xᵀθ)², hence eq. (5) ⊆ the ellipsoid.
    rng = np.random.default_rng(0)
    d, p = 6, 2
    s = EllipsoidSet(d, p)
    for _ in range(40):
        s.update(rng.normal(size=d), rng.normal(size=p))
    center = s.center()
    for _ in range(20):
        theta = rng.normal(size=(p, d)) * 2
        lhs = s.ellipsoid_distance_sq(theta) + (center**2).sum(1) + s.eq5_value(center)
        rhs = (theta**2).sum(1) + s.eq5_value(theta)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-8)
        assert np.all(s.ellipsoid_distance_sq(theta) <= s.eq5_value(theta) + (theta**2).sum(1))


def test_widths_are_support_function() -> None:
    # max over the ellipsoid of θᵀφ is Ŵφ + √r ‖φ‖_{Λ⁻¹}: check against the maximiser.
    rng = np.random.default_rng(1)
    d = 5
    s = EllipsoidSet(d, 1)
    for _ in range(15):
        s.update(rng.normal(size=d), rng.normal(size=1))
    phi = rng.normal(size=d)
    r = 3.0
    lam = s.precision.numpy()
    direction = np.linalg.solve(lam, phi)
    theta_max = s.center()[0] + math.sqrt(r) * direction / math.sqrt(phi @ direction)
    assert s.ellipsoid_distance_sq(theta_max[None])[0] == pytest.approx(r)
    width = s.widths(phi[None], np.array([r]))[0, 0]
    assert theta_max @ phi == pytest.approx(s.center()[0] @ phi + width)


def test_oful_radius_grows_with_d() -> None:
    small = oful_radius_sq(0.1, 0.2, 5 * math.log(1 + 100 / 5), 1.0)
    large = oful_radius_sq(0.1, 0.2, 50 * math.log(1 + 100 / 50), 1.0)
    assert large > small


def test_monte_carlo_coverage() -> None:
    """W* lies in the Lemma 3.1 ellipsoid at every round in at least a 1 - δ fraction of runs.

    Each run streams T rounds through SeqSEW (theoretical η, so Theorem 3.1's bound is the
    ρ_max used in β), feeds its predictions to the set and checks W* after every round. The
    excess loss of the Monte Carlo SeqSEW is also checked against ρ_max, which is what the
    coverage argument of Theorem 3.2 needs.
    """
    delta, d, d0, horizon, n_runs = 0.1, 10, 2, 50, 20
    misses = 0
    for run in range(n_runs):
        rng = np.random.default_rng(100 + run)
        theta = np.zeros(d)
        theta[rng.choice(d, d0, replace=False)] = rng.uniform(-1, 1, d0)
        x = rng.uniform(-1, 1, (horizon, d))
        half_width = 0.3
        y = x @ theta + rng.uniform(-half_width, half_width, horizon)
        y_bound = float(np.abs(theta).sum() + half_width)
        x_bound = math.sqrt(d)
        l1 = float(np.abs(theta).sum())
        tau = optimal_tau(horizon, x_bound, y_bound, d0, l1)
        rho_max = seqsew_regret_bound(horizon, x_bound, y_bound, d0, l1, tau)
        radius = beta(delta, rho_max) + float(theta @ theta)
        learner = SeqSEW(d, y_bound, tau=tau, n_chains=8, n_steps=5, seed=run)
        cset = EllipsoidSet(d, 1)
        preds = np.empty(horizon)
        inside = True
        for t in range(horizon):
            preds[t] = learner.predict(x[t])
            cset.update(x[t], preds[t : t + 1])
            learner.update(x[t], y[t])
            inside &= bool(cset.ellipsoid_distance_sq(theta[None])[0] <= radius)
        assert excess_loss(y, preds, x, theta)[-1] <= rho_max
        misses += not inside
    assert misses / n_runs <= delta
