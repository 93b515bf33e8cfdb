"""Training benchmarks: what one imagined OSCAR step costs per seed, K seeds in one process.

- ``oscar_step_over_sac_update_ratio``: the full imagined step (act, model env, SAC update) over
  the bare SAC update, K = 1, same precision;
- ``per_seed_step_speedup_k10_{fp32,bf16}_vs_k1_fp32``: the full step per seed with K = 10
  seeds batched against one seed in fp32 (MountainCar, b = 512, the paper's networks);
  ``..._compiled_...``: the same with ``compile=true``, also for K = 1 fp32; the bf16 rows only
  where the CPU has fast bf16 kernels;
- ``sac_update_speedup_k1_fp32_vs_torchrl_sacloss``: our K = 1 update against TorchRL's
  ``SACLoss`` + ``SoftUpdate`` + ``torch.optim.Adam`` update on the same batch (the
  implementation before K-seed batching);
- ``mountaincar_episode_per_seed_speedup_k5``: real MountainCar episodes, 5 seeds in one process
  against one seed, same config (``--episode-steps`` imagined steps, default 1000 of the
  paper's 5000, so the script ends in minutes);
- ``bf16_over_fp32_layer_time_{mountaincar_in,acrobot_in,hidden}``: one stacked layer of the
  ten seeds' two critics (a ``[20, b, in] x [20, in, 256]`` ``baddbmm``) in bf16 over fp32.
  Below 1 only where the CPU has fast bf16 kernels (AVX-512 or AMX; the table says which);
  on an AVX2-only CPU bf16 is emulated and every bf16 row of the step table is slow.

Run: ``python benchmarks/bench_training.py`` (one thread; prints tables, updates results.json).
All ratios come from timings interleaved in this one process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from _common import print_table, record, save_records, set_threads, time_call

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=UserWarning)

from _oscar_group import mountaincar_group, steppers  # noqa: E402
from torchrl.objectives import SACLoss, SoftUpdate  # noqa: E402

from torchrl_oscar.agents.sac import cpu_has_fast_bf16  # noqa: E402
from torchrl_oscar.results import read_run  # noqa: E402
from torchrl_oscar.training import compose, run  # noqa: E402

STEPS = 20
# several compiled groups share the stacked networks' compiled ``forward`` here (a training
# process has one): let each keep its own graphs instead of falling back to eager
torch._dynamo.config.recompile_limit = 64


def _fast_bf16(device: str) -> bool:
    """Whether bf16 has fast kernels on ``device`` (any GPU; a CPU only with AMX or AVX-512
    bf16: on AVX2 it is emulated, minutes per case)."""
    return device != "cpu" or cpu_has_fast_bf16()


def _torchrl_update(group, batch):
    """TorchRL's own single-seed SAC update (``SACLoss`` + ``SoftUpdate`` + Adam) on seed 0."""
    c = group.seeds[0]
    critic = group.learner.critic_members[0]
    from torchrl.modules import ValueOperator

    loss = SACLoss(
        actor_network=c.actor,
        qvalue_network=ValueOperator(critic, in_keys=group.learner.critic_in_keys),
        num_qvalue_nets=2,
        loss_function="l2",
        delay_actor=False,
        delay_qvalue=True,
    )
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-4)
    one = batch[0]

    def update():
        out = loss(one.clone())
        total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        updater.step()
        {k: float(v) for k, v in out.items()}  # what the previous learner read per update

    return update


def _time(fns: dict, rounds: int = 3) -> dict[str, float]:
    """Best of ``rounds`` interleaved rounds of ``STEPS`` calls: drift hits every entry."""
    timings: dict[str, list[float]] = {}
    for fn in fns.values():
        for _ in range(3):
            fn()  # warm-up (and compilation)
    for _ in range(rounds):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(STEPS):
                fn()
            timings.setdefault(name, []).append((time.perf_counter() - start) / STEPS)
    return {name: min(ts) for name, ts in timings.items()}


#: (name, rows b, inputs) of the critic layers timed: MountainCar's and Acrobot's first layers
#: (``s ‖ vec(W) ‖ a``: 2 + 56 + 1 = 59, 6 + 330 + 1 = 337 inputs), the hidden 256 × 256
LAYERS = (("mountaincar_in", 512, 59), ("acrobot_in", 256, 337), ("hidden", 512, 256))


def bench_layer_precisions(threads: int, device: str) -> list[dict]:
    """One stacked critic layer of ten seeds (two critics each), bf16 against fp32."""
    rows, records = [], []
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    for name, b, inputs in LAYERS:
        times = {}
        for dtype in (torch.float32, torch.bfloat16):
            g = torch.Generator().manual_seed(0)
            x, w, bias = (
                torch.randn(shape, generator=g).to(device, dtype)
                for shape in ((20, b, inputs), (20, inputs, 256), (20, 1, 256))
            )
            times[dtype] = time_call(
                lambda x=x, w=w, bias=bias: (torch.baddbmm(bias, x, w), sync())
            )
        ratio = times[torch.bfloat16] / times[torch.float32]
        rows.append(
            [name, b, inputs, times[torch.float32] * 1e3, times[torch.bfloat16] * 1e3, ratio]
        )
        records.append(record(f"bf16_over_fp32_layer_time_{name}", ratio, "x", threads))
    fast = _fast_bf16(device)
    capability = torch.backends.cpu.get_cpu_capability() if device == "cpu" else device
    print_table(
        f"One stacked critic layer, 20 members, {threads} thread, {capability}, "
        f"fast bf16 kernels: {'yes' if fast else 'no'}",
        ["layer", "b", "inputs", "fp32 ms", "bf16 ms", "bf16 / fp32"],
        rows,
    )
    return records


#: (precision, K, compiled) of the step table
STEP_CASES = (
    ("fp32", 1, False),
    ("fp32", 1, True),
    ("fp32", 10, False),
    ("fp32", 10, True),
    ("bf16", 10, False),
    ("bf16", 10, True),
    ("bf16", 1, False),
)


def bench_steps(threads: int, device: str) -> list[dict]:
    """The imagined step per seed for every case of :data:`STEP_CASES`; the bf16 cases only
    where bf16 has fast kernels (on an AVX2-only CPU they are emulated: minutes per case, and
    no one would train so)."""
    fast_bf16 = _fast_bf16(device)
    cases = [case for case in STEP_CASES if case[0] == "fp32" or fast_bf16]
    if not fast_bf16:
        print("bf16 rows skipped: this CPU has no fast bfloat16 kernels")
    groups = {
        (precision, k, compiled): mountaincar_group(k, precision, compiled=compiled, device=device)
        for precision, k, compiled in cases
    }
    fns, k_of = {}, {}
    for (precision, k, compiled), group in groups.items():
        full, bare, batch = steppers(group)
        tag = f"K={k} {precision}" + (" compiled" if compiled else "")
        fns[f"{tag} full step"], k_of[f"{tag} full step"] = full, k
        if k == 1:
            fns[f"{tag} bare update"], k_of[f"{tag} bare update"] = bare, k
        if (precision, k) == ("fp32", 1):
            fns["K=1 fp32 TorchRL SACLoss update"] = _torchrl_update(group, batch)
            k_of["K=1 fp32 TorchRL SACLoss update"] = 1
    t = _time(fns)
    base = t["K=1 fp32 full step"]
    rows = [
        [name, k_of[name], t[name] * 1e3, t[name] / k_of[name] * 1e3, base / (t[name] / k_of[name])]
        for name in fns
    ]
    print_table(
        f"Imagined step per seed, MountainCar, b = 512, paper networks, {threads} thread",
        ["what", "K", "ms / call", "ms / seed", "per-seed speed-up vs K=1 fp32 full step"],
        rows,
    )
    per_seed = {name: t[name] / k_of[name] for name in fns}
    torchrl = t["K=1 fp32 TorchRL SACLoss update"]
    ratios = {
        "oscar_step_over_sac_update_ratio": t["K=1 fp32 full step"] / t["K=1 fp32 bare update"],
        "per_seed_step_speedup_k1_fp32_compiled_vs_k1_fp32": (
            base / per_seed["K=1 fp32 compiled full step"]
        ),
        "per_seed_step_speedup_k10_fp32_vs_k1_fp32": base / per_seed["K=10 fp32 full step"],
        "per_seed_step_speedup_k10_fp32_compiled_vs_k1_fp32": (
            base / per_seed["K=10 fp32 compiled full step"]
        ),
        "sac_update_speedup_k1_fp32_vs_torchrl_sacloss": torchrl / t["K=1 fp32 bare update"],
    }
    if fast_bf16:
        ratios |= {
            "oscar_step_over_sac_update_ratio_bf16": (
                t["K=1 bf16 full step"] / t["K=1 bf16 bare update"]
            ),
            "per_seed_step_speedup_k10_bf16_vs_k1_fp32": base / per_seed["K=10 bf16 full step"],
            "per_seed_step_speedup_k10_bf16_compiled_vs_k1_fp32": (
                base / per_seed["K=10 bf16 compiled full step"]
            ),
            "per_seed_step_speedup_k10_bf16_compiled_vs_torchrl_sacloss_update": (
                torchrl / per_seed["K=10 bf16 compiled full step"]
            ),
        }
    return [record(name, value, "x", threads) for name, value in ratios.items()]


def bench_episodes(threads: int, imagined_steps: int, precision: str, device: str) -> list[dict]:
    """Two real episodes (warm-up, then one with imagination) of 1 seed and of 5 seeds."""
    walls = {}
    for seeds in ("[0]", "[0,1,2,3,4]"):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = compose(
                [
                    f"device={device}",
                    "env=mountaincar",
                    "algo=oscar",
                    "episodes=2",
                    "progress=false",
                    "logger=none",
                    f"seed={seeds}",
                    f"run_dir={tmp}",
                    f"threads={threads}",
                    f"precision={precision}",
                    f"algo.imagined_steps={imagined_steps}",
                ]
            )
            start = time.perf_counter()
            run(cfg)
            walls[seeds] = time.perf_counter() - start
            lengths = [int(read_run(p)[1][1]["length"]) for p in sorted(Path(tmp).iterdir())]
        print(f"  seed={seeds}: {walls[seeds]:.1f} s for 2 episodes (lengths {lengths})")
    speedup = walls["[0]"] / (walls["[0,1,2,3,4]"] / 5)
    print_table(
        f"Two real MountainCar episodes (N_m = {imagined_steps}, {precision}), {threads} thread",
        ["seeds in the process", "wall s", "wall s / seed", "per-seed speed-up"],
        [
            [1, walls["[0]"], walls["[0]"], 1.0],
            [5, walls["[0,1,2,3,4]"], walls["[0,1,2,3,4]"] / 5, speedup],
        ],
    )
    return [record(f"mountaincar_episode_per_seed_speedup_k5_{precision}", speedup, "x", threads)]


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episode-steps", type=int, default=1000, help="N_m of the episode benchmark"
    )
    parser.add_argument("--skip-episodes", action="store_true", help="only the per-step tables")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (benchmarks/gpu_check.sh)")
    parser.add_argument("--no-save", action="store_true", help="do not update results.json")
    args = parser.parse_args(argv)
    threads = set_threads(1)
    records = bench_layer_precisions(threads, args.device)
    records += bench_steps(threads, args.device)
    if not args.skip_episodes:
        for precision in ("fp32", "bf16") if _fast_bf16(args.device) else ("fp32",):
            records += bench_episodes(threads, args.episode_steps, precision, args.device)
    if not args.no_save:
        save_records(records)
    return records


if __name__ == "__main__":
    main()
