"""The LQ gain of List 5, cross-checked three ways, and the controller artifact."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from xval.harness.controller import LQController, design_lq

#: The paper's List 5, transcribed: Q = diag(12000, 3000, 5000, 1000, 800, 500, 500, 300), R = diag(1, 1), dt = 0.0084.
PAPER_DT = 0.0084
PAPER_Q = (12000.0, 3000.0, 5000.0, 1000.0, 800.0, 500.0, 500.0, 300.0)
PAPER_R = (1.0, 1.0)


@pytest.fixture(scope="module")
def controller(pendulum_model, pendulum_bundle):
    A, B = pendulum_model.linearization()
    w = pendulum_bundle.controller
    return design_lq(A, B, pendulum_model.op, pendulum_model.actuated, pendulum_model.key, dt=w.dt, Q=w.Q, R=w.R)


def test_the_bundle_carries_list_5(pendulum_bundle):
    """The pendulum's bundle holds the paper's List 5 weights and period (known answer)."""
    w = pendulum_bundle.controller
    assert (w.dt, w.Q, w.R) == (PAPER_DT, PAPER_Q, PAPER_R)


def _gain_from_P(Phi, Gamma, R, P):
    # List 5: F = -(R + Gamma' P Gamma)^-1 Gamma' P Phi
    return -np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)


def test_gain_matches_scipy_dare(controller):
    P = scipy.linalg.solve_discrete_are(controller.Phi, controller.Gamma, controller.Q, controller.R)
    F = _gain_from_P(controller.Phi, controller.Gamma, controller.R, P)
    assert np.abs(F - controller.F).max() <= 1e-9 * np.abs(F).max()


def test_gain_matches_the_seeds_driccati_iteration(controller):
    # The seed's DRiccati: iterate the Riccati difference equation to its fixed point.
    Phi, Gamma, Q, R = controller.Phi, controller.Gamma, controller.Q, controller.R
    P = Q.copy()
    for _ in range(20000):
        K = np.linalg.solve(R + Gamma.T @ P @ Gamma, Gamma.T @ P @ Phi)
        P_next = Q + Phi.T @ P @ (Phi - Gamma @ K)
        P_next = (P_next + P_next.T) / 2
        if np.abs(P_next - P).max() <= 1e-14 * np.abs(P).max():
            P = P_next
            break
        P = P_next
    F = _gain_from_P(Phi, Gamma, R, P)
    assert np.abs(F - controller.F).max() <= 1e-9 * np.abs(F).max()


def test_zoh_discretisation_is_the_matrix_exponential(controller, pendulum_model):
    A, B = pendulum_model.linearization()
    n2, m = A.shape[0], B.shape[1]
    blk = np.zeros((n2 + m, n2 + m))
    blk[:n2, :n2], blk[:n2, n2:] = A * PAPER_DT, B * PAPER_DT
    E = scipy.linalg.expm(blk)
    assert np.allclose(E[:n2, :n2], controller.Phi, rtol=0, atol=1e-12)
    assert np.allclose(E[:n2, n2:], controller.Gamma, rtol=0, atol=1e-12)


def test_closed_loop_is_stable_and_weights_are_the_papers(controller):
    assert np.abs(controller.poles).max() < 1.0
    eig = np.linalg.eigvals(controller.Phi + controller.Gamma @ controller.F)
    assert np.allclose(np.sort_complex(eig), np.sort_complex(controller.poles), atol=1e-9)
    assert np.diag(controller.Q).tolist() == list(PAPER_Q)
    assert np.diag(controller.R).tolist() == list(PAPER_R)
    assert controller.dt == PAPER_DT
    # the open loop is unstable (an inverted pendulum): the controller does something
    assert np.abs(np.linalg.eigvals(controller.Phi)).max() > 1.0


def test_law_is_list_6(controller):
    x = controller.op + np.arange(8) * 0.01
    u = controller.command(x)
    assert u.shape == (4,)
    assert u[2] == 0.0 and u[3] == 0.0
    assert np.allclose(u[:2], controller.F @ (x - controller.op))


def test_artifact_round_trip(controller, tmp_path):
    path = controller.save(tmp_path / "ctrl.json")
    back = LQController.load(path)
    assert np.array_equal(back.F, controller.F)
    assert back.dt == controller.dt and back.model_key == controller.model_key
    assert np.array_equal(back.op, controller.op)


def test_cached_design_equals_a_fresh_one_and_survives_corruption(pendulum_model, controller):
    from xval.harness.controller import design_lq_cached
    from xval.symbolic.cache import cache_root

    A, B = pendulum_model.linearization()
    args = (A, B, pendulum_model.op, pendulum_model.actuated, pendulum_model.key)
    kw = {"dt": PAPER_DT, "Q": PAPER_Q, "R": PAPER_R}
    first = design_lq_cached(*args, **kw)
    again = design_lq_cached(*args, **kw)
    assert np.array_equal(first.F, controller.F) and np.array_equal(again.F, controller.F)
    assert np.array_equal(again.poles, controller.poles)
    for f in (cache_root() / "controllers").glob("*.json"):
        f.write_text("{not json")
    assert np.array_equal(design_lq_cached(*args, **kw).F, controller.F)
    # other weights are another design
    other = design_lq_cached(*args, dt=PAPER_DT, Q=tuple(2 * q for q in PAPER_Q), R=PAPER_R)
    assert not np.allclose(other.F, controller.F)
