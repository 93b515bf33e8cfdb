"""Slow learning test (``make test-slow``): OSCAR solves MountainCar within the paper's budget."""

from __future__ import annotations

import pytest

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
