"""Training benchmarks: the full OSCAR imagined step against a bare SAC update, and the wall
time of one real MountainCar episode with the paper's config (λ 0.1, b 512, N_m 5000).

Run: ``python benchmarks/bench_training.py`` (one thread; prints tables, updates results.json).
The episode timing runs the real training loop for two episodes (a few minutes).
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _common import print_table, record, save_records, set_threads

warnings.filterwarnings("ignore", category=DeprecationWarning)

from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402

from torchrl_oscar import get_task  # noqa: E402
from torchrl_oscar.results import read_run  # noqa: E402
from torchrl_oscar.training import compose, run  # noqa: E402
from torchrl_oscar.training.factories import REAL_KEYS, make_components  # noqa: E402

STEPS = 60


def _components():
    cfg = compose(["env=mountaincar", "algo=oscar"])
    c = make_components(cfg, get_task("mountaincar"))
    data = c.env.rollout(999, break_when_any_done=False)
    c.real_buffer.extend(data.select(*REAL_KEYS))
    obs, act, nxt = data["observation"], data["action"], data["next", "observation"]
    c.sindy.fit(obs, act, nxt)
    c.ball.update(c.library(torch.cat([obs, act], -1).double()), c.sindy.predict(obs, act))
    return c


def bench_step_ratio(threads: int) -> list[dict]:
    c = _components()
    td = c.model_env.reset()

    def full_step():
        nonlocal td
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = c.policy(td)
        transition, td = c.model_env.step_and_maybe_reset(td)
        c.learner.update(transition)

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = c.model_env.step(c.policy(c.model_env.reset()))

    def bare_update():
        c.learner.update(batch)

    rows, timings = [], {}
    for _ in range(3):  # interleave rounds so drift hits both equally
        for name, fn in (("bare SACLoss update", bare_update), ("full OSCAR step", full_step)):
            fn()
            start = time.perf_counter()
            for _ in range(STEPS):
                fn()
            timings.setdefault(name, []).append((time.perf_counter() - start) / STEPS)
    bare, full = min(timings["bare SACLoss update"]), min(timings["full OSCAR step"])
    rows = [["bare SACLoss update", bare * 1e3, 1.0], ["full OSCAR step", full * 1e3, full / bare]]
    print_table(
        f"Imagined step at b = 512, MountainCar, paper networks ({threads} thread)",
        ["what", "ms / step", "ratio"],
        rows,
    )
    return [record("oscar_step_over_sac_update_ratio", full / bare, "x", threads)]


def bench_episode(threads: int) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        overrides = ["env=mountaincar", "algo=oscar", "episodes=2", "progress=false"]
        cfg = compose([*overrides, f"run_dir={tmp}", f"threads={threads}", "logger=none"])
        run(cfg)
        _, rows = read_run(tmp)
    second = rows[1]["wall_s"] - rows[0]["wall_s"]
    print_table(
        f"One real MountainCar episode, paper config (λ 0.1, b 512, N_m 5000), {threads} thread",
        ["episode", "env steps", "wall s"],
        [[1, int(rows[0]["length"]), rows[0]["wall_s"]], [2, int(rows[1]["length"]), second]],
    )
    return [record("mountaincar_episode_wall_s", second, "s", threads)]


def main() -> list[dict]:
    threads = set_threads(1)
    records = bench_step_ratio(threads) + bench_episode(threads)
    save_records(records)
    return records


if __name__ == "__main__":
    main()
