"""Command-line entry: ``python -m torchrl_oscar.train`` / ``oscar-train`` (Hydra).

Examples::

    oscar-train                                   # OSCAR on MountainCar, the paper's settings
    oscar-train env=swingup algo.ball.scale=0.1 seed=3
    oscar-train algo=sac logger=wandb episodes=20
    oscar-train resume=runs/mountaincar_oscar_seed0_20261214_101500 episodes=40

A config that cannot run prints one line (``oscar-train: error: <key>=<value> ...``) and exits
with status 2, before any training. A SIGTERM or SIGINT (a Slurm pre-emption, Ctrl-C) lets the
current episode finish, writes a checkpoint and exits with status 128 + the signal number
(143 for SIGTERM): continue with ``resume=<run_dir>`` or ``resume=auto``.
"""

from __future__ import annotations

import signal
import sys

import hydra
from omegaconf import DictConfig

from torchrl_oscar.figures import plot_run
from torchrl_oscar.results import RESULTS_FILE
from torchrl_oscar.training import CONF_DIR, ConfigError, run


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> None:
    try:
        summary = run(cfg)
    except ConfigError as error:
        print(f"oscar-train: error: {error}", file=sys.stderr)
        sys.exit(2)
    results = summary.run_dir / RESULTS_FILE
    if summary.stopped_by is not None:
        print(
            f"oscar-train: stopped by {summary.stopped_by}; checkpoint written, continue with "
            f"resume={summary.run_dir}",
            file=sys.stderr,
        )
        sys.exit(128 + signal.Signals[summary.stopped_by].value)
    if not results.is_file():
        return
    plot_run(summary.run_dir, summary.run_dir / "returns.png")
    logs = summary.run_dir / f"{cfg.env.name}_{cfg.algo.name}_seed{cfg.seed}"
    print(f"\nrun directory: {summary.run_dir}")
    print(f"  logs     : {logs if logs.exists() else summary.run_dir}")
    print(f"  results  : {results} (metadata: {summary.run_dir / 'run.json'})")
    print(f"  returns  : {summary.run_dir / 'returns.png'}")
    print(f"  equations: {summary.run_dir / 'equations.txt'}")
    print(f"  config   : {summary.run_dir / 'config.yaml'}")


if __name__ == "__main__":
    main()
