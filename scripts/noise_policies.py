"""What transition noise does by itself: the returns of policies that learn nothing.

Transition noise kicks the state every step, so on a task where reaching the goal is a matter of
pumping energy (Acrobot, MountainCar) noise can do part of the agent's work. Before reading a
learning curve under noise, this script measures that part: per task and noise family (at one
scale), the return and the goal rate of

- ``zero``: action 0 at every step (the noise alone moves the system);
- ``random``: actions uniform in ``[-1, 1]`` (the warm-up policy of every algorithm here).

The scales are those of the learning runs (``conf/experiment/noise_<task>.yaml``) and the ones
around them (:data:`SCALES`). Run: ``python scripts/noise_policies.py [--episodes 10]``; it
prints the Markdown table of ``docs/noise.md``. One env per cell: reset seed 0, noise seed 0.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_oscar.envs import make_env

SCALES = {"acrobot": (0.1, 0.2, 0.5), "mountaincar": (0.5, 1.0)}
FAMILIES = ("gaussian", "student_t", "mixture")


def _zero_action(td: TensorDictBase) -> TensorDictBase:
    return td.set("action", torch.zeros(1))


def episode_returns(
    task: str, family: str, scale: float, policy: str, episodes: int
) -> tuple[np.ndarray, np.ndarray]:
    """Returns and goal flags (``terminated`` at the last step) of ``episodes`` episodes."""
    noise = None if family == "none" else {"family": family, "scale": scale, "seed": 0}
    env = make_env(task, seed=0, noise=noise)
    torch.manual_seed(0)  # the random policy's actions (TorchRL samples them from the spec)
    returns, goals = [], []
    for _ in range(episodes):
        data = env.rollout(env.max_steps, policy=_zero_action if policy == "zero" else None)
        returns.append(float(data["next", "reward"].sum()))
        goals.append(bool(data["next", "terminated"][-1]))
    env.close()
    return np.array(returns), np.array(goals)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    print(f"{args.episodes} episodes per cell, 1 thread\n")
    print("| task | noise | policy | mean return ± std | min, max | goal reached |")
    print("|---|---|---|---|---|---|")
    for task, scales in SCALES.items():
        cells = [("none", 0.0)] + [(f, s) for s in scales for f in FAMILIES]
        for family, scale in cells:
            for policy in ("zero", "random"):
                r, goal = episode_returns(task, family, scale, policy, args.episodes)
                noise = "none" if family == "none" else f"{family} {scale:g}"
                print(
                    f"| {task} | {noise} | {policy} | {r.mean():.1f} ± {r.std(ddof=1):.1f} "
                    f"| {r.min():.1f}, {r.max():.1f} | {goal.sum()}/{goal.size} |",
                    flush=True,
                )
    print(f"\n{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
