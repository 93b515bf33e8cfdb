"""A checkpoint's integrity record: every file's size and sha256 in its ``manifest.json``.

A save is *sealed* (:func:`seal_checkpoint`) before it is published: its manifest gets an
``integrity`` record (each file's size and sha256, and the sha256 of the manifest itself).
:func:`verify_checkpoint` checks a folder against that record, so a file cut short, changed or
missing (as an interrupted copy of a run folder leaves) is caught before anything is loaded.
A checkpoint from before integrity records is checked only for its files' presence.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torchrl.checkpoint import Checkpoint, CheckpointError

__all__ = ["INTEGRITY_KEY", "MANIFEST", "CheckpointCheck", "seal_checkpoint", "verify_checkpoint"]

#: the manifest's key for the sizes and checksums of a sealed checkpoint
INTEGRITY_KEY = "integrity"

#: the manifest TorchRL writes into every checkpoint folder
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class CheckpointCheck:
    """What :func:`verify_checkpoint` found.

    Attributes:
        path: the checkpoint folder.
        problem: what is wrong (the file and how), ``None`` when it is intact.
        sealed: whether its manifest holds an integrity record (sizes and sha256 of every
            file); a checkpoint written before them is checked only for its files' presence.
    """

    path: Path
    problem: str | None
    sealed: bool

    @property
    def intact(self) -> bool:
        return self.problem is None


def _sha256(path: Path) -> str:
    with path.open("rb") as file:
        return hashlib.file_digest(file, "sha256").hexdigest()


def _manifest_digest(manifest: Mapping[str, Any]) -> str:
    """The sha256 of a manifest's canonical JSON, its own digest left out."""
    body = dict(manifest)
    body[INTEGRITY_KEY] = {
        k: v for k, v in manifest[INTEGRITY_KEY].items() if k != "manifest_sha256"
    }
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


def seal_checkpoint(folder: Path | str) -> None:
    """Record every file's size and sha256 (and the manifest's own sha256) in ``folder``'s
    manifest. ``folder`` is a complete, not yet published save: sealing rewrites its manifest.
    """
    folder = Path(folder)
    manifest_file = folder / MANIFEST
    manifest = json.loads(manifest_file.read_text(encoding="utf-8"))
    files = {
        file.relative_to(folder).as_posix(): {"size": file.stat().st_size, "sha256": _sha256(file)}
        for file in sorted(folder.rglob("*"))
        if file.is_file() and file != manifest_file
    }
    manifest[INTEGRITY_KEY] = {"algorithm": "sha256", "files": files}
    manifest[INTEGRITY_KEY]["manifest_sha256"] = _manifest_digest(manifest)
    manifest_file.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", "utf-8")


def verify_checkpoint(path: Path | str) -> CheckpointCheck:
    """Check a checkpoint folder against its manifest's integrity record, reading every file.

    A sealed checkpoint is intact when its manifest matches its own sha256 and every file it
    records is there with the recorded size and sha256. A checkpoint from before integrity
    records is accepted when TorchRL reads its manifest and every file that lists is present.

    Examples:
        >>> import tempfile
        >>> from torchrl.checkpoint import Checkpoint
        >>> with tempfile.TemporaryDirectory() as tmpdir:
        ...     path = Checkpoint(value={"step": 1}).save(f"{tmpdir}/checkpoint-000000000001")
        ...     check = verify_checkpoint(path)
        >>> check.intact, check.sealed
        (True, False)
    """
    path = Path(path)

    def damaged(problem: str, sealed: bool = True) -> CheckpointCheck:
        return CheckpointCheck(path, problem, sealed)

    try:
        manifest = json.loads((path / MANIFEST).read_bytes())
    except FileNotFoundError:
        return damaged(f"{MANIFEST} is missing", sealed=False)
    except (OSError, ValueError) as error:  # undecodable bytes or JSON
        return damaged(f"{MANIFEST} is unreadable ({type(error).__name__})", sealed=False)
    record = manifest.get(INTEGRITY_KEY) if isinstance(manifest, dict) else None
    if record is None:
        try:
            Checkpoint.manifest(path)
        except (CheckpointError, OSError, TypeError, ValueError) as error:
            return damaged(f"{MANIFEST}: {error}", sealed=False)
        for component in manifest["components"].values():
            for name in component["files"]:
                if not (path / component["path"] / name).is_file():
                    return damaged(f"{component['path']}/{name} is missing", sealed=False)
        return CheckpointCheck(path, None, sealed=False)
    try:
        if _manifest_digest(manifest) != record["manifest_sha256"]:
            return damaged(f"{MANIFEST} does not match its recorded sha256")
        files: dict[str, dict] = record["files"]
        for name, expected in files.items():  # sizes first: cheap, and says "cut short"
            file = path / name
            if not file.is_file():
                return damaged(f"{name} is missing")
            size = file.stat().st_size
            if size != expected["size"]:
                return damaged(
                    f"{name} holds {size} bytes, the manifest records {expected['size']}"
                )
        for name, expected in files.items():
            if _sha256(path / name) != expected["sha256"]:
                return damaged(f"{name} does not match its recorded sha256")
    except (KeyError, TypeError, AttributeError):
        return damaged(f"{MANIFEST} holds a malformed {INTEGRITY_KEY} record")
    return CheckpointCheck(path, None, sealed=True)
