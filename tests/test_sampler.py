"""ModelSampler: moments of the Thompson draws against their expectation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_oscar import ConfidenceBall, ModelSampler


@pytest.fixture
def ball() -> ConfidenceBall:
    rng = np.random.default_rng(0)
    phi = rng.standard_normal((200, 6)) * np.array([1.0, 3.0, 0.3, 1.0, 2.0, 0.5])
    y = phi @ rng.standard_normal((6, 2))
    b = ConfidenceBall(n_features=6, n_states=2, ridge=1e-2)
    b.update(torch.from_numpy(phi), torch.from_numpy(y))
    return b


def test_thompson_mean_and_whitened_covariance(ball: ConfidenceBall) -> None:
    lam, n = 0.5, 100_000
    sampler = ModelSampler(ball, scale=lam, dtype=torch.float64, seed=0)
    w = sampler.sample(n)
    assert w.shape == (n, 2, 6)
    # mean → Ŵ: each coordinate's std is sqrt(E[β] Σ_jj), so compare in whitened units
    whitened = (w - ball.center) @ ball.factor  # rows ~ sqrt(β) N(0, I)
    mean_err = whitened.mean(0).abs().max().item()
    assert mean_err < 5 * math.sqrt(lam / 2 / n)
    # covariance of whitened rows → E[β] I = (λ/2) I  (β ~ U[0, λ])
    flat = whitened.reshape(n * 2, 6)
    cov = flat.T @ flat / flat.shape[0]
    expected = lam / 2 * torch.eye(6, dtype=torch.float64)
    # Var of a sample 2nd moment of sqrt(β) z: E[β²] E[z⁴] = (λ²/3)·3 = λ² on the diagonal
    tol = 6 * lam / math.sqrt(flat.shape[0])
    assert (cov - expected).abs().max().item() < tol
    # β really is uniform on [0, λ]: E[‖row‖²]/d per model has mean λ/2 and spread
    per_model = whitened.pow(2).mean(dim=(1, 2))
    assert per_model.max().item() > 0.8 * lam and per_model.min().item() < 0.05 * lam


def test_fixed_mode_covariance_is_lambda(ball: ConfidenceBall) -> None:
    lam, n = 0.2, 50_000
    w = ModelSampler(ball, scale=lam, mode="fixed", dtype=torch.float64, seed=1).sample(n)
    flat = ((w - ball.center) @ ball.factor).reshape(-1, 6)
    cov = flat.T @ flat / flat.shape[0]
    assert (cov - lam * torch.eye(6, dtype=torch.float64)).abs().max() < 6 * lam * math.sqrt(
        2 / flat.shape[0]
    )


def test_scale_zero_and_center_mode_return_exactly_the_center(ball: ConfidenceBall) -> None:
    for sampler in (
        ModelSampler(ball, scale=0.0, dtype=torch.float64),
        ModelSampler(ball, scale=1.0, mode="center", dtype=torch.float64),
    ):
        w = sampler.sample(5)
        assert torch.equal(w, ball.center.expand(5, -1, -1))


def test_seeded_sampling_is_reproducible(ball: ConfidenceBall) -> None:
    a = ModelSampler(ball, scale=0.1, seed=3).sample(4)
    b = ModelSampler(ball, scale=0.1, seed=3).sample(4)
    c = ModelSampler(ball, scale=0.1, seed=4).sample(4)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.dtype == torch.float32


def test_forward_writes_one_model_per_batch_element(ball: ConfidenceBall) -> None:
    td = TensorDict({}, batch_size=[3, 4])
    out = ModelSampler(ball, scale=0.1, out_key=("model", "W"), seed=0)(td)
    assert out["model", "W"].shape == (3, 4, 2, 6)
    flat = out["model", "W"].reshape(12, -1)
    assert torch.unique(flat, dim=0).shape[0] == 12


def test_picks_up_ball_updates(ball: ConfidenceBall) -> None:
    sampler = ModelSampler(ball, scale=0.0, dtype=torch.float64)
    before = sampler.sample(1)[0].clone()
    ball.update(torch.ones(10, 6), torch.full((10, 2), 50.0))
    assert not torch.equal(sampler.sample(1)[0], before)


@pytest.mark.parametrize("scale", [-0.1, float("nan"), float("inf"), "big"])
def test_bad_scale_is_rejected(ball: ConfidenceBall, scale) -> None:
    with pytest.raises(ValueError, match="ball scale"):
        ModelSampler(ball, scale=scale)


def test_bad_mode_and_count(ball: ConfidenceBall) -> None:
    with pytest.raises(ValueError, match="mode"):
        ModelSampler(ball, scale=0.1, mode="optimistic")
    with pytest.raises(ValueError, match="number of models"):
        ModelSampler(ball, scale=0.1).sample(0)


def test_null_space_drop_is_the_keep_draw_when_everything_is_excited(ball) -> None:
    keep = ModelSampler(ball, scale=0.3, seed=4, dtype=torch.float64).sample(64)
    drop = ModelSampler(ball, scale=0.3, seed=4, dtype=torch.float64, null_space="drop")
    assert torch.equal(drop.sample(64), keep)


def test_null_space_drop_covariance_against_its_expectation() -> None:
    rng = np.random.default_rng(3)
    phi = rng.standard_normal((400, 5))
    phi[:, 3] = phi[:, 0] + phi[:, 1]  # an identity: one unexcited direction
    b = ConfidenceBall(n_features=5, n_states=2, ridge=1e-3)
    b.update(torch.from_numpy(phi), torch.from_numpy(phi[:, :2]))
    lam, n = 0.2, 60_000
    sampler = ModelSampler(b, scale=lam, mode="fixed", null_space="drop", dtype=torch.float64)
    delta = (sampler.sample(n) - b.center).reshape(-1, 5)
    v = b.unexcited_directions
    assert (delta @ v).abs().max() < 1e-9  # no noise along the identity
    projector = torch.eye(5, dtype=torch.float64) - v @ v.T
    expected = lam * projector @ torch.linalg.inv(b.precision) @ projector
    cov = delta.T @ delta / delta.shape[0]
    scale = expected.diagonal().sqrt()
    tol = 6 * math.sqrt(2 / delta.shape[0])  # on the correlation scale
    assert ((cov - expected) / (scale[:, None] * scale[None, :])).abs().max() < tol
    keep = ModelSampler(b, scale=lam, mode="fixed", dtype=torch.float64).sample(256) - b.center
    assert keep.flatten(1).norm(dim=1).mean() > 10 * delta.reshape(n, -1).norm(dim=1).mean()


def test_bad_null_space(ball: ConfidenceBall) -> None:
    with pytest.raises(ValueError, match=r"null_space must be one of \('keep', 'drop'\)"):
        ModelSampler(ball, scale=0.1, null_space="project")
