"""``make_*`` factories: everything the Dyna loop needs, built from a config and the specs.

Dimensions always come from the environments' specs, never from YAML.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate, TD3Loss

from torchrl_oscar.agents import (
    Learner,
    LossLearner,
    PerSeedLearners,
    SACLearner,
    loss_optimizers,
    with_exploration_noise,
    with_in_keys,
)
from torchrl_oscar.envs import BallCenterTransform, OscarModelEnv, ReplayBufferStartStates, make_env
from torchrl_oscar.envs.replay import REAL_KEYS
from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules import ConfidenceBall, ModelSampler, SINDyBallLearner, SINDyDynamics
from torchrl_oscar.tasks import TASK_NAMES, Task, get_task
from torchrl_oscar.training.collect import make_collector
from torchrl_oscar.training.config import ConfigError, model_kind, stacked_sac

__all__ = [
    "REAL_KEYS",
    "Components",
    "SeedGroup",
    "check_target",
    "episode_steps",
    "make_collector",
    "make_components",
    "make_env_factory",
    "make_learner",
    "make_loss_learner",
    "make_real_envs",
    "make_replay_buffer",
    "make_seed_group",
    "make_task",
]


@dataclass
class Components:
    """The objects one seed's run is made of (see :func:`make_seed_group`).

    ``learner`` and ``model_env`` are shared by the seeds trained in one process: this seed
    is slot ``slot`` of their leading ``[K]`` dim.
    """

    task: Task
    env: EnvBase
    eval_env: EnvBase
    actor: ProbabilisticActor  # trains on s ‖ W (or s)
    policy: ProbabilisticActor  # acts on s ‖ W_acting (or s) in the real envs
    learner: Learner
    real_buffer: TensorDictReplayBuffer
    slot: int = 0
    library: FeatureLibrary | None = None
    sindy: SINDyDynamics | None = None
    ball: ConfidenceBall | None = None
    sampler: ModelSampler | None = None
    model_env: OscarModelEnv | None = None
    imagined_buffer: TensorDictReplayBuffer | None = None
    #: SINDy and the ball, learnt from the real data (model-based algorithms)
    model: SINDyBallLearner | None = None


@dataclass
class SeedGroup:
    """K seeds of one config trained in one process (K = 1: a single-seed run).

    Each seed has its own envs, replay buffers, SINDy model, ball and sampler
    (:attr:`seeds`); the K actors and critics are one :class:`~torchrl_oscar.agents.Learner`
    (the stacked :class:`SACLearner`, or one TorchRL loss per seed), and the imagined batch is
    one ``[K, b]`` model env whose row ``k`` samples from seed ``k``'s ball.
    """

    seeds: list[Components]
    learner: Learner
    imagine_policy: ProbabilisticActor  # the K actors on [K, b] imagined states
    model_env: OscarModelEnv | None = None


def make_replay_buffer(
    capacity: int, batch_size: int | None = None, device: torch.device | str = "cpu"
) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` on a ``LazyTensorStorage`` (sizes itself from the data)
    on ``device``, so SAC's batches are sampled where the networks are."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(int(capacity), device=device), batch_size=batch_size
    )


def make_library(cfg: DictConfig, task: Task) -> FeatureLibrary:
    """The task's library, or ``algo.library`` when given; its width is checked here."""
    spec = OmegaConf.select(cfg, "algo.library")
    library = task.library if spec is None else instantiate(spec)
    width = task.obs_dim + task.action_dim
    if library.n_inputs != width:
        raise ConfigError(
            f"algo.library takes {library.n_inputs} inputs but env {task.name} has "
            f"{task.obs_dim} states + {task.action_dim} actions = {width}"
        )
    return library


def make_components(cfg: DictConfig, task: Task) -> Components:
    """One seed's run (``cfg.seed`` an int): :func:`make_seed_group` with K = 1."""
    return make_seed_group([cfg], task).seeds[0]


def make_seed_group(cfgs: Sequence[DictConfig], task: Task) -> SeedGroup:
    """Build K seeds' envs, model stacks, networks and buffers, one SAC learner for all of
    them and, for model-based algos, one ``[K, b]`` model env. ``cfgs[k]`` is seed ``k``'s
    config (:func:`torchrl_oscar.training.config.seed_configs`); each seed's networks are
    initialised under ``torch.manual_seed(seed)``, as a single-seed run's are."""
    parts = []
    for cfg in cfgs:
        torch.manual_seed(int(cfg.seed))
        parts.append(_seed_parts(cfg, task))
    cfg = cfgs[0]
    algo = cfg.algo
    learner = make_learner(cfgs, [p["actor"] for p in parts], [p["critic"] for p in parts])
    if not stacked_sac(cfg):  # the policies the loss learners act with (TD3: with noise)
        for k, p in enumerate(parts):
            p["policy"] = learner.seed(k).policy(_acting_keys(cfg))
    model_env = None
    if parts[0]["sampler"] is not None:
        model_env = OscarModelEnv(
            task,
            [p["sampler"] for p in parts],
            [ReplayBufferStartStates(p["real_buffer"]) for p in parts],
            batch_size=algo.imagined_batch,
            library=parts[0]["library"],
            resample=algo.model_env.resample,
            acting_model=algo.model_env.acting_model,
            on_limits=algo.model_env.on_limits,
            clamp_physics=algo.model_env.clamp_physics,
            env=parts[0]["env"],  # the action spec (bounds) comes from the real env
            device=cfg.device,
        )
    seeds = []
    for slot, (one, p) in enumerate(zip(cfgs, parts, strict=True)):
        p.pop("critic")  # trained (with its twin and targets) inside the learner
        model = None
        if p["sindy"] is not None:
            model = SINDyBallLearner(
                p["library"],
                p["sindy"],
                p["ball"],
                warmup_episodes=int(one.algo.warmup_episodes),
                freeze_after=one.algo.get("freeze_model_after"),
            )
        seeds.append(
            Components(
                task=task, learner=learner, model_env=model_env, slot=slot, model=model, **p
            )
        )
    return SeedGroup(
        seeds=seeds,
        learner=learner,
        imagine_policy=learner.policy(_acting_keys(cfg)),
        model_env=model_env,
    )


def make_learner(
    cfgs: Sequence[DictConfig],
    actors: Sequence[torch.nn.Module],
    critics: Sequence[torch.nn.Module],
) -> Learner:
    """The K seeds' learner: the stacked :class:`SACLearner` for ``algo/loss=sac`` (the fast
    path, ``algo.loss.stacked``), else one :func:`make_loss_learner` per seed."""
    cfg = cfgs[0]
    if stacked_sac(cfg):
        return SACLearner(
            actors,
            critics,
            precision=str(cfg.get("precision", "fp32")),
            seeds=[int(one.seed) for one in cfgs],
            compile=bool(cfg.get("compile", False)),
            **OmegaConf.to_container(cfg.algo.sac, resolve=True),
        )
    return PerSeedLearners(
        [make_loss_learner(one, a, c) for one, a, c in zip(cfgs, actors, critics, strict=True)]
    )


def make_loss_learner(
    cfg: DictConfig, actor: torch.nn.Module, critic: torch.nn.Module
) -> LossLearner:
    """One seed's TorchRL loss (``algo.loss``: ``sac`` → ``SACLoss``, ``td3`` → ``TD3Loss``)
    with its optimisers and ``SoftUpdate``; γ, τ and the learning rates from ``algo.sac``."""
    sac, loss_cfg = cfg.algo.sac, cfg.algo.loss
    spec = actor.spec["action"] if hasattr(actor, "spec") else None
    lr = {"actor": sac.actor_lr, "qvalue": sac.critic_lr, "alpha": sac.alpha_lr}
    every: dict[str, int] = {}
    if loss_cfg.name == "sac":
        loss = SACLoss(
            actor,
            critic,
            num_qvalue_nets=2,
            loss_function=sac.loss_function,
            alpha_init=sac.alpha_init,
            fixed_alpha=sac.fixed_alpha,
            action_spec=spec,
        )
        policy = actor
    elif loss_cfg.name == "td3":
        spec = actor[-1].spec["action"]
        loss = TD3Loss(
            actor,
            critic,
            action_spec=spec,
            num_qvalue_nets=2,
            policy_noise=float(loss_cfg.policy_noise),
            noise_clip=float(loss_cfg.noise_clip),
            loss_function=sac.loss_function,
        )
        policy = with_exploration_noise(actor, spec, float(loss_cfg.exploration_noise))
        every["loss_actor"] = int(loss_cfg.policy_delay)
    else:
        raise ConfigError(f"algo.loss.name={loss_cfg.name!r} is invalid: allowed: sac, td3")
    loss.make_value_estimator(gamma=float(sac.gamma))
    return LossLearner(
        loss,
        loss_optimizers(loss, lr),
        policy=policy,
        target_updater=SoftUpdate(loss, tau=float(sac.tau)),
        every=every,
    )


def _acting_keys(cfg: DictConfig) -> list[str]:
    return ["observation", "W_acting"] if cfg.algo.model_in_state else ["observation"]


def make_task(cfg: DictConfig) -> Task:
    """The run's task: ``env.task`` instantiated (a ``_target_`` returning a
    :class:`~torchrl_oscar.tasks.Task`, e.g. ``torchrl_oscar.tasks.get_task`` with the paper's
    name, or a function of your own module); a config without ``env.task`` (one saved before
    it existed) gets the paper's ``get_task(env.name)``. The task's name must be ``env.name``,
    which is what ``run.json`` and the results record.

    Raises:
        ConfigError: one line naming the key: an unknown paper task, a ``_target_`` that does
            not import or fails, one that returns no ``Task``, or a name other than ``env.name``.
    """
    name = cfg.env.name
    spec = OmegaConf.select(cfg, "env.task")
    if spec is None or _target(spec) == _GET_TASK:
        asked = name if spec is None else spec.get("name")
        if asked not in TASK_NAMES:
            key = "env.name" if spec is None or asked == name else "env.task.name"
            raise ConfigError(
                f"{key}={asked!r} is invalid: allowed: {', '.join(TASK_NAMES)} (or a task of "
                "your own: env.task._target_=my_module.my_task, docs/own_system.md)"
            )
        if spec is None:
            return get_task(name)
    task = _instantiate_target(spec, "env.task")
    target = _target(spec)
    if not isinstance(task, Task):
        raise ConfigError(
            f"env.task._target_={target!r} is invalid: it returned a {type(task).__name__}, "
            "not a torchrl_oscar.tasks.Task"
        )
    if task.name != name:
        raise ConfigError(
            f"env.name={name!r} is invalid: env.task._target_={target!r} builds the task "
            f"{task.name!r} (the two must agree: run.json records env.name)"
        )
    return task


def make_env_factory(cfg: DictConfig) -> Callable[..., EnvBase]:
    """The run's real-env factory: ``env.make`` instantiated (a ``_target_`` with
    ``_partial_: true``, called as ``make(seed=..., max_steps=..., device=...[, noise=...])``),
    or, without ``env.make``, the paper's ``make_env`` with ``env.name``."""
    spec = OmegaConf.select(cfg, "env.make")
    if spec is None:
        return functools.partial(make_env, cfg.env.name)
    factory = _instantiate_target(spec, "env.make")
    if isinstance(factory, EnvBase) or not callable(factory):
        raise ConfigError(
            f"env.make._target_={_target(spec)!r} is invalid: it must give an env factory "
            f"(add _partial_: true), got a {type(factory).__name__}"
        )
    return factory


def episode_steps(cfg: DictConfig, task: Task) -> int:
    """``env.max_steps``, or the task's ``max_episode_steps`` where the config leaves it null."""
    steps = cfg.env.max_steps if cfg.env.max_steps is not None else task.max_episode_steps
    if steps is None:
        raise ConfigError(
            f"env.max_steps=None is invalid: task {task.name!r} sets no max_episode_steps, so "
            "the env config must set max_steps"
        )
    return int(steps)


def make_real_envs(cfg: DictConfig, task: Task | None = None) -> tuple[EnvBase, EnvBase]:
    """One seed's real env and its evaluation env: the same task with seed + 10000 (and, with
    transition noise, noise seed + 10000), so evaluations never replay training episodes.

    Both come from :func:`make_env_factory`; ``noise`` is passed only where the env config
    has ``env.noise``. Each env is checked against ``task`` (default :func:`make_task`): an
    ``"observation"`` of the task's width and an action of its ``action_dim``."""
    task = make_task(cfg) if task is None else task
    make = make_env_factory(cfg)
    steps = episode_steps(cfg, task)
    noise = OmegaConf.select(cfg, "env.noise")
    eval_noise = noise and {**noise, "seed": None if noise.seed is None else noise.seed + 10_000}
    envs = []
    for offset, one in ((0, noise), (10_000, eval_noise)):
        extra = {} if noise is None else {"noise": one}
        env = make(seed=cfg.seed + offset, max_steps=steps, device=cfg.device, **extra)
        _check_real_env(env, task)
        env.max_steps = steps
        envs.append(env)
    return envs[0], envs[1]


_GET_TASK = "torchrl_oscar.tasks.get_task"


def _target(spec: DictConfig) -> str | None:
    return spec.get("_target_") if isinstance(spec, DictConfig) else None


def check_target(target: object, key: str) -> None:
    """Import the dotted path ``target`` (without calling it); a :class:`ConfigError` naming
    ``key`` in one line where it is no dotted path or does not import."""
    if not isinstance(target, str) or not target:
        raise ConfigError(f"{key}={target!r} is invalid: give a dotted path (my_module.my_fn)")
    parts = target.split(".")
    error: Exception | None = None
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError as exc:
            error = error or exc
            continue
        try:
            for name in parts[cut:]:
                obj = getattr(obj, name)
        except AttributeError as exc:
            error = exc
            break
        return
    reason = f"{type(error).__name__}: {(str(error).splitlines() or [''])[0]}"
    raise ConfigError(f"{key}={target!r} is invalid: cannot import it ({reason})")


def _instantiate_target(spec: DictConfig, key: str) -> object:
    """``instantiate(spec)``; a missing, unimportable or failing ``_target_`` becomes a
    one-line :class:`ConfigError` naming ``key``."""
    target = _target(spec)
    check_target(target, f"{key}._target_")
    try:
        return instantiate(spec)
    except Exception as error:
        cause = error.__cause__ or error
        first = str(cause).splitlines()[0] if str(cause) else ""
        raise ConfigError(
            f"{key}._target_={target!r} is invalid: calling it failed "
            f"({type(cause).__name__}: {first})"
        ) from None


def _check_real_env(env: EnvBase, task: Task) -> None:
    observation = env.observation_spec.get("observation", None)
    if observation is None or tuple(observation.shape[-1:]) != (task.obs_dim,):
        shape = None if observation is None else tuple(observation.shape)
        raise ConfigError(
            f"env.make built an env whose 'observation' has shape {shape}, but task "
            f"{task.name!r} has {task.obs_dim} states ({', '.join(task.observation_names)})"
        )
    if tuple(env.action_spec.shape[-1:]) != (task.action_dim,):
        raise ConfigError(
            f"env.make built an env whose action has shape {tuple(env.action_spec.shape)}, but "
            f"task {task.name!r} has action_dim={task.action_dim}"
        )


def _seed_parts(cfg: DictConfig, task: Task) -> dict:
    """One seed's own objects: envs, buffers, SINDy, ball, sampler, actor, critic, all on
    ``cfg.device`` (SINDy's fits run in numpy and copy their coefficients back)."""
    algo = cfg.algo
    device = torch.device(str(cfg.device))
    env, eval_env = make_real_envs(cfg, task)
    library = sindy = ball = sampler = imagined = None
    real_buffer = make_replay_buffer(algo.real_buffer_size, device=device)
    kind = model_kind(cfg)
    if kind != "none":
        library = make_library(cfg, task).to(device)
        sindy = instantiate(algo.sindy)(library=library, n_states=task.obs_dim, seed=cfg.seed)
        sindy = sindy.to(device)
        ball = ConfidenceBall(library.n_features, task.obs_dim, ridge=algo.ball.ridge).to(device)
        scale = algo.ball.scale if kind == "ensemble" else 0.0  # SINDy-SAC: the centre only
        sampler = instantiate(algo.sampler)(ball, scale=scale, seed=cfg.seed + 1)
        if algo.get("imagined_buffer_size", 0):  # SINDy-SAC; OSCAR only when asked
            imagined = make_replay_buffer(algo.imagined_buffer_size, device=device)
    if algo.model_in_state:
        env = env.append_transform(BallCenterTransform(ball))
        eval_env = eval_env.append_transform(BallCenterTransform(ball))
        train_keys = ["observation", "W"]
    else:
        train_keys = ["observation"]
    acting_keys = _acting_keys(cfg)
    obs_spec, action_spec = env.observation_spec_unbatched, env.action_spec_unbatched
    # the loss may need another actor than SAC's (TD3: deterministic): algo.loss.actor
    actor_cfg = OmegaConf.select(cfg, "algo.loss.actor") or algo.network.actor
    actor = instantiate(actor_cfg)(obs_spec, action_spec, in_keys=train_keys).to(device)
    critic = instantiate(algo.network.critic)(obs_spec, action_spec, in_keys=train_keys)
    critic = critic.to(device)
    _check_networks_run(env, actor, critic)
    policy = actor
    if acting_keys != train_keys and stacked_sac(cfg):  # the loss learners' come later
        policy = with_in_keys(actor, acting_keys)
    return {
        "env": env,
        "eval_env": eval_env,
        "actor": actor,
        "critic": critic,
        "policy": policy,
        "real_buffer": real_buffer,
        "library": library,
        "sindy": sindy,
        "ball": ball,
        "sampler": sampler,
        "imagined_buffer": imagined,
    }


def _check_networks_run(env: EnvBase, actor: ProbabilisticActor, critic: torch.nn.Module) -> None:
    """Run the networks once on a fake tensordict (checks the keys match the specs)."""
    with torch.no_grad():
        td = env.fake_tensordict()
        critic(actor(td))
