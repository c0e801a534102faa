"""`xval compare`: the report, its determinism, the baseline comparison and the exit codes."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from xval.harness import compare as compare_mod
from xval.harness.baseline import compare_to_baseline, load_baseline
from xval.harness.cli import main
from xval.harness.compare import CompareOptions, run_compare
from xval.harness.report_schema import Report, Tolerances

SHORT = dict(duration=1.0, static_states=20, mcap=False, render=False)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("compare")
    a = run_compare(CompareOptions(out=base / "a", **SHORT))
    b = run_compare(CompareOptions(out=base / "b", **SHORT))
    return base, a, b


def test_report_has_the_documented_keys(two_runs):
    base, report, _ = two_runs
    on_disk = json.loads((base / "a" / "report.json").read_text())
    assert on_disk["schema_version"] == 2
    assert Report.from_json((base / "a" / "report.json").read_text()) == report
    for key in ("controller", "robot", "versions", "engines", "paper_check", "tolerances", "environment", "timings_s"):
        assert key in on_disk
    assert on_disk["robot"]["description_hash"]
    assert on_disk["config"]["scenarios"]["lq"]["expect"] == "stabilize"
    assert on_disk["config"]["scenarios"]["passive"]["expect"] == "conserve-energy"
    for name in ("reference", "mujoco", "dart", "bullet"):
        e = on_disk["engines"][name]
        assert e["status"] in ("ok", "diverged", "unavailable", "failed")
        for scen in ("lq", "passive"):
            assert "balance_residual_max_J" in e["scenarios"][scen]["energy"]
            assert name == "reference" or "max_abs_error_rad" in e["scenarios"][scen]["trajectory"]
            assert e["scenarios"][scen]["stabilized"] is None  # a 1 s run is shorter than the declared 5 s: not judged
        assert isinstance(e["settings"], dict) and isinstance(e["wall_s"], float)
    for name in ("mujoco", "dart", "bullet"):
        assert report.engines[name].lockstep_gap_rad < 1e-9
        assert all(m["lockstep_gap_rad"] < 1e-9 for m in on_disk["engines"][name]["scenarios"].values())
    # the Bullet settings that decide agreement are recorded with why
    bullet = on_disk["engines"]["bullet"]["settings"]
    assert "loadURDF.flags" in bullet and bullet["loadURDF.flags"]["why"]
    assert any(not c["agrees"] and c["name"] == "J'zz2" for c in on_disk["paper_check"])
    assert (base / "a" / "ctrl.json").is_file()
    assert (base / "a" / "lq" / "mujoco.csv").is_file()


def test_two_runs_give_identical_reports(two_runs):
    _, a, b = two_runs
    assert a.comparable() == b.comparable()
    assert a.timings_s and "timings_s" not in a.comparable()


def test_baseline_passes_against_itself_and_catches_a_regression(two_runs):
    _, report, _ = two_runs
    assert compare_to_baseline(report, report) == []
    worse = copy.deepcopy(report)
    worse.engines["mujoco"].scenarios["lq"].lockstep_gap_rad = 1e-6  # was ~1e-14: beyond 2x + 1e-10
    dart = worse.engines["dart"].scenarios["passive"].trajectory
    dart.max_abs_error_rad *= 3
    regs = compare_to_baseline(worse, report)
    paths = {r.path for r in regs}
    assert paths == {"engines.mujoco.scenarios.lq.lockstep_gap_rad", "engines.dart.scenarios.passive.trajectory.max_abs_error_rad"}
    worse_status = copy.deepcopy(report)
    worse_status.engines["bullet"].status = "failed"
    assert [r.path for r in compare_to_baseline(worse_status, report)] == ["engines.bullet.status"]


def _run_cli(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_cli_exit_codes(tmp_path, capsys, two_runs):
    base, report, _ = two_runs
    common = ["compare", "--duration", "0.5", "--static-states", "0", "--no-mcap", "--out", str(tmp_path / "run")]
    code, out, _ = _run_cli(common, capsys)
    assert code == 0, out
    assert "overall: all simulators agree" in out
    # against a baseline it matches: 0; against a much better baseline: 1 with a table
    (tmp_path / "base.json").write_text((tmp_path / "run" / "report.json").read_text())
    code, out, _ = _run_cli(common + ["--baseline", str(tmp_path / "base.json")], capsys)
    assert code == 0 and "no regressions" in out
    tight = json.loads((tmp_path / "base.json").read_text())
    tight["engines"]["mujoco"]["scenarios"]["passive"]["trajectory"]["max_abs_error_rad"] /= 100
    (tmp_path / "tight.json").write_text(json.dumps(tight))
    code, out, _ = _run_cli(common + ["--baseline", str(tmp_path / "tight.json")], capsys)
    assert code == 1 and "engines.mujoco.scenarios.passive.trajectory.max_abs_error_rad" in out
    # the terminal table names the scenario behind each worst figure
    assert "(passive)" in out
    # a baseline that is not a report: 2, one line naming the file
    (tmp_path / "junk.json").write_text("[1, 2]")
    code, out, err = _run_cli(common + ["--baseline", str(tmp_path / "junk.json")], capsys)
    assert code == 2 and "junk.json" in err and "Traceback" not in err
    # bad usage: 2, one line, no traceback
    for bad in (["compare", "--engines", "ode"], ["compare", "--substeps", "0"], ["compare", "--duration", "-1"], ["derive", str(tmp_path / "missing.toml")]):
        code, out, err = _run_cli(bad, capsys)
        assert code == 2, bad
        assert "Traceback" not in err + out


def test_committed_baseline_is_a_report():
    path = Path(__file__).resolve().parent.parent / "reports" / "baseline.json"
    data = json.loads(path.read_text())
    from xval.harness.engines.registry import ENGINE_NAMES

    assert data["schema_version"] == 2 and set(data["engines"]) == {"reference", *ENGINE_NAMES}  # every engine is guarded
    base = load_baseline(path)
    assert base.schema_version == 2 and set(base.engines) == set(data["engines"])
    assert base.agrees and all(e.verdict.agrees for e in base.engines.values())


@pytest.fixture(scope="module")
def full_length_lq(tmp_path_factory):
    """The stabilizing scenario at its full declared length, reference and one engine."""
    out = tmp_path_factory.mktemp("full") / "run"
    return run_compare(CompareOptions(out=out, simulators=("reference", "mujoco"), scenarios=("lq",), static_states=0, mcap=False, render=False))


def test_full_length_stabilize_scenario_is_judged(full_length_lq):
    """Regression: schema 1 judged stabilization only when the last control instant reached the nominal 5 s,
    which it never does (4.998 s), so `lq_full_length` was always false (see reports/baseline.json)."""
    m = full_length_lq.engines["mujoco"].scenarios["lq"]
    assert m.stabilized is True and m.final_error_from_op_rad < 1e-3
    assert full_length_lq.engines["mujoco"].verdict.agrees


def test_a_run_that_misses_the_operating_point_disagrees(full_length_lq, monkeypatch, tmp_path):
    # a final error of ~5e-7 rad against a tolerance of 1e-12: not stabilized
    monkeypatch.setattr(compare_mod, "TOLERANCES", Tolerances(stabilize_final_error_rad=1e-12))
    rep = run_compare(CompareOptions(out=tmp_path / "run", simulators=("reference", "mujoco"), scenarios=("lq",), static_states=0, mcap=False, render=False))
    m = rep.engines["mujoco"]
    assert m.scenarios["lq"].stabilized is False
    assert not m.verdict.agrees and "lq not stabilized" in m.verdict.summary
    assert not rep.agrees
