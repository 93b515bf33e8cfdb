"""Shared fixtures: real transitions from real environments (no fakes).

The suite has three tiers (markers registered in ``pyproject.toml``):

- unit (no marker): one component or one config at a time; ``make test-fast``;
- ``integration``: trains (``run``, the CLI, a sweep), starts processes (subprocesses, W&B's
  service, Ray), builds or installs the wheel, ``torch.compile``s, or runs a whole report
  (``oscar-plot``, a report script's bootstrap table) or an example; ``make test`` runs it with
  the unit tier;
- ``slow``: learning runs; ``make test-slow`` only.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest


def collect_mountaincar(n_transitions: int, seed: int) -> tuple[np.ndarray, ...]:
    """Random-policy transitions from gymnasium's MountainCarContinuous-v0, float64."""
    env = gym.make("MountainCarContinuous-v0")
    rng = np.random.default_rng(seed)
    obs, act, nxt = [], [], []
    s, _ = env.reset(seed=seed)
    episode = 0
    while len(obs) < n_transitions:
        a = rng.uniform(-1.0, 1.0, size=1).astype(np.float32)
        s2, _, terminated, truncated, _ = env.step(a)
        obs.append(s)
        act.append(a)
        nxt.append(s2)
        s = s2
        if terminated or truncated:
            episode += 1
            s, _ = env.reset(seed=seed + episode)
    env.close()
    return tuple(np.asarray(x, dtype=np.float64) for x in (obs, act, nxt))


@pytest.fixture(scope="session")
def mountaincar_2_episodes() -> tuple[np.ndarray, ...]:
    return collect_mountaincar(2 * 999, seed=0)


@pytest.fixture(scope="session")
def mountaincar_heldout() -> tuple[np.ndarray, ...]:
    return collect_mountaincar(999, seed=1000)


@pytest.fixture(scope="session")
def mountaincar_100k() -> tuple[np.ndarray, ...]:
    return collect_mountaincar(100_000, seed=7)
