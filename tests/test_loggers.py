"""W&B runs that group themselves: group, job type and tags, read back from real offline runs.

Each run is a real ``wandb`` offline run made through :func:`make_logger` (what every training
seed calls) and read back from its ``run-<id>.wandb`` file: the records W&B syncs, in LevelDB's
log format, each a ``wandb_internal_pb2.Record``; the run record holds what the server shows.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from training_utils import tiny

from torchrl_oscar.training import compose, run
from torchrl_oscar.training.loggers import logger_state, make_logger

pytestmark = pytest.mark.integration  # starts W&B's service process (tiers: tests/conftest.py)

_BLOCK = 32 * 1024  # LevelDB log blocks; each record chunk has a 7-byte header
_FULL, _FIRST, _MIDDLE, _LAST = 1, 2, 3, 4


def _chunks(data: bytes) -> Iterator[bytes]:
    """The records of a ``.wandb`` file: a 7-byte ``:W&B`` header, then LevelDB log chunks
    (crc32, length, type) that never cross a 32 KiB block; a block's tail under 7 bytes is
    padding."""
    assert data[:4] == b":W&B", data[:7]
    pos, pending = 7, b""
    while pos + 7 <= len(data):
        left = _BLOCK - pos % _BLOCK
        if left < 7:
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if kind == 0:  # zero padding to the block's end
            pos += left
            continue
        chunk, pos = data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind == _FULL:
            yield chunk
        elif kind == _FIRST:
            pending = chunk
        elif kind == _MIDDLE:
            pending += chunk
        elif kind == _LAST:
            yield pending + chunk


def _run_record(run_dir: Path, timeout_s: float = 60.0):
    """The ``RunRecord`` of the one offline run below ``run_dir`` (the last one, for a resumed
    run). W&B's service process writes the file after ``finish()`` returns, so this waits."""
    from wandb.proto import wandb_internal_pb2

    deadline = time.monotonic() + timeout_s
    while True:
        found = []
        for path in sorted(run_dir.glob("wandb/offline-run-*/run-*.wandb")):
            for raw in _chunks(path.read_bytes()):
                record = wandb_internal_pb2.Record()
                record.ParseFromString(raw)
                if record.HasField("run"):
                    found.append(record.run)
        if found or time.monotonic() > deadline:
            assert found, f"no W&B run record below {run_dir}"
            return found[-1]
        time.sleep(0.5)


def _grouping(run) -> tuple[str, str, list[str]]:
    return run.run_group, run.job_type, list(run.tags)


def _offline_run(overrides: list[str], run_dir: Path, **kwargs) -> dict:
    """One real offline W&B run of ``overrides`` made as a training seed makes it: one scalar
    logged, finished; returns :func:`logger_state` (what its checkpoint would keep)."""
    cfg = compose(["logger=wandb", f"run_dir={run_dir}", *overrides])
    logger = make_logger(cfg, run_dir, **kwargs)
    logger.log_scalar("train/return", 1.0, step=1)
    state = logger_state(logger)
    logger.experiment.finish()
    return state


def test_the_seeds_of_a_training_run_share_group_and_job_type(tmp_path) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path, "seed=[0,1]", "logger=wandb")))
    runs = [_run_record(tmp_path / f"seed{k}") for k in (0, 1)]
    assert [r.display_name for r in runs] == ["mountaincar_sac_seed0", "mountaincar_sac_seed1"]
    assert runs[0].run_id != runs[1].run_id
    for one in runs:
        assert _grouping(one) == ("mountaincar_sac", "sac", ["mountaincar", "sac", "paper"])


def test_single_runs_group_by_env_and_algo_with_lambda_among_the_tags(tmp_path) -> None:
    for seed in (0, 1):
        _offline_run(["env=acrobot", "algo=oscar", f"seed={seed}"], tmp_path / f"s{seed}")
    runs = [_run_record(tmp_path / f"s{seed}") for seed in (0, 1)]
    assert [r.display_name for r in runs] == ["acrobot_oscar_seed0", "acrobot_oscar_seed1"]
    # the two seeds of one method share group and job type: a workspace averages them
    for one in runs:
        assert _grouping(one) == (
            "acrobot_oscar",
            "oscar",
            ["acrobot", "oscar", "lambda=1", "paper"],
        )


def test_an_experiment_is_the_group_and_only_model_sampling_algorithms_tag_lambda(tmp_path) -> None:
    experiment = ["+experiment=fig1b_acrobot_curves", "comparison=like_for_like"]
    _offline_run([*experiment, "algo=sac"], tmp_path / "sac")
    _offline_run([*experiment, "algo=oscar", "algo.ball.scale=0.3"], tmp_path / "oscar")
    assert _grouping(_run_record(tmp_path / "sac")) == (
        "fig1b_acrobot_curves",
        "sac",
        ["acrobot", "sac", "like_for_like"],
    )
    assert _grouping(_run_record(tmp_path / "oscar")) == (
        "fig1b_acrobot_curves",
        "oscar",
        ["acrobot", "oscar", "lambda=0.3", "like_for_like"],
    )


def test_a_sweep_is_the_group_and_a_resume_keeps_its_grouping(tmp_path) -> None:
    sweep = ["hydra.mode=MULTIRUN", f"hydra.sweep.dir={tmp_path / 'my_sweep'}"]
    run_dir = tmp_path / "run"
    state = _offline_run([*sweep, "env=mountaincar", "algo=sindy_sac"], run_dir)
    first = _run_record(run_dir)
    assert _grouping(first) == ("my_sweep", "sindy_sac", ["mountaincar", "sindy_sac", "paper"])
    assert state["wandb_group"] == "my_sweep"
    # resumed from its checkpoint by a plain command (no sweep): the same run, the same group
    _offline_run(["env=mountaincar", "algo=sindy_sac"], run_dir, resume_step=10, saved=state)
    resumed = _run_record(run_dir)
    assert resumed.run_id == first.run_id
    assert _grouping(resumed) == _grouping(first)


def test_a_group_set_in_the_logger_config_wins(tmp_path) -> None:
    _offline_run(["env=swingup", "algo=sac", "+logger.group=mine"], tmp_path)
    assert _grouping(_run_record(tmp_path)) == ("mine", "sac", ["swingup", "sac", "paper"])
