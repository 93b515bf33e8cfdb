"""Tiny-budget overrides shared by the training tests (real components, small sizes)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from pathlib import Path

import torch

from torchrl_oscar.envs.replay import REAL_KEYS

REPO = Path(__file__).resolve().parents[1]

TINY = [
    "episodes=2",
    "env.max_steps=60",
    "algo.warmup_episodes=1",
    "algo.eval_every=1",
    "algo.eval_episodes=1",
    "progress=false",
    "algo.network.actor.num_cells=[32,32]",
    "algo.network.critic.num_cells=[32,32]",
]
TINY_MODEL = [
    "algo.imagined_steps=6",
    "algo.imagined_steps_per_real_step=null",
    "algo.imagined_batch=8",
    "algo.sindy.n_models=3",
]


def load_script(name: str):
    """``scripts/<name>.py`` loaded as a module (once: registered as ``<name>_script``, so its
    dataclasses and pickles resolve)."""
    module_name = f"{name}_script"
    if module_name not in sys.modules:
        spec = importlib.util.spec_from_file_location(module_name, REPO / "scripts" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
    return sys.modules[module_name]


def tiny(algo: str, env: str, run_dir: Path, *extra: str) -> list[str]:
    """Overrides for a seconds-long run of ``algo`` on ``env`` writing into ``run_dir``."""
    overrides = [f"env={env}", f"algo={algo}", f"run_dir={run_dir}", *TINY]
    if algo != "oscar":  # OSCAR's SAC batch is the imagined batch
        overrides.append("algo.batch_size=16")
    if algo != "sac":
        overrides += TINY_MODEL
    return overrides + list(extra)


def fit_ball_on_a_rollout(components, steps: int = 60):
    """Roll one seed's real env for ``steps`` steps, store the transitions in its real buffer
    and fit its ball on them (a ball to sample models from); returns the rollout."""
    c = components
    episode = c.env.rollout(steps, break_when_any_done=False)
    c.real_buffer.extend(episode.select(*REAL_KEYS))
    features = c.library(torch.cat([episode["observation"], episode["action"]], -1).double())
    c.ball.update(features, episode["next", "observation"].double())
    return episode


def train_cli(*overrides: str, cwd: Path | None = None, **kwargs) -> subprocess.Popen:
    """``python -m torchrl_oscar.train <overrides>`` as a subprocess (stdout, stderr piped)."""
    return subprocess.Popen(
        [sys.executable, "-m", "torchrl_oscar.train", *overrides],
        cwd=cwd or REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def wait_for_rows(run_dir: Path, n: int, process: subprocess.Popen, timeout: float) -> None:
    """Block until ``run_dir/results.csv`` holds more than ``n`` lines (header included)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        path = run_dir / "results.csv"
        if path.is_file() and len(path.read_text().splitlines()) > n:
            return
        assert process.poll() is None, process.communicate()
        time.sleep(0.05)
    raise AssertionError(f"no {n} rows within {timeout} s")


def wandb_record(offline_run: Path, keys: list[bytes], timeout_s: float = 60.0) -> bytes:
    """The run's ``.wandb`` records once they hold ``keys``. W&B's service process writes them
    after ``finish()`` has returned (under load the file can still be its bare header), so
    this waits for them rather than reading once; what is missing after the timeout fails."""
    deadline = time.monotonic() + timeout_s
    while True:
        record = b"".join(p.read_bytes() for p in offline_run.rglob("*.wandb"))
        if all(key in record for key in keys) or time.monotonic() > deadline:
            return record
        time.sleep(0.5)
