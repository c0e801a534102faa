"""`xval compare --update-baseline`: the baseline is rewritten from the run, the changed figures are listed."""

from __future__ import annotations

import copy
import json
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from xval.harness import compare as compare_mod
from xval.harness.baseline import figure_changes, format_changes
from xval.harness.cli import main
from xval.harness.report_schema import Report, Tolerances

SHORT = ["--duration", "0.2", "--no-mcap", "--engines", "reference,mujoco", "--scenario", "passive", "--static-states", "0"]
FIGURE = "engines.mujoco.scenarios.passive.trajectory.max_abs_error_rad"


def _run(args: list[str], capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    return int(exc.value.code or 0), out.out, out.err


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("base") / "run"
    with pytest.raises(SystemExit) as exc:
        main(["compare", *SHORT, "--out", str(out)])
    assert exc.value.code == 0
    return out / "report.json"


def test_update_rewrites_the_baseline_byte_identical_and_lists_the_changed_figure(first_run, tmp_path, capsys):
    data = json.loads(first_run.read_text())
    old = data["engines"]["mujoco"]["scenarios"]["passive"]["trajectory"]["max_abs_error_rad"]
    data["engines"]["mujoco"]["scenarios"]["passive"]["trajectory"]["max_abs_error_rad"] = old / 100  # the new run is 100x worse
    baseline = tmp_path / "baseline.json"
    baseline.write_text(json.dumps(data))
    code, out, _ = _run(["compare", *SHORT, "--out", str(tmp_path / "run"), "--baseline", str(baseline), "--update-baseline"], capsys)
    assert code == 0, out  # worse, but the update is explicit
    assert baseline.read_bytes() == (tmp_path / "run" / "report.json").read_bytes()
    (line,) = [ln for ln in out.splitlines() if ln.startswith(FIGURE + " ")]
    assert f"{old / 100:.4g} -> " in line and "(lower is better: worse)" in line
    assert f"baseline {baseline} updated" in out


def test_update_creates_a_missing_baseline(tmp_path, capsys):
    baseline = tmp_path / "new" / "baseline.json"
    code, out, _ = _run(["compare", *SHORT, "--out", str(tmp_path / "run"), "--baseline", str(baseline), "--update-baseline"], capsys)
    assert code == 0 and "is new" in out
    assert baseline.read_bytes() == (tmp_path / "run" / "report.json").read_bytes()


def test_update_without_baseline_option_writes_reports_baseline_json(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, _ = _run(["compare", *SHORT, "--out", "run", "--update-baseline"], capsys)
    assert code == 0, out
    assert (tmp_path / "reports" / "baseline.json").read_bytes() == (tmp_path / "run" / "report.json").read_bytes()


@pytest.mark.parametrize("content", ["not a report\n", '{"engines": {}}\n', "<testsuites/>\n", ""])
def test_a_file_that_is_not_a_report_is_refused_and_untouched(tmp_path, capsys, content):
    baseline = tmp_path / "baseline.json"
    baseline.write_text(content)
    before = os.stat(baseline)
    code, _, err = _run(["compare", *SHORT, "--out", str(tmp_path / "run"), "--baseline", str(baseline), "--update-baseline"], capsys)
    assert code == 2
    assert str(baseline) in err and "not an xval report" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert baseline.read_text() == content and os.stat(baseline).st_mtime_ns == before.st_mtime_ns
    assert not (tmp_path / "run").exists()  # refused before the run


def test_a_baseline_inside_the_run_folder_is_refused(tmp_path, capsys):
    code, _, err = _run(["compare", *SHORT, "--out", str(tmp_path / "run"), "--baseline", str(tmp_path / "run" / "b.json"), "--update-baseline"], capsys)
    assert code == 2 and "inside the run folder" in err


def test_a_disagreeing_run_is_not_recorded(first_run, tmp_path, monkeypatch, capsys):
    baseline = tmp_path / "baseline.json"
    baseline.write_bytes(first_run.read_bytes())
    monkeypatch.setattr(compare_mod, "TOLERANCES", Tolerances(lockstep_gap_rad=-1.0))  # every engine disagrees
    code, out, _ = _run(["compare", *SHORT, "--out", str(tmp_path / "run"), "--baseline", str(baseline), "--update-baseline"], capsys)
    assert code == 1 and "NOT updated" in out
    assert baseline.read_bytes() == first_run.read_bytes()


# --------------------------------------------------------------------------- the diff


def test_no_change_against_itself_and_a_removed_simulator_is_one_change(first_run):
    report = Report.from_json(first_run.read_text())
    assert figure_changes(report, report) == []
    assert format_changes([]) == "baseline: no figure changed"
    fewer = copy.deepcopy(report)
    del fewer.engines["mujoco"]
    (change,) = figure_changes(report, fewer)
    assert (change.path, change.verdict) == ("engines.mujoco", "removed")
    worse = copy.deepcopy(report)
    worse.engines["mujoco"].status = "failed"
    (change,) = figure_changes(report, worse)
    assert (change.path, change.old, change.new, change.direction, change.verdict) == ("engines.mujoco.status", "ok", "failed", "higher", "worse")


@settings(max_examples=30, deadline=None)
@given(factor=st.floats(min_value=1e-3, max_value=1e3).filter(lambda f: f != 1.0))
def test_a_lower_is_better_figure_is_judged_by_its_direction(first_run, factor):
    report = Report.from_json(first_run.read_text())
    new = copy.deepcopy(report)
    traj = new.engines["mujoco"].scenarios["passive"].trajectory
    traj.max_abs_error_rad *= factor
    changes = {c.path: c for c in figure_changes(report, new)}
    assert set(changes) == {FIGURE}
    assert changes[FIGURE].verdict == ("worse" if factor > 1 else "better") and changes[FIGURE].direction == "lower"
