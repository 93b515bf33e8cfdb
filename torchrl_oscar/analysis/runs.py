"""Runs on disk: find them, read them, and group the seeds of one experiment.

Every run writes ``results.csv`` (one row per real episode) and ``run.json`` (env, algorithm,
λ, seed, the commits that wrote it, the task's solving bar); this module reads them through
:mod:`torchrl_oscar.results` only, so a sweep's runs are grouped without parsing directory
names, wherever they were made (joblib, Slurm or Ray jobs, or single ``oscar-train`` runs copied
together). A group is a :class:`GroupKey`: what seeds of one experiment share, with the
``--by`` config values of :mod:`torchrl_oscar.analysis.config_keys` last.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from torchrl_oscar.analysis.config_keys import CONFIG_FILE, differing_keys
from torchrl_oscar.analysis.labels import ALGO_LABELS
from torchrl_oscar.results import METADATA_FILE, RESULTS_FILE, RunMetadata, read_run

__all__ = [
    "GroupKey",
    "RunResults",
    "carry_forward_held",
    "commit_counts",
    "group_runs",
    "load_runs",
    "solved_returns",
]


@dataclass(frozen=True)
class GroupKey:
    """What runs that are seeds of one experiment share."""

    env: str
    algo: str
    ball_scale: float | None = None
    noise_family: str = "none"
    noise_scale: float = 0.0
    train_ratio: float | None = None
    precision: str = "fp32"
    comparison: str = "paper"
    #: ``(key, value)`` per ``--by`` key, as :func:`config_values` read them from config.yaml
    by: tuple[tuple[str, str], ...] = ()

    @property
    def noise(self) -> str:
        """The real env's transition noise, e.g. ``"gaussian noise 0.5"``; ``""`` without."""
        if self.noise_family == "none":
            return ""
        return f"{self.noise_family} noise {self.noise_scale:g}"

    @property
    def figure(self) -> str:
        """The stem of the plots this group is drawn in: one figure per env and noise
        (``"acrobot"``, ``"acrobot_student_t0.5"``)."""
        if self.noise_family == "none":
            return self.env
        return f"{self.env}_{self.noise_family}{self.noise_scale:g}"

    @property
    def label(self) -> str:
        """Legend label, e.g. ``"OSCAR (λ = 0.1)"``, ``"SAC, laplace noise 0.5"``,
        ``"DreamerV3 (train ratio 32)"``, ``"OSCAR (λ = 1), bf16"``, ``"SAC, like-for-like"``,
        and each ``--by`` key last: ``"OSCAR (λ = 1), algo.model_env.on_limits=truncate"``."""
        name = ALGO_LABELS.get(self.algo, self.algo)
        if self.ball_scale is not None:
            name = f"{name} (λ = {self.ball_scale:g})"
        if self.train_ratio is not None:
            name = f"{name} (train ratio {self.train_ratio:g})"
        if self.precision != "fp32":
            name = f"{name}, {self.precision}"
        if self.comparison != "paper" and not any(key == "comparison" for key, _ in self.by):
            name = f"{name}, {self.comparison.replace('_', '-')}"
        if self.noise:
            name = f"{name}, {self.noise}"
        return ", ".join([name] + [f"{key}={value}" for key, value in self.by])


@dataclass(frozen=True)
class RunResults:
    """One run: its folder, its ``run.json`` metadata and its per-episode rows.

    Attributes:
        path: the run's folder (holding ``results.csv`` and ``run.json``).
        metadata: the run's :class:`~torchrl_oscar.results.RunMetadata`.
        rows: one dict per real episode (``episode``, ``return``, ``eval_return``, ...; floats,
            NaN for an empty cell).
        carried_after: the last episode the run really ran, where the rows after it are
            carried forward (:func:`carry_forward_held`); ``None`` for a run's own rows.
        by: ``(key, value)`` per config key it is also grouped by (``oscar-plot --by``;
            :func:`config_values`); ``()`` groups by ``run.json`` alone.
    """

    path: Path
    metadata: RunMetadata
    rows: tuple[dict[str, float], ...]
    carried_after: int | None = None
    by: tuple[tuple[str, str], ...] = ()

    @property
    def key(self) -> GroupKey:
        m = self.metadata
        return GroupKey(
            m.env,
            m.algo,
            None if m.ball_scale is None else float(m.ball_scale),
            m.noise_family,
            float(m.noise_scale),
            None if m.train_ratio is None else float(m.train_ratio),
            m.precision,
            m.comparison,
            self.by,
        )

    @property
    def seed(self) -> int:
        return int(self.metadata.seed)

    @property
    def commit(self) -> str:
        """The commit that started the run."""
        return self.metadata.commit

    @property
    def commits(self) -> list[str]:
        """Every commit that wrote part of the run (the first, then each resume's)."""
        return self.metadata.commits

    @property
    def solved_return(self) -> float | None:
        return self.metadata.solved_return

    @property
    def episodes(self) -> int:
        return len(self.rows)

    @property
    def real_rows(self) -> tuple[dict[str, float], ...]:
        """The episodes the run ran (its rows less any carried forward)."""
        return self.rows if self.carried_after is None else self.rows[: self.carried_after]

    @property
    def stopped_holding_goal(self) -> bool:
        """The run stopped early, having held the goal (``run.json``'s ``held_goal``), and
        its rows end there (not cut short by an ``episodes`` budget, nor carried yet)."""
        held = self.metadata.held_goal
        return held is not None and len(self.rows) == int(held["after_episode"])

    def column(self, name: str) -> np.ndarray:
        return np.array([row[name] for row in self.rows], dtype=float)

    def first(self, episodes: int) -> RunResults:
        """The run cut to its first ``episodes`` episodes (runs compared at one budget)."""
        return replace(self, rows=self.rows[:episodes])

    def scalar_file(self, name: str) -> Path | None:
        """The CSV logger's file of scalar ``name`` (``"loss/alpha_value"``): in
        ``<run>/<env>_<algo>_seed<k>/scalars/`` as training writes it, or ``<run>/scalars/``
        as ``docs/runs/`` keeps it; ``None`` if the run logged no such scalar."""
        experiment = f"{self.metadata.env}_{self.metadata.algo}_seed{self.seed}"
        for folder in (self.path / experiment / "scalars", self.path / "scalars"):
            if (folder / f"{name}.csv").is_file():
                return folder / f"{name}.csv"
        return None

    def scalars(self, name: str) -> dict[int, float]:
        """Scalar ``name`` keyed by episode (the logger writes a row at the env step an
        episode ended on); ``{}`` if the run logged none."""
        path = self.scalar_file(name)
        if path is None:
            return {}
        episode_at = {int(row["env_steps"]): int(row["episode"]) for row in self.rows}
        with path.open(newline="") as f:
            return {
                episode_at[int(float(step))]: float(value)
                for step, value in csv.reader(f)
                if int(float(step)) in episode_at
            }


def _run_dir(path: Path) -> Path:
    """The run folder a root file names (its ``results.csv`` or ``run.json``)."""
    if path.name in (RESULTS_FILE, METADATA_FILE):
        return path.parent
    raise ValueError(
        f"{path}: not a {RESULTS_FILE} or {METADATA_FILE} (a run is a folder holding both)"
    )


def load_runs(roots: Iterable[Path | str]) -> list[RunResults]:
    """Every run below ``roots`` (run or sweep folders, ``results.csv`` or ``run.json``
    files), each read once even where roots overlap, in a stable order.

    Raises:
        FileNotFoundError: a root does not exist, no ``results.csv`` lies below the roots, or
            a run has no ``run.json`` (the message says how to convert an older results file).
        ValueError: a root file is neither file of a run, or a ``run.json`` is malformed.
    """
    roots = [Path(r) for r in roots]
    run_dirs: list[Path] = []
    for root in roots:
        if not root.exists():
            raise FileNotFoundError(f"{root} does not exist (a run folder or a sweep folder)")
        if root.is_file():
            run_dirs.append(_run_dir(root))
        else:
            run_dirs += [p.parent for p in sorted(root.rglob(RESULTS_FILE))]
    run_dirs = list(dict.fromkeys(d.resolve() for d in run_dirs))  # overlapping roots: once
    if not run_dirs:
        raise FileNotFoundError(f"no {RESULTS_FILE} below {', '.join(map(str, roots))}")
    runs = []
    for run_dir in run_dirs:
        metadata, rows = read_run(run_dir)
        runs.append(RunResults(run_dir, metadata, tuple(rows)))
    return runs


def _value_rank(value: str) -> tuple:
    """Numbers in numeric order, before other values in text order."""
    try:
        return (0, float(value), "")
    except ValueError:
        return (1, 0.0, value)


def group_runs(runs: Iterable[RunResults]) -> dict[GroupKey, list[RunResults]]:
    """Runs by ``(env, noise, algo, λ, train ratio, precision)`` and the ``--by`` values
    (:attr:`RunResults.by`); groups ordered by env, noise (none first, then by family and
    scale), algorithm (OSCAR, SINDy-SAC, SAC, DreamerV3), λ, train ratio, precision (fp32
    first), then the ``--by`` values (numbers in numeric order); runs by seed.

    Raises:
        ValueError: two runs of one group have the same seed (the same run copied twice, or
            runs that differ in a config key: the message names the keys where their
            ``config.yaml`` differ, to group them apart by).
    """
    groups: dict[GroupKey, list[RunResults]] = defaultdict(list)
    for run in runs:
        groups[run.key].append(run)
    order = list(ALGO_LABELS)

    def rank(key: GroupKey) -> tuple:
        algo = order.index(key.algo) if key.algo in order else len(order)
        noisy = key.noise_family != "none"
        scale = -1.0 if key.ball_scale is None else key.ball_scale
        ratio = -1.0 if key.train_ratio is None else key.train_ratio
        low = key.precision != "fp32"
        return (
            key.env,
            noisy,
            key.noise_family,
            key.noise_scale,
            algo,
            key.algo,
            scale,
            ratio,
            low,
            key.precision,
            tuple((name, _value_rank(value)) for name, value in key.by),
        )

    result = {}
    for key in sorted(groups, key=rank):
        seeds = [r.seed for r in groups[key]]
        duplicated = sorted({s for s in seeds if seeds.count(s) > 1})
        if duplicated:
            twins = [r for r in groups[key] if r.seed in duplicated]
            paths = [str(r.path) for r in twins]
            hint = ""
            differing = sorted(
                set().union(
                    *(differing_keys([r.path for r in twins if r.seed == s]) for s in duplicated)
                )
            )
            if differing:
                listed = ", ".join(differing[:8]) + (", ..." if len(differing) > 8 else "")
                hint = (
                    f"; their {CONFIG_FILE} differ in {listed}: group them apart with "
                    f"oscar-plot --by {differing[0]}"
                )
            raise ValueError(f"{key.label} on {key.env}: seeds {duplicated} twice: {paths}{hint}")
        result[key] = sorted(groups[key], key=lambda r: r.seed)
    return result


def carry_forward_held(runs: Sequence[RunResults], episodes: int | None = None) -> list[RunResults]:
    """The seeds of one group, each run that stopped after holding the goal
    (``stop_when_held``) extended to ``episodes`` (default: the longest run of the group, or
    the budget a held run recorded, whichever is larger) with its held level: ``return`` is the
    mean of the held episodes' training returns, ``eval_return`` its last evaluation; the
    carried rows have no ``env_steps``, ``length`` or ``wall_s`` and
    :attr:`RunResults.carried_after` says where they start, so plots and tables mark them.

    A curve over every seed would otherwise end where the first seed stopped.

    Examples:
        >>> from torchrl_oscar.results import RunMetadata
        >>> held = {"after_episode": 3, "episodes": 2, "bar": 90.0, "budget": 5}
        >>> meta = RunMetadata(env="mountaincar", algo="oscar", seed=0, held_goal=held)
        >>> rows = tuple({"episode": e, "return": r, "eval_return": math.nan, "wall_s": e}
        ...              for e, r in [(1, -30.0), (2, 92.0), (3, 94.0)])
        >>> [run] = carry_forward_held([RunResults(Path("."), meta, rows)])
        >>> [r["return"] for r in run.rows], run.carried_after
        ([-30.0, 92.0, 94.0, 93.0, 93.0], 3)
    """
    held_budgets = [int(r.metadata.held_goal["budget"]) for r in runs if r.stopped_holding_goal]
    if episodes is None:
        episodes = max([r.episodes for r in runs] + held_budgets, default=0)
    carried = []
    for run in runs:
        if not run.stopped_holding_goal or run.episodes >= episodes:
            carried.append(run)
            continue
        held = run.metadata.held_goal
        level = float(np.mean(run.column("return")[-int(held["episodes"]) :]))
        last_eval = _last_value(run, "eval_return")
        extra = tuple(
            {
                **{column: math.nan for column in run.rows[-1]},
                "episode": float(e),
                "return": level,
                "eval_return": last_eval,
            }
            for e in range(run.episodes + 1, episodes + 1)
        )
        carried.append(replace(run, rows=run.rows + extra, carried_after=run.episodes))
    return carried


def solved_returns(runs: Iterable[RunResults]) -> dict[str, float | None]:
    """Each env's solving bar, from its runs' ``run.json`` (``solved_return``; ``None`` where
    the runs record none).

    Raises:
        ValueError: runs of one env record different bars (runs of different task versions,
            or an older run converted without its bar).
    """
    bars: dict[str, dict[float | None, list[Path]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        bar = run.solved_return
        bars[run.key.env][None if bar is None else float(bar)].append(run.path)
    result = {}
    for env, by_bar in bars.items():
        if len(by_bar) > 1:
            found = "; ".join(
                f"{bar} in {len(paths)} run{'s' if len(paths) > 1 else ''} (e.g. {paths[0]})"
                for bar, paths in by_bar.items()
            )
            raise ValueError(f"the {env} runs disagree on run.json's solved_return: {found}")
        result[env] = next(iter(by_bar))
    return result


def commit_counts(runs: Iterable[RunResults]) -> dict[str, int]:
    """How many runs each commit wrote part of (the first commit or a resume's), in order of
    first appearance."""
    counts: dict[str, int] = {}
    for run in runs:
        for commit in run.commits:
            counts[commit] = counts.get(commit, 0) + 1
    return counts


def _last_value(run: RunResults, column: str) -> float:
    values = [v for v in run.column(column) if not math.isnan(v)]
    return values[-1] if values else float("nan")
