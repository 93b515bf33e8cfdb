"""``comparison=paper | like_for_like``: the paper's asymmetric settings stay the default, and
like-for-like gives every SAC-based algorithm the task's OSCAR networks and SAC settings; runs
record which, and the analysis keeps the two apart."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from torchrl_oscar.analysis import config_values, group_runs, label_by, load_runs
from torchrl_oscar.results import ResultsWriter, RunMetadata
from torchrl_oscar.tasks import get_task
from torchrl_oscar.training import ConfigError, compose, validate
from torchrl_oscar.training.run_record import run_metadata

TASKS = ("mountaincar", "acrobot", "swingup", "pendulum", "cartpole_balance")
SAC_BASED = ("oscar", "sindy_sac", "sac")


def _agent(cfg) -> dict:
    """What like-for-like makes equal: the networks and the SAC settings."""
    return {
        "network": OmegaConf.to_container(cfg.algo.network, resolve=True),
        "sac": OmegaConf.to_container(cfg.algo.sac, resolve=True),
    }


@pytest.mark.parametrize("env", TASKS)
def test_like_for_like_gives_every_algorithm_the_tasks_oscar_networks_and_sac(env) -> None:
    oscar = _agent(compose([f"env={env}", "algo=oscar"]))
    assert oscar["network"]["critic"]["layer_norm"] and oscar["network"]["actor"]["layer_norm"]
    for algo in SAC_BASED:
        cfg = compose([f"env={env}", f"algo={algo}", "comparison=like_for_like"])
        validate(cfg)
        assert cfg.comparison == "like_for_like"
        assert _agent(cfg) == oscar, (env, algo)


def test_what_stays_method_specific_is_the_methods_own() -> None:
    paper = compose(["env=acrobot", "algo=sindy_sac"])
    fair = compose(["env=acrobot", "algo=sindy_sac", "comparison=like_for_like"])
    for key in ("model", "model_in_state", "imagined_batch", "batch_size", "imagined_buffer_size"):
        assert fair.algo[key] == paper.algo[key], key
    assert compose(["env=acrobot", "algo=sac", "comparison=like_for_like"]).algo.batch_size == 256


def test_the_paper_settings_stay_the_default_and_asymmetric() -> None:
    for algo, tau, layer_norm in (
        ("oscar", 0.05, True),
        ("sindy_sac", 0.005, False),
        ("sac", 0.005, False),
    ):
        cfg = compose(["env=acrobot", f"algo={algo}"])
        assert cfg.comparison == "paper"
        assert (cfg.algo.sac.tau, cfg.algo.network.critic.layer_norm) == (tau, layer_norm), algo


def test_dreamerv3_is_refused_like_for_like() -> None:
    with pytest.raises(ConfigError, match="comparison='like_for_like' is invalid: DreamerV3"):
        validate(compose(["env=acrobot", "algo=dreamerv3", "comparison=like_for_like"]))


def test_run_json_records_the_comparison(tmp_path) -> None:
    cfg = compose(["env=acrobot", "algo=sac", "comparison=like_for_like", f"run_dir={tmp_path}"])
    metadata = run_metadata(cfg, get_task("acrobot"), tmp_path, resumed_after=None)
    assert metadata.comparison == "like_for_like"
    assert RunMetadata(env="acrobot", algo="sac", seed=0).comparison == "paper"  # older runs


def _run(folder: Path, comparison: str | None, seed: int) -> Path:
    """A run folder as training writes it; ``comparison=None``: one made before the key."""
    metadata = RunMetadata(env="acrobot", algo="sac", seed=seed, comparison=comparison or "paper")
    writer = ResultsWriter(folder, metadata)
    for episode in (1, 2):
        writer.write(
            {
                "episode": episode,
                "env_steps": 500 * episode,
                "return": -500.0,
                "length": 500,
                "wall_s": 1.0,
                "eval_return": "",
            }
        )
    writer.close()
    config = {"algo": {"name": "sac"}, **({"comparison": comparison} if comparison else {})}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    return folder


def test_the_analysis_keeps_the_comparisons_apart_and_reads_older_runs_as_paper(tmp_path) -> None:
    runs = load_runs(
        [
            _run(tmp_path / "old", None, 0),
            _run(tmp_path / "paper", "paper", 1),
            _run(tmp_path / "fair0", "like_for_like", 0),
            _run(tmp_path / "fair1", "like_for_like", 1),
        ]
    )
    groups = group_runs(runs)
    assert sorted(key.label for key in groups) == ["SAC", "SAC, like-for-like"]
    assert [len(v) for v in groups.values()] == [2, 2]
    labelled, notes = label_by(runs, ["comparison"])
    labels = sorted(key.label for key in group_runs(labelled))
    assert labels == ["SAC, comparison=like_for_like", "SAC, comparison=paper"]
    assert any("absent from 1 run" in note for note in notes)


def test_grouping_reads_a_key_added_since_as_the_value_such_runs_had(tmp_path) -> None:
    """The same table as a resume's same-run check (config_history): an old SAC run trained the
    stacked SAC loss with the model kind ``none`` its algorithm had then."""
    old = _run(tmp_path / "old", None, 0)
    values = {v.key: v for v in config_values(old, ["algo.loss.name", "algo.model"])}
    assert (values["algo.loss.name"].value, values["algo.model"].value) == ("sac", "none")
    assert values["algo.model"].read_from == ""  # read as added, not from the file
    _, notes = label_by(load_runs([old]), ["algo.model"])
    assert notes == (
        "algo.model absent from 1 run made before it existed: read as none "
        "(torchrl_oscar.analysis.ADDED_KEYS)",
    )
