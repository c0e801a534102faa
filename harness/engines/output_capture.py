"""Capture what engine C/C++ code prints on file descriptors 1 and 2.

DART's logger and pybullet's import banner write straight to the process's
stdout/stderr, past Python.  Loads run inside :func:`capture_fds`; the known
harmless notices are dropped and anything else is written back to stderr,
so a real warning is never hidden.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass

#: Notices that are known to be harmless (see the model README files).
HARMLESS = (
    # DART: a massless virtual link (link3) or the fixed base carries zero mass by design
    re.compile(r"A negative or zero mass \[0\] is set to BodyNode \[[^\]]+\]"),
    # pybullet prints its build date when imported
    re.compile(r"^pybullet build time: .*$"),
)


@dataclass
class Captured:
    """The text printed while capturing (filled in when the block ends)."""

    text: str = ""

    def unexpected(self) -> str:
        """The captured lines that are not known harmless notices."""
        lines = [ln for ln in self.text.splitlines() if ln.strip()]
        return "\n".join(ln for ln in lines if not any(p.search(ln) for p in HARMLESS))


@contextlib.contextmanager
def capture_fds() -> Iterator[Captured]:
    """Redirect fds 1 and 2 (C and C++ output included) into a temporary file."""
    out = Captured()
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover - no libc handle: do not capture
        yield out
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield out
        finally:
            libc.fflush(None)
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            out.text = tmp.read().decode("utf-8", "replace")


@contextlib.contextmanager
def quiet_known_notices() -> Iterator[Captured]:
    """Capture engine output, drop the known harmless notices, pass the rest to stderr."""
    with capture_fds() as cap:
        yield cap
    rest = cap.unexpected()
    if rest:
        os.write(2, (rest + "\n").encode())
