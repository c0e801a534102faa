"""Discrepancy metrics between runs: trajectory, control effort and energy balance.

All functions take plain arrays or :class:`~harness.results.Trajectory`
objects and return JSON-able dicts (floats, lists), so they can be tested on
synthetic trajectories with known answers.
"""

from __future__ import annotations

import math

import numpy as np

from harness.results import Trajectory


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


def energy_balance(traj: Trajectory) -> dict:
    """Energy balance of eq. (1) over every control interval.

    With the torque held over ``[t_k, t_k+1]`` the supplied work is exactly
    ``W_k = u_k . (q_k+1 - q_k)``; the residual is ``dH_k - W_k`` (J).

    Returns
    -------
    dict
        ``balance_residual_max_J`` (max |residual|), ``balance_residual_cumulative_J``
        (sum of residuals, signed), ``drift_max_J`` (max |H(t) - H(0)|),
        ``work_total_J``.
    """
    if len(traj.t) < 2:
        return {"balance_residual_max_J": None, "balance_residual_cumulative_J": None, "drift_max_J": None, "work_total_J": 0.0}
    r, W = residual_series(traj)
    dH = traj.H - traj.H[0]
    return {
        "balance_residual_max_J": _f(np.nanmax(np.abs(r))),
        "balance_residual_cumulative_J": _f(np.nansum(r)),
        "drift_max_J": _f(np.nanmax(np.abs(dH))),
        "work_total_J": _f(np.nansum(W)),
        "H0_J": _f(traj.H[0]),
        "n_intervals": int(len(traj.t) - 1),
    }


def residual_series(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Per-interval ``(dH_k - W_k, W_k)``, each of shape (K,), J."""
    dq = np.diff(traj.q, axis=0)
    W = np.sum(traj.u[:-1] * dq, axis=1)
    return np.diff(traj.H) - W, W


def model_energy_gap(traj: Trajectory) -> dict:
    """The engine's own energy against the symbolic H on the same states (J)."""
    if traj.engine_energy is None:
        return {"engine_energy": False, "max_abs_J": None}
    E = traj.engine_energy.sum(axis=1)
    d = np.abs(E - traj.H)
    return {"engine_energy": True, "max_abs_J": _f(np.nanmax(d)), "max_rel": _f(np.nanmax(d) / max(np.nanmax(np.abs(traj.H)), 1e-300))}
