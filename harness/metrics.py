"""Discrepancy metrics between runs: trajectory, control effort and energy balance.

All functions take plain arrays or :class:`xval.harness.results.Trajectory`
objects; the summaries return JSON-able dicts (floats, lists), the ``*_series``
functions arrays per control instant, so they can be tested on synthetic
trajectories with known answers.  The energy balance is computed once, in
:func:`energy_series`; the report's figures and the MCAP ``/<sim>/energy``
topic both read it.  With joint friction (a
:class:`xval.harness.metrics_dissipation.JointFriction`) the balance is
``dH_k - W_k + W_d,k = 0``: the work ``W_d`` the friction dissipates over the
interval is accounted: integrated beside the run where the trajectory carries it
(:mod:`xval.harness.reference_dissipation`), else estimated from the samples
(:mod:`xval.harness.metrics_dissipation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from xval.harness.metrics_dissipation import JointFriction, dissipated_work
from xval.harness.results import Trajectory


def _f(v: float) -> float | None:
    """A float for JSON (None for NaN)."""
    v = float(v)
    return None if math.isnan(v) else v


def trajectory_errors(run: Trajectory, ref: Trajectory, *, tol_rad: float) -> dict:
    """Errors of ``run`` against ``ref`` on their common control instants.

    Returns
    -------
    dict
        ``max_abs_error_rad`` (worst joint, q), per-joint ``q_max``, ``q_rms``,
        ``qd_max``, ``qd_rms``, ``final_q``, ``final_qd`` (rad, rad/s);
        ``first_exceed_s``: first time any |q error| > ``tol_rad`` (None if never);
        ``compared_until_s``.
    """
    k = min(len(run.t), len(ref.t))
    if k == 0:
        return {"max_abs_error_rad": None, "compared_until_s": 0.0}
    if not np.array_equal(run.t[:k], ref.t[:k]):
        raise ValueError("trajectories are on different time grids")
    n = ref.n
    e = run.x[:k] - ref.x[:k]
    eq, eqd = np.abs(e[:, :n]), np.abs(e[:, n:])
    over = np.nonzero(eq.max(axis=1) > tol_rad)[0]
    return {
        "max_abs_error_rad": _f(eq.max()),
        "max_abs_error_rad_s": _f(eqd.max()),
        "q_max": [_f(v) for v in eq.max(axis=0)],
        "q_rms": [_f(v) for v in np.sqrt((eq**2).mean(axis=0))],
        "qd_max": [_f(v) for v in eqd.max(axis=0)],
        "qd_rms": [_f(v) for v in np.sqrt((eqd**2).mean(axis=0))],
        "final_q": [_f(v) for v in eq[-1]],
        "final_qd": [_f(v) for v in eqd[-1]],
        "first_exceed_s": _f(run.t[over[0]]) if over.size else None,
        "tolerance_rad": tol_rad,
        "compared_until_s": _f(run.t[k - 1]),
    }


def error_series(run: Trajectory, ref: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """``(t, max_j |q_j - q_ref_j|)`` on the common instants."""
    k = min(len(run.t), len(ref.t))
    n = ref.n
    return run.t[:k], np.abs(run.x[:k, :n] - ref.x[:k, :n]).max(axis=1)


def control_effort(traj: Trajectory) -> float:
    """``integral |u|^2 dt`` with the zero-order hold: ``sum_k |u_k|^2 dt_k`` (N^2 m^2 s)."""
    if len(traj.t) < 2:
        return 0.0
    dt = np.diff(traj.t)
    return float((np.sum(traj.u[:-1] ** 2, axis=1) * dt).sum())


def energy_balance(traj: Trajectory, friction: JointFriction | None = None) -> dict:
    """Energy balance of eq. (1) over every control interval.

    With the torque held over ``[t_k, t_k+1]`` the supplied work is exactly
    ``W_k = u_k . (q_k+1 - q_k)``; the residual is ``dH_k - W_k + W_d,k`` (J),
    ``W_d`` the work dissipated by ``friction`` (0 without).

    Returns
    -------
    dict
        ``balance_residual_max_J`` (max |residual|), ``balance_residual_cumulative_J``
        (sum of residuals, signed), ``drift_max_J`` (max |H(t) - H(0)|),
        ``work_total_J``, ``dissipated_total_J``.
    """
    if len(traj.t) < 2:
        return {"balance_residual_max_J": None, "balance_residual_cumulative_J": None, "drift_max_J": None, "work_total_J": 0.0,
                "dissipated_total_J": 0.0}
    s = energy_series(traj, friction)
    r, W = s.residual[1:], s.work[1:]
    dH = traj.H - traj.H[0]
    return {
        "balance_residual_max_J": _f(np.nanmax(np.abs(r))),
        "balance_residual_cumulative_J": _f(np.nansum(r)),
        "drift_max_J": _f(np.nanmax(np.abs(dH))),
        "work_total_J": _f(np.nansum(W)),
        "dissipated_total_J": _f(np.nansum(s.dissipated)),
        "H0_J": _f(traj.H[0]),
        "n_intervals": int(len(traj.t) - 1),
    }


def residual_series(traj: Trajectory, friction: JointFriction | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-interval ``(dH_k - W_k + W_d,k, W_k)``, each of shape (K,), J (:func:`energy_series` without k = 0)."""
    s = energy_series(traj, friction)
    return s.residual[1:], s.work[1:]


@dataclass(frozen=True)
class EnergySeries:
    """The energy balance of eq. (1) at every control instant ``k = 0..K``, J.

    Attributes
    ----------
    H : numpy.ndarray, shape (K+1,)
        Symbolic ``T + U`` on the run's states.
    work : numpy.ndarray, shape (K+1,)
        Work supplied over the interval ending at ``t_k``, ``u_k-1 . (q_k - q_k-1)``; 0 at k = 0.
    dH : numpy.ndarray, shape (K+1,)
        ``H_k - H_k-1``; 0 at k = 0.
    residual : numpy.ndarray, shape (K+1,)
        ``dH - work + dissipated``; 0 at k = 0.
    work_total : numpy.ndarray, shape (K+1,)
        Running sum of ``work``.
    drift : numpy.ndarray, shape (K+1,)
        ``H - H_0 - work_total + dissipated_total``.
    engine_T, engine_U, engine_total : numpy.ndarray or None, shape (K+1,)
        The engine's own kinetic, potential and total energy (None without one).
    dissipated, dissipated_total : numpy.ndarray or None, shape (K+1,)
        Work the joint friction dissipated over the interval ending at ``t_k`` (0 at k = 0) and
        its running sum; zeros without friction (always set by :func:`energy_series`).
    """

    H: np.ndarray
    work: np.ndarray
    dH: np.ndarray
    residual: np.ndarray
    work_total: np.ndarray
    drift: np.ndarray
    engine_T: np.ndarray | None = None
    engine_U: np.ndarray | None = None
    engine_total: np.ndarray | None = None
    dissipated: np.ndarray | None = None
    dissipated_total: np.ndarray | None = None


def energy_series(traj: Trajectory, friction: JointFriction | None = None) -> EnergySeries:
    """The energy balance at every control instant (the one place it is computed).

    With the torque held over ``[t_k, t_k+1]`` the supplied work is exactly
    ``u_k . (q_k+1 - q_k)``; ``friction`` (None: none) dissipates the trajectory's own
    ``dissipated`` (integrated beside the run) where it has one, else
    :func:`xval.harness.metrics_dissipation.dissipated_work` on the samples.  Non-finite samples
    (a diverged run) propagate as NaN or inf without warnings.
    """
    K1 = len(traj.t)
    q = np.asarray(traj.q, float)[:K1]
    u = np.asarray(traj.u, float)[:K1]
    H = np.asarray(traj.H, float)[:K1]
    work = np.zeros(K1)
    dH = np.zeros(K1)
    Wd = np.zeros(K1)
    with np.errstate(invalid="ignore", over="ignore"):
        if K1 > 1:
            work[1:] = np.sum(u[:-1] * np.diff(q, axis=0), axis=1)
            dH[1:] = np.diff(H)
            if friction is not None and friction.any:
                if traj.dissipated is not None:   # integrated beside the run (harness.reference_dissipation)
                    Wd[1:] = np.asarray(traj.dissipated, float)[1:K1]
                else:
                    Wd[1:] = dissipated_work(np.asarray(traj.t, float)[:K1], q, np.asarray(traj.qd, float)[:K1], friction)
        residual = dH - work + Wd
        work_total = np.cumsum(work)
        Wd_total = np.cumsum(Wd)
        drift = H - H[0] - work_total + Wd_total if K1 else np.zeros(0)
        T = U = total = None
        if traj.engine_energy is not None:
            ee = np.asarray(traj.engine_energy, float)[:K1]
            T, U, total = ee[:, 0], ee[:, 1], ee.sum(axis=1)
    return EnergySeries(H, work, dH, residual, work_total, drift, T, U, total, Wd, Wd_total)


def model_energy_gap(traj: Trajectory) -> dict:
    """The engine's own energy against the symbolic H on the same states (J)."""
    if traj.engine_energy is None:
        return {"engine_energy": False, "max_abs_J": None}
    s = energy_series(traj)
    d = np.abs(s.engine_total - s.H)
    return {"engine_energy": True, "max_abs_J": _f(np.nanmax(d)), "max_rel": _f(np.nanmax(d) / max(np.nanmax(np.abs(traj.H)), 1e-300))}
