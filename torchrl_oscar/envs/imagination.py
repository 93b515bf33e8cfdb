"""Imagined batches for a learner: a model env stepped by a policy (Algorithm 2, lines 17–31).

:class:`Imagination` turns an :class:`~torchrl_oscar.envs.OscarModelEnv` (``[K, b]``: K seeds'
``b`` imagined envs) and the policy that acts in it into the batches a learner trains on, one
per imagined step: OSCAR consumes each imagined batch directly; SINDy-SAC (``buffers``) stores
the transitions and samples its batches from the per-seed imagined replay buffers. It also
measures what the rollouts did (mean reward, done, goal and limit fractions, progress).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_oscar.envs.model_env import OscarModelEnv
from torchrl_oscar.envs.replay import REAL_KEYS, batch_per_seed
from torchrl_oscar.tasks import Task

__all__ = ["NEAR_GOAL", "Imagination", "RealRows", "imagined_step_means"]

#: progress (0: the task's rest state, 1: its goal) from which a state counts as near the goal
NEAR_GOAL = 0.75

#: what a stored imagined transition keeps (plus the models, when the networks read them)
_MODEL_KEYS = ("W", ("next", "W"))


def imagined_step_means(
    task: Task, transition: TensorDictBase, with_progress: bool
) -> torch.Tensor:
    """Per seed, this imagined step's mean reward, done, goal and limit-exit fractions (and,
    where the task has a progress measure, the mean progress of the next states and the
    fraction at progress ≥ :data:`NEAR_GOAL`): ``[n_metrics, K]``, on the device."""
    nxt = transition["next", "observation"]
    columns = [
        transition["next", "reward"].float(),
        transition["next", "done"].float(),
        task.terminated(nxt).float(),
        task.out_of_limits(nxt).float(),
    ]
    if with_progress:
        progress = task.progress(nxt).float()
        columns += [progress, (progress >= NEAR_GOAL).float()]
    return torch.stack([c.flatten(1).mean(1) for c in columns])


class RealRows:
    """Real transitions added to each imagined batch (``algo.real_fraction``, a deviation from
    Algorithm 2, whose updates are imagined only): each real row carries the ball centre ``Ŵ``
    as its model, the input the policy acts on in the real environment.

    Args:
        buffers: the K seeds' real replay buffers.
        centers: ``[K, p, d]``, each seed's ball centre (in the models' dtype).
        n: real rows per seed and update.
    """

    def __init__(self, buffers: Sequence, centers: torch.Tensor, n: int) -> None:
        self.buffers, self.centers, self.n = list(buffers), centers, int(n)

    def mixed_into(self, transition: TensorDictBase, stepping: Sequence[bool]) -> TensorDictBase:
        """``transition`` ``[K, b]`` with ``n`` real rows per seed appended (``stepping``: the
        seeds that update; the others borrow rows, their update is masked out)."""
        rows = batch_per_seed(self.buffers, stepping, self.n)
        model = self.centers.unsqueeze(1).expand(-1, self.n, -1, -1).to(rows.device)
        rows.set("W", model)
        rows.set(("next", "W"), model)
        keys = ["observation", "W", "action", ("next", "observation"), ("next", "W")]
        keys += [("next", "reward"), ("next", "terminated")]
        imagined = transition.select(*keys)
        rows = rows.select(*keys).to(imagined.device)
        reward = ("next", "reward")
        rows.set(reward, rows.get(reward).to(imagined.get(reward).dtype))
        return torch.cat([imagined, rows], dim=1)  # [K, b + n]


class Imagination:
    """The imagined batches of one Dyna phase, for K seeds at once.

    Args:
        env: the ``[K, b]`` model env.
        policy: acts on the env's tensordicts (sampled, ``ExplorationType.RANDOM``).
        buffers: ``None``: each imagined batch is the batch (OSCAR); else one imagined replay
            buffer per seed, filled with every imagined transition, the batches sampled from
            them (SINDy-SAC).
        batch_size: the batch sampled from ``buffers``.
        with_models: store the models ``W`` with the transitions (networks on ``s ‖ W``).
        real: real rows to mix into every batch (:class:`RealRows`), or ``None``.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from torchrl_oscar import ConfidenceBall, ModelSampler, OscarModelEnv, get_task
        >>> from torchrl_oscar.envs import TensorStartStates
        >>> ball = ConfidenceBall(n_features=28, n_states=2)
        >>> ball.update(torch.randn(100, 28), torch.randn(100, 2) * 0.01)
        >>> env = OscarModelEnv(get_task("mountaincar"), ModelSampler(ball, scale=0.1, seed=0),
        ...                     TensorStartStates(torch.tensor([[-0.5, 0.0]])), batch_size=4)
        >>> imagination = Imagination(env, RandomPolicy(env.action_spec))
        >>> [tuple(batch["next", "W"].shape) for batch, _ in imagination.batches([3])]
        [(4, 2, 28), (4, 2, 28), (4, 2, 28)]
        >>> imagination.metrics[0]["imagined/steps"]
        3.0

        In a loop, each batch goes to a learner: ``for batch, active in
        imagination.batches(n_steps): learner.update(batch, active=active)``.
    """

    def __init__(
        self,
        env: OscarModelEnv,
        policy: TensorDictModuleBase,
        *,
        buffers: Sequence | None = None,
        batch_size: int | None = None,
        with_models: bool = True,
        real: RealRows | None = None,
    ) -> None:
        if buffers is not None and batch_size is None:
            raise ValueError("a batch_size is needed to sample from the imagined buffers")
        self.env, self.policy, self.real = env, policy, real
        self.buffers = None if buffers is None else list(buffers)
        self.batch_size = batch_size
        self.stored = list(REAL_KEYS) + (list(_MODEL_KEYS) if with_models else [])
        task = env.task
        self.names = ["mean_reward", "done_fraction", "goal_fraction", "limit_fraction"]
        if task.progress_fn is not None:
            self.names += ["progress", "near_goal_fraction"]
        #: per seed, the rollout metrics of the last :meth:`batches` (``imagined/*``)
        self.metrics: list[dict[str, float]] = []

    def batches(self, n_steps: Sequence[int]) -> Iterator[tuple[TensorDictBase, torch.Tensor]]:
        """``n_steps[k]`` imagined steps of seed ``k``'s envs (an env without a seed dim is one
        seed); after each step, the batch to train on and which seeds train on it (bool
        ``[K]``, ``None``: all). A seed past its
        count sits the updates out. Which seeds update is decided on the host; the rollout
        metrics stay on the device until the end."""
        env, task = self.env, self.env.task
        device = env.device
        k, total = len(n_steps), max(n_steps, default=0)
        self.metrics = [{} for _ in range(k)]
        if total == 0:
            return
        masks: dict[tuple[bool, ...], torch.Tensor | None] = {}

        def mask_of(flags: tuple[bool, ...]) -> torch.Tensor | None:
            if flags not in masks:
                masks[flags] = None if all(flags) else torch.tensor(flags, device=device)
            return masks[flags]

        sums = torch.zeros(len(self.names), k, device=device)
        td = env.reset()
        for step in range(total):
            stepping = tuple(n > step for n in n_steps)
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                td = self.policy(td)
            transition, td = env.step_and_maybe_reset(td)
            weight = mask_of(stepping)
            seeded = transition if len(env.batch_size) > 1 else transition.unsqueeze(0)
            step_means = imagined_step_means(task, seeded, len(self.names) > 4)
            sums += step_means if weight is None else step_means * weight
            if self.buffers is None:  # OSCAR: the imagined batch is consumed directly
                batch = transition
                if self.real is not None:
                    batch = self.real.mixed_into(transition, stepping)
                yield batch, weight
                continue
            for slot, buffer in enumerate(self.buffers):  # SINDy-SAC: store, then sample
                if stepping[slot]:
                    buffer.extend(transition[slot].select(*self.stored))
            ready = tuple(
                f and len(b) >= self.batch_size for f, b in zip(stepping, self.buffers, strict=True)
            )
            if any(ready):
                batch = batch_per_seed(self.buffers, ready, self.batch_size, self.stored)
                if self.real is not None:
                    batch = self.real.mixed_into(batch, ready)
                yield batch, mask_of(ready)
        means = (sums / torch.tensor(n_steps, device=device).clamp_min(1)).tolist()
        for slot, n in enumerate(n_steps):
            if n:
                metrics = {
                    f"imagined/{name}": m[slot] for name, m in zip(self.names, means, strict=True)
                }
                self.metrics[slot] = {**metrics, "imagined/steps": float(n)}
