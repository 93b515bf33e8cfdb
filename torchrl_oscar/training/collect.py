"""Real episodes of K seeds, stepped side by side with TorchRL collectors (Algorithm 2, line 9).

Model-free SAC learns here too: ``updates_per_real_step`` gradient steps after every real step,
on batches from the real replay buffers, all seeds in one batched update.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from torchrl_oscar.envs.replay import REAL_KEYS, batch_per_seed
from torchrl_oscar.training.diagnostics import PhaseTimer

__all__ = ["RealEpisodes", "make_collector"]


def make_collector(env, policy) -> Collector:
    """A TorchRL ``Collector`` yielding one real step at a time (episodes end on ``done``).

    Single frames let the loop stop exactly at the end of an episode, so every real episode
    is collected with the policy as it was after the previous Dyna phase.
    """
    return Collector(
        env, policy, frames_per_batch=1, total_frames=-1, auto_register_policy_transforms=False
    )


class RealEpisodes:
    """One real episode per seed, on demand, from each seed's real env into its real buffer.

    Args:
        envs: the K seeds' real envs.
        policies: the K seeds' acting policies (used after the warm-up).
        buffers: the K seeds' real replay buffers (every step is stored).
        learner: the K seeds' :class:`~torchrl_oscar.agents.Learner`.
        warmup_episodes: episodes collected with uniformly random actions.
        updates_per_real_step: learner steps after each real step (SAC: 1; model-based: 0).
        batch_size: the real batch of those updates.
    """

    def __init__(
        self,
        envs: Sequence,
        policies: Sequence,
        buffers: Sequence,
        learner,
        *,
        warmup_episodes: int,
        updates_per_real_step: int = 0,
        batch_size: int | None = None,
    ) -> None:
        self.envs, self.buffers, self.learner = list(envs), list(buffers), learner
        self.collectors = [
            {"random": make_collector(env, None), "policy": make_collector(env, policy)}
            for env, policy in zip(self.envs, policies, strict=True)
        ]
        self.iterators = [{k: iter(v) for k, v in one.items()} for one in self.collectors]
        self.warmup_episodes = int(warmup_episodes)
        self.updates, self.batch_size = int(updates_per_real_step), batch_size

    @classmethod
    def of_seeds(cls, seeds: Sequence, learner, algo) -> RealEpisodes:
        """From K seeds' components (their ``env``, ``policy``, ``real_buffer``) and the
        ``algo`` config (``warmup_episodes``, ``updates_per_real_step``, ``batch_size``)."""
        return cls(
            [c.env for c in seeds],
            [c.policy for c in seeds],
            [c.real_buffer for c in seeds],
            learner,
            warmup_episodes=algo.warmup_episodes,
            updates_per_real_step=algo.updates_per_real_step,
            batch_size=algo.get("batch_size"),
        )

    def collect(
        self, slots: Sequence[int], episodes: Sequence[int], env_seeds: Sequence[int], timers
    ) -> list[TensorDictBase]:
        """Episode ``episodes[i]`` of seed ``slots[i]``, its env seeded with ``env_seeds[i]``;
        the seeds step side by side, and a seed whose episode has ended sits out the updates.
        ``timers[i]`` (a :class:`PhaseTimer`) gets the time as ``collect``."""
        frames = {}
        for slot, episode, env_seed in zip(slots, episodes, env_seeds, strict=True):
            kind = "random" if episode < self.warmup_episodes else "policy"
            self.envs[slot].set_seed(env_seed)
            self.collectors[slot][kind].reset()
            frames[slot] = self.iterators[slot][kind]
        steps: dict[int, list] = {slot: [] for slot in slots}
        timer: dict[int, PhaseTimer] = dict(zip(slots, timers, strict=True))
        learns = dict(zip(slots, [e >= self.warmup_episodes for e in episodes], strict=True))
        going = set(slots)
        while going:
            stepping = [slot for slot in slots if slot in going]
            for slot in stepping:
                with timer[slot]("collect"):
                    frame = next(frames[slot]).reshape(-1)
                    self.buffers[slot].extend(frame.select(*REAL_KEYS))
                    steps[slot].append(frame)
                    if bool(frame["next", "done"].any()):
                        going.discard(slot)
            learning = [
                slot
                for slot in stepping
                if self.updates and learns[slot] and len(self.buffers[slot]) >= self.batch_size
            ]
            if learning:
                self._update(learning, timer)
        return [torch.cat(steps[slot]) for slot in slots]

    def _update(self, learning: list[int], timer: dict[int, PhaseTimer]) -> None:
        started = time.perf_counter()
        ready = [slot in learning for slot in range(len(self.buffers))]
        device = self.learner.device
        mask = None if all(ready) else torch.tensor(ready, device=device)
        for _ in range(self.updates):
            batch = batch_per_seed(self.buffers, ready, self.batch_size)
            self.learner.update(batch, active=mask)
        shared = time.perf_counter() - started
        for slot in learning:
            timer[slot].seconds["collect"] += shared

    def shutdown(self) -> None:
        for one in self.collectors:
            for collector in one.values():
                collector.shutdown()
