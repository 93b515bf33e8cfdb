"""The Dyna loop end to end with real components and tiny budgets: what a run writes, and
resume after clean stops, crashes, SIGTERM and SIGKILL."""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import random
import shutil
import signal
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint
from torchrl.data import ListStorage, ReplayBuffer
from torchrl.envs import ExplorationType, set_exploration_type
from training_utils import fit_ball_on_a_rollout, tiny, train_cli, wait_for_rows, wandb_record

from torchrl_oscar.envs.imagination import NEAR_GOAL, Imagination, RealRows, imagined_step_means
from torchrl_oscar.results import RESULT_COLUMNS, read_run
from torchrl_oscar.tasks import get_task
from torchrl_oscar.training import ConfigError, compose, run
from torchrl_oscar.training.checkpointing import (
    CHECKPOINT_DIR,
    ReplayBufferRows,
    latest_checkpoint,
)
from torchrl_oscar.training.config import validate
from torchrl_oscar.training.factories import make_replay_buffer, make_seed_group

pytestmark = pytest.mark.integration  # trains runs (tiers: tests/conftest.py)


@pytest.mark.parametrize(
    ("algo", "env"),
    list(itertools.product(["oscar", "sindy_sac", "sac"], ["mountaincar", "acrobot", "swingup"])),
)
def test_smoke_run_of_every_algorithm_on_every_env(algo, env, tmp_path) -> None:
    summary = run(compose(tiny(algo, env, tmp_path)))
    assert len(summary.returns) == 2
    meta, rows = read_run(tmp_path)
    assert [int(r["episode"]) for r in rows] == [1, 2]
    assert (meta.env, meta.algo, meta.seed, meta.precision) == (env, algo, 0, "fp32")
    assert (meta.ball_scale is not None) == (algo == "oscar")  # only OSCAR samples from the ball
    assert all(r["length"] <= 60 for r in rows)
    assert rows[-1]["env_steps"] == sum(r["length"] for r in rows)
    assert latest_checkpoint(tmp_path) is not None
    assert (tmp_path / "config.yaml").exists()
    losses = {k: v for k, v in summary.last_metrics.items() if k.startswith("loss/")}
    assert {"loss/actor", "loss/qvalue"} <= set(losses)
    assert losses["loss/updates"] >= 1  # the SAC updates so far, a whole number
    assert losses["loss/updates"] == int(losses["loss/updates"])
    assert all(math.isfinite(v) for v in losses.values()), losses
    if algo != "sac":
        text = (tmp_path / "equations.txt").read_text()
        assert "# episode 1" in text and "# episode 2" in text
        assert "model/one_step_error_ratio" in summary.last_metrics
        assert "imagined/done_fraction" in summary.last_metrics
        assert "ball/logdet_shape" in summary.last_metrics
    scalars = tmp_path / f"{env}_{algo}_seed0" / "scalars"
    for namespace in ("train", "eval", "loss", "time"):
        assert (scalars / namespace).is_dir(), namespace


def test_results_open_with_pandas_and_dictreader_and_metadata_sits_beside(tmp_path) -> None:
    summary = run(compose(tiny("sac", "acrobot", tmp_path, "seed=3")))
    frame = pd.read_csv(tmp_path / "results.csv")
    assert tuple(frame.columns) == RESULT_COLUMNS
    assert frame["return"].tolist() == pytest.approx(summary.returns)
    assert frame["env_steps"].tolist() == frame["length"].cumsum().tolist()
    with (tmp_path / "results.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == [1, 2]
    metadata = json.loads((tmp_path / "run.json").read_text())
    assert metadata["env"] == "acrobot" and metadata["algo"] == "sac" and metadata["seed"] == 3
    assert metadata["ball_scale"] is None and metadata["solved_return"] == -100.0
    assert metadata["commit"] and metadata["resumes"] == []


def test_same_seed_gives_identical_first_losses(tmp_path) -> None:
    a = run(compose(tiny("oscar", "mountaincar", tmp_path / "a", "episodes=1")))
    b = run(compose(tiny("oscar", "mountaincar", tmp_path / "b", "episodes=1")))
    c = run(compose(tiny("oscar", "mountaincar", tmp_path / "c", "episodes=1", "seed=1")))
    assert a.first_losses and a.first_losses == b.first_losses
    assert a.returns == b.returns
    assert a.first_losses != c.first_losses


def _rows_without_wall_time(run_dir: Path) -> list[dict[str, float]]:
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in read_run(run_dir)[1]]


def _csv_scalars(run_dir: Path, exp_name: str) -> dict[str, list[str]]:
    scalars = run_dir / exp_name / "scalars"
    return {str(p.relative_to(scalars)): p.read_text().splitlines() for p in scalars.rglob("*.csv")}


def test_a_fresh_start_over_an_earlier_start_keeps_only_its_own_scalars(tmp_path) -> None:
    """``resume=auto`` where an earlier start left results but no checkpoint starts afresh: its
    results.csv and its CSV scalars both hold the new start's episodes only, as a run in an
    empty folder does."""
    fresh = run(compose(tiny("sac", "mountaincar", tmp_path / "fresh", "episodes=2")))
    again = tmp_path / "again"
    run(compose(tiny("sac", "mountaincar", again, "episodes=1", "checkpoint_every=100")))
    shutil.rmtree(again / CHECKPOINT_DIR)  # the earlier start: a row, scalars, no checkpoint
    with pytest.warns(UserWarning, match="no checkpoint; starting it afresh"):
        second = run(compose(tiny("sac", "mountaincar", again, "episodes=2", "resume=auto")))
    assert second.returns == fresh.returns
    exp = "mountaincar_sac_seed0"
    assert (
        _csv_scalars(again, exp)["train/return.csv"]
        == (_csv_scalars(tmp_path / "fresh", exp)["train/return.csv"])
    )
    assert len(_csv_scalars(again, exp)["train/return.csv"]) == 2


@pytest.mark.parametrize(
    ("algo", "env"),
    [
        ("oscar", "mountaincar"),
        ("sindy_sac", "mountaincar"),
        ("sac", "mountaincar"),
        ("oscar", "acrobot"),
        ("oscar", "swingup"),
        ("oscar", "acrobot:noise"),
    ],
)
def test_resume_continues_exactly_like_an_uninterrupted_run(algo, env, tmp_path) -> None:
    env, _, noisy = env.partition(":")
    extra = ["env.noise.family=student_t", "env.noise.scale=0.5"] if noisy else []
    straight = run(compose(tiny(algo, env, tmp_path / "straight", "episodes=4", *extra)))
    run(compose(tiny(algo, env, tmp_path / "split", "episodes=2", *extra)))
    split = tmp_path / "split"
    resumed = run(compose(tiny(algo, env, split, "episodes=4", f"resume={split}", *extra)))
    assert resumed.returns == straight.returns[2:]
    assert resumed.last_metrics["loss/qvalue"] == straight.last_metrics["loss/qvalue"]
    assert resumed.last_metrics["loss/actor"] == straight.last_metrics["loss/actor"]
    assert _rows_without_wall_time(split) == _rows_without_wall_time(tmp_path / "straight")
    assert (split / "config_resumed.yaml").exists()
    meta, _ = read_run(split)
    assert [r["after_episode"] for r in meta.resumes] == [2]
    # the CSV logger's scalars continue where the checkpoint was: each step once
    exp = f"{env}_{algo}_seed0"
    assert (
        _csv_scalars(split, exp)["train/return.csv"]
        == _csv_scalars(tmp_path / "straight", exp)["train/return.csv"]
    )
    if algo != "sac":
        assert (split / "equations.txt").read_text().count("# episode") == (
            (tmp_path / "straight" / "equations.txt").read_text().count("# episode")
        )


def test_a_crash_keeps_every_finished_episode_and_resume_drops_what_came_after(
    tmp_path, monkeypatch
) -> None:
    calls = {"n": 0}
    original = Imagination.batches

    def crash_in_third_dyna_phase(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("simulated crash")
        return original(*args, **kwargs)

    overrides = tiny("oscar", "mountaincar", tmp_path, "episodes=4", "checkpoint_every=2")
    monkeypatch.setattr(Imagination, "batches", crash_in_third_dyna_phase)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(compose(overrides))
    assert [int(r["episode"]) for r in read_run(tmp_path)[1]] == [1, 2]
    assert latest_checkpoint(tmp_path).name.endswith("000002")
    monkeypatch.setattr(Imagination, "batches", original)
    straight = run(compose(tiny("oscar", "mountaincar", tmp_path / "straight", "episodes=4")))
    resumed = run(compose([*overrides, f"resume={tmp_path}"]))
    assert resumed.returns == straight.returns[2:]
    text = (tmp_path / "equations.txt").read_text()
    assert [line.split(",")[0] for line in text.splitlines() if line.startswith("# episode")] == [
        "# episode 1",
        "# episode 2",
        "# episode 3",
        "# episode 4",
    ]


def _wandb_runs(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "wandb").glob("offline-run-*"))


def _wandb_id(offline_run: Path) -> str:
    """The run id, from the run's ``run-<id>.wandb`` file (the folder's name gets a ``-1``
    suffix when two runs start within the same second)."""
    (record,) = offline_run.glob("run-*.wandb")
    return record.stem.removeprefix("run-")


def test_wandb_offline_run_holds_our_metrics_and_a_resume_continues_its_id(tmp_path) -> None:
    run(compose(tiny("oscar", "mountaincar", tmp_path, "logger=wandb")))
    runs = _wandb_runs(tmp_path)
    assert len(runs) == 1
    keys = [b"train/return", b"loss/qvalue", b"model/one_step_error_ratio", b"model/equations"]
    blobs = wandb_record(runs[0], keys)
    for key in keys:
        assert key in blobs, key
    run_id = _wandb_id(runs[0])
    more = ["logger=wandb", "episodes=3", "resume=auto"]
    run(compose(tiny("oscar", "mountaincar", tmp_path, *more)))
    resumed = [r for r in _wandb_runs(tmp_path) if r != runs[0]]
    assert [_wandb_id(r) for r in resumed] == [run_id]  # the same W&B run
    record = wandb_record(resumed[0], [run_id.encode(), b"_step"])
    assert run_id.encode() in record and b"_step" in record  # rewound: resume_from=<id>?_step=


def test_tensorboard_resume_purges_the_steps_after_the_checkpoint(tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def steps(run_dir: Path) -> list[tuple[int, float]]:
        acc = EventAccumulator(str(run_dir / "mountaincar_sac_seed0"))
        acc.Reload()
        return [(e.step, e.value) for e in acc.Scalars("train/return")]

    straight = tmp_path / "straight"
    run(compose(tiny("sac", "mountaincar", straight, "logger=tensorboard", "episodes=3")))
    split = tmp_path / "split"
    run(compose(tiny("sac", "mountaincar", split, "logger=tensorboard", "episodes=2")))
    # readers order event files by name, `<unix second>.<host>.<pid>.<writer count>`, and the
    # count is not zero-padded: within one second of one process (here, not in real resumes)
    # writer 10 would be read before writer 9. A later second orders them as processes would.
    time.sleep(1.1)
    # what a process killed after its checkpoint would leave: an event past the checkpoint
    from torch.utils.tensorboard import SummaryWriter

    stale = SummaryWriter(str(split / "mountaincar_sac_seed0"))
    stale.add_scalar("train/return", 12345.0, global_step=150)
    stale.close()
    time.sleep(1.1)
    more = ["logger=tensorboard", "episodes=3", "resume=auto"]
    run(compose(tiny("sac", "mountaincar", split, *more)))
    assert steps(split) == steps(straight)


def test_bad_config_fails_before_any_training(tmp_path) -> None:
    with pytest.raises(ConfigError, match="algo.ball.scale"):
        run(compose(tiny("oscar", "mountaincar", tmp_path, "algo.ball.scale=-1")))
    assert not (tmp_path / "results.csv").exists()


def test_cli_config_error_is_one_line_and_exit_status_2(tmp_path) -> None:
    process = train_cli(f"run_dir={tmp_path / 'r'}", "algo.ball.scale=-1", "progress=false")
    _, err = process.communicate(timeout=300)
    assert process.returncode == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1].startswith("oscar-train: error: algo.ball.scale=-1")
    assert "Traceback" not in err


def test_rerunning_a_finished_run_changes_nothing(tmp_path, capsys) -> None:
    overrides = tiny("sac", "mountaincar", tmp_path, "resume=auto")
    run(compose(overrides))
    results = (tmp_path / "results.csv").read_text()
    again = run(compose(overrides))
    assert again.returns == []
    assert "all 2 episodes done (episodes=2)" in capsys.readouterr().out
    assert (tmp_path / "results.csv").read_text() == results
    assert not (tmp_path / "config_resumed.yaml").exists()


def test_a_fresh_run_refuses_a_folder_holding_a_checkpoint(tmp_path) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path)))
    with pytest.raises(ConfigError, match="already holds a run's checkpoint"):
        run(compose(tiny("sac", "mountaincar", tmp_path)))


def _folder_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def test_a_checkpoint_holds_the_real_buffers_filled_rows_not_its_capacity(tmp_path) -> None:
    run(compose(tiny("sindy_sac", "mountaincar", tmp_path)))  # 10^6-row buffers, as in the paper
    path = latest_checkpoint(tmp_path)
    manifest = Checkpoint.manifest(path)["components"]
    assert {"real_buffer_rows", "imagined_buffer_rows"} <= set(manifest)
    assert not {"real_buffer", "imagined_buffer"} & set(manifest)  # TorchRL's whole dump
    states = {n: Checkpoint.read_component(path, n) for n in manifest if n.endswith("_rows")}
    _, rows = read_run(tmp_path)
    assert states["real_buffer_rows"]["length"] == rows[-1]["env_steps"]  # every real step
    for name, state in states.items():
        row_bytes = TensorDict(state["rows"], batch_size=[state["length"]]).bytes()
        folder = path / manifest[name]["path"]
        assert _folder_bytes(folder) <= row_bytes + 64 * 1024, name  # the rows and metadata


def test_replay_buffer_rows_restore_a_wrapped_buffer_that_samples_like_the_saved_one(
    tmp_path,
) -> None:
    saved, restored = make_replay_buffer(5, batch_size=4), make_replay_buffer(5, batch_size=4)
    data = TensorDict({"observation": torch.arange(14.0).reshape(7, 2)}, batch_size=[7])
    saved.extend(data)  # 7 rows into 5: the writer has wrapped round to index 2
    Checkpoint(buffer=ReplayBufferRows(saved)).save(tmp_path / "checkpoint")
    Checkpoint(buffer=ReplayBufferRows(restored)).load(tmp_path / "checkpoint")
    assert len(restored) == len(saved) == 5
    assert torch.equal(restored.storage[:5]["observation"], saved.storage[:5]["observation"])
    cursor = {"_cursor": 2, "_write_count": 7}
    assert restored.writer.state_dict() == saved.writer.state_dict() == cursor
    more = TensorDict({"observation": -torch.ones(1, 2)}, batch_size=[1])
    saved.extend(more)
    restored.extend(more)  # lands where the saved buffer's next row did
    torch.manual_seed(0)
    a = saved.sample()
    torch.manual_seed(0)
    assert torch.equal(restored.sample()["observation"], a["observation"])


def test_replay_buffer_rows_refuse_a_buffer_they_cannot_restore_exactly() -> None:
    with pytest.raises(TypeError, match="TensorStorage, got ListStorage"):
        ReplayBufferRows(ReplayBuffer(storage=ListStorage(4)))


def _as_checkpoint_before_buffer_rows(path: Path, capacities: dict[str, int]) -> None:
    """Rewrite each ``<name>_rows`` component of a checkpoint as what checkpoints held before
    them: TorchRL's whole-buffer dump (its ``dump`` / ``load`` adapter) under the bare name."""
    manifest_file = path / "manifest.json"
    manifest = json.loads(manifest_file.read_text())
    for name in [n for n in manifest["components"] if n.endswith("_rows")]:
        bare = name.removesuffix("_rows")
        buffer = make_replay_buffer(capacities[bare])
        Checkpoint(**{name: ReplayBufferRows(buffer)}).load(path, components={name})
        shutil.rmtree(path / manifest["components"].pop(name)["path"])
        dump = path.parent / f"dump-{bare}"
        Checkpoint(**{bare: buffer}).save(dump)
        record = Checkpoint.manifest(dump)["components"][bare]
        assert record["adapter"] == "torchrl.dump_load"
        shutil.move(dump / record["path"], path / "components" / f"old-{bare}")
        manifest["components"][bare] = {**record, "path": f"components/old-{bare}"}
    manifest.pop("integrity", None)  # nor had they sizes and checksums of their files
    manifest_file.write_text(json.dumps(manifest))


@pytest.mark.parametrize("algo", ["oscar", "sindy_sac"])
def test_a_checkpoint_from_before_buffer_rows_resumes_exactly(algo, tmp_path) -> None:
    small = "algo.real_buffer_size=2000"  # a whole dump of 10^6 rows would be 35 MB
    extra = [small, "algo.imagined_buffer_size=3000"] if algo == "sindy_sac" else [small]
    straight = run(compose(tiny(algo, "mountaincar", tmp_path / "straight", "episodes=3", *extra)))
    split = tmp_path / "split"
    run(compose(tiny(algo, "mountaincar", split, "episodes=2", *extra)))
    capacities = {"real_buffer": 2000, "imagined_buffer": 3000}
    _as_checkpoint_before_buffer_rows(latest_checkpoint(split), capacities)
    components = Checkpoint.manifest(latest_checkpoint(split))["components"]
    assert "real_buffer" in components and "real_buffer_rows" not in components
    resumed = run(compose(tiny(algo, "mountaincar", split, "episodes=3", "resume=auto", *extra)))
    assert resumed.returns == straight.returns[2:]
    assert resumed.last_metrics["loss/qvalue"] == straight.last_metrics["loss/qvalue"]
    # and it saved the new way
    components = Checkpoint.manifest(latest_checkpoint(split))["components"]
    assert "real_buffer_rows" in components and "real_buffer" not in components


class _Saved:
    """A state as a checkpoint component (what an old checkpoint's part saved)."""

    def __init__(self, state) -> None:
        self.state = state

    def state_dict(self):
        return self.state

    def load_state_dict(self, state) -> None:
        self.state = state


def _as_checkpoint_before_model_state(path: Path) -> None:
    """Rewrite a checkpoint as checkpoints were before the model learner saved itself: its
    SINDy model and ball as components ``sindy`` and ``ball``, SINDy's input names in the run
    state, the sampler's generator state as a tensor, no integrity record."""
    manifest_file = path / "manifest.json"
    manifest = json.loads(manifest_file.read_text())
    model = Checkpoint.read_component(path, "model")
    sampler = Checkpoint.read_component(path, "sampler")
    run_state = Checkpoint.read_component(path, "run_state")
    old = {
        "sindy": _Saved(model["sindy"]),
        "ball": _Saved(model["ball"]),
        "sampler": _Saved({"state": torch.from_numpy(sampler["state"])}),
        "run_state": {**run_state, "sindy_input_names": model["input_names"]},
    }
    staged = Checkpoint(**old).save(path.parent / "staged-old-parts")
    for name in ("model", "sampler", "run_state"):
        shutil.rmtree(path / manifest["components"].pop(name)["path"])
    for name, record in Checkpoint.manifest(staged)["components"].items():
        shutil.move(staged / record["path"], path / "components" / f"old-{name}")
        manifest["components"][name] = {**record, "path": f"components/old-{name}"}
    shutil.rmtree(staged)
    manifest.pop("integrity", None)
    manifest_file.write_text(json.dumps(manifest))


def test_a_checkpoint_from_before_the_model_learner_saved_itself_resumes_exactly(
    tmp_path,
) -> None:
    straight = run(compose(tiny("oscar", "mountaincar", tmp_path / "straight", "episodes=3")))
    split = tmp_path / "split"
    run(compose(tiny("oscar", "mountaincar", split, "episodes=2")))
    _as_checkpoint_before_model_state(latest_checkpoint(split))
    components = Checkpoint.manifest(latest_checkpoint(split))["components"]
    assert {"sindy", "ball"} <= set(components) and "model" not in components
    resumed = run(compose(tiny("oscar", "mountaincar", split, "episodes=3", "resume=auto")))
    assert resumed.returns == straight.returns[2:]
    assert resumed.last_metrics["loss/qvalue"] == straight.last_metrics["loss/qvalue"]
    assert (split / "equations.txt").read_text() == (
        tmp_path / "straight" / "equations.txt"
    ).read_text()
    components = Checkpoint.manifest(latest_checkpoint(split))["components"]
    assert "model" in components and not {"sindy", "ball"} & set(components)  # the new way
    assert "sindy_input_names" not in Checkpoint.read_component(
        latest_checkpoint(split), "run_state"
    )


def test_resume_refuses_other_settings(tmp_path) -> None:
    run(compose(tiny("oscar", "mountaincar", tmp_path)))
    changed = tiny("oscar", "mountaincar", tmp_path, "resume=auto", "episodes=3")
    with pytest.raises(ConfigError, match=r"algo.ball.scale: 0.1 -> 0.3"):
        run(compose([*changed, "algo.ball.scale=0.3"]))
    run(compose(changed))  # a longer run is a continuation
    meta, rows = read_run(tmp_path)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert meta.resumes == [{"after_episode": 2, "commit": meta.commit}]


@pytest.mark.parametrize("resume", ["auto", "by_name"])
def test_resume_recovers_from_a_save_cut_short(tmp_path, resume) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path)))
    checkpoints = tmp_path / CHECKPOINT_DIR
    # a save of episode 3 killed before its publishing rename: a hidden, half-written stage
    stage = checkpoints / ".checkpoint-000000000003.stage-0123abcd"
    shutil.copytree(latest_checkpoint(tmp_path), stage)
    (stage / "manifest.json").unlink()
    value = "auto" if resume == "auto" else str(tmp_path)
    resumed = run(compose(tiny("sac", "mountaincar", tmp_path, f"resume={value}", "episodes=3")))
    assert len(resumed.returns) == 1
    assert not stage.exists()
    assert latest_checkpoint(tmp_path).name.endswith("000003")


def test_resume_by_name_without_a_checkpoint_fails_naming_the_folder(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"resume='.*nowhere' is invalid"):
        run(compose(tiny("sac", "mountaincar", tmp_path, f"resume={tmp_path / 'nowhere'}")))


def test_resume_auto_without_a_checkpoint_warns_and_starts_afresh(tmp_path) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path)))
    shutil.rmtree(tmp_path / CHECKPOINT_DIR)
    with pytest.warns(UserWarning, match="no checkpoint; starting it afresh"):
        fresh = run(compose(tiny("sac", "mountaincar", tmp_path, "resume=auto")))
    assert len(fresh.returns) == 2


def test_sigterm_writes_a_checkpoint_and_exits_cleanly(tmp_path) -> None:
    run_dir = tmp_path / "run"
    overrides = tiny("sac", "mountaincar", run_dir, "episodes=200", "checkpoint_every=50")
    process = train_cli(*overrides, "logger=none")
    wait_for_rows(run_dir, 2, process, timeout=300)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "Traceback" not in err
    rows = read_run(run_dir)[1]
    assert 2 <= len(rows) < 200
    assert latest_checkpoint(run_dir).name.endswith(f"{len(rows):012d}")  # off-period save
    assert "stopped by SIGTERM" in err


def test_sigkill_at_random_moments_then_resume_gives_the_uninterrupted_rows(tmp_path) -> None:
    """Kill a run with SIGKILL at random moments (mid-episode, mid-checkpoint), resume it by
    name each time, and compare every row with an uninterrupted run."""
    base = ["checkpoint_every=1", "logger=none", "episodes=8"]
    straight = tmp_path / "straight"
    done = train_cli(*tiny("oscar", "mountaincar", straight, *base))
    assert done.wait(timeout=600) == 0, done.communicate()
    expected = _rows_without_wall_time(straight)
    killed = tmp_path / "killed"
    rng = random.Random(0)
    kills = 0
    for attempt in range(12):
        resume = [f"resume={killed}"] if latest_checkpoint(killed) is not None else []
        process = train_cli(*tiny("oscar", "mountaincar", killed, *base), *resume)
        if kills < 3 and attempt < 10:
            start = time.monotonic()
            rows_before = len(read_run(killed)[1]) if (killed / "run.json").exists() else 0
            wait_for_rows(killed, rows_before + 1, process, timeout=300)  # in the loop
            time.sleep(rng.uniform(0.0, 0.5))  # then mid-episode, mid-checkpoint, ...
            if process.poll() is None:
                os.kill(process.pid, signal.SIGKILL)
                process.wait(timeout=60)
                kills += 1
                continue
            assert time.monotonic() - start < 600
        assert process.wait(timeout=600) == 0, process.communicate()
        if len(read_run(killed)[1]) == 8:
            break
    assert kills >= 2
    assert _rows_without_wall_time(killed) == expected


def test_imagined_step_means_count_goals_limit_exits_and_progress_per_seed() -> None:
    task = get_task("acrobot")
    hanging = [1.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # height -2, progress 0
    upright = [-1.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # height 2: goal
    flat = [0.0, 1.0, 1.0, 0.0, 0.0, 0.0]  # both links horizontal: height 0, progress 2/3
    too_fast = [1.0, 0.0, 1.0, 0.0, 13.0, 0.0]  # |θ̇1| > 4π
    nxt = torch.tensor([[hanging, upright], [flat, too_fast]])  # [K=2, b=2, 6]
    reward = task.reward(nxt, torch.zeros(2, 2, 1), nxt)
    done = task.terminated(nxt) | task.out_of_limits(nxt)
    transition = TensorDict(
        {"next": {"observation": nxt, "reward": reward, "done": done}}, batch_size=[2, 2]
    )
    means = imagined_step_means(task, transition, with_progress=True)
    reward, done, goal, limits, progress, near = means.tolist()
    assert reward == [-0.5, -1.0] and done == [0.5, 0.5]
    assert goal == [0.5, 0.0] and limits == [0.0, 0.5]
    assert progress == pytest.approx([(0 + 4 / 3) / 2, (2 / 3 + 0) / 2])
    assert near == [0.5, 0.0] and NEAR_GOAL > 2 / 3


def test_a_frozen_model_stops_refitting_and_feeding_the_ball(tmp_path) -> None:
    learning = run(compose(tiny("oscar", "acrobot", tmp_path / "a", "episodes=3")))
    frozen = run(
        compose(tiny("oscar", "acrobot", tmp_path / "b", "episodes=3", "algo.freeze_model_after=1"))
    )
    first_fit_count = read_run(tmp_path / "b")[1][0]["length"]  # the warm-up episode fed it
    assert frozen.last_metrics["ball/count"] == first_fit_count
    assert learning.last_metrics["ball/count"] > first_fit_count
    assert "# episode 2" not in (tmp_path / "b" / "equations.txt").read_text()
    assert "# episode 2" in (tmp_path / "a" / "equations.txt").read_text()
    # the model is still measured on each new episode
    assert "model/one_step_error_ratio" in frozen.last_metrics
    with pytest.raises(ConfigError, match="freeze_model_after"):
        validate(compose(tiny("oscar", "acrobot", tmp_path / "c", "algo.freeze_model_after=0")))


def test_real_fraction_adds_real_rows_that_carry_the_ball_centre(tmp_path) -> None:
    cfg = compose(tiny("oscar", "acrobot", tmp_path, "algo.real_fraction=0.25"))
    validate(cfg)
    group = make_seed_group([cfg], get_task("acrobot"))
    c = group.seeds[0]
    episode = fit_ball_on_a_rollout(c)
    real = RealRows([c.real_buffer], c.ball.center.float().unsqueeze(0), n=2)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        td = group.imagine_policy(group.model_env.reset())
        transition, _ = group.model_env.step_and_maybe_reset(td)
    batch = real.mixed_into(transition, (True,))
    assert batch.batch_size == (1, 8 + 2)
    rows = batch[0, 8:]
    center = c.ball.center.float()
    assert torch.equal(rows["W"], center.expand(2, *center.shape))
    assert torch.equal(rows["next", "W"], rows["W"])
    seen = {tuple(o.tolist()) for o in episode["observation"]}
    assert all(tuple(o.tolist()) in seen for o in rows["observation"])  # real states
    assert torch.equal(batch[0, :8]["observation"], transition[0]["observation"])
    group.learner.update(batch)
    assert all(math.isfinite(v) for v in group.learner.pop_metrics()[0].values())
    with pytest.raises(ConfigError, match="algo.real_fraction=-0.1 is invalid"):
        validate(compose(tiny("oscar", "acrobot", tmp_path, "algo.real_fraction=-0.1")))


def test_oscar_can_replay_imagined_transitions_with_their_models(tmp_path) -> None:
    overrides = tiny("oscar", "acrobot", tmp_path, "algo.imagined_buffer_size=500")
    summary = run(compose(overrides))
    assert math.isfinite(summary.last_metrics["loss/qvalue"])
    manifest = json.loads((latest_checkpoint(tmp_path) / "manifest.json").read_text())
    assert "imagined_buffer_rows" in manifest["components"]  # it is checkpointed, so resumable
    group = make_seed_group([compose(overrides)], get_task("acrobot"))
    c = group.seeds[0]
    assert c.imagined_buffer is not None
    fit_ball_on_a_rollout(c)
    imagination = Imagination(
        group.model_env, group.imagine_policy, buffers=[c.imagined_buffer], batch_size=8
    )
    for batch, active in imagination.batches([6]):
        group.learner.update(batch, active=active)
    stored = c.imagined_buffer[:]
    assert len(c.imagined_buffer) == 6 * 8  # every imagined step of the b = 8 rows
    assert stored["W"].shape == (48, *c.ball.center.shape)
    assert not torch.equal(stored["W"][0], stored["W"][1])  # each row's own sampled model
    assert torch.equal(stored["next", "W"], stored["W"])
