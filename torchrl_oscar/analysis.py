"""Results of many runs: find them, group them by their metadata, and summarise each group.

Every run writes ``results.csv`` with ``# env / algo / ball_scale / seed / commit`` metadata
lines (:class:`torchrl_oscar.training.records.ResultsWriter`); this module reads only those
files, so a sweep's runs are grouped without parsing directory names, wherever they were made
(joblib, Slurm or Ray jobs, or single ``oscar-train`` runs copied together).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_oscar.training.records import read_results

__all__ = [
    "ALGO_LABELS",
    "ENV_LABELS",
    "Curve",
    "GroupKey",
    "GroupSummary",
    "RunResults",
    "group_runs",
    "learning_curve",
    "load_runs",
    "summarize",
    "summary_table",
]

ALGO_LABELS = {"oscar": "OSCAR", "sindy_sac": "SINDy-SAC", "sac": "SAC"}
ENV_LABELS = {"mountaincar": "MountainCar", "acrobot": "Acrobot", "swingup": "Swing-up"}
# Only OSCAR samples models from the ball, so only its runs differ by the ball scale λ.
_BALL_SAMPLING_ALGOS = ("oscar",)
_REQUIRED_METADATA = ("env", "algo", "seed")


@dataclass(frozen=True)
class GroupKey:
    """What runs that are seeds of one experiment share."""

    env: str
    algo: str
    ball_scale: float | None = None

    @property
    def label(self) -> str:
        """Legend label, e.g. ``"OSCAR (λ = 0.1)"``."""
        name = ALGO_LABELS.get(self.algo, self.algo)
        return name if self.ball_scale is None else f"{name} (λ = {self.ball_scale:g})"


@dataclass(frozen=True)
class RunResults:
    """One run's metadata and its per-episode rows (``episode``, ``return``, ...)."""

    path: Path
    key: GroupKey
    seed: int
    commit: str
    rows: tuple[dict[str, float], ...]

    @property
    def episodes(self) -> int:
        return len(self.rows)

    def column(self, name: str) -> np.ndarray:
        return np.array([row[name] for row in self.rows], dtype=float)


def load_runs(roots: Iterable[Path | str]) -> list[RunResults]:
    """Every ``results.csv`` below ``roots`` (files or folders), in a stable order.

    Raises:
        FileNotFoundError: a root does not exist, or no results file lies below the roots.
        ValueError: a results file lacks the metadata that groups it.
    """
    roots = [Path(r) for r in roots]
    files: list[Path] = []
    for root in roots:
        if not root.exists():
            raise FileNotFoundError(f"{root} does not exist (a results.csv or a sweep folder)")
        files += [root] if root.is_file() else sorted(root.rglob("results.csv"))
    files = list(dict.fromkeys(f.resolve() for f in files))  # overlapping roots: read once
    if not files:
        raise FileNotFoundError(f"no results.csv below {', '.join(map(str, roots))}")
    runs = []
    for path in files:
        metadata, rows = read_results(path)
        missing = [k for k in _REQUIRED_METADATA if not metadata.get(k)]
        if missing:
            raise ValueError(
                f"{path}: metadata {missing} missing (written by oscar-train as '# key: value')"
            )
        scale = metadata.get("ball_scale", "")
        uses_ball = metadata["algo"] in _BALL_SAMPLING_ALGOS and scale != ""
        key = GroupKey(metadata["env"], metadata["algo"], float(scale) if uses_ball else None)
        runs.append(
            RunResults(path, key, int(metadata["seed"]), metadata.get("commit", ""), tuple(rows))
        )
    return runs


def group_runs(runs: Iterable[RunResults]) -> dict[GroupKey, list[RunResults]]:
    """Runs by ``(env, algo, λ)``; groups ordered OSCAR, SINDy-SAC, SAC, then by λ; runs by seed.

    Raises:
        ValueError: two runs of one group have the same seed (the same run copied twice?).
    """
    groups: dict[GroupKey, list[RunResults]] = defaultdict(list)
    for run in runs:
        groups[run.key].append(run)
    order = list(ALGO_LABELS)

    def rank(key: GroupKey) -> tuple:
        algo = order.index(key.algo) if key.algo in order else len(order)
        return key.env, algo, key.algo, -1.0 if key.ball_scale is None else key.ball_scale

    result = {}
    for key in sorted(groups, key=rank):
        seeds = [r.seed for r in groups[key]]
        duplicated = sorted({s for s in seeds if seeds.count(s) > 1})
        if duplicated:
            paths = [str(r.path) for r in groups[key] if r.seed in duplicated]
            raise ValueError(f"{key.label} on {key.env}: seeds {duplicated} twice: {paths}")
        result[key] = sorted(groups[key], key=lambda r: r.seed)
    return result


@dataclass(frozen=True)
class Curve:
    """Mean and standard deviation across seeds at each real episode (``count`` seeds each)."""

    episodes: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray


def learning_curve(
    runs: Sequence[RunResults], column: str = "return", *, every_seed: bool = True
) -> Curve:
    """Across-seed mean and sample std (``ddof=1``; NaN for one seed) of ``column`` per episode.

    Episodes where ``column`` is empty (e.g. ``eval_return`` between evaluations) are left out.
    With ``every_seed`` (the default) the curve keeps only the episodes that every run has a
    value at, so a mean never silently changes which seeds it averages (an unfinished sweep,
    or runs that stopped at ``stop_at_return``, end the curve); otherwise each episode uses
    the seeds that have it, counted in ``count``.
    """
    values: dict[int, list[float]] = defaultdict(list)
    for run in runs:
        for row in run.rows:
            if not math.isnan(row[column]):
                values[int(row["episode"])].append(row[column])
    episodes = [e for e in sorted(values) if not every_seed or len(values[e]) == len(runs)]
    stacked = [np.array(values[e]) for e in episodes]
    return Curve(
        episodes=np.array(episodes, dtype=int),
        mean=np.array([v.mean() for v in stacked]),
        std=np.array([v.std(ddof=1) if v.size > 1 else np.nan for v in stacked]),
        count=np.array([v.size for v in stacked], dtype=int),
    )


@dataclass(frozen=True)
class GroupSummary:
    """What the results table reports for one ``(env, algo, λ)`` group."""

    key: GroupKey
    seeds: tuple[int, ...]
    episodes: tuple[int, ...]
    solved_at: tuple[int | None, ...]
    final_return: tuple[float, ...]
    final_eval_return: tuple[float, ...]
    seconds_per_episode: float

    @staticmethod
    def _mean_std(values: Sequence[float]) -> str:
        values = [v for v in values if not math.isnan(v)]
        if not values:
            return "—"
        if len(values) == 1:
            return f"{values[0]:.1f}"
        return f"{np.mean(values):.1f} ± {np.std(values, ddof=1):.1f}"

    def row(self, solved_return: float | None) -> list[str]:
        """Markdown table cells (see :func:`summary_table` for the columns)."""
        span = sorted(set(self.episodes))
        episodes = str(span[0]) if len(span) == 1 else f"{span[0]}–{span[-1]}"
        if solved_return is None:
            solved = "—"
        else:
            hits = [e for e in self.solved_at if e is not None]
            solved = f"{len(hits)}/{len(self.seeds)} seeds ≥ {solved_return:g}"
            if not hits:
                solved += f"; not within {max(self.episodes)} episodes"
            else:
                # unsolved seeds count as "later than their budget", so the median is over all
                ranked = sorted(float(e) if e is not None else math.inf for e in self.solved_at)
                median = float(np.median(ranked))
                median_text = f"{median:g}" if math.isfinite(median) else f"> {min(span)}"
                solved += f"; median episode {median_text}, first {min(hits)}"
        seconds = self.seconds_per_episode
        return [
            ENV_LABELS.get(self.key.env, self.key.env),
            self.key.label,
            str(len(self.seeds)),
            episodes,
            solved,
            self._mean_std(self.final_return),
            self._mean_std(self.final_eval_return),
            f"{seconds:.0f}" if math.isfinite(seconds) else "—",
        ]


def _solved_at(run: RunResults, solved_return: float | None) -> int | None:
    """First real episode whose training or evaluation return reaches ``solved_return``."""
    if solved_return is None:
        return None
    for row in run.rows:
        if row["return"] >= solved_return or row["eval_return"] >= solved_return:
            return int(row["episode"])
    return None


def _last_value(run: RunResults, column: str) -> float:
    values = [v for v in run.column(column) if not math.isnan(v)]
    return values[-1] if values else float("nan")


def summarize(
    key: GroupKey, runs: Sequence[RunResults], solved_return: float | None
) -> GroupSummary:
    """Per seed: the first solving episode, the last training and evaluation returns; and the
    mean wall time per episode after the first (episode 1 is a random warm-up that trains
    nothing in the paper's settings), evaluations and checkpoints included."""
    per_episode = [
        (run.column("wall_s")[-1] - run.column("wall_s")[0]) / (run.episodes - 1)
        for run in runs
        if run.episodes > 1
    ]
    return GroupSummary(
        key=key,
        seeds=tuple(r.seed for r in runs),
        episodes=tuple(r.episodes for r in runs),
        solved_at=tuple(_solved_at(r, solved_return) for r in runs),
        final_return=tuple(_last_value(r, "return") for r in runs),
        final_eval_return=tuple(_last_value(r, "eval_return") for r in runs),
        seconds_per_episode=float(np.mean(per_episode)) if per_episode else float("nan"),
    )


def summary_table(
    groups: dict[GroupKey, list[RunResults]], solved_returns: dict[str, float | None]
) -> str:
    """A Markdown table, one line per group (``solved_returns``: env name -> bar or None)."""
    header = [
        "env",
        "algorithm",
        "seeds",
        "episodes",
        "solved: seeds whose training or evaluation return reached the bar once",
        "final training return",
        "last evaluation return",
        "s / episode",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key, runs in groups.items():
        bar = solved_returns.get(key.env)
        lines.append("| " + " | ".join(summarize(key, runs, bar).row(bar)) + " |")
    return "\n".join(lines)
