"""OSCAR's model step (Algorithm 2, lines 3–7, 12–13 and 32) as one object a loop calls.

:class:`SINDyBallLearner` owns the SINDy model and the confidence ball: after each real
episode it measures the current model on the new (held-out) episode and feeds the ball with
the model's *predictions* (not the observed next states, eqs. 9–10); after the warm-up it fits
SINDy on all real data once; after the Dyna phase it refits on all real data.

:class:`ModelLearner` is what the Dyna loop asks of a model learner; one of one's own is
checkpointed with the run through its ``state_dict`` / ``load_state_dict``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase

from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules.ball import ConfidenceBall
from torchrl_oscar.modules.sindy import SINDyDynamics

__all__ = ["ModelLearner", "SINDyBallLearner", "one_step_error"]


@runtime_checkable
class ModelLearner(Protocol):
    """What the Dyna loop calls on ``Components.model`` after each real episode: :meth:`observe`
    (then imagination once :attr:`is_fitted`), :meth:`refit`, :meth:`metrics`; and what the
    run's checkpoint saves and restores (:meth:`state_dict`, :meth:`load_state_dict`: the
    whole learnt state, tensors, numbers, strings and lists of them)."""

    @property
    def is_fitted(self) -> bool: ...

    def observe(self, episode: int, data: TensorDictBase, real) -> dict: ...

    def fitted_at(self, episode: int) -> bool: ...

    def refit(self, episode: int, real) -> bool: ...

    def metrics(self) -> dict[str, float]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def _transitions(data: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return data["observation"], data["action"], data["next", "observation"]


def one_step_error(
    sindy: SINDyDynamics, obs: torch.Tensor, action: torch.Tensor, nxt: torch.Tensor
) -> dict[str, float]:
    """One-step MSE of the model on data it was not fitted on, against ``next = current``."""
    with torch.no_grad():
        mse = (sindy.predict(obs.double(), action.double()) - nxt.double()).pow(2).mean()
    persistence = (obs.double() - nxt.double()).pow(2).mean()
    return {
        "model/one_step_mse": float(mse),
        "model/persistence_mse": float(persistence),
        "model/one_step_error_ratio": float(mse / persistence.clamp_min(1e-30)),
    }


class SINDyBallLearner:
    """SINDy dynamics and the confidence ball over its coefficients, learnt from real data.

    Args:
        library: the feature map ``φ(s, a)`` of the models (also SINDy's).
        sindy: the SINDy model (:class:`~torchrl_oscar.SINDyDynamics`) on ``library``.
        ball: the confidence ball over ``W`` (:class:`~torchrl_oscar.ConfidenceBall`).
        warmup_episodes: real episodes before the first fit.
        freeze_after: episode from which SINDy and the ball stop learning (a diagnosis);
            ``None``: never.

    A loop calls, per real episode: :meth:`observe` (then imagination, if
    :attr:`is_fitted`), :meth:`refit`, and reads :meth:`metrics` (:class:`ModelLearner`); a
    checkpoint saves :meth:`state_dict`: SINDy's and the ball's, SINDy's input names and the
    episode of the first fit.

    Examples:
        >>> from torchrl_oscar import ConfidenceBall, SINDyDynamics, get_task, make_env
        >>> task, env = get_task("mountaincar"), make_env("mountaincar", seed=0)
        >>> model = SINDyBallLearner(task.library, SINDyDynamics(task.library, n_states=2),
        ...                          ConfidenceBall(n_features=28, n_states=2))
        >>> warmup = env.rollout(200)
        >>> model.observe(0, warmup, warmup)  # the first fit; the ball gets its predictions
        {}
        >>> model.is_fitted, int(model.ball.count)
        (True, 200)
        >>> episode = env.rollout(100)  # held out: measured, then fed to the ball
        >>> sorted(model.observe(1, episode, torch.cat([warmup, episode])))[0]
        'model/one_step_error_ratio'
        >>> int(model.ball.count), model.refit(1, torch.cat([warmup, episode]))
        (300, True)
    """

    def __init__(
        self,
        library: FeatureLibrary,
        sindy: SINDyDynamics,
        ball: ConfidenceBall,
        *,
        warmup_episodes: int = 1,
        freeze_after: int | None = None,
    ) -> None:
        if (ball.n_states, ball.n_features) != (sindy.n_states, library.n_features):
            raise ValueError(
                f"the ball holds W of shape [{ball.n_states}, {ball.n_features}] but SINDy "
                f"and the library give [{sindy.n_states}, {library.n_features}]"
            )
        self.library, self.sindy, self.ball = library, sindy, ball
        self.warmup_episodes = int(warmup_episodes)
        self.freeze_after = freeze_after
        self._first_fit_at: int | None = None

    @property
    def is_fitted(self) -> bool:
        return self.sindy.is_fitted

    def frozen(self, episode: int) -> bool:
        """Whether the model stopped learning at ``episode`` (``freeze_after``)."""
        return self.freeze_after is not None and episode >= self.freeze_after

    def features(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.library(torch.cat([obs, action], -1).double())

    def _feed_ball(self, obs: torch.Tensor, action: torch.Tensor) -> None:
        """Eqs. 9–10: ``Λ += φφᵀ``, ``P += ŝ′φᵀ`` with ``ŝ′`` the fitted model's prediction."""
        self.ball.update(self.features(obs, action), self.sindy.predict(obs, action))

    def _fit(self, real) -> tuple[torch.Tensor, torch.Tensor]:
        obs, action, nxt = _transitions(real if isinstance(real, TensorDictBase) else real[:])
        self.sindy.fit(obs, action, nxt)
        return obs, action

    def observe(self, episode: int, data: TensorDictBase, real) -> dict:
        """After real episode ``episode`` (its transitions ``data``; ``real``: every real
        transition so far, ``data`` included, as a tensordict or a replay buffer, read only
        when fitting): the model's error on ``data`` and the ball
        update (lines 12–13); once the warm-up is over, the first fit on ``real`` and the ball
        fed with all of it (lines 3–7). Returns the metrics."""
        metrics: dict[str, float] = {}
        obs, action, nxt = _transitions(data)
        if self.is_fitted:
            metrics.update(one_step_error(self.sindy, obs, action, nxt))
            if not self.frozen(episode):
                self._feed_ball(obs, action)
        if not self.is_fitted and episode + 1 >= self.warmup_episodes:
            self._feed_ball(*self._fit(real))
            self._first_fit_at = episode
        return metrics

    def fitted_at(self, episode: int) -> bool:
        """Whether :meth:`observe` fitted the model for the first time after ``episode``."""
        return self._first_fit_at == episode

    def refit(self, episode: int, real) -> bool:
        """Line 32: refit SINDy on all real data after the Dyna phase of ``episode`` (not right
        after the first fit, nor once frozen). Returns whether it refitted."""
        if not self.is_fitted or self.fitted_at(episode) or self.frozen(episode):
            return False
        self._fit(real)
        return True

    def state_dict(self) -> dict[str, Any]:
        """SINDy's and the ball's states, SINDy's input names (its equations' names) and the
        episode of the first fit: all a resumed run needs to continue exactly."""
        names = self.sindy.input_names
        return {
            "sindy": self.sindy.state_dict(),
            "ball": self.ball.state_dict(),
            "input_names": None if names is None else list(names),
            "first_fit_at": self._first_fit_at,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Load what :meth:`state_dict` returned (tensors are copied into SINDy's and the
        ball's buffers, on their devices); ``first_fit_at`` may be absent (older checkpoints).

        Raises:
            KeyError: ``state`` lacks ``"sindy"`` or ``"ball"`` (named).
        """
        missing = [key for key in ("sindy", "ball") if key not in state]
        if missing:
            raise KeyError(f"SINDyBallLearner state lacks {missing} (it has {sorted(state)})")
        self.sindy.load_state_dict(state["sindy"])
        self.ball.load_state_dict(state["ball"])
        names = state.get("input_names")
        self.sindy.input_names = None if names is None else list(names)
        first = state.get("first_fit_at")
        self._first_fit_at = None if first is None else int(first)

    def metrics(self) -> dict[str, float]:
        """The model's size and the ball's shape (empty before the first fit)."""
        if not self.is_fitted:
            return {}
        return {
            "model/active_terms": float(self.sindy.n_active_terms),
            "ball/logdet_shape": self.ball.shape_logdet(),
            "ball/trace_shape": self.ball.shape_trace(),
            "ball/count": float(self.ball.count),
        }
