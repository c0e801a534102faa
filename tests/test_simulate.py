"""Closed-loop runs: the paper's experiment on all four simulators, the reference, lock-step twins."""

from __future__ import annotations

import numpy as np
import pytest
from engine_helpers import require_engine

from xval.harness.controller import design_lq
from xval.harness.engines.registry import ENGINES
from xval.harness.report_schema import Tolerances
from xval.harness.run_files import read_npz, write_run_files
from xval.harness.lockstep import run_lockstep, scheme_for
from xval.harness.simulate import RunConfig, max_gap, run_engine
from xval.harness.reference_runs import REF_ATOL, REF_RTOL, run_cvodes, run_reference


@pytest.fixture(scope="module")
def setup(pendulum_model, pendulum_desc, pendulum_bundle):
    A, B = pendulum_model.linearization()
    w = pendulum_bundle.controller
    ctrl = design_lq(A, B, pendulum_model.op, pendulum_model.actuated, pendulum_model.key, dt=w.dt, Q=w.Q, R=w.R)
    return pendulum_model, pendulum_desc, ctrl, pendulum_bundle.scenarios, RunConfig(dt=ctrl.dt, substeps=8)


@pytest.fixture(scope="module")
def reference_lq(setup):
    model, _, ctrl, scen, cfg = setup
    return run_reference(model, ctrl, scen["lq"], cfg)


def test_reference_stabilizes_and_is_converged(setup, reference_lq):
    model, _, ctrl, scen, cfg = setup
    ref = reference_lq
    assert ref.status == "ok"
    assert len(ref.trajectory.t) == int(round(5.0 / ctrl.dt)) + 1
    assert np.abs(ref.trajectory.x[-1, :4] - model.op[:4]).max() < 1e-3
    tight = run_reference(model, ctrl, scen["lq"], cfg, rtol=REF_RTOL / 10, atol=REF_ATOL / 10)
    assert max_gap(ref, tight) < 1e-9
    # the convergence measure can fail: loose tolerances on the fast passive fall are caught
    p_ref = run_reference(model, ctrl, scen["passive"], cfg)
    p_loose = run_reference(model, ctrl, scen["passive"], cfg, rtol=1e-3, atol=1e-3)
    assert max_gap(p_ref, p_loose) > 1e-9


def test_reference_matches_cvodes(setup, reference_lq):
    model, _, ctrl, scen, cfg = setup
    cv = run_cvodes(model, ctrl, scen["lq"], cfg)
    assert max_gap(reference_lq, cv) < 1e-8


def test_reference_conserves_energy_when_passive(setup):
    model, _, ctrl, scen, cfg = setup
    ref = run_reference(model, ctrl, scen["passive"], cfg)
    H = ref.trajectory.H
    assert np.abs(H - H[0]).max() < 1e-9
    assert np.abs(ref.trajectory.u).max() == 0.0
    # the pendulum does fall: the run is not trivially at rest
    assert np.ptp(ref.trajectory.q[:, 2]) > 1.0


@pytest.mark.parametrize(
    "engine,integrator",
    [pytest.param(e.name, i.name, marks=getattr(pytest.mark, e.name)) for e in ENGINES for i in e.integrators if i.twin is not None],
)
def test_engine_stabilizes_and_matches_its_lockstep_twin(setup, reference_lq, engine, integrator):
    require_engine(engine)
    model, desc, ctrl, scen, _ = setup
    cfg = RunConfig(dt=ctrl.dt, substeps=8, integrators={engine: integrator})
    run = run_engine(engine, desc, model, ctrl, scen["lq"], cfg)
    assert run.status == "ok", run.reason
    assert np.abs(run.trajectory.x[-1, :4] - model.op[:4]).max() < 1e-3
    twin = run_lockstep(model, ctrl, scen["lq"], cfg, scheme_for(run.info), name=f"lockstep-{engine}")
    # the verdict's declared tolerance (Drake's implicit Euler stops its Newton iteration at ~1e-9 rad)
    assert max_gap(run, twin) < Tolerances().lockstep_gap_rad
    # the controller is called at exactly the same instants as the reference's
    assert np.array_equal(run.trajectory.t, reference_lq.trajectory.t)
    # and the engine reports its own energy, equal to the symbolic H on its states
    E = run.trajectory.engine_energy.sum(axis=1)
    assert np.abs(E - run.trajectory.H).max() < 1e-9


@pytest.mark.mujoco
def test_rk4_is_closer_to_the_reference_than_euler(setup, reference_lq):
    require_engine("mujoco")
    model, desc, ctrl, scen, _ = setup
    errs = {}
    for integ in ("euler", "rk4"):
        run = run_engine("mujoco", desc, model, ctrl, scen["lq"], RunConfig(dt=ctrl.dt, substeps=8, integrators={"mujoco": integ}))
        errs[integ] = max_gap(run, reference_lq)
    assert errs["rk4"] < 1e-6 < errs["euler"]



@pytest.mark.mujoco
def test_divergence_is_reported_and_stops_the_run(setup, monkeypatch):
    require_engine("mujoco")
    from xval.harness.engines import mujoco as mj_adapter

    model, desc, ctrl, scen, cfg = setup
    cls = next(v for v in vars(mj_adapter).values() if isinstance(v, type) and hasattr(v, "state") and hasattr(v, "step") and v.__module__ == mj_adapter.__name__)
    real_state = cls.state
    calls = {"n": 0}

    def nan_state(self):
        calls["n"] += 1
        q, qd = real_state(self)
        if calls["n"] > 50:
            q = q * np.nan
        return q, qd

    monkeypatch.setattr(cls, "state", nan_state)
    run = run_engine("mujoco", desc, model, ctrl, scen["lq"], cfg)
    assert run.status == "diverged"
    assert run.diverged_at == pytest.approx(51 * ctrl.dt)
    assert np.isfinite(run.trajectory.x).all()


def test_run_files_have_the_documented_columns(setup, reference_lq, tmp_path):
    _, desc, *_ = setup
    write_run_files(tmp_path, [reference_lq], desc)
    header = (tmp_path / "reference.csv").read_text().splitlines()[0]
    assert header == "t,q1,q2,q3,q4,qd1,qd2,qd3,qd4,u1,u2,u3,u4"
    log = np.loadtxt(tmp_path / "reference.sim-log")
    assert log.shape == (len(reference_lq.trajectory.t), 1 + 8 + 2)
    back = read_npz(tmp_path / "reference.npz")
    assert np.array_equal(back.x, reference_lq.trajectory.x)
    csv = np.loadtxt(tmp_path / "reference.csv", delimiter=",", skiprows=1)
    assert np.array_equal(csv[:, 1:9], reference_lq.trajectory.x)  # 17 digits: exact
