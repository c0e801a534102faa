"""Ctrl-C that always stops a run, even through libraries that swallow it.

SciPy's DOPRI5 and CasADi's CVODES call back into Python and turn a
KeyboardInterrupt raised there into a failed solver step, which a run would
record as "failed" and carry on.  :class:`SigintLatch` remembers the signal so
that the run can raise it again at its next checkpoint, and holds it back
(:meth:`SigintLatch.deferred`) while a worker process is started and recorded,
so that no worker is ever started without being stopped again.

:func:`guard_startup` covers the command's own start: a Ctrl-C while
``xval`` still imports its modules ends it with exit 130 and one line, never
a traceback (nothing is written before the command runs).

SIGTERM (a CI job's timeout, ``kill``) stops the command the same way, exit
143: from :func:`started` on it is turned into a SIGINT to this process, so
the latch, the held-back steps and the cleanup are Ctrl-C's own
(:func:`stop_status` gives the exit status and the word for the message).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from types import FrameType, TracebackType

#: Exit status of a command stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
INTERRUPTED_EXIT = 130
#: Exit status of a command stopped by SIGTERM (128 + SIGTERM).
TERMINATED_EXIT = 143

_terminated = {"seen": False}  # a SIGTERM reached this process


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    """SIGTERM: remembered, and handled as the Ctrl-C it is sent on as (held back where a Ctrl-C would be)."""
    _terminated["seen"] = True
    os.kill(os.getpid(), signal.SIGINT)


def stop_status() -> tuple[int, str]:
    """``(exit status, word)`` of a command that a KeyboardInterrupt stops: ``(143, "terminated")`` after a SIGTERM, else ``(130, "interrupted")``."""
    return (TERMINATED_EXIT, "terminated") if _terminated["seen"] else (INTERRUPTED_EXIT, "interrupted")


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class SigintLatch:
    """A context that latches SIGINT for the duration of one run.

    Installed only in the main thread and only over Python's default handler
    (a caller's own handler is left alone).  :meth:`check` raises
    KeyboardInterrupt once the signal has been seen.
    """

    def __init__(self) -> None:
        self.fired = False
        self._prev: object = None
        self._installed = False
        self._holding = 0  # nesting depth of deferred()
        self._held = False  # a Ctrl-C came while holding

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        self.fired = True
        if self._holding:
            self._held = True
            return
        raise KeyboardInterrupt

    def __enter__(self) -> "SigintLatch":
        if _main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._prev = signal.signal(signal.SIGINT, self._on_sigint)
            self._installed = True
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._prev)  # type: ignore[arg-type]
            self._installed = False

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed since the run began."""
        if self.fired:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Hold a Ctrl-C back until the block ends, then raise it (a block that raises keeps its own exception).

        For steps that must not be cut in two: forking a worker and recording
        it for cleanup, stopping the workers.  SIGINT is also blocked in the
        signal mask, so a worker forked inside starts (and stays) with it
        blocked: a Ctrl-C at the terminal, which reaches the whole process
        group, interrupts this process only, and this process stops its
        workers.  Outside the main thread, or with the latch not installed
        (a caller's own SIGINT handler), the block runs unchanged.
        """
        if not (self._installed and _main_thread()):
            yield
            return
        self._holding += 1
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a pending SIGINT is handled now: held, not raised
            self._holding -= 1
        if self._held and not self._holding:
            self._held = False
            raise KeyboardInterrupt


class _StartupGuard:
    """SIGINT or SIGTERM while the command starts: one line on stderr and exit 130 or 143 at once (see :func:`guard_startup`)."""

    def __init__(self) -> None:
        self.active = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        code, word = (TERMINATED_EXIT, b"terminated") if signum == signal.SIGTERM else (INTERRUPTED_EXIT, b"interrupted")
        os.write(2, b"xval: " + word + b" while starting; nothing was written\n")
        os._exit(code)  # only imports have run: no file is open for writing, no worker exists


_GUARD = _StartupGuard()


def guard_startup() -> bool:
    """Until :func:`started`, end this process with exit 130 on Ctrl-C (the command's modules are still importing).

    Installed only in the main thread, over Python's default handler, once
    (True when this call installed it).  Without it a Ctrl-C in the first
    second of ``xval`` ends it with a traceback and a death by SIGINT.
    """
    if _GUARD.active or not _main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return False
    signal.signal(signal.SIGINT, _GUARD)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _GUARD)
    _GUARD.active = True
    return True


def started() -> None:
    """Give SIGINT back to Python's default handler (KeyboardInterrupt) if :func:`guard_startup` holds it, and route SIGTERM to it.

    SIGTERM is routed only in the main thread and over the default action
    (or the startup guard): a caller's own handler is left alone.
    """
    if not _main_thread():
        return
    _terminated["seen"] = False
    if _GUARD.active:
        if signal.getsignal(signal.SIGINT) is _GUARD:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        _GUARD.active = False
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, _GUARD):
        signal.signal(signal.SIGTERM, _on_sigterm)


def finished() -> None:
    """Give SIGTERM its default action back if :func:`started` routed it (a command run inside another program, e.g. a test, leaves it as it was)."""
    if _main_thread() and signal.getsignal(signal.SIGTERM) is _on_sigterm:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
