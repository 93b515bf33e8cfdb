"""The real actions a run took, per episode: their mean and the share of steps at the action
bound (``|a| >= 0.95`` of it), read from the real replay buffer of the run's newest checkpoint.
It shows whether a deterministic actor has saturated at a bound (bang at +2 on Pendulum, the
known failure of DDPG-style actors whose tanh then passes almost no gradient).

Run: ``python scripts/real_actions.py docs-or-runs/oscar_loss_pendulum/td3/seed0 [...]`` (a
seed folder holding ``checkpoints/``; the bound comes from the run's own env, built from its
``config.yaml``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.checkpoint import Checkpoint

from torchrl_oscar.results import CONFIG_FILE, read_run
from torchrl_oscar.training.checkpointing import find_checkpoints
from torchrl_oscar.training.systems import make_real_envs

#: a step is "at the bound" when ``|a|`` is at least this share of the bound
AT_BOUND = 0.95


def episode_actions(run_dir: Path) -> tuple[list[torch.Tensor], float]:
    """The newest checkpoint's real actions split by ``results.csv``'s episode lengths, and
    the env's action bound (its action spec's largest ``|high|``)."""
    found = find_checkpoints(run_dir)
    if found.path is None:
        raise FileNotFoundError(f"{run_dir}: no intact checkpoint (the actions live in one)")
    state = Checkpoint.read_component(found.path, "real_buffer_rows")
    actions = state["rows"]["action"][: int(state["length"])]
    lengths = [int(row["length"]) for row in read_run(run_dir)[1]]
    cut, episodes = 0, []
    for length in lengths:
        if cut + length > actions.shape[0]:
            break  # episodes logged after the checkpoint
        episodes.append(actions[cut : cut + length])
        cut += length
    env, eval_env = make_real_envs(OmegaConf.load(run_dir / CONFIG_FILE))
    try:
        bound = float(env.action_spec.space.high.abs().max())
    finally:
        env.close()
        eval_env.close()
    return episodes, bound


def table(run_dirs: list[Path]) -> str:
    """One Markdown row per run: each episode as ``mean action / share at the bound``."""
    lines = ["| run | per episode: mean action / share of steps at the bound |", "|---|---|"]
    for run_dir in run_dirs:
        episodes, bound = episode_actions(run_dir)
        cells = [
            f"{a.mean():+.1f} / {(a.abs() >= AT_BOUND * bound).float().mean():.0%}"
            for a in episodes
        ]
        lines.append(f"| {run_dir} (bound ±{bound:g}) | {', '.join(cells)} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="seed folders holding checkpoints/")
    print(table(parser.parse_args().runs))


if __name__ == "__main__":
    main()
