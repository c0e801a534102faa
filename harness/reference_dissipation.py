"""The work joint friction dissipates, integrated beside the reference's own integration.

The energy balance ``dH_k - W_k + W_d,k = 0`` needs ``W_d,k``, the friction's work over each
control interval.  From the samples alone (:func:`xval.harness.metrics_dissipation.dissipated_work`)
it is integrated on the cubic interpolant of ``(q, qd)``, whose error is O(h^4 q^(4)) per
interval: on the Panda's passive fall (a 9-joint arm, damped, at h = 10 ms) that is 9.9e-5 J,
far above the reference's own error (9.1e-12 J with the exact ``W_d``; the quintic through
``qdd`` at both ends still misses by 4.2e-6 J), and the balance then judges the interpolant,
not the reference.

Here ``W_d`` is a state of its own: from each sample ``x_k`` the reference's right-hand side
(:func:`reference_rhs`, the one the reference integrates) is integrated over ``[t_k, t_k + dt]``
with the input ``u_k`` held, together with ``W_d' = qd . f(qd)`` (the friction force of
:meth:`xval.harness.metrics_dissipation.JointFriction.torque`, with the reference's regularised
Coulomb law), by the same integrator (SciPy's ``ode('dopri5')``) at the same tolerances,
restarted at every sample as the reference is.  The error control then sees ``2n + 1``
components instead of ``2n``, so its steps differ slightly from the reference's:
:attr:`Dissipation.state_gap` says how far the re-integrated end states land from the next
samples (the reference's tolerance, ~1e-12; a different right-hand side would show there).
A model without friction integrates nothing (:func:`reference_dissipation` returns None).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from xval.harness.defaults import COULOMB_EPS
from xval.harness.interval_dopri5 import IntervalDopri5
from xval.harness.isolation import heartbeat
from xval.harness.metrics_dissipation import JointFriction
from xval.harness.results import Trajectory
from xval.symbolic.model import CompiledModel

#: How the dissipated work of the reference was obtained, for its ``info["settings"]``.
SETTING = {
    "value": "integrated beside the reference: W_d' = qd . f(qd) with the same right-hand side, DOPRI5, rtol and atol, "
             "restarted at every control instant with the held input",
    "default": "estimated from the samples (cubic Hermite interpolant of q, qd per interval)",
    "why": "the interpolant's O(h^4) error on a fast damped joint exceeds the reference's own error",
}


def reference_friction(model: CompiledModel) -> JointFriction:
    """The model's joint friction with the Coulomb law the reference integrates (``COULOMB_EPS``)."""
    return JointFriction.of_model(model, COULOMB_EPS)


def reference_rhs(model: CompiledModel, friction: JointFriction) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The reference's ``f(x, u)``: the model's state derivative, its exact Coulomb term traded for ``friction``'s law.

    The symbolic model has ``Fs sign(qd)``; the input is corrected by ``Fs (sign(qd) - law(qd))``
    (:meth:`JointFriction.coulomb_sign`), so the dynamics see ``Fs law(qd)``.  Without Coulomb
    friction it is ``model.state_derivative`` itself.
    """
    n = model.n
    fs = friction.coulomb
    if not fs.any():
        return model.state_derivative

    def f(y: np.ndarray, u: np.ndarray) -> np.ndarray:
        qd = y[n:]
        return model.state_derivative(y, u + fs * (np.sign(qd) - friction.coulomb_sign(qd)))

    return f


@dataclass(frozen=True)
class Dissipation:
    """The dissipated work of a run, integrated beside it.

    Attributes
    ----------
    work : numpy.ndarray, shape (K+1,)
        Work the friction took out over the interval ending at ``t[k]``, J; 0 at k = 0, NaN where
        the interval's samples are not finite.
    state_gap : float
        Largest ``|x(t_k + dt) - x_k+1|`` of the re-integrated intervals (rad, rad/s; NaN if none).
    """

    work: np.ndarray
    state_gap: float


def reference_dissipation(model: CompiledModel, traj: Trajectory, dt: float, *, rtol: float, atol: float,
                          friction: JointFriction | None = None) -> Dissipation | None:
    """``W_d`` per control interval of the reference run ``traj``, integrated as the module notes say.

    Parameters
    ----------
    model : CompiledModel
        The model the reference integrated.
    traj : Trajectory
        Its samples ``t``, ``x`` and held inputs ``u``.
    dt : float
        The control period; each interval is integrated from ``t_k`` to ``t_k + dt``, as the reference does.
    rtol, atol : float
        The reference's tolerances.
    friction : JointFriction, optional
        The friction with the law the reference integrated (default :func:`reference_friction`).

    Returns
    -------
    Dissipation or None
        None when the model has no friction (nothing is integrated).
    """
    friction = reference_friction(model) if friction is None else friction
    if not friction.any:
        return None
    n = model.n
    f = reference_rhs(model, friction)
    power = friction.power_fn()
    held = np.zeros(n)
    out = np.zeros(2 * n + 1)   # DOPRI5 copies what the right-hand side returns: one buffer serves every call

    def rhs(y: np.ndarray) -> np.ndarray:
        x = y[: 2 * n]
        out[: 2 * n] = f(x, held)
        out[2 * n] = power(x[n:])
        return out

    solver = IntervalDopri5(rhs, 2 * n + 1, rtol=rtol, atol=atol)   # as the reference: a Ctrl-C in f stops it
    t, x, u = np.asarray(traj.t, float), np.asarray(traj.x, float), np.asarray(traj.u, float)
    work = np.zeros(len(t))
    gaps: list[float] = []
    for k in range(len(t) - 1):
        if not (np.all(np.isfinite(x[k])) and np.all(np.isfinite(x[k + 1]))):
            work[k + 1] = np.nan
            continue
        held[:] = u[k]
        y = solver.integrate(np.concatenate((x[k], (0.0,))), t[k], t[k] + dt)   # W_d from 0 on every interval
        if y is None:
            work[k + 1] = np.nan
            continue
        work[k + 1] = y[2 * n]
        gaps.append(float(np.abs(y[: 2 * n] - x[k + 1]).max()))
        heartbeat()
    return Dissipation(work, max(gaps) if gaps else float("nan"))
