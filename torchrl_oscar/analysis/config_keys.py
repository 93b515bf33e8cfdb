"""Grouping runs by a key of their resolved ``config.yaml`` (``oscar-plot --by KEY``).

Runs are grouped by their ``run.json`` (:mod:`torchrl_oscar.analysis.runs`); :func:`config_values`
reads any further key from a run's resolved ``config.yaml`` (dotted, e.g.
``algo.model_env.on_limits``), and :func:`label_by` carries those values into the run's
:attr:`~torchrl_oscar.analysis.RunResults.by`, so runs that differ only there are two groups,
labelled ``"OSCAR (λ = 1), algo.model_env.on_limits=truncate"``, compared with each other by
:func:`~torchrl_oscar.analysis.contrasts`. A run whose ``config.yaml`` lacks the key is an error
naming the key and the run's folder (no silent "unset" group: a mistyped key would make one); a
key renamed since a run was made is read under its old name (:data:`RENAMED_KEYS`), and a key
added since, as the value every earlier run had (:data:`ADDED_KEYS`).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from torchrl_oscar.config_files import flatten_config
from torchrl_oscar.config_history import ADDED_KEYS, RENAMED_KEYS, saved_value
from torchrl_oscar.results import CONFIG_FILE

if TYPE_CHECKING:
    from torchrl_oscar.analysis.runs import RunResults

__all__ = [
    "ADDED_KEYS",
    "CONFIG_FILE",
    "RENAMED_KEYS",
    "ConfigValue",
    "config_values",
    "differing_keys",
    "label_by",
]


def _read_config(run_dir: Path) -> dict[str, Any]:
    """``run_dir/config.yaml`` as a nested dict (PyYAML, which OmegaConf writes it with)."""
    import yaml

    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{run_dir}: no {CONFIG_FILE} (the resolved config every run writes), so it cannot "
            "be grouped by a config key"
        )
    config = yaml.safe_load(path.read_text())
    if not isinstance(config, dict):
        raise ValueError(f"{path}: not a mapping of config keys")
    return config


def _lookup(config: dict[str, Any], key: str) -> tuple[bool, Any, str]:
    """``(found, value, deepest section found)`` of dotted ``key`` in a nested config."""
    node: Any = config
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            return False, node, ".".join(parts[:i])
        node = node[part]
    return True, node, key


def _config_text(value: Any) -> str:
    """A config value as a label shows it: YAML's ``true`` / ``null``, numbers by ``:g``
    (``1`` and ``1.0`` are one value), lists as JSON."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, int | float):
        return f"{value:g}"
    if isinstance(value, list):
        return json.dumps(value)
    return str(value)


@dataclass(frozen=True)
class ConfigValue:
    """One config key's value in one run (:func:`config_values`).

    Attributes:
        key: the dotted key asked for (``algo.model_env.on_limits``).
        value: its value as labels show it (``"truncate"``, ``"0.05"``, ``"true"``).
        read_from: the key it was read under: ``key``, its older name (:data:`RENAMED_KEYS`)
            in a run made before the rename, or ``""`` for a key the run predates
            (:data:`ADDED_KEYS`: the value every such run had).
    """

    key: str
    value: str
    read_from: str


def config_values(run_dir: Path | str, keys: Sequence[str]) -> list[ConfigValue]:
    """The values of dotted config ``keys`` in ``run_dir/config.yaml`` (the resolved config
    the run started with; a resume may change only what ``RESUMABLE_CHANGES`` of
    :mod:`torchrl_oscar.training.checkpointing` lists, so for those keys this is the start's).
    A key renamed since the run was made is read under its old name (:data:`RENAMED_KEYS`).

    Raises:
        FileNotFoundError: the run has no ``config.yaml``.
        ValueError: a key is neither in the config nor, renamed, under its old name (the
            message names the key, the run folder and the keys of the deepest section found),
            or names a section of the config rather than a value.

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> _ = (run / CONFIG_FILE).write_text("algo:\\n  sac:\\n    tau: 0.05\\n")
        >>> [(v.key, v.value) for v in config_values(run, ["algo.sac.tau"])]
        [('algo.sac.tau', '0.05')]
    """
    run_dir = Path(run_dir)
    config = _read_config(run_dir)
    flat = None  # its flat keys, made once where a key is missing
    result = []
    for key in keys:
        found, value, section = _lookup(config, key)
        read_from = key
        if not found:  # a key renamed or added since the run was made
            flat = flat if flat is not None else flatten_config(config)
            found, earlier, earlier_key = saved_value(key, flat)
            if found:
                value, read_from = earlier, earlier_key
        if not found:
            where = f"its section {section!r}" if section else "its top level"
            has = ", ".join(sorted(value)) if isinstance(value, dict) else "no keys"
            raise ValueError(
                f"config key {key!r} is not in {run_dir / CONFIG_FILE} ({where} has: {has})"
            )
        if isinstance(value, dict):
            raise ValueError(
                f"config key {key!r} in {run_dir / CONFIG_FILE} is a section "
                f"(keys: {', '.join(sorted(value))}), not a value"
            )
        result.append(ConfigValue(key, _config_text(value), read_from))
    return result


def differing_keys(run_dirs: Sequence[Path]) -> list[str]:
    """The config keys (``run_dir`` aside) whose values differ between the runs' config.yaml;
    ``[]`` if a run has none."""
    try:
        configs = [flatten_config(_read_config(d)) for d in run_dirs]
    except (FileNotFoundError, ValueError):
        return []
    keys = sorted(set().union(*configs) - {"run_dir"})
    return [k for k in keys if len({json.dumps(c.get(k), default=str) for c in configs}) > 1]


def label_by(runs: list[RunResults], by: Sequence[str]) -> tuple[list[RunResults], tuple[str, ...]]:
    """The runs with their ``by`` values set (:func:`config_values`; ``oscar-plot --by``,
    ``scripts/block_returns.py --by``), and a note per key read under its older name.

    Raises:
        ValueError: a key given twice, or see :func:`config_values`.
    """
    if not by:
        return runs, ()
    twice = sorted({k for k in by if list(by).count(k) > 1})
    if twice:
        raise ValueError(f"--by {', '.join(twice)} given more than once")
    labelled, renamed = [], defaultdict(int)
    for run in runs:
        values = config_values(run.path, by)
        for value in values:
            if value.read_from != value.key:
                # a renamed key: counted per old name; an added key (read_from ""): per value
                renamed[(value.key, value.read_from, "" if value.read_from else value.value)] += 1
        labelled.append(replace(run, by=tuple((v.key, v.value) for v in values)))
    notes = tuple(
        f"{key} read from the older key {old} in {n} run{'s' if n > 1 else ''} "
        f"(renamed; torchrl_oscar.analysis.RENAMED_KEYS)"
        if old
        else f"{key} absent from {n} run{'s' if n > 1 else ''} made before it existed: read as "
        f"{value} (torchrl_oscar.analysis.ADDED_KEYS)"
        for (key, old, value), n in renamed.items()
    )
    return labelled, notes
