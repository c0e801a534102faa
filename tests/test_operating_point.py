"""The operating point and its holding torque: controller, linearization check, defaults, bad bundles.

* The LQ law holds a robot whose op needs torque (u = u_op + F (x - op)).
* The linearization check takes the engines' step Jacobian at the holding
  torque (the PUMA's |dAd| was 4.4e-2 at tau = 0), has a declared tolerance,
  and its verdict counts in ``xval check``'s exit code and JUnit case.
* A bundle without [controller] / [scenarios] gets Bryson's weights and the
  hold / passive / track scenarios.
* Bad bundles exit 2 with one line naming the file, the field and the fix, and
  nothing is written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from xval.harness.cli import main
from xval.symbolic.model import ROBOTS

PLANAR = ROBOTS / "planar_2r.toml"
PUMA = ROBOTS / "industrial_6r.toml"


def _run(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _error_line(err: str) -> str:
    errs = [s for s in err.splitlines() if s.startswith("xval: error:")]
    assert len(errs) == 1 and "Traceback" not in err, err
    return errs[0]


def _variant(tmp_path: Path, name: str, *subs: tuple[str, str], extra: str = "") -> Path:
    text = PLANAR.read_text()
    for old, new in subs:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text + extra)
    return path


# --------------------------------------------------------------------------- holding torque


def test_holding_torque_is_gravity_at_the_op():
    from xval.harness.operating_point import holding_torque
    from xval.symbolic.model import load_model

    model = load_model(PLANAR)
    u = holding_torque(model)
    assert np.abs(u).max() > 1.0  # the 2R in a vertical plane needs torque to stay put
    np.testing.assert_allclose(u, np.asarray(model.gravity(model.op[:2])).ravel(), rtol=1e-12)
    np.testing.assert_allclose(u, model.meta["tau_op"], rtol=1e-12)


def test_lq_holds_the_op_of_an_arm_that_needs_torque():
    """Released exactly at the op, the LQ law keeps the 2R there (it fell away before u_op was added)."""
    from xval.harness.bundle import load_bundle
    from xval.harness.controller import design_for
    from xval.harness.scenarios import Scenario
    from xval.harness.simulate import RunConfig
    from xval.harness.reference_runs import run_reference
    from xval.symbolic.model import load_model

    bundle = load_bundle(PLANAR)
    model = load_model(PLANAR)
    ctrl = design_for(model, bundle.controller)
    at_op = Scenario("at-op", "", 0.5, np.zeros(4), "lq")
    run = run_reference(model, ctrl, at_op, RunConfig(dt=ctrl.dt))
    assert run.status == "ok"
    assert np.abs(run.trajectory.x - model.op).max() < 1e-9


def test_controller_artifact_keeps_u_op(tmp_path):
    from xval.harness.bundle import load_bundle
    from xval.harness.controller import LQController, design_for
    from xval.symbolic.model import load_model

    model = load_model(PLANAR)
    ctrl = design_for(model, load_bundle(PLANAR).controller)
    back = LQController.load(ctrl.save(tmp_path / "ctrl.json"))
    np.testing.assert_array_equal(back.u_op, ctrl.u_op)
    x = model.op + np.array([0.01, -0.02, 0.1, 0.0])
    np.testing.assert_array_equal(back.command(x), ctrl.command(x))


# --------------------------------------------------------------------------- linearization check


def test_puma_linearization_agrees_at_the_holding_torque():
    """The PUMA's engines linearized at u_op agree with the symbolic (A, B); at tau = 0 they differed by 4.4e-2."""
    from xval.harness.linearization_check import LINEARIZATION_TOLERANCE, linearization_ok, run_linearization_check

    res = run_linearization_check(PUMA, engines=("dart", "mujoco"))
    assert np.abs(res["tau_op"]).max() > 10.0  # the shoulder holds the arm
    for name, r in res["engines"].items():
        assert r["available"] and not r.get("failed"), (name, r)
        assert r["A_rel_to_step"] <= LINEARIZATION_TOLERANCE and r["B_rel"] <= LINEARIZATION_TOLERANCE, (name, r["A_rel_to_step"], r["B_rel"])
        assert r["ok"] is True
    assert linearization_ok(res)


def test_drake_is_linearized_with_its_euler_step():
    """Drake's default integrator is error-controlled; the check uses its semi-explicit Euler (5e-4 off otherwise)."""
    from xval.harness.linearization_check import LINEARIZATION_TOLERANCE, run_linearization_check

    r = run_linearization_check(PLANAR, engines=("drake",))["engines"]["drake"]
    assert r["integrator"] == "semi-explicit-euler"
    assert r["A_rel_to_step"] <= LINEARIZATION_TOLERANCE


def test_check_exit_code_counts_the_linearization(monkeypatch, capsys):
    import xval.harness.linearization_check as lc

    args = ["check", PLANAR, "--engines", "dart", "--states", "5"]
    code, out, _ = _run(capsys, args)
    assert code == 0 and "linearization agrees" in out
    monkeypatch.setattr(lc, "LINEARIZATION_TOLERANCE", 1e-15)  # tighter than any centred difference
    code, out, _ = _run(capsys, args)
    assert code == 1 and "linearization DISAGREES" in out


def test_junit_linearization_case_uses_the_tolerance():
    from xval.harness.junit_cases import linearization_suite

    def lin(rel: float) -> dict:
        return {"tolerance": 1e-6, "engines": {"dart": {"available": True, "reference": "euler", "A_max_abs_diff": rel, "B_max_abs_diff": 0.0,
                                                          "A_rel_to_step": rel, "B_rel": 0.0, "tolerance": 1e-6}}}

    assert linearization_suite(lin(1e-9)).cases[0].outcome == "passed"
    failed = linearization_suite(lin(1e-3)).cases[0]
    assert failed.outcome == "failure" and "1e-06" in failed.message


# --------------------------------------------------------------------------- defaults


def test_bundle_without_tables_gets_the_default_scenarios_and_bryson_weights():
    from xval.harness.bundle import load_bundle
    from xval.harness.controller import design_for
    from xval.harness.defaults import DEFAULT_DT
    from xval.symbolic.model import load_model

    bundle = load_bundle(PLANAR)
    assert list(bundle.scenarios) == ["hold", "passive", "track"]
    assert [bundle.scenarios[s].expect for s in bundle.scenarios] == ["stabilize", "conserve-energy", "track"]
    assert bundle.scenarios["track"].controller == "computed-torque"
    ctrl = design_for(load_model(PLANAR), bundle.controller)
    assert ctrl.dt == DEFAULT_DT
    np.testing.assert_allclose(np.diag(ctrl.Q), [100.0, 100.0, 1.0, 1.0])  # 1/0.1^2 rad, 1/1^2 rad/s
    assert "Bryson" in ctrl.weights_from
    assert np.abs(ctrl.poles).max() < 1.0


def test_bryson_inputs_from_the_bundle(tmp_path):
    from xval.harness.bundle import load_bundle
    from xval.harness.controller import design_for
    from xval.symbolic.model import load_model

    path = _variant(tmp_path, "bryson.toml", extra="\n[controller]\ndt = 0.005\nmax_error = [0.2, 0.5]\nmax_torque = [4.0, 2.0]\n")
    ctrl = design_for(load_model(path), load_bundle(path).controller)
    np.testing.assert_allclose(np.diag(ctrl.Q), [25.0, 4.0, 1.0, 1.0])
    np.testing.assert_allclose(np.diag(ctrl.R), [1 / 16, 1 / 4])
    assert ctrl.dt == 0.005


def test_underactuated_robot_gets_no_track(tmp_path):
    from xval.harness.bundle import load_bundle

    path = _variant(tmp_path, "under.toml", ("actuated = [1, 2]", "actuated = [1]"))
    assert list(load_bundle(path).scenarios) == ["hold", "passive"]


def test_passive_runs_where_the_op_is_no_equilibrium(tmp_path, capsys):
    """Joint 2 unactuated under gravity: hold is refused, passive still runs (the arm falls, energy is conserved)."""
    path = _variant(tmp_path, "falls.toml", ("actuated = [1, 2]", "actuated = [1]"))
    out = tmp_path / "run"
    code, _, err = _run(capsys, ["compare", path, "--scenario", "passive", "--engines", "reference,dart", "--duration", "0.3",
                                 "--out", out, "--no-mcap", "--static-states", "0"])
    assert code == 0, err
    from xval.harness.report_schema import Report

    rep = Report.from_json((out / "report.json").read_text())
    assert rep.controller is None
    assert rep.engines["dart"].scenarios["passive"].lockstep_gap_rad < 1e-8


# --------------------------------------------------------------------------- bad bundles

BAD = [
    ("no-equilibrium", [("actuated = [1, 2]", "actuated = [1]")], "", "robot.op", "choose an op"),
    ("uncontrollable", [("actuated = [1, 2]", "actuated = [2]"), ('gravity = [0.0, "-G", 0.0]', 'gravity = [0.0, 0.0, "-G"]')], "", "robot.actuated", "rank 2 of 4"),
    ("offset-length", [], '\n[scenarios.s]\nduration = 1.0\nx0_offset = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]\ncontroller = "lq"\n', "scenarios.s.x0_offset", "expected 4 entries"),
    ("Q-length", [], "\n[controller]\nQ = [1.0, 1.0]\nR = [1.0, 1.0]\n", "controller.Q", "expected 4 entries"),
    ("R-without-Q", [], "\n[controller]\nR = [1.0, 1.0]\n", "controller.Q", "give Q with R"),
    ("max-error-length", [], "\n[controller]\nmax_error = [0.1]\n", "controller.max_error", "expected 2 entries"),
    ("amplitude-length", [], '\n[scenarios.t]\nduration = 1.0\nx0_offset = [0.0, 0.0, 0.0, 0.0]\ncontroller = "computed-torque"\namplitude = [0.1]\n', "scenarios.t.amplitude", "expected 2 entries"),
    ("computed-torque-underactuated", [("actuated = [1, 2]", "actuated = [1]")], '\n[scenarios.t]\nduration = 1.0\nx0_offset = [0.0, 0.0, 0.0, 0.0]\ncontroller = "computed-torque"\n', "scenarios.t.controller", "every joint actuated"),
    ("track-with-lq", [], '\n[scenarios.t]\nduration = 1.0\nx0_offset = [0.0, 0.0, 0.0, 0.0]\ncontroller = "lq"\nexpect = "track"\n', "scenarios.t.expect", "computed-torque"),
]


@pytest.mark.parametrize("case,subs,extra,field,fix", BAD, ids=[b[0] for b in BAD])
def test_bad_bundle_exits_2_before_writing(tmp_path, capsys, case, subs, extra, field, fix):
    path = _variant(tmp_path, f"{case}.toml", *subs, extra=extra)
    out = tmp_path / "run"
    code, _, err = _run(capsys, ["compare", path, "--out", out, "--no-mcap", "--static-states", "0", "--duration", "0.1"])
    assert code == 2, err
    line = _error_line(err)
    assert str(path) in line and f"'{field}'" in line and fix in line, line
    assert not out.exists()


def test_bad_bundle_refused_by_sweep_before_writing(tmp_path, capsys):
    path = _variant(tmp_path, "noeq.toml", ("actuated = [1, 2]", "actuated = [1]"))
    out = tmp_path / "sweep"
    code, _, err = _run(capsys, ["sweep", path, "--engines", "dart", "--substeps", "1,2", "--out", out, "--jobs", "1"])
    assert code == 2 and "'robot.op'" in _error_line(err)
    assert not out.exists()


def test_missing_user_model_file_says_missing(tmp_path, capsys):
    f = tmp_path / "absent.urdf"
    code, _, err = _run(capsys, ["check", PLANAR, "--urdf", f, "--states", "3"])
    line = _error_line(err)
    assert code == 2 and str(f) in line and "missing" in line and "parse" not in line
