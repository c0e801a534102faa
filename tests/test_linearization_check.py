"""Discrete (Ad, Bd) at the upright operating point: symbolic step Jacobians against the engines' one-step maps."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from engine_helpers import DESCRIPTION, require_engine
from xval.harness.linearization_check import (
    DEFAULT_TIMESTEP,
    discretize_euler,
    discretize_rk4,
    run_linearization_check,
)
from xval.symbolic.model import load_model

# Measured (eps_x = 1e-5, eps_u = 1e-3 N m, h = 1.05 ms): max|dAd| 7e-12 (FD truncation ~eps^2 and
# roundoff in q ~ pi/2), max|dBd| 8e-14, identical in all three engines.  Tolerances leave ~100x.
A_TOL = 1e-9
B_TOL = 1e-11


@pytest.fixture(scope="module")
def model():  # type: ignore[no-untyped-def]
    return load_model(DESCRIPTION)


def _step_fd(step, x0: np.ndarray, n_act: int, act: tuple[int, ...], eps: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    n2 = len(x0)
    Ad = np.column_stack([(step(x0 + eps * e, np.zeros(n2 // 2)) - step(x0 - eps * e, np.zeros(n2 // 2))) / (2 * eps) for e in np.eye(n2)])
    cols = []
    for j in act:
        du = np.zeros(n2 // 2)
        du[j] = 1e-3
        cols.append((step(x0, du) - step(x0, -du)) / 2e-3)
    return Ad, np.column_stack(cols)


def test_euler_closed_form_is_the_step_jacobian(model) -> None:  # type: ignore[no-untyped-def]
    """The closed form equals central differences of a semi-implicit Euler step of state_derivative."""
    h, n = DEFAULT_TIMESTEP, model.n

    def step(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        qdd = model.state_derivative(x, tau)[n:]
        qd = x[n:] + h * qdd
        return np.concatenate([x[:n] + h * qd, qd])

    Ad, Bd = discretize_euler(*model.linearization(), h)
    Afd, Bfd = _step_fd(step, model.op, len(model.actuated), model.actuated)
    assert np.abs(Ad - Afd).max() < A_TOL
    assert np.abs(Bd - Bfd).max() < B_TOL


def test_rk4_casadi_jacobian_matches_central_differences(model) -> None:  # type: ignore[no-untyped-def]
    h, f = DEFAULT_TIMESTEP, model.state_derivative

    def step(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        k1 = f(x, tau)
        k2 = f(x + h / 2 * k1, tau)
        k3 = f(x + h / 2 * k2, tau)
        k4 = f(x + h * k3, tau)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    Ad, Bd = discretize_rk4(model, h)
    Afd, Bfd = _step_fd(step, model.op, len(model.actuated), model.actuated)
    assert np.abs(Ad - Afd).max() < A_TOL
    assert np.abs(Bd - Bfd).max() < B_TOL
    Ae, Be = discretize_euler(*model.linearization(), h)
    assert np.abs(Ad - Ae).max() > 1e-6  # the two schemes differ at O(h^2): the comparison can tell them apart


@pytest.mark.parametrize("engine", [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ("mujoco", "dart", "bullet")])
def test_engine_step_jacobian_matches_symbolic(engine: str) -> None:
    require_engine(engine)
    res = run_linearization_check(DESCRIPTION, engines=(engine,))
    r = res["engines"][engine]
    assert r["available"] and r["reference"] == "euler"
    assert r["A_max_abs_diff"] < A_TOL, r
    assert r["B_max_abs_diff"] < B_TOL, r
    assert np.shape(r["Ad"]) == (8, 8) and np.shape(r["Bd"]) == (8, 2)
    json.dumps(res, allow_nan=False)
    if engine == "mujoco":
        assert "mjd_transitionFD" in r["method_A"]
        assert "mjd_transitionFD" in r["method_A"] and "centred differences" in r["method_B"]
        assert r["A_mjd_vs_by_hand"] < 1e-12


@pytest.mark.mujoco
def test_mujoco_rk4_step_jacobian_matches_symbolic() -> None:
    require_engine("mujoco")
    r = run_linearization_check(DESCRIPTION, integrator="rk4", engines=("mujoco",))["engines"]["mujoco"]
    assert r["reference"] == "rk4" and r["integrator"] == "rk4"
    assert "does not support RK4" in r["method_A"]
    assert r["A_max_abs_diff"] < A_TOL
    assert r["B_max_abs_diff"] < B_TOL


def test_unavailable_engine_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pybullet", None)
    r = run_linearization_check(DESCRIPTION, engines=("bullet",))["engines"]["bullet"]
    assert r == {"available": False, "reason": r["reason"], "install": "pip install pybullet"}
