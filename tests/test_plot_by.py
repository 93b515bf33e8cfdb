"""``oscar-plot --by KEY``: runs grouped by a key of their resolved ``config.yaml`` (since
``57906c7``, 2026-12-21).

The runs are real tiny ones (``torchrl_oscar.training.run``), so the keys are read from the
``config.yaml`` training writes; the old-key case reads the committed on_limits ablation.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from training_utils import REPO, tiny

from torchrl_oscar.analysis import (
    config_values,
    contrasts,
    final_scores,
    group_runs,
    load_runs,
    probability_of_improvement,
)
from torchrl_oscar.plot import main as plot_main
from torchrl_oscar.plot import plot_sweep

pytestmark = pytest.mark.integration  # its module fixture trains runs (tiers: tests/conftest.py)

REPS = 50
ON_LIMITS = "algo.model_env.on_limits"
TAU = "algo.sac.tau"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """Four real tiny MountainCar runs, all seed 0: SAC at τ = 0.005 and 0.05, OSCAR with
    ``on_limits=terminate`` and ``truncate``; each pair differs in that one key."""
    from torchrl_oscar.training import compose, run

    root = tmp_path_factory.mktemp("by_sweep")
    made = {
        "sac_tau0.005": ("sac", f"{TAU}=0.005"),
        "sac_tau0.05": ("sac", f"{TAU}=0.05"),
        "oscar_terminate": ("oscar", f"{ON_LIMITS}=terminate"),
        "oscar_truncate": ("oscar", f"{ON_LIMITS}=truncate"),
    }
    for name, (algo, override) in made.items():
        overrides = tiny(algo, "mountaincar", root / name, "env.max_steps=30", "logger=none")
        run(compose([*overrides, "seed=0", override]))
    return root


def test_runs_that_differ_in_one_key_are_refused_without_by_naming_the_key(sweep) -> None:
    with pytest.raises(ValueError, match=r"seeds \[0\] twice.*differ in .*algo\.sac\.tau"):
        group_runs(load_runs([sweep / "sac_tau0.005", sweep / "sac_tau0.05"]))


def test_with_by_they_are_two_groups_labelled_with_the_key_and_value(sweep, tmp_path) -> None:
    table_md = tmp_path / "table.md"
    plot_main(
        [
            str(sweep / "sac_tau0.005"),
            str(sweep / "sac_tau0.05"),
            "--by",
            TAU,
            "--out",
            str(tmp_path / "img"),
            "--table",
            str(table_md),
            "--reps",
            str(REPS),
        ]
    )
    table = table_md.read_text()
    rows = [line for line in table.splitlines() if line.startswith("| MountainCar |")]
    labels = [row.split(" | ")[1] for row in rows]
    # the results table: one row per τ (numeric order), then the P(X > Y) table's one pair
    assert labels == [
        "SAC, algo.sac.tau=0.005",
        "SAC, algo.sac.tau=0.05",
        "SAC, algo.sac.tau=0.005 > SAC, algo.sac.tau=0.05",
    ]
    assert "| 1 | 2 |" in rows[0] and "| 1 | 2 |" in rows[1]  # one seed, two episodes each
    assert "P(X > Y), final training return" in table
    assert (tmp_path / "img" / "mountaincar.png").is_file()
    assert (tmp_path / "img" / "mountaincar_iqm.png").is_file()


def test_the_on_limits_pair_is_grouped_apart_and_compared_within_the_task(sweep) -> None:
    roots = [sweep / "oscar_terminate", sweep / "oscar_truncate"]
    with pytest.raises(ValueError, match=r"seeds \[0\] twice.*differ in algo\.model_env\.on"):
        plot_sweep(roots, sweep / "img", reps=REPS, curve_reps=REPS)
    plots = plot_sweep(roots, sweep / "img", reps=REPS, curve_reps=REPS, by=[ON_LIMITS])
    assert "| OSCAR (λ = 0.1), algo.model_env.on_limits=terminate | 1 |" in plots.table
    assert "| OSCAR (λ = 0.1), algo.model_env.on_limits=truncate | 1 |" in plots.table
    assert plots.improvement_table == ""  # no baseline; the pair is in the contrast table
    [pair] = [line for line in plots.contrast_table.splitlines() if "MountainCar" in line]
    assert "on_limits=terminate > OSCAR (λ = 0.1), algo.model_env.on_limits=truncate" in pair
    # the pair's P is the probability of improvement of the two runs' scores, cut to 2 episodes
    groups = group_runs(plots.runs)
    [contrast] = contrasts(groups, reps=REPS)
    terminate, truncate = (groups[contrast.oscar], groups[contrast.baseline])
    assert [r.path.name for r in terminate + truncate] == ["oscar_terminate", "oscar_truncate"]
    expected = probability_of_improvement(
        final_scores(terminate), final_scores(truncate), reps=REPS
    )
    assert contrast.final_return == expected and contrast.episodes == 2
    assert f"{contrast.final_return.point:.2f}" in pair


def test_oscar_against_baselines_names_each_sides_value(sweep) -> None:
    """Fig. 1b's confound: with ``--by algo.sac.tau`` every comparison says which τ each
    side ran at, and the two SAC groups are compared with each other too."""
    roots = [sweep / "oscar_terminate", sweep / "sac_tau0.005", sweep / "sac_tau0.05"]
    plots = plot_sweep(roots, sweep / "img", reps=REPS, curve_reps=REPS, by=[TAU])
    comparisons = [line.split(" | ")[1] for line in plots.improvement_table.splitlines()[2:]]
    assert comparisons == [
        "OSCAR (λ = 0.1), algo.sac.tau=0.005 > SAC, algo.sac.tau=0.005",
        "OSCAR (λ = 0.1), algo.sac.tau=0.005 > SAC, algo.sac.tau=0.05",
    ]
    [pair] = plots.contrast_table.splitlines()[2:]
    assert "| SAC, algo.sac.tau=0.005 > SAC, algo.sac.tau=0.05 |" in pair


def test_a_key_missing_from_a_run_is_an_error_naming_the_key_and_the_run(
    sweep, tmp_path, capsys
) -> None:
    roots = [str(sweep / "oscar_terminate"), str(sweep / "sac_tau0.05")]
    with pytest.raises(SystemExit):
        plot_main([*roots, "--by", ON_LIMITS, "--out", str(tmp_path), "--reps", "10"])
    err = capsys.readouterr().err
    assert f"config key '{ON_LIMITS}' is not in {sweep / 'sac_tau0.05' / 'config.yaml'}" in err
    assert "its section 'algo'" in err
    with pytest.raises(SystemExit):
        plot_main([roots[0], "--by", "algo.sac.taux", "--out", str(tmp_path), "--reps", "10"])
    assert "its section 'algo.sac' has: " in capsys.readouterr().err
    with pytest.raises(SystemExit):
        plot_main([roots[0], "--by", "algo.sac", "--out", str(tmp_path), "--reps", "10"])
    assert "is a section" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        plot_main([roots[0], "--by", TAU, "--by", TAU, "--out", str(tmp_path)])
    assert "given more than once" in capsys.readouterr().err
    # a run without its config.yaml
    bare = tmp_path / "bare"
    shutil.copytree(sweep / "sac_tau0.05", bare, ignore=shutil.ignore_patterns("checkpoints"))
    (bare / "config.yaml").unlink()
    with pytest.raises(SystemExit):
        plot_main([str(bare), "--by", TAU, "--out", str(tmp_path), "--reps", "10"])
    assert f"{bare}: no config.yaml" in capsys.readouterr().err


def test_several_keys_label_every_group_with_each(sweep) -> None:
    plots = plot_sweep(
        [sweep / "sac_tau0.005", sweep / "sac_tau0.05"],
        sweep / "img2",
        reps=REPS,
        curve_reps=REPS,
        by=[TAU, "algo.sac.gamma"],
    )
    assert "| SAC, algo.sac.tau=0.05, algo.sac.gamma=0.99 |" in plots.table


def test_the_renamed_on_limits_key_is_read_from_runs_made_before_the_rename(tmp_path) -> None:
    """The committed ablation was made when the key was ``limits_terminate: bool``."""
    runs = REPO / "docs" / "runs" / "on_limits_acrobot"
    [terminate] = config_values(runs / "terminateTrue_seed0", [ON_LIMITS])
    [truncate] = config_values(runs / "terminateFalse_seed0", [ON_LIMITS])
    assert (terminate.value, truncate.value) == ("terminate", "truncate")
    assert terminate.read_from == "algo.model_env.limits_terminate"
    plots = plot_sweep([runs], tmp_path, reps=REPS, curve_reps=REPS, by=[ON_LIMITS])
    groups = group_runs(plots.runs)
    assert [len(g) for g in groups.values()] == [5, 5]
    assert [k.by for k in groups] == [((ON_LIMITS, "terminate"),), ((ON_LIMITS, "truncate"),)]
    assert plots.notes == (
        f"{ON_LIMITS} read from the older key algo.model_env.limits_terminate in 10 runs "
        "(renamed; torchrl_oscar.analysis.RENAMED_KEYS)",
    )
