"""Run folders that defend themselves, with real processes and real files: one writer at a
time (a second is refused in one line, exit 2, leaving the live folder byte for byte as it
was; a lock left by a SIGKILLed run blocks nothing; a named resume of a missing folder creates
nothing), damaged checkpoints caught before loading (the run falls back to the previous intact
one and continues exactly; with none intact, one line and exit 2) and verified once per
resume, a failure mid-episode that closes everything and keeps the finished rows and the last
checkpoint, a checkpoint written on a GPU that resumes on the CPU, and an unavailable
``device`` refused in one line. The Dyna loop and the DreamerV3 loop."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
from collections import Counter
from pathlib import Path

import pytest
import torch
from test_checkpoint_parts import as_if_saved_on
from test_dreamer import TINY_DREAMER
from torchrl.checkpoint import Checkpoint
from training_utils import tiny, train_cli, wait_for_rows, wandb_record

import torchrl_oscar.training.checkpointing.integrity as integrity
from torchrl_oscar.results import read_run
from torchrl_oscar.training import ConfigError, compose, run
from torchrl_oscar.training.checkpointing import (
    CHECKPOINT_DIR,
    INTEGRITY_KEY,
    DamagedCheckpointError,
    latest_checkpoint,
    verify_checkpoint,
)
from torchrl_oscar.training.collect import RealEpisodes
from torchrl_oscar.training.run_lock import LOCK_FILE, RunFolderBusy

_REPO = str(Path(__file__).resolve().parents[1])  # importable from another working directory

pytestmark = pytest.mark.integration  # trains, kills and resumes runs (tiers: tests/conftest.py)

#: every episode checkpointed, no logger's folder to compare
FAST = ["checkpoint_every=1", "logger=none"]


def _rows(run_dir: Path) -> list[dict[str, float]]:
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in read_run(run_dir)[1]]


def _oscar(run_dir: Path, *extra: str) -> list[str]:
    return tiny("oscar", "mountaincar", run_dir, *FAST, *extra)


def _oscar_csv(run_dir: Path, *extra: str) -> list[str]:
    """With the CSV logger, whose scalars a resume must cut too."""
    return tiny("oscar", "mountaincar", run_dir, "checkpoint_every=1", *extra)


def _dreamer(run_dir: Path, *extra: str) -> list[str]:
    small = ["env=acrobot", "env.max_steps=40", "checkpoint_every=1"]
    return [*TINY_DREAMER, *small, f"run_dir={run_dir}", *extra]


def _checkpoints(run_dir: Path) -> list[str]:
    return sorted(p.name for p in (run_dir / CHECKPOINT_DIR).iterdir())


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (``None``: a folder)."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() if p.is_file() else None
        for p in sorted(folder.rglob("*"))
    }


def _paused_in_its_loop(process, run_dir: Path, rows: int = 1) -> None:
    """Wait until ``process`` has written ``rows`` results rows (it holds the run folder and
    is training; past row 1, a checkpoint is there too), then stop it with SIGSTOP."""
    wait_for_rows(run_dir, rows, process, timeout=300)
    process.send_signal(signal.SIGSTOP)


# ------------------------------------------------------------------------- one writer
def test_a_second_writer_is_refused_in_one_line_and_the_first_runs_on_undisturbed(
    tmp_path,
) -> None:
    run_dir = tmp_path / "run"
    first = train_cli(*_oscar(run_dir, "episodes=4"))
    try:
        _paused_in_its_loop(first, run_dir)
        before = _tree(run_dir)
        second = train_cli(*_oscar(run_dir, "episodes=4", "resume=auto"))
        _, err = second.communicate(timeout=300)
        assert first.poll() is None  # still holding the folder while the second was refused
        assert _tree(run_dir) == before  # no Hydra snapshot, no log line, nothing
    finally:
        first.send_signal(signal.SIGCONT)
    assert second.returncode == 2, err[-3000:]
    # the first wrote Hydra's snapshot and its log itself, under the lock
    (snapshot,) = (run_dir / ".hydra").iterdir()
    assert f"run_dir={run_dir}" in (snapshot / "overrides.yaml").read_text()
    assert {"config.yaml", "hydra.yaml"} <= {p.name for p in snapshot.iterdir()}
    assert (run_dir / "train.log").is_file()
    (line,) = _error_lines(err)
    assert line.startswith(f"oscar-train: error: run_dir='{run_dir}' is in use")
    assert f"pid {first.pid} on host {socket.gethostname()}" in line
    assert first.wait(timeout=300) == 0, first.communicate()
    run(compose(_oscar(tmp_path / "straight", "episodes=4")))
    assert _rows(run_dir) == _rows(tmp_path / "straight")
    assert read_run(run_dir)[0].resumes == []  # the second never touched run.json


def test_a_second_dreamer_writer_is_refused_and_the_first_runs_on_undisturbed(tmp_path) -> None:
    run_dir = tmp_path / "run"
    first = train_cli(*_dreamer(run_dir, "episodes=2"))
    try:
        _paused_in_its_loop(first, run_dir)
        with pytest.raises(RunFolderBusy, match=rf"in use by another process: pid {first.pid}"):
            run(compose(_dreamer(run_dir, "episodes=2", "resume=auto")))
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(timeout=300) == 0, first.communicate()
    run(compose(_dreamer(tmp_path / "straight", "episodes=2")))
    assert _rows(run_dir) == _rows(tmp_path / "straight")


def test_a_seed_list_holds_its_parent_and_seed_folders_and_a_sigkilled_lock_blocks_nothing(
    tmp_path,
) -> None:
    run_dir = tmp_path / "run"
    seeds = ["seed=[0,1]", "episodes=4"]
    first = train_cli(*tiny("sac", "acrobot", run_dir, *FAST, *seeds))
    try:
        _paused_in_its_loop(first, run_dir / "seed0", rows=2)  # both seeds checkpointed
        with pytest.raises(RunFolderBusy, match=rf"run_dir='{run_dir}' is in use"):
            run(compose(tiny("sac", "acrobot", run_dir, *FAST, *seeds, "resume=auto")))
        one = run_dir / "seed1"  # a single-seed run into one of its seed folders
        with pytest.raises(RunFolderBusy, match=rf"run_dir='{one}' is in use"):
            run(compose(tiny("sac", "acrobot", one, *FAST, "seed=1", "resume=auto")))
    finally:
        os.kill(first.pid, signal.SIGKILL)  # stopped or not: killed, the lock files stay
        first.wait(timeout=60)
    holder = json.loads((run_dir / LOCK_FILE).read_text())
    assert (holder["pid"], holder["host"]) == (first.pid, socket.gethostname())
    run(compose(tiny("sac", "acrobot", run_dir, *FAST, *seeds, "resume=auto")))  # not blocked
    run(compose(tiny("sac", "acrobot", tmp_path / "straight", *FAST, *seeds)))
    for seed in ("seed0", "seed1"):
        assert _rows(run_dir / seed) == _rows(tmp_path / "straight" / seed)
        assert read_run(run_dir / seed)[0].resumes  # continued from its checkpoint
    assert (run_dir / LOCK_FILE).read_text() == ""  # released at the end: no holder named


def test_a_named_resume_of_a_missing_folder_creates_nothing_from_the_cli(tmp_path) -> None:
    cwd, missing = tmp_path / "cwd", tmp_path / "runs" / "nowhere"
    cwd.mkdir()
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [_REPO, os.environ.get("PYTHONPATH")])),
    }
    process = train_cli(*_oscar(missing, f"resume={missing}"), cwd=cwd, env=env)
    _, err = process.communicate(timeout=300)
    assert process.returncode == 2, err[-3000:]
    (line,) = _error_lines(err)
    assert line.startswith(f"oscar-train: error: resume='{missing}' is invalid")
    assert not missing.parent.exists()  # nor its parent: Hydra's job folder is the cwd
    assert list(cwd.iterdir()) == []  # and nothing of Hydra's landed there


# ------------------------------------------------------------------ damaged checkpoints
def _largest_file(checkpoint: Path, component: str) -> Path:
    (folder,) = (checkpoint / "components").glob(f"*-{component}")
    return max((p for p in folder.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)


def _truncate(path: Path) -> None:
    """What an interrupted copy leaves: the file cut to half its size."""
    os.truncate(path, path.stat().st_size // 2)


def _flip_a_bit(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10
    path.write_bytes(bytes(data))


DAMAGES = {"truncated": _truncate, "bit_flipped": _flip_a_bit, "deleted": Path.unlink}


@pytest.fixture(scope="module")
def straight_oscar(tmp_path_factory) -> Path:
    """An uninterrupted 4-episode OSCAR run (CSV logger)."""
    run_dir = tmp_path_factory.mktemp("straight") / "run"
    run(compose(_oscar_csv(run_dir, "episodes=4")))
    return run_dir


def _csv_scalars(run_dir: Path, name: str) -> list[str]:
    (path,) = run_dir.glob(f"*/scalars/{name}.csv")
    return path.read_text().splitlines()


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_one_exactly(
    damage, tmp_path, straight_oscar, caplog
) -> None:
    run(compose(_oscar_csv(tmp_path, "episodes=3")))
    assert _checkpoints(tmp_path) == ["checkpoint-000000000002", "checkpoint-000000000003"]
    newest = tmp_path / CHECKPOINT_DIR / "checkpoint-000000000003"
    record = json.loads((newest / "manifest.json").read_text())[INTEGRITY_KEY]
    files = {p.relative_to(newest).as_posix() for p in newest.rglob("*") if p.is_file()}
    assert set(record["files"]) == files - {"manifest.json"}
    assert all(len(f["sha256"]) == 64 and f["size"] >= 0 for f in record["files"].values())
    victim = _largest_file(newest, "learner")
    DAMAGES[damage](victim)
    assert not verify_checkpoint(newest).intact
    with caplog.at_level(logging.WARNING):
        run(compose(_oscar_csv(tmp_path, "episodes=4", "resume=auto")))
    (warning,) = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert "\n" not in warning and f"checkpoint {newest} is damaged" in warning
    assert victim.relative_to(newest).as_posix() in warning
    assert _rows(tmp_path) == _rows(straight_oscar)  # episodes 3-4 redone from episode 2
    assert read_run(tmp_path)[0].resumes[0]["after_episode"] == 2
    assert _csv_scalars(tmp_path, "train/return") == _csv_scalars(straight_oscar, "train/return")
    text = (tmp_path / "equations.txt").read_text()
    assert text.count("# episode 3,") == 1 and text.count("# episode 4,") == 1
    assert _checkpoints(tmp_path) == [
        "checkpoint-000000000003",
        "checkpoint-000000000003.damaged",  # set aside, for a look
        "checkpoint-000000000004",
    ]


def test_with_no_intact_checkpoint_resume_is_refused_in_one_line(tmp_path) -> None:
    run(compose(_oscar(tmp_path, "episodes=3")))
    older, newest = sorted((tmp_path / CHECKPOINT_DIR).iterdir())
    victim = _largest_file(newest, "learner")
    _truncate(victim)
    (older / "manifest.json").unlink()
    resumed = train_cli(*_oscar(tmp_path, "episodes=4", "resume=auto"))
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 2, err[-3000:]
    (line,) = _error_lines(err)
    assert line.startswith(f"oscar-train: error: resume: checkpoint {newest} is damaged")
    assert f"({victim.relative_to(newest).as_posix()} holds " in line
    assert f"{older.name}: manifest.json is missing" in line
    assert len(_rows(tmp_path)) == 3  # nothing written
    with pytest.raises(DamagedCheckpointError):
        latest_checkpoint(tmp_path)


def test_a_damaged_dreamer_checkpoint_falls_back_to_the_previous_one_exactly(
    tmp_path,
) -> None:
    run(compose(_dreamer(tmp_path / "straight", "episodes=3")))
    split = tmp_path / "split"
    run(compose(_dreamer(split, "episodes=2")))
    _flip_a_bit(_largest_file(split / CHECKPOINT_DIR / "checkpoint-000000000002", "agent"))
    run(compose(_dreamer(split, "episodes=3", "resume=auto")))
    assert _rows(split) == _rows(tmp_path / "straight")
    assert read_run(split)[0].resumes[0]["after_episode"] == 1


def test_a_checkpoint_from_before_integrity_records_resumes_with_a_note(tmp_path, caplog) -> None:
    run(compose(_oscar(tmp_path / "straight", "episodes=3")))
    split = tmp_path / "split"
    run(compose(_oscar(split, "episodes=2")))
    for checkpoint in (split / CHECKPOINT_DIR).iterdir():  # as checkpoints were written before
        manifest = json.loads((checkpoint / "manifest.json").read_text())
        del manifest[INTEGRITY_KEY]
        (checkpoint / "manifest.json").write_text(json.dumps(manifest))
        assert verify_checkpoint(checkpoint).intact and not verify_checkpoint(checkpoint).sealed
    with caplog.at_level(logging.WARNING):
        run(compose(_oscar(split, "episodes=3", "resume=auto")))
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and "has no integrity record" in warnings[0]
    assert _rows(split) == _rows(tmp_path / "straight")
    assert verify_checkpoint(latest_checkpoint(split)).sealed  # its next save is sealed


def test_a_resume_verifies_the_newest_checkpoint_once(tmp_path, monkeypatch) -> None:
    run(compose(_oscar(tmp_path, "episodes=2")))
    newest = latest_checkpoint(tmp_path)
    files = {p for p in newest.rglob("*") if p.is_file() and p.name != "manifest.json"}
    hashed: list[Path] = []
    original = integrity._sha256
    monkeypatch.setattr(integrity, "_sha256", lambda path: hashed.append(path) or original(path))
    run(compose(_oscar(tmp_path, "episodes=3", "resume=auto")))
    counts = Counter(p for p in hashed if newest in p.parents)
    assert set(counts) == files and set(counts.values()) == {1}  # each file read once
    assert len(read_run(tmp_path)[1]) == 3


# ----------------------------------------------------------------- a failure mid-episode
def _files_open_under(folder: Path) -> list[str]:
    """The files under ``folder`` this process holds open (from ``/proc/self/fd``)."""
    opened = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(f"{folder}/"):
            opened.append(target)
    return opened


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="reads /proc/self/fd")
def test_a_failure_mid_episode_closes_everything_and_keeps_rows_and_checkpoint(
    tmp_path, monkeypatch
) -> None:
    runs: list[RealEpisodes] = []
    original = RealEpisodes.collect

    def failing_in_episode_3(self, slots, episodes, *args, **kwargs):
        runs.append(self)
        if episodes[0] == 2:  # a few real steps of the policy, then the failure
            for _ in range(5):
                next(self.iterators[slots[0]]["policy"])
            raise RuntimeError("injected failure mid-episode")
        return original(self, slots, episodes, *args, **kwargs)

    run_dir = tmp_path / "run"
    overrides = tiny("sac", "mountaincar", run_dir, "episodes=4", "checkpoint_every=1")
    monkeypatch.setattr(RealEpisodes, "collect", failing_in_episode_3)
    with pytest.raises(RuntimeError, match="injected failure mid-episode"):
        run(compose([*overrides, "logger=wandb"]))
    monkeypatch.setattr(RealEpisodes, "collect", original)
    # the finished rows and the last checkpoint, as an uninterrupted run's first two
    run(compose(tiny("sac", "mountaincar", tmp_path / "straight", "episodes=2", "logger=none")))
    assert _rows(run_dir) == _rows(tmp_path / "straight")
    newest = latest_checkpoint(run_dir)
    assert newest.name == "checkpoint-000000000002" and verify_checkpoint(newest).sealed
    # closed: W&B's run finished as failed, no file of the run held open, collectors and
    # envs shut
    (offline,) = (run_dir / "wandb").glob("offline-run-*")
    log = (offline / "logs" / "debug.log").read_text()  # W&B's own record of the run
    assert "finishing run" in log and "got exitcode: 1" in log
    assert _files_open_under(run_dir) == []
    (real,) = set(runs)
    assert all(c.closed for one in real.collectors for c in one.values())
    assert all(env.is_closed for env in real.envs)
    assert b"train/return" in wandb_record(offline, [b"train/return"])  # the rows' metrics
    # and it resumes from there
    run(compose([*overrides, "logger=none", "resume=auto"]))
    assert [int(r["episode"]) for r in read_run(run_dir)[1]] == [1, 2, 3, 4]


# ---------------------------------------------------------------------------- devices
@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without CUDA")
def test_a_checkpoint_written_on_a_gpu_resumes_on_the_cpu_exactly(tmp_path) -> None:
    run(compose(_oscar(tmp_path / "straight", "episodes=3")))
    split = tmp_path / "split"
    run(compose(_oscar(split, "episodes=2")))
    newest = latest_checkpoint(split)
    as_if_saved_on(newest, "cuda:0")  # every tensor recorded on the GPU, sealed again
    with pytest.raises((RuntimeError, AssertionError), match="CUDA|cuda"):
        Checkpoint.read_component(newest, "learner")  # as saved: onto a GPU there is not
    run(compose(_oscar(split, "episodes=3", "resume=auto", "device=cpu")))
    assert _rows(split) == _rows(tmp_path / "straight")
    assert read_run(split)[0].resumes[0]["after_episode"] == 2


# ----------------------------------------------------------------------------- device
def _unavailable_device() -> str:
    return f"cuda:{torch.cuda.device_count()}" if torch.cuda.is_available() else "cuda"


def test_an_unavailable_device_is_refused_in_one_line_naming_the_key(tmp_path) -> None:
    device = _unavailable_device()
    process = train_cli(*_oscar(tmp_path / "r", f"device={device}"))
    _, err = process.communicate(timeout=300)
    assert process.returncode == 2, err[-3000:]
    (line,) = _error_lines(err)
    assert line.startswith(f"oscar-train: error: device='{device}' is invalid: not available")
    assert f"torch {torch.__version__}" in line and "offers cpu" in line
    assert not (tmp_path / "r" / "results.csv").exists()  # refused before any training
    with pytest.raises(ConfigError, match=rf"device='{device}' is invalid: not available"):
        run(compose(_dreamer(tmp_path / "d", f"device={device}")))
