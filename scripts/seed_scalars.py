"""Per seed, logged scalars averaged over a block of episodes, beside the seed's return.

Which seeds of a group differ, and in what: e.g. SAC's temperature α and the model's one-step
error on the Acrobot seeds that lost the goal (docs/results.md, Fig. 3b). Reads every run
below the given folders (:func:`~torchrl_oscar.analysis.load_runs`) and each run's CSV-logger
scalars (:meth:`~torchrl_oscar.analysis.RunResults.scalars`, keyed by episode).
Prints one line per seed: the mean training return over the block, the number of its episodes
that did not reach the goal (:meth:`~torchrl_oscar.tasks.Task.reached_goal`) and each
scalar's mean (``—`` where the run logged none in the block).

Run: ``python scripts/seed_scalars.py docs/runs/paper_acrobot/fig3b/lambda0.01_seeds5-9
--episodes 191 200 --scalars loss/alpha_value model/one_step_error_ratio``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from torchrl_oscar.analysis import RunResults, load_runs
from torchrl_oscar.tasks import get_task


def block_scalar(run: RunResults, name: str, first: int, last: int) -> float:
    """Mean of scalar ``name`` over episodes ``first..last``; NaN where it logged none."""
    values = [v for episode, v in run.scalars(name).items() if first <= episode <= last]
    return float(np.mean(values)) if values else float("nan")


def table(runs: Sequence[RunResults], scalars: Sequence[str], first: int, last: int) -> str:
    """The Markdown table, one line per seed (in group, then seed order)."""
    if not runs:
        raise ValueError("no runs found")
    for name in scalars:
        if all(run.scalar_file(name) is None for run in runs):
            found = sorted(
                {
                    str(p.relative_to(p.parents[1]).with_suffix(""))
                    for run in runs
                    for p in run.path.glob("**/scalars/*/*.csv")
                }
            )
            raise ValueError(f"no run logged the scalar {name!r}; logged: {found or 'none'}")
    header = ["group", "seed", f"mean return {first}–{last}", "episodes without the goal"]
    lines = ["| " + " | ".join([*header, *scalars]) + " |", "|" + "---|" * (4 + len(scalars))]
    for run in sorted(runs, key=lambda r: (r.key.label, r.metadata.seed)):
        rows = [row for row in run.rows if first <= row["episode"] <= last]
        if len(rows) < last - first + 1:
            raise ValueError(
                f"{run.path} has episodes {len(run.rows)}; the block {first}-{last} needs {last}"
            )
        task = get_task(run.metadata.env)
        goals = [task.reached_goal(row["return"], int(row["length"])) for row in rows]
        missed = "—" if None in goals else str(goals.count(False))
        cells = [run.key.label, str(run.metadata.seed)]
        cells += [f"{np.mean([row['return'] for row in rows]):.0f}", missed]
        values = [block_scalar(run, name, first, last) for name in scalars]
        cells += ["—" if np.isnan(v) else f"{v:.3g}" for v in values]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("roots", nargs="+", help="run or sweep folders")
    parser.add_argument(
        "--episodes",
        nargs=2,
        type=int,
        required=True,
        metavar=("FIRST", "LAST"),
        help="the block of episodes, e.g. 191 200",
    )
    parser.add_argument(
        "--scalars", nargs="+", required=True, help="scalar names, e.g. loss/alpha_value"
    )
    args = parser.parse_args(argv)
    first, last = args.episodes
    if not 1 <= first <= last:
        parser.error(f"--episodes {first} {last}: needs 1 <= FIRST <= LAST")
    print(table(load_runs(args.roots), args.scalars, first, last))


if __name__ == "__main__":
    main()
