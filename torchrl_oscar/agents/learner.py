"""What the training loops train: the :class:`Learner` protocol and its general implementation.

A learner takes gradient steps on batches of transitions and gives the policy to act with. It
owns no data and no loop: the Dyna loop feeds it imagined batches (OSCAR), batches from the
imagined buffers (SINDy-SAC) or from the real buffers (SAC). Two implementations:

* :class:`~torchrl_oscar.agents.SACLearner`: K seeds of SAC stacked into one update (the fast
  path, bit-equal to ``SACLoss``; the default);
* :class:`LossLearner`: **any** TorchRL loss module (``SACLoss``, ``TD3Loss``, ``REDQLoss``,
  ``CrossQLoss``, a user's own) with its optimisers and target updater, for one seed;
  :class:`PerSeedLearners` puts K of them behind the same K-seed interface (the seeds are
  updated one after another).

Batches carry a leading seed dim ``[K, b]``; ``active`` (bool ``[K]``) says which seeds update.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import LossModule
from torchrl.objectives.utils import TargetNetUpdater

__all__ = [
    "Learner",
    "LossLearner",
    "PerSeedLearners",
    "ReadingKeys",
    "loss_optimizers",
    "loss_parameter_groups",
]


@runtime_checkable
class Learner(Protocol):
    """K seeds' networks and their update rule, as the training loops use them."""

    n_seeds: int
    device: torch.device

    def update(self, batch: TensorDictBase, active: torch.Tensor | None = None) -> None:
        """One gradient step for the ``active`` seeds on ``batch`` ``[K, b]``. The losses
        stay on the device until :meth:`pop_metrics` (no host read per update)."""

    def pop_metrics(self) -> list[dict[str, float]]:
        """Per seed, the mean of each logged loss since the last call."""

    @property
    def updates(self) -> list[int]:
        """Gradient steps so far, per seed."""

    def policy(self, in_keys: Sequence[str] | None = None) -> TensorDictModuleBase:
        """The K seeds' policies as one module on ``[K, ...]`` tensordicts, reading
        ``in_keys`` in place of the networks' own (e.g. ``W_acting`` for ``W``)."""

    def q_values(self, slot: int, batch: TensorDictBase) -> torch.Tensor | None:
        """Seed ``slot``'s critic on its own transitions (no seed dim), or ``None``."""

    def seed(self, k: int) -> Any:
        """Seed ``k``'s state as a checkpoint component (``state_dict``/``load_state_dict``)."""


class ReadingKeys(TensorDictModuleBase):
    """``module`` reading other entries than its own: ``keys`` maps its in-key to the entry
    read instead (OSCAR acts on ``s ‖ m′``, ``{"W": "W_acting"}``, while it trains on ``s ‖ m``).
    The parameters are ``module``'s own."""

    def __init__(self, module: TensorDictModuleBase, keys: Mapping[str, str]) -> None:
        super().__init__()
        self.module = module
        self.keys = dict(keys)
        self.in_keys = [self.keys.get(k, k) for k in module.in_keys]
        self.out_keys = list(module.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        inner = TensorDict(
            {k: tensordict.get(self.keys.get(k, k)) for k in self.module.in_keys},
            batch_size=tensordict.batch_size,
            device=tensordict.device,
        )
        out = self.module(inner)
        for key in self.out_keys:
            tensordict.set(key, out.get(key))
        return tensordict


def loss_parameter_groups(loss: LossModule) -> dict[str, list[torch.Tensor]]:
    """The loss's trainable tensors by group: ``"<name>"`` for each ``<name>_network_params``
    the loss holds (``actor``, ``qvalue``, ``value``, …; its ``target_*`` copies are not
    trained) and ``"alpha"`` for a trainable ``log_alpha*`` (SAC-like losses that tune α).
    Group ``<name>`` is trained by the loss term ``loss_<name>``."""
    groups: dict[str, list[torch.Tensor]] = {}
    for attr, module in loss.named_children():
        if attr.endswith("_network_params") and not attr.startswith("target_"):
            tensors = [p for p in module.parameters() if p.requires_grad]
            if tensors:
                groups[attr.removesuffix("_network_params")] = tensors
    alphas = [
        p
        for name, p in loss.named_parameters(recurse=False)
        if name.startswith("log_alpha") and p.requires_grad
    ]
    if alphas:
        groups["alpha"] = alphas
    return groups


def loss_optimizers(
    loss: LossModule, lr: Mapping[str, float], optimizer: Callable[..., Any] = torch.optim.Adam
) -> dict[str, torch.optim.Optimizer]:
    """One optimiser per parameter group of the loss (:func:`loss_parameter_groups`), keyed by
    the loss term that trains it (``"loss_actor"``, ``"loss_qvalue"``, ``"loss_value"``,
    ``"loss_alpha"``); ``lr`` maps each group name to its learning rate.

    Raises:
        ValueError: a group has no learning rate in ``lr``, or the loss has a trainable
            parameter in no group (named), so that no part of a loss silently never trains.
    """
    groups = loss_parameter_groups(loss)
    missing = sorted(set(groups) - set(lr))
    if missing:
        raise ValueError(
            f"{type(loss).__name__} trains parameter groups {sorted(groups)}; no learning "
            f"rate for {missing} (lr has {sorted(lr)})"
        )
    grouped = {id(t) for tensors in groups.values() for t in tensors}
    orphans = [
        name for name, p in loss.named_parameters() if p.requires_grad and id(p) not in grouped
    ]
    if orphans:
        raise ValueError(
            f"{type(loss).__name__} has trainable parameters that no optimiser would train: "
            f"{', '.join(orphans)} (groups: {sorted(groups)}; see loss_parameter_groups)"
        )
    return {
        f"loss_{name}": optimizer(tensors, lr=float(lr[name])) for name, tensors in groups.items()
    }


#: TorchRL loss outputs -> logged names (as :class:`~torchrl_oscar.agents.SACLearner`'s)
_LOGGED = {"alpha": "loss/alpha_value", "entropy": "loss/entropy"}


class LossLearner:
    """One seed trained by a TorchRL loss module: ``loss(batch)`` → sum of its ``loss_*``
    terms → backward → each term's optimiser steps → the target updater steps.

    Args:
        loss: any ``torchrl.objectives.LossModule`` (its value estimator already made, e.g.
            ``loss.make_value_estimator(gamma=0.99)``).
        optimizers: loss term (``"loss_actor"``, ...) -> the optimiser of what it trains
            (:func:`loss_optimizers`, which refuses a loss whose parameters it would not all
            train). A term without an optimiser (one with no parameters of its own) is logged;
            an optimiser whose term the loss does not compute is refused at the first update.
        policy: the module to act with (it shares the trained parameters), e.g. the actor,
            or the actor followed by exploration noise for TD3.
        target_updater: e.g. ``SoftUpdate(loss, tau=0.005)``; ``None`` without targets.
        every: loss term -> train it every n-th update only (TD3's delayed actor: 2); the
            targets follow the slowest term.

    Examples:
        >>> from torchrl.objectives import SACLoss, SoftUpdate
        >>> from torchrl_oscar.agents import make_actor, make_critic
        >>> from torchrl_oscar import make_env
        >>> env = make_env("mountaincar")
        >>> obs, act = env.observation_spec_unbatched, env.action_spec_unbatched
        >>> actor = make_actor(obs, act, in_keys=["observation"])
        >>> loss = SACLoss(actor, make_critic(obs, act, in_keys=["observation"]),
        ...                action_spec=act)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> learner = LossLearner(loss, loss_optimizers(loss, {"actor": 3e-4, "qvalue": 1e-3,
        ...                       "alpha": 3e-4}), policy=actor,
        ...                       target_updater=SoftUpdate(loss, tau=0.005))
        >>> batch = env.rollout(8)
        >>> learner.update(batch.unsqueeze(0))
        >>> learner.updates, sorted(learner.pop_metrics()[0])[:2]
        ([1], ['loss/actor', 'loss/alpha'])
    """

    n_seeds = 1

    def __init__(
        self,
        loss: LossModule,
        optimizers: Mapping[str, torch.optim.Optimizer],
        *,
        policy: TensorDictModuleBase,
        target_updater: TargetNetUpdater | None = None,
        every: Mapping[str, int] | None = None,
    ) -> None:
        if not isinstance(loss, LossModule):
            raise TypeError(f"LossLearner takes a torchrl LossModule, got {type(loss).__name__}")
        self.loss = loss
        self.optimizers = dict(optimizers)
        self.acting = policy
        self.target_updater = target_updater
        self.every = {k: int(v) for k, v in (every or {}).items()}
        for term, n in self.every.items():
            if n < 1:
                raise ValueError(f"every[{term!r}] must be >= 1, got {n}")
        self._target_every = max(self.every.values(), default=1)
        self.n_updates = 0
        self._sums: dict[str, torch.Tensor] = {}
        self._count = 0
        params = list(loss.parameters())
        self.device = params[0].device if params else torch.device("cpu")

    @property
    def updates(self) -> list[int]:
        return [self.n_updates]

    def update(self, batch: TensorDictBase, active: torch.Tensor | None = None) -> None:
        """One step on ``batch`` (``[1, b]`` or ``[b]``); ``active`` ``[1]`` False skips it."""
        if active is not None and not bool(active.reshape(-1)[0]):
            return
        if batch.batch_dims >= 2 and batch.batch_size[0] == 1:
            batch = batch[0]
        out = self.loss(batch)
        terms = {k: v for k, v in out.items() if k.startswith("loss_")}
        if self.n_updates == 0:
            self._check_terms(terms)
        due = [k for k in terms if self.n_updates % self.every.get(k, 1) == 0]
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        sum(terms[k] for k in due).backward()
        for k in due:
            if k in self.optimizers:
                self.optimizers[k].step()
        self.n_updates += 1
        if self.target_updater is not None and self.n_updates % self._target_every == 0:
            self.target_updater.step()
        for key, value in out.items():
            if key in terms or key in _LOGGED:
                name = _LOGGED.get(key, "loss/" + key.removeprefix("loss_"))
                value = value.detach().float().mean()
                self._sums[name] = self._sums[name] + value if name in self._sums else value
        self._count += 1

    def _check_terms(self, terms: Mapping[str, torch.Tensor]) -> None:
        """Every optimiser's term must be one the loss computes (else its group never steps)."""
        unknown = sorted(set(self.optimizers) - set(terms))
        if unknown:
            raise ValueError(
                f"{type(self.loss).__name__} computes the terms {sorted(terms)}; the optimisers "
                f"of {unknown} would never step (name each optimiser by the term that trains it)"
            )

    def pop_metrics(self) -> list[dict[str, float]]:
        sums, count = self._sums, self._count
        self._sums, self._count = {}, 0
        return [{k: float(v) / count for k, v in sums.items()} if count else {}]

    def policy(self, in_keys: Sequence[str] | None = None) -> TensorDictModuleBase:
        own = list(self.acting.in_keys)
        if in_keys is None or list(in_keys) == own:
            return self.acting
        if len(in_keys) != len(own):
            raise ValueError(f"the policy reads {own}; cannot read {list(in_keys)} instead")
        return ReadingKeys(self.acting, dict(zip(own, in_keys, strict=True)))

    @torch.no_grad()
    def q_values(self, slot: int, batch: TensorDictBase) -> torch.Tensor | None:
        """The smallest of the loss's Q-networks on ``batch``, read under the loss's own
        critic and keys (``qvalue_network``, or DDPG's ``value_network``; its
        ``state_action_value`` key) in eval mode, so that a diagnostic moves no
        normalisation statistics (CrossQ's batch renorm). ``None`` if the loss has no Q(s, a).
        """
        critic = self._q_critic()
        if critic is None:
            return None
        net, params, key = critic
        stacked = [params[i] for i in range(params.shape[0])] if params.batch_dims else [params]
        was_training = net.training
        net.eval()
        try:
            values = []
            for one in stacked:
                with one.to_module(net):
                    values.append(net(batch.select(*net.in_keys).clone()).get(key))
        finally:
            net.train(was_training)
        return torch.stack(values).min(0).values.squeeze(-1)

    def _q_critic(self) -> tuple[torch.nn.Module, TensorDictBase, Any] | None:
        key = self.loss.tensor_keys.state_action_value
        for name in ("qvalue", "value"):
            net = getattr(self.loss, f"{name}_network", None)
            params = getattr(self.loss, f"{name}_network_params", None)
            if net is not None and params is not None and key in net.out_keys:
                return net, params, key
        return None

    def seed(self, k: int) -> LossLearner:
        if k != 0:
            raise IndexError(f"seed slot {k} out of range for 1 seed")
        return self

    def state_dict(self) -> dict[str, Any]:
        return {
            "loss": self.loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        for k, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state["optimizers"][k])
        self.n_updates = int(state["updates"])


class _EachSeed(TensorDictModuleBase):
    """K single-seed policies on a ``[K, ...]`` tensordict: slice ``k`` to policy ``k``."""

    def __init__(self, policies: Sequence[TensorDictModuleBase]) -> None:
        super().__init__()
        self.policies = torch.nn.ModuleList(policies)
        self.in_keys = list(policies[0].in_keys)
        self.out_keys = list(policies[0].out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        parts = [p(tensordict[k].clone(False)) for k, p in enumerate(self.policies)]
        for key in self.out_keys:
            tensordict.set(key, torch.stack([part.get(key) for part in parts]))
        return tensordict


class PerSeedLearners:
    """K single-seed learners (e.g. :class:`LossLearner`) behind the K-seed interface: an
    update steps each active seed in turn on its slice of the ``[K, b]`` batch."""

    def __init__(self, learners: Sequence[LossLearner]) -> None:
        if not learners:
            raise ValueError("PerSeedLearners needs at least one learner")
        self.learners = list(learners)
        self.n_seeds = len(self.learners)
        self.device = self.learners[0].device

    def update(self, batch: TensorDictBase, active: torch.Tensor | None = None) -> None:
        flags = [True] * self.n_seeds if active is None else active.tolist()
        for k, (learner, on) in enumerate(zip(self.learners, flags, strict=True)):
            if on:
                learner.update(batch[k])

    def pop_metrics(self) -> list[dict[str, float]]:
        return [learner.pop_metrics()[0] for learner in self.learners]

    @property
    def updates(self) -> list[int]:
        return [learner.n_updates for learner in self.learners]

    def policy(self, in_keys: Sequence[str] | None = None) -> TensorDictModuleBase:
        if self.n_seeds == 1:
            return self.learners[0].policy(in_keys)
        return _EachSeed([learner.policy(in_keys) for learner in self.learners])

    def q_values(self, slot: int, batch: TensorDictBase) -> torch.Tensor | None:
        return self.learners[slot].q_values(0, batch)

    def seed(self, k: int) -> LossLearner:
        return self.learners[k]
