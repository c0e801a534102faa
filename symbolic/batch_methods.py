"""The batch methods of a compiled model: one call evaluates K states.

A mixin of :class:`xval.symbolic.model.CompiledModel` (it uses the model's
evaluator ``_ev`` and parameters ``a``).  Where the library has vector
kernels (:mod:`xval.symbolic.vector_kernel`) and the CPU their instruction
set, a batch goes through them, ``lanes`` states at a time, with the same bits
as one-state calls.  ``fast=True`` uses libmvec's vector ``sin``/``cos``
instead, within 3 ulp of the C library's per trigonometric call
(``meta["vector_kernels"]["fast_ulp"]``); the results then differ from the
exact ones by rounding only (measured: at most 1.2e-14 of the largest entry
of a state for M, F, id and the energies, 6e-17 cond(M) for forward
dynamics, ``tests/test_batch_kernels.py``).  It is the exact path wherever
there is no fast one.  The harness (simulation energies, checks,
identification) calls the exact default.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class BatchMethods:
    """``*_many``, ``mass_matrices``, ``biases``, ``energies``: K states per call."""

    _ev: Any
    a: np.ndarray

    def _batch(self, name: str, fast: bool) -> Any:
        """The evaluator's callable of ``name``: its ``<name>_fast`` variant if asked for and there is one."""
        if fast:
            fn = getattr(self._ev, name + "_fast", None)
            if fn is not None:
                return fn
        return getattr(self._ev, name)

    def forward_dynamics_many(self, Q: np.ndarray, QD: np.ndarray, TAU: np.ndarray, a: np.ndarray | None = None,
                              out: np.ndarray | None = None, fast: bool = False) -> np.ndarray:
        """Joint accelerations at many states, shape (K, n)."""
        return self._batch("fd", fast)(_rows(Q), _rows(QD), _rows(TAU), self.a if a is None else a, out)

    def inverse_dynamics_many(self, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray, a: np.ndarray | None = None,
                              out: np.ndarray | None = None, fast: bool = False) -> np.ndarray:
        """Joint torques at many states, shape (K, n)."""
        return self._batch("id", fast)(_rows(Q), _rows(QD), _rows(QDD), self.a if a is None else a, out)

    def energies(self, Q: np.ndarray, QD: np.ndarray, a: np.ndarray | None = None, fast: bool = False) -> np.ndarray:
        """``[T, U, H]`` at many states, shape (K, 3)."""
        e = self._batch("energy", fast)(_rows(Q), _rows(QD), self.a if a is None else a)
        e[:, 1:] += self.potential_offset  # type: ignore[attr-defined]
        return e

    def mass_matrices(self, Q: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None, fast: bool = False) -> np.ndarray:
        """``M`` at many configurations, shape (K, n, n)."""
        return self._batch("M", fast)(_rows(Q), self.a if a is None else a, out)

    def biases(self, Q: np.ndarray, QD: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None,
               fast: bool = False) -> np.ndarray:
        """``F`` at many states, shape (K, n)."""
        return self._batch("F", fast)(_rows(Q), _rows(QD), self.a if a is None else a, out)

    def phi_d_many(self, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Dynamic regressor at many states, shape (K, n, n_base)."""
        return self._ev.phi_d(_rows(Q), _rows(QD), _rows(QDD), out)

    def phi_e_many(self, Q: np.ndarray, QD: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Energy regressor at many states, shape (K, n_base)."""
        return self._ev.phi_e(_rows(Q), _rows(QD), out)


def _rows(X: Any) -> Any:
    """A batch argument: a 1-D array is one state of a batch of one (the batch methods always return a batch)."""
    return X[None, :] if isinstance(X, np.ndarray) and X.ndim == 1 else X
