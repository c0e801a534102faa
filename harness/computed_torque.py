"""Computed torque: a fully actuated robot following a joint trajectory.

The law, evaluated by the symbolic model at each control instant ``t_k`` on
the simulator's own state and held until ``t_{k+1}`` (as the LQ law is)::

    tau = M(q) (qdd_d + Kp (q_d - q) + Kd (qd_d - qd)) + h(q, qd)

with ``h = C(q, qd) qd + V qd + G(q)`` (the model's ``bias``) and
``Kp = w^2``, ``Kd = 2 zeta w`` (:data:`xval.harness.defaults.TRACK_OMEGA`,
:data:`xval.harness.defaults.TRACK_ZETA`): with a perfect model and continuous
control the error obeys ``e'' + Kd e' + Kp e = 0``; what remains is the hold.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from xval.harness.defaults import TRACK_OMEGA, TRACK_ZETA
from xval.harness.scenarios import Trajectory


def computed_torque(model: Any, trajectory: Trajectory, *, omega: float = TRACK_OMEGA, zeta: float = TRACK_ZETA) -> Callable[[float, np.ndarray], np.ndarray]:
    """The law as ``command(t, x) -> tau`` (s, ``[q, qd]`` -> shape (n,), N m or N) about the model's op."""
    n = model.n
    q_op = np.asarray(model.op[:n], dtype=float)
    kp, kd = omega**2, 2 * zeta * omega

    def command(t: float, x: np.ndarray) -> np.ndarray:
        q, qd = x[:n], x[n:]
        q_d, qd_d, qdd_d = trajectory.at(t, q_op)
        v = qdd_d + kp * (q_d - q) + kd * (qd_d - qd)
        M = np.asarray(model.mass_matrix(q), dtype=float).reshape(n, n)
        return M @ v + np.asarray(model.bias(q, qd), dtype=float).reshape(n)

    return command


def tracking_error(t: np.ndarray, x: np.ndarray, trajectory: Trajectory, q_op: np.ndarray) -> float:
    """Largest ``|q(t_k) - q_d(t_k)|`` over a run's control instants (rad or m); NaN rows ignored."""
    n = q_op.size
    good = np.all(np.isfinite(x), axis=1)
    if not good.any():
        return float("nan")
    err = [np.abs(x[k, :n] - trajectory.at(float(t[k]), q_op)[0]).max() for k in np.flatnonzero(good)]
    return float(max(err))
