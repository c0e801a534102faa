"""SciPy's DOPRI5 restarted on one interval at a time, with a right-hand side whose exceptions stop it.

SciPy's ``ode('dopri5')`` swallows an exception raised in the right-hand side and keeps
calling it until ``nsteps`` is spent: a Ctrl-C would hang a run for minutes.  Here the
exception is kept, the solver stopped through ``solout``, and the exception raised again
from :meth:`IntervalDopri5.integrate`.  The reference and the work its friction dissipates
(:mod:`xval.harness.reference_runs`, :mod:`xval.harness.reference_dissipation`) both
integrate through it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: DOPRI5's step budget per interval.
NSTEPS = 1_000_000


class IntervalDopri5:
    """DOPRI5 (Hairer's, through SciPy) on ``y' = fun(y)``, ``y`` of size ``dim``, one interval per call.

    Parameters
    ----------
    fun : callable
        The right-hand side of the state alone (time-invariant over an interval: a held input
        is the caller's closure).
    dim : int
        Size of the state.
    rtol, atol : float
        DOPRI5's tolerances.
    """

    def __init__(self, fun: Callable[[np.ndarray], np.ndarray], dim: int, *, rtol: float, atol: float) -> None:
        from scipy.integrate import ode

        self._pending: list[BaseException] = []
        zeros = np.zeros(dim)

        def rhs(_t: float, y: np.ndarray) -> np.ndarray:
            if self._pending:
                return zeros
            try:
                return fun(y)
            except BaseException as exc:  # KeyboardInterrupt included
                self._pending.append(exc)
                return zeros

        self._solver = ode(rhs).set_integrator("dopri5", rtol=rtol, atol=atol, nsteps=NSTEPS)
        self._solver.set_solout(lambda t, y: -1 if self._pending else 0)

    def integrate(self, y0: np.ndarray, t0: float, t1: float) -> np.ndarray | None:
        """``y(t1)`` from ``y(t0) = y0``; None if DOPRI5 failed (:attr:`return_code`).

        Raises
        ------
        BaseException
            Whatever the right-hand side raised (a ``KeyboardInterrupt`` included).
        """
        self._solver.set_initial_value(y0, t0)
        y = self._solver.integrate(t1)
        if self._pending:
            raise self._pending.pop()
        return y if self._solver.successful() else None

    @property
    def return_code(self) -> int:
        """DOPRI5's return code of the last interval."""
        return int(self._solver.get_return_code())
