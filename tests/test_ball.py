"""ConfidenceBall against independent references (numpy ridge solve, brute force)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from torchrl_oscar import ConfidenceBall, ModelSampler, SINDyDynamics
from torchrl_oscar.library import polynomial_fourier_library
from torchrl_oscar.modules import confidence_radius


def _random_data(n: int, d: int, p: int, seed: int):
    rng = np.random.default_rng(seed)
    phi = rng.standard_normal((n, d))
    y = phi @ rng.standard_normal((d, p)) + 0.1 * rng.standard_normal((n, p))
    return phi, y


def test_center_equals_a_ridge_solve_by_lstsq() -> None:
    phi, y = _random_data(300, 12, 3, seed=0)
    alpha = 1e-3
    ball = ConfidenceBall(n_features=12, n_states=3, ridge=alpha)
    ball.update(torch.from_numpy(phi), torch.from_numpy(y))
    # min ‖Φ Wᵀ − Y‖² + α‖W‖²  ⇔  lstsq on the augmented system [Φ; √α I] Wᵀ = [Y; 0]
    aug_x = np.vstack([phi, math.sqrt(alpha) * np.eye(12)])
    aug_y = np.vstack([y, np.zeros((12, 3))])
    ref = np.linalg.lstsq(aug_x, aug_y, rcond=None)[0].T
    np.testing.assert_allclose(ball.center.numpy(), ref, rtol=0, atol=1e-8)


def test_batched_update_equals_sequential_updates() -> None:
    phi, y = _random_data(64, 7, 2, seed=1)
    batched = ConfidenceBall(7, 2)
    batched.update(torch.from_numpy(phi), torch.from_numpy(y))
    single = ConfidenceBall(7, 2)
    for row_phi, row_y in zip(phi, y, strict=True):
        single.update(torch.from_numpy(row_phi), torch.from_numpy(row_y))  # single rows
    torch.testing.assert_close(batched.gram, single.gram, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(batched.cross, single.cross, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(batched.center, single.center, rtol=1e-10, atol=1e-10)
    assert int(batched.count) == int(single.count) == 64


def test_float32_inputs_accumulate_in_float64() -> None:
    phi, y = _random_data(10, 4, 1, seed=2)
    ball = ConfidenceBall(4, 1)
    ball.update(torch.from_numpy(phi).float(), torch.from_numpy(y).float())
    assert ball.gram.dtype == torch.float64 and ball.center.dtype == torch.float64


def test_mahalanobis_and_membership_against_brute_force() -> None:
    phi, y = _random_data(100, 5, 2, seed=3)
    ball = ConfidenceBall(5, 2, ridge=0.5)
    ball.update(torch.from_numpy(phi), torch.from_numpy(y))
    w = ball.center + 0.01 * torch.randn(4, 2, 5, dtype=torch.float64)
    precision = phi.T @ phi + 0.5 * np.eye(5)
    delta = (w - ball.center).numpy()
    brute = np.einsum("bpi,ij,bpj->bp", delta, precision, delta)
    np.testing.assert_allclose(ball.mahalanobis_sq(w).numpy(), brute, rtol=1e-9)
    radius = float(np.median(brute.max(-1)))
    np.testing.assert_array_equal(ball.contains(w, radius).numpy(), brute.max(-1) <= radius)
    assert ball.contains(ball.center, 0.0)


def test_shape_statistics_against_dense_computation() -> None:
    phi, y = _random_data(50, 6, 1, seed=4)
    ball = ConfidenceBall(6, 1, ridge=0.1)
    ball.update(torch.from_numpy(phi), torch.from_numpy(y))
    shape = np.linalg.inv(phi.T @ phi + 0.1 * np.eye(6))
    assert ball.shape_logdet() == pytest.approx(np.linalg.slogdet(shape)[1], rel=1e-9)
    assert ball.shape_trace() == pytest.approx(np.trace(shape), rel=1e-9)


def test_beta_of_theorem_3_2() -> None:
    rho, delta = 4.0, 0.05
    expected = 1 + 2 * rho + 32 * math.log((math.sqrt(8) + math.sqrt(1 + rho)) / delta)
    assert ConfidenceBall.beta(delta, rho) == pytest.approx(expected, rel=1e-15)
    assert confidence_radius(0.1, 0.0) < confidence_radius(0.01, 0.0)
    with pytest.raises(ValueError, match="delta"):
        confidence_radius(1.5, 1.0)
    with pytest.raises(ValueError, match="rho_max"):
        confidence_radius(0.1, -1.0)


def test_numerically_singular_gram_of_100k_mountaincar_transitions(mountaincar_100k) -> None:
    """cos²+sin² gives exact null directions: cond(Λ + αI) ~ 1e9 must still factor."""
    s, a, s_next = mountaincar_100k
    lib = polynomial_fourier_library(3).double()
    sindy = SINDyDynamics(lib, n_states=2, n_models=2).fit(s[:5000], a[:5000], s_next[:5000])
    phi = lib(torch.from_numpy(np.concatenate([s, a], 1)))
    predictions = sindy.predict(torch.from_numpy(s), torch.from_numpy(a))
    ball = ConfidenceBall(28, 2, ridge=1e-3)
    ball.update(phi, predictions)
    cond = torch.linalg.cond(ball.precision).item()
    print(f"cond(Λ + αI) at 100k MountainCar transitions: {cond:.3g}")
    assert cond > 1e8
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        center = ball.center
        draws = ModelSampler(ball, scale=0.1, seed=0).sample(256)
    assert torch.isfinite(center).all() and torch.isfinite(draws).all()
    # the centre is still the ridge solution (independent reference: lstsq, augmented system)
    aug_x = np.vstack([phi.numpy(), math.sqrt(1e-3) * np.eye(28)])
    aug_y = np.vstack([predictions.numpy(), np.zeros((28, 2))])
    ref = np.linalg.lstsq(aug_x, aug_y, rcond=None)[0].T
    np.testing.assert_allclose((phi @ center.T).numpy(), phi.numpy() @ ref.T, rtol=0, atol=1e-8)


def test_state_dict_round_trip_invalidates_the_cache() -> None:
    phi, y = _random_data(40, 3, 2, seed=5)
    ball = ConfidenceBall(3, 2)
    ball.update(torch.from_numpy(phi), torch.from_numpy(y))
    other = ConfidenceBall(3, 2)
    _ = other.center  # cache the empty ball's centre
    other.load_state_dict(ball.state_dict())
    torch.testing.assert_close(other.center, ball.center)
    other.reset()
    assert torch.count_nonzero(other.center) == 0


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="ridge"):
        ConfidenceBall(3, 1, ridge=0.0)
    with pytest.raises(ValueError, match="ridge"):
        ConfidenceBall(3, 1, ridge=float("nan"))
    ball = ConfidenceBall(3, 2)
    with pytest.raises(ValueError, match=r"features must be \[N, 3\]"):
        ball.update(torch.zeros(5, 4), torch.zeros(5, 2))
    with pytest.raises(ValueError, match=r"targets must be \[5, 2\]"):
        ball.update(torch.zeros(5, 3), torch.zeros(5, 1))
    with pytest.raises(ValueError, match="1 of 5 rows have NaN"):
        ball.update(torch.zeros(5, 3), torch.tensor([[0.0, 0.0]] * 4 + [[float("inf"), 0.0]]))
    with pytest.raises(ValueError, match=r"weights must be \[..., 2, 3\]"):
        ball.mahalanobis_sq(torch.zeros(2, 3, 2))


def _ball_with_an_identity(seed: int = 0) -> tuple[ConfidenceBall, torch.Tensor]:
    """Features whose 4th column is the sum of the first two: one unexcited direction."""
    phi, y = _random_data(300, 5, 2, seed)
    phi[:, 3] = phi[:, 0] + phi[:, 1]
    ball = ConfidenceBall(n_features=5, n_states=2, ridge=1e-3)
    ball.update(torch.from_numpy(phi), torch.from_numpy(y))
    return ball, torch.from_numpy(phi)


def test_unexcited_directions_are_the_library_identities() -> None:
    ball, phi = _ball_with_an_identity()
    v = ball.unexcited_directions
    assert v.shape == (5, 1)
    expected = torch.tensor([1.0, 1.0, 0.0, -1.0, 0.0], dtype=torch.float64) / math.sqrt(3)
    assert abs(float(v[:, 0] @ expected)) == pytest.approx(1.0, abs=1e-9)
    assert (phi @ v).abs().max() < 1e-9
    full, _ = _random_data(300, 5, 2, 1)
    ball.reset()
    ball.update(torch.from_numpy(full), torch.zeros(300, 2, dtype=torch.float64))
    assert ball.unexcited_directions.shape == (5, 0)


def test_span_inverse_factor_is_the_shape_projected_onto_the_data_span() -> None:
    ball, phi = _ball_with_an_identity()
    factor = ball.span_inverse_factor
    shape = torch.linalg.inv(ball.precision)  # dense reference
    v = ball.unexcited_directions
    projector = torch.eye(5, dtype=torch.float64) - v @ v.T
    torch.testing.assert_close(factor.T @ factor, projector @ shape @ projector)
    # along every datum the spread is the full ball's: predictions on the data do not change
    torch.testing.assert_close(
        ((phi @ factor.T) ** 2).sum(1), ((phi @ shape) * phi).sum(1), rtol=1e-9, atol=1e-12
    )
    # nothing is unexcited: exactly the Cholesky inverse factor
    full, y = _random_data(300, 5, 2, 1)
    other = ConfidenceBall(n_features=5, n_states=2)
    other.update(torch.from_numpy(full), torch.from_numpy(y))
    assert torch.equal(other.span_inverse_factor, other.inverse_factor)


def test_acrobot_library_has_three_exact_identities_on_real_states() -> None:
    """cos²θ + sin²θ = 1 for both angles (and one more identity among the library's products):
    real Acrobot data never excite these directions and excite every other one."""
    from torchrl_oscar import get_task, make_env

    env = make_env("acrobot", seed=0)
    td = env.rollout(2000, break_when_any_done=False)  # random torques
    task = get_task("acrobot")
    phi = task.library.double()(torch.cat([td["observation"], td["action"]], -1).double())
    ball = ConfidenceBall(phi.shape[1], task.obs_dim, ridge=1e-3)
    ball.update(phi, td["next", "observation"].double())
    v = ball.unexcited_directions
    assert v.shape[1] == 3
    assert (phi @ v).abs().max() < 1e-6  # exact up to the float32 observations
    values = torch.linalg.eigvalsh(ball.gram)
    assert values[3] > 1e6 * values[:3].abs().max()  # a wide gap to the excited directions
