"""Episodes to solve under each noise family: the table of ``docs/noise.md``'s learning runs.

Reads every run below the given folders (``results.csv`` + ``run.json``; noisy and noise-free
runs alike), groups them by env, noise, algorithm and λ (:func:`~torchrl_oscar.analysis.
group_runs`) and prints, per group and over its first ``--episodes`` real episodes:

- per seed, the first episode whose training or evaluation return reaches the bar (the task's
  ``solved_return``, or ``--bar env=value``; ``—`` if none);
- per seed, the first episode that reached the goal at all
  (:meth:`~torchrl_oscar.tasks.Task.reached_goal`: Acrobot and MountainCar end at the goal);
- the mean training return of the last 10 episodes (mean ± std across seeds) and the fraction
  of those episodes that reached the goal.

Run: ``python scripts/noise_learning.py docs/runs/noise_acrobot docs/runs/acrobot_collapse/
tau05_nulldrop docs/runs/fig1b_acrobot_curves --episodes 40 --bar acrobot=-150``;
``--by comparison`` (repeatable) also groups by a config key, as ``oscar-plot --by`` does.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from torchrl_oscar.analysis import ENV_LABELS, RunResults, group_runs, label_by, load_runs
from torchrl_oscar.training.systems import saved_run_task

LAST = 10


def first_at_or_above(run: RunResults, bar: float, episodes: int) -> int | None:
    """First episode ≤ ``episodes`` whose training or evaluation return is ``>= bar``."""
    for row in run.rows[:episodes]:
        if row["return"] >= bar or row["eval_return"] >= bar:
            return int(row["episode"])
    return None


def _goals(run: RunResults, episodes: int) -> list[bool | None]:
    """Per training episode ≤ ``episodes``: did it reach the goal (``None``: no goal)."""
    task = saved_run_task(run.path, run.metadata.env)
    return [task.reached_goal(row["return"], int(row["length"])) for row in run.rows[:episodes]]


def first_goal(run: RunResults, goals: Sequence[bool | None]) -> int | None:
    """First training episode that reached the goal, from the run's :func:`_goals`."""
    return next((int(run.rows[i]["episode"]) for i, goal in enumerate(goals) if goal), None)


def _seeds(values: Sequence[int | None]) -> str:
    return ", ".join("—" if v is None else str(v) for v in values)


def table(runs: list[RunResults], episodes: int, bars: dict[str, float]) -> str:
    """The Markdown table, one line per group."""
    lines = [
        f"| env | group | seeds | episodes | first ≥ bar (per seed) | first goal (per seed) "
        f"| mean return, last {LAST} | goal rate, last {LAST} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, members in group_runs(runs).items():
        bar = bars.get(key.env, members[0].solved_return)
        reached = [len(run.rows[:episodes]) for run in members]
        solved = [first_at_or_above(run, bar, episodes) for run in members]
        per_episode = [_goals(run, episodes) for run in members]  # builds each run's task once
        goals = [first_goal(run, g) for run, g in zip(members, per_episode, strict=True)]
        last = [run.column("return")[:episodes][-LAST:] for run in members]
        means = [float(np.mean(r)) for r in last]
        spread = f" ± {np.std(means, ddof=1):.0f}" if len(means) > 1 else ""
        last_goals = [g[-LAST:] for g in per_episode]
        no_goal = any(None in goals_ for goals_ in last_goals)  # a task without a goal
        goal_rate = "—" if no_goal else f"{np.mean([np.mean(g) for g in last_goals]):.0%}"
        span = (
            f"{min(reached)}" if min(reached) == max(reached) else f"{min(reached)}–{max(reached)}"
        )
        lines.append(
            f"| {ENV_LABELS.get(key.env, key.env)} | {key.label} | {len(members)} | {span} "
            f"| {_seeds(solved)} (bar {bar:g}) | {_seeds(goals)} "
            f"| {np.mean(means):.0f}{spread} | {goal_rate} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("roots", nargs="+", help="run or sweep folders")
    parser.add_argument("--episodes", type=int, default=10**9, help="use the first N episodes")
    parser.add_argument("--bar", action="append", default=[], help="env=value, e.g. acrobot=-150")
    parser.add_argument(
        "--by",
        action="append",
        default=[],
        metavar="KEY",
        help="also group by this key of each run's config.yaml (repeatable), e.g. comparison",
    )
    args = parser.parse_args(argv)
    bars = {}
    for item in args.bar:
        env, _, value = item.partition("=")
        bars[env] = float(value)
    runs, notes = label_by(load_runs(args.roots), args.by)
    print(table(runs, args.episodes, bars))
    for note in notes:
        print(f"note: {note}")


if __name__ == "__main__":
    main()
