"""A system is data the user writes outside the package: ``env.task`` and ``env.make`` named by
``_target_`` (``examples/own_system.py``, ``docs/own_system.md``), and the one-line errors of a
bad name or target."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import open_dict

from torchrl_oscar import get_task
from torchrl_oscar.training import ConfigError, compose, validate
from torchrl_oscar.training.factories import make_components, make_real_envs, make_task

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
OWN_CONF = EXAMPLES / "own_system_conf"


def _own(*overrides: str) -> list[str]:
    return [f"hydra.searchpath=[file://{OWN_CONF}]", "env=vanderpol", "algo=oscar", *overrides]


def test_a_users_task_and_env_compose_validate_and_build(monkeypatch, tmp_path) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLES))  # as the script's own folder is, when run
    cfg = compose(_own(f"run_dir={tmp_path}"))
    validate(cfg)
    task = make_task(cfg)
    assert (
        task.name == cfg.env.name == "vanderpol"
        and type(task).__module__ == "torchrl_oscar.tasks.base"
    )
    with pytest.raises(ValueError, match="Unknown task 'vanderpol'"):
        get_task("vanderpol")  # the package never heard of it
    c = make_components(cfg, task)
    assert c.env.max_steps == 100 and c.env.action_spec.space.high.item() == 2.0
    assert c.model_env.action_spec.space.high.unique().tolist() == [2.0]  # from the real env
    assert c.library.n_features == 20 and cfg.algo.imagined_steps == 200  # its own paper file


PEN = "env=pendulum"
BAD = [
    (
        ["env.name=cartpole"],
        r"^env.name='cartpole' is invalid: allowed: mountaincar, acrobot, swingup \(or a task",
    ),
    (
        [PEN, "env.task._target_=my_tasks.nope"],
        r"^env.task._target_='my_tasks.nope' is invalid: cannot import it "
        r"\(ModuleNotFoundError: No module named 'my_tasks'\)$",
    ),
    (
        [PEN, "env.task._target_=torchrl_oscar.tasks.pendulum.nope"],
        r"cannot import it \(AttributeError: module 'torchrl_oscar.tasks.pendulum' has no "
        r"attribute 'nope'\)$",
    ),
    (
        [PEN, "env.task._target_=builtins.dict"],
        r"^env.task._target_='builtins.dict' is invalid: it returned a dict, not a "
        r"torchrl_oscar.tasks.Task$",
    ),
    (
        [PEN, "env.task._target_=torchrl_oscar.tasks.tolerance"],
        r"^env.task._target_='torchrl_oscar.tasks.tolerance' is invalid: calling it failed "
        r"\(TypeError: ",
    ),
    (
        [PEN, "env.name=pendulum2"],
        r"^env.name='pendulum2' is invalid: env.task._target_="
        r"'torchrl_oscar.tasks.pendulum.pendulum_task' builds the task 'pendulum'",
    ),
    (
        [PEN, "env.make._target_=my_envs.make"],
        r"^env.make._target_='my_envs.make' is invalid: cannot import it",
    ),
    ([PEN, "env.make._partial_=false"], r"^env.make._partial_=False is invalid: must be true"),
    ([PEN, "env.task._target_=''"], r"^env.task._target_='' is invalid: give a dotted path"),
]


@pytest.mark.parametrize(("overrides", "message"), BAD)
def test_a_bad_task_or_env_is_a_one_line_config_error(overrides, message) -> None:
    with pytest.raises(ConfigError, match=message) as error:
        validate(compose(overrides))
    assert "\n" not in str(error.value)


def test_an_env_that_does_not_fit_the_task_is_rejected_when_built() -> None:
    make = ["env.make._target_=torchrl_oscar.envs.make_env", "~env.make.env_id"]
    cfg = compose([PEN, *make, "+env.make.name=mountaincar"])
    match = r"'observation' has shape \(2,\), but task 'pendulum' has 3 states"
    with pytest.raises(ConfigError, match=match):
        make_real_envs(cfg)


def test_a_config_saved_before_env_task_existed_gets_the_paper_task_and_env() -> None:
    cfg = compose(["env=acrobot", "seed=3"])
    with open_dict(cfg):
        del cfg.env["task"], cfg.env["make"]
    validate(cfg)
    assert make_task(cfg) is get_task("acrobot")
    env, _ = make_real_envs(cfg)
    assert env.max_steps == 500 and env.observation_spec["observation"].shape == (6,)


def test_the_env_length_defaults_to_the_tasks_own() -> None:
    cfg = compose(["env=pendulum", "env.max_steps=null"])
    validate(cfg)
    assert make_real_envs(cfg)[0].max_steps == 200


@pytest.mark.integration
def test_the_example_trains_oscar_on_a_system_outside_the_package_from_any_folder(tmp_path) -> None:
    run_dir = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    env.pop("PYTHONPATH", None)  # the installed package; `own_system` only from its own folder
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / "own_system.py"), str(run_dir)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert json.loads((run_dir / "run.json").read_text())["env"] == "vanderpol"
    rows = (run_dir / "results.csv").read_text().strip().splitlines()[1:]
    assert len(rows) == 4 and "vanderpol episode 4: return" in proc.stdout
    # SINDy found the oscillator's cubic term in v' (the sparse truth: -0.05 x² v)
    last_fit = [line for line in (run_dir / "equations.txt").read_text().splitlines() if line]
    assert last_fit[-1].startswith("v' = ") and "x^2 v" in last_fit[-1]


@pytest.mark.integration  # trains
@pytest.mark.parametrize("algo", ["sac", "sindy_sac"])
def test_any_algorithm_runs_on_an_own_system_without_a_preset_file(
    algo, monkeypatch, tmp_path
) -> None:
    """``conf/paper/<env>_<algo>.yaml`` is optional: the example's conf folder has a preset for
    OSCAR only, and SAC and SINDy-SAC compose and train on its system with the algo defaults."""
    from training_utils import TINY, TINY_MODEL

    from torchrl_oscar.training import run

    monkeypatch.syspath_prepend(str(EXAMPLES))
    assert not (OWN_CONF / "paper" / f"vanderpol_{algo}.yaml").exists()
    extra = [*TINY, "algo.batch_size=16", "logger=none"]
    if algo == "sindy_sac":
        extra += TINY_MODEL
    cfg = compose([*_own(f"run_dir={tmp_path}"), f"algo={algo}", *extra])
    validate(cfg)
    assert "paper_settings" not in cfg
    summary = run(cfg)
    assert (
        len(summary.returns) == 2
        and json.loads((tmp_path / "run.json").read_text())["algo"] == algo
    )
