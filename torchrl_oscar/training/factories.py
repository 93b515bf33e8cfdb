"""``make_*`` factories: everything the Dyna loop needs, built from a config and the specs.

Dimensions always come from the environments' specs, never from YAML.
"""

from __future__ import annotations

from collections.abc import Sequence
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
from torchrl_oscar.envs import BallCenterTransform, OscarModelEnv, ReplayBufferStartStates
from torchrl_oscar.envs.replay import REAL_KEYS
from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules import ConfidenceBall, ModelSampler, SINDyBallLearner, SINDyDynamics
from torchrl_oscar.tasks import Task
from torchrl_oscar.training.collect import make_collector
from torchrl_oscar.training.config import ConfigError, model_kind, stacked_sac
from torchrl_oscar.training.systems import (
    check_target,
    episode_steps,
    make_env_factory,
    make_real_envs,
    make_task,
)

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
            Components(task=task, learner=learner, model_env=model_env, slot=slot, model=model, **p)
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
