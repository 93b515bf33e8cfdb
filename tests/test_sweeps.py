"""Experiment sweeps end to end: the per-figure configs, real tiny multiruns with the joblib
launcher (then resumed), and ``oscar-plot`` on their results. The Ray and Slurm launchers are
in ``tests/test_cluster.py``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from training_utils import TINY, TINY_MODEL

from torchrl_oscar.analysis import GroupKey, group_runs, learning_curve, load_runs, summarize
from torchrl_oscar.plot import main as plot_main
from torchrl_oscar.results import read_run
from torchrl_oscar.training import CONF_DIR, compose, validate
from torchrl_oscar.training.checkpointing import latest_checkpoint

EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
PAPER_FIGURES = [e for e in EXPERIMENTS if e.startswith("fig")]
NOISE_EXPERIMENTS = {  # experiment: (algorithms, noise scale)
    "noise_acrobot": ("oscar,sac", 0.1),
    "noise_mountaincar": ("oscar,sindy_sac", 0.5),
}
SWEEP_TINY = [*TINY, "logger=none"]  # seconds-long jobs; the sweep sets each job's run_dir


def _sweep(experiment: str, sweep_dir: Path, *overrides: str) -> subprocess.CompletedProcess:
    """``oscar-train +experiment=...`` as a user runs it, with tiny budgets, into ``sweep_dir``."""
    command = [
        sys.executable,
        "-m",
        "torchrl_oscar.train",
        f"+experiment={experiment}",
        f"hydra.sweep.dir={sweep_dir}",
        *SWEEP_TINY,
        *overrides,
    ]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # no outside cluster
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=600, check=False, env=env
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


def test_every_paper_figure_has_an_experiment() -> None:
    assert sorted(set(EXPERIMENTS) - set(PAPER_FIGURES)) == sorted(NOISE_EXPERIMENTS)
    assert PAPER_FIGURES == [
        "fig1a_swingup_curves",
        "fig1b_acrobot_curves",
        "fig2a_mountaincar_curves",
        "fig2b_mountaincar_lambda",
        "fig3a_swingup_lambda",
        "fig3b_acrobot_lambda",
    ]


@pytest.mark.parametrize("experiment", PAPER_FIGURES)
def test_experiment_sweeps_the_papers_grid_with_resumable_job_folders(experiment) -> None:
    cfg = compose([f"+experiment={experiment}"])
    env = experiment.split("_")[1]
    assert cfg.env.name == env
    assert cfg.hydra.mode.name == "MULTIRUN"
    assert cfg.hydra.launcher._target_.endswith("JoblibLauncher")
    assert cfg.hydra.launcher.n_jobs == -1  # one job per core
    assert cfg.hydra.sweep.dir == f"multirun/{experiment}"
    assert cfg.resume == "auto" and cfg.checkpoint_every == 1
    params = dict(cfg.hydra.sweeper.params)
    assert params["seed"] == "range(10)"  # the paper's 10 seeds
    if experiment.endswith("_curves"):
        assert params["algo"] == "oscar,sindy_sac,sac,dreamerv3"  # the paper's four
        algos = ("oscar", "sindy_sac", "sac", "dreamerv3")
        jobs = [[f"algo={a}", f"seed={s}"] for a in algos for s in (0, 9)]
    else:
        assert cfg.algo.name == "oscar"
        assert params["algo.ball.scale"] == "0.01,0.1,1.0"
        jobs = [[f"algo.ball.scale={s}", "seed=0"] for s in (0.01, 0.1, 1.0)]
    for job in jobs:  # each job of the grid is a valid run with the paper's settings
        job_cfg = compose([f"+experiment={experiment}", *job])
        validate(job_cfg)
        paper = compose([f"env={env}", *job])
        assert job_cfg.algo == paper.algo and job_cfg.episodes == paper.episodes


@pytest.mark.parametrize("experiment", sorted(NOISE_EXPERIMENTS))
def test_noise_experiment_sweeps_families_and_algorithms_with_three_seeds_per_job(experiment):
    cfg = compose([f"+experiment={experiment}"])
    env = experiment.removeprefix("noise_")
    assert cfg.env.name == env and cfg.hydra.mode.name == "MULTIRUN"
    assert cfg.hydra.sweep.dir == f"multirun/{experiment}"
    assert cfg.resume == "auto" and cfg.checkpoint_every == 1
    assert cfg.episodes == {"acrobot": 40, "mountaincar": 10}[env]  # the budgets
    params = dict(cfg.hydra.sweeper.params)
    assert params["env.noise.family"] == "gaussian,student_t,mixture"
    algos, scale = NOISE_EXPERIMENTS[experiment]
    assert float(params["env.noise.scale"]) == scale
    assert params["algo"] == algos
    assert params["seed"] == "[0,1,2]"  # one value: K = 3 seeds in one process
    for family in ("gaussian", "student_t", "mixture"):
        for algo in params["algo"].split(","):
            job = [f"env.noise.family={family}", f"env.noise.scale={scale}", f"algo={algo}"]
            job_cfg = compose([f"+experiment={experiment}", *job, "seed=[0,1,2]"])
            paper = compose([f"env={env}", *job])
            assert job_cfg.algo == paper.algo  # the paper's settings otherwise
            assert job_cfg.env.noise.family == family and job_cfg.env.noise.scale == scale


@pytest.mark.integration
def test_a_noise_sweep_writes_a_folder_per_family_and_plots_one_figure_per_noise(tmp_path):
    sweep = tmp_path / "noise"
    common = ["algo=sac", "seed=[0,1]", "hydra.launcher.n_jobs=2", "env.max_steps=30"]
    _sweep("noise_acrobot", sweep, "env.noise.family=laplace,uniform", *common)
    # the command-line override of one family replaces the sweep's three
    _sweep("noise_acrobot", sweep, "env.noise.family=none", "env.noise.scale=0", *common)
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert jobs == ["laplace0.1_sac_seeds0-1", "none0_sac_seeds0-1", "uniform0.1_sac_seeds0-1"]
    for job, family, scale in zip(
        jobs, ("laplace", "none", "uniform"), (0.1, 0.0, 0.1), strict=True
    ):
        for seed in (0, 1):
            meta, rows = read_run(sweep / job / f"seed{seed}")
            assert (meta.env, meta.algo, meta.seed) == ("acrobot", "sac", seed)
            assert (meta.noise_family, meta.noise_scale) == (family, scale)
            assert len(rows) == 2
    groups = group_runs(load_runs([sweep]))
    assert [k.label for k in groups] == ["SAC", "SAC, laplace noise 0.1", "SAC, uniform noise 0.1"]
    plot_main([str(sweep), "--reps", "100"])
    for figure in ("acrobot", "acrobot_laplace0.1", "acrobot_uniform0.1"):
        assert _png_size(sweep / f"{figure}.png")[0] > 1000


#: the tests of one ``curves_sweep``: one xdist worker, so the sweep runs once (``make test``)
ONE_SWEEP = pytest.mark.xdist_group("curves_sweep")


@pytest.fixture(scope="module")
def curves_sweep(tmp_path_factory) -> Path:
    """A real MountainCar sweep on the joblib launcher: OSCAR and SAC, two seeds each (two
    two-job sweeps into one folder: OSCAR's tiny model budget has no meaning for SAC)."""
    sweep = tmp_path_factory.mktemp("sweep") / "fig2a"
    common = ["seed=0,1", "hydra.launcher.n_jobs=2"]
    _sweep("fig2a_mountaincar_curves", sweep, "algo=oscar", *common, *TINY_MODEL)
    _sweep("fig2a_mountaincar_curves", sweep, "algo=sac", *common)
    return sweep


@pytest.mark.integration
@ONE_SWEEP
def test_joblib_sweep_writes_one_run_per_job_with_its_metadata(curves_sweep) -> None:
    jobs = sorted(p.name for p in curves_sweep.iterdir() if p.is_dir())
    assert jobs == ["oscar_seed0", "oscar_seed1", "sac_seed0", "sac_seed1"]
    for job in jobs:
        meta, rows = read_run(curves_sweep / job)
        algo, seed = job.split("_seed")
        assert (meta.env, meta.algo, meta.seed) == ("mountaincar", algo, int(seed))
        assert meta.commit and meta.commit != "unknown"
        assert [int(r["episode"]) for r in rows] == [1, 2]
        assert latest_checkpoint(curves_sweep / job) is not None
    # different seeds are different runs
    _, rows0 = read_run(curves_sweep / "sac_seed0")
    _, rows1 = read_run(curves_sweep / "sac_seed1")
    assert rows0[0]["return"] != rows1[0]["return"]


@pytest.mark.integration
@ONE_SWEEP
def test_rerunning_a_sweep_with_more_episodes_continues_every_job(curves_sweep, tmp_path) -> None:
    sweep = tmp_path / "fig2a"
    shutil.copytree(curves_sweep, sweep)
    _, before = read_run(sweep / "sac_seed1")
    _sweep("fig2a_mountaincar_curves", sweep, "algo=sac", "seed=0,1", "episodes=3")
    for seed in (0, 1):
        job = sweep / f"sac_seed{seed}"
        _, rows = read_run(job)
        assert [int(r["episode"]) for r in rows] == [1, 2, 3]
        assert (job / "config_resumed.yaml").exists()
    _, after = read_run(sweep / "sac_seed1")
    assert after[:2] == before  # the finished episodes are kept, not rerun


@pytest.mark.integration
@ONE_SWEEP
def test_learning_curve_is_the_across_seed_mean_and_std(curves_sweep) -> None:
    groups = group_runs(load_runs([curves_sweep]))
    assert list(groups) == [GroupKey("mountaincar", "oscar", 0.1), GroupKey("mountaincar", "sac")]
    for runs in groups.values():
        returns = np.array([[row["return"] for row in run.rows] for run in runs])
        curve = learning_curve(runs)
        np.testing.assert_array_equal(curve.episodes, [1, 2])
        np.testing.assert_allclose(curve.mean, returns.mean(axis=0))
        np.testing.assert_allclose(curve.std, returns.std(axis=0, ddof=1))
        np.testing.assert_array_equal(curve.count, [2, 2])
        evaluation = learning_curve(runs, "eval_return")
        assert evaluation.episodes.size == 2  # eval_every=1 in the tiny budget


@pytest.mark.integration
@ONE_SWEEP
def test_summary_finds_the_first_episode_that_reaches_the_bar(curves_sweep) -> None:
    runs = group_runs(load_runs([curves_sweep]))[GroupKey("mountaincar", "sac")]
    best = [max(max(r["return"], r["eval_return"]) for r in run.rows) for run in runs]
    summary = summarize(runs[0].key, runs, solved_return=min(best))
    expected = [
        next(int(r["episode"]) for r in run.rows if max(r["return"], r["eval_return"]) >= min(best))
        for run in runs
    ]
    assert list(summary.solved_at) == expected
    assert summarize(runs[0].key, runs, solved_return=max(best) + 1).solved_at == (None, None)
    assert summary.final_return == tuple(run.rows[-1]["return"] for run in runs)
    walls = [(run.rows[-1]["wall_s"] - run.rows[0]["wall_s"]) / (len(run.rows) - 1) for run in runs]
    assert summary.seconds_per_episode == pytest.approx(np.mean(walls))


def _png_size(path: Path) -> tuple[int, int]:
    with Image.open(path) as image:
        return image.size


@pytest.mark.integration
@ONE_SWEEP
def test_oscar_plot_writes_learning_curves_and_a_table(curves_sweep, tmp_path, capsys) -> None:
    out, table_md = tmp_path / "img", tmp_path / "t.md"
    plot_main([str(curves_sweep), "--out", str(out), "--table", str(table_md), "--reps", "200"])
    for name in ("mountaincar.png", "mountaincar_iqm.png"):  # mean ± std, and IQM with CIs
        width, height = _png_size(out / name)
        assert width > 1000 and height > 400  # two panels: training and evaluation
    table = table_md.read_text()
    assert "| MountainCar | OSCAR (λ = 0.1) | 2 | 2 |" in table
    assert "| MountainCar | SAC | 2 | 2 |" in table
    assert "| MountainCar | OSCAR (λ = 0.1) > SAC | 2 vs 2 |" in table
    for algo, label in (("oscar", "OSCAR (λ = 0.1)"), ("sac", "SAC")):
        solved = 0
        for seed in (0, 1):
            _, rows = read_run(curves_sweep / f"{algo}_seed{seed}")
            solved += any(max(r["return"], r["eval_return"]) >= 90 for r in rows)
        line = next(line for line in table.splitlines() if f"| {label} |" in line)
        assert f"{solved}/2 seeds ≥ 90" in line  # the bar from the runs' run.json
    printed = capsys.readouterr().out
    commit = read_run(curves_sweep / "sac_seed0")[0].commit
    assert f"4 runs; commits (run.json, resumes included): {commit} (4 runs)" in printed
    assert f"wrote {out / 'mountaincar_iqm.png'}" in printed


@pytest.mark.integration
def test_oscar_plot_draws_a_lambda_ablation_from_a_real_sweep(tmp_path, capsys) -> None:
    sweep = tmp_path / "fig2b"
    _sweep(
        "fig2b_mountaincar_lambda",
        sweep,
        "algo.ball.scale=0.01,1.0",
        "seed=0",
        "hydra.launcher.n_jobs=2",
        *TINY_MODEL,
    )
    assert sorted(p.name for p in sweep.iterdir() if p.is_dir()) == [
        "lambda0.01_seed0",
        "lambda1.0_seed0",
    ]
    groups = group_runs(load_runs([sweep]))
    assert [k.label for k in groups] == ["OSCAR (λ = 0.01)", "OSCAR (λ = 1)"]
    plot_main([str(sweep), "--reps", "200"])
    for name in ("mountaincar.png", "mountaincar_iqm.png"):
        assert _png_size(sweep / name)[0] > 1000
    assert "Probability of improvement" not in capsys.readouterr().out  # no baseline to beat
