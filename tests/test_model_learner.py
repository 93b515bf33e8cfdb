"""OSCAR's model step (SINDyBallLearner) against a ridge solve written out: the ball is fed the
fitted model's predictions (Algorithm 2, eqs. 9–10), never the observed next states; its state
(and a model learner's of one's own) through a real TorchRL checkpoint."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from torchrl.checkpoint import Checkpoint

from torchrl_oscar import ConfidenceBall, SINDyDynamics, get_task, make_env
from torchrl_oscar.modules import SINDyBallLearner
from torchrl_oscar.modules.model_learner import ModelLearner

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


def test_the_learner_state_round_trips_through_a_torchrl_checkpoint(tmp_path) -> None:
    torch.manual_seed(2)
    task, env = get_task("mountaincar"), make_env("mountaincar", seed=2)

    def learner() -> SINDyBallLearner:
        sindy = SINDyDynamics(task.library, n_states=2, n_models=3, seed=0)
        return SINDyBallLearner(task.library, sindy, ConfidenceBall(28, 2, ridge=RIDGE))

    model, warmup = learner(), env.rollout(200)
    model.observe(0, warmup, warmup)
    model.sindy.input_names = ["x", "v", "a0"]
    Checkpoint(model=model).save(tmp_path / "checkpoint")
    restored = learner()
    Checkpoint(model=restored).load(tmp_path / "checkpoint", map_location="cpu")
    assert restored.is_fitted and restored.fitted_at(0) and not restored.fitted_at(1)
    assert torch.equal(restored.sindy.coefficients, model.sindy.coefficients)
    assert torch.equal(restored.ball.gram, model.ball.gram) and int(restored.ball.count) == 200
    torch.testing.assert_close(restored.ball.center, model.ball.center, rtol=0, atol=0)
    assert restored.sindy.equations() == model.sindy.equations()  # its input names too
    with pytest.raises(KeyError, match=r"lacks \['ball'\]"):
        learner().load_state_dict({"sindy": model.sindy.state_dict()})


class _CountingModel:
    """A model learner of one's own: SINDy and the ball's work, and a state of its own (the
    episodes it has observed), with ``state_dict`` / ``load_state_dict``."""

    def __init__(self, inner: SINDyBallLearner) -> None:
        self.inner, self.observed = inner, 0

    @property
    def is_fitted(self) -> bool:
        return self.inner.is_fitted

    def observe(self, episode, data, real) -> dict:
        self.observed += 1
        return self.inner.observe(episode, data, real)

    def fitted_at(self, episode: int) -> bool:
        return self.inner.fitted_at(episode)

    def refit(self, episode: int, real) -> bool:
        return self.inner.refit(episode, real)

    def metrics(self) -> dict[str, float]:
        return self.inner.metrics()

    def state_dict(self) -> dict:
        return {"inner": self.inner.state_dict(), "observed": self.observed}

    def load_state_dict(self, state: dict) -> None:
        self.inner.load_state_dict(state["inner"])
        self.observed = int(state["observed"])


def test_a_model_learner_of_ones_own_is_checkpointed_with_the_run(tmp_path) -> None:
    from training_utils import tiny

    from torchrl_oscar.training import compose
    from torchrl_oscar.training.checkpointing import RunCheckpoint
    from torchrl_oscar.training.factories import make_components

    cfg = compose(tiny("oscar", "mountaincar", tmp_path, "logger=none"))

    def components():
        c = make_components(cfg, get_task("mountaincar"))
        return dataclasses.replace(c, model=_CountingModel(c.model))

    c = components()
    assert isinstance(c.model, ModelLearner) and c.sindy is None  # the views: of the model
    data = c.env.rollout(60, break_when_any_done=False)
    c.model.observe(0, data, data)
    RunCheckpoint(tmp_path, c, {"episode": 1}, every=1).save(1, force=True)
    restored = components()
    assert RunCheckpoint(tmp_path, restored, {}, every=1).restore()
    assert restored.model.observed == 1 and restored.model.is_fitted
    assert torch.equal(restored.model.inner.ball.gram, c.model.inner.ball.gram)
    with pytest.raises(TypeError, match=r"Components.model \(object\) has no state_dict"):
        RunCheckpoint(tmp_path, dataclasses.replace(c, model=object()), {}, every=1)
