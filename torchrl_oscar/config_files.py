"""Where the Hydra configs are: :data:`CONF_DIR` (standard library only).

The repository keeps them in its top-level ``conf/``; the wheel ships that folder as
``torchrl_oscar/conf`` (pyproject's ``package-dir``). A source checkout or an editable install
reads the top-level folder itself. Both ``oscar-train`` (``conf/config.yaml``) and the DPCBE
entry (``conf/dpcbe.yaml``) compose from here.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CONF_DIR"]

_PACKAGE_DIR = Path(__file__).resolve().parent
CONF_DIR: Path = next(
    (
        d
        for d in (_PACKAGE_DIR / "conf", _PACKAGE_DIR.parent / "conf")
        if (d / "config.yaml").is_file()
    ),
    _PACKAGE_DIR / "conf",
)
