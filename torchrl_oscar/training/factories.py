"""``make_*`` factories: everything the Dyna loop needs, built from a config and the specs.

Dimensions always come from the environments' specs, never from YAML.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor

from torchrl_oscar.agents import SACLearner, with_in_keys
from torchrl_oscar.envs import BallCenterTransform, OscarModelEnv, ReplayBufferStartStates, make_env
from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules import ConfidenceBall, ModelSampler, SINDyDynamics
from torchrl_oscar.tasks import Task
from torchrl_oscar.training.config import ConfigError, model_kind

__all__ = [
    "Components",
    "SeedGroup",
    "make_collector",
    "make_components",
    "make_replay_buffer",
    "make_seed_group",
]

#: what a real transition keeps in the replay buffer (the model entries are derived)
REAL_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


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
    learner: SACLearner
    real_buffer: TensorDictReplayBuffer
    slot: int = 0
    library: FeatureLibrary | None = None
    sindy: SINDyDynamics | None = None
    ball: ConfidenceBall | None = None
    sampler: ModelSampler | None = None
    model_env: OscarModelEnv | None = None
    imagined_buffer: TensorDictReplayBuffer | None = None


@dataclass
class SeedGroup:
    """K seeds of one config trained in one process (K = 1: a single-seed run).

    Each seed has its own envs, replay buffers, SINDy model, ball and sampler
    (:attr:`seeds`); the K actors and critics are one :class:`SACLearner`, and the imagined
    batch is one ``[K, b]`` model env whose row ``k`` samples from seed ``k``'s ball.
    """

    seeds: list[Components]
    learner: SACLearner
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


def make_collector(env: EnvBase, policy: ProbabilisticActor | None) -> Collector:
    """A TorchRL ``Collector`` yielding one real step at a time (episodes end on ``done``).

    Single frames let the loop stop exactly at the end of an episode, so every real episode
    is collected with the policy as it was after the previous Dyna phase.
    """
    return Collector(
        env, policy, frames_per_batch=1, total_frames=-1, auto_register_policy_transforms=False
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
    sac = OmegaConf.to_container(algo.sac, resolve=True)
    learner = SACLearner(
        [p["actor"] for p in parts],
        [p["critic"] for p in parts],
        precision=str(cfg.get("precision", "fp32")),
        seeds=[int(one.seed) for one in cfgs],
        compile=bool(cfg.get("compile", False)),
        **sac,
    )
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
            device=cfg.device,
        )
    seeds = []
    for slot, p in enumerate(parts):
        p.pop("critic")  # trained (with its twin and targets) inside the learner
        seeds.append(Components(task=task, learner=learner, model_env=model_env, slot=slot, **p))
    return SeedGroup(
        seeds=seeds,
        learner=learner,
        imagine_policy=learner.policy(_acting_keys(cfg)),
        model_env=model_env,
    )


def _acting_keys(cfg: DictConfig) -> list[str]:
    return ["observation", "W_acting"] if cfg.algo.model_in_state else ["observation"]


def make_real_envs(cfg: DictConfig) -> tuple[EnvBase, EnvBase]:
    """One seed's real env and its evaluation env: the same task with seed + 10000 (and, with
    transition noise, noise seed + 10000), so evaluations never replay training episodes."""
    noise = OmegaConf.select(cfg, "env.noise")
    eval_noise = noise and {**noise, "seed": None if noise.seed is None else noise.seed + 10_000}
    return tuple(
        make_env(
            cfg.env.name,
            seed=cfg.seed + offset,
            max_steps=cfg.env.max_steps,
            device=cfg.device,
            noise=one,
        )
        for offset, one in ((0, noise), (10_000, eval_noise))
    )


def _seed_parts(cfg: DictConfig, task: Task) -> dict:
    """One seed's own objects: envs, buffers, SINDy, ball, sampler, actor, critic, all on
    ``cfg.device`` (SINDy's fits run in numpy and copy their coefficients back)."""
    algo = cfg.algo
    device = torch.device(str(cfg.device))
    env, eval_env = make_real_envs(cfg)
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
    actor = instantiate(algo.network.actor)(obs_spec, action_spec, in_keys=train_keys).to(device)
    critic = instantiate(algo.network.critic)(obs_spec, action_spec, in_keys=train_keys)
    critic = critic.to(device)
    _check_networks_run(env, actor, critic)
    policy = with_in_keys(actor, acting_keys) if acting_keys != train_keys else actor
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
