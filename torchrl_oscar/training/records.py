"""What a run writes as it goes: the per-episode results file, equations and checkpoints.

Every file is written incrementally or atomically, so a crash keeps every finished episode
and the last complete checkpoint.
"""

from __future__ import annotations

import csv
import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "RESULT_COLUMNS",
    "ResultsWriter",
    "load_checkpoint",
    "recover_checkpoint",
    "save_checkpoint",
]

RESULT_COLUMNS = ("episode", "env_steps", "return", "length", "wall_s", "eval_return")


class ResultsWriter:
    """Appends one row per finished real episode to ``results.csv`` (flushed every row).

    The first lines are ``# key: value`` metadata (env, algo, λ, seed, commit) so that
    plotting can group runs without parsing directory names.
    """

    def __init__(self, path: Path, metadata: dict[str, Any], *, resume: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not (resume and self.path.exists())
        self._file = self.path.open("w" if fresh else "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=RESULT_COLUMNS, extrasaction="ignore")
        if fresh:
            for key, value in metadata.items():
                self._file.write(f"# {key}: {value}\n")
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: row.get(k, "") for k in RESULT_COLUMNS})
        self._file.flush()
        os.fsync(self._file.fileno())

    def note(self, key: str, value: object) -> None:
        """A ``# key: value`` line among the rows (e.g. where a resumed run continued)."""
        self._file.write(f"# {key}: {value}\n")
        self._file.flush()

    def truncate_after(self, episode: int) -> None:
        """Drop rows past ``episode`` (rows written after the checkpoint being resumed)."""
        self._file.close()
        lines = self.path.read_text().splitlines(keepends=True)
        kept, header_seen = [], False
        for line in lines:
            if line.startswith("#") or not header_seen:
                kept.append(line)
                header_seen = header_seen or line.startswith("episode,")
                continue
            if int(line.split(",", 1)[0]) <= episode:
                kept.append(line)
        self.path.write_text("".join(kept))
        self._file = self.path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=RESULT_COLUMNS, extrasaction="ignore")

    def close(self) -> None:
        self._file.close()


def read_results(path: Path) -> tuple[dict[str, str], list[dict[str, float]]]:
    """Parse a results file into ``(metadata, rows)``."""
    metadata: dict[str, str] = {}
    body = []
    for line in Path(path).read_text().splitlines():
        if line.startswith("# ") and ":" in line:
            key, value = line[2:].split(":", 1)
            metadata[key.strip()] = value.strip()
        elif line:
            body.append(line)
    rows = [
        {k: float(v) if v != "" else float("nan") for k, v in row.items()}
        for row in csv.DictReader(body)
    ]
    return metadata, rows


def rng_state() -> dict[str, Any]:
    """Global RNG states (torch, numpy, python)."""
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def save_checkpoint(directory: Path, state: dict[str, Any], buffers: dict[str, Any]) -> None:
    """Write ``state.pt`` and the replay buffers atomically into ``directory``.

    The new checkpoint is written beside the old one and swapped in with renames, so an
    interruption leaves the previous complete checkpoint in place.
    """
    directory = Path(directory)
    tmp = directory.with_name(directory.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name, buffer in buffers.items():
        if buffer is not None and len(buffer):
            buffer.dumps(tmp / name)
    torch.save(state, tmp / "state.pt")
    old = directory.with_name(directory.name + ".old")
    if directory.exists():
        if old.exists():
            shutil.rmtree(old)
        directory.rename(old)
    tmp.rename(directory)
    if old.exists():
        shutil.rmtree(old)


def recover_checkpoint(directory: Path) -> None:
    """Put back the previous checkpoint if a crash fell between :func:`save_checkpoint`'s two
    renames (the new one may be incomplete, the old one is whole)."""
    directory = Path(directory)
    old = directory.with_name(directory.name + ".old")
    if not (directory / "state.pt").is_file() and (old / "state.pt").is_file():
        if directory.exists():
            shutil.rmtree(directory)
        old.rename(directory)


def load_checkpoint(directory: Path, buffers: dict[str, Any]) -> dict[str, Any]:
    """Load ``state.pt`` and fill the given replay buffers from ``directory``."""
    directory = Path(directory)
    for name, buffer in buffers.items():
        if buffer is not None and (directory / name).exists():
            buffer.loads(directory / name)
    return torch.load(directory / "state.pt", weights_only=False)
