"""Checkpoint save and load time, with and without integrity records, on a MountainCar run.

The components are a real run's: OSCAR on MountainCar with the paper's networks trains a few
full-length episodes (``run()``, short imagination), then a fresh build restores them. Its real
replay buffer is then grown (its own rows repeated) to what longer runs hold, since the buffer
is most of a checkpoint's bytes. Per size:

* ``save sealed``: :meth:`RunCheckpoint.save` (TorchRL's save into a hidden folder, every
  file's size and sha256 into the manifest, one rename, pruning to the last two);
* ``save plain``: TorchRL's :class:`~torchrl.checkpoint.CheckpointRotation` ``save`` of the same
  components (what a save was before integrity records);
* ``verify``: :func:`verify_checkpoint` alone (reads every file);
* ``load verified``: :meth:`RunCheckpoint.restore` (finds the newest intact checkpoint, which
  verifies it, then loads it);
* ``load plain``: TorchRL's :class:`~torchrl.checkpoint.RunCheckpointer` ``restore`` of the same
  checkpoint without verification.

A resume verifies the newest checkpoint once (``resume_state``'s search; ``restore`` then
loads what it found), so ``load verified`` is a resume's whole cost of reading it.

Run: ``python benchmarks/bench_checkpoint.py`` (one thread; prints a table, updates
results.json; about a minute). The files are written to a temporary folder on the disk that
holds ``$TMPDIR``; the page cache is warm (the files were just written), as after a save.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import print_table, record, save_records, set_threads
from omegaconf import OmegaConf
from torchrl.checkpoint import CheckpointRotation, RunCheckpointer

from torchrl_oscar.tasks import get_task
from torchrl_oscar.training import compose, run
from torchrl_oscar.training.checkpointing import RunCheckpoint, verify_checkpoint
from torchrl_oscar.training.factories import make_components

ROWS = (None, 30_000, 300_000)  # None: as the run left it
REPEATS = 5


def _median(fn) -> float:
    samples = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return sorted(samples)[REPEATS // 2]


def _size_mb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e6


def main() -> None:
    threads = set_threads(1)
    root = Path(tempfile.mkdtemp(prefix="bench_checkpoint-"))
    try:
        run_dir = root / "run"
        run(
            compose(
                [
                    "env=mountaincar",
                    "algo=oscar",
                    f"run_dir={run_dir}",
                    "episodes=3",
                    "algo.imagined_steps=20",
                    "algo.imagined_steps_per_real_step=null",
                    "logger=none",
                    "progress=false",
                ]
            )
        )
        cfg = OmegaConf.load(run_dir / "config.yaml")
        c = make_components(cfg, get_task(cfg.env.name))
        state: dict = {}
        live = RunCheckpoint(run_dir=run_dir, components=c, run_state=state, every=1)
        assert live.restore()
        rows_run = len(c.real_buffer)
        table, records = [], []
        step = state["episode"]
        for rows in ROWS:
            if rows is not None:  # grow the real buffer with its own rows
                have = c.real_buffer[:].clone()
                while len(c.real_buffer) < rows:
                    c.real_buffer.extend(have[: rows - len(c.real_buffer)])
            n = len(c.real_buffer)
            target = root / f"rows{n}"
            sealed = RunCheckpoint(run_dir=target, components=c, run_state=state, every=1)

            def save_sealed(sealed=sealed) -> None:
                nonlocal step
                step += 1
                sealed.save(step, force=True)

            t_save = _median(save_sealed)
            newest = sorted((target / "checkpoints").iterdir())[-1]
            plain_dir = root / f"plain{n}"
            rotation = CheckpointRotation(plain_dir, keep_last=2)
            components = set(sealed.checkpoint.components) - sealed._runner.exclude

            def save_plain(rotation=rotation, checkpoint=sealed.checkpoint, parts=components):
                nonlocal step
                step += 1
                rotation.save(checkpoint, step=step, components=parts, metadata={"step": step})

            t_plain = _median(save_plain)
            t_verify = _median(lambda newest=newest: verify_checkpoint(newest))
            t_load = _median(sealed.restore)
            plain = RunCheckpointer(
                sealed.checkpoint,
                directory=None,
                interval=1,
                optional=sealed._runner.optional,
                resume_path=newest,
            )
            t_load_plain = _median(plain.restore)
            mb = _size_mb(newest)
            label = f"{n} rows" + (" (the run's)" if rows is None else "")
            table.append(
                [label, mb, t_save * 1e3, t_plain * 1e3, t_verify * 1e3, t_load * 1e3,
                 t_load_plain * 1e3]
            )  # fmt: skip
            for name, value in (
                ("save_sealed", t_save),
                ("save_plain", t_plain),
                ("verify", t_verify),
                ("load_verified", t_load),
                ("load_plain", t_load_plain),
            ):
                records.append(record(f"checkpoint/{name}/rows{n}", value * 1e3, "ms", threads))
        print_table(
            f"MountainCar OSCAR checkpoint (paper networks; run's buffer {rows_run} rows), "
            f"median of {REPEATS}, ms, {threads} thread",
            ["real buffer", "MB", "save sealed", "save plain", "verify", "load verified",
             "load plain"],
            table,
        )  # fmt: skip
        save_records(records)
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
