"""One writer per run folder: an OS file lock held for the life of a run.

Two processes training into one ``run_dir`` (a double launch, a sweep started twice, a cluster
requeue that starts before the old job is gone) would both write its ``results.csv``,
``run.json``, checkpoints and logs. :func:`hold_run_folders` takes an exclusive
``fcntl.flock`` on ``<run_dir>/.run.lock`` (and, for ``seed=[...]``, on each
``<run_dir>/seed<k>/.run.lock`` too, so a single-seed run into one of those folders is refused
as well) and records the holder's pid, host and start time in it. A second process is refused
with :class:`RunFolderBusy`, a :class:`~torchrl_oscar.training.config.ConfigError`
(``oscar-train`` prints one line naming the folder and the holder and exits 2).

The kernel releases the lock when its process ends, however it ends: the file a SIGKILLed run
leaves behind holds its last holder's details but no lock, and never blocks a resume. The file
is not deleted on release (deleting it would let two later processes lock two different files
of one name). On NFS, ``flock`` is emulated with POSIX byte-range locks (Linux 2.6.12+), which
NFSv4 servers arbitrate across machines.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import socket
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

from omegaconf import DictConfig

from torchrl_oscar.training.config import ConfigError, seed_configs

__all__ = ["LOCK_FILE", "RunFolderBusy", "hold_run_folder", "hold_run_folders"]

#: the lock file inside a run folder
LOCK_FILE = ".run.lock"

#: what ``flock`` fails with where a file system has no locks (e.g. NFS without a lock daemon)
_NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.ENOSYS}

_log = logging.getLogger(__name__)


class RunFolderBusy(ConfigError):
    """Another live process holds the run folder's lock."""


def _holder_of(fd: int) -> str:
    """Who holds a lock, from what the holder wrote into the lock file."""
    try:
        holder = json.loads(os.pread(fd, 4096, 0) or b"{}")
        return f"pid {holder['pid']} on host {holder['host']} (since {holder['since']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that has not recorded itself yet"


@contextlib.contextmanager
def hold_run_folder(folder: Path | str) -> Iterator[Path]:
    """Hold ``folder``'s lock (creating the folder) until the block ends; yield the lock file.

    Raises:
        RunFolderBusy: another process holds it; the message names the folder and the
            holder's pid and host.

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmpdir, hold_run_folder(tmpdir) as lock:
        ...     try:
        ...         with hold_run_folder(tmpdir):
        ...             pass
        ...     except RunFolderBusy as error:
        ...         print(type(error).__name__, lock.name)
        RunFolderBusy .run.lock
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        locked = _lock(fd, folder, path)
        if locked:
            since = datetime.now(UTC).isoformat(timespec="seconds")
            record = {"pid": os.getpid(), "host": socket.gethostname(), "since": since}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        try:
            yield path
        finally:
            if locked:
                os.ftruncate(fd, 0)  # released: the file names no holder
    finally:
        os.close(fd)  # releases the lock


def _lock(fd: int, folder: Path, path: Path) -> bool:
    """Take the lock on ``fd``: ``True``; ``False`` where the file system has no locks (with a
    warning: the run goes on unguarded).

    Raises:
        RunFolderBusy: another process holds it.
    """
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError as error:
        if error.errno in _NO_LOCKS:
            _log.warning(
                "run_dir=%r: its file system cannot lock %s (%s); running without the "
                "one-writer guard",
                str(folder),
                path,
                os.strerror(error.errno),
            )
            return False
        if error.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise
    raise RunFolderBusy(
        f"run_dir={str(folder)!r} is in use by another process: {_holder_of(fd)} holds "
        f"{path}; a second writer would mix two runs' results and checkpoints (wait "
        "for it to end, or stop it, then resume=auto)"
    )


@contextlib.contextmanager
def hold_run_folders(cfg: DictConfig) -> Iterator[list[Path]]:
    """Hold the run folders ``cfg`` trains into for the block: ``run_dir`` and, for a list of
    seeds, each ``run_dir/seed<k>``. Yields the lock files.

    A named resume (``resume=<run_dir>``) of a folder that does not exist takes no lock and
    creates nothing: the resume itself is then refused.

    Raises:
        RunFolderBusy: another process holds one of them (what was taken is released).
    """
    run_dir = Path(str(cfg.run_dir))
    named_resume = cfg.resume is not None and str(cfg.resume) != "auto"
    if named_resume and not run_dir.is_dir():
        yield []
        return
    folders = [run_dir]
    if not isinstance(cfg.seed, int):
        folders += [Path(str(one.run_dir)) for one in seed_configs(cfg)]
    with contextlib.ExitStack() as stack:
        yield [stack.enter_context(hold_run_folder(folder)) for folder in folders]
