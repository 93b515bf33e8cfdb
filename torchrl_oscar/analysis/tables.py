"""The Markdown tables of ``oscar-plot``: one line per group, one per comparison.

**Scores.** Each seed of a group contributes one score per quantity (:data:`SCORES`):

* *final training return*: the return of the run's last real episode (the exploring policy;
  OSCAR's acts on a model drawn from the ball, so this is noisy);
* *last evaluation return*: the deterministic policy's return at the run's last evaluation
  (``eval_return``, the mean over ``algo.eval_episodes`` episodes; a seed never evaluated has
  no score and is left out).

Scores are raw returns (each comparison is within one env, so nothing is normalised), and each
run is scored at the end of its own budget: groups with different numbers of episodes (the
table's ``episodes`` column) are compared as they are; a probability of improvement cuts both
groups to the fewer episodes (:func:`improvements`, :func:`contrasts`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from torchrl_oscar.analysis.labels import ENV_LABELS
from torchrl_oscar.analysis.runs import GroupKey, RunResults
from torchrl_oscar.analysis.stats import (
    BOOTSTRAP_REPS,
    BOOTSTRAP_SEED,
    Interval,
    final_scores,
    iqm_interval,
    probability_of_improvement,
)

__all__ = [
    "SCORES",
    "GroupSummary",
    "Improvement",
    "contrast_table",
    "contrasts",
    "improvement_table",
    "improvements",
    "summarize",
    "summary_table",
]

#: the algorithm whose groups are compared with every other group of their env
OSCAR = "oscar"
#: per-seed scores: name -> (results column, what the tables call it)
SCORES = {
    "final_return": ("return", "final training return"),
    "final_eval_return": ("eval_return", "last evaluation return"),
}


@dataclass(frozen=True)
class GroupSummary:
    """What the results table reports for one ``(env, algo, λ)`` group; per seed, in order."""

    key: GroupKey
    seeds: tuple[int, ...]
    episodes: tuple[int, ...]
    solved_at: tuple[int | None, ...]
    final_return: tuple[float, ...]
    final_eval_return: tuple[float, ...]
    seconds_per_episode: float
    #: per seed, the episode after which it stopped holding the goal and was carried forward
    carried_after: tuple[int | None, ...] = ()

    @staticmethod
    def _mean_std(values: Sequence[float]) -> str:
        values = [v for v in values if not math.isnan(v)]
        if not values:
            return "—"
        if len(values) == 1:
            return f"{values[0]:.1f}"
        return f"{np.mean(values):.1f} ± {np.std(values, ddof=1):.1f}"

    def iqm(
        self, score: str = "final_return", *, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED
    ) -> Interval:
        """IQM [95 % CI] across seeds of ``score`` (a :data:`SCORES` name)."""
        if score not in SCORES:
            raise KeyError(f"{score!r} is not a score: {list(SCORES)}")
        return iqm_interval(getattr(self, score), reps=reps, seed=seed)

    def row(
        self,
        solved_return: float | None,
        *,
        reps: int = BOOTSTRAP_REPS,
        seed: int = BOOTSTRAP_SEED,
    ) -> list[str]:
        """Markdown table cells (see :func:`summary_table` for the columns)."""
        span = sorted(set(self.episodes))
        episodes = str(span[0]) if len(span) == 1 else f"{span[0]}–{span[-1]}"
        stops = sorted(e for e in self.carried_after if e is not None)
        if stops:
            at = str(stops[0]) if stops[0] == stops[-1] else f"{stops[0]}–{stops[-1]}"
            episodes += f" ({len(stops)} held the goal, stopped at {at}, carried forward)"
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
        scores = []
        for score in SCORES:
            scores += [
                self._mean_std(getattr(self, score)),
                str(self.iqm(score, reps=reps, seed=seed)),
            ]
        return [
            ENV_LABELS.get(self.key.env, self.key.env),
            self.key.label,
            str(len(self.seeds)),
            episodes,
            solved,
            *scores,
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


def summarize(
    key: GroupKey, runs: Sequence[RunResults], solved_return: float | None
) -> GroupSummary:
    """Per seed: the first solving episode, the scores (the final training return, the last
    evaluation return); and the mean wall time per episode after the first (episode 1 is a
    random warm-up that trains nothing in the paper's settings), evaluations and checkpoints
    included. The IQMs are bootstrapped when asked for (:meth:`GroupSummary.iqm`). A run
    carried forward (:func:`carry_forward_held`) scores its held level, and its wall time is
    over the episodes it ran."""
    walls = [[row["wall_s"] for row in run.real_rows] for run in runs]
    per_episode = [(w[-1] - w[0]) / (len(w) - 1) for w in walls if len(w) > 1]
    return GroupSummary(
        key=key,
        seeds=tuple(r.seed for r in runs),
        episodes=tuple(r.episodes for r in runs),
        solved_at=tuple(_solved_at(r, solved_return) for r in runs),
        final_return=tuple(final_scores(runs, SCORES["final_return"][0])),
        final_eval_return=tuple(final_scores(runs, SCORES["final_eval_return"][0])),
        seconds_per_episode=float(np.mean(per_episode)) if per_episode else float("nan"),
        carried_after=tuple(r.carried_after for r in runs),
    )


def _markdown(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def summary_table(
    groups: dict[GroupKey, list[RunResults]],
    solved_returns: dict[str, float | None],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> str:
    """A Markdown table, one line per group (``solved_returns``: env name -> bar or None):
    seeds, episodes, the solving episodes, then per score (:data:`SCORES`) the mean ± sample
    std and the IQM [95 % CI] across seeds, and the wall time per episode."""
    header = [
        "env",
        "algorithm",
        "seeds",
        "episodes",
        "solved: seeds whose training or evaluation return reached the bar once",
    ]
    for _, name in SCORES.values():
        header += [f"{name}, mean ± std", f"{name}, IQM [95% CI]"]
    header.append("s / episode")
    rows = (
        summarize(key, runs, solved_returns.get(key.env)).row(
            solved_returns.get(key.env), reps=reps, seed=seed
        )
        for key, runs in groups.items()
    )
    return _markdown(header, rows)


@dataclass(frozen=True)
class Improvement:
    """``P(OSCAR > baseline)`` on one env, per score (:data:`SCORES`), with the seeds behind
    each and the budget both groups were scored at (``episodes``: the shorter group's, so a
    200-episode OSCAR run meets a 40-episode baseline at episode 40)."""

    oscar: GroupKey
    baseline: GroupKey
    seeds: tuple[int, int]
    episodes: int
    final_return: Interval
    final_eval_return: Interval


def improvements(
    groups: dict[GroupKey, list[RunResults]],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> list[Improvement]:
    """The probability of improvement of every OSCAR group (each λ) over every other group of
    the same env and noise, for each score; none between two OSCAR groups (a λ ablation).
    Both groups are scored at one budget, the fewest episodes any of their seeds ran: runs
    of different lengths would otherwise compare OSCAR's last episode with a baseline's
    earlier one."""
    result = []
    for key, runs in groups.items():
        if key.algo != OSCAR:
            continue
        for other, other_runs in groups.items():
            if other.figure != key.figure or other.algo == OSCAR:
                continue
            result.append(_compare(key, runs, other, other_runs, reps=reps, seed=seed))
    return result


def _compare(
    key: GroupKey,
    runs: Sequence[RunResults],
    other: GroupKey,
    other_runs: Sequence[RunResults],
    *,
    reps: int,
    seed: int,
) -> Improvement:
    """``P(key > other)`` per score, both groups cut to the fewer episodes."""
    budget = min(run.episodes for run in [*runs, *other_runs])
    ours = [run.first(budget) for run in runs]
    theirs = [run.first(budget) for run in other_runs]
    per_score = {
        score: probability_of_improvement(
            final_scores(ours, column),
            final_scores(theirs, column),
            reps=reps,
            seed=seed,
        )
        for score, (column, _) in SCORES.items()
    }
    return Improvement(key, other, (len(runs), len(other_runs)), budget, **per_score)


def contrasts(
    groups: dict[GroupKey, list[RunResults]],
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> list[Improvement]:
    """``P(X > Y)`` for every two groups that differ only in their ``--by`` values (the same
    env, noise, algorithm, λ, train ratio and precision: an ablation over a config key), ``X``
    the earlier of the two in ``groups``' order (an :class:`Improvement` whose ``oscar`` is
    ``X`` and ``baseline`` is ``Y``), both cut to the fewer episodes as in
    :func:`improvements`; ``[]`` without ``--by``."""
    keys = list(groups)
    result = []
    for i, key in enumerate(keys):
        for other in keys[i + 1 :]:
            if key.by and other.by != key.by and replace(key, by=()) == replace(other, by=()):
                result.append(
                    _compare(key, groups[key], other, groups[other], reps=reps, seed=seed)
                )
    return result


def improvement_table(comparisons: Sequence[Improvement]) -> str:
    """A Markdown table, one line per comparison: ``P(OSCAR > baseline)`` [95 % CI] for each
    score (:data:`SCORES`); empty text if there is nothing to compare."""
    return _comparison_table(comparisons, "comparison", "P(OSCAR > baseline)")


def contrast_table(comparisons: Sequence[Improvement]) -> str:
    """A Markdown table of :func:`contrasts`, one line per pair: ``P(X > Y)`` [95 % CI] for each
    score (:data:`SCORES`); empty text if there is nothing to compare."""
    return _comparison_table(comparisons, "comparison X > Y", "P(X > Y)")


def _comparison_table(comparisons: Sequence[Improvement], what: str, probability: str) -> str:
    if not comparisons:
        return ""
    header = ["env", what, "seeds", "episodes (both groups cut to)"]
    header += [f"{probability}, {name} [95% CI]" for _, name in SCORES.values()]
    rows = [
        [
            ENV_LABELS.get(c.oscar.env, c.oscar.env),
            f"{c.oscar.label} > {c.baseline.label}",
            f"{c.seeds[0]} vs {c.seeds[1]}",
            str(c.episodes),
            *(getattr(c, score).format(2) for score in SCORES),
        ]
        for c in comparisons
    ]
    return _markdown(header, rows)
