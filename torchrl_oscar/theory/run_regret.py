"""Hydra entry for the DPCBE regret experiments: ``python -m torchrl_oscar.theory.run_regret``.

Composes ``conf/dpcbe.yaml``; every (sweep value, seed, agent) triple is one run of
:func:`~torchrl_oscar.theory.regret.run_regret`. Results (cumulative regret curves, coverage,
fitted slopes, radii, wall time) go to ``{out_dir}/{experiment.name}.json``; plots and the table
of ``docs/dpcbe.md`` are made from those files by :mod:`torchrl_oscar.theory.plot_regret`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_oscar.config_files import CONF_DIR
from torchrl_oscar.theory.dpcbe import DPCBEAgent, OptimisticAgent, RidgeUCBAgent
from torchrl_oscar.theory.noise import make_noise
from torchrl_oscar.theory.regret import loglog_slope, run_regret
from torchrl_oscar.theory.systems import SparseSystem, make_sparse_system

__all__ = ["CONF_DIR", "build_agent", "main", "run_experiment"]


def build_agent(
    system: SparseSystem,
    spec: dict[str, Any],
    agents_cfg: dict[str, Any],
    *,
    n_episodes: int,
    misspecified: bool,
    seed: int,
) -> OptimisticAgent:
    """An agent from one entry of ``agents.list`` and the shared agent settings."""
    norm_bound = float(np.linalg.norm(system.weights, axis=1).max())
    common = dict(
        delta=agents_cfg["delta"],
        union_bound=agents_cfg["union_bound"],
        norm_bound=norm_bound,
        radius_scale=spec.get("radius_scale", 1.0),
        planner_kwargs=dict(agents_cfg.get("planner", {})),
    )
    if spec["kind"] == "dpcbe":
        return DPCBEAgent(
            system,
            n_episodes=n_episodes,
            sparsity=system.sparsity,
            l1_bound=float(np.abs(system.weights).sum(axis=1).max()),
            y_tail=agents_cfg["y_tail"],
            eta=spec.get("eta", "theory"),
            misspecified=misspecified,
            seqsew_kwargs=dict(agents_cfg.get("seqsew", {})),
            seed=seed,
            **common,
        )
    if spec["kind"] == "ridge":
        return RidgeUCBAgent(system, **common)
    raise ValueError(f"unknown agent kind {spec['kind']!r}; allowed: dpcbe, ridge")


def run_experiment(cfg: DictConfig) -> dict[str, Any]:
    """Run every configuration of ``cfg.dpcbe.experiment`` and return the results dictionary."""
    torch.set_num_threads(int(cfg.torch_threads))
    group = cfg.dpcbe
    exp = OmegaConf.to_container(group.experiment, resolve=True)
    agents_cfg = OmegaConf.to_container(group.agents, resolve=True)
    base_system = OmegaConf.to_container(group.system, resolve=True)
    base_system.update(exp.get("system_overrides") or {})
    base_noise = OmegaConf.to_container(group.noise, resolve=True)
    sweep = exp.get("sweep")
    values = sweep["values"] if sweep else [None]
    n_episodes = int(exp["n_episodes"])
    runs = []
    for value in values:
        sys_cfg, noise_cfg = dict(base_system), dict(base_noise)
        if sweep:
            {"system": sys_cfg, "noise": noise_cfg}[sweep["target"]][sweep["key"]] = value
        noise = make_noise(noise_cfg["family"], noise_cfg["scale"])
        system = make_sparse_system(noise=noise, **sys_cfg)
        for seed in exp["seeds"]:
            for spec in agents_cfg["list"]:
                agent = build_agent(
                    system,
                    spec,
                    agents_cfg,
                    n_episodes=n_episodes,
                    misspecified=bool(exp.get("misspecified", False)),
                    seed=seed,
                )
                start = time.perf_counter()
                res = run_regret(system, agent, n_episodes, seed=seed)
                wall = time.perf_counter() - start
                episodes = np.arange(1, n_episodes + 1)
                try:
                    slope = loglog_slope(episodes, res.cumulative, k_min=int(exp["k_min"]))
                except ValueError:
                    slope = float("nan")
                runs.append(
                    dict(
                        agent=spec["name"],
                        value=value,
                        seed=seed,
                        cumulative=res.cumulative.tolist(),
                        coverage=float(res.covered.mean()),
                        final_regret=float(res.cumulative[-1]),
                        slope=slope,
                        optimal_value=res.optimal_value,
                        radius_sq_first=float(agent.radius_sq(0)[0]),
                        wall_s=wall,
                    )
                )
                print(
                    f"[{exp['name']}] value={value} seed={seed} {spec['name']}: "
                    f"R_K={res.cumulative[-1]:.2f} slope={slope:.2f} "
                    f"coverage={res.covered.mean():.2f} ({wall:.1f}s)",
                    flush=True,
                )
    return dict(experiment=exp, system=base_system, noise=base_noise, agents=agents_cfg, runs=runs)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="dpcbe")
def main(cfg: DictConfig) -> None:
    """Run the configured experiment and write ``{out_dir}/{experiment.name}.json``."""
    results = run_experiment(cfg)
    out = Path(hydra.utils.to_absolute_path(cfg.out_dir))
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{cfg.dpcbe.experiment.name}.json"
    path.write_text(json.dumps(results))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
