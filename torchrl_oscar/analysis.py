"""Results of many runs: find them, group them by their metadata, and summarise each group.

Every run writes ``results.csv`` (one row per real episode) and ``run.json`` (env, algorithm,
λ, seed, the commits that wrote it, the task's solving bar); this module reads them through
:mod:`torchrl_oscar.results` only, so a sweep's runs are grouped without parsing directory
names, wherever they were made (joblib, Slurm or Ray jobs, or single ``oscar-train`` runs copied
together). It imports neither torch, TorchRL, Hydra nor gymnasium.

**Scores.** Each seed of a group contributes one score per quantity:

* *final training return*: the return of the run's last real episode (the exploring policy;
  OSCAR's acts on a model drawn from the ball, so this is noisy);
* *last evaluation return*: the deterministic policy's return at the run's last evaluation
  (``eval_return``, the mean over ``algo.eval_episodes`` episodes; a seed never evaluated has
  no score and is left out).

Scores are raw returns (each comparison is within one env, so nothing is normalised), and each
run is scored at the end of its own budget: groups with different numbers of episodes (the
table's ``episodes`` column) are compared as they are.

**Grouping by a config key** (``oscar-plot --by KEY``). Runs are grouped by their ``run.json``;
:func:`config_values` reads any further key from a run's resolved ``config.yaml`` (dotted, e.g.
``algo.model_env.on_limits``), and :attr:`RunResults.by` carries those values into its
:class:`GroupKey`, so runs that differ only there are two groups, labelled
``"OSCAR (λ = 1), algo.model_env.on_limits=truncate"``, compared with each other by
:func:`contrasts`. A run whose ``config.yaml`` lacks the key is an error naming the key and the
run's folder (no silent "unset" group: a mistyped key would make one); a key renamed since a
run was made is read under its old name (:data:`RENAMED_KEYS`).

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
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_oscar.config_files import flatten_config
from torchrl_oscar.results import METADATA_FILE, RESULTS_FILE, RunMetadata, read_run
from torchrl_oscar.seeding import numpy_global_seed

__all__ = [
    "ALGO_LABELS",
    "BOOTSTRAP_REPS",
    "BOOTSTRAP_SEED",
    "CONFIG_FILE",
    "ADDED_KEYS",
    "CURVE_REPS",
    "ENV_LABELS",
    "RENAMED_KEYS",
    "SCORES",
    "ConfigValue",
    "Curve",
    "GroupKey",
    "GroupSummary",
    "IQMCurve",
    "Improvement",
    "Interval",
    "Retention",
    "RunResults",
    "carry_forward_held",
    "commit_counts",
    "config_values",
    "contrast_table",
    "contrasts",
    "final_scores",
    "group_runs",
    "improvement_table",
    "improvements",
    "iqm",
    "iqm_curve",
    "iqm_interval",
    "label_by",
    "learning_curve",
    "load_runs",
    "probability_of_improvement",
    "retention",
    "solved_returns",
    "summarize",
    "summary_table",
]

ALGO_LABELS = {"oscar": "OSCAR", "sindy_sac": "SINDy-SAC", "sac": "SAC", "dreamerv3": "DreamerV3"}
ENV_LABELS = {"mountaincar": "MountainCar", "acrobot": "Acrobot", "swingup": "Swing-up"}
#: the algorithm whose groups are compared with every other group of their env
OSCAR = "oscar"
#: per-seed scores: name -> (results column, what the tables call it)
SCORES = {
    "final_return": ("return", "final training return"),
    "final_eval_return": ("eval_return", "last evaluation return"),
}
#: bootstrap resamples for a table's intervals (IQM, probability of improvement)
BOOTSTRAP_REPS = 10_000
#: bootstrap resamples for the per-episode intervals of an IQM curve
CURVE_REPS = 2_000
#: the bootstrap's seed: the same runs always give the same table
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95
#: the resolved config a run started with, beside its ``results.csv`` (``--by`` keys)
CONFIG_FILE = "config.yaml"
#: config keys renamed since runs were made: ``new key -> (old key, {old value: new value})``
#: (CHANGELOG, Breaking), so that a run made before the rename groups with the later ones
RENAMED_KEYS: dict[str, tuple[str, dict[Any, Any]]] = {
    "algo.model_env.on_limits": (
        "algo.model_env.limits_terminate",
        {True: "terminate", False: "truncate"},
    ),
}
#: config keys added since runs were made: ``key -> the value every run made before had``
#: (``oscar-plot --by comparison`` groups the runs made before it as ``paper``)
ADDED_KEYS: dict[str, Any] = {"comparison": "paper"}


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


def _read_config(run_dir: Path) -> dict[str, Any]:
    """``run_dir/config.yaml`` as a nested dict (PyYAML, which OmegaConf writes it with)."""
    import yaml

    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{run_dir}: no {CONFIG_FILE} (the resolved config every run writes), so it cannot "
            "be grouped by a config key"
        )
    config = yaml.safe_load(path.read_text())
    if not isinstance(config, dict):
        raise ValueError(f"{path}: not a mapping of config keys")
    return config


def _lookup(config: dict[str, Any], key: str) -> tuple[bool, Any, str]:
    """``(found, value, deepest section found)`` of dotted ``key`` in a nested config."""
    node: Any = config
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            return False, node, ".".join(parts[:i])
        node = node[part]
    return True, node, key


def _config_text(value: Any) -> str:
    """A config value as a label shows it: YAML's ``true`` / ``null``, numbers by ``:g``
    (``1`` and ``1.0`` are one value), lists as JSON."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, int | float):
        return f"{value:g}"
    if isinstance(value, list):
        return json.dumps(value)
    return str(value)


@dataclass(frozen=True)
class ConfigValue:
    """One config key's value in one run (:func:`config_values`).

    Attributes:
        key: the dotted key asked for (``algo.model_env.on_limits``).
        value: its value as labels show it (``"truncate"``, ``"0.05"``, ``"true"``).
        read_from: the key it was read under: ``key``, its older name (:data:`RENAMED_KEYS`)
            in a run made before the rename, or ``""`` for a key the run predates
            (:data:`ADDED_KEYS`: the value every such run had).
    """

    key: str
    value: str
    read_from: str


def config_values(run_dir: Path | str, keys: Sequence[str]) -> list[ConfigValue]:
    """The values of dotted config ``keys`` in ``run_dir/config.yaml`` (the resolved config
    the run started with; a resume may change only what ``RESUMABLE_CHANGES`` of
    :mod:`torchrl_oscar.training.checkpointing` lists, so for those keys this is the start's).
    A key renamed since the run was made is read under its old name (:data:`RENAMED_KEYS`).

    Raises:
        FileNotFoundError: the run has no ``config.yaml``.
        ValueError: a key is neither in the config nor, renamed, under its old name (the
            message names the key, the run folder and the keys of the deepest section found),
            or names a section of the config rather than a value.

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> _ = (run / CONFIG_FILE).write_text("algo:\\n  sac:\\n    tau: 0.05\\n")
        >>> [(v.key, v.value) for v in config_values(run, ["algo.sac.tau"])]
        [('algo.sac.tau', '0.05')]
    """
    run_dir = Path(run_dir)
    config = _read_config(run_dir)
    result = []
    for key in keys:
        found, value, section = _lookup(config, key)
        read_from = key
        if not found and key in RENAMED_KEYS:
            old_key, old_values = RENAMED_KEYS[key]
            old_found, old_value, _ = _lookup(config, old_key)
            if old_found and old_value in old_values:
                found, value, read_from = True, old_values[old_value], old_key
        if not found and key in ADDED_KEYS:
            found, value, read_from = True, ADDED_KEYS[key], ""
        if not found:
            where = f"its section {section!r}" if section else "its top level"
            has = ", ".join(sorted(value)) if isinstance(value, dict) else "no keys"
            raise ValueError(
                f"config key {key!r} is not in {run_dir / CONFIG_FILE} ({where} has: {has})"
            )
        if isinstance(value, dict):
            raise ValueError(
                f"config key {key!r} in {run_dir / CONFIG_FILE} is a section "
                f"(keys: {', '.join(sorted(value))}), not a value"
            )
        result.append(ConfigValue(key, _config_text(value), read_from))
    return result


def _differing_keys(run_dirs: Sequence[Path]) -> list[str]:
    """The config keys (``run_dir`` aside) whose values differ between the runs' config.yaml;
    ``[]`` if a run has none."""
    try:
        configs = [flatten_config(_read_config(d)) for d in run_dirs]
    except (FileNotFoundError, ValueError):
        return []
    keys = sorted(set().union(*configs) - {"run_dir"})
    return [k for k in keys if len({json.dumps(c.get(k), default=str) for c in configs}) > 1]


def _value_rank(value: str) -> tuple:
    """Numbers in numeric order, before other values in text order."""
    try:
        return (0, float(value), "")
    except ValueError:
        return (1, 0.0, value)


def label_by(runs: list[RunResults], by: Sequence[str]) -> tuple[list[RunResults], tuple[str, ...]]:
    """The runs with their ``by`` values set (:func:`config_values`; ``oscar-plot --by``,
    ``scripts/block_returns.py --by``), and a note per key read under its older name.

    Raises:
        ValueError: a key given twice, or see :func:`config_values`.
    """
    if not by:
        return runs, ()
    twice = sorted({k for k in by if list(by).count(k) > 1})
    if twice:
        raise ValueError(f"--by {', '.join(twice)} given more than once")
    labelled, renamed = [], defaultdict(int)
    for run in runs:
        values = config_values(run.path, by)
        for value in values:
            if value.read_from != value.key:
                renamed[(value.key, value.read_from)] += 1
        labelled.append(replace(run, by=tuple((v.key, v.value) for v in values)))
    notes = tuple(
        f"{key} read from the older key {old} in {n} run{'s' if n > 1 else ''} "
        f"(renamed; torchrl_oscar.analysis.RENAMED_KEYS)"
        if old
        else f"{key} absent from {n} run{'s' if n > 1 else ''} made before it existed: read as "
        f"{ADDED_KEYS[key]!r} (torchrl_oscar.analysis.ADDED_KEYS)"
        for (key, old), n in renamed.items()
    )
    return labelled, notes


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
                    *(_differing_keys([r.path for r in twins if r.seed == s]) for s in duplicated)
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


# --------------------------------------------------------------------------- tables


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


def _last_value(run: RunResults, column: str) -> float:
    values = [v for v in run.column(column) if not math.isnan(v)]
    return values[-1] if values else float("nan")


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
