"""OSCAR's model step (SINDyBallLearner) against a ridge solve written out: the ball is fed the
fitted model's predictions (Algorithm 2, eqs. 9–10), never the observed next states."""

from __future__ import annotations

import math

import pytest
import torch

from torchrl_oscar import ConfidenceBall, SINDyDynamics, get_task, make_env
from torchrl_oscar.modules import SINDyBallLearner

RIDGE = 1e-3


def _ridge_center(phi: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """``Ŵ = Σ ŝ′φᵀ (Σ φφᵀ + αI)⁻¹``, by a dense solve in float64."""
    gram = phi.T @ phi + RIDGE * torch.eye(phi.shape[1], dtype=torch.float64)
    return torch.linalg.solve(gram, phi.T @ targets).T


def _features(task, data):
    return task.library(torch.cat([data["observation"], data["action"]], -1).double())


def test_the_ball_holds_the_predictions_of_the_model_fitted_before_each_episode() -> None:
    torch.manual_seed(0)  # the rollouts' random actions
    task, env = get_task("mountaincar"), make_env("mountaincar", seed=0)
    sindy = SINDyDynamics(task.library, n_states=2, n_models=5, seed=0)
    model = SINDyBallLearner(task.library, sindy, ConfidenceBall(28, 2, ridge=RIDGE))
    warmup, episode = env.rollout(300), env.rollout(200)
    assert model.observe(0, warmup, warmup) == {} and model.fitted_at(0)
    first = sindy.predict(warmup["observation"], warmup["action"]).double()
    phi = _features(task, warmup)
    torch.testing.assert_close(model.ball.center, _ridge_center(phi, first), rtol=1e-6, atol=1e-9)
    assert not model.refit(0, warmup)  # not right after the first fit

    metrics = model.observe(1, episode, torch.cat([warmup, episode]))
    assert math.isfinite(metrics["model/one_step_error_ratio"])  # measured on the new episode
    predicted = sindy.predict(episode["observation"], episode["action"]).double()  # same model
    both_phi = torch.cat([phi, _features(task, episode)])
    want = _ridge_center(both_phi, torch.cat([first, predicted]))
    torch.testing.assert_close(model.ball.center, want, rtol=1e-6, atol=1e-9)
    observed = torch.cat([warmup, episode])["next", "observation"].double()
    assert not torch.allclose(model.ball.center, _ridge_center(both_phi, observed), atol=1e-6)

    before = sindy.coefficients.clone()
    assert model.refit(1, torch.cat([warmup, episode])) and int(sindy.n_fits) == 2
    assert not torch.equal(sindy.coefficients, before)  # refitted on all real data
    torch.testing.assert_close(model.ball.center, want, rtol=1e-6, atol=1e-9)  # ball untouched


def test_a_frozen_model_is_measured_but_stops_learning_and_a_mismatch_is_refused() -> None:
    torch.manual_seed(1)
    task, env = get_task("mountaincar"), make_env("mountaincar", seed=1)
    sindy = SINDyDynamics(task.library, n_states=2, n_models=3, seed=0)
    model = SINDyBallLearner(task.library, sindy, ConfidenceBall(28, 2), freeze_after=1)
    warmup, episode = env.rollout(200), env.rollout(100)
    model.observe(0, warmup, warmup)
    assert "model/one_step_mse" in model.observe(1, episode, torch.cat([warmup, episode]))
    assert int(model.ball.count) == 200 and not model.refit(1, torch.cat([warmup, episode]))
    with pytest.raises(ValueError, match=r"W of shape \[2, 5\]"):
        SINDyBallLearner(task.library, sindy, ConfidenceBall(5, 2))
