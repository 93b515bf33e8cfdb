"""DreamerV3 benchmarks: one update at the reference's batch and what an episode owes.

- ``dreamerv3_update_s_b16x64``: seconds of one update (world model, actor, critic, slow
  critic) of the size1m agent on 16 sequences x 64 real Acrobot steps;
- ``dreamerv3_act_ms_per_step``: milliseconds of one acting step (encoder, RSSM filter, actor)
  in a real Acrobot episode;
- ``dreamerv3_update_over_oscar_sac_update_ratio``: the update against one OSCAR SAC update
  (K = 1, fp32, MountainCar b = 512, the paper's networks: ``_oscar_group.py``, the group
  ``bench_training.py`` times) timed in the same process.

The table also projects, from these two times, what one real episode and the paper's budget
(100 / 200 / 300 episodes of MountainCar / Acrobot / Swing-up at train ratio 256) cost.

Run: ``python benchmarks/bench_dreamer.py`` (one thread; prints a table, updates results.json);
``--device cuda`` on a machine with a GPU (``benchmarks/gpu_check_dreamerv3.sh``).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _common import print_table, record, save_records, set_threads, time_call

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=UserWarning)

from _oscar_group import mountaincar_group, steppers  # noqa: E402  (the ratio's baseline)
from torchrl.envs import ExplorationType, set_exploration_type  # noqa: E402

from torchrl_oscar import get_task  # noqa: E402
from torchrl_oscar.agents.dreamer import REPLAY_KEYS, make_dreamer_v3  # noqa: E402
from torchrl_oscar.envs import make_env  # noqa: E402

BATCH, LENGTH = 16, 64
PAPER_TRAIN_RATIO = 256  # replayed steps per real step (docs/dreamerv3.md)
#: the paper's real-episode budgets and the tasks' episode caps (DESIGN.md §2)
PAPER_BUDGET = {"mountaincar": (100, 999), "acrobot": (200, 500), "swingup": (300, 1000)}


def _acting_episode(agent, env) -> tuple[object, float]:
    """One real episode with the agent's stochastic policy; its data and seconds per step."""
    start = time.perf_counter()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = env.rollout(
            env.max_steps, agent.policy, break_when_any_done=True, auto_cast_to_device=True
        )
    return data, (time.perf_counter() - start) / data.shape[0]


def _updates_owed(steps: int) -> float:
    """Updates a real episode of ``steps`` steps owes at the paper's train ratio."""
    return steps * PAPER_TRAIN_RATIO / (BATCH * LENGTH)


def _oscar_sac_update(device: str):
    """One OSCAR SAC update (K = 1, fp32, MountainCar b = 512), the baseline of the ratio."""
    _, bare_update, _ = steppers(mountaincar_group(1, "fp32", device=device))
    return bare_update


def bench(device: str, threads: int, episodes: int, real_episode: bool) -> list[dict]:
    task = get_task("acrobot")
    agent = make_dreamer_v3(task.obs_dim, task.action_dim, device=device)  # size1m, paper's lr
    env = make_env("acrobot", seed=0)  # the real env stays on the CPU
    env.append_transform(agent.env_transforms())
    replay = agent.replay_buffer(100_000, BATCH, LENGTH)
    torch.manual_seed(0)
    for _ in range(episodes):  # the untrained stochastic policy: real acting data
        data, _ = _acting_episode(agent, env)
        replay.extend(data.select(*REPLAY_KEYS))

    def update() -> None:
        agent.update(replay.sample().reshape(BATCH, LENGTH).to(device))
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    update_s = time_call(update, min_time=0.0, repeats=5)
    act_s = min(_acting_episode(agent, env)[1] for _ in range(2))
    sac_s = time_call(_oscar_sac_update(device), repeats=5)
    if real_episode:  # one real episode end to end: acting, then the updates it owes
        start = time.perf_counter()
        data, _ = _acting_episode(agent, env)
        replay.extend(data.select(*REPLAY_KEYS))
        owed = round(_updates_owed(data.shape[0]))
        for _ in range(owed):
            update()
        print(
            f"  one real Acrobot episode: {data.shape[0]} steps and {owed} updates in "
            f"{time.perf_counter() - start:.1f} s"
        )
    rows = []
    for name, (n_episodes, steps) in PAPER_BUDGET.items():
        owed = _updates_owed(steps)
        episode_s = owed * update_s + steps * act_s
        rows.append([name, steps, owed, episode_s, episode_s * n_episodes / 3600, n_episodes])
    print_table(
        f"DreamerV3 size1m on {device}, {threads} thread(s): update {update_s:.3f} s "
        f"(16 x 64), acting {1e3 * act_s:.2f} ms / step, OSCAR SAC update {1e3 * sac_s:.1f} ms",
        [
            "task",
            "steps / episode (unsolved)",
            "updates owed at ratio 256",
            "s / episode",
            "paper budget h / seed",
            "episodes",
        ],
        rows,
    )
    return [
        record("dreamerv3_update_s_b16x64", update_s, "s", threads),
        record("dreamerv3_act_ms_per_step", 1e3 * act_s, "ms", threads),
        record("dreamerv3_update_over_oscar_sac_update_ratio", update_s / sac_s, "x", threads),
    ]


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--episodes", type=int, default=2, help="real episodes in the replay")
    parser.add_argument(
        "--real-episode",
        action="store_true",
        help="also time one real Acrobot episode with its 125 updates (minutes on a CPU)",
    )
    parser.add_argument("--no-save", action="store_true", help="do not update results.json")
    args = parser.parse_args(argv)
    threads = set_threads(1)
    records = bench(args.device, threads, args.episodes, args.real_episode)
    if not args.no_save:
        save_records(records)
    return records


if __name__ == "__main__":
    main()
