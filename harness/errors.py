"""The harness's errors: a bad command line, an engine that is missing or diverged.

They derive from :class:`xval.symbolic.errors.XvalError`, the one base of
every error a user can cause, so the command line reports each in one line
with its exit code.
"""

from __future__ import annotations

from xval.symbolic.errors import XvalError


class EngineUnavailable(XvalError):
    """A physics engine is not installed or failed to import."""

    def __init__(self, engine: str, reason: str, install: str) -> None:
        self.engine = engine
        self.reason = reason
        self.install = install
        super().__init__(f"engine '{engine}' is unavailable ({reason}); install it with: {install}")


class EngineDiverged(XvalError):
    """A simulation produced NaN or left its state bounds."""

    exit_code = 1

    def __init__(self, engine: str, t: float, reason: str) -> None:
        self.engine = engine
        self.t = float(t)
        self.reason = reason
        super().__init__(f"engine '{engine}' diverged at t = {t:.6g} s: {reason}")


class UsageError(XvalError):
    """A command-line argument is invalid."""
