"""``make_*`` factories: everything the Dyna loop needs, built from a config and the specs.

Dimensions always come from the environments' specs, never from YAML.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor

from torchrl_oscar.agents import (
    Learner,
    LossLearner,
    PerSeedLearners,
    SACLearner,
    loss_optimizers,
    with_in_keys,
)
from torchrl_oscar.envs import (
    BallCenterTransform,
    CompactModels,
    OscarModelEnv,
    ReplayBufferStartStates,
)
from torchrl_oscar.envs.replay import REAL_KEYS
from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules import ConfidenceBall, ModelSampler, SINDyBallLearner, SINDyDynamics
from torchrl_oscar.modules.model_learner import ModelLearner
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
    sampler: ModelSampler | None = None
    model_env: OscarModelEnv | None = None
    imagined_buffer: TensorDictReplayBuffer | None = None
    #: the model learnt from the real data (model-based algorithms): the one owner of its
    #: state (:class:`SINDyBallLearner`: SINDy and the ball), checkpointed through its
    #: ``state_dict`` / ``load_state_dict``, so a model learner of one's own is too
    model: ModelLearner | None = None

    @property
    def library(self) -> FeatureLibrary | None:
        """The model learner's feature library (a view: ``None`` without one)."""
        return getattr(self.model, "library", None)

    @property
    def sindy(self) -> SINDyDynamics | None:
        """The model learner's SINDy model (a view: ``None`` without one)."""
        return getattr(self.model, "sindy", None)

    @property
    def ball(self) -> ConfidenceBall | None:
        """The model learner's confidence ball (a view: ``None`` without one)."""
        return getattr(self.model, "ball", None)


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
    learner = make_learner(cfgs, [p["networks"] for p in parts])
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
        p.pop("networks")
        library, sindy, ball = p.pop("library"), p.pop("sindy"), p.pop("ball")
        model = None
        if sindy is not None:
            model = SINDyBallLearner(
                library,
                sindy,
                ball,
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
    cfgs: Sequence[DictConfig], networks: Sequence[Mapping[str, torch.nn.Module]]
) -> Learner:
    """The K seeds' learner, given each seed's networks by the loss's keyword
    (``networks[k]``, e.g. ``actor_network`` and ``qvalue_network``): the stacked
    :class:`SACLearner` for ``algo/loss=sac`` (the fast path, ``algo.loss.stacked``), else
    one :func:`make_loss_learner` per seed."""
    cfg = cfgs[0]
    if stacked_sac(cfg):
        return SACLearner(
            [nets["actor_network"] for nets in networks],
            [nets["qvalue_network"] for nets in networks],
            precision=str(cfg.get("precision", "fp32")),
            seeds=[int(one.seed) for one in cfgs],
            compile=bool(cfg.get("compile", False)),
            **OmegaConf.to_container(cfg.algo.sac, resolve=True),
        )
    return PerSeedLearners(
        [make_loss_learner(one, nets) for one, nets in zip(cfgs, networks, strict=True)]
    )


def make_loss_learner(cfg: DictConfig, networks: Mapping[str, torch.nn.Module]) -> LossLearner:
    """One seed's TorchRL loss from the ``algo.loss`` node: ``module`` (a partial loss
    ``_target_``, e.g. TorchRL's ``DDPGLossConfig``) called with ``networks`` (the loss's
    network arguments by keyword) and the action spec where it takes one; its optimisers
    (:func:`loss_optimizers` over every parameter group, ``algo.loss.lr``), its target updater
    (``algo.loss.target_updater``, or none) and the policy to act with (the actor, through
    ``algo.loss.exploration`` when given)."""
    node = cfg.algo.loss
    actor = networks["actor_network"]
    spec = _action_spec(actor)
    make = instantiate(node.module)
    takes_spec = "action_spec" in node.module  # SAC-like losses bound their actions with it
    loss = make(**networks, action_spec=spec) if takes_spec else make(**networks)
    named = node.get("loss_class")
    if named is not None and type(loss) is not get_class(named):
        raise ConfigError(
            f"algo.loss.loss_class={named!r}, but algo.loss.module built {type(loss).__name__}"
        )
    policy = actor
    if node.get("exploration") is not None:
        policy = instantiate(node.exploration)(actor, spec)
    updater = None
    if node.get("target_updater") is not None:
        updater = instantiate(node.target_updater)(loss)
    optimizer = torch.optim.Adam  # loss_optimizers' own default, where the node names none
    if node.get("optimizer") is not None:
        optimizer = instantiate(node.optimizer)
    lr = OmegaConf.to_container(node.lr, resolve=True)
    every = node.get("every")
    return LossLearner(
        loss,
        loss_optimizers(loss, lr, optimizer),
        policy=policy,
        target_updater=updater,
        every=OmegaConf.to_container(every, resolve=True) if every is not None else {},
    )


def _action_spec(actor: torch.nn.Module):
    """The action spec an actor acts in (a ``ProbabilisticActor``'s, or the ``TanhModule``
    that ends a deterministic one)."""
    spec = getattr(actor, "spec", None)
    if spec is None and isinstance(actor, torch.nn.Sequential | TensorDictSequential):
        spec = getattr(actor[-1], "spec", None)
    return spec["action"] if spec is not None and "action" in spec else spec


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
            if algo.model_in_state and sampler.deviation_dtype is not None:
                imagined = imagined.append_transform(CompactModels(sampler))  # W as Ŵ + δ
    if algo.model_in_state:
        env = env.append_transform(BallCenterTransform(ball))
        eval_env = eval_env.append_transform(BallCenterTransform(ball))
        train_keys = ["observation", "W"]
    else:
        train_keys = ["observation"]
    acting_keys = _acting_keys(cfg)
    obs_spec, action_spec = env.observation_spec_unbatched, env.action_spec_unbatched
    networks = {  # the loss's network arguments (SAC: actor_network, qvalue_network)
        name: instantiate(node)(obs_spec, action_spec, in_keys=train_keys).to(device)
        for name, node in _network_nodes(cfg).items()
    }
    actor = networks["actor_network"]
    critic = networks.get("qvalue_network", networks.get("value_network"))
    _check_networks_run(env, networks)
    policy = actor
    if acting_keys != train_keys and stacked_sac(cfg):  # the loss learners' come later
        policy = with_in_keys(actor, acting_keys)
    return {
        "env": env,
        "eval_env": eval_env,
        "actor": actor,
        "critic": critic,
        "networks": networks,
        "policy": policy,
        "real_buffer": real_buffer,
        "library": library,
        "sindy": sindy,
        "ball": ball,
        "sampler": sampler,
        "imagined_buffer": imagined,
    }


def _network_nodes(cfg: DictConfig) -> dict[str, DictConfig]:
    """``algo.loss.networks`` (actor first), or SAC's actor and critic from ``algo.network``
    (a config written before the loss named its networks)."""
    nodes = OmegaConf.select(cfg, "algo.loss.networks")
    if nodes is None:
        return {"actor_network": cfg.algo.network.actor, "qvalue_network": cfg.algo.network.critic}
    if "actor_network" not in nodes:
        raise ConfigError(
            f"algo.loss.networks={sorted(nodes)} is invalid: it must name the actor_network"
        )
    return {"actor_network": nodes.actor_network} | {
        name: node for name, node in nodes.items() if name != "actor_network"
    }


def _check_networks_run(env: EnvBase, networks: Mapping[str, torch.nn.Module]) -> None:
    """Run the networks once on a fake tensordict (checks the keys match the specs): the
    actor, then each critic on its action, on a batch of one in eval mode (batch-renorm
    critics take batches, and a check must not move their statistics)."""
    with torch.no_grad():
        td = networks["actor_network"](env.fake_tensordict())
        for name, net in networks.items():
            if name != "actor_network":
                was_training = net.training
                net.eval()
                net(td.unsqueeze(0))
                net.train(was_training)
