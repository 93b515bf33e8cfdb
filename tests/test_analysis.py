"""The statistics, figures and ``oscar-plot`` on run folders written with ``ResultsWriter``
(hand-chosen returns, so every expected number is computed here independently)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml
from matplotlib.collections import LineCollection
from PIL import Image
from rliable import metrics
from training_utils import load_script

from torchrl_oscar.analysis import (
    ALGO_LABELS,
    ENV_LABELS,
    GroupKey,
    Interval,
    carry_forward_held,
    commit_counts,
    final_scores,
    group_runs,
    improvement_table,
    improvements,
    iqm,
    iqm_curve,
    iqm_interval,
    learning_curve,
    load_runs,
    probability_of_improvement,
    retention,
    solved_returns,
    summarize,
    summary_table,
)
from torchrl_oscar.config_files import CONF_DIR
from torchrl_oscar.figures import (
    draw_iqm_curves,
    draw_learning_curves,
    draw_run,
    draw_runs,
    plot_iqm_curves,
    plot_learning_curves,
    plot_run,
)
from torchrl_oscar.plot import main as plot_main
from torchrl_oscar.results import (
    ResultsWriter,
    RunMetadata,
    read_metadata,
    upgrade_legacy_results,
)

REPS = 500  # bootstrap resamples in these tests (the CLI default is 10 000)


def write_run(
    folder: Path,
    returns: list[float],
    evals: dict[int, float] | None = None,
    *,
    env: str = "mountaincar",
    algo: str = "sac",
    seed: int = 0,
    ball_scale: float | None = None,
    solved_return: float | None = 90.0,
    commit: str = "abc1234",
    noise: tuple[str, float] = ("none", 0.0),
    train_ratio: float | None = None,
    precision: str = "fp32",
    held_goal: dict | None = None,
    lengths: list[int] | None = None,
) -> Path:
    """A run folder as training writes it: one row per episode (100 steps unless ``lengths``
    says otherwise), 10 s per episode."""
    metadata = RunMetadata(
        env=env,
        algo=algo,
        seed=seed,
        ball_scale=ball_scale,
        commit=commit,
        solved_return=solved_return,
        noise_family=noise[0],
        noise_scale=noise[1],
        train_ratio=train_ratio,
        precision=precision,
        held_goal=held_goal,
    )
    writer = ResultsWriter(folder, metadata)
    lengths = lengths or [100] * len(returns)
    for episode, (value, length) in enumerate(zip(returns, lengths, strict=True), start=1):
        writer.write(
            {
                "episode": episode,
                "env_steps": sum(lengths[:episode]),
                "return": value,
                "length": length,
                "wall_s": 10.0 * episode,
                "eval_return": (evals or {}).get(episode, ""),
            }
        )
    writer.close()
    return folder


def write_group(root: Path, finals: list[float], *, algo: str = "sac", **kwargs) -> list[Path]:
    """One run per final score (seeds 0, 1, ...): returns ``[0, final]``, evaluated at
    episode 2 with ``final + 1``."""
    scale = kwargs.pop("ball_scale", 0.1 if algo == "oscar" else None)
    noise = kwargs.get("noise", ("none", 0.0))
    return [
        write_run(
            root / f"{noise[0]}{noise[1]}_{algo}_{scale}_seed{seed}",
            [0.0, final],
            {2: final + 1},
            algo=algo,
            seed=seed,
            ball_scale=scale,
            **kwargs,
        )
        for seed, final in enumerate(finals)
    ]


def _hand_iqm(values: list[float]) -> float:
    """Drop a quarter of the seeds (rounded down) at each end, average the rest."""
    values = sorted(values)
    cut = len(values) // 4
    return float(np.mean(values[cut : len(values) - cut]))


def _by_gid(ax, gid: str):
    [line] = [line for line in ax.lines if line.get_gid() == gid]
    return line


def _collection(ax, gid: str):
    [collection] = [c for c in ax.collections if c.get_gid() == gid]
    return collection


# --------------------------------------------------------------------------- reading runs


def test_runs_are_grouped_by_run_json_not_by_folder_names(tmp_path) -> None:
    write_run(tmp_path / "a", [1.0, 2.0], algo="oscar", seed=1, ball_scale=1.0)
    write_run(tmp_path / "b", [1.0, 2.0], algo="oscar", seed=0, ball_scale=0.1)
    write_run(tmp_path / "c" / "deep", [1.0], algo="sac", seed=3, commit="def5678")
    write_run(tmp_path / "d", [1.0], algo="sindy_sac", seed=0)
    write_run(tmp_path / "e", [-500.0], env="acrobot", seed=0, solved_return=-100.0)
    groups = group_runs(load_runs([tmp_path]))
    assert list(groups) == [
        GroupKey("acrobot", "sac"),
        GroupKey("mountaincar", "oscar", 0.1),
        GroupKey("mountaincar", "oscar", 1.0),
        GroupKey("mountaincar", "sindy_sac"),
        GroupKey("mountaincar", "sac"),
    ]
    [sac] = groups[GroupKey("mountaincar", "sac")]
    assert sac.path == (tmp_path / "c" / "deep").resolve()
    assert (sac.seed, sac.commit, sac.commits, sac.solved_return) == (3, "def5678", ["def5678"], 90)
    assert [row["return"] for row in sac.rows] == [1.0]
    assert solved_returns(load_runs([tmp_path])) == {"acrobot": -100.0, "mountaincar": 90.0}
    assert [k.label for k in groups][1:3] == ["OSCAR (λ = 0.1)", "OSCAR (λ = 1)"]


def test_overlapping_roots_read_each_run_once(tmp_path) -> None:
    for seed in (0, 1):
        write_run(tmp_path / f"sac_seed{seed}", [1.0, 2.0], seed=seed)
    once = load_runs([tmp_path])
    run = tmp_path / "sac_seed0"
    twice = load_runs([tmp_path, run, run / "results.csv", run / "run.json"])
    assert [r.path for r in twice] == [r.path for r in once]
    assert len(once) == 2


def test_commits_count_every_run_a_commit_wrote_part_of(tmp_path) -> None:
    write_run(tmp_path / "a", [1.0, 2.0], seed=0)
    write_run(tmp_path / "b", [1.0, 2.0], seed=1)
    run_json = tmp_path / "b" / "run.json"
    data = json.loads(run_json.read_text())
    data["resumes"] = [{"after_episode": 1, "commit": "fff0000"}]
    run_json.write_text(json.dumps(data))
    assert commit_counts(load_runs([tmp_path])) == {"abc1234": 2, "fff0000": 1}


def test_oscar_plot_errors_name_the_problem(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit):
        plot_main([str(tmp_path / "missing")])
    assert "missing does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no results.csv below"):
        load_runs([tmp_path / "empty"])
    write_run(tmp_path / "twice" / "a", [1.0])
    write_run(tmp_path / "twice" / "b", [2.0])
    with pytest.raises(ValueError, match=r"seeds \[0\] twice"):
        group_runs(load_runs([tmp_path / "twice"]))
    bare = tmp_path / "bare" / "results.csv"
    bare.parent.mkdir()
    bare.write_text("episode,env_steps,return,length,wall_s,eval_return\n1,10,1.0,10,1.0,\n")
    with pytest.raises(FileNotFoundError, match="run.json does not exist"):
        load_runs([bare])
    legacy = tmp_path / "legacy" / "results.csv"
    legacy.parent.mkdir()
    legacy.write_text("# env: mountaincar\n# algo: sac\n# seed: 0\n" + bare.read_text())
    with pytest.raises(FileNotFoundError, match="upgrade_legacy_results"):
        load_runs([legacy.parent])
    stray = tmp_path / "stray.csv"
    stray.write_text("x\n")
    with pytest.raises(ValueError, match="not a results.csv or run.json"):
        load_runs([stray])


def test_runs_of_one_env_must_agree_on_the_solving_bar(tmp_path, capsys) -> None:
    write_run(tmp_path / "a", [1.0], seed=0, solved_return=90.0)
    write_run(tmp_path / "b", [1.0], seed=1, solved_return=None)
    write_run(tmp_path / "c", [1.0], seed=0, env="acrobot", solved_return=-100.0)
    with pytest.raises(ValueError, match="mountaincar runs disagree on run.json's solved_return"):
        solved_returns(load_runs([tmp_path]))
    with pytest.raises(SystemExit):
        plot_main([str(tmp_path), "--reps", "10"])
    assert "disagree" in capsys.readouterr().err
    assert solved_returns(load_runs([tmp_path / "a", tmp_path / "c"])) == {
        "mountaincar": 90.0,
        "acrobot": -100.0,
    }


# --------------------------------------------------------------------------- mean ± std


def test_learning_curve_of_unequal_runs_keeps_the_episodes_every_seed_reached(tmp_path) -> None:
    write_run(tmp_path / "s0", [1.0, 2.0, 3.0], {2: 5.0}, seed=0)
    write_run(tmp_path / "s1", [3.0, 6.0, 9.0, 12.0], {2: 7.0}, seed=1)
    [runs] = group_runs(load_runs([tmp_path])).values()
    curve = learning_curve(runs)
    np.testing.assert_array_equal(curve.episodes, [1, 2, 3])
    np.testing.assert_allclose(curve.mean, [2.0, 4.0, 6.0])
    np.testing.assert_allclose(curve.std, np.std([[1, 2, 3], [3, 6, 9]], axis=0, ddof=1))
    partial = learning_curve(runs, every_seed=False)
    np.testing.assert_array_equal(partial.episodes, [1, 2, 3, 4])
    np.testing.assert_array_equal(partial.count, [2, 2, 2, 1])
    assert math.isnan(partial.std[-1])  # one seed: no spread to show
    evaluation = learning_curve(runs, "eval_return")
    np.testing.assert_array_equal(evaluation.episodes, [2])
    np.testing.assert_allclose(evaluation.mean, [6.0])


def test_summary_row_counts_unsolved_seeds_in_the_median(tmp_path) -> None:
    write_run(tmp_path / "s0", [0.0, 95.0, 0.0], seed=0)
    write_run(tmp_path / "s1", [0.0, 0.0, 0.0], {3: 91.0}, seed=1)
    write_run(tmp_path / "s2", [0.0, 0.0, 0.0], seed=2)
    [runs] = group_runs(load_runs([tmp_path])).values()
    summary = summarize(runs[0].key, runs, solved_return=90.0)
    assert summary.solved_at == (2, 3, None)
    assert summary.seconds_per_episode == 10.0
    cells = summary.row(90.0, reps=REPS)
    assert cells[4] == "2/3 seeds ≥ 90; median episode 3, first 2"
    assert cells[5] == "0.0 ± 0.0" and cells[6] == "0.0 [0.0, 0.0]"
    assert cells[7] == "91.0" and cells[8] == "91.0 [91.0, 91.0]"  # one seed was evaluated
    assert cells[9] == "10"
    none_solved = summarize(runs[2].key, runs[2:], solved_return=90.0).row(90.0, reps=REPS)
    assert none_solved[4] == "0/1 seeds ≥ 90; not within 3 episodes"
    assert none_solved[7] == none_solved[8] == "—"  # never evaluated: no score
    assert summarize(runs[0].key, runs, solved_return=None).row(None, reps=REPS)[4] == "—"
    one_solved_of_three = summarize(runs[0].key, [runs[0], runs[2], runs[2]], 90.0)
    assert one_solved_of_three.row(90.0, reps=REPS)[4].startswith(
        "1/3 seeds ≥ 90; median episode > 3"
    )


def _held_group(root: Path) -> None:
    """Seed 0 held the goal over episodes 2–3 and stopped (budget 5); seeds 1, 2 ran 5."""
    held = {"after_episode": 3, "episodes": 2, "bar": 90.0, "budget": 5}
    write_run(root / "s0", [-30.0, 92.0, 94.0], {2: 91.0}, seed=0, held_goal=held)
    write_run(root / "s1", [-40.0, -20.0, 10.0, 50.0, 95.0], {2: 0.0, 4: 60.0}, seed=1)
    write_run(root / "s2", [-35.0, -25.0, -15.0, -5.0, 0.0], {2: 1.0, 4: 2.0}, seed=2)


def test_a_resumed_writer_remembers_the_kept_returns_and_the_best_one(tmp_path) -> None:
    write_run(tmp_path, [-30.0, 92.0, 10.0], {2: 95.0})
    meta = read_metadata(tmp_path)
    writer = ResultsWriter(tmp_path, meta, resume_after=1)  # episodes 2, 3 are to be redone
    assert writer.returns == [-30.0] and writer.best_return == -30.0
    writer.write({"episode": 2, "return": 5.0, "eval_return": 40.0})
    assert writer.returns == [-30.0, 5.0] and writer.best_return == 40.0
    writer.close()
    fresh = ResultsWriter(tmp_path / "new", meta)
    assert fresh.returns == [] and fresh.best_return == -math.inf


def test_a_seed_that_held_the_goal_is_carried_forward_at_its_held_level(tmp_path) -> None:
    _held_group(tmp_path)
    [runs] = group_runs(load_runs([tmp_path])).values()
    assert [r.stopped_holding_goal for r in runs] == [True, False, False]
    assert learning_curve(runs).episodes.tolist() == [1, 2, 3]  # uncarried: ends at the stop
    carried = carry_forward_held(runs)
    held = carried[0]
    assert held.carried_after == 3 and [r.carried_after for r in carried[1:]] == [None, None]
    assert held.column("return").tolist() == [-30.0, 92.0, 94.0, 93.0, 93.0]  # mean of 92, 94
    assert held.column("eval_return")[3:].tolist() == [91.0, 91.0]  # its last evaluation
    assert math.isnan(held.column("wall_s")[4]) and len(held.real_rows) == 3
    curve = learning_curve(carried)
    np.testing.assert_allclose(
        curve.mean,
        np.mean(
            [held.column("return"), carried[1].column("return"), carried[2].column("return")],
            axis=0,
        ),
    )
    np.testing.assert_allclose(learning_curve(carried, "eval_return").mean, [92 / 3, 51.0])
    summary = summarize(held.key, carried, solved_return=90.0)
    assert summary.final_return == (93.0, 95.0, 0.0)
    assert summary.seconds_per_episode == 10.0  # the real episodes only
    cells = summary.row(90.0, reps=REPS)
    assert cells[3] == "5 (1 held the goal, stopped at 3, carried forward)"
    assert cells[4] == "2/3 seeds ≥ 90; median episode 5, first 2"
    assert carry_forward_held(runs, 4)[0].episodes == 4  # a budget given: to that length
    assert carry_forward_held(carried) == carried  # carrying twice changes nothing


@pytest.mark.integration
def test_oscar_plot_carries_held_seeds_dashed_and_says_so_unless_cut_before_the_stop(
    tmp_path, capsys
) -> None:
    _held_group(tmp_path / "sweep")
    plot_main([str(tmp_path / "sweep"), "--out", str(tmp_path / "img"), "--reps", str(REPS)])
    assert "| MountainCar | SAC | 3 | 5 (1 held the goal, stopped at 3, carried forward) |" in (
        capsys.readouterr().out
    )
    plot_main(
        [
            str(tmp_path / "sweep"),
            "--out",
            str(tmp_path / "img"),
            "--reps",
            str(REPS),
            "--episodes",
            "2",
        ]
    )
    assert "| MountainCar | SAC | 3 | 2 | " in capsys.readouterr().out  # no stop within 2
    groups = {k.label: carry_forward_held(v) for k, v in group_runs(load_runs([tmp_path])).items()}
    train, _ = draw_learning_curves(groups, title="t", solved_return=90.0).axes
    solid, dashed = _by_gid(train, "SAC: seed 0"), _by_gid(train, "SAC: seed 0 (carried)")
    assert solid.get_linestyle() == "-" and dashed.get_linestyle() == "--"
    np.testing.assert_allclose(solid.get_ydata(), [-30.0, 92.0, 94.0])
    np.testing.assert_allclose(dashed.get_xdata(), [3, 4, 5])  # from the last real episode
    np.testing.assert_allclose(dashed.get_ydata(), [94.0, 93.0, 93.0])
    legend = [t.get_text() for t in train.get_legend().get_texts()]
    assert "SAC, 3 seeds (1 held the goal and stopped; carried forward, dashed)" in legend


# --------------------------------------------------------------------------- IQM, CIs, P(X > Y)


def test_scores_are_the_last_training_return_and_the_last_evaluation(tmp_path) -> None:
    write_run(tmp_path / "s0", [1.0, 2.0, 3.0], {1: 10.0, 2: 20.0}, seed=0)
    write_run(tmp_path / "s1", [4.0, 5.0], {}, seed=1)
    [runs] = group_runs(load_runs([tmp_path])).values()
    np.testing.assert_array_equal(final_scores(runs, "return"), [3.0, 5.0])
    np.testing.assert_array_equal(final_scores(runs, "eval_return"), [20.0, np.nan])
    summary = summarize(runs[0].key, runs, None)
    assert summary.final_return == (3.0, 5.0)
    assert summary.iqm("final_eval_return", reps=REPS) == Interval(20.0, 20.0, 20.0)


@pytest.mark.parametrize(
    "finals",
    [
        [-90.0, 3.0, 95.0, 91.0, -80.0, 7.0, 88.0, 12.0],  # 8 seeds: the middle 4
        [-90.0, 95.0, 91.0, -80.0, 7.0],  # 5 seeds: the middle 3
        [-90.0, 95.0, 7.0],  # 3 seeds: nothing trimmed, the mean
    ],
)
def test_iqm_is_the_interquartile_mean_of_the_seeds(tmp_path, finals) -> None:
    write_group(tmp_path, finals)
    [runs] = group_runs(load_runs([tmp_path])).values()
    scores = final_scores(runs)
    np.testing.assert_array_equal(scores, finals)
    expected = _hand_iqm(finals)
    if len(finals) % 4 == 0:
        assert expected == pytest.approx(scipy.stats.trim_mean(finals, 0.25))
    if len(finals) == 3:
        assert expected == pytest.approx(np.mean(finals))
    assert iqm(scores) == pytest.approx(expected)
    interval = iqm_interval(scores, reps=REPS)
    assert interval.point == pytest.approx(expected)
    assert interval.low <= interval.point <= interval.high
    assert min(finals) <= interval.low and interval.high <= max(finals)
    summary = summarize(runs[0].key, runs, 90.0)
    assert summary.iqm("final_return", reps=REPS) == interval
    assert summary.iqm("final_eval_return", reps=REPS).point == pytest.approx(expected + 1)


def test_iqm_interval_shrinks_with_more_seeds_and_is_reproducible() -> None:
    widths = []
    for n in (4, 16, 64):
        scores = np.linspace(0.0, 100.0, n)  # the same spread, more seeds
        interval = iqm_interval(scores, reps=2000)
        assert interval.point == pytest.approx(50.0)
        assert interval.low < interval.point < interval.high
        widths.append(interval.high - interval.low)
    assert widths[0] > widths[1] > widths[2]
    assert widths[0] > 2 * widths[2]
    scores = np.linspace(0.0, 100.0, 16)
    np.random.seed(123)
    expected_draw = np.random.rand()
    np.random.seed(123)
    first = iqm_interval(scores, reps=REPS, seed=7)
    assert np.random.rand() == expected_draw  # the global RNG is left as it was
    assert iqm_interval(scores, reps=REPS, seed=7) == first
    assert iqm_interval(scores, reps=REPS, seed=8) != first
    assert iqm_interval([math.nan], reps=REPS).format() == "—"


def test_probability_of_improvement_counts_the_pairs_of_seeds() -> None:
    better = probability_of_improvement([90.0, 91.0, 95.0], [-1.0, -2.0, -3.0, -0.5], reps=REPS)
    assert better == Interval(1.0, 1.0, 1.0)  # every OSCAR seed beats every baseline seed
    worse = probability_of_improvement([-1.0, -2.0], [90.0, 91.0, 95.0], reps=REPS)
    assert worse == Interval(0.0, 0.0, 0.0)
    same = [3.0, -7.0, 12.0, 5.0]
    identical = probability_of_improvement(same, same, reps=REPS)
    assert identical.point == 0.5
    assert identical.low <= 0.5 <= identical.high
    # 5 of the 8 pairs: 3 > 2, 5 > 2, 5 > 4, 7 > 2, 7 > 4
    mixed = probability_of_improvement([1.0, 3.0, 5.0, 7.0], [2.0, 4.0], reps=REPS)
    assert mixed.point == pytest.approx(5 / 8)
    assert mixed.low <= mixed.point <= mixed.high and mixed.low < mixed.high
    ties = probability_of_improvement([1.0, 2.0], [2.0, 2.0], reps=REPS)
    assert ties.point == pytest.approx(1 / 4)  # a tie counts one half: (0 + 0 + 0.5 + 0.5) / 4
    assert probability_of_improvement([], [1.0], reps=REPS).format() == "—"


def test_improvements_compare_each_oscar_group_with_each_baseline_of_its_env(tmp_path) -> None:
    write_group(tmp_path / "o01", [90.0, 92.0, 95.0, 93.0], algo="oscar", ball_scale=0.1)
    write_group(tmp_path / "o1", [-5.0, 2.0, 1.0, 0.0], algo="oscar", ball_scale=1.0)
    write_group(tmp_path / "sac", [-2.0, -2.5, -3.0, -1.0])
    write_group(tmp_path / "sindy", [1.0, 2.0, -4.0, 0.5], algo="sindy_sac")
    write_group(tmp_path / "acro", [-500.0] * 3, env="acrobot", solved_return=-100.0)
    groups = group_runs(load_runs([tmp_path]))
    found = improvements(groups, reps=REPS)
    pairs = [(c.oscar.label, c.baseline.label) for c in found]
    assert pairs == [  # no OSCAR-vs-OSCAR pair, nothing on Acrobot (no OSCAR there)
        ("OSCAR (λ = 0.1)", "SINDy-SAC"),
        ("OSCAR (λ = 0.1)", "SAC"),
        ("OSCAR (λ = 1)", "SINDy-SAC"),
        ("OSCAR (λ = 1)", "SAC"),
    ]
    assert found[0].final_return == found[1].final_return == Interval(1.0, 1.0, 1.0)
    assert found[0].seeds == (4, 4)
    # λ = 1 vs SAC: -5 beats none of SAC's; 2, 1 and 0 beat all four: 12 of 16 pairs
    assert found[3].final_return.point == pytest.approx(12 / 16)
    # the evaluation scores are the finals + 1 for every seed: the same comparisons
    assert found[3].final_eval_return.point == pytest.approx(12 / 16)
    table = improvement_table(found)
    assert "| MountainCar | OSCAR (λ = 0.1) > SAC | 4 vs 4 | 2 | 1.00 [1.00, 1.00] |" in table
    assert "| MountainCar | OSCAR (λ = 1) > SAC | 4 vs 4 | 2 | 0.75 [" in table
    assert improvement_table([]) == ""


def test_improvements_score_groups_of_different_lengths_at_the_shorter_budget(tmp_path) -> None:
    """OSCAR ran 3 episodes and collapsed in the third; SAC ran 2. At SAC's budget OSCAR is
    ahead on every pair of seeds; its third episode, which SAC never reached, must not count."""
    for seed in range(3):
        write_run(
            tmp_path / f"oscar{seed}",
            [0.0, 95.0 + seed, -500.0],
            {2: 96.0 + seed, 3: -600.0},
            algo="oscar",
            ball_scale=0.1,
            seed=seed,
        )
        write_run(tmp_path / f"sac{seed}", [0.0, -2.0 - seed], {2: -1.0 - seed}, seed=seed)
    write_run(tmp_path / "sac3", [0.0, -3.0, -1.0], {2: -2.0}, seed=3)  # one SAC seed ran 3
    [found] = improvements(group_runs(load_runs([tmp_path])), reps=REPS)
    assert found.episodes == 2 and found.seeds == (3, 4)
    assert found.final_return == Interval(1.0, 1.0, 1.0)
    assert found.final_eval_return == Interval(1.0, 1.0, 1.0)
    assert "| MountainCar | OSCAR (λ = 0.1) > SAC | 3 vs 4 | 2 | 1.00 [1.00, 1.00] |" in (
        improvement_table([found])
    )
    # cut to one episode (every seed returned 0 there): all ties, P = 0.5
    [at_one] = improvements(group_runs([r.first(1) for r in load_runs([tmp_path])]), reps=REPS)
    assert at_one.episodes == 1 and at_one.final_return.point == pytest.approx(0.5)


@pytest.mark.integration
def test_runs_under_different_noise_are_different_groups_compared_only_within_their_noise(
    tmp_path, capsys
) -> None:
    for noise in (("none", 0.0), ("student_t", 0.5), ("gaussian", 0.5)):
        write_group(tmp_path, [-100.0, -120.0], algo="oscar", env="acrobot", noise=noise)
        write_group(tmp_path, [-300.0, -250.0], env="acrobot", noise=noise)
    write_run(tmp_path / "old", [-400.0], env="acrobot", seed=5)  # a run.json before noise
    data = json.loads((tmp_path / "old" / "run.json").read_text())
    del data["noise_family"], data["noise_scale"]
    (tmp_path / "old" / "run.json").write_text(json.dumps(data))
    groups = group_runs(load_runs([tmp_path]))
    assert [k.label for k in groups] == [  # noise-free first, then by family
        "OSCAR (λ = 0.1)",
        "SAC",
        "OSCAR (λ = 0.1), gaussian noise 0.5",
        "SAC, gaussian noise 0.5",
        "OSCAR (λ = 0.1), student_t noise 0.5",
        "SAC, student_t noise 0.5",
    ]
    assert [r.seed for r in groups[GroupKey("acrobot", "sac")]] == [0, 1, 5]
    figures = ["acrobot", "acrobot_gaussian0.5", "acrobot_student_t0.5"]
    assert [k.figure for k in groups][::2] == figures
    pairs = [(c.oscar.label, c.baseline.label) for c in improvements(groups, reps=REPS)]
    assert pairs == [
        ("OSCAR (λ = 0.1)", "SAC"),
        ("OSCAR (λ = 0.1), gaussian noise 0.5", "SAC, gaussian noise 0.5"),
        ("OSCAR (λ = 0.1), student_t noise 0.5", "SAC, student_t noise 0.5"),
    ]
    plot_main([str(tmp_path), "--reps", "100", "--episodes", "1"])  # all at one budget
    assert "| Acrobot | SAC | 3 | 1 |" in capsys.readouterr().out  # 2, 2 and 1 episodes, cut
    plot_main([str(tmp_path), "--reps", "100"])
    for figure in figures:
        for suffix in ("", "_iqm"):
            assert (tmp_path / f"{figure}{suffix}.png").is_file()
    assert "| Acrobot | SAC, student_t noise 0.5 | 2 |" in capsys.readouterr().out


def test_dreamer_runs_at_different_train_ratios_are_different_groups_labelled_by_budget(
    tmp_path,
) -> None:
    write_group(tmp_path / "oscar", [-100.0, -120.0], algo="oscar", env="acrobot")
    write_group(tmp_path / "sac", [-500.0, -480.0], env="acrobot")
    for ratio in (256.0, 32.0):
        write_group(
            tmp_path / f"dreamer{ratio:g}",
            [-450.0, -500.0],
            algo="dreamerv3",
            env="acrobot",
            train_ratio=ratio,
        )
    groups = group_runs(load_runs([tmp_path]))
    assert [k.label for k in groups] == [
        "OSCAR (λ = 0.1)",
        "SAC",
        "DreamerV3 (train ratio 32)",
        "DreamerV3 (train ratio 256)",
    ]
    pairs = [(c.oscar.label, c.baseline.label) for c in improvements(groups, reps=REPS)]
    assert ("OSCAR (λ = 0.1)", "DreamerV3 (train ratio 32)") in pairs
    table = summary_table(groups, {"acrobot": -100.0}, reps=REPS)
    assert "| Acrobot | DreamerV3 (train ratio 32) | 2 |" in table


def test_bf16_runs_are_not_seeds_of_the_fp32_experiment(tmp_path) -> None:
    write_group(tmp_path / "fp32", [-100.0, -120.0], algo="oscar", env="acrobot")
    write_group(tmp_path / "bf16", [-300.0, -500.0], algo="oscar", env="acrobot", precision="bf16")
    write_group(tmp_path / "sac", [-500.0, -480.0], env="acrobot")
    groups = group_runs(load_runs([tmp_path]))
    assert [k.label for k in groups] == ["OSCAR (λ = 0.1)", "OSCAR (λ = 0.1), bf16", "SAC"]
    assert [len(runs) for runs in groups.values()] == [2, 2, 2]
    table = summary_table(groups, {"acrobot": -100.0}, reps=REPS)
    assert "| Acrobot | OSCAR (λ = 0.1), bf16 | 2 |" in table
    # a run.json written before precision was recorded reads as fp32
    legacy = tmp_path / "fp32" / "none0.0_oscar_0.1_seed0" / "run.json"
    data = json.loads(legacy.read_text())
    del data["precision"]
    legacy.write_text(json.dumps(data))
    assert read_metadata(legacy.parent).precision == "fp32"


def test_summary_table_has_mean_std_and_iqm_columns(tmp_path) -> None:
    finals = [-90.0, 95.0, 91.0, -80.0]
    write_group(tmp_path, finals, algo="oscar")
    groups = group_runs(load_runs([tmp_path]))
    table = summary_table(groups, {"mountaincar": 90.0}, reps=REPS)
    header, rule, row = table.splitlines()
    assert header.count("IQM [95% CI]") == 2 and rule.count("---|") == 10
    interval = iqm_interval(finals, reps=REPS)
    assert interval.point == pytest.approx((91.0 - 80.0) / 2)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:4] == ["MountainCar", "OSCAR (λ = 0.1)", "4", "2"]
    assert cells[5] == f"{np.mean(finals):.1f} ± {np.std(finals, ddof=1):.1f}"
    assert cells[6] == interval.format()


# --------------------------------------------------------------------------- IQM curves


def test_iqm_curve_is_the_per_episode_iqm_with_a_bootstrap_band(tmp_path) -> None:
    returns = [  # 4 seeds x 3 episodes, and a fifth seed that stopped after episode 2
        [0.0, 10.0, 50.0],
        [1.0, -20.0, 60.0],
        [2.0, 30.0, 95.0],
        [100.0, 40.0, 90.0],
    ]
    for seed, values in enumerate(returns):
        write_run(tmp_path / f"s{seed}", values, {3: values[2] / 10}, seed=seed)
    [runs] = group_runs(load_runs([tmp_path])).values()
    curve = iqm_curve(runs, reps=REPS)
    np.testing.assert_array_equal(curve.episodes, [1, 2, 3])
    matrix = np.array(returns)
    expected = [_hand_iqm(list(matrix[:, e])) for e in range(3)]  # [1.5, 20.0, 75.0]
    np.testing.assert_allclose(curve.iqm, expected)
    np.testing.assert_allclose(
        curve.iqm, [metrics.aggregate_iqm(matrix[:, e : e + 1]) for e in range(3)]
    )
    assert np.all(curve.low <= curve.iqm) and np.all(curve.iqm <= curve.high)
    assert np.all(curve.low >= matrix.min(axis=0)) and np.all(curve.high <= matrix.max(axis=0))
    np.testing.assert_array_equal(curve.count, [4, 4, 4])
    evaluation = iqm_curve(runs, "eval_return", reps=REPS)
    np.testing.assert_array_equal(evaluation.episodes, [3])
    np.testing.assert_allclose(evaluation.iqm, [7.5])
    write_run(tmp_path / "s4", [5.0, 5.0], seed=4)
    [runs] = group_runs(load_runs([tmp_path])).values()
    assert list(iqm_curve(runs, reps=REPS).episodes) == [1, 2]  # every seed's episodes only
    assert iqm_curve(runs, "eval_return", reps=REPS).episodes.size == 0


# --------------------------------------------------------------------------- figures


@pytest.fixture
def two_groups(tmp_path) -> dict[str, list]:
    """OSCAR (3 seeds, 4 episodes, evaluated at 2 and 4) and SAC (3 seeds, 3 episodes)."""
    oscar = [[-30.0, 10.0, 60.0, 95.0], [-35.0, -80.0, 91.0, 93.0], [-31.0, 5.0, -20.0, 92.0]]
    sac = [[-33.0, -20.0, -5.0], [-32.0, -15.0, -3.0], [-34.0, -25.0, -2.0]]
    for seed, values in enumerate(oscar):
        evals = {2: values[1] + 1, 4: values[3] - 1}
        write_run(tmp_path / f"o{seed}", values, evals, algo="oscar", seed=seed, ball_scale=0.1)
    for seed, values in enumerate(sac):
        write_run(tmp_path / f"s{seed}", values, {2: -0.5 * seed}, seed=seed)
    groups = group_runs(load_runs([tmp_path]))
    return {key.label: runs for key, runs in groups.items()}


def test_mean_std_figure_draws_the_curves(two_groups, tmp_path) -> None:
    fig = draw_learning_curves(two_groups, title="t", solved_return=90.0)
    train, evaluation = fig.axes
    for label, runs in two_groups.items():
        curve = learning_curve(runs)
        line = _by_gid(train, label)
        np.testing.assert_array_equal(line.get_xdata(), curve.episodes)
        np.testing.assert_allclose(line.get_ydata(), curve.mean)
        band = _collection(train, f"{label}: ±1 std").get_paths()[0].vertices[:, 1]
        assert np.isin(curve.mean + curve.std, band).all()
        assert np.isin(curve.mean - curve.std, band).all()
        for run in runs:  # each seed drawn thin behind
            np.testing.assert_allclose(
                _by_gid(train, f"{label}: seed {run.seed}").get_ydata(), run.column("return")
            )
        evaluated = learning_curve(runs, "eval_return")
        np.testing.assert_allclose(_by_gid(evaluation, label).get_ydata(), evaluated.mean)
    assert [line.get_ydata()[0] for line in train.lines if line.get_linestyle() == ":"] == [90.0]
    png = plot_learning_curves(two_groups, tmp_path / "img" / "mc.png", title="t")
    with Image.open(png) as image:
        assert image.format == "PNG" and image.size[0] > image.size[1] * 2  # two panels


def test_iqm_figure_draws_the_iqm_and_its_ci(two_groups, tmp_path) -> None:
    fig = draw_iqm_curves(two_groups, title="t", solved_return=90.0, reps=REPS)
    train, evaluation = fig.axes
    for label, runs in two_groups.items():
        curve = iqm_curve(runs, reps=REPS)
        line = _by_gid(train, label)
        np.testing.assert_array_equal(line.get_xdata(), curve.episodes)
        np.testing.assert_allclose(line.get_ydata(), curve.iqm)
        # 3 seeds: nothing is trimmed, the IQM is the mean
        np.testing.assert_allclose(curve.iqm, np.mean([r.column("return") for r in runs], axis=0))
        band = _collection(train, f"{label}: 95% CI").get_paths()[0].vertices[:, 1]
        assert np.isin(curve.low, band).all() and np.isin(curve.high, band).all()
        evaluated = iqm_curve(runs, "eval_return", reps=REPS)
        np.testing.assert_allclose(_by_gid(evaluation, label).get_ydata(), evaluated.iqm)
        bars = _collection(evaluation, f"{label}: 95% CI")
        assert isinstance(bars, LineCollection)
        segments = np.array(bars.get_segments())  # one (x, low) -> (x, high) per evaluation
        np.testing.assert_allclose(segments[:, 0, 1], evaluated.low)
        np.testing.assert_allclose(segments[:, 1, 1], evaluated.high)
    assert len(_by_gid(train, "OSCAR (λ = 0.1)").get_xdata()) == 4
    assert len(_by_gid(train, "SAC").get_xdata()) == 3
    png = plot_iqm_curves(two_groups, tmp_path / "mc_iqm.png", title="t", reps=REPS)
    with Image.open(png) as image:
        assert image.format == "PNG"


def test_single_run_figures_draw_the_runs_returns(tmp_path) -> None:
    run = write_run(tmp_path / "r", [1.0, 2.0, 4.0], {3: 8.0}, algo="oscar", seed=2, ball_scale=0.1)
    other = write_run(tmp_path / "q", [3.0, 3.0], {1: 5.0}, seed=1)
    fig = draw_run(run / "results.csv")
    [ax] = fig.axes
    train, evaluation = ax.lines
    np.testing.assert_allclose(train.get_ydata(), [1.0, 2.0, 4.0])
    np.testing.assert_allclose(evaluation.get_xdata(), [3.0])
    np.testing.assert_allclose(evaluation.get_ydata(), [8.0])
    assert ax.get_title() == "OSCAR on mountaincar, seed 2, λ = 0.1"
    png = plot_run(run, tmp_path / "out" / "returns.png")  # the folder works as well
    with Image.open(png) as image:
        assert image.format == "PNG"
    [ax] = draw_runs({"a": run, "b": other / "results.csv"}, title="t", evaluation=True).axes
    np.testing.assert_allclose(_by_gid(ax, "a").get_ydata(), [8.0])
    np.testing.assert_allclose(_by_gid(ax, "b").get_ydata(), [5.0])


# --------------------------------------------------------------------------- oscar-plot


@pytest.mark.integration
def test_oscar_plot_writes_both_figures_the_tables_and_the_commits(tmp_path, capsys) -> None:
    sweep = tmp_path / "sweep"
    oscar = [90.0, 92.0, 95.0, -80.0]
    write_group(sweep, oscar, algo="oscar")
    write_group(sweep, [-2.0, -2.5, -3.0, -1.0], commit="def5678")
    out, table_md = tmp_path / "img", tmp_path / "t.md"
    plot_main([str(sweep), "--out", str(out), "--table", str(table_md), "--reps", str(REPS)])
    for name in ("mountaincar.png", "mountaincar_iqm.png"):
        with Image.open(out / name) as image:
            assert image.format == "PNG"
    table = table_md.read_text()
    iqm_cell = iqm_interval(oscar, reps=REPS).format()
    assert iqm_cell == iqm_interval(oscar, reps=REPS, seed=0).format()
    assert "| MountainCar | OSCAR (λ = 0.1) | 4 | 2 | 3/4 seeds ≥ 90; median episode 2" in table
    assert f"| {iqm_cell} |" in table  # the OSCAR row's IQM of the final training return
    poi = probability_of_improvement(oscar, [-2.0, -2.5, -3.0, -1.0], reps=REPS)
    assert poi.point == pytest.approx(12 / 16)
    assert f"| MountainCar | OSCAR (λ = 0.1) > SAC | 4 vs 4 | 2 | {poi.format(2)} |" in table
    printed = capsys.readouterr().out
    assert table.split("\n\n")[0] in printed
    assert "8 runs; commits (run.json, resumes included): abc1234 (4 runs), def5678 (4 runs)" in (
        printed
    )
    assert "note: the runs come from different commits" in printed
    assert f"wrote {out / 'mountaincar_iqm.png'}" in printed
    plot_main([str(sweep), "--out", str(out), "--table", str(table_md), "--reps", str(REPS)])
    assert table_md.read_text() == table  # the fixed bootstrap seed: the same table again


def test_upgrading_a_legacy_results_file_keeps_its_rows_metadata_and_resumes(tmp_path) -> None:
    """The format before run.json: ``# key: value`` lines above the header, and a
    ``# resumed after episode n: commit c`` line among the rows at every resume."""
    rows = "episode,env_steps,return,length,wall_s,eval_return\n1,500,-500.0,500,9.1,\n"
    later = "2,1000,-480.0,480,18.6,-470.0\n"
    (tmp_path / "results.csv").write_text(
        "# env: acrobot\n# algo: oscar\n# ball_scale: 1.0\n# seed: 4\n# commit: abc1234\n"
        + rows
        + "# resumed after episode 1: commit def5678\n"
        + later
    )
    assert upgrade_legacy_results(tmp_path, solved_return=-100.0)
    assert (tmp_path / "results.csv").read_text() == rows + later
    meta = read_metadata(tmp_path)
    assert (meta.env, meta.algo, meta.seed, meta.ball_scale) == ("acrobot", "oscar", 4, 1.0)
    assert meta.solved_return == -100.0
    assert meta.resumes == [{"after_episode": 1, "commit": "def5678"}]
    assert meta.commits == ["abc1234", "def5678"]
    assert not upgrade_legacy_results(tmp_path)  # already converted


@pytest.mark.parametrize(
    ("evals", "reached_at", "worst", "held"),
    [
        ({5: -500.0, 10: -400.0}, None, None, None),  # never learned
        ({5: -500.0, 10: -140.0}, 10, None, True),  # learned at the last evaluation
        ({5: -151.0, 10: -150.0, 15: -250.0, 20: -120.0}, 10, -250.0, True),  # the bounds count
        ({5: -140.0, 10: -90.0, 15: -251.0, 20: -100.0}, 5, -251.0, False),  # one dip fails
    ],
)
def test_retention_after_first_reaching_the_bar(tmp_path, evals, reached_at, worst, held) -> None:
    write_run(tmp_path, [-500.0] * 20, evals, env="acrobot", solved_return=-100.0)
    (run,) = load_runs([tmp_path])
    result = retention(run, reach=-150, floor=-250)
    assert (result.reached_at, result.worst_after, result.held) == (reached_at, worst, held)
    later = [v for e, v in evals.items() if reached_at is not None and e > reached_at]
    assert result.evaluations_after == len(later)
    with pytest.raises(ValueError, match="floor must be <= reach"):
        retention(run, reach=-250, floor=-150)


def acrobot_lengths(returns: list[float]) -> list[int]:
    """Real Acrobot lengths: -1 per step and 0 on the goal step, at most 500 steps."""
    return [min(500, 1 - int(value)) for value in returns]


def test_noise_learning_table_counts_first_solves_and_goals_per_seed(tmp_path) -> None:
    module = load_script("noise_learning")
    noise = ("student_t", 0.1)
    a, b = [-500.0, -300.0, -140.0], [-500.0, -499.0, -201.0]  # -499: a goal on the 500th step
    write_run(tmp_path / "a", a, env="acrobot", seed=0, noise=noise, lengths=acrobot_lengths(a))
    write_run(
        tmp_path / "b",
        b,
        {3: -120.0},
        env="acrobot",
        seed=1,
        noise=noise,
        lengths=acrobot_lengths(b),
    )
    runs = load_runs([tmp_path])
    text = module.table(runs, episodes=3, bars={"acrobot": -150.0})
    # first goals at episode 2 (b's on the 500th step); last-10 means -313, -400: -357 ± 61;
    # 2 of 3 episodes of each seed reached the goal
    line = (
        "| Acrobot | SAC, student_t noise 0.1 | 2 | 3 | 3, 3 (bar -150) | 2, 2 | -357 ± 61 | 67% |"
    )
    assert line in text
    assert "| 2, — (bar -300) |" in module.table(runs, episodes=2, bars={"acrobot": -300.0})
    # Swing-up has no goal: no first goal and a goal rate of "—", not 0 %
    write_run(tmp_path / "swing", [10.0, 20.0], env="swingup", seed=0, solved_return=800.0)
    swing = module.table(load_runs([tmp_path / "swing"]), episodes=2, bars={})
    assert swing.split("\n")[2].endswith("| — (bar 800) | — | 15 | — |")


def test_noise_learning_by_a_config_key_separates_runs_of_one_seed(tmp_path, capsys) -> None:
    """Seed 0 under the paper's settings and like-for-like: one group each with ``--by
    comparison``; a run saved before the key existed reads as ``paper``."""
    module = load_script("noise_learning")
    paper = write_run(tmp_path / "paper", [-30.0, 95.0], seed=0)  # at the bar in episode 2
    (paper / "config.yaml").write_text(yaml.safe_dump({"env": {"name": "mountaincar"}}))
    same = write_run(tmp_path / "lfl", [-30.0, -20.0], seed=0)
    config = {"env": {"name": "mountaincar"}, "comparison": "like_for_like"}
    (same / "config.yaml").write_text(yaml.safe_dump(config))
    with pytest.raises(ValueError, match="seeds \\[0\\] twice"):
        module.main([str(tmp_path)])
    module.main([str(tmp_path), "--by", "comparison"])
    out = capsys.readouterr().out
    assert "| SAC, comparison=like_for_like | 1 | 2 | — (bar 90) |" in out
    assert "| SAC, comparison=paper | 1 | 2 | 2 (bar 90) |" in out
    assert "comparison absent from 1 run made before it existed: read as paper" in out


@pytest.mark.integration
def test_block_returns_table_averages_each_seed_over_a_block_and_counts_goals(tmp_path) -> None:
    module = load_script("block_returns")
    oscar = {"env": "acrobot", "algo": "oscar", "ball_scale": 1.0}
    runs = {
        "o0": [-500.0, -300.0, -200.0, -100.0],
        "o1": [-400.0, -500.0, -150.0, -110.0],
        # -499: the goal reached on the 500th step (Acrobot pays 0 there); seed 1 stops at 3
        "s0": [-500.0, -499.0, -500.0, -500.0],
        "s1": [-500.0, -500.0, -400.0],
    }
    for name, returns in runs.items():
        kind = oscar if name[0] == "o" else {"env": "acrobot"}
        write_run(
            tmp_path / name, returns, seed=int(name[1]), lengths=acrobot_lengths(returns), **kind
        )
    text = module.table(load_runs([tmp_path]), [(1, 2), (3, 4)], "OSCAR (λ = 1)", "std")
    lines = text.split("\n")
    assert lines[0] == (
        "| episodes (mean ± std over seeds) | OSCAR (λ = 1) | SAC | goal rate OSCAR (λ = 1) / SAC "
        "| P(OSCAR (λ = 1) > SAC) |"
    )
    by_default = module.table(load_runs([tmp_path]), [(1, 2)], "OSCAR (λ = 1)").split("\n")
    assert by_default[0].startswith("| episodes (mean ± s.e. over seeds) |")
    assert by_default[2].startswith("| 1–2 | -425 ± 25 | -500 ± 0 |")  # std 35 / sqrt(2 seeds)
    # block 1-2: OSCAR seeds -400 and -450 (std 35), 2 of 4 goals; SAC -499.5 and -500, 1 of 4
    assert lines[2] == "| 1–2 | -425 ± 35 | -500 ± 0 | 50% / 25% | 1.00 [1.00, 1.00] |"
    # block 3-4: SAC's seed 1 did not run episode 4, so SAC has no block mean
    assert lines[3] == "| 3–4 | -140 ± 14 | — | 100% / — | — |"
    with pytest.raises(ValueError, match="reference 'OSCAR' is not a group here"):
        module.table(load_runs([tmp_path]), [(1, 2)], "OSCAR")
    # Swing-up has no goal: its goal rate is "—", not 0 %
    write_run(tmp_path / "swing", [10.0, 20.0], env="swingup", seed=0)
    write_run(tmp_path / "swing1", [30.0, 40.0], env="swingup", seed=1)
    swing = module.table(
        load_runs([tmp_path / "swing", tmp_path / "swing1"]), [(1, 2)], None, "std"
    )
    # seed means 15 and 35
    assert swing.split("\n")[2] == "| 1–2 | 25 ± 14 | — |"
    with pytest.raises(ValueError, match=r"runs of several envs \['acrobot', 'swingup'\]"):
        module.table(load_runs([tmp_path]), [(1, 2)], None)


def test_block_returns_reads_a_task_the_package_does_not_name_from_the_run_config(tmp_path) -> None:
    """Pendulum is named by its config's ``env.task._target_`` only (as a system of one's own)."""
    module = load_script("block_returns")
    for seed, returns in enumerate([[-1500.0, -300.0], [-1200.0, -200.0]]):
        folder = write_run(tmp_path / f"p{seed}", returns, env="pendulum", seed=seed)
        task = {"_target_": "torchrl_oscar.tasks.pendulum.pendulum_task"}
        config = {"env": {"name": "pendulum", "task": task}, "algo": {"name": "sac"}}
        (folder / "config.yaml").write_text(yaml.safe_dump(config))
    assert module.run_task(load_runs([tmp_path])[0]).name == "pendulum"
    lines = module.table(load_runs([tmp_path]), [(1, 2)], None).split("\n")
    assert lines[2] == "| 1–2 | -800 ± 100 | — |"  # seed means -900, -700 (s.e. 100); no goal


def test_seed_scalars_averages_each_seeds_logged_scalars_over_a_block(tmp_path) -> None:
    module = load_script("seed_scalars")
    oscar = {"env": "acrobot", "algo": "oscar", "ball_scale": 1.0}
    returns = {0: [-500.0, -200.0, -100.0, -500.0], 1: [-500.0, -300.0, -150.0, -120.0]}
    alphas = {0: [0.2, 0.1, 0.04, 0.02], 1: [0.2, 0.15, 0.12, 0.1]}
    for seed, values in returns.items():
        lengths = acrobot_lengths(values)
        folder = write_run(tmp_path / f"seed{seed}", values, seed=seed, lengths=lengths, **oscar)
        # the CSV logger's layouts: <run>/<experiment>/scalars (training), <run>/scalars (docs)
        scalars = folder / ("acrobot_oscar_seed0" if seed == 0 else "") / "scalars" / "loss"
        scalars.mkdir(parents=True)
        steps = np.cumsum(lengths)
        rows = "".join(f"{s},{a}\n" for s, a in zip(steps, alphas[seed], strict=True))
        (scalars / "alpha_value.csv").write_text(rows)
    (tmp_path / "seed0" / "acrobot_oscar_seed0" / "scalars" / "model").mkdir()
    (tmp_path / "seed0" / "acrobot_oscar_seed0" / "scalars" / "model" / "error.csv").write_text(
        f"{500 + 201},0.5\n"
    )
    runs = load_runs([tmp_path])
    text = module.table(runs, ["loss/alpha_value", "model/error"], 3, 4)
    lines = text.split("\n")
    assert lines[0] == (
        "| group | seed | mean return 3–4 | episodes without the goal "
        "| loss/alpha_value | model/error |"
    )
    # episodes 3-4 only (by env step): seed 0's alpha 0.04 and 0.02, one -500 episode; its
    # model/error row was logged in episode 2; seed 1 logged no model/error at all
    assert lines[2] == "| OSCAR (λ = 1) | 0 | -300 | 1 | 0.03 | — |"
    assert lines[3] == "| OSCAR (λ = 1) | 1 | -135 | 0 | 0.11 | — |"
    assert module.table(runs, ["model/error"], 2, 2).split("\n")[2].endswith("| 0.5 |")
    with pytest.raises(
        ValueError, match=r"scalar 'loss/nope'; logged: \['loss/alpha_value', 'model/error'\]"
    ):
        module.table(runs, ["loss/nope"], 3, 4)
    with pytest.raises(ValueError, match="the block 3-5 needs 5"):
        module.table(runs, ["loss/alpha_value"], 3, 5)


def test_block_returns_rejects_a_block_that_is_not_first_dash_last() -> None:
    module = load_script("block_returns")
    assert module.parse_block("21-40") == (21, 40)
    for bad in ["40-21", "0-3", "a-b", "21"]:
        with pytest.raises(Exception, match=f"block '{bad}'"):
            module.parse_block(bad)


def test_every_task_and_algorithm_config_has_a_plot_label() -> None:
    """A new ``conf/env`` or ``conf/algo`` file whose ``name`` plots and tables cannot name
    fails here (they would show the raw name, as for a system of one's own)."""
    import yaml

    def names(group: str) -> set[str]:
        return {yaml.safe_load(p.read_text())["name"] for p in (CONF_DIR / group).glob("*.yaml")}

    envs, algos = names("env"), names("algo")
    assert {"mountaincar", "acrobot", "swingup", "pendulum", "cartpole_balance"} <= envs
    assert sorted(envs - set(ENV_LABELS)) == []
    assert sorted(algos - set(ALGO_LABELS)) == [] and algos
