"""``make_*`` factories: everything the Dyna loop needs, built from a config and the specs.

Dimensions always come from the environments' specs, never from YAML.
"""

from __future__ import annotations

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
    "make_collector",
    "make_components",
    "make_replay_buffer",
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
    """The objects one run is made of (see :func:`make_components`)."""

    task: Task
    env: EnvBase
    eval_env: EnvBase
    actor: ProbabilisticActor  # trains on s ‖ W (or s)
    policy: ProbabilisticActor  # acts on s ‖ W_acting (or s)
    learner: SACLearner
    real_buffer: TensorDictReplayBuffer
    library: FeatureLibrary | None = None
    sindy: SINDyDynamics | None = None
    ball: ConfidenceBall | None = None
    sampler: ModelSampler | None = None
    model_env: OscarModelEnv | None = None
    imagined_buffer: TensorDictReplayBuffer | None = None


def make_replay_buffer(capacity: int, batch_size: int | None = None) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` on a ``LazyTensorStorage`` (sizes itself from the data)."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(int(capacity)), batch_size=batch_size)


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
    """Build envs, the model stack (for model-based algos), networks, SAC and buffers."""
    algo = cfg.algo
    noise = OmegaConf.select(cfg, "env.noise")  # transition noise; the eval env's seed + 10000
    eval_noise = noise and {**noise, "seed": None if noise.seed is None else noise.seed + 10_000}
    env = make_env(
        task.name, seed=cfg.seed, max_steps=cfg.env.max_steps, device=cfg.device, noise=noise
    )
    eval_env = make_env(
        task.name,
        seed=cfg.seed + 10_000,
        max_steps=cfg.env.max_steps,
        device=cfg.device,
        noise=eval_noise,
    )
    library = sindy = ball = sampler = model_env = imagined = None
    real_buffer = make_replay_buffer(algo.real_buffer_size)
    kind = model_kind(cfg)
    if kind != "none":
        library = make_library(cfg, task)
        sindy = instantiate(algo.sindy)(library=library, n_states=task.obs_dim, seed=cfg.seed)
        ball = ConfidenceBall(library.n_features, task.obs_dim, ridge=algo.ball.ridge)
        scale = algo.ball.scale if kind == "ensemble" else 0.0  # SINDy-SAC: the centre only
        sampler = instantiate(algo.sampler)(ball, scale=scale, seed=cfg.seed + 1)
        model_env = OscarModelEnv(
            task,
            sampler,
            ReplayBufferStartStates(real_buffer),
            batch_size=algo.imagined_batch,
            library=library,
            resample=algo.model_env.resample,
            acting_model=algo.model_env.acting_model,
            on_limits=algo.model_env.on_limits,
            clamp_physics=algo.model_env.clamp_physics,
            device=cfg.device,
        )
        if kind == "center":
            imagined = make_replay_buffer(algo.imagined_buffer_size)
    if algo.model_in_state:
        env = env.append_transform(BallCenterTransform(ball))
        eval_env = eval_env.append_transform(BallCenterTransform(ball))
        train_keys, acting_keys = ["observation", "W"], ["observation", "W_acting"]
    else:
        train_keys = acting_keys = ["observation"]
    obs_spec, action_spec = env.observation_spec_unbatched, env.action_spec_unbatched
    actor = instantiate(algo.network.actor)(obs_spec, action_spec, in_keys=train_keys)
    critic = instantiate(algo.network.critic)(obs_spec, action_spec, in_keys=train_keys)
    _check_networks_run(env, actor, critic)
    policy = with_in_keys(actor, acting_keys) if acting_keys != train_keys else actor
    learner = SACLearner(actor, critic, **OmegaConf.to_container(algo.sac, resolve=True))
    return Components(
        task=task,
        env=env,
        eval_env=eval_env,
        actor=actor,
        policy=policy,
        learner=learner,
        real_buffer=real_buffer,
        library=library,
        sindy=sindy,
        ball=ball,
        sampler=sampler,
        model_env=model_env,
        imagined_buffer=imagined,
    )


def _check_networks_run(env: EnvBase, actor: ProbabilisticActor, critic: torch.nn.Module) -> None:
    """Run the networks once on a fake tensordict (checks the keys match the specs)."""
    with torch.no_grad():
        td = env.fake_tensordict()
        critic(actor(td))
