"""Returns per block of episodes: the block tables of ``docs/results.md`` (Figs. 1b and 3b).

Reads every run below the given folders, groups them (:func:`~torchrl_oscar.analysis.
group_runs`) and prints one line per block of episodes (``21-40``: episodes 21 to 40) with,
per group, the mean training return of each seed over the block (mean ± s.e. across seeds, or
± std with ``--spread std``) and
the share of the block's episodes that reached the goal (:meth:`~torchrl_oscar.tasks.Task.
reached_goal`), then the probability that a seed of
the reference group (``--reference``, a group's label; the first group by default) beats a
seed of each other group on that block mean (bootstrap 95 % CI). A group whose seeds did not
all run the whole block shows ``—``. Unlike a final return, a block mean shows learning that
came earlier or was lost later.

Run: ``python scripts/block_returns.py docs/runs/paper_acrobot/fig1b --blocks 1-20 21-40
--reference "OSCAR (λ = 1)"``; ``--by algo.sac.tau`` (repeatable) also groups by a config key,
as ``oscar-plot --by`` does.
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Sequence

import numpy as np

from torchrl_oscar.analysis import (
    RunResults,
    group_runs,
    label_by,
    load_runs,
    probability_of_improvement,
)
from torchrl_oscar.tasks import Task
from torchrl_oscar.training.systems import saved_run_task


def run_task(run: RunResults) -> Task:
    """The task a run trained on (:func:`~torchrl_oscar.training.systems.saved_run_task`),
    built once per run folder: every block reads it."""
    return _task_at(run.path, run.metadata.env)


_task_at = functools.cache(saved_run_task)


def parse_block(text: str) -> tuple[int, int]:
    """``"21-40"`` -> ``(21, 40)``; a clear error for anything else."""
    first, _, last = text.partition("-")
    try:
        block = int(first), int(last)
    except ValueError:
        raise argparse.ArgumentTypeError(f"block {text!r} is not FIRST-LAST, e.g. 21-40") from None
    if not 1 <= block[0] <= block[1]:
        raise argparse.ArgumentTypeError(f"block {text!r} needs 1 <= FIRST <= LAST")
    return block


def block_means(
    runs: Sequence[RunResults], first: int, last: int
) -> tuple[list[float], float] | None:
    """Per-seed mean training return over episodes ``first..last`` and the share of those
    episodes that reached the goal (NaN for tasks without one); ``None`` unless every seed
    ran the whole block."""
    means, goals = [], []
    for run in runs:
        rows = [row for row in run.rows if first <= row["episode"] <= last]
        if len(rows) < last - first + 1:
            return None
        means.append(float(np.mean([row["return"] for row in rows])))
        task = run_task(run)
        goals += [task.reached_goal(row["return"], int(row["length"])) for row in rows]
    return means, float("nan") if None in goals else float(np.mean(goals))


#: what "±" can stand for: the standard error of the seed mean, or the std across seeds
SPREADS = {"se": "s.e.", "std": "std"}


def table(
    runs: list[RunResults],
    blocks: Sequence[tuple[int, int]],
    reference: str | None,
    spread: str = "se",
) -> str:
    """The Markdown table, one line per block; ``spread`` (:data:`SPREADS`) is what "±" is,
    named in the header."""
    if spread not in SPREADS:
        raise ValueError(f"spread={spread!r}: allowed {', '.join(SPREADS)}")
    grouped = group_runs(runs)
    if not grouped:
        raise ValueError("no runs found")
    envs = sorted({key.env for key in grouped})
    if len(envs) > 1:
        raise ValueError(f"runs of several envs {envs}; give the folders of one env")
    groups = {key.label: members for key, members in grouped.items()}
    reference = reference or next(iter(groups))
    if reference not in groups:
        raise ValueError(f"reference {reference!r} is not a group here; groups: {list(groups)}")
    others = [label for label in groups if label != reference]
    labels = [reference, *others]
    header = [f"episodes (mean ± {SPREADS[spread]} over seeds)", *labels]
    header += ["goal rate " + " / ".join(labels)] + [
        f"P({reference} > {label})" for label in others
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for first, last in blocks:
        stats = {label: block_means(groups[label], first, last) for label in labels}
        cells = [f"{first}–{last}"]
        for label in labels:
            if stats[label] is None:
                cells.append("—")
                continue
            means = stats[label][0]
            width = np.std(means, ddof=1) if len(means) > 1 else float("nan")
            if spread == "se":
                width /= np.sqrt(len(means))
            cells.append(f"{np.mean(means):.0f}" + (f" ± {width:.0f}" if len(means) > 1 else ""))
        cells.append(
            " / ".join(
                "—" if stats[lb] is None or np.isnan(stats[lb][1]) else f"{stats[lb][1]:.0%}"
                for lb in labels
            )
        )
        for label in others:
            if stats[reference] is None or stats[label] is None:
                cells.append("—")
            else:
                cells.append(
                    probability_of_improvement(stats[reference][0], stats[label][0]).format(2)
                )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("roots", nargs="+", help="run or sweep folders")
    parser.add_argument(
        "--blocks", nargs="+", type=parse_block, required=True, help="FIRST-LAST, e.g. 21-40"
    )
    parser.add_argument(
        "--reference", help='the group the others are compared to, e.g. "OSCAR (λ = 1)"'
    )
    parser.add_argument(
        "--by",
        action="append",
        default=[],
        metavar="KEY",
        help="also group by this key of each run's config.yaml (repeatable), e.g. algo.sac.tau",
    )
    parser.add_argument(
        "--spread",
        choices=sorted(SPREADS),
        default="se",
        help='what "±" is: se, the standard error of the seed mean (default), or std',
    )
    args = parser.parse_args(argv)
    runs, notes = label_by(load_runs(args.roots), args.by)
    print(table(runs, args.blocks, args.reference, args.spread))
    for note in notes:
        print(f"note: {note}")


if __name__ == "__main__":
    main()
