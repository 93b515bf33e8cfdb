"""Which model does the Acrobot policy still work with? (docs/acrobot.md)

OSCAR's actor reads ``s ‖ vec(W)``. In imagination ``W`` is a model Thompson-sampled from the
ball, ``N(Ŵ, β (Λ + αI)⁻¹)`` with ``β ~ U[0, λ]``; in the real environment (training and
evaluation) it is the ball centre ``Ŵ`` itself. This script loads one seed's checkpoints
(``SNAPSHOTS/ep<N>/``) and plays the *real* environment with the deterministic policy under
three inputs: the centre (what evaluation does), one sampled model per episode, and a fresh
sampled model every step (what imagination does). It also plays the same policy, from the
same start states, *in the model* (the centre, and a fresh sampled model every step, as the
model env does): a policy that keeps its model return while its real return falls is
exploiting the model's errors. And it reports how far the sampled models lie from the centre,
``‖W − Ŵ‖`` against ``‖Ŵ‖``.

Run: ``python scripts/acrobot_policy_inputs.py /work/runs15/snap/baseline/seed1 --config
/work/runs15/baseline/seed1/config.yaml``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from acrobot_model_drift import load_snapshot, snapshot_dirs
from omegaconf import OmegaConf
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import step_mdp

MODES = ("centre", "sampled per episode", "sampled per step")


@torch.no_grad()
def play(c, mode: str, seed: int) -> float:
    """One real episode of the deterministic policy with ``W_acting`` chosen by ``mode``."""
    env = c.eval_env
    env.set_seed(seed)
    td = env.reset()
    episode_model = c.sampler.sample(1)[0].to(td["W_acting"].dtype)
    total = 0.0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(env.max_steps):
            if mode == "sampled per episode":
                td["W_acting"] = episode_model
            elif mode == "sampled per step":
                td["W_acting"] = c.sampler.sample(1)[0].to(td["W_acting"].dtype)
            td = env.step(c.policy(td))
            total += float(td["next", "reward"])
            if bool(td["next", "done"]):
                break
            td = step_mdp(td)
    return total


@torch.no_grad()
def play_in_model(c, sampled: bool, seed: int) -> float:
    """The same episode in the model: ``s' = W φ(s, a)`` (renormalised), the task's reward,
    goal and Table-1 limits; the policy acts on ``s ‖ Ŵ`` as in the real env."""
    env, task = c.eval_env, c.task
    env.set_seed(seed)
    td = env.reset()
    state, center = td["observation"], c.ball.center.to(td["W_acting"].dtype)
    total = 0.0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(env.max_steps):
            td["observation"] = state
            action = c.policy(td)["action"]
            model = c.sampler.sample(1)[0].to(center.dtype) if sampled else center
            phi = c.library(torch.cat([state, action], -1).double()).to(center.dtype)
            nxt = task.renormalize(phi @ model.T)
            total += float(task.reward(state, action, nxt))
            if task.terminated(nxt).item() or task.out_of_limits(nxt).item():
                break
            state = nxt
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("snapshots", type=Path)
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    cfg = OmegaConf.load(args.config)
    snapshots = snapshot_dirs(args.snapshots)
    print(
        "| after episode | "
        + " | ".join(f"real return, {m}" for m in MODES)
        + " | model return, centre | model return, sampled per step | ‖W − Ŵ‖ / ‖Ŵ‖ |"
    )
    print("|---|" + "---|" * (len(MODES) + 3))
    for snapshot in snapshots:
        c = load_snapshot(cfg, snapshot)
        torch.manual_seed(0)
        cells = []
        for mode in MODES:
            returns = [play(c, mode, 1_000 + k) for k in range(args.episodes)]
            cells.append(f"{sum(returns) / len(returns):.0f}")
        for sampled in (False, True):
            returns = [play_in_model(c, sampled, 1_000 + k) for k in range(args.episodes)]
            cells.append(f"{sum(returns) / len(returns):.0f}")
        center = c.ball.center
        draws = c.sampler.sample(256).to(center.dtype)
        ratio = float((draws - center).flatten(1).norm(dim=1).mean() / center.norm())
        print(f"| {snapshot.name[2:]} | " + " | ".join(cells) + f" | {ratio:.3g} |")


if __name__ == "__main__":
    main()
