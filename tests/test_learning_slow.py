"""Slow learning tests (``make test-slow``): OSCAR solves MountainCar within the paper's budget
and keeps the Acrobot goal once it has reached it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_oscar.analysis import load_runs, retention
from torchrl_oscar.results import read_run
from torchrl_oscar.tasks import get_task
from torchrl_oscar.training import compose, run
from torchrl_oscar.training.checkpointing import RunCheckpoint
from torchrl_oscar.training.factories import make_components


@pytest.mark.slow
def test_oscar_reaches_return_90_on_mountaincar(tmp_path, record_property) -> None:
    cfg = compose(
        [
            "env=mountaincar",
            "algo=oscar",
            "seed=0",
            "episodes=100",  # the paper's budget
            "stop_at_return=90",
            "algo.eval_every=1",
            "progress=false",
            "logger=none",
            f"run_dir={tmp_path}",
        ]
    )
    summary = run(cfg)
    _, rows = read_run(tmp_path)
    solved = [int(r["episode"]) for r in rows if max(r["return"], r["eval_return"]) >= 90]
    record_property("episodes_to_return_90", solved[0] if solved else None)
    print(f"OSCAR MountainCar seed 0: returns {summary.returns}")
    assert solved, f"no episode reached 90 within {len(rows)} episodes: {summary.returns}"


def _final_policy_returns(run_dir: Path, episodes: int) -> list[float]:
    """Real returns of a finished run's deterministic policy (its last checkpoint) from
    ``episodes`` start states it was never evaluated on."""
    cfg = OmegaConf.load(run_dir / "config.yaml")
    c = make_components(cfg, get_task(cfg.env.name))
    state: dict = {}
    assert RunCheckpoint(run_dir, c, state, every=1).restore()
    returns = []
    for k in range(episodes):
        c.eval_env.set_seed(900_000 + k)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = c.eval_env.rollout(c.eval_env.max_steps, c.policy, break_when_any_done=True)
        returns.append(float(td["next", "reward"].sum()))
    return returns


@pytest.mark.slow
def test_oscar_keeps_the_acrobot_goal_once_it_has_reached_it(tmp_path, record_property) -> None:
    """The Acrobot collapse (docs/acrobot.md), 3 seeds x 100 episodes (~45 min on one core).

    With the paper's (and the authors') settings every seed reaches an evaluation >= -150 and
    then forgets it: 11 of 43 later evaluations >= -250, and at episode 100 none of 60 real
    episodes reaches the goal. With the defaults (``tau=0.05``, ``null_space=drop`` on Acrobot):
    24 of 27, and 59 of 60. The criterion tolerates the noise of one-episode evaluations (a
    policy that fails from 5 % of the start states reads -500 once in 20 evaluations) but not
    a collapse: at least 2 of 3 seeds reach -150; after that, >= 80 % of each seed's later
    evaluations stay >= -250; the final policy reaches the goal from >= 90 % of 20 new starts.
    """
    cfg = compose(
        [
            "env=acrobot",
            "algo=oscar",
            "seed=[0,1,2]",  # three seeds in one process
            "episodes=100",
            "progress=false",
            "logger=none",
            f"run_dir={tmp_path}",
        ]
    )
    run(cfg)
    runs = load_runs([tmp_path])
    reached = {r.seed: r for r in runs if retention(r, reach=-150, floor=-250).held is not None}
    assert len(reached) >= 2, f"fewer than 2 of 3 seeds reached -150: {sorted(reached)}"
    for seed, r in reached.items():
        first = retention(r, reach=-150, floor=-250).reached_at
        later = [
            v
            for e, v in zip(r.column("episode"), r.column("eval_return"), strict=True)
            if e > first and not math.isnan(v)
        ]
        kept = sum(v >= -250 for v in later) / max(1, len(later))
        final = _final_policy_returns(tmp_path / f"seed{seed}", episodes=20)
        reached_goal = sum(v > -500 for v in final) / len(final)
        record_property(f"seed{seed}", {"kept": kept, "final_goal_rate": reached_goal})
        assert kept >= 0.8, f"seed {seed} forgot the goal: later evaluations {later}"
        assert reached_goal >= 0.9, f"seed {seed}'s final policy: {final}"
