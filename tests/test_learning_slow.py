"""Slow learning tests (``make test-slow``): OSCAR solves MountainCar within the paper's budget
and keeps the Acrobot goal once it has reached it."""

from __future__ import annotations

import pytest

from torchrl_oscar.analysis import load_runs, retention
from torchrl_oscar.results import read_run
from torchrl_oscar.training import compose, run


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


@pytest.mark.slow
@pytest.mark.xfail(
    reason="the Acrobot collapse is diagnosed but not fixed yet (docs/acrobot.md)", strict=True
)
def test_oscar_keeps_the_acrobot_goal_once_it_has_reached_it(tmp_path, record_property) -> None:
    """The Acrobot collapse (docs/acrobot.md): with the paper's settings, seeds 0-2 all reach an
    evaluation return >= -150 and then fall below -250 within 60 episodes (the baseline run of
    docs/acrobot.md is this computation: falls at episodes 40, 45, 40). The criterion: every
    seed that reaches -150 stays >= -250 at every later evaluation, and at least 2 of the 3
    reach it. Strict xfail: a fix makes it pass, and then the marker must go. The candidate
    (``algo.sac.tau=0.05 algo.sampler.null_space=drop``) kept 89 % of the later evaluations,
    not all, over 100 episodes."""
    cfg = compose(
        [
            "env=acrobot",
            "algo=oscar",
            "seed=[0,1,2]",  # three seeds in one process (~30 min on one core)
            "episodes=60",
            "progress=false",
            "logger=none",
            f"run_dir={tmp_path}",
        ]
    )
    run(cfg)
    results = {r.seed: retention(r, reach=-150, floor=-250) for r in load_runs([tmp_path])}
    record_property("retention", {k: (r.reached_at, r.worst_after) for k, r in results.items()})
    reached = {k: r for k, r in results.items() if r.held is not None}
    assert len(reached) >= 2, f"fewer than 2 of 3 seeds reached -150: {results}"
    assert all(r.held for r in reached.values()), f"a seed forgot the goal: {results}"
