"""The writer's lock of an output folder: ``fcntl.flock`` on the sibling ``.OUT.lock``.

One xval process at a time writes a given folder.  The lock is re-entrant
within a process (the CLI takes it before any work, the publisher again when
it writes), records the holder's pid for the message a second writer gets,
and its file is removed on release (after checking, under the lock, that the
name still points to the locked file, so a waiting process never locks a
file that was just removed).  A forked worker inherits the lock but never
removes it.  The kernel drops the lock of a killed process.
"""

from __future__ import annotations

import atexit
import fcntl
import os
import threading
from dataclasses import dataclass
from pathlib import Path

from xval.harness.errors import UsageError
class RunFolderBusy(UsageError):
    """Another xval process is writing the same output folder (exit 2)."""


@dataclass
class _Held:
    fd: int
    path: Path
    count: int
    owner: int


_HELD: dict[str, _Held] = {}
_HELD_GUARD = threading.Lock()


def _lock_path(out: Path) -> Path:
    return out.with_name(f".{out.name}.lock")


def acquire(out: Path, shown: str | Path) -> None:
    """Take the writer's lock of ``out`` (re-entrant within this process)."""
    with _HELD_GUARD:
        held = _HELD.get(str(out))
        if held is not None and held.owner == os.getpid():
            held.count += 1
            return
        path = _lock_path(out)
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise RunFolderBusy(f"another xval run is writing {shown} (pid {pid}); wait for it or choose another --out") from None
            except BaseException:
                os.close(fd)
                raise
            try:  # the previous holder may have removed the file between our open and our lock
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[str(out)] = _Held(fd, path, 1, os.getpid())


def release_lock(out: Path) -> None:
    """Give back one hold of ``out``'s lock; the last one removes the lock file and unlocks."""
    with _HELD_GUARD:
        held = _HELD.get(str(out))
        if held is None:
            return
        held.count -= 1
        if held.count > 0:
            return
        del _HELD[str(out)]
        if held.owner == os.getpid():  # a forked worker never removes its parent's lock
            try:
                if os.stat(held.path).st_ino == os.fstat(held.fd).st_ino:
                    os.unlink(held.path)
            except OSError:
                pass
        os.close(held.fd)


@atexit.register
def _release_all() -> None:
    for key in list(_HELD):
        _HELD[key].count = 1
        release_lock(Path(key))
