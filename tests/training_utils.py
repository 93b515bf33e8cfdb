"""Tiny-budget overrides shared by the training tests (real components, small sizes)."""

from __future__ import annotations

from pathlib import Path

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


def tiny(algo: str, env: str, run_dir: Path, *extra: str) -> list[str]:
    """Overrides for a seconds-long run of ``algo`` on ``env`` writing into ``run_dir``."""
    overrides = [f"env={env}", f"algo={algo}", f"run_dir={run_dir}", *TINY]
    if algo != "oscar":  # OSCAR's SAC batch is the imagined batch
        overrides.append("algo.batch_size=16")
    if algo != "sac":
        overrides += TINY_MODEL
    return overrides + list(extra)
