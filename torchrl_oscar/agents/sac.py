"""SAC for K seeds at once: K actors and 2K critics stacked, one update for all of them.

The loss is TorchRL's ``SACLoss`` (v2: clipped double-Q with target critics, no value net,
tuned or fixed α, ``TD(0)`` targets), evaluated for all seeds in one pass: every network layer
is one batched matmul over the seeds (:class:`~torchrl_oscar.agents.ensemble.StackedMLP`) and
each seed has its own α. ``tests/test_sac_learner.py`` checks, for K = 1 and K = 3, that the
losses and every gradient equal ``torchrl.objectives.SACLoss``'s on the same parameters, batch
and random numbers. K = 1 is a single-seed run; nothing else trains SAC.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Sequence
from typing import Any, Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torch.distributions.utils import _sum_rightmost
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives.utils import distance_loss

from torchrl_oscar.agents.adam import SeedStackedAdam
from torchrl_oscar.agents.ensemble import StackedMLP
from torchrl_oscar.agents.networks import FlatConcatMLP, GaussianPolicyNet

__all__ = ["PRECISIONS", "Precision", "SACLearner", "SeedLearnerState", "cpu_has_fast_bf16"]

Precision = Literal["fp32", "bf16"]
PRECISIONS: tuple[Precision, ...] = ("fp32", "bf16")


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU runs oneDNN's bfloat16 kernels (AVX-512 or better, e.g. AMX).

    Without them (an AVX2-only CPU) bfloat16 matmuls are emulated: one stacked layer of the
    paper's critics took 19–67× as long as in fp32 on a 2-core AVX2 AMD EPYC
    (``benchmarks/bench_training.py``, ``bf16_over_fp32_layer_time_*``).
    """
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False


#: what :meth:`SACLearner.pop_metrics` reports per seed (means over the updates since the last)
METRICS = ("loss/actor", "loss/qvalue", "loss/alpha", "loss/alpha_value", "loss/entropy")


class _StackedPolicyNet(nn.Module):
    """``inputs [K, ...] -> (loc, scale)``: K policy bodies stacked, the shared log-std head;
    the bodies compute in ``dtype`` (the learner's precision)."""

    def __init__(self, body: StackedMLP, head: nn.Module, dtype: torch.dtype) -> None:
        super().__init__()
        self.body = body
        self.head = head
        self.dtype = dtype

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.body(*inputs, dtype=self.dtype))


def _reinitialised_copy(net: FlatConcatMLP) -> FlatConcatMLP:
    """An independently initialised network of the same architecture (the second critic)."""
    twin = copy.deepcopy(net)
    for layer in twin.modules():
        if layer is not twin and hasattr(layer, "reset_parameters"):
            layer.reset_parameters()
    return twin


class SACLearner:
    """One gradient step of SAC for K seeds on a ``[K, batch]`` tensordict of transitions.

    This is not a trainer: it owns no data and no loop. The Dyna loop calls :meth:`update` on
    imagined batches (OSCAR), on the imagined buffers (SINDy-SAC) or on the real buffers (SAC),
    one per seed, stacked along the leading dim.

    Args:
        actors: one SAC actor (TanhNormal ``ProbabilisticActor`` from
            :func:`~torchrl_oscar.agents.make_actor`) per seed; they keep acting in the real
            environments, their parameters tied to what this learner trains.
        critics: one Q-network per seed; a second, independently initialised copy makes the
            clipped double-Q pair, and target copies start equal to them.
        gamma: discount.
        tau: soft target-update rate (as ``SoftUpdate(tau=...)``).
        actor_lr: actor learning rate.
        critic_lr: critics' learning rate.
        alpha_lr: entropy-coefficient learning rate.
        alpha_init: initial (or fixed) entropy coefficient.
        fixed_alpha: keep α at ``alpha_init`` instead of tuning it to the target entropy.
        loss_function: critic regression loss (``"l2"`` as in the paper's SAC).
        precision: ``"fp32"``, or ``"bf16"``: the networks compute in bfloat16 (on CPUs with
            AMX / AVX-512-bf16 and on GPUs, about twice as fast); parameters, gradients,
            optimiser state, log-probabilities and losses stay fp32.
        compile: ``torch.compile`` the stacked networks and the Adam updates: it fuses
            their layer norms, activations, casts and the optimiser's element-wise passes
            (numbers in ``docs/speed.md``); costs seconds of compilation.
        seeds: the seeds' numbers: seed ``k``'s second critic is initialised under
            ``torch.manual_seed(seeds[k])``, so it does not depend on the other seeds
            (default: drawn from the global RNG in turn).
    """

    def __init__(
        self,
        actors: Sequence[ProbabilisticActor],
        critics: Sequence[ValueOperator],
        *,
        gamma: float = 0.99,
        tau: float = 0.005,
        actor_lr: float = 3e-4,
        critic_lr: float = 1e-3,
        alpha_lr: float = 3e-4,
        alpha_init: float = 1.0,
        fixed_alpha: bool = False,
        loss_function: str = "l2",
        precision: Precision = "fp32",
        seeds: Sequence[int] | None = None,
        compile: bool = False,
    ) -> None:
        if isinstance(actors, nn.Module) or isinstance(critics, nn.Module):
            raise TypeError("SACLearner takes a list of actors and a list of critics, one per seed")
        if not actors or len(actors) != len(critics):
            raise ValueError(
                f"need one critic per actor and at least one seed, got {len(actors)} actors "
                f"and {len(critics)} critics"
            )
        for name, value in (("gamma", gamma), ("tau", tau)):
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name} must lie in (0, 1], got {value}")
        for name, value in (
            ("actor_lr", actor_lr),
            ("critic_lr", critic_lr),
            ("alpha_lr", alpha_lr),
        ):
            if not value > 0.0:
                raise ValueError(f"{name} must be > 0, got {value}")
        if not alpha_init > 0.0:
            raise ValueError(f"alpha_init must be > 0, got {alpha_init}")
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"loss_function must be l2, l1 or smooth_l1, got {loss_function!r}")
        self.n_seeds = k = len(actors)
        self.gamma, self.tau = float(gamma), float(tau)
        self.loss_function = loss_function
        self.precision: Precision = precision
        self.fixed_alpha = bool(fixed_alpha)
        template = actors[0]
        device = next(template.parameters()).device
        if precision == "bf16" and device.type == "cpu" and not cpu_has_fast_bf16():
            warnings.warn(
                "precision='bf16' on a CPU without fast bfloat16 kernels (it needs AVX-512 or "
                "AMX): the networks' matmuls are emulated and run tens of times slower than "
                "fp32; use precision='fp32' here",
                stacklevel=2,
            )
        policy_nets = [a.module[0].module for a in actors]
        if not all(isinstance(n, GaussianPolicyNet) for n in policy_nets):
            raise TypeError("SACLearner needs actors built by torchrl_oscar.agents.make_actor")
        self.actor_in_keys = list(template.module[0].in_keys)
        self.critic_in_keys = list(critics[0].in_keys)
        if self.critic_in_keys[-1] != "action" or self.critic_in_keys[:-1] != self.actor_in_keys:
            raise ValueError(
                f"the critics read {self.critic_in_keys}; they must read the actor's "
                f"{self.actor_in_keys} and then 'action'"
            )
        dist = template.module[-1]
        self._dist_class = dist.distribution_class
        self._dist_kwargs = dict(dist.distribution_kwargs)
        self.action_spec = template.spec["action"]
        self.target_entropy = -float(math.prod(self.action_spec.shape[-1:]))

        self.actor = StackedMLP([n.body for n in policy_nets])
        self.actor_head = policy_nets[0].head
        online = []
        for i, critic in enumerate(critics):
            with torch.random.fork_rng(devices=[], enabled=seeds is not None):
                if seeds is not None:
                    torch.manual_seed(int(seeds[i]) + 1)
                online += [critic.module, _reinitialised_copy(critic.module)]
        #: the per-seed networks, tied to the stacks (critic members [2k, 2k + 1]: seed k's pair)
        self.critic_members = online
        self.target_members = [copy.deepcopy(n) for n in online]
        self.critic = StackedMLP(online)
        self.target_critic = StackedMLP(self.target_members)
        for p in self.target_critic.parameters():
            p.requires_grad_(False)
        self.compiled = bool(compile)
        if self.compiled:
            for net in (self.actor, self.critic, self.target_critic):
                net.compile(dynamic=False)
        self.device = device = self.actor.weights[0].device
        self.log_alpha = torch.full(
            (k,), math.log(alpha_init), device=device, requires_grad=not self.fixed_alpha
        )
        self.optimizers = {
            "actor": SeedStackedAdam(list(self.actor.parameters()), lr=actor_lr, compile=compile),
            "critic": SeedStackedAdam(
                list(self.critic.parameters()), lr=critic_lr, compile=compile
            ),
        }
        if not self.fixed_alpha:
            self.optimizers["alpha"] = SeedStackedAdam([self.log_alpha], lr=alpha_lr)
        self._updates = torch.zeros(k, dtype=torch.long, device=device)
        self._metric_sums = torch.zeros(len(METRICS), k, device=device)
        self._metric_counts = torch.zeros(k, device=device)

    # ----------------------------------------------------------------- acting
    def policy(self, in_keys: Sequence[str] | None = None) -> ProbabilisticActor:
        """The K actors as one TorchRL actor on ``[K, ...]`` tensordicts (imagination), reading
        ``in_keys`` (default: the actors' own, e.g. ``["observation", "W_acting"]`` to act on
        ``m′``); it computes with the very tensors this learner trains, in its precision."""
        net = _StackedPolicyNet(self.actor, self.actor_head, self.compute_dtype)
        keys = self.actor_in_keys if in_keys is None else list(in_keys)
        module = TensorDictModule(net, in_keys=keys, out_keys=["loc", "scale"])
        return ProbabilisticActor(
            module,
            in_keys=["loc", "scale"],
            spec=self.action_spec,
            distribution_class=self._dist_class,
            distribution_kwargs=self._dist_kwargs,
            default_interaction_type=InteractionType.RANDOM,
            return_log_prob=False,
        )

    # ------------------------------------------------------------------- loss
    @property
    def compute_dtype(self) -> torch.dtype:
        """The dtype the networks compute in (parameters and optimiser state stay fp32)."""
        return torch.bfloat16 if self.precision == "bf16" else torch.float32

    def _sample(
        self, inputs: list[torch.Tensor], noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised TanhNormal action and its log-probability for standard-normal
        ``noise``, as ``TanhNormal.rsample_and_log_prob`` computes them."""
        loc, scale = self.actor_head(self.actor(*inputs, dtype=self.compute_dtype))
        dist = self._dist_class(loc, scale, **self._dist_kwargs)
        preimage = loc + noise * scale
        transform = dist.transforms[0]
        action = transform(preimage)
        log_prob = dist.base_dist.log_prob(preimage) - _sum_rightmost(
            transform.log_abs_det_jacobian(preimage, action), len(dist.event_shape)
        )
        return action, log_prob

    def _q(self, critic: StackedMLP, inputs: list[torch.Tensor], action: torch.Tensor, **kw):
        """Both critics of every seed: ``[K, 2, *batch]``."""
        k = self.n_seeds
        pair = [x.unsqueeze(1).expand(k, 2, *x.shape[1:]).flatten(0, 1) for x in (*inputs, action)]
        q = critic(*pair, dtype=self.compute_dtype, **kw).squeeze(-1)
        return q.reshape(k, 2, *q.shape[1:])

    def _noise(self, batch_shape: torch.Size, device: torch.device) -> torch.Tensor:
        """Standard-normal draws, seed by seed in ``SACLoss``'s order (target action, then
        actor action), so K = 1 consumes the global RNG exactly as one ``SACLoss`` call."""
        n_actions = self.action_spec.shape[-1]
        shape = (*batch_shape, n_actions)
        draws = [
            torch.stack([torch.randn(shape, device=device), torch.randn(shape, device=device)])
            for _ in range(self.n_seeds)
        ]
        return torch.stack(draws, dim=1)  # [2, K, *batch, n_actions]

    def losses(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """SAC's losses for every seed, each ``[K]`` (means over the batch), and α, entropy."""
        k = self.n_seeds
        if batch.batch_dims < 2 or batch.batch_size[0] != k:
            raise ValueError(
                f"the batch must be [K={k}, batch...] (one slice per seed), got "
                f"{tuple(batch.batch_size)}"
            )
        inputs = [batch.get(key) for key in self.actor_in_keys]
        next_inputs = [batch.get(("next", key)) for key in self.actor_in_keys]
        reward = batch.get(("next", "reward")).squeeze(-1)
        terminated = batch.get(("next", "terminated")).squeeze(-1)
        shape = (k,) + (1,) * (reward.ndim - 1)
        alpha = self.log_alpha.detach().exp().view(shape)
        noise_next, noise_now = self._noise(batch.batch_size[1:], reward.device)
        with torch.no_grad():
            next_action, next_log_prob = self._sample(next_inputs, noise_next)
            next_q = self._q(self.target_critic, next_inputs, next_action)
            next_value = (next_q - (alpha * next_log_prob).unsqueeze(1)).min(1).values
            target = reward + self.gamma * (~terminated).to(reward.dtype) * next_value
        q = self._q(self.critic, inputs, batch.get("action"))
        loss_q = distance_loss(
            q, target.unsqueeze(1).expand_as(q), loss_function=self.loss_function
        ).sum(1)
        action, log_prob = self._sample(inputs, noise_now)
        q_new = self._q(self.critic, inputs, action, detach=True).min(1).values
        loss_actor = alpha * log_prob - q_new
        log_prob = log_prob.detach()
        loss_alpha = -self.log_alpha.view(shape) * (log_prob + self.target_entropy)
        dims = tuple(range(1, reward.ndim))
        return {
            "loss_actor": loss_actor.mean(dims),
            "loss_qvalue": loss_q.mean(dims),
            "loss_alpha": loss_alpha.mean(dims),
            "alpha": alpha.reshape(k),
            "entropy": -log_prob.mean(dims),
        }

    @torch.no_grad()
    def q_values(self, slot: int, batch: TensorDictBase) -> torch.Tensor:
        """Seed ``slot``'s clipped double-Q ``min(Q1, Q2)(s, a)`` on a batch of its own
        transitions (no seed dim), in fp32: e.g. the real episode, against its Monte-Carlo
        returns (the loop logs both, ``critic/*``)."""
        pair = self.critic_members[2 * slot : 2 * slot + 2]
        inputs = [batch.get(key) for key in self.critic_in_keys]
        return torch.minimum(*(net(*inputs).squeeze(-1) for net in pair))

    # ----------------------------------------------------------------- update
    def update(self, batch: TensorDictBase, active: torch.Tensor | None = None) -> None:
        """One SAC step for every seed in ``active`` (bool ``[K]``, default all), on ``batch``
        ``[K, b]``. A seed outside ``active`` is left exactly as it was: parameters, targets,
        optimiser moments and step count. Nothing is read back to the host; the losses are
        accumulated for :meth:`pop_metrics`."""
        losses = self.losses(batch)
        total = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]
        for optimizer in self.optimizers.values():
            optimizer.zero_grad()
        total.sum().backward()  # each seed's loss reaches only its own parameters
        pairs = None if active is None else active.repeat_interleave(2)
        self.optimizers["actor"].step(active)
        self.optimizers["critic"].step(pairs)
        if "alpha" in self.optimizers:
            self.optimizers["alpha"].step(active)
        self._soft_update(pairs)
        weight = torch.ones_like(self._metric_counts) if active is None else active.float()
        values = torch.stack(
            [losses[key].detach() for key in ("loss_actor", "loss_qvalue", "loss_alpha")]
            + [losses["alpha"], losses["entropy"].detach()]
        )
        self._metric_sums += values * weight
        self._metric_counts += weight
        self._updates += weight.long()

    @torch.no_grad()
    def _soft_update(self, pairs: torch.Tensor | None) -> None:
        """target ← (1 − τ)·target + τ·online (``SoftUpdate``), for the active seeds."""
        targets = list(self.target_critic.parameters())
        online = [p.detach() for p in self.critic.parameters()]
        if pairs is None:
            torch._foreach_lerp_(targets, online, self.tau)
            return
        weight = self.tau * pairs.to(targets[0].dtype)
        for t, o in zip(targets, online, strict=True):
            t.lerp_(o, weight.view(-1, *([1] * (t.ndim - 1))))

    def pop_metrics(self) -> list[dict[str, float]]:
        """Per seed, the mean of each metric over the updates since the last call (one host
        read); a seed without updates gets an empty dict."""
        sums, counts = self._metric_sums.tolist(), self._metric_counts.tolist()
        self._metric_sums.zero_()
        self._metric_counts.zero_()
        return [
            {}
            if counts[s] == 0
            else {name: sums[i][s] / counts[s] for i, name in enumerate(METRICS)}
            for s in range(self.n_seeds)
        ]

    @property
    def updates(self) -> list[int]:
        """SAC updates done so far, per seed."""
        return self._updates.tolist()

    # ------------------------------------------------------------- checkpoints
    def seed(self, k: int) -> SeedLearnerState:
        """Seed ``k``'s slice as a checkpoint component (a single-seed run's learner state)."""
        if not 0 <= k < self.n_seeds:
            raise IndexError(f"seed slot {k} out of range for {self.n_seeds} seeds")
        return SeedLearnerState(self, k)


class SeedLearnerState:
    """One seed's part of a :class:`SACLearner`: ``state_dict`` copies it out,
    ``load_state_dict`` writes it back into the stacks (used by each seed's checkpoint)."""

    def __init__(self, learner: SACLearner, k: int) -> None:
        self.learner = learner
        self.k = k

    def _optimizer_rows(self) -> dict[str, slice]:
        """This seed's rows in each optimiser's stacks (the critics hold two per seed)."""
        one, pair = slice(self.k, self.k + 1), slice(2 * self.k, 2 * self.k + 2)
        return {"actor": one, "critic": pair, "alpha": one}

    def _slices(self) -> dict[str, tuple[list[torch.Tensor], slice]]:
        """This seed's rows of every stacked tensor, by checkpoint entry."""
        lrn, rows = self.learner, self._optimizer_rows()
        return {
            "actor": (list(lrn.actor.parameters()), rows["actor"]),
            "critic": (list(lrn.critic.parameters()), rows["critic"]),
            "target_critic": (list(lrn.target_critic.parameters()), rows["critic"]),
            "log_alpha": ([lrn.log_alpha], rows["alpha"]),
        }

    def state_dict(self) -> dict[str, Any]:
        lrn = self.learner
        out: dict[str, Any] = {
            name: [t.detach()[rows].clone() for t in tensors]
            for name, (tensors, rows) in self._slices().items()
        }
        rows = self._optimizer_rows()
        out["optimizers"] = {n: o.seed_state(rows[n]) for n, o in lrn.optimizers.items()}
        out["updates"] = int(lrn._updates[self.k])
        out["precision"] = lrn.precision
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        lrn = self.learner
        with torch.no_grad():
            for name, (tensors, rows) in self._slices().items():
                for dst, src in zip(tensors, state[name], strict=True):
                    dst[rows].copy_(src)
        rows = self._optimizer_rows()
        for name, optimizer in lrn.optimizers.items():
            optimizer.load_seed_state(rows[name], state["optimizers"][name])
        lrn._updates[self.k] = int(state["updates"])
