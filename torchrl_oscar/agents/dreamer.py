"""DreamerV3 for state observations, assembled from TorchRL's own V3 components.

The paper's third baseline (Appendix D: "the v3 version ... adopting the same configuration the
Authors adopted", η = 4e-5, γ = 0.997). TorchRL 0.15 ships the pieces: the block-GRU RSSM
(:class:`~torchrl.modules.RSSMPriorV3`, :class:`~torchrl.modules.RSSMPosteriorV3`,
:class:`~torchrl.modules.RSSMRolloutV3`, :class:`~torchrl.modules.RSSMStateEstimatorV3`),
:class:`~torchrl.modules.DreamerV3MLP`, symlog two-hot heads, :class:`~torchrl.envs.model_based.
DreamerEnv` for imagination, the V3 losses and the LaProp + AGC optimiser. What the wheel lacks
is written here: the continuous bounded-normal actor head (:class:`BoundedNormalHead`) and the
one function that wires everything with the reference's values (:func:`make_dreamer_v3`).

Several TorchRL V3 classes keep backward-compatible defaults that are not the reference's
(legacy GRU prior, posterior without RMSNorm, unimix 0, DreamerV2's balanced KL, no continuation
loss, detached outputs, backprop-through-dynamics actor, symlog-MSE critic without a slow
critic). :func:`make_dreamer_v3` sets every one of them explicitly from
:class:`DreamerV3Settings`; ``tests/test_dreamer.py`` checks that the assembled objects carry them.

Discounting: the continuation head learns ``(1 − terminated)·(1 − 1/horizon)`` (γ = 0.997 for
horizon 333), and the λ-return multiplies by the predicted continuation, so the value
estimator's own γ is 1 (no second discount).

Action bounds: the agent acts in ``[-1, 1]^action_dim`` (its actor, replay and imagination
env), as the reference does; :meth:`DreamerV3Agent.env_transforms` maps that box onto the real
env's own bounds with TorchRL's :class:`~torchrl.envs.transforms.ActionScaling` (Pendulum's ±2
torque is reached; on a ``[-1, 1]`` env the map is the identity, bit for bit).

Known and accepted: TorchRL's rollout zeroes the carry on an episode's first row and filters the
second observation from it, so in training an episode's first observation is not encoded (the
acting filter does encode it); this touches one step per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.data import (
    Bounded,
    Composite,
    LazyTensorStorage,
    SliceSampler,
    TensorDictReplayBuffer,
    Unbounded,
)
from torchrl.envs import ActionScaling, ClipTransform, Compose, InitTracker, TensorDictPrimer
from torchrl.envs.model_based import DreamerEnv
from torchrl.modules import (
    DreamerV3MLP,
    RSSMPosteriorV3,
    RSSMPriorV3,
    RSSMRolloutV3,
    RSSMStateEstimatorV3,
    SymExpTwoHot,
    WorldModelWrapper,
)
from torchrl.modules.distributions import IndependentNormal
from torchrl.objectives import (
    DreamerV3ActorLoss,
    DreamerV3Loss,
    DreamerV3ModelLoss,
    DreamerV3ValueLoss,
    SoftUpdate,
    symexp,
    symlog,
)
from torchrl.objectives.utils import ValueEstimators
from torchrl.trainers.algorithms import DreamerV3OptimizationStepper, DreamerV3Optimizer

__all__ = ["BoundedNormalHead", "DreamerV3Agent", "DreamerV3Settings", "make_dreamer_v3"]

#: the replay rows' keys the losses read (what a collected batch is reduced to before storing)
REPLAY_KEYS = (
    "action",
    "is_init",
    "state",
    "belief",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


@dataclass(frozen=True)
class DreamerV3Settings:
    """DreamerV3's proprioceptive preset (danijar/dreamerv3 ``size1m``, ``dmc_proprio``) with
    the paper's learning rate. Field names follow the reference's config where one exists.

    Attributes:
        deter: deterministic (block-GRU) state size.
        hidden: width of every MLP and of the RSSM's projections (``units``).
        stoch: number of categorical latents; ``classes`` values each (latent ``stoch·classes``).
        blocks: GRU blocks (``deter`` must be a multiple).
        layers: depth of the encoder, decoder, actor and critic MLPs (reward and continuation
            heads have one layer).
        unimix: uniform mixture of the latent categoricals (prior, posterior and the KL).
        free_nats: the KL is clipped below this, summed over latents.
        dyn_scale, rep_scale: weights of the dynamics and representation KL terms.
        reward_bins: two-hot bins of the reward and value heads.
        imagination_horizon: imagined steps per start state (``imag_length``).
        horizon: the continuation target is ``1 − 1/horizon`` (γ = 0.997 at 333).
        lmbda: λ of the λ-returns (imagined and replayed).
        entropy: actor entropy bonus (``actent``).
        return_norm_rate, return_norm_low, return_norm_high, return_norm_limit: return
            normalisation: EMA rate of the 5th / 95th percentiles, scale ``max(limit, P95 − P5)``.
        slow_critic_rate, slow_critic_regularization: EMA rate of the slow critic and the weight
            of the critic's pull towards it.
        replay_value_scale: weight of the critic loss on replayed sequences (``repval``).
        min_std, max_std: the actor's standard deviation range.
        lr, agc, eps, warmup: the optimiser (LaProp with adaptive gradient clipping; learning
            rate warmed up linearly over ``warmup`` updates).
    """

    deter: int = 512
    hidden: int = 64
    stoch: int = 32
    classes: int = 4
    blocks: int = 8
    layers: int = 3
    unimix: float = 0.01
    free_nats: float = 1.0
    dyn_scale: float = 1.0
    rep_scale: float = 0.1
    reward_bins: int = 255
    imagination_horizon: int = 15
    horizon: float = 333.0
    lmbda: float = 0.95
    entropy: float = 3e-4
    return_norm_rate: float = 0.01
    return_norm_low: float = 0.05
    return_norm_high: float = 0.95
    return_norm_limit: float = 1.0
    slow_critic_rate: float = 0.02
    slow_critic_regularization: float = 1.0
    replay_value_scale: float = 0.3
    min_std: float = 0.1
    max_std: float = 1.0
    lr: float = 4e-5
    agc: float = 0.3
    eps: float = 1e-20
    warmup: int = 1000

    def __post_init__(self) -> None:
        for name in ("deter", "hidden", "stoch", "classes", "blocks", "layers", "reward_bins"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"DreamerV3Settings.{name} must be a positive int, got {value!r}")
        if self.deter % self.blocks:
            raise ValueError(
                f"DreamerV3Settings.deter ({self.deter}) must be a multiple of "
                f"blocks ({self.blocks})"
            )
        if not self.horizon > 1:
            raise ValueError(f"DreamerV3Settings.horizon must be > 1, got {self.horizon!r}")
        if not 0 < self.min_std < self.max_std:
            raise ValueError(
                f"DreamerV3Settings needs 0 < min_std < max_std, got {self.min_std}, {self.max_std}"
            )
        if not 0 <= self.return_norm_low < self.return_norm_high <= 1:
            raise ValueError(
                "DreamerV3Settings needs 0 <= return_norm_low < return_norm_high <= 1, got "
                f"{self.return_norm_low}, {self.return_norm_high}"
            )
        for name in ("lr", "agc", "unimix", "free_nats", "lmbda", "slow_critic_rate"):
            if getattr(self, name) < 0:
                raise ValueError(
                    f"DreamerV3Settings.{name} must be >= 0, got {getattr(self, name)}"
                )

    @property
    def latent(self) -> int:
        """Size of the flattened stochastic state (``stoch · classes``)."""
        return self.stoch * self.classes

    @property
    def continuation_target(self) -> float:
        """What the continuation head learns for a non-terminal step: ``1 − 1/horizon``."""
        return 1.0 - 1.0 / self.horizon


class BoundedNormalHead(nn.Module):
    """The reference's continuous actor (``bounded_normal``): an MLP on ``(belief, state)``, then
    ``loc = tanh(·)`` and ``scale`` in ``[min_std, max_std]`` through a shifted sigmoid.

    Both output layers start at 1 % of DreamerV3's initialisation (``outscale`` 0.01), so the
    first policy is nearly ``N(0, σ≈0.89)`` everywhere. Samples may leave ``[-1, 1]``; the env
    clips them and scales them onto its own bounds (:meth:`DreamerV3Agent.env_transforms`).

    Examples:
        >>> head = BoundedNormalHead(in_features=8, action_dim=1, hidden=16, depth=2)
        >>> loc, scale = head(torch.zeros(3, 4), torch.zeros(3, 4))
        >>> loc.shape, bool((scale >= 0.1).all() and (scale <= 1.0).all())
        (torch.Size([3, 1]), True)
    """

    def __init__(
        self,
        in_features: int,
        action_dim: int,
        *,
        hidden: int,
        depth: int,
        min_std: float = 0.1,
        max_std: float = 1.0,
    ) -> None:
        super().__init__()
        self.trunk = DreamerV3MLP(in_features, None, depth=depth, num_cells=hidden)
        self.mean = nn.Linear(hidden, action_dim)
        self.std = nn.Linear(hidden, action_dim)
        for layer in (self.mean, self.std):  # DreamerV3's init, at outscale 0.01
            nn.init.trunc_normal_(layer.weight, std=0.01 * 1.1368 / hidden**0.5)
            nn.init.zeros_(layer.bias)
        self.min_std, self.max_std = min_std, max_std

    def forward(
        self, belief: torch.Tensor, state: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.trunk(belief, state)
        loc = torch.tanh(self.mean(features))
        spread = self.max_std - self.min_std
        scale = spread * torch.sigmoid(self.std(features) + 2.0) + self.min_std
        return loc, scale


@dataclass
class DreamerV3Agent:
    """Every part of one DreamerV3 agent (:func:`make_dreamer_v3` builds it).

    Attributes:
        settings: what it was built with.
        obs_dim, action_dim: the sizes of the observation and of the action; the agent acts in
            ``[-1, 1]^action_dim``, which :meth:`env_transforms` maps onto the env's bounds.
        world_model: training-time model on ``[B, T]`` replay sequences: symlog → encoder →
            RSSM rollout (posterior and prior) → decoder, reward and continuation heads.
        actor: ``(belief, state) → action`` (bounded normal), used in imagination and acting.
        value: ``(belief, state) → state_value`` (two-hot symexp critic).
        continuation: ``(belief, state) → continuation`` probability (times ``1 − 1/horizon``).
        model_env: the imagination env (:class:`~torchrl.envs.model_based.DreamerEnv`).
        loss: :class:`~torchrl.objectives.DreamerV3Loss` (model, actor, critic, replay critic).
        optimizer: one :class:`~torchrl.trainers.algorithms.DreamerV3Optimizer` over all of it.
        slow_critic: the slow critic's EMA (:class:`~torchrl.objectives.SoftUpdate`).
        stepper: one update = :meth:`update`.
        policy: acting on real observations: encoder → the RSSM filter → actor, carrying
            ``state``, ``belief`` and ``previous_action`` to the next step.
    """

    settings: DreamerV3Settings
    obs_dim: int
    action_dim: int
    world_model: TensorDictSequential
    actor: ProbabilisticTensorDictSequential
    value: TensorDictSequential
    continuation: TensorDictSequential
    model_env: DreamerEnv
    loss: DreamerV3Loss
    optimizer: DreamerV3Optimizer
    slow_critic: SoftUpdate
    stepper: DreamerV3OptimizationStepper
    policy: TensorDictSequential

    def env_transforms(self) -> Compose:
        """What a real env needs before this agent acts in it: ``is_init`` (episode starts),
        the zero carry at every reset, and the action path: the bounded-normal sample is
        clipped to ``[-1, 1]``, then :class:`~torchrl.envs.transforms.ActionScaling` maps it
        affinely onto the env's own ``[low, high]`` (read from the env's action spec when the
        transform is attached; the env then advertises ``[-1, 1]``, so its random actions are
        drawn there too). The replay keeps the sampled, unscaled action: the world model and
        the actor live in ``[-1, 1]`` whatever the env's units.

        Raises (when attached, from TorchRL): ``RuntimeError`` for an env whose action spec is
        not finitely bounded; DreamerV3's bounded-normal actor needs bounds to scale to.

        Examples:
            >>> from torchrl_oscar.envs import make_gym_env
            >>> agent = make_dreamer_v3(3, 1, DreamerV3Settings(deter=16, hidden=8, stoch=4))
            >>> env = make_gym_env("Pendulum-v1", seed=0, max_steps=5)  # torque in [-2, 2]
            >>> env = env.append_transform(agent.env_transforms())
            >>> env.action_spec.space.low, env.action_spec.space.high  # what the agent sees
            (tensor([-1.]), tensor([1.]))
            >>> [t for t in env.transform if isinstance(t, ActionScaling)][0].denormalize(
            ...     torch.tensor([-1.0, 0.5, 1.0]))  # what the env receives
            tensor([-2.,  1.,  2.])
        """
        s = self.settings
        # Compose applies inverse transforms last to first: clip, then scale to the env's box
        return Compose(
            InitTracker(),
            TensorDictPrimer(
                random=False,
                default_value=0.0,
                state=Unbounded(s.latent),
                belief=Unbounded(s.deter),
                previous_action=Unbounded(self.action_dim),
                expand_specs=True,
            ),
            ActionScaling(in_keys_inv=["action"]),
            ClipTransform(in_keys_inv=["action"], low=-1.0, high=1.0),
        )

    def replay_buffer(
        self, capacity: int, batch: int = 16, length: int = 64
    ) -> TensorDictReplayBuffer:
        """Sequences of ``length`` real steps, ``batch`` of them per sample, never crossing an
        episode's end (``sample().reshape(batch, length)``). The stored ``state``/``belief`` (the
        acting filter's) start each sequence's RSSM rollout, hence ``init_key=None``."""
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(capacity),
            sampler=SliceSampler(slice_len=length, end_key=("next", "done"), init_key=None),
            batch_size=batch * length,
        )

    def update(self, sequences: TensorDictBase) -> dict[str, torch.Tensor]:
        """One gradient step of every part on ``[B, T]`` replay sequences; detached losses."""
        return self.stepper.step(None, sequences)

    def state_dict(self) -> dict:
        """Everything a resume needs: the loss module holds every network, the slow critic and
        the return normalisation; the optimiser its moments and step count."""
        return {"loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])


def _module(net, in_keys, out_keys) -> TensorDictModule:
    return TensorDictModule(net, in_keys=in_keys, out_keys=out_keys)


def make_dreamer_v3(
    obs_dim: int,
    action_dim: int,
    settings: DreamerV3Settings | None = None,
    device: torch.device | str = "cpu",
) -> DreamerV3Agent:
    """Build a DreamerV3 agent for ``obs_dim``-dimensional observations (key ``"observation"``)
    and ``action_dim``-dimensional actions, acting in ``[-1, 1]^action_dim`` (a real env's own
    bounds are reached through :meth:`DreamerV3Agent.env_transforms`), its networks and
    imagination env on ``device`` (the real env may stay on the CPU: roll it out with
    ``auto_cast_to_device=True``).

    Examples:
        >>> agent = make_dreamer_v3(2, 1, DreamerV3Settings(deter=16, hidden=8, stoch=4))
        >>> agent.loss.actor_loss.imagination_horizon
        15
    """
    s = settings or DreamerV3Settings()
    if obs_dim < 1 or action_dim < 1:
        raise ValueError(f"obs_dim and action_dim must be >= 1, got {obs_dim}, {action_dim}")
    features = s.latent + s.deter
    prior = RSSMPriorV3(
        action_shape=(action_dim,),
        action_dim=action_dim,
        hidden_dim=s.hidden,
        rnn_hidden_dim=s.deter,
        num_categoricals=s.stoch,
        num_classes=s.classes,
        recurrent_model="block_gru",
        num_blocks=s.blocks,
        num_layers=1,
        prior_num_layers=2,
        unimix=s.unimix,
    )
    posterior = RSSMPosteriorV3(
        hidden_dim=s.hidden,
        num_categoricals=s.stoch,
        num_classes=s.classes,
        rnn_hidden_dim=s.deter,
        obs_embed_dim=s.hidden,
        use_rms_norm=True,
        num_layers=1,
        unimix=s.unimix,
    )
    encoder = DreamerV3MLP(obs_dim, None, depth=s.layers, num_cells=s.hidden)
    decoder = DreamerV3MLP(features, obs_dim, depth=s.layers, num_cells=s.hidden)
    reward_net = DreamerV3MLP(features, s.reward_bins, depth=1, num_cells=s.hidden, outscale=0.0)
    continuation_net = DreamerV3MLP(features, 1, depth=1, num_cells=s.hidden)
    value_net = DreamerV3MLP(
        features, s.reward_bins, depth=s.layers, num_cells=s.hidden, outscale=0.0
    )
    actor_net = BoundedNormalHead(
        features, action_dim, hidden=s.hidden, depth=s.layers, min_std=s.min_std, max_std=s.max_std
    )
    two_hot = SymExpTwoHot(s.reward_bins)

    nxt = lambda key: ("next", key)  # noqa: E731
    rollout = RSSMRolloutV3(  # these exact keys take TorchRL's fast tensor path
        _module(
            prior, ["state", "belief", "action"], [nxt("prior_logits"), nxt("state"), nxt("belief")]
        ),
        _module(
            posterior,
            [nxt("belief"), nxt("encoded_latents")],
            [nxt("posterior_logits"), nxt("state")],
        ),
        reset_key="is_init",
    )
    world_model = TensorDictSequential(
        _module(symlog, [nxt("observation")], [nxt("symlog_obs")]),
        _module(encoder, [nxt("symlog_obs")], [nxt("encoded_latents")]),
        rollout,
        _module(decoder, [nxt("state"), nxt("belief")], [nxt("reco_symlog")]),
        _module(symexp, [nxt("reco_symlog")], [nxt("reco_observation")]),  # the loss symlogs it
        _module(reward_net, [nxt("belief"), nxt("state")], [nxt("reward_logits")]),
        _module(two_hot, [nxt("reward_logits")], [nxt("reward")]),
        _module(continuation_net, [nxt("belief"), nxt("state")], [nxt("continue_pred")]),
    )

    model_env = DreamerEnv(
        WorldModelWrapper(
            TensorDictSequential(
                _module(prior, ["state", "belief", "action"], ["_", "state", "belief"])
            ),
            TensorDictSequential(
                _module(reward_net, ["belief", "state"], ["reward_logits"]),
                _module(two_hot, ["reward_logits"], ["reward"]),
            ),
        ),
        prior_shape=torch.Size([s.latent]),
        belief_shape=torch.Size([s.deter]),
        device=device,
    )
    model_env.observation_spec = Composite(
        state=Unbounded(s.latent, device=device), belief=Unbounded(s.deter, device=device)
    )
    model_env.state_spec = model_env.observation_spec.clone()
    model_env.action_spec = Bounded(-1.0, 1.0, (action_dim,), device=device)
    model_env.reward_spec = Unbounded((1,), device=device)

    continuation = TensorDictSequential(
        _module(continuation_net, ["belief", "state"], ["continue_logits"]),
        _module(nn.Sigmoid(), ["continue_logits"], ["continuation"]),
    )
    actor = ProbabilisticTensorDictSequential(
        _module(actor_net, ["belief", "state"], ["loc", "scale"]),
        ProbabilisticTensorDictModule(
            in_keys=["loc", "scale"],
            out_keys=["action"],
            distribution_class=IndependentNormal,
            return_log_prob=True,
            log_prob_key="action_log_prob",
            default_interaction_type=InteractionType.RANDOM,
        ),
    )
    value = TensorDictSequential(
        _module(value_net, ["belief", "state"], ["state_value_logits"]),
        _module(two_hot, ["state_value_logits"], ["state_value"]),
    )

    model_loss = DreamerV3ModelLoss(
        world_model,
        kl_mode="separate",
        lambda_dynamic=s.dyn_scale,
        lambda_representation=s.rep_scale,
        free_bits=s.free_nats,
        unimix=s.unimix,
        lambda_continue=1.0,
        continue_target_scale=s.continuation_target,
        reco_symlog=True,
        reward_two_hot=True,
        num_reward_bins=s.reward_bins,
        global_average=False,
        detach_output=False,  # the replay critic trains the representation (repval_grad)
    )
    model_loss.set_keys(pixels="observation", reco_pixels="reco_observation")
    actor_loss = DreamerV3ActorLoss(
        actor,
        value,
        model_env,
        continuation_model=continuation,
        imagination_horizon=s.imagination_horizon,
        entropy_bonus=s.entropy,
        use_reinforce=True,
        return_normalization=True,
        return_normalization_rate=s.return_norm_rate,
        return_normalization_quantiles=(s.return_norm_low, s.return_norm_high),
        return_normalization_min_scale=s.return_norm_limit,
    )
    # γ = 1: the continuation (1 − 1/horizon) is the discount; do not discount twice
    actor_loss.make_value_estimator(ValueEstimators.TDLambda, gamma=1.0, lmbda=s.lmbda)
    value_loss = DreamerV3ValueLoss(
        value,
        value_loss="two_hot",
        num_value_bins=s.reward_bins,
        actor_loss=actor_loss,
        slow_critic_regularization=s.slow_critic_regularization,
    )
    slow_critic = SoftUpdate(value_loss, tau=s.slow_critic_rate)
    loss = DreamerV3Loss(
        model_loss,
        actor_loss,
        value_loss,
        replay_value_loss_weight=s.replay_value_scale,
        continuation_horizon=s.horizon,
        lmbda=s.lmbda,
    )
    loss.to(device)  # it holds every network (the policy's and model_env's too) and the buffers
    parameters = list(
        dict.fromkeys([*world_model.parameters(), *actor.parameters(), *value_loss.parameters()])
    )
    optimizer = DreamerV3Optimizer(parameters, lr=s.lr, agc=s.agc, eps=s.eps, warmup_steps=s.warmup)
    stepper = DreamerV3OptimizationStepper(
        loss, optimizer, slow_critic, compile_train_step=False, cudagraph=False
    )
    carry = _module(
        lambda state, belief, action: (state, belief, action),
        ["state", "belief", "action"],
        [nxt("state"), nxt("belief"), nxt("previous_action")],
    )
    policy = TensorDictSequential(
        _module(symlog, ["observation"], ["symlog_obs"]),
        _module(encoder, ["symlog_obs"], ["encoded_latents"]),
        RSSMStateEstimatorV3(prior, posterior),
        actor,
        carry,
    )
    return DreamerV3Agent(
        settings=s,
        obs_dim=obs_dim,
        action_dim=action_dim,
        world_model=world_model,
        actor=actor,
        value=value,
        continuation=continuation,
        model_env=model_env,
        loss=loss,
        optimizer=optimizer,
        slow_critic=slow_critic,
        stepper=stepper,
        policy=policy,
    )
