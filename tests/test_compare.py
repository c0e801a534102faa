"""`xval compare`: the report, its determinism, the baseline comparison and the exit codes."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from harness.baseline import compare_to_baseline
from harness.cli import main
from harness.compare import VOLATILE_KEYS, CompareOptions, run_compare

SHORT = dict(duration=1.0, static_states=20, mcap=False, render=False)


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("compare")
    a = run_compare(CompareOptions(out=base / "a", **SHORT))
    b = run_compare(CompareOptions(out=base / "b", **SHORT))
    return base, a, b


def test_report_has_the_documented_keys(two_runs):
    base, report, _ = two_runs
    on_disk = json.loads((base / "a" / "report.json").read_text())
    assert on_disk["schema_version"] == 1
    for key in ("controller", "robot", "versions", "engines", "paper_check", "tolerances"):
        assert key in on_disk
    assert on_disk["robot"]["description_hash"]
    for name in ("reference", "mujoco", "dart", "bullet"):
        e = on_disk["engines"][name]
        assert e["status"] in ("ok", "diverged", "unavailable", "failed")
        assert "max_abs_error_rad" in e["trajectory"]
        assert "balance_residual_max_J" in e["energy"]
        assert isinstance(e["settings"], dict) and isinstance(e["wall_s"], float)
    for name in ("mujoco", "dart", "bullet"):
        assert on_disk["engines"][name]["lockstep_gap_rad"] < 1e-9
    # the Bullet settings that decide agreement are recorded with why
    bullet = on_disk["engines"]["bullet"]["settings"]
    assert "loadURDF.flags" in bullet and bullet["loadURDF.flags"]["why"]
    assert any(not c["agrees"] and c["name"] == "J'zz2" for c in on_disk["paper_check"])
    assert (base / "a" / "ctrl.json").is_file()
    assert (base / "a" / "lq" / "mujoco.csv").is_file()


def test_two_runs_give_identical_reports(two_runs):
    _, a, b = two_runs
    assert _strip(a) == _strip(b)


def test_baseline_passes_against_itself_and_catches_a_regression(two_runs):
    _, report, _ = two_runs
    assert compare_to_baseline(report, report) == []
    worse = copy.deepcopy(report)
    worse["engines"]["mujoco"]["lockstep_gap_rad"] = 1e-6  # was ~1e-14: beyond 2x + 1e-10
    worse["engines"]["dart"]["trajectory"]["max_abs_error_rad"] = report["engines"]["dart"]["trajectory"]["max_abs_error_rad"] * 3
    regs = compare_to_baseline(worse, report)
    paths = {r.path for r in regs}
    assert "engines.mujoco.lockstep_gap_rad" in paths
    assert "engines.dart.trajectory.max_abs_error_rad" in paths
    worse_status = copy.deepcopy(report)
    worse_status["engines"]["bullet"]["status"] = "failed"
    assert any(r.path == "engines.bullet.status" for r in compare_to_baseline(worse_status, report))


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
    tight["engines"]["mujoco"]["trajectory"]["max_abs_error_rad"] /= 100
    (tmp_path / "tight.json").write_text(json.dumps(tight))
    code, out, _ = _run_cli(common + ["--baseline", str(tmp_path / "tight.json")], capsys)
    assert code == 1 and "engines.mujoco.trajectory.max_abs_error_rad" in out
    # bad usage: 2, one line, no traceback
    for bad in (["compare", "--engines", "ode"], ["compare", "--substeps", "0"], ["compare", "--duration", "-1"], ["derive", str(tmp_path / "missing.toml")]):
        code, out, err = _run_cli(bad, capsys)
        assert code == 2, bad
        assert "Traceback" not in err + out


def test_committed_baseline_is_a_report():
    path = Path(__file__).resolve().parent.parent / "reports" / "baseline.json"
    data = json.loads(path.read_text())
    assert data["schema_version"] == 1 and set(data["engines"]) == {"reference", "mujoco", "dart", "bullet"}
