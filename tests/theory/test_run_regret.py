"""Every config option composes and runs; agent protocol of Algorithm 1; architecture rule."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from torchrl_oscar.theory.dpcbe import DPCBEAgent, RidgeUCBAgent
from torchrl_oscar.theory.noise import make_noise
from torchrl_oscar.theory.plot_regret import plot_experiment, summary_rows
from torchrl_oscar.theory.run_regret import run_experiment
from torchrl_oscar.theory.systems import make_sparse_system

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"
GROUPS = ["system", "noise", "agents", "experiment"]


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / "dpcbe" / group).glob("*.yaml"))


@pytest.mark.parametrize("group,option", [(g, o) for g in GROUPS for o in _options(g)])
def test_every_option_composes_and_runs(group: str, option: str, tmp_path: Path) -> None:
    overrides = [f"dpcbe/{group}={option}"]
    # Shrink every experiment to a handful of episodes on a tiny system so the test is fast.
    overrides += [
        "dpcbe.experiment.n_episodes=2",
        "dpcbe.experiment.seeds=[0]",
        "dpcbe.system.n_grid=7",
        "dpcbe.system.horizon=3",
        f"out_dir={tmp_path}",
    ]
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF)):
        cfg = compose(config_name="dpcbe", overrides=overrides)
    if cfg.dpcbe.experiment.get("sweep"):
        cfg.dpcbe.experiment.sweep["values"] = cfg.dpcbe.experiment.sweep["values"][:1]
    results = run_experiment(cfg)
    assert results["runs"] and all(np.isfinite(r["final_regret"]) for r in results["runs"])
    assert all(r["final_regret"] >= -1e-9 for r in results["runs"])
    json.dumps(results)
    plot_experiment(results, tmp_path / "plot.png")
    assert (tmp_path / "plot.png").stat().st_size > 0
    assert len(summary_rows(results)) == len(results["runs"])


def _system(p_s: int = 1):
    return make_sparse_system(
        p_s=p_s, dim=8, sparsity=3, noise=make_noise("gaussian", 0.1), horizon=3, n_grid=9
    )


def test_dpcbe_sets_use_predictions_not_labels() -> None:
    system = _system()
    agent = DPCBEAgent(system, n_episodes=5, sparsity=3, l1_bound=2.0, norm_bound=1.0)
    phi = system.features[0, 0]
    prediction = agent.learners[0][0].predict(phi)
    agent.observe(0, 0, 0, np.array([0.9]))
    # The set's statistic holds the SeqSEW prediction made before the label (line 19-20) ...
    np.testing.assert_allclose(agent.sets[0]._b.numpy()[0], prediction * phi)
    # ... and the learner has been updated with the (clipped) label (line 24).
    assert agent.learners[0][0].n_observations == 1
    ridge = RidgeUCBAgent(system, norm_bound=1.0)
    ridge.observe(0, 0, 0, np.array([0.9]))
    np.testing.assert_allclose(ridge.sets[0]._b.numpy()[0], 0.9 * phi)


def test_agent_bad_inputs() -> None:
    system = _system()
    with pytest.raises(ValueError, match="eta"):
        DPCBEAgent(system, n_episodes=5, sparsity=3, l1_bound=1.0, norm_bound=1.0, eta="hot")
    with pytest.raises(ValueError, match="delta"):
        RidgeUCBAgent(system, norm_bound=1.0, delta=1.0)
    with pytest.raises(ValueError, match="radius_scale"):
        RidgeUCBAgent(system, norm_bound=1.0, radius_scale=0.0)


def test_misspecified_radius_is_larger() -> None:
    system = make_sparse_system(
        p_s=1, dim=8, sparsity=3, noise=make_noise("gaussian", 0.1), horizon=3, n_grid=9, xi_inf=0.2
    )
    kw = dict(n_episodes=50, sparsity=3, l1_bound=2.0, norm_bound=1.0)
    plain = DPCBEAgent(system, **kw)
    mis = DPCBEAgent(system, misspecified=True, **kw)
    assert mis.beta == pytest.approx(plain.beta + 50 * 0.2**2 * np.log(1 / plain.delta_set))


def test_theory_imports_no_practical_stack() -> None:
    allowed_roots = {"numpy", "scipy", "torch", "hydra", "omegaconf", "matplotlib", "__future__"}
    stdlib = {
        "abc",
        "ast",
        "collections",
        "dataclasses",
        "itertools",
        "json",
        "math",
        "pathlib",
        "sys",
        "time",
        "typing",
        "warnings",
    }
    for path in (ROOT / "torchrl_oscar" / "theory").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                root = name.split(".")[0]
                if root == "torchrl_oscar":
                    allowed = (
                        "torchrl_oscar.theory",
                        "torchrl_oscar.linalg",
                        "torchrl_oscar.config_",
                    )
                    assert name.startswith(allowed), (
                        path.name,
                        name,
                    )
                else:
                    assert root in allowed_roots | stdlib, (path.name, name)
