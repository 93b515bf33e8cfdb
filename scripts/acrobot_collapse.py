"""The Acrobot collapse, measured: does each seed keep the goal once it has reached it, and what
the logged diagnostics did around that moment (docs/acrobot.md).

Each ``NAME=ROOT`` names a folder of runs (e.g. a ``seed=[0,1,2]`` run's ``run_dir``). For every
seed it prints

- the retention criterion (:func:`torchrl_oscar.analysis.retention`): the first evaluation
  ``>= --reach`` and the lowest evaluation after it, ``held`` if that stays ``>= --floor``;
- the per-episode diagnostics the loop logs (CSV logger scalars), averaged over three windows:
  the 5 episodes up to the first success, the 15 after it, and the run's last 15 episodes.

and draws the evaluation returns and those diagnostics per episode, one line per seed.

Run: ``python scripts/acrobot_collapse.py baseline=/work/runs15/baseline fix=... --out
docs/img/acrobot_collapse.png``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from torchrl_oscar.analysis import RunResults, load_runs, retention

#: (scalar, label) drawn and tabulated
DIAGNOSTICS = (
    ("train/length", "real episode length"),
    ("imagined/steps", "N_m (imagined steps)"),
    ("imagined/goal_fraction", "imagined goal fraction"),
    ("imagined/near_goal_fraction", "imagined near-goal fraction"),
    ("critic/q_bias", "Q - MC return (real ep.)"),
    ("loss/qvalue", "Q loss"),
    ("loss/alpha_value", "alpha"),
    ("model/one_step_error_ratio", "model error / persistence"),
)
WINDOWS = ("before", "after", "last")


def window(run: RunResults, reached_at: int | None, which: str) -> range:
    last = run.episodes
    if which == "last":
        return range(max(1, last - 14), last + 1)
    if reached_at is None:
        return range(0)
    if which == "before":
        return range(max(1, reached_at - 4), reached_at + 1)
    return range(reached_at + 1, min(last, reached_at + 15) + 1)


def _mean(values: dict[int, float], episodes: range) -> float:
    picked = [values[e] for e in episodes if e in values and math.isfinite(values[e])]
    return float(np.mean(picked)) if picked else float("nan")


def _first_fall(run: RunResults, r) -> int | None:
    """Episode of the first evaluation below ``r.floor`` after ``r.reached_at``."""
    for row in run.rows:
        value = row["eval_return"]
        if row["episode"] > r.reached_at and not math.isnan(value) and value < r.floor:
            return int(row["episode"])
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="NAME=ROOT pairs")
    parser.add_argument("--reach", type=float, default=-150.0)
    parser.add_argument("--floor", type=float, default=-250.0)
    parser.add_argument("--out", type=Path, default=None, help="PNG of the curves")
    args = parser.parse_args()
    groups = {}
    for pair in args.runs:
        name, _, root = pair.rpartition("=")
        groups[name] = sorted(load_runs([root]), key=lambda r: r.seed)

    print(f"| run | seed | episodes | first eval >= {args.reach:g} | worst eval after | held |")
    print("|---|---|---|---|---|---|")
    for name, runs in groups.items():
        for run in runs:
            r = retention(run, args.reach, args.floor)
            worst = "-" if r.worst_after is None else f"{r.worst_after:g}"
            held = {None: "not reached", True: "yes", False: "**no**"}[r.held]
            print(
                f"| {name} | {run.seed} | {run.episodes} | {r.reached_at or '-'} | {worst} "
                f"| {held} |"
            )

    print("\n| run | seeds | reached | held | first evaluation < floor after reaching |")
    print("|---|---|---|---|---|")
    for name, runs in groups.items():
        results = [(run, retention(run, args.reach, args.floor)) for run in runs]
        falls = [_first_fall(run, r) for run, r in results if r.reached_at is not None]
        print(
            f"| {name} | {len(runs)} | {sum(r.reached_at is not None for _, r in results)} | "
            f"{sum(bool(r.held) for _, r in results)} | "
            f"{', '.join('-' if f is None else str(f) for f in falls) or '-'} |"
        )

    print("\nDiagnostics, mean over the 5 episodes up to the first success / the 15 after it /")
    print("the last 15 episodes:\n")
    print("| run | seed | " + " | ".join(label for _, label in DIAGNOSTICS) + " |")
    print("|---|---|" + "---|" * len(DIAGNOSTICS))
    for name, runs in groups.items():
        for run in runs:
            reached_at = retention(run, args.reach, args.floor).reached_at
            cells = []
            for scalar, _ in DIAGNOSTICS:
                values = run.scalars(scalar)
                means = [_mean(values, window(run, reached_at, w)) for w in WINDOWS]
                cells.append(" / ".join("-" if math.isnan(m) else f"{m:.3g}" for m in means))
            print(f"| {name} | {run.seed} | " + " | ".join(cells) + " |")

    if args.out is None:
        return
    panels = [("eval/return", "evaluation return"), *DIAGNOSTICS]
    fig, axes = plt.subplots(3, 3, figsize=(15, 10), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (scalar, label), ax in zip(panels, axes.flat, strict=True):
        for color, (name, runs) in zip(colors, groups.items(), strict=False):
            for i, run in enumerate(runs):
                values = run.scalars(scalar)
                episodes = sorted(values)
                ax.plot(
                    episodes,
                    [values[e] for e in episodes],
                    color=color,
                    alpha=0.8,
                    linestyle=("-", "--", ":", "-.")[i % 4],
                    marker="o" if scalar == "eval/return" else None,
                    markersize=3,
                    label=f"{name} seed {run.seed}",
                )
        ax.set_title(label)
        ax.grid(alpha=0.3)
    axes.flat[0].axhline(args.reach, color="grey", linewidth=0.8)
    axes.flat[0].axhline(args.floor, color="grey", linewidth=0.8, linestyle="--")
    axes.flat[0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("episode")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
