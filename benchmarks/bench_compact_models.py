"""OSCAR with an imagined replay buffer: the models stored whole against ``CompactModels``.

On Acrobot (the paper preset: b = 256 imagined envs, 250 imagined steps a real episode) with a
200 000-row imagined buffer and SINDy-SAC's batch of 256:

- ``compact_models_bytes_per_row_{whole,compact}``: one stored imagined transition (the real
  keys and the model: ``W`` and ``("next", "W")`` in float32, or one float16 deviation from the
  centre and the centre's index), and what 10 seeds × 200 000 rows hold;
- ``compact_models_{extend,sample}_ratio``: extending the buffer with one imagined step and
  sampling one batch, compact over whole (a full 200 000-row buffer);
- ``compact_models_episode_ratio_{whole,compact}_vs_oscar``: a whole training episode (one seed;
  real episode, refit, imagination, updates) with each buffer against today's OSCAR, which
  consumes each imagined batch directly.

Run: ``python benchmarks/bench_compact_models.py [--episodes 3]`` (one thread; prints tables,
updates results.json). Timings are interleaved in this one process; say which CPU gave them.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _common import print_table, record, save_records, set_threads, time_call

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=UserWarning)

from torchrl_oscar.envs import Imagination  # noqa: E402
from torchrl_oscar.results import read_run  # noqa: E402
from torchrl_oscar.tasks import get_task  # noqa: E402
from torchrl_oscar.training import compose, run  # noqa: E402
from torchrl_oscar.training.factories import REAL_KEYS, make_replay_buffer, make_seed_group  # noqa: E402

CAPACITY, SEEDS, BATCH = 200_000, 10, 256
REPLAY = [f"algo.imagined_buffer_size={CAPACITY}", f"+algo.batch_size={BATCH}"]
COMPACT = ["+algo.sampler.deviation_dtype=float16"]


def _filled_buffers(run_dir: Path):
    """A plain and a compact imagined buffer, both filled to capacity with the same imagined
    Acrobot transitions (a ball fitted on one real episode)."""
    cfg = compose(["env=acrobot", "algo=oscar", f"run_dir={run_dir}", *REPLAY, *COMPACT])
    group = make_seed_group([cfg], get_task("acrobot"))
    c = group.seeds[0]
    episode = c.env.rollout(500, break_when_any_done=False)
    c.real_buffer.extend(episode.select(*REAL_KEYS))
    features = c.library(torch.cat([episode["observation"], episode["action"]], -1).double())
    c.ball.update(features, episode["next", "observation"].double())
    stored = Imagination(
        group.model_env, group.imagine_policy, buffers=[c.imagined_buffer], batch_size=BATCH
    ).stored
    whole, compact = make_replay_buffer(CAPACITY), c.imagined_buffer
    env, policy = group.model_env, group.imagine_policy
    td, steps = env.reset(), []
    for _ in range(20):  # 20 distinct imagined steps, repeated to fill the buffers
        td = policy(td)
        transition, td = env.step_and_maybe_reset(td)
        steps.append(transition[0].select(*stored))
    while len(whole) < CAPACITY:
        for step in steps:
            whole.extend(step)
            compact.extend(step)
    return whole, compact, steps[0]


def _cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), which every timing here must be quoted with."""
    info = Path("/proc/cpuinfo")
    lines = info.read_text().splitlines() if info.exists() else []
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    return names[0] if names else "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=3, help="episodes per arm (>= 2)")
    args = parser.parse_args()
    threads = set_threads(1)
    print(f"CPU: {_cpu_name()}, threads: {threads}")
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        whole, compact, step = _filled_buffers(Path(tmp) / "fill")
        n = len(whole)
        per_row = {
            "whole": whole.storage[:n].bytes() / n,
            "compact": compact.storage[:n].bytes() / n,
        }
        assert torch.equal(
            compact.transform(compact.storage[:1000])["W"], whole.storage[:1000]["W"]
        )
        print_table(
            f"Acrobot imagined buffer, bytes ({SEEDS} seeds x {CAPACITY} rows)",
            ["storage", "bytes / row", f"GB, {SEEDS} x {CAPACITY}"],
            [[k, v, v * SEEDS * CAPACITY / 1e9] for k, v in per_row.items()],
        )
        records += [
            record(f"compact_models_bytes_per_row_{k}", v, "B", threads) for k, v in per_row.items()
        ]
        times = {}
        for name, buffer in (("whole", whole), ("compact", compact)):
            times[name, "extend"] = time_call(lambda b=buffer: b.extend(step))
            times[name, "sample"] = time_call(lambda b=buffer: b.sample(BATCH))
        rows = []
        for op in ("extend", "sample"):
            ratio = times["compact", op] / times["whole", op]
            rows.append([op, times["whole", op] * 1e3, times["compact", op] * 1e3, ratio])
            records.append(record(f"compact_models_{op}_ratio", ratio, "x", threads))
        print_table(
            f"one imagined step ({step.batch_size[0]} rows) / one batch ({BATCH})",
            ["op", "whole ms", "compact ms", "compact / whole"],
            rows,
        )
        del whole, compact

        arms = {"oscar": [], "whole": REPLAY, "compact": REPLAY + COMPACT}
        wall = {}
        for name, extra in arms.items():
            run_dir = Path(tmp) / name
            base = ["env=acrobot", "algo=oscar", "seed=0", f"episodes={args.episodes}"]
            run(compose([*base, f"run_dir={run_dir}", "progress=false", *extra]))
            _, rows_ = read_run(run_dir)
            walls = [r["wall_s"] for r in rows_]
            episode_times = [b - a for a, b in itertools.pairwise(walls)]
            wall[name] = sum(episode_times) / len(episode_times)  # past the warm-up episode
        print_table(
            f"one Acrobot training episode, 1 seed (episodes 2-{args.episodes})",
            ["arm", "s / episode", "over oscar"],
            [[k, v, v / wall["oscar"]] for k, v in wall.items()],
        )
        for name in ("whole", "compact"):
            ratio = wall[name] / wall["oscar"]
            records.append(
                record(f"compact_models_episode_ratio_{name}_vs_oscar", ratio, "x", threads)
            )
    save_records(records)


if __name__ == "__main__":
    sys.exit(main())
