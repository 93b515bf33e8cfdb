"""What the loops measure besides the returns: phase times, the critic against the real
episode's Monte-Carlo returns, and the real episode's own numbers."""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from collections.abc import Iterator

import torch
from tensordict import TensorDictBase

from torchrl_oscar.tasks import Task

__all__ = ["PhaseTimer", "critic_on_real_episode", "discounted_returns", "real_episode_metrics"]


class PhaseTimer:
    """Wall time per named phase, reported as ``time/<phase>``."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    @contextlib.contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - start

    def metrics(self) -> dict[str, float]:
        return {f"time/{k}": v for k, v in self.seconds.items()}


def discounted_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """Monte-Carlo returns ``G_t = r_t + γ G_{t+1}`` of one episode, ``G_T = 0`` after its
    last step (a truncated episode is not bootstrapped)."""
    values = rewards.double().tolist()
    running = 0.0
    for t in range(len(values) - 1, -1, -1):
        running = values[t] + gamma * running
        values[t] = running
    return torch.tensor(values, dtype=torch.float64)


def critic_on_real_episode(learner, slot: int, data: TensorDictBase, gamma: float) -> dict:
    """The critic on the states and actions of the episode just collected, against the
    discounted returns that followed them: ``critic/q_bias`` > 0 is overestimation (the
    start of divergence), at the episode's own policy and, for OSCAR, ``W = Ŵ``. Empty for a
    learner whose loss has no Q-network to read."""
    q = learner.q_values(slot, data)
    if q is None:
        return {}
    q = q.double()
    returns = discounted_returns(data["next", "reward"].reshape(-1).cpu(), float(gamma))
    returns = returns.to(q.device)
    return {
        "critic/q_real": float(q.mean()),
        "critic/mc_return": float(returns.mean()),
        "critic/q_bias": float((q - returns).mean()),
        "critic/q_start": float(q[0]),
        "critic/mc_return_start": float(returns[0]),
    }


def real_episode_metrics(task: Task, data: TensorDictBase) -> dict[str, float]:
    """The real episode's return, length and (where the task has one) its best progress."""
    metrics = {"train/return": float(data["next", "reward"].sum()), "train/length": data.shape[0]}
    progress = task.progress(data["next", "observation"])
    if progress is not None:
        metrics["train/progress_max"] = float(progress.max())
    return metrics
