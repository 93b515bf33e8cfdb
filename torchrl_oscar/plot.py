"""``oscar-plot`` / ``python -m torchrl_oscar.plot``: a sweep's learning curves and results tables.

Examples::

    oscar-plot multirun/fig2a_mountaincar_curves           # -> multirun/.../mountaincar.png
    oscar-plot multirun/fig2b_mountaincar_lambda --out docs/img/fig2b --table docs/fig2b.md
    oscar-plot docs/runs/on_limits_acrobot --by algo.model_env.on_limits --out docs/img/on_limits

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

``--by KEY`` (repeatable) also groups the runs by a key of each run's resolved ``config.yaml``
(``algo.sac.tau``, ``algo.model_env.on_limits``, ``algo.sampler.null_space``, ...): runs that
differ there are separate groups, labelled with it (``OSCAR (λ = 1),
algo.model_env.on_limits=truncate``), drawn in their env's figure, and each two groups that
differ only in those keys get ``P(X > Y)`` in a third table. A run whose config lacks the key is
an error naming the key and the run's folder. Without ``--by`` the grouping and the output are
as before.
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
    contrast_table,
    contrasts,
    group_runs,
    improvement_table,
    improvements,
    label_by,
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
    if len(algos) == 1 and len(keys) > 1:  # one algorithm, several λ (or --by values)
        names = list(dict.fromkeys(name for k in keys for name, _ in k.by))
        varying = [n for n in names if len({dict(k.by).get(n) for k in keys}) > 1]
        what = "ball scale λ"
        if varying and len({k.ball_scale for k in keys}) == 1:
            what = ", ".join(varying)
        return f"{ALGO_LABELS.get(algos[0], algos[0])} on {env_label}: {what}"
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
        contrast_table: the Markdown table of ``P(X > Y)`` between groups that differ only in
            their ``--by`` values (:func:`~torchrl_oscar.analysis.contrasts`; "" without).
        notes: what the reader should know about how the runs were read (a ``--by`` key read
            under its older name).
    """

    pngs: list[Path]
    table: str
    improvement_table: str
    runs: list[RunResults]
    contrast_table: str = ""
    notes: tuple[str, ...] = ()

    @property
    def markdown(self) -> str:
        """The tables, as ``--table`` writes them."""
        tables = (self.table, self.improvement_table, self.contrast_table)
        return "\n\n".join(t for t in tables if t) + "\n"


def plot_sweep(
    roots: Sequence[Path | str],
    out_dir: Path | str,
    *,
    reps: int = BOOTSTRAP_REPS,
    curve_reps: int = CURVE_REPS,
    seed: int = BOOTSTRAP_SEED,
    episodes: int | None = None,
    by: Sequence[str] = (),
) -> SweepPlots:
    """Write ``<out_dir>/<env>.png`` and ``<out_dir>/<env>_iqm.png`` for every env below
    ``roots`` and build the tables (``reps`` / ``curve_reps`` bootstrap resamples for the
    tables / the IQM curves, seeded with ``seed``); ``episodes``: use only each run's first
    ``episodes`` episodes (runs of different lengths compared at one budget). A seed that
    stopped after holding the goal (``stop_when_held``) is carried forward to its group's
    length (or ``episodes``) at its held level, dashed in the plots and counted in the table
    (:func:`~torchrl_oscar.analysis.carry_forward_held`). ``by``: config keys (dotted, read
    from each run's ``config.yaml``) to group by as well (:func:`~torchrl_oscar.analysis.label_by`).

    Raises:
        FileNotFoundError: see :func:`~torchrl_oscar.analysis.load_runs`; a run without a
            ``config.yaml`` while grouping ``by`` keys.
        ValueError: malformed metadata, a seed twice in a group, runs of one env with
            different solving bars, or a ``by`` key missing from a run's config.
    """
    runs = load_runs(roots)
    runs, notes = label_by(runs, by)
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
        contrast_table=contrast_table(contrasts(groups, reps=reps, seed=seed)),
        notes=notes,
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
    parser.add_argument(
        "--by",
        action="append",
        default=[],
        metavar="KEY",
        help="also group by this key of each run's config.yaml (dotted, e.g. "
        "algo.model_env.on_limits); repeatable",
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
            by=args.by,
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
    if plots.contrast_table:
        keys = ", ".join(args.by)
        print(f"\nProbability that X beats Y (groups that differ only in --by {keys}):\n")
        print(plots.contrast_table)
    for note in plots.notes:
        print(f"\nnote: {note}")
    commits = commit_counts(plots.runs)
    listed = ", ".join(f"{c} ({n} run{'s' if n > 1 else ''})" for c, n in commits.items())
    print(f"\n{len(plots.runs)} runs; commits (run.json, resumes included): {listed}")
    if len(commits) > 1:
        print("note: the runs come from different commits")
    for png in plots.pngs:
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
