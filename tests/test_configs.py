"""Every env x algo x logger composes and instantiates; the paper's files set the defaults."""

from __future__ import annotations

import itertools

import pytest
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import OmegaConf

from torchrl_oscar import get_task, make_env
from torchrl_oscar.agents.dreamer import DreamerV3Settings, make_dreamer_v3
from torchrl_oscar.tasks import TASK_NAMES
from torchrl_oscar.training import CONF_DIR, ConfigError, compose, validate
from torchrl_oscar.training.factories import make_components, make_task
from torchrl_oscar.training.loggers import make_logger

ENVS = sorted(p.stem for p in (CONF_DIR / "env").glob("*.yaml"))
ALGOS = sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml"))
LOGGERS = sorted(p.stem for p in (CONF_DIR / "logger").glob("*.yaml"))
PAPER_FILES = sorted((CONF_DIR / "paper").glob("*.yaml"))


@pytest.mark.parametrize(("env", "algo"), list(itertools.product(ENVS, ALGOS)))
def test_every_env_and_algo_composes_validates_and_instantiates(env, algo, tmp_path) -> None:
    cfg = compose([f"env={env}", f"algo={algo}", f"run_dir={tmp_path}"])
    validate(cfg)
    task = make_task(cfg)  # the env config's task (_target_), paper's or not
    if algo == "dreamerv3":  # its own loop and agent (tests/test_dreamer.py)
        settings = DreamerV3Settings(**OmegaConf.to_container(cfg.algo.dreamer))
        agent = make_dreamer_v3(task.obs_dim, task.action_dim, settings)
        assert agent.world_model[1].module.model[0].in_features == task.obs_dim
        return
    c = make_components(cfg, task)
    assert c.actor is not None and c.learner is not None
    assert (c.model_env is None) == (algo == "sac")
    assert (c.imagined_buffer is not None) == (algo == "sindy_sac")
    if algo == "oscar":  # dimensions come from the specs: s ‖ vec(W)
        p, d = c.task.obs_dim, c.library.n_features
        first = c.actor.module[0].module.body.net[0]
        assert first.in_features == p + p * d


# W&B's logger starts W&B's service process: those cases are in the integration tier
RUNS = [
    pytest.param(*case, marks=[pytest.mark.integration] if case[2] == "wandb" else [])
    for case in itertools.product(ENVS, ALGOS, LOGGERS)
]


@pytest.mark.parametrize(("env", "algo", "logger"), RUNS)
def test_every_logger_instantiates_for_every_run(env, algo, logger, tmp_path) -> None:
    cfg = compose([f"env={env}", f"algo={algo}", f"logger={logger}", f"run_dir={tmp_path}"])
    validate(cfg)
    instance = make_logger(cfg, tmp_path)
    if logger == "none":
        assert instance is None
        return
    instance.log_scalar("train/return", 1.0, step=0)
    if logger == "wandb":
        assert cfg.logger.offline is True  # no network is ever needed
        instance.experiment.finish()
    elif logger == "tensorboard":
        instance.experiment.close()


def leaves(node, prefix: str = "") -> dict[str, object]:
    """A config's leaf values by dotted key (interpolations unresolved)."""
    out: dict[str, object] = {}
    for key, value in node.items():
        if isinstance(value, dict):
            out.update(leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


@pytest.mark.parametrize("path", PAPER_FILES, ids=[p.stem for p in PAPER_FILES])
def test_the_paper_file_of_env_and_algo_sets_the_defaults_and_the_command_line_wins(path) -> None:
    """``conf/paper/<env>_<algo>.yaml`` is applied after the env and algo groups, so a plain
    ``env=E algo=A`` run has every value it sets, and a command-line override beats it."""
    paper = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    chosen = paper.pop("paper_settings")
    assert path.stem == f"{chosen['env']}_{chosen['algo']}"
    settings = leaves(paper)
    assert settings, f"{path.name} sets nothing"
    cfg = compose([f"env={chosen['env']}", f"algo={chosen['algo']}"])
    for key, value in settings.items():
        assert OmegaConf.select(cfg, key) == value, key
    numbers = {k: v for k, v in settings.items() if type(v) in (int, float)}  # no bools
    key, value = next(iter(numbers.items()))
    other = 2 * value if value else 1
    overridden = compose([f"env={chosen['env']}", f"algo={chosen['algo']}", f"{key}={other}"])
    assert OmegaConf.select(overridden, key) == other


@pytest.mark.parametrize("env", ENVS)
def test_the_env_config_runs_the_tasks_episode_length(env) -> None:
    """The configured episode cap is the task's own default (``make_env``'s for the paper's)."""
    cfg = compose([f"env={env}"])
    assert cfg.env.max_steps == make_task(cfg).max_episode_steps
    if env in TASK_NAMES:
        assert cfg.env.max_steps == make_env(cfg.env.name, seed=0).max_steps


def test_the_stable_keys_exist_and_are_overridable() -> None:
    keys = {
        "seed": 3,
        "episodes": 7,
        "device": "cpu",
        "threads": 2,
        "run_dir": "somewhere",
        "resume": None,
        "env.max_steps": 50,
        "algo.ball.scale": 0.3,
        "algo.ball.ridge": 0.01,
        "algo.imagined_batch": 64,
        "algo.imagined_steps": 100,
        "algo.eval_every": 2,
        "checkpoint_every": 4,
    }
    overrides = [f"{k}={'null' if v is None else v}" for k, v in keys.items()]
    cfg = compose(["env=swingup", *overrides])
    for key, value in keys.items():
        assert OmegaConf.select(cfg, key) == value, key
    assert cfg.hydra.job.chdir in (None, False)


@pytest.mark.integration  # trains one episode
def test_swappable_components_are_targets(tmp_path) -> None:
    """A user's own library and sampler, named by dotted path, are what a run trains with:
    SINDy's equations are written in the library's feature names and the sampler drew the
    imagined models (``custom_components`` is importable as pytest puts ``tests/`` on the
    path)."""
    import custom_components

    from torchrl_oscar.training import run

    custom_components.CountingSampler.instances.clear()
    overrides = [
        "+algo.library._target_=custom_components.TaggedLibrary",
        "+algo.library.n_inputs=3",
        "algo.sampler._target_=custom_components.CountingSampler",
        *("episodes=1", "env.max_steps=40", "progress=false", "logger=none"),
        *("algo.eval_episodes=0", "algo.imagined_batch=8", "algo.imagined_steps=4"),
        *("algo.sindy.n_models=3", "algo.network.actor.num_cells=[16]"),
        *("algo.network.critic.num_cells=[16]", f"run_dir={tmp_path}"),
    ]
    run(compose(overrides))
    equations = (tmp_path / "equations.txt").read_text()
    fitted = [line for line in equations.splitlines() if "' = " in line]
    assert len(fitted) == 2 and all("usr_" in line for line in fitted), equations
    assert "sin(" not in equations and "cos(" not in equations  # the task's library is unused
    samplers = custom_components.CountingSampler.instances
    assert samplers and samplers[0].drawn > 0
    assert samplers[0].ball.n_features == 7  # the user's library sized the ball


def test_unknown_group_options_name_the_allowed_ones() -> None:
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as err:
        compose(["env=cartpole"])
    assert "mountaincar" in str(err.value) and "swingup" in str(err.value)
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as err:
        compose(["algo=ppo"])
    assert "sindy_sac" in str(err.value)
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as err:
        compose(["logger=mlflow"])
    assert "tensorboard" in str(err.value)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.ball.scale=-0.1", r"algo.ball.scale=-0.1 is invalid: must be a finite number >= 0"),
        ("algo.ball.ridge=0", r"algo.ball.ridge=0 is invalid: must be a finite number > 0"),
        ("algo.imagined_batch=0", r"algo.imagined_batch=0 is invalid: must be an integer >= 1"),
        ("algo=sac algo.batch_size=-4", r"algo.batch_size=-4 is invalid"),
        ("episodes=0", r"episodes=0 is invalid"),
        ("stop_when_held=0", r"stop_when_held=0 is invalid: must be an integer >= 1"),
        ("held_return=abc", r"held_return='abc' is invalid: must be null or a finite number"),
        ("algo.sac.gamma=1.5", r"algo.sac.gamma=1.5 is invalid: must lie in \(0, 1\]"),
        ("env.name=cartpole", r"env.name='cartpole' is invalid: allowed: mountaincar, acrobot"),
        (
            "env.name=acrobot",
            r"env.name='acrobot' contradicts env='mountaincar'.*conf/paper/mountaincar_oscar.yaml",
        ),
        ("algo.name=sac", r"algo.name='sac' contradicts algo='oscar'"),
        (
            "algo.updates_per_real_step=1",
            r"algo.updates_per_real_step=1 is invalid: must be 0 when algo.model_in_state=true",
        ),
        ("algo.model_env.on_limits=stop", r"algo.model_env.on_limits='stop' is invalid: allowed"),
        (
            "algo.sampler.null_space=project",
            r"null_space='project' is invalid: allowed: keep, drop",
        ),
        ("algo.freeze_model_after=-1", r"algo.freeze_model_after=-1 is invalid: must be an int"),
        ("algo=sindy_sac +algo.ball.scale=0.1", r"algo sindy_sac samples no models"),
        ("algo=sac algo.model_in_state=true", r"algo.model_in_state=True is invalid: needs a"),
        (
            "algo.imagined_steps_per_real_step=0.5",
            r"set exactly one of algo.imagined_steps and algo.imagined_steps_per_real_step",
        ),
    ],
)
def test_bad_values_are_rejected_before_training(override: str, message: str) -> None:
    cfg = compose(override.split())
    with pytest.raises(ConfigError, match=message):
        validate(cfg)


def test_a_library_whose_width_does_not_match_the_env_is_rejected(tmp_path) -> None:
    cfg = compose(
        [
            "+algo.library._target_=torchrl_oscar.library.polynomial_fourier_library",
            "+algo.library.n_inputs=4",
            f"run_dir={tmp_path}",
        ]
    )
    with pytest.raises(ConfigError, match="algo.library takes 4 inputs but env mountaincar has"):
        make_components(cfg, get_task("mountaincar"))
