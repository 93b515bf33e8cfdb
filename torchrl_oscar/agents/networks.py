"""Actor and critic networks on the (optionally extended) state ``s ‖ vec(W)``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import InteractionType, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.modules import (
    AdditiveGaussianModule,
    BatchRenorm1d,
    ProbabilisticActor,
    TanhModule,
    TanhNormal,
    ValueOperator,
)

__all__ = [
    "BoundedLogStdNormal",
    "FlatConcatMLP",
    "GaussianPolicyNet",
    "make_actor",
    "make_critic",
    "make_deterministic_actor",
    "make_value_critic",
    "with_exploration_noise",
    "with_in_keys",
]


class FlatConcatMLP(nn.Module):
    """An MLP on the concatenation of several inputs, each flattened over its event dims.

    The model ``W`` enters as a ``[..., p, d]`` matrix and is flattened to ``vec(W)``, so the
    network sees the paper's extended state ``s_w = s ‖ vec(W)`` (plus the action for a critic).

    Args:
        event_shapes: per input, the shape of one sample (e.g. ``[(2,), (2, 28), (1,)]``).
        out_features: output width.
        num_cells: hidden widths (the paper: ``(256, 256)``).
        layer_norm: LayerNorm after every hidden linear layer (OSCAR; PQN-style).
        activation: hidden activation class.
        batch_renorm: batch renormalisation (``torchrl.modules.BatchRenorm1d``) after every
            hidden linear layer instead (CrossQ's critics); not with ``layer_norm``.
    """

    def __init__(
        self,
        event_shapes: Sequence[Sequence[int]],
        out_features: int,
        num_cells: Sequence[int] = (256, 256),
        layer_norm: bool = True,
        activation: type[nn.Module] = nn.ReLU,
        *,
        batch_renorm: bool = False,
    ) -> None:
        super().__init__()
        if layer_norm and batch_renorm:
            raise ValueError("layer_norm and batch_renorm are two norms: choose one")
        self.event_dims = [len(shape) for shape in event_shapes]
        in_features = sum(int(torch.Size(shape).numel()) for shape in event_shapes)
        layers: list[nn.Module] = []
        width = in_features
        for cells in num_cells:
            layers.append(nn.Linear(width, int(cells)))
            if layer_norm:
                layers.append(nn.LayerNorm(int(cells)))
            if batch_renorm:
                layers.append(BatchRenorm1d(int(cells)))
            layers.append(activation())
            width = int(cells)
        layers.append(nn.Linear(width, out_features))
        self.net = nn.Sequential(*layers)
        self.in_features = in_features

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(concat_flat(inputs, self.event_dims))


def concat_flat(inputs: Sequence[torch.Tensor], event_dims: Sequence[int]) -> torch.Tensor:
    """The inputs, each flattened over its ``event_dims[i]`` trailing dims, concatenated:
    ``s [..., p]`` and ``W [..., p, d]`` become ``s ‖ vec(W)`` ``[..., p + p·d]``."""
    flat = [
        x.flatten(-k) if k > 1 else (x if k == 1 else x.unsqueeze(-1))
        for x, k in zip(inputs, event_dims, strict=True)
    ]
    return torch.cat(flat, dim=-1)


class BoundedLogStdNormal(nn.Module):
    """Split ``[..., 2k]`` into ``loc`` and ``scale = exp(log σ)``, ``log σ`` squashed to bounds.

    ``log σ = lo + (hi − lo)(tanh(x) + 1)/2`` keeps the log-std in ``[lo, hi]`` (the paper's
    ``[−5, 2]``) smoothly, so gradients never vanish at a hard clamp.
    """

    def __init__(self, log_std_min: float = -5.0, log_std_max: float = 2.0) -> None:
        super().__init__()
        if not log_std_min < log_std_max:
            raise ValueError(f"need log_std_min < log_std_max, got {log_std_min}, {log_std_max}")
        self.log_std_min = float(log_std_min)
        self.log_std_max = float(log_std_max)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = x.chunk(2, dim=-1)
        span = self.log_std_max - self.log_std_min
        log_std = self.log_std_min + 0.5 * span * (torch.tanh(raw) + 1.0)
        return loc, log_std.exp()


class GaussianPolicyNet(nn.Module):
    """``inputs -> (loc, scale)``: a :class:`FlatConcatMLP` and a :class:`BoundedLogStdNormal`."""

    def __init__(self, body: FlatConcatMLP, head: BoundedLogStdNormal) -> None:
        super().__init__()
        self.body = body
        self.head = head

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.body(*inputs))


def _event_shapes(spec: Composite, keys: Sequence[str]) -> list[tuple[int, ...]]:
    shapes = []
    for key in keys:
        if key not in spec.keys(True):
            raise KeyError(f"the observation spec has no entry {key!r}; it has {list(spec.keys())}")
        shapes.append(tuple(spec[key].shape))
    return shapes


def make_actor(
    observation_spec: Composite,
    action_spec: TensorSpec,
    in_keys: Sequence[str] = ("observation", "W"),
    *,
    num_cells: Sequence[int] = (256, 256),
    layer_norm: bool = True,
    log_std_bounds: tuple[float, float] = (-5.0, 2.0),
) -> ProbabilisticActor:
    """A TanhNormal SAC actor on ``in_keys`` (e.g. ``s`` and ``W``), sized from the specs.

    Args:
        observation_spec: an *unbatched* observation spec holding every ``in_keys`` entry.
        action_spec: the unbatched, bounded action spec.
        in_keys: the entries the actor reads; ``("observation",)`` for plain SAC.
        num_cells: hidden widths.
        layer_norm: LayerNorm after hidden layers.
        log_std_bounds: bounds of the policy's log-std.
    """
    shapes = _event_shapes(observation_spec, in_keys)
    n_actions = int(action_spec.shape[-1])
    net = GaussianPolicyNet(
        FlatConcatMLP(shapes, 2 * n_actions, num_cells, layer_norm),
        BoundedLogStdNormal(*log_std_bounds),
    )
    module = TensorDictModule(net, in_keys=list(in_keys), out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        default_interaction_type=InteractionType.RANDOM,
        return_log_prob=False,
    )


def make_critic(
    observation_spec: Composite,
    action_spec: TensorSpec,
    in_keys: Sequence[str] = ("observation", "W"),
    *,
    num_cells: Sequence[int] = (256, 256),
    layer_norm: bool = True,
    batch_renorm: bool = False,
) -> ValueOperator:
    """A Q-network ``Q(in_keys…, a)`` writing ``"state_action_value"``, sized from the specs
    (``batch_renorm``: CrossQ's critic, see :class:`FlatConcatMLP`)."""
    shapes = [*_event_shapes(observation_spec, in_keys), tuple(action_spec.shape)]
    net = FlatConcatMLP(shapes, 1, num_cells, layer_norm, batch_renorm=batch_renorm)
    return ValueOperator(net, in_keys=[*in_keys, "action"])


def make_value_critic(
    observation_spec: Composite,
    action_spec: TensorSpec,
    in_keys: Sequence[str] = ("observation", "W"),
    *,
    num_cells: Sequence[int] = (256, 256),
    layer_norm: bool = True,
) -> ValueOperator:
    """A state-value network ``V(in_keys…)`` writing ``"state_value"`` (IQL's value net),
    sized from the specs; ``action_spec`` is taken for the network factories' common
    signature and unused."""
    net = FlatConcatMLP(_event_shapes(observation_spec, in_keys), 1, num_cells, layer_norm)
    return ValueOperator(net, in_keys=list(in_keys), out_keys=["state_value"])


def with_in_keys(actor: ProbabilisticActor, in_keys: Sequence[str]) -> ProbabilisticActor:
    """The same actor (shared parameters) reading other entries, e.g. ``W_acting`` for ``W``.

    OSCAR acts on ``s ‖ m′`` (a different sampled model) while SAC trains on ``s ‖ m``.
    """
    net = actor.module[0].module  # the TensorDictModule's network
    module = TensorDictModule(net, in_keys=list(in_keys), out_keys=["loc", "scale"])
    dist = actor.module[-1]
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=actor.spec["action"],
        distribution_class=dist.distribution_class,
        distribution_kwargs=dict(dist.distribution_kwargs),
        default_interaction_type=InteractionType.RANDOM,
        return_log_prob=False,
    )


def make_deterministic_actor(
    observation_spec: Composite,
    action_spec: TensorSpec,
    in_keys: Sequence[str] = ("observation", "W"),
    *,
    num_cells: Sequence[int] = (256, 256),
    layer_norm: bool = True,
) -> TensorDictSequential:
    """A deterministic actor ``a = tanh(MLP(in_keys…))`` scaled into the action bounds (TD3,
    DDPG), sized from the specs; the same body as :func:`make_actor`'s."""
    shapes = _event_shapes(observation_spec, in_keys)
    net = FlatConcatMLP(shapes, int(action_spec.shape[-1]), num_cells, layer_norm)
    return TensorDictSequential(
        TensorDictModule(net, in_keys=list(in_keys), out_keys=["action_preimage"]),
        TanhModule(["action_preimage"], ["action"], spec=action_spec),
    )


def with_exploration_noise(
    actor: TensorDictModule | TensorDictSequential, action_spec: TensorSpec, sigma: float
) -> TensorDictSequential:
    """``actor`` followed by Gaussian noise of std ``sigma`` on its action, projected into the
    bounds; the noise is added only under ``ExplorationType.RANDOM`` (collection and
    imagination), not when evaluating the policy's mode (TD3's usual exploration)."""
    if not sigma >= 0.0:
        raise ValueError(f"exploration noise sigma must be >= 0, got {sigma}")
    noise = AdditiveGaussianModule(
        action_spec, sigma_init=float(sigma), sigma_end=float(sigma), annealing_num_steps=1
    )
    return TensorDictSequential(actor, noise)
