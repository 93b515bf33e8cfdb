"""Command-line entry: ``python -m torchrl_oscar.train`` / ``oscar-train`` (Hydra).

Examples::

    oscar-train                                   # OSCAR on MountainCar, the paper's settings
    oscar-train env=swingup algo.ball.scale=0.1 seed=3
    oscar-train algo=sac logger=wandb episodes=20
    oscar-train resume=runs/mountaincar_oscar_seed0_20261214_101500 episodes=40

A config that cannot run prints one line (``oscar-train: error: <key>=<value> ...``) and exits
with status 2, before any training. So does a launch into a ``run_dir`` another process trains
into, and it writes nothing there: Hydra's snapshot (``.hydra/<time>/``) and ``train.log`` are
written by the run once it holds the folder's lock (``conf/config.yaml``'s ``hydra`` section).
A SIGTERM or SIGINT (a Slurm pre-emption, Ctrl-C) lets the current episode finish, writes a
checkpoint and exits with status 128 + the signal number (143 for SIGTERM): continue with
``resume=<run_dir>`` or ``resume=auto``. An exception ends the run with its files closed and
its W&B run finished (marked failed); the finished episodes' rows and the last checkpoint stay.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from torchrl_oscar.figures import plot_run
from torchrl_oscar.results import RESULTS_FILE, read_metadata
from torchrl_oscar.training import CONF_DIR, ConfigError, run


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> None:
    try:
        summary = run(cfg)
    except ConfigError as error:
        print(f"oscar-train: error: {error}", file=sys.stderr)
        sys.exit(2)
    summaries = summary if isinstance(summary, list) else [summary]  # a list of seeds: K
    stopped = next((s.stopped_by for s in summaries if s.stopped_by is not None), None)
    if stopped is not None:
        print(
            f"oscar-train: stopped by {stopped}; checkpoint written, continue with "
            f"resume={cfg.run_dir}",
            file=sys.stderr,
        )
        sys.exit(128 + signal.Signals[stopped].value)
    for one in summaries:
        _report(one.run_dir, cfg)


def _report(run_dir: Path, cfg: DictConfig) -> None:
    """Draw the run's returns and say where its files are."""
    results = run_dir / RESULTS_FILE
    if not results.is_file():
        return
    plot_run(run_dir, run_dir / "returns.png")
    logs = run_dir / f"{cfg.env.name}_{cfg.algo.name}_seed{read_metadata(run_dir).seed}"
    print(f"\nrun directory: {run_dir}")
    print(f"  logs     : {logs if logs.exists() else run_dir}")
    print(f"  results  : {results} (metadata: {run_dir / 'run.json'})")
    print(f"  returns  : {run_dir / 'returns.png'}")
    if (run_dir / "equations.txt").is_file():  # the SINDy models (not DreamerV3's)
        print(f"  equations: {run_dir / 'equations.txt'}")
    print(f"  config   : {run_dir / 'config.yaml'}")


if __name__ == "__main__":
    main()
