"""``oscar-plot`` / ``python -m torchrl_oscar.plot``: a sweep's learning curves and results table.

Examples::

    oscar-plot multirun/fig2a_mountaincar_curves           # -> multirun/.../mountaincar.png
    oscar-plot multirun/fig2b_mountaincar_lambda --out docs/img/fig2b --table docs/fig2b.md

Reads every ``results.csv`` below the given folders, groups the runs by their metadata
(env, algorithm, λ) and writes one PNG per environment: mean ± 1 std across seeds per real
episode, one line per algorithm (or per λ in an ablation). Prints the results table (Markdown).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

from torchrl_oscar.analysis import (
    ALGO_LABELS,
    ENV_LABELS,
    GroupKey,
    RunResults,
    group_runs,
    load_runs,
    summary_table,
)
from torchrl_oscar.plotting import plot_learning_curves
from torchrl_oscar.tasks import TASK_NAMES, get_task

__all__ = ["main", "plot_sweep"]


def _title(env: str, keys: Sequence[GroupKey]) -> str:
    env_label = ENV_LABELS.get(env, env)
    algos = list(dict.fromkeys(k.algo for k in keys))
    if len(algos) == 1 and len(keys) > 1:  # one algorithm, several λ: an ablation
        return f"{ALGO_LABELS.get(algos[0], algos[0])} on {env_label}: ball scale λ"
    return f"{env_label}: " + " vs ".join(ALGO_LABELS.get(a, a) for a in algos)


def solved_returns(envs: Sequence[str]) -> dict[str, float | None]:
    """Each task's solving bar (:attr:`Task.solved_return`); ``None`` for unknown envs."""
    return {env: get_task(env).solved_return if env in TASK_NAMES else None for env in envs}


def plot_sweep(
    roots: Sequence[Path | str], out_dir: Path | str
) -> tuple[list[Path], str, list[RunResults]]:
    """Write ``<out_dir>/<env>.png`` for every env below ``roots``; return the PNGs, the
    Markdown results table and the runs read."""
    runs = load_runs(roots)
    groups = group_runs(runs)
    by_env: dict[str, dict[GroupKey, list[RunResults]]] = defaultdict(dict)
    for key, members in groups.items():
        by_env[key.env][key] = members
    bars = solved_returns(list(by_env))
    pngs = [
        plot_learning_curves(
            {key.label: members for key, members in env_groups.items()},
            Path(out_dir) / f"{env}.png",
            title=_title(env, list(env_groups)),
            solved_return=bars[env],
        )
        for env, env_groups in by_env.items()
    ]
    return pngs, summary_table(groups, bars), runs


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="oscar-plot", description=__doc__.split("\n\n")[0].split(": ", 1)[-1]
    )
    parser.add_argument("roots", nargs="+", type=Path, help="sweep folders or results.csv files")
    parser.add_argument(
        "--out", type=Path, help="folder for the PNGs (default: the first root's folder)"
    )
    parser.add_argument("--table", type=Path, help="also write the Markdown table to this file")
    args = parser.parse_args(argv)
    out = args.out or (args.roots[0] if args.roots[0].is_dir() else args.roots[0].parent)
    try:
        pngs, table, runs = plot_sweep(args.roots, out)
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    if args.table:
        args.table.parent.mkdir(parents=True, exist_ok=True)
        args.table.write_text(table + "\n")
    commits = sorted({r.commit for r in runs})
    print(table)
    print(f"\n{len(runs)} runs, commits {', '.join(commits)}")
    if len(commits) > 1:
        print("note: the runs come from different commits (the results.csv '# commit' lines)")
    for png in pngs:
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
