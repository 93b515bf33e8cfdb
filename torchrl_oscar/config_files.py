"""Where the Hydra configs are (:data:`CONF_DIR`), and a config as dotted keys
(:func:`flatten_config`); standard library only, so the result readers can use it too.

The repository keeps them in its top-level ``conf/``; the wheel ships that folder as
``torchrl_oscar/conf`` (pyproject's hatch ``sources`` mapping). A source checkout or an
editable install reads the top-level folder itself. Both ``oscar-train``
(``conf/config.yaml``) and the DPCBE entry (``conf/dpcbe.yaml``) compose from here.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CONF_DIR", "flatten_config"]

_PACKAGE_DIR = Path(__file__).resolve().parent
CONF_DIR: Path = next(
    (
        d
        for d in (_PACKAGE_DIR / "conf", _PACKAGE_DIR.parent / "conf")
        if (d / "config.yaml").is_file()
    ),
    _PACKAGE_DIR / "conf",
)


def flatten_config(node: object, prefix: str = "") -> dict[str, object]:
    """A config container as ``{"dotted.key": leaf}`` (lists stay leaves).

    Examples:
        >>> flatten_config({"algo": {"ball": {"scale": 0.1}, "name": "oscar"}})
        {'algo.ball.scale': 0.1, 'algo.name': 'oscar'}
    """
    if isinstance(node, dict):
        out: dict[str, object] = {}
        for key, value in node.items():
            out.update(flatten_config(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}
