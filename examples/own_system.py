"""Bring your own system: a task and an env written outside the package, trained with OSCAR.

The system is a controlled Van der Pol oscillator, ``ẍ = μ (1 - x²) ẋ - x + u``, stepped with
explicit Euler (``dt = 0.05``, ``μ = 1``): in ``(x, v, u)`` its one-step map is a sparse cubic
polynomial (2 equations with 2 and 4 terms), so SINDy's cubic library holds it exactly. The
task: bring the oscillator from a random state to rest at the origin (reward
``-(x² + 0.1 v² + 0.01 u²)``); an imagined episode ends where ``|x| > 4`` or ``|v| > 6``.

Everything the package needs is in this file and in ``own_system_conf/`` beside it:

1. a gymnasium env (:class:`VanDerPolEnv`) and a TorchRL env factory (:func:`make_vanderpol_env`);
2. the dynamics record (:func:`vanderpol_task`): the known reward, the goal (none), the limits,
   the library; the specs (action bounds) come from the env;
3. ``own_system_conf/env/vanderpol.yaml`` naming both by ``_target_``, and
   ``own_system_conf/paper/vanderpol_oscar.yaml`` with the training settings;
4. :func:`main`: compose with that folder on Hydra's search path and train.

Run it from any folder (``python examples/own_system.py``); the same run from the command line::

    oscar-train hydra.searchpath=[file://$PWD/examples/own_system_conf] env=vanderpol algo=oscar

with ``examples/`` on ``PYTHONPATH`` (so that ``own_system`` imports). See docs/own_system.md.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from torchrl_oscar.envs import make_gym_env
from torchrl_oscar.library import PolynomialFeatures
from torchrl_oscar.tasks import Task

ENV_ID = "own_system/VanDerPol-v0"
DT, MU, MAX_FORCE = 0.05, 1.0, 2.0
LIMITS = (4.0, 6.0)  # |x|, |v| inside which imagined episodes continue


class VanDerPolEnv(gym.Env):
    """The controlled Van der Pol oscillator as a gymnasium env (state ``[x, v]``, force ``u``)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-MAX_FORCE, MAX_FORCE, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-2.0, 2.0, size=2)
        return self.state.astype(np.float32), {}

    def step(self, action):
        x, v = self.state
        u = float(np.clip(action, -MAX_FORCE, MAX_FORCE)[0])
        reward = -(x * x + 0.1 * v * v + 0.01 * u * u)  # of the state before the step
        self.state = np.array([x + DT * v, v + DT * (MU * (1 - x * x) * v - x + u)])
        return self.state.astype(np.float32), reward, False, False, {}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=VanDerPolEnv)


def make_vanderpol_env(seed: int | None = None, *, max_steps: int, device="cpu"):
    """The env factory ``env.make`` names: called with ``seed``, ``max_steps`` and ``device``."""
    return make_gym_env(ENV_ID, seed, max_steps=max_steps, device=device)


def _reward(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    x, v = obs.double()[..., 0:1], obs.double()[..., 1:2]
    u = action.double()[..., 0:1].clamp(-MAX_FORCE, MAX_FORCE)
    return -(x * x + 0.1 * v * v + 0.01 * u * u)


def _never(next_obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(*next_obs.shape[:-1], 1, dtype=torch.bool, device=next_obs.device)


def _library() -> PolynomialFeatures:
    return PolynomialFeatures(n_inputs=3, degree=3)  # 1, x, v, u, ..., x² v, ...: 20 terms


def vanderpol_task() -> Task:
    """The dynamics record ``env.task`` names: known reward, goal, limits, library."""
    return Task(
        name="vanderpol",
        observation_names=("x", "v"),
        action_dim=1,
        limits_low=(-LIMITS[0], -LIMITS[1]),
        limits_high=LIMITS,
        reward_fn=_reward,
        terminated_fn=_never,
        library_fn=_library,
        max_episode_steps=100,
    )


def main(run_dir: Path) -> None:
    from torchrl_oscar.results import read_run
    from torchrl_oscar.training import compose, run, validate

    conf = Path(__file__).resolve().parent / "own_system_conf"
    cfg = compose(
        [
            f"hydra.searchpath=[file://{conf}]",
            "env=vanderpol",
            "algo=oscar",
            "logger=none",
            "progress=false",
            f"run_dir={run_dir}",
        ]
    )
    validate(cfg)
    run(cfg)
    metadata, rows = read_run(run_dir)
    for row in rows:
        print(f"{metadata.env} episode {int(row['episode'])}: return {row['return']:.1f}")
    fits = [line for line in (run_dir / "equations.txt").read_text().splitlines() if line]
    print("last SINDy fit:", *fits[-2:], sep="\n")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # `own_system` for the _target_s
    with tempfile.TemporaryDirectory() as tmp:
        main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tmp) / "vanderpol_oscar")
