"""The dissipated work W_d in every energy verdict (issue 16), and Pinocchio's Coulomb in its forward dynamics.

The SCARA pendulum with viscous and Coulomb friction on its arm joints (a copy of
symbolic/robots/scara_pendulum.toml in tmp_path).  Its passive scenario has no input, so the
balance is ``dH + W_d = 0``: without the dissipated work the residual is the friction's power
times the control period (~1e-3 J), with it the reference's error (< 1e-9 J away from the
Coulomb reversals, where the samples' interpolant misses the kink of q; those are reported apart).
With W_d integrated beside the reference (harness.reference_dissipation) every interval closes,
reversals included (< 1e-12 J).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from engine_helpers import require_engine

ROOT = Path(__file__).resolve().parent.parent
SCARA = ROOT / "symbolic" / "robots" / "scara_pendulum.toml"
#: (Fv N m s/rad, Fs N m) on the arm joints 1 and 2 (joints 3 and 4 are frictionless by the paper)
FRICTION = {1: (0.05, 0.08), 2: (0.03, 0.05)}


def _scara_copy(tmp: Path, coulomb: bool) -> Path:
    text = SCARA.read_text()
    for j, (fv, fs) in FRICTION.items():
        law = f"friction = {fv}" + (f"\ncoulomb = {fs}" if coulomb else "")
        text, k = re.subn(rf"friction = 0\.0 +# V{j}\b.*", law, text)
        assert k == 1
    text, k = re.subn(r"\n\[paper\]\n(?:[^\[\n].*\n)*", "\n", text)   # its files are relative
    assert k == 1
    path = tmp / ("scara_coulomb.toml" if coulomb else "scara_viscous.toml")
    path.write_text(text)
    return path


def _passive_reference(path: Path):
    from xval.harness.bundle import load_bundle
    from xval.harness.simulate import RunConfig
    from xval.harness.reference_runs import run_reference
    from xval.symbolic.model import load_model

    bundle, model = load_bundle(path), load_model(path)
    run = run_reference(model, None, bundle.scenario("passive"), RunConfig(dt=bundle.controller.dt))
    assert run.status == "ok"
    return model, run


@pytest.fixture(scope="module")
def coulomb_run(tmp_path_factory):
    return _passive_reference(_scara_copy(tmp_path_factory.mktemp("coulomb"), coulomb=True))


def _reference_verdict(m):
    from xval.harness.compare import _verdict
    from xval.harness.report_schema import SimulatorEntry

    entry = SimulatorEntry()
    entry.scenarios["passive"] = m
    return _verdict("reference", entry, None)


def test_passive_energy_verdict_passes_with_the_dissipated_work_and_fails_without(coulomb_run):
    from xval.harness.compare import TOLERANCES, energy_figures, run_friction
    from xval.harness.report_schema import ScenarioMetrics

    model, run = coulomb_run
    tr = dataclasses.replace(run.trajectory, dissipated=None)   # W_d from the samples (as before it was integrated)
    friction = run_friction(model, run)
    assert friction.coulomb_eps is not None            # the reference integrates the regularised law
    assert list(friction.viscous[:2]) == [0.05, 0.03] and list(friction.coulomb[:2]) == [0.08, 0.05]
    with_wd, without = energy_figures(tr, friction), energy_figures(tr, None)
    tol = TOLERANCES.reference_balance_residual_J
    # measured: 8.2e-10 J with W_d from the samples (4.3e-7 J across the 12 reversal intervals), 1.3e-3 J without
    assert with_wd.balance_residual_max_J <= tol, with_wd
    assert without.balance_residual_max_J > 1e5 * tol, without
    # no input: all the energy lost is the dissipated work (H0 - H_end), a known answer from H alone
    lost = float(tr.H[0] - tr.H[-1])
    assert lost > 0.01
    assert with_wd.dissipated_total_J == pytest.approx(lost, rel=1e-4)
    assert with_wd.coulomb_reversal_intervals > 0 and with_wd.coulomb_reversal_residual_max_J > tol
    assert without.dissipated_total_J == 0.0
    m_with, m_without = ScenarioMetrics(energy=with_wd), ScenarioMetrics(energy=without)
    v = _reference_verdict(m_with)
    assert v.agrees and "W_d" in v.summary and "Coulomb reversals" in v.summary, v.summary
    v = _reference_verdict(m_without)
    assert not v.agrees and "energy balance residual" in v.summary, v.summary


def test_integrated_dissipated_work_closes_every_interval_reversals_included(coulomb_run):
    """W_d integrated beside the reference (harness.reference_dissipation): the Coulomb reversals close too."""
    from xval.harness.compare import TOLERANCES, energy_figures, run_friction
    from xval.harness.metrics import energy_series
    from xval.harness.metrics_dissipation import coulomb_reversals
    from xval.harness.reference_dissipation import reference_dissipation
    from xval.harness.report_schema import ScenarioMetrics
    from xval.harness.reference_runs import REF_ATOL, REF_RTOL

    model, run = coulomb_run
    dt = float(run.trajectory.t[1] - run.trajectory.t[0])
    d = reference_dissipation(model, run.trajectory, dt, rtol=REF_RTOL, atol=REF_ATOL)
    assert d.state_gap < 1e-10                          # beside the reference's own integration (measured 8e-14)
    tr = dataclasses.replace(run.trajectory, dissipated=d.work)
    friction = run_friction(model, run)
    assert coulomb_reversals(tr.qd, friction).sum() > 0
    r = energy_series(tr, friction).residual[1:]
    tol = TOLERANCES.reference_balance_residual_J
    # measured 2.6e-15 J on every interval; from the samples 8.2e-10 J, 4.3e-7 J across a reversal
    assert np.max(np.abs(r)) <= 1e-3 * tol
    eb = energy_figures(tr, friction)
    assert eb.balance_residual_max_J <= 1e-3 * tol and (eb.coulomb_reversal_residual_max_J or 0.0) <= 1e-3 * tol
    assert eb.dissipated_total_J == pytest.approx(float(tr.H[0] - tr.H[-1]), rel=1e-10)   # measured 1e-12
    assert _reference_verdict(ScenarioMetrics(energy=eb)).agrees


def test_viscous_only_the_whole_balance_closes(tmp_path):
    """Without Coulomb friction nothing is set apart: every interval closes to the reference's error."""
    from xval.harness.compare import TOLERANCES, energy_figures, run_friction

    model, run = _passive_reference(_scara_copy(tmp_path, coulomb=False))
    eb = energy_figures(run.trajectory, run_friction(model, run))
    assert eb.coulomb_reversal_intervals is None and eb.coulomb_reversal_residual_max_J is None
    assert eb.balance_residual_max_J <= TOLERANCES.reference_balance_residual_J   # measured 9.9e-11 J
    assert energy_figures(run.trajectory, None).balance_residual_max_J > 1e-5        # measured 3.2e-4 J


def test_each_run_gets_the_coulomb_law_it_integrated():
    from xval.harness.defaults import COULOMB_EPS
    from xval.harness.metrics_dissipation import coulomb_eps_of

    for name in ("reference", "reference-tight", "cvodes", "lockstep-rk4", "lockstep-implicit-euler-half-steps"):
        assert coulomb_eps_of(name) == COULOMB_EPS, name
    for name in ("mujoco", "pinocchio", "lockstep-semi-implicit-euler", "lockstep-semi-implicit-euler-implicit-damping"):
        assert coulomb_eps_of(name) is None, name
    assert coulomb_eps_of("lockstep-mujoco", "rk4") == COULOMB_EPS   # a twin named after its engine: by its scheme
    assert coulomb_eps_of("lockstep-mujoco") is None


def test_sweep_energy_figures_do_not_count_the_dissipation_as_drift(coulomb_run):
    from xval.harness.sweep_worker import energy_figures, run_friction

    model, run = coulomb_run
    drift, residual = energy_figures(run.trajectory, run_friction(model, "reference"))
    bare, _ = energy_figures(run.trajectory, None)
    assert bare > 0.04                  # H - H0: the dissipated 0.045 J
    assert drift < 1e-5 and residual < 1e-6, (drift, residual)


def test_a_report_without_the_new_fields_decodes_them_as_none():
    from xval.harness.report_codec import decode
    from xval.harness.report_schema import EnergyBalance

    eb = decode(EnergyBalance, {"balance_residual_max_J": 1e-12, "drift_max_J": 1e-12}, "old report.json")
    assert eb.dissipated_total_J is None and eb.coulomb_reversal_intervals is None


def test_mcap_energy_series_holds_the_dissipated_work(coulomb_run):
    from xval.harness.mcap_messages import _Clock, _energy
    from xval.harness.compare import run_friction
    import json

    model, run = coulomb_run
    tr = run.trajectory
    msgs = _energy(_Clock.of(np.asarray(tr.t, float)), "/reference/energy", tr, run_friction(model, run))
    rows = [json.loads(m[2]) for m in msgs]
    assert rows[0]["W_d"] == 0.0
    assert max(abs(r["residual"]) for r in rows) < 1e-6               # with W_d (4.3e-7 J at a reversal)
    assert rows[-1]["W_d_total"] == pytest.approx(float(tr.H[0] - tr.H[-1]), rel=1e-4)


def test_pinocchio_forward_dynamics_has_the_coulomb_its_step_integrates(tmp_path):
    """``xval identify`` on the friction pendulum with Pinocchio's own forward dynamics: FS1, FS2 come back within
    the declared dynamic-model tolerance (before, forward_acceleration left the Coulomb out: FS = 0, error -1)."""
    require_engine("pinocchio")
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from test_identify_friction import TRUE, scara_with_friction
    from xval.harness.identify import identify, tolerance

    path = tmp_path / "scara_friction.toml"
    path.write_text(scara_with_friction())
    res = identify(path, engines=("pinocchio",), model="dynamic", noise=(), excitation_cache={})
    assert not res["failed"], res["failed"]
    r = res["engines"]["pinocchio"]["dynamic"]
    tol = tolerance("pinocchio", "dynamic", coulomb=True)
    for n in ("FS1", "FS2"):   # measured 2.3e-11 and 3.1e-12 relative
        assert r["estimates"][n] == pytest.approx(TRUE[n], rel=tol), (n, r["relative_error"][n])
    assert r["within_tolerance"]
