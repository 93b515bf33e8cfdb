"""Evaluating a policy on the real environment, the same way for every algorithm."""

from __future__ import annotations

import numpy as np
import torch
from omegaconf import DictConfig
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["evaluate_policy"]


@torch.no_grad()
def evaluate_policy(env: EnvBase, policy, cfg: DictConfig, episode: int) -> float:
    """Mean return of ``policy``'s mode over ``eval_episodes`` real episodes of ``env``, from
    start states that depend on the seed and the episode only (every algorithm sees the same)."""
    returns = []
    for k in range(cfg.algo.eval_episodes):
        env.set_seed(cfg.seed * 100_003 + 50_000 + episode * 97 + k)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.rollout(
                env.max_steps, policy, break_when_any_done=True, auto_cast_to_device=True
            )
        returns.append(float(td["next", "reward"].sum()))
    return float(np.mean(returns))
