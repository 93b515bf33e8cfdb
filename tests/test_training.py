"""The Dyna loop end to end with real components and tiny budgets."""

from __future__ import annotations

import csv
import itertools
import shutil

import pytest
from training_utils import tiny

from torchrl_oscar.training import ConfigError, compose, run
from torchrl_oscar.training.records import RESULT_COLUMNS, read_results


@pytest.mark.parametrize(
    ("algo", "env"),
    list(itertools.product(["oscar", "sindy_sac", "sac"], ["mountaincar", "acrobot", "swingup"])),
)
def test_smoke_run_of_every_algorithm_on_every_env(algo, env, tmp_path) -> None:
    summary = run(compose(tiny(algo, env, tmp_path)))
    assert len(summary.returns) == 2
    meta, rows = read_results(tmp_path / "results.csv")
    assert [int(r["episode"]) for r in rows] == [1, 2]
    assert meta["env"] == env and meta["algo"] == algo and meta["seed"] == "0"
    assert all(r["length"] <= 60 for r in rows)
    assert rows[-1]["env_steps"] == sum(r["length"] for r in rows)
    assert (tmp_path / "returns.png").stat().st_size > 5_000
    assert (tmp_path / "checkpoint" / "state.pt").exists()
    assert (tmp_path / "config.yaml").exists()
    losses = {k for k in summary.last_metrics if k.startswith("loss/")}
    assert {"loss/actor", "loss/qvalue"} <= losses  # SAC really trained
    if algo != "sac":
        text = (tmp_path / "equations.txt").read_text()
        assert "# episode 1" in text and "# episode 2" in text
        assert "model/one_step_error_ratio" in summary.last_metrics
        assert "imagined/done_fraction" in summary.last_metrics
        assert "ball/logdet_shape" in summary.last_metrics
    scalars = tmp_path / f"{env}_{algo}_seed0" / "scalars"
    for namespace in ("train", "eval", "loss", "time"):
        assert (scalars / namespace).is_dir(), namespace


def test_results_file_has_the_documented_columns(tmp_path) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path)))
    lines = [line for line in (tmp_path / "results.csv").read_text().splitlines() if line[0] != "#"]
    header = next(csv.reader(lines))
    assert tuple(header) == RESULT_COLUMNS


def test_same_seed_gives_identical_first_losses(tmp_path) -> None:
    a = run(compose(tiny("oscar", "mountaincar", tmp_path / "a", "episodes=1")))
    b = run(compose(tiny("oscar", "mountaincar", tmp_path / "b", "episodes=1")))
    c = run(compose(tiny("oscar", "mountaincar", tmp_path / "c", "episodes=1", "seed=1")))
    assert a.first_losses and a.first_losses == b.first_losses
    assert a.returns == b.returns
    assert a.first_losses != c.first_losses


@pytest.mark.parametrize("algo", ["oscar", "sindy_sac", "sac"])
def test_resume_continues_exactly_like_an_uninterrupted_run(algo, tmp_path) -> None:
    straight = run(compose(tiny(algo, "mountaincar", tmp_path / "straight", "episodes=4")))
    first = tiny(algo, "mountaincar", tmp_path / "split", "episodes=2")
    run(compose(first))
    resumed = run(
        compose(
            tiny(
                algo,
                "mountaincar",
                tmp_path / "split",
                "episodes=4",
                f"resume={tmp_path / 'split'}",
            )
        )
    )
    assert resumed.returns == straight.returns[2:]
    assert resumed.last_metrics["loss/qvalue"] == straight.last_metrics["loss/qvalue"]
    assert resumed.last_metrics["loss/actor"] == straight.last_metrics["loss/actor"]
    _, rows = read_results(tmp_path / "split" / "results.csv")
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4]
    assert (tmp_path / "split" / "config_resumed.yaml").exists()


def test_a_crash_keeps_every_finished_episode(tmp_path, monkeypatch) -> None:
    import torchrl_oscar.training.dyna as dyna

    calls = {"n": 0}
    original = dyna._imagine

    def crash_in_second_dyna_phase(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("simulated crash")
        return original(*args, **kwargs)

    monkeypatch.setattr(dyna, "_imagine", crash_in_second_dyna_phase)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run(compose(tiny("oscar", "mountaincar", tmp_path, "episodes=3", "checkpoint_every=1")))
    _, rows = read_results(tmp_path / "results.csv")
    assert [int(r["episode"]) for r in rows] == [1]
    assert (tmp_path / "checkpoint" / "state.pt").exists()


def test_wandb_offline_run_holds_our_metrics(tmp_path) -> None:
    run(compose(tiny("oscar", "mountaincar", tmp_path, "logger=wandb")))
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    blobs = b"".join(p.read_bytes() for p in runs[0].rglob("*.wandb"))
    for key in (
        b"train/return",
        b"loss/qvalue",
        b"model/one_step_error_ratio",
        b"ball/logdet_shape",
    ):
        assert key in blobs, key


def test_bad_config_fails_before_any_training(tmp_path) -> None:
    with pytest.raises(ConfigError, match="algo.ball.scale"):
        run(compose(tiny("oscar", "mountaincar", tmp_path, "algo.ball.scale=-1")))
    assert not (tmp_path / "results.csv").exists()


def test_plot_runs_draws_real_results(tmp_path) -> None:
    from torchrl_oscar.plotting import plot_runs

    run(compose(tiny("sac", "mountaincar", tmp_path / "a")))
    run(compose(tiny("sac", "mountaincar", tmp_path / "b", "seed=1")))
    runs = {"seed 0": tmp_path / "a" / "results.csv", "seed 1": tmp_path / "b" / "results.csv"}
    for evaluation in (False, True):
        png = plot_runs(
            runs, tmp_path / f"curves_{evaluation}.png", title="t", evaluation=evaluation
        )
        assert png.stat().st_size > 10_000


def test_rerunning_a_finished_run_changes_nothing(tmp_path, capsys) -> None:
    overrides = tiny("sac", "mountaincar", tmp_path, "resume=auto")
    run(compose(overrides))
    results = (tmp_path / "results.csv").read_text()
    again = run(compose(overrides))
    assert again.returns == []
    assert "all 2 episodes done (episodes=2)" in capsys.readouterr().out
    assert (tmp_path / "results.csv").read_text() == results
    assert not (tmp_path / "config_resumed.yaml").exists()


def test_resume_refuses_other_settings(tmp_path) -> None:
    run(compose(tiny("oscar", "mountaincar", tmp_path)))
    changed = tiny("oscar", "mountaincar", tmp_path, "resume=auto", "episodes=3")
    with pytest.raises(ConfigError, match=r"algo.ball.scale: 0.1 -> 0.3"):
        run(compose([*changed, "algo.ball.scale=0.3"]))
    run(compose(changed))  # a longer run is a continuation
    meta, rows = read_results(tmp_path / "results.csv")
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert any(key.startswith("resumed after episode 2") for key in meta)


def test_resume_auto_recovers_a_checkpoint_cut_between_its_renames(tmp_path) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path)))
    (tmp_path / "checkpoint").rename(tmp_path / "checkpoint.old")  # crash after the 1st rename
    (tmp_path / "checkpoint").mkdir()  # and a half-written new one
    resumed = run(compose(tiny("sac", "mountaincar", tmp_path, "resume=auto", "episodes=3")))
    assert len(resumed.returns) == 1
    assert not (tmp_path / "checkpoint.old").exists()


def test_resume_auto_without_a_checkpoint_warns_and_starts_afresh(tmp_path) -> None:
    run(compose(tiny("sac", "mountaincar", tmp_path)))
    shutil.rmtree(tmp_path / "checkpoint")
    with pytest.warns(UserWarning, match="no checkpoint; starting it afresh"):
        fresh = run(compose(tiny("sac", "mountaincar", tmp_path, "resume=auto")))
    assert len(fresh.returns) == 2
