"""A run's results on disk: ``results.csv`` (one row per real episode) and ``run.json``
(and the name of the ``config.yaml`` the run writes beside them).

``results.csv`` is a plain CSV file, a header and one row per finished real episode, so
``pandas.read_csv(path)`` and ``csv.DictReader`` open it with no options. What groups a run
with others (env, algorithm, ball scale λ, seed, the commit, the commit of every resume, the
task's solving bar) lives beside it in ``run.json``. This module imports only the standard
library: the training loop writes through it, and ``torchrl_oscar.analysis``, the figures and
``oscar-plot`` read through it without importing torch, TorchRL or Hydra.

Examples:
    >>> import tempfile, pandas
    >>> run_dir = Path(tempfile.mkdtemp())
    >>> meta = RunMetadata(env="acrobot", algo="sac", seed=3, commit="abc1234")
    >>> writer = ResultsWriter(run_dir, meta)
    >>> writer.write({"episode": 1, "env_steps": 500, "return": -500.0, "length": 500,
    ...               "wall_s": 7.5, "eval_return": ""})
    >>> writer.close()
    >>> pandas.read_csv(run_dir / RESULTS_FILE).loc[0, "return"]
    np.float64(-500.0)
    >>> read_run(run_dir)[0].seed
    3
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import subprocess
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

__all__ = [
    "CONFIG_FILE",
    "METADATA_FILE",
    "RESULTS_FILE",
    "RESULT_COLUMNS",
    "ResultsWriter",
    "RunMetadata",
    "git_commit",
    "held_for",
    "read_metadata",
    "read_rows",
    "read_run",
    "upgrade_legacy_results",
    "write_metadata",
    "write_text_atomically",
]

RESULTS_FILE = "results.csv"
METADATA_FILE = "run.json"
#: the resolved config a run started with (a resume writes ``config_resumed.yaml`` beside it)
CONFIG_FILE = "config.yaml"
#: the columns of ``results.csv``; ``eval_return`` is empty between evaluations
RESULT_COLUMNS = ("episode", "env_steps", "return", "length", "wall_s", "eval_return")


@dataclass
class RunMetadata:
    """What a run is (``run.json``): enough to group it with the other seeds of its experiment.

    Attributes:
        env: task name (``mountaincar``, ``acrobot``, ``swingup``).
        algo: algorithm name (``oscar``, ``sindy_sac``, ``sac``, ``dreamerv3``).
        seed: the run's seed.
        ball_scale: λ for algorithms that sample models from the ball (OSCAR); ``None`` else.
        commit: ``git describe --dirty`` of the code that started the run.
        solved_return: the task's solving bar (:attr:`torchrl_oscar.tasks.Task.solved_return`).
        resumes: one ``{"after_episode": n, "commit": c}`` per resume, in order.
        noise_family: the real env's transition noise (``env.noise.family``; ``"none"`` for runs
            written before noise existed).
        noise_scale: its scale (``env.noise.scale``), in units of the typical one-step change.
        train_ratio: replayed steps per real step (``algo.train_ratio``) of algorithms that
            train on replayed sequences (DreamerV3); ``None`` else. It is part of the budget.
        precision: what the agent's networks compute in (``precision``: ``"fp32"``, or
            ``"bf16"``); a bf16 run is not a seed of the fp32 experiment. ``"fp32"`` for runs
            written before it was recorded.
        comparison: which settings the run compares under (``comparison``): ``"paper"`` (each
            algorithm its own preset) or ``"like_for_like"`` (every algorithm the task's OSCAR
            networks and SAC settings). ``"paper"`` for runs written before it was recorded.
        held_goal: set when the run stopped early because it had solved the task
            (``solved_return``) and its last ``episodes`` training returns all reached ``bar``
            (``stop_when_held``): ``{"after_episode", "episodes", "bar", "budget"}``,
            ``budget`` being the run's ``episodes`` setting. The analysis
            carries the run's level forward to its group's length and marks it
            (:func:`torchrl_oscar.analysis.carry_forward_held`). ``None`` otherwise, and again
            once a resume continues the run.
    """

    env: str
    algo: str
    seed: int
    ball_scale: float | None = None
    commit: str = "unknown"
    solved_return: float | None = None
    resumes: list[dict[str, Any]] = field(default_factory=list)
    noise_family: str = "none"
    noise_scale: float = 0.0
    train_ratio: float | None = None
    precision: str = "fp32"
    comparison: str = "paper"
    held_goal: dict[str, Any] | None = None

    @property
    def commits(self) -> list[str]:
        """Every commit that wrote part of the run: the first, then each resume's."""
        return list(dict.fromkeys([self.commit] + [r["commit"] for r in self.resumes]))


def git_commit(path: Path | str | None = None) -> str:
    """``git describe --always --dirty`` of the repository holding ``path`` (default: this
    package), or ``"unknown"`` outside a git checkout (e.g. an installed wheel). ``-dirty``
    marks code that differs from the commit."""
    cwd = Path(path) if path is not None else Path(__file__).parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=7", "--exclude=*"],
            capture_output=True,
            text=True,
            cwd=cwd,
            check=False,
        ).stdout.strip()
    except OSError:
        out = ""
    return out or "unknown"


def write_text_atomically(path: Path | str, text: str) -> None:
    """Replace ``path``'s content with ``text`` (no newline translation) through a temporary
    file and one rename: a crash leaves the old file or the new one, whole."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, newline="")
    os.replace(tmp, path)


def held_for(returns: Sequence[float], episodes: int | None, bar: float | None) -> bool:
    """Whether the last ``episodes`` of ``returns`` all reached ``bar`` (``False`` while there
    are fewer, or when either is ``None``).

    Examples:
        >>> held_for([-30.0, 91.0, 93.0, 95.0], 3, 90.0), held_for([91.0, 80.0, 95.0], 2, 90.0)
        (True, False)
    """
    if episodes is None or bar is None or len(returns) < episodes:
        return False
    return all(r >= bar for r in returns[len(returns) - episodes :])


def write_metadata(run_dir: Path | str, metadata: RunMetadata) -> Path:
    """Write ``run_dir/run.json`` atomically (a crash leaves the previous version whole)."""
    path = Path(run_dir) / METADATA_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(path, json.dumps(asdict(metadata), indent=2) + "\n")
    return path


def read_metadata(run_dir: Path | str) -> RunMetadata:
    """``run_dir/run.json`` as :class:`RunMetadata`.

    Raises:
        FileNotFoundError: no ``run.json`` (with a hint for results from before it existed).
        ValueError: ``run.json`` lacks a required field or has an unknown one.
    """
    run_dir = Path(run_dir)
    path = run_dir / METADATA_FILE
    if not path.is_file():
        hint = ""
        if _is_legacy(run_dir / RESULTS_FILE):
            hint = (
                f"; its {RESULTS_FILE} has the older '# key: value' metadata lines: convert it "
                "with torchrl_oscar.results.upgrade_legacy_results"
            )
        raise FileNotFoundError(f"{path} does not exist{hint}")
    data = json.loads(path.read_text())
    known = {f.name for f in fields(RunMetadata)}
    unknown = sorted(set(data) - known)
    missing = [k for k in ("env", "algo", "seed") if k not in data]
    if unknown or missing:
        raise ValueError(f"{path}: missing fields {missing}, unknown fields {unknown}")
    return RunMetadata(**data)


def _is_legacy(path: Path) -> bool:
    return path.is_file() and path.read_text()[:2] == "# "


def read_rows(path: Path | str) -> list[dict[str, float]]:
    """The rows of a ``results.csv``, every value a float (an empty cell is NaN).

    Raises:
        ValueError: the header is not :data:`RESULT_COLUMNS` (another file, or an older run).
    """
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != RESULT_COLUMNS:
            raise ValueError(
                f"{path}: header {reader.fieldnames} is not {list(RESULT_COLUMNS)}"
                + (
                    " (an older results file: see upgrade_legacy_results)"
                    if _is_legacy(path)
                    else ""
                )
            )
        return [{k: float(v) if v != "" else math.nan for k, v in row.items()} for row in reader]


def read_run(path: Path | str) -> tuple[RunMetadata, list[dict[str, float]]]:
    """A run folder (or its ``results.csv``) as ``(metadata, rows)``."""
    path = Path(path)
    run_dir = path.parent if path.name == RESULTS_FILE else path
    return read_metadata(run_dir), read_rows(run_dir / RESULTS_FILE)


class ResultsWriter:
    """Appends one row per finished real episode to ``run_dir/results.csv`` (fsynced per row)
    and keeps ``run_dir/run.json`` current.

    Args:
        run_dir: the run's folder.
        metadata: what the run is; written to ``run.json`` now.
        resume_after: continue a run whose checkpoint holds this many episodes: rows written
            after that checkpoint (the episodes about to be redone) are dropped, and the resume
            is recorded in ``run.json``. ``None`` starts a fresh file.

    Attributes:
        returns: the training return of every episode in the file, a resumed run's earlier
            ones included (what :func:`held_for` looks back over).
        best_return: the highest training or evaluation return in the file (``-inf`` before
            the first row): whether the run has solved its task yet.
    """

    def __init__(
        self, run_dir: Path | str, metadata: RunMetadata, *, resume_after: int | None = None
    ) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / RESULTS_FILE
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.metadata = metadata
        self.returns: list[float] = []
        self.best_return = -math.inf
        if resume_after is not None and self.path.is_file():
            self._keep_rows_up_to(resume_after)
            for row in read_rows(self.path):
                self._note(row["return"], row["eval_return"])
            self._file = self.path.open("a", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=RESULT_COLUMNS)
        else:
            self._file = self.path.open("w", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=RESULT_COLUMNS)
            self._writer.writeheader()
            self._file.flush()
        write_metadata(self.run_dir, metadata)

    def _keep_rows_up_to(self, episode: int) -> None:
        with self.path.open(newline="") as f:
            rows = [row for row in csv.DictReader(f) if int(row["episode"]) <= episode]
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=RESULT_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomically(self.path, text.getvalue())

    def write(self, row: dict[str, Any]) -> None:
        """Append one episode's row (keys: :data:`RESULT_COLUMNS`; missing ones stay empty).

        Raises:
            KeyError: ``row`` has a key that is not a results column.
        """
        unknown = sorted(set(row) - set(RESULT_COLUMNS))
        if unknown:
            raise KeyError(f"not results columns: {unknown} (allowed: {list(RESULT_COLUMNS)})")
        self._writer.writerow({k: row.get(k, "") for k in RESULT_COLUMNS})
        self._file.flush()
        os.fsync(self._file.fileno())
        self._note(*(row.get(k, "") for k in ("return", "eval_return")))

    def _note(self, episode_return: float | str, eval_return: float | str) -> None:
        returns = [math.nan if v == "" else float(v) for v in (episode_return, eval_return)]
        self.returns.append(returns[0])
        self.best_return = max([self.best_return] + [r for r in returns if not math.isnan(r)])

    def record_held_goal(self, episodes: int, bar: float, budget: int) -> None:
        """Note in ``run.json`` that the run stops now, solved, after its last ``episodes``
        training returns all reached ``bar`` (of a ``budget`` of episodes)."""
        self.metadata = replace(
            self.metadata,
            held_goal={
                "after_episode": len(self.returns),
                "episodes": int(episodes),
                "bar": float(bar),
                "budget": int(budget),
            },
        )
        write_metadata(self.run_dir, self.metadata)

    def close(self) -> None:
        self._file.close()


def upgrade_legacy_results(run_dir: Path | str, solved_return: float | None = None) -> bool:
    """Convert a ``results.csv`` written before ``run.json`` existed (``# key: value`` lines
    above and among the rows) into the plain CSV + ``run.json`` pair; ``False`` if it was not
    in the old format. The ``# resumed after episode n: commit c`` lines among the rows
    become ``resumes``; ``solved_return`` (not in the old files) goes into ``run.json``."""
    run_dir = Path(run_dir)
    path = run_dir / RESULTS_FILE
    if not _is_legacy(path):
        return False
    header: dict[str, str] = {}
    resumes: list[dict[str, Any]] = []
    body: list[str] = []
    for line in path.read_text().splitlines():
        if line.startswith("# ") and ":" in line:
            key, value = (s.strip() for s in line[2:].split(":", 1))
            if key.startswith("resumed after episode "):
                episode = int(key.removeprefix("resumed after episode "))
                resumes.append({"after_episode": episode, "commit": value.removeprefix("commit ")})
            else:
                header[key] = value
        elif line:
            body.append(line)
    scale = header.get("ball_scale", "")
    metadata = RunMetadata(
        env=header["env"],
        algo=header["algo"],
        seed=int(header["seed"]),
        ball_scale=float(scale) if scale != "" and header["algo"] == "oscar" else None,
        commit=header.get("commit", "unknown"),
        solved_return=solved_return,
        resumes=resumes,
    )
    write_metadata(run_dir, metadata)
    write_text_atomically(path, "\n".join(body) + "\n")
    return True
