"""Progress on the terminal for commands that take over a second.

Long-running functions take a ``progress: Callable[[str], None]`` callback
and call it with a short message ("passive: mujoco") each time a step
starts or ends.  :class:`Progress` is that callback for the command line: a
status line on stderr, rewritten in place, only when stderr is a terminal
and ``--quiet`` was not given.  Piped or redirected output never holds a
progress character.
"""

from __future__ import annotations

import sys
import time
from typing import Self, TextIO


def silent(msg: str) -> None:
    """The progress callback that reports nothing."""


def wanted(quiet: bool = False, stream: TextIO | None = None) -> bool:
    """Whether to show progress: not ``--quiet`` and ``stream`` (default stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return not quiet and stream.isatty()
    except (AttributeError, ValueError):  # a closed or file-like stream without isatty
        return False


class Progress:
    """A one-line status on a terminal: ``xval LABEL [k/total] message  (elapsed s)``.

    Parameters
    ----------
    label
        The command ("sweep", "identify").
    total
        Steps expected (each call counts one), or None when unknown.
    enabled
        False makes every call a no-op (see :func:`wanted`).
    stream
        Where to write; stderr by default.
    """

    def __init__(self, label: str, total: int | None = None, enabled: bool = True, stream: TextIO | None = None) -> None:
        self.label = label
        self.total = total
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.t0 = time.perf_counter()
        self._shown = False

    def __call__(self, msg: str) -> None:
        """One step: count it and show ``msg``."""
        if not self.enabled:
            return
        self.done += 1
        count = f" [{min(self.done, self.total)}/{self.total}]" if self.total else ""
        line = f"xval {self.label}{count} {msg}  ({time.perf_counter() - self.t0:.1f} s)"
        self.stream.write("\r\x1b[2K" + line)  # back to the line start, clear it, rewrite
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        """Clear the status line (the command's own output follows on a clean line)."""
        if self.enabled and self._shown:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._shown = False

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
