"""Does the Acrobot model forget the goal region as it is refitted? (docs/acrobot.md)

Loads one seed's checkpoints saved after several episodes (``SNAPSHOTS/ep<N>/``, each a
complete checkpoint folder, with the seed's ``config.yaml`` in ``--config``) and measures every
snapshot's model on one fixed set of real data, the newest snapshot's real replay buffer:

- *one-step error near the goal*: on the real transitions whose next state has
  ``Task.progress >= 0.75``, the mean squared error of E-SINDy's prediction and of the ball
  centre ``Ŵ φ(s, a)`` (the mean of the models imagination samples), relative to "next =
  current";
- *open-loop goal recall*: for each real episode that reached the goal, the ball centre replays
  the episode's last ``--horizon`` actions from the real state ``--horizon`` steps before the
  goal; recall is the fraction of such windows in which the imagined trajectory reaches the
  goal too (the imagined rollouts can only teach the critic a goal they can reach);
- the same recall for the models Thompson sampling draws at the run's ``λ`` (one draw per
  window and step, as the model env does).

With ``--baggings`` it also refits E-SINDy on the newest snapshot's data with fresh bootstrap
bags (pysindy's draws) and fresh Poisson bags, against the run's own model (Poisson bags kept
between fits since the first episode), and reports E-SINDy's own error and recall for each.

Run: ``python scripts/acrobot_model_drift.py /work/runs15/snap/baseline/seed0 --config
/work/runs15/baseline/seed0/config.yaml``.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from torchrl_oscar.tasks import get_task
from torchrl_oscar.training.checkpointing import CHECKPOINT_DIR, RunCheckpoint
from torchrl_oscar.training.factories import make_components


def load_snapshot(cfg, snapshot: Path):
    """The seed's components with ``snapshot`` loaded into them."""
    components = make_components(cfg, get_task(cfg.env.name))
    episode = int(re.sub(r"\D", "", snapshot.name))
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / CHECKPOINT_DIR / f"checkpoint-{episode:012d}"
        link.parent.mkdir()
        link.symlink_to(snapshot.resolve())
        state: dict = {}
        RunCheckpoint(Path(tmp), components, state, every=1).restore()
    return components


def snapshot_dirs(folder: Path) -> list[Path]:
    """The ``ep<N>`` checkpoint folders in ``folder``, by episode."""
    found = (p for p in folder.iterdir() if re.fullmatch(r"ep\d+", p.name))
    return sorted(found, key=lambda p: int(p.name[2:]))


def episodes_of(buffer) -> list[dict[str, torch.Tensor]]:
    """The real buffer's transitions cut into episodes (stored in order)."""
    data = buffer[: len(buffer)]
    ends = torch.nonzero(data["next", "done"].flatten()).flatten().tolist()
    out, start = [], 0
    for end in ends:
        part = data[start : end + 1]
        out.append(
            {
                "obs": part["observation"],
                "action": part["action"],
                "next": part["next", "observation"],
                "goal": bool(part["next", "terminated"][-1]),
            }
        )
        start = end + 1
    return out


def rollout_reaches_goal(task, step, start, actions) -> bool:
    state = start
    for action in actions:
        state = task.renormalize(step(state, action))
        if not torch.isfinite(state).all() or task.out_of_limits(state).item():
            return False
        if task.terminated(state).item():
            return True
    return False


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("snapshots", type=Path)
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--draws", type=int, default=5, help="Thompson draws per window")
    parser.add_argument("--baggings", action="store_true", help="refit with fresh bags too")
    args = parser.parse_args()
    cfg = OmegaConf.load(args.config)
    task = get_task(cfg.env.name)
    snapshots = snapshot_dirs(args.snapshots)
    newest = load_snapshot(cfg, snapshots[-1])
    episodes = episodes_of(newest.real_buffer)
    obs = torch.cat([e["obs"] for e in episodes])
    action = torch.cat([e["action"] for e in episodes])
    nxt = torch.cat([e["next"] for e in episodes])
    near = (task.progress(nxt) >= 0.75).flatten()
    windows = [
        (e["obs"][-args.horizon], e["action"][-args.horizon :])
        for e in episodes
        if e["goal"] and len(e["obs"]) >= args.horizon
    ]
    print(
        f"{len(episodes)} real episodes, {int(near.sum())} near-goal transitions, "
        f"{len(windows)} goal windows of {args.horizon} steps\n"
    )
    print(
        "| after episode | SINDy error / persistence near goal | centre error / persistence "
        "near goal | centre goal recall | sampled-model goal recall |"
    )
    print("|---|---|---|---|---|")
    persistence = (nxt[near] - obs[near]).pow(2).mean()
    for snapshot in snapshots:
        c = load_snapshot(cfg, snapshot)
        center = c.ball.center.to(torch.float64)

        def centre_step(s, a, center=center, c=c):
            phi = c.library(torch.cat([s, a], -1).double())
            return (phi @ center.T).to(s.dtype)

        sindy_err = (c.sindy.predict(obs[near], action[near]) - nxt[near]).pow(2).mean()
        centre_err = (centre_step(obs[near], action[near]) - nxt[near]).pow(2).mean()
        recall = sum(rollout_reaches_goal(task, centre_step, s, a) for s, a in windows)
        sampled = 0
        for s, a in windows:
            for _ in range(args.draws):
                models = c.sampler.sample(len(a)).to(torch.float64)  # one model per step
                steps = iter(models)

                def sampled_step(s_, a_, steps=steps, c=c):
                    phi = c.library(torch.cat([s_, a_], -1).double())
                    return (phi @ next(steps).T).to(s_.dtype)

                sampled += rollout_reaches_goal(task, sampled_step, s, a)
        n = max(1, len(windows))
        print(
            f"| {snapshot.name[2:]} | {float(sindy_err / persistence):.3g} | "
            f"{float(centre_err / persistence):.3g} | {recall / n:.2f} | "
            f"{sampled / (n * args.draws):.2f} |"
        )

    if args.baggings:
        compare_baggings(cfg, newest, obs, action, nxt, near, windows, persistence)


def compare_baggings(cfg, newest, obs, action, nxt, near, windows, persistence) -> None:
    """E-SINDy's own near-goal error and open-loop recall: the run's model against fresh fits
    on the same data with bootstrap and with Poisson bags."""
    task = get_task(cfg.env.name)
    models = {"run's model (Poisson bags kept since episode 1)": newest.sindy}
    for bagging in ("bootstrap", "poisson"):
        fresh = instantiate(cfg.algo.sindy, bagging=bagging)(
            library=task.library, n_states=task.obs_dim, seed=cfg.seed
        )
        models[f"fresh fit, {bagging} bags"] = fresh.fit(obs, action, nxt)
    print("\n| E-SINDy | active terms | error / persistence near goal | goal recall |")
    print("|---|---|---|---|")
    for name, sindy in models.items():
        error = (sindy.predict(obs[near], action[near]) - nxt[near]).pow(2).mean() / persistence
        recall = sum(rollout_reaches_goal(task, sindy.predict, s, a) for s, a in windows)
        print(
            f"| {name} | {sindy.n_active_terms} | {float(error):.3g} | "
            f"{recall / max(1, len(windows)):.2f} |"
        )


if __name__ == "__main__":
    main()
