"""Ctrl-C that always stops a run, even through libraries that swallow it.

SciPy's DOPRI5 and CasADi's CVODES call back into Python and turn a
KeyboardInterrupt raised there into a failed solver step, which a run would
record as "failed" and carry on.  :class:`SigintLatch` remembers the signal so
that the run can raise it again at its next checkpoint.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType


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

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        self.fired = True
        raise KeyboardInterrupt

    def __enter__(self) -> "SigintLatch":
        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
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
