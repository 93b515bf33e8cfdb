"""Plots from result files only (``results.csv``); nothing here touches training code."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import MaxNLocator

from torchrl_oscar.analysis import RunResults, learning_curve
from torchrl_oscar.training.records import read_results

__all__ = ["plot_learning_curves", "plot_run", "plot_runs"]


def _save(fig: plt.Figure, out_png: Path) -> Path:
    """Lay out, write (creating the folder) and close ``fig``."""
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return out_png


def plot_run(results_csv: Path, out_png: Path) -> Path:
    """Return per real episode of one run (and the evaluation return when present)."""
    metadata, rows = read_results(results_csv)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    episodes = [r["episode"] for r in rows]
    ax.plot(episodes, [r["return"] for r in rows], marker="o", ms=3, label="training episode")
    evals = [(r["episode"], r["eval_return"]) for r in rows if r["eval_return"] == r["eval_return"]]
    if evals:
        ax.plot(
            *zip(*evals, strict=True), marker="s", ms=4, ls="--", label="evaluation (deterministic)"
        )
    algo, env, seed = (metadata.get(k, "?") for k in ("algo", "env", "seed"))
    title = f"{algo} on {env}, seed {seed}"
    if metadata.get("ball_scale") not in (None, ""):
        title += f", λ = {metadata['ball_scale']}"
    ax.set(xlabel="real episode", ylabel="return", title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out_png)


def plot_runs(
    runs: dict[str, Path], out_png: Path, *, title: str, evaluation: bool = False
) -> Path:
    """Returns of several runs on one axis, one line per label (``label -> results.csv``).

    Args:
        runs: legend label to results file.
        out_png: where the figure goes.
        title: the figure title.
        evaluation: plot the deterministic evaluation returns instead of the training ones.
    """
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
    key = "eval_return" if evaluation else "return"
    for label, path in runs.items():
        _, rows = read_results(path)
        points = [(r["episode"], r[key]) for r in rows if r[key] == r[key]]
        if points:
            ax.plot(*zip(*points, strict=True), marker="o", ms=3, label=label)
    what = "evaluation return (deterministic policy)" if evaluation else "training return"
    ax.set(xlabel="real episode", ylabel=what, title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out_png)


def plot_learning_curves(
    groups: dict[str, Sequence[RunResults]],
    out_png: Path,
    *,
    title: str,
    solved_return: float | None = None,
) -> Path:
    """Mean ± 1 std across seeds per real episode, one line per group (``label -> runs``),
    over the episodes every seed of the group reached (see :func:`learning_curve`); each seed
    is drawn thin behind its mean (returns such as MountainCar's are far from Gaussian).

    Left: the training episodes' returns (the exploring policy). Right, where the runs were
    evaluated: the deterministic policy's return, with ±1 std error bars (evaluations are
    sparse). ``solved_return`` draws the task's bar.
    """
    rows = [row for runs in groups.values() for run in runs for row in run.rows]
    evaluated = any(not math.isnan(row["eval_return"]) for row in rows)
    panels = [("return", "training episodes (exploring policy)")]
    if evaluated:
        panels.append(("eval_return", "evaluation (deterministic policy)"))
    fig, axes = plt.subplots(
        1,
        len(panels),
        figsize=(6.0 * len(panels), 4.2),
        dpi=120,
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    for ax, (column, subtitle) in zip(axes[0], panels, strict=True):
        for i, (label, runs) in enumerate(groups.items()):
            curve = learning_curve(runs, column)
            if curve.episodes.size == 0:
                continue
            color = f"C{i}"
            for run in runs:
                points = [(r["episode"], r[column]) for r in run.rows if not math.isnan(r[column])]
                marker = "." if column == "eval_return" else None  # sparse: show every point
                ax.plot(*zip(*points, strict=True), color=color, lw=0.7, alpha=0.3, marker=marker)
            label_n = f"{label}, {len(runs)} seed{'s' if len(runs) > 1 else ''}"
            if column == "return":
                ax.plot(curve.episodes, curve.mean, color=color, marker="o", ms=3, label=label_n)
                low, high = curve.mean - curve.std, curve.mean + curve.std
                ax.fill_between(curve.episodes, low, high, color=color, alpha=0.2)
            else:
                ax.errorbar(
                    curve.episodes,
                    curve.mean,
                    yerr=curve.std,
                    color=color,
                    marker="s",
                    ms=4,
                    capsize=4,
                    label=label_n,
                )
        if solved_return is not None:
            ax.axhline(solved_return, color="k", ls=":", lw=1, label=f"solved ({solved_return:g})")
        ax.set(xlabel="real episode", title=subtitle)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("return (mean ± 1 std across seeds)")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, out_png)
