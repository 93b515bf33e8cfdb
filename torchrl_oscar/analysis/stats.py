"""Statistics across seeds: learning curves, interquartile means, probabilities of improvement.

**Aggregates for few seeds** (Agarwal et al., "Deep Reinforcement Learning at the Edge of the
Statistical Precipice", NeurIPS 2021, with their library ``rliable``):

* the interquartile mean (IQM) across seeds, ``rliable.metrics.aggregate_iqm``, i.e.
  ``scipy.stats.trim_mean(scores, 0.25)``: it drops ``floor(n / 4)`` seeds from each end and
  averages the rest, so with 3 seeds it *is* the mean, with 5 the mean of the middle 3, with 10
  the mean of the middle 6;
* 95 % percentile confidence intervals by the stratified bootstrap over seeds
  (``rliable.library.get_interval_estimates``; :data:`BOOTSTRAP_REPS` resamples, or
  :data:`CURVE_REPS` per episode of a curve);
* the probability of improvement ``P(X > Y)`` (``rliable.metrics.probability_of_improvement``:
  the Mann-Whitney U over ``n_x · n_y``, the chance that a random seed of ``X`` scores higher
  than a random seed of ``Y``, ties counting one half), with a bootstrap CI that resamples the
  seeds of each group independently.

With 3 to 5 seeds a bootstrap resample has only a handful of distinct values, so the CIs are
roughly the range of the seeds' scores and, if anything, too narrow; they say how little the
seeds pin down, not more.

**Reproducibility.** Every estimate reseeds the bootstrap with ``seed`` (:data:`BOOTSTRAP_SEED`
by default), so each table cell is the same whatever else is in the table. rliable 1.2 draws its
resampling indices from NumPy's global RNG (``np.random.choice``), not from its
``random_state`` argument (which arch deprecates), so the global RNG is seeded for the duration
of each estimate and restored afterwards. rliable (and arch, pandas) are imported only by the
functions that bootstrap, so reading runs and the mean ± std curves do not need them.

Also here: whether one run keeps what it learned (:func:`retention`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from torchrl_oscar.analysis.runs import RunResults, _last_value
from torchrl_oscar.seeding import numpy_global_seed

__all__ = [
    "BOOTSTRAP_REPS",
    "BOOTSTRAP_SEED",
    "CURVE_REPS",
    "Curve",
    "IQMCurve",
    "Interval",
    "Retention",
    "final_scores",
    "iqm",
    "iqm_curve",
    "iqm_interval",
    "learning_curve",
    "probability_of_improvement",
    "retention",
]

#: bootstrap resamples for a table's intervals (IQM, probability of improvement)
BOOTSTRAP_REPS = 10_000
#: bootstrap resamples for the per-episode intervals of an IQM curve
CURVE_REPS = 2_000
#: the bootstrap's seed: the same runs always give the same table
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95


# --------------------------------------------------------------------------- mean ± std


@dataclass(frozen=True)
class Curve:
    """Mean and standard deviation across seeds at each real episode (``count`` seeds each)."""

    episodes: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray


def _values_per_episode(runs: Sequence[RunResults], column: str) -> dict[int, list[float]]:
    values: dict[int, list[float]] = defaultdict(list)
    for run in runs:
        for row in run.rows:
            if not math.isnan(row[column]):
                values[int(row["episode"])].append(row[column])
    return values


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
    values = _values_per_episode(runs, column)
    episodes = [e for e in sorted(values) if not every_seed or len(values[e]) == len(runs)]
    stacked = [np.array(values[e]) for e in episodes]
    return Curve(
        episodes=np.array(episodes, dtype=int),
        mean=np.array([v.mean() for v in stacked]),
        std=np.array([v.std(ddof=1) if v.size > 1 else np.nan for v in stacked]),
        count=np.array([v.size for v in stacked], dtype=int),
    )


# --------------------------------------------------------------------------- rliable


@dataclass(frozen=True)
class Interval:
    """A point estimate and its confidence interval (all NaN where there was nothing to
    estimate from)."""

    point: float
    low: float
    high: float

    def __str__(self) -> str:
        return self.format()

    def format(self, digits: int = 1) -> str:
        """``"point [low, high]"``, or ``"—"`` for an empty estimate."""
        if math.isnan(self.point):
            return "—"
        return f"{self.point:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


_EMPTY = Interval(math.nan, math.nan, math.nan)


def _bootstrap(
    scores: np.ndarray | list[np.ndarray], func: Callable, reps: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``rliable.library.get_interval_estimates`` of ``func`` on one entry: (point, [low, high])."""
    from rliable import library

    with numpy_global_seed(seed):
        points, intervals = library.get_interval_estimates(
            {"x": scores},
            func,
            method="percentile",
            reps=reps,
            confidence_interval_size=CONFIDENCE,
        )
    return np.asarray(points["x"], dtype=float), np.asarray(intervals["x"], dtype=float)


def _finite(scores: Iterable[float]) -> np.ndarray:
    scores = np.asarray(list(scores), dtype=float)
    return scores[np.isfinite(scores)]


def final_scores(runs: Sequence[RunResults], column: str = "return") -> np.ndarray:
    """One score per run, in order: the last non-empty value of ``column`` (``"return"``: the
    final training return; ``"eval_return"``: the last evaluation return), NaN if none."""
    return np.array([_last_value(run, column) for run in runs], dtype=float)


def iqm(scores: Iterable[float]) -> float:
    """The interquartile mean of the finite ``scores`` (``rliable.metrics.aggregate_iqm``);
    NaN if there are none."""
    from rliable import metrics

    finite = _finite(scores)
    return float(metrics.aggregate_iqm(finite[:, None])) if finite.size else math.nan


def iqm_interval(
    scores: Iterable[float], *, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED
) -> Interval:
    """The IQM of the finite ``scores`` (one per seed) with its 95 % stratified-bootstrap CI."""
    from rliable import metrics

    finite = _finite(scores)
    if finite.size == 0:
        return _EMPTY
    point, (low, high) = _bootstrap(
        finite[:, None], lambda s: np.array([metrics.aggregate_iqm(s)]), reps, seed
    )
    return Interval(float(point[0]), float(low[0]), float(high[0]))


def probability_of_improvement(
    scores_x: Iterable[float],
    scores_y: Iterable[float],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> Interval:
    """``P(X > Y)`` between two groups' finite scores (one per seed; the groups' sizes may
    differ), with its 95 % CI from resampling each group's seeds independently; empty if a
    group has no score."""
    from rliable import metrics

    x, y = _finite(scores_x), _finite(scores_y)
    if x.size == 0 or y.size == 0:
        return _EMPTY
    point, interval = _bootstrap(
        [x[:, None], y[:, None]], metrics.probability_of_improvement, reps, seed
    )
    low, high = interval.ravel()
    return Interval(float(point), float(low), float(high))


@dataclass(frozen=True)
class IQMCurve:
    """IQM across seeds at each real episode and its pointwise 95 % CI (``count`` seeds)."""

    episodes: np.ndarray
    iqm: np.ndarray
    low: np.ndarray
    high: np.ndarray
    count: np.ndarray


def iqm_curve(
    runs: Sequence[RunResults],
    column: str = "return",
    *,
    reps: int = CURVE_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> IQMCurve:
    """IQM across seeds of ``column`` per real episode with pointwise 95 % stratified-bootstrap
    CIs, over the episodes every run has a value at (as :func:`learning_curve`).

    The scores are rliable's ``(runs, tasks, episodes)`` array with one task; each episode's
    IQM is ``rliable.metrics.aggregate_iqm`` of that episode's scores (computed for all
    episodes at once by ``scipy.stats.trim_mean(·, 0.25, axis=0)``, the same function).
    """
    import scipy.stats

    values = _values_per_episode(runs, column)
    episodes = [e for e in sorted(values) if len(values[e]) == len(runs)]
    if not episodes:
        empty = np.array([], dtype=float)
        return IQMCurve(np.array([], dtype=int), empty, empty, empty, np.array([], dtype=int))
    # (runs, 1 task, episodes); a run's values in episode order
    by_run = [
        {int(r["episode"]): r[column] for r in run.rows if not math.isnan(r[column])}
        for run in runs
    ]
    scores = np.array([[run[e] for e in episodes] for run in by_run], dtype=float)[:, None, :]
    point, (low, high) = _bootstrap(
        scores, lambda s: scipy.stats.trim_mean(s[:, 0, :], 0.25, axis=0), reps, seed
    )
    return IQMCurve(
        episodes=np.array(episodes, dtype=int),
        iqm=point,
        low=low,
        high=high,
        count=np.full(len(episodes), len(runs), dtype=int),
    )


# --------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class Retention:
    """Whether a run keeps what it learned (the Acrobot collapse criterion, docs/acrobot.md).

    Attributes:
        reach: the evaluation return that counts as having learned the task.
        floor: the lowest evaluation return allowed afterwards.
        reached_at: episode of the first evaluation ``>= reach``; ``None`` if none.
        worst_after: the lowest evaluation after ``reached_at``; ``None`` if there is none.
        evaluations_after: how many evaluations came after ``reached_at``.
    """

    reach: float
    floor: float
    reached_at: int | None
    worst_after: float | None
    evaluations_after: int

    @property
    def held(self) -> bool | None:
        """``True``: every later evaluation stayed ``>= floor``; ``None``: never reached."""
        if self.reached_at is None:
            return None
        return self.worst_after is None or self.worst_after >= self.floor


def retention(run: RunResults, reach: float, floor: float) -> Retention:
    """Once an evaluation return reaches ``reach``, do all later ones stay ``>= floor``?

    Examples:
        >>> from pathlib import Path
        >>> rows = [{"episode": e, "eval_return": r} for e, r in [(5, -500.0), (10, -140.0),
        ...         (15, -200.0), (20, -480.0)]]
        >>> r = retention(RunResults(Path("."), None, tuple(rows)), reach=-150, floor=-250)
        >>> r.reached_at, r.worst_after, r.held
        (10, -480.0, False)
    """
    if floor > reach:
        raise ValueError(f"floor must be <= reach, got floor={floor} and reach={reach}")
    evaluations = [
        (int(row["episode"]), row["eval_return"])
        for row in run.real_rows
        if not math.isnan(row["eval_return"])
    ]
    first = next((i for i, (_, value) in enumerate(evaluations) if value >= reach), None)
    if first is None:
        return Retention(reach, floor, None, None, 0)
    later = [value for _, value in evaluations[first + 1 :]]
    return Retention(reach, floor, evaluations[first][0], min(later, default=None), len(later))
