"""Figures from the files runs write (``results.csv`` + ``run.json``), read through
:mod:`torchrl_oscar.results` and :mod:`torchrl_oscar.analysis`; nothing here touches training.

Each ``plot_*`` function writes a PNG and returns its path; its ``draw_*`` twin returns the
:class:`~matplotlib.figure.Figure` unsaved, so what was drawn can be checked. The lines that
carry a group's statistic have the group's label as their ``gid`` (the bands and error bars
``"<label>: ±1 std"`` or ``"<label>: 95% CI"``, the seeds' thin lines ``"<label>: seed <k>"``).

Across seeds there are two figures per env: :func:`plot_learning_curves` (mean ± 1 std, every
seed drawn thin behind) and :func:`plot_iqm_curves` (IQM with 95 % stratified-bootstrap CIs).
We chose IQM learning curves over a performance profile (the run-score distribution of Agarwal
et al. 2021): the paper's claims are about learning speed (Figures 1 and 2 are learning curves),
which a profile of final scores cannot show, and with one task and 3 to 5 seeds a profile is a
staircase of 3 to 5 steps, no more informative than the seeds' scores in the table.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from torchrl_oscar.analysis import (
    ALGO_LABELS,
    BOOTSTRAP_SEED,
    CURVE_REPS,
    RunResults,
    iqm_curve,
    learning_curve,
)
from torchrl_oscar.results import RESULTS_FILE, read_rows, read_run

__all__ = [
    "draw_iqm_curves",
    "draw_learning_curves",
    "draw_run",
    "draw_runs",
    "plot_iqm_curves",
    "plot_learning_curves",
    "plot_run",
    "plot_runs",
]

_PANELS = {
    "return": "training episodes (exploring policy)",
    "eval_return": "evaluation (deterministic policy)",
}


def _save(fig: Figure, out_png: Path | str) -> Path:
    """Lay out, write (creating the folder) and close ``fig``."""
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


def _rows(path: Path | str) -> list[dict[str, float]]:
    """The rows of a run folder's (or the given) ``results.csv``."""
    path = Path(path)
    return read_rows(path / RESULTS_FILE if path.is_dir() else path)


def draw_run(results_csv_or_run_dir: Path | str) -> Figure:
    """Return per real episode of one run (and the evaluation return when present)."""
    metadata, rows = read_run(results_csv_or_run_dir)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    episodes = [r["episode"] for r in rows]
    ax.plot(episodes, [r["return"] for r in rows], marker="o", ms=3, label="training episode")
    evals = [(r["episode"], r["eval_return"]) for r in rows if not math.isnan(r["eval_return"])]
    if evals:
        ax.plot(
            *zip(*evals, strict=True), marker="s", ms=4, ls="--", label="evaluation (deterministic)"
        )
    algo = ALGO_LABELS.get(metadata.algo, metadata.algo)
    title = f"{algo} on {metadata.env}, seed {metadata.seed}"
    if metadata.ball_scale is not None:
        title += f", λ = {metadata.ball_scale:g}"
    ax.set(xlabel="real episode", ylabel="return", title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def plot_run(results_csv_or_run_dir: Path | str, out_png: Path | str) -> Path:
    """Write :func:`draw_run`'s figure of one run (a run folder or its ``results.csv``)."""
    return _save(draw_run(results_csv_or_run_dir), out_png)


def draw_runs(runs: dict[str, Path | str], *, title: str, evaluation: bool = False) -> Figure:
    """Returns of several runs on one axis, one line per label (label -> run folder or
    ``results.csv``; ``evaluation``: the deterministic evaluation returns instead of the
    training ones)."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
    key = "eval_return" if evaluation else "return"
    for label, path in runs.items():
        points = [(r["episode"], r[key]) for r in _rows(path) if not math.isnan(r[key])]
        if points:
            ax.plot(*zip(*points, strict=True), marker="o", ms=3, label=label, gid=label)
    what = "evaluation return (deterministic policy)" if evaluation else "training return"
    ax.set(xlabel="real episode", ylabel=what, title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_runs(
    runs: dict[str, Path | str], out_png: Path | str, *, title: str, evaluation: bool = False
) -> Path:
    """Write :func:`draw_runs`'s figure."""
    return _save(draw_runs(runs, title=title, evaluation=evaluation), out_png)


def _panels(groups: dict[str, Sequence[RunResults]], ylabel: str, title: str):
    """One axis for the training returns, and one for the evaluations where there are any."""
    rows = [row for runs in groups.values() for run in runs for row in run.rows]
    columns = ["return"]
    if any(not math.isnan(row["eval_return"]) for row in rows):
        columns.append("eval_return")
    fig, axes = plt.subplots(
        1,
        len(columns),
        figsize=(6.0 * len(columns), 4.2),
        dpi=120,
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    for ax, column in zip(axes[0], columns, strict=True):
        ax.set(xlabel="real episode", title=_PANELS[column])
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    fig.suptitle(title)
    return fig, list(zip(axes[0], columns, strict=True))


def _finish(fig: Figure, panels, solved_return: float | None) -> Figure:
    for ax, _ in panels:
        if solved_return is not None:
            ax.axhline(solved_return, color="k", ls=":", lw=1, label=f"solved ({solved_return:g})")
    panels[0][0].legend(fontsize=8)
    return fig


def _seeds(label: str, runs: Sequence[RunResults]) -> str:
    text = f"{label}, {len(runs)} seed{'s' if len(runs) > 1 else ''}"
    carried = sum(run.carried_after is not None for run in runs)
    if carried:
        text += f" ({carried} held the goal and stopped; carried forward, dashed)"
    return text


def _draw_seed(ax, run: RunResults, column: str, *, color: str, gid: str) -> None:
    """One seed, thin: the episodes it ran solid, those carried forward (held the goal and
    stopped, :func:`~torchrl_oscar.analysis.carry_forward_held`) dashed, gid ``"<gid>
    (carried)"``."""
    marker = "." if column == "eval_return" else None  # sparse: show every point
    real = len(run.real_rows)
    parts = [(run.rows[:real], "-", gid)]
    if real < run.episodes:  # the dashes start at the last real episode
        parts.append((run.rows[real - 1 :], "--", f"{gid} (carried)"))
    for rows, style, part_gid in parts:
        points = [(r["episode"], r[column]) for r in rows if not math.isnan(r[column])]
        if points:
            ax.plot(
                *zip(*points, strict=True),
                color=color,
                lw=0.7,
                ls=style,
                alpha=0.3,
                marker=marker,
                gid=part_gid,
            )


def _draw_centre_and_spread(
    ax,
    column: str,
    episodes,
    centre,
    low,
    high,
    *,
    color: str,
    label: str,
    legend: str,
    spread: str,
) -> None:
    """A group's curve: its centre as a line with ``[low, high]`` as a band (training
    returns, every episode) or as error bars (evaluations, sparse). The artists carry ``gid``
    ``label`` and ``"<label>: <spread>"``, so tests can read the drawn data back."""
    if column == "return":
        ax.plot(episodes, centre, color=color, marker="o", ms=3, label=legend, gid=label)
        ax.fill_between(episodes, low, high, color=color, alpha=0.2, gid=f"{label}: {spread}")
        return
    bars = ax.errorbar(
        episodes,
        centre,
        # a percentile CI holds its point but for rounding: no negative bar
        yerr=np.clip([centre - low, high - centre], 0, None),
        color=color,
        marker="s",
        ms=4,
        capsize=4,
        label=legend,
    )
    bars.lines[0].set_gid(label)
    bars.lines[2][0].set_gid(f"{label}: {spread}")


def draw_learning_curves(
    groups: dict[str, Sequence[RunResults]],
    *,
    title: str,
    solved_return: float | None = None,
) -> Figure:
    """Mean ± 1 std across seeds per real episode, one line per group (``label -> runs``),
    over the episodes every seed of the group reached (:func:`~torchrl_oscar.analysis.
    learning_curve`); each seed is drawn thin behind its mean (returns such as MountainCar's
    are far from Gaussian).

    Left: the training episodes' returns (the exploring policy). Right, where the runs were
    evaluated: the deterministic policy's return, with ±1 std error bars (evaluations are
    sparse). ``solved_return`` draws the task's bar.
    """
    fig, panels = _panels(groups, "return (mean ± 1 std across seeds)", title)
    for ax, column in panels:
        for i, (label, runs) in enumerate(groups.items()):
            curve = learning_curve(runs, column)
            if curve.episodes.size == 0:
                continue
            color = f"C{i}"
            for run in runs:
                _draw_seed(ax, run, column, color=color, gid=f"{label}: seed {run.seed}")
            _draw_centre_and_spread(
                ax,
                column,
                curve.episodes,
                curve.mean,
                curve.mean - curve.std,
                curve.mean + curve.std,
                color=color,
                label=label,
                legend=_seeds(label, runs),
                spread="±1 std",
            )
    return _finish(fig, panels, solved_return)


def plot_learning_curves(
    groups: dict[str, Sequence[RunResults]],
    out_png: Path | str,
    *,
    title: str,
    solved_return: float | None = None,
) -> Path:
    """Write :func:`draw_learning_curves`'s figure."""
    return _save(draw_learning_curves(groups, title=title, solved_return=solved_return), out_png)


def draw_iqm_curves(
    groups: dict[str, Sequence[RunResults]],
    *,
    title: str,
    solved_return: float | None = None,
    reps: int = CURVE_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> Figure:
    """IQM across seeds per real episode with its pointwise 95 % stratified-bootstrap CI, one
    line per group (``label -> runs``; :func:`~torchrl_oscar.analysis.iqm_curve`, ``reps``
    resamples seeded with ``seed``), over the episodes every seed reached.

    Left: the training episodes' returns, the CI as a band. Right, where the runs were
    evaluated: the deterministic policy's returns, the CI as error bars. With 3 seeds the IQM
    is the mean (it trims ``floor(n / 4)`` seeds per end); the CI is close to the seeds' range.
    """
    fig, panels = _panels(groups, "return (IQM across seeds, 95% bootstrap CI)", title)
    for ax, column in panels:
        for i, (label, runs) in enumerate(groups.items()):
            curve = iqm_curve(runs, column, reps=reps, seed=seed)
            if curve.episodes.size == 0:
                continue
            color = f"C{i}"
            _draw_centre_and_spread(
                ax,
                column,
                curve.episodes,
                curve.iqm,
                curve.low,
                curve.high,
                color=color,
                label=label,
                legend=_seeds(label, runs),
                spread="95% CI",
            )
    return _finish(fig, panels, solved_return)


def plot_iqm_curves(
    groups: dict[str, Sequence[RunResults]],
    out_png: Path | str,
    *,
    title: str,
    solved_return: float | None = None,
    reps: int = CURVE_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> Path:
    """Write :func:`draw_iqm_curves`'s figure."""
    fig = draw_iqm_curves(groups, title=title, solved_return=solved_return, reps=reps, seed=seed)
    return _save(fig, out_png)
