"""The fitted MountainCar OSCAR seed group the training benchmarks time, and its step callables.

Shared by ``bench_training.py`` (the per-seed step table) and ``bench_dreamer.py`` (its baseline
update), so both time the same thing: K seeds after one random episode each (SINDy fitted, the
ball fed), the paper's networks, b = 512.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_oscar import get_task
from torchrl_oscar.training import compose
from torchrl_oscar.training.config import seed_configs
from torchrl_oscar.training.factories import REAL_KEYS, make_seed_group


def mountaincar_group(k: int, precision: str, *, compiled: bool = False, device: str = "cpu"):
    """K MountainCar seeds after one random episode each: SINDy fitted, ball fed."""
    seeds = ",".join(str(s) for s in range(k))
    cfg = compose(
        [
            f"device={device}",
            "env=mountaincar",
            "algo=oscar",
            f"seed=[{seeds}]",
            f"precision={precision}",
            f"compile={str(compiled).lower()}",
            "run_dir=unused",
        ]
    )
    group = make_seed_group(seed_configs(cfg), get_task("mountaincar"))
    for c in group.seeds:
        data = c.env.rollout(999, break_when_any_done=False)
        c.real_buffer.extend(data.select(*REAL_KEYS))
        obs, act, nxt = data["observation"], data["action"], data["next", "observation"]
        c.sindy.fit(obs, act, nxt)
        c.ball.update(c.library(torch.cat([obs, act], -1).double()), c.sindy.predict(obs, act))
    return group


def steppers(group) -> tuple[Callable[[], None], Callable[[], None], object]:
    """(full imagined step, bare update on a fixed imagined batch, that batch) for a group."""
    state = {"td": group.model_env.reset()}

    def full_step() -> None:
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = group.imagine_policy(state["td"])
        transition, state["td"] = group.model_env.step_and_maybe_reset(td)
        group.learner.update(transition)

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = group.model_env.step(group.imagine_policy(group.model_env.reset()))

    def bare_update() -> None:
        group.learner.update(batch)

    return full_step, bare_update, batch
