"""Metrics on synthetic trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from xval.harness.metrics import control_effort, energy_balance, model_energy_gap, residual_series, trajectory_errors
from xval.harness.results import Trajectory


def _traj(t, q, qd, u, H, E=None):
    return Trajectory(t=t, x=np.column_stack([q, qd]), u=u, H=H, engine_energy=E)


def test_trajectory_errors_known_answer():
    t = np.arange(11) * 0.1
    q_ref = np.zeros((11, 2))
    q = np.zeros((11, 2))
    q[:, 0] = 0.002 * np.arange(11)  # grows 2 mrad per step: max 0.02 at the end
    q[5, 1] = -0.5
    z = np.zeros((11, 2))
    ref = _traj(t, q_ref, z, z, np.zeros(11))
    run = _traj(t, q, z, z, np.zeros(11))
    m = trajectory_errors(run, ref, tol_rad=0.0105)
    assert m["max_abs_error_rad"] == pytest.approx(0.5)
    assert m["q_max"] == pytest.approx([0.02, 0.5])
    assert m["q_rms"][1] == pytest.approx(0.5 / np.sqrt(11))
    assert m["final_q"] == pytest.approx([0.02, 0.0])
    # first exceedance: joint 2 at t = 0.5 s
    assert m["first_exceed_s"] == pytest.approx(0.5)


def test_trajectory_errors_refuse_different_grids():
    a = _traj(np.array([0.0, 0.1]), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2))
    b = _traj(np.array([0.0, 0.2]), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2))
    with pytest.raises(ValueError):
        trajectory_errors(a, b, tol_rad=1.0)


def test_energy_balance_exact_for_a_held_torque():
    # a unit mass pushed by a constant force F from rest: q = F t^2 / 2, H = (F t)^2 / 2 = F q
    F, dt = 2.0, 0.01
    t = np.arange(101) * dt
    q = F * t**2 / 2
    qd = F * t
    H = 0.5 * qd**2
    u = np.full((101, 1), F)
    m = energy_balance(_traj(t, q[:, None], qd[:, None], u, H))
    assert m["balance_residual_max_J"] < 1e-12
    assert m["work_total_J"] == pytest.approx(F * q[-1])
    assert m["drift_max_J"] == pytest.approx(H[-1])


def test_energy_balance_sees_a_leak():
    t = np.arange(5) * 0.1
    H = np.array([1.0, 0.9, 0.8, 0.7, 0.6])  # loses 0.1 J per interval with no work
    z = np.zeros((5, 1))
    m = energy_balance(_traj(t, z, z, z, H))
    assert m["balance_residual_max_J"] == pytest.approx(0.1)
    assert m["balance_residual_cumulative_J"] == pytest.approx(-0.4)
    r, W = residual_series(_traj(t, z, z, z, H))
    assert np.allclose(r, -0.1) and np.allclose(W, 0.0)


def test_control_effort_zero_order_hold():
    t = np.array([0.0, 0.5, 1.5])
    u = np.array([[2.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    z = np.zeros((3, 2))
    # |u0|^2 * 0.5 + |u1|^2 * 1.0 = 4 * 0.5 + 2 * 1.0
    assert control_effort(_traj(t, z, z, u, np.zeros(3))) == pytest.approx(4.0)


def test_model_energy_gap():
    t = np.arange(3.0)
    z = np.zeros((3, 1))
    H = np.array([1.0, 2.0, 3.0])
    E = np.column_stack([H - 0.5, np.full(3, 0.5 + 1e-3)])
    m = model_energy_gap(_traj(t, z, z, z, H, E))
    assert m["max_abs_J"] == pytest.approx(1e-3)
    assert model_energy_gap(_traj(t, z, z, z, H))["max_abs_J"] is None
