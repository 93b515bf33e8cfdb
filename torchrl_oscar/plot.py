"""``oscar-plot`` / ``python -m torchrl_oscar.plot``: a sweep's learning curves and results tables.

Examples::

    oscar-plot multirun/fig2a_mountaincar_curves           # -> multirun/.../mountaincar.png
    oscar-plot multirun/fig2b_mountaincar_lambda --out docs/img/fig2b --table docs/fig2b.md

Reads every run (``results.csv`` + ``run.json``) below the given folders, groups the runs by
their ``run.json`` (env, transition noise, algorithm, λ) and writes two PNGs per environment
and noise, one line per algorithm (or per λ in an ablation): ``<env>.png``, mean ± 1 std
across seeds per real episode, and ``<env>_iqm.png``, the IQM across seeds with 95 %
stratified-bootstrap CIs (``<env>_<family><scale>.png`` for noisy runs, e.g.
``acrobot_laplace0.5.png``).
Prints the results table (Markdown; mean ± std and IQM [95 % CI] of each score), the
probability of improvement of OSCAR over each baseline of the same env and noise (both cut to
the shorter group's episodes), and the commits that wrote the runs. Each env's solving bar
is its runs' ``run.json`` ``solved_return``.
A seed that stopped after holding the goal (``stop_when_held``) is carried forward at its held
level to its group's length, dashed, and the table's ``episodes`` cell says how many were.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from torchrl_oscar.analysis import (
    ALGO_LABELS,
    BOOTSTRAP_REPS,
    BOOTSTRAP_SEED,
    CURVE_REPS,
    ENV_LABELS,
    GroupKey,
    RunResults,
    carry_forward_held,
    commit_counts,
    group_runs,
    improvement_table,
    improvements,
    load_runs,
    solved_returns,
    summary_table,
)
from torchrl_oscar.figures import plot_iqm_curves, plot_learning_curves

__all__ = ["SweepPlots", "main", "plot_sweep"]


def _title(keys: Sequence[GroupKey]) -> str:
    """One figure's title: its env (and noise), and what its lines compare."""
    env_label = ENV_LABELS.get(keys[0].env, keys[0].env)
    if keys[0].noise:
        env_label += f" ({keys[0].noise})"
    algos = list(dict.fromkeys(k.algo for k in keys))
    if len(algos) == 1 and len(keys) > 1:  # one algorithm, several λ: an ablation
        return f"{ALGO_LABELS.get(algos[0], algos[0])} on {env_label}: ball scale λ"
    return f"{env_label}: " + " vs ".join(ALGO_LABELS.get(a, a) for a in algos)


@dataclass(frozen=True)
class SweepPlots:
    """What :func:`plot_sweep` made.

    Attributes:
        pngs: per env and noise, ``<figure>.png`` (mean ± std) then ``<figure>_iqm.png`` (IQM,
            95 % CIs), ``<figure>`` being :attr:`~torchrl_oscar.analysis.GroupKey.figure`.
        table: the Markdown results table, one line per group.
        improvement_table: the Markdown table of ``P(OSCAR > baseline)`` per env ("" if no
            env has both).
        runs: the runs read.
    """

    pngs: list[Path]
    table: str
    improvement_table: str
    runs: list[RunResults]

    @property
    def markdown(self) -> str:
        """Both tables, as ``--table`` writes them."""
        return "\n\n".join(t for t in (self.table, self.improvement_table) if t) + "\n"


def plot_sweep(
    roots: Sequence[Path | str],
    out_dir: Path | str,
    *,
    reps: int = BOOTSTRAP_REPS,
    curve_reps: int = CURVE_REPS,
    seed: int = BOOTSTRAP_SEED,
    episodes: int | None = None,
) -> SweepPlots:
    """Write ``<out_dir>/<env>.png`` and ``<out_dir>/<env>_iqm.png`` for every env below
    ``roots`` and build the tables (``reps`` / ``curve_reps`` bootstrap resamples for the
    tables / the IQM curves, seeded with ``seed``); ``episodes``: use only each run's first
    ``episodes`` episodes (runs of different lengths compared at one budget). A seed that
    stopped after holding the goal (``stop_when_held``) is carried forward to its group's
    length (or ``episodes``) at its held level, dashed in the plots and counted in the table
    (:func:`~torchrl_oscar.analysis.carry_forward_held`).

    Raises:
        FileNotFoundError: see :func:`~torchrl_oscar.analysis.load_runs`.
        ValueError: malformed metadata, a seed twice in a group, or runs of one env with
            different solving bars.
    """
    runs = load_runs(roots)
    if episodes is not None:
        runs = [run.first(episodes) for run in runs]
    groups = {
        key: carry_forward_held(members, episodes) for key, members in group_runs(runs).items()
    }
    bars = solved_returns(runs)
    by_figure: dict[str, dict[GroupKey, list[RunResults]]] = defaultdict(dict)
    for key, members in groups.items():
        by_figure[key.figure][key] = members
    pngs = []
    for figure, figure_groups in by_figure.items():
        labelled = {key.label: members for key, members in figure_groups.items()}
        title = _title(list(figure_groups))
        bar = bars[next(iter(figure_groups)).env]
        out = Path(out_dir)
        pngs.append(
            plot_learning_curves(labelled, out / f"{figure}.png", title=title, solved_return=bar)
        )
        pngs.append(
            plot_iqm_curves(
                labelled,
                out / f"{figure}_iqm.png",
                title=title,
                solved_return=bar,
                reps=curve_reps,
                seed=seed,
            )
        )
    return SweepPlots(
        pngs=pngs,
        table=summary_table(groups, bars, reps=reps, seed=seed),
        improvement_table=improvement_table(improvements(groups, reps=reps, seed=seed)),
        runs=runs,
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="oscar-plot", description=__doc__.split("\n\n")[0].split(": ", 1)[-1]
    )
    parser.add_argument(
        "roots", nargs="+", type=Path, help="sweep or run folders, or results.csv files"
    )
    parser.add_argument(
        "--out", type=Path, help="folder for the PNGs (default: the first root's folder)"
    )
    parser.add_argument("--table", type=Path, help="also write the Markdown tables to this file")
    parser.add_argument(
        "--reps",
        type=int,
        default=BOOTSTRAP_REPS,
        help=f"bootstrap resamples for the tables' CIs (default {BOOTSTRAP_REPS}; the IQM "
        f"curves use {CURVE_REPS} or fewer)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=BOOTSTRAP_SEED,
        help=f"the bootstrap's seed (default {BOOTSTRAP_SEED})",
    )
    parser.add_argument(
        "--episodes", type=int, help="use only each run's first N episodes (default: all)"
    )
    args = parser.parse_args(argv)
    if args.reps < 1:
        parser.error(f"--reps must be at least 1, not {args.reps}")
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be at least 1, not {args.episodes}")
    out = args.out or (args.roots[0] if args.roots[0].is_dir() else args.roots[0].parent)
    try:
        plots = plot_sweep(
            args.roots,
            out,
            reps=args.reps,
            curve_reps=min(args.reps, CURVE_REPS),
            seed=args.seed,
            episodes=args.episodes,
        )
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    if args.table:
        args.table.parent.mkdir(parents=True, exist_ok=True)
        args.table.write_text(plots.markdown)
    print(plots.table)
    if plots.improvement_table:
        print("\nProbability of improvement (a random OSCAR seed beats a random baseline seed):\n")
        print(plots.improvement_table)
    commits = commit_counts(plots.runs)
    listed = ", ".join(f"{c} ({n} run{'s' if n > 1 else ''})" for c, n in commits.items())
    print(f"\n{len(plots.runs)} runs; commits (run.json, resumes included): {listed}")
    if len(commits) > 1:
        print("note: the runs come from different commits")
    for png in plots.pngs:
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
