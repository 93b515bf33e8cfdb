"""Results of many runs: find them, group them by their metadata, and summarise each group.

It imports neither torch, TorchRL, Hydra nor gymnasium, so results can be read anywhere. One
module per concept; every name is also importable from ``torchrl_oscar.analysis`` itself:

* :mod:`~torchrl_oscar.analysis.runs`: loading runs (``results.csv`` + ``run.json``) and
  grouping the seeds of one experiment (:class:`RunResults`, :class:`GroupKey`,
  :func:`load_runs`, :func:`group_runs`, :func:`carry_forward_held`);
* :mod:`~torchrl_oscar.analysis.config_keys`: grouping by a key of each run's ``config.yaml``
  as well (``oscar-plot --by KEY``; :func:`config_values`, :func:`label_by`);
* :mod:`~torchrl_oscar.analysis.stats`: statistics across seeds (mean ± std and IQM curves,
  IQM and probability of improvement with bootstrap CIs, :func:`retention`);
* :mod:`~torchrl_oscar.analysis.tables`: the per-seed scores (:data:`SCORES`) and the Markdown
  tables ``oscar-plot`` prints (:func:`summary_table`, :func:`improvement_table`,
  :func:`contrast_table`);
* :mod:`~torchrl_oscar.analysis.labels`: what plots and tables call tasks and algorithms.
"""

from __future__ import annotations

from torchrl_oscar.analysis.config_keys import (
    ADDED_KEYS,
    CONFIG_FILE,
    RENAMED_KEYS,
    ConfigValue,
    config_values,
    label_by,
)
from torchrl_oscar.analysis.labels import ALGO_LABELS, ENV_LABELS
from torchrl_oscar.analysis.runs import (
    GroupKey,
    RunResults,
    carry_forward_held,
    commit_counts,
    group_runs,
    load_runs,
    solved_returns,
)
from torchrl_oscar.analysis.stats import (
    BOOTSTRAP_REPS,
    BOOTSTRAP_SEED,
    CURVE_REPS,
    Curve,
    Interval,
    IQMCurve,
    Retention,
    final_scores,
    iqm,
    iqm_curve,
    iqm_interval,
    learning_curve,
    probability_of_improvement,
    retention,
)
from torchrl_oscar.analysis.stats import CONFIDENCE as CONFIDENCE
from torchrl_oscar.analysis.tables import OSCAR as OSCAR
from torchrl_oscar.analysis.tables import (
    SCORES,
    GroupSummary,
    Improvement,
    contrast_table,
    contrasts,
    improvement_table,
    improvements,
    summarize,
    summary_table,
)

__all__ = [
    "ADDED_KEYS",
    "ALGO_LABELS",
    "BOOTSTRAP_REPS",
    "BOOTSTRAP_SEED",
    "CONFIG_FILE",
    "CURVE_REPS",
    "ENV_LABELS",
    "RENAMED_KEYS",
    "SCORES",
    "ConfigValue",
    "Curve",
    "GroupKey",
    "GroupSummary",
    "IQMCurve",
    "Improvement",
    "Interval",
    "Retention",
    "RunResults",
    "carry_forward_held",
    "commit_counts",
    "config_values",
    "contrast_table",
    "contrasts",
    "final_scores",
    "group_runs",
    "improvement_table",
    "improvements",
    "iqm",
    "iqm_curve",
    "iqm_interval",
    "label_by",
    "learning_curve",
    "load_runs",
    "probability_of_improvement",
    "retention",
    "solved_returns",
    "summarize",
    "summary_table",
]
