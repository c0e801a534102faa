"""Bad command lines to ``xval compare``: exit 2, one clear error line, no traceback,
and nothing written (every case is refused before a simulator runs)."""

from __future__ import annotations

import pytest

from xval.harness.cli import main


def _run(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _error_line(err: str) -> str:
    lines = [s for s in err.splitlines() if s.strip()]
    assert lines, "no message on stderr"
    errs = [s for s in lines if s.startswith(("xval: error:", "Error:"))]
    assert len(errs) == 1, err  # exactly one error line (click may add its usage lines above it)
    assert lines[-1] == errs[0], err
    return errs[0]


CASES = [
    ("unknown-engine", ["--engines", "reference,foo"], "foo"),
    ("unknown-engine-case", ["--engines", "MuJoCo"], "MuJoCo"),
    ("engine-twice", ["--engines", "mujoco,mujoco"], "once"),
    ("no-engines", ["--engines", ","], "simulators"),
    ("unknown-scenario", ["--scenario", "nope"], "nope"),
    ("unknown-integrator", ["--integrator", "verlet"], "verlet"),
    ("substeps-zero", ["--substeps", "0"], "--substeps"),
    ("substeps-negative", ["--substeps", "-3"], "--substeps"),
    ("substeps-non-integer", ["--substeps", "1.5"], "--substeps"),
    ("substeps-text", ["--substeps", "many"], "--substeps"),
    ("duration-zero", ["--duration", "0"], "--duration"),
    ("duration-negative", ["--duration", "-1"], "--duration"),
    ("duration-nan", ["--duration", "nan"], "--duration"),
    ("duration-text", ["--duration", "long"], "--duration"),
    ("timeout-zero", ["--timeout", "0"], "--timeout"),
    ("timeout-negative", ["--timeout", "-5"], "--timeout"),
    ("static-states-negative", ["--static-states", "-1"], "--static-states"),
    ("duration-inf", ["--duration", "inf"], "--duration"),
]


@pytest.mark.parametrize("case_id,args,needle", CASES)
def test_bad_option(tmp_path, capsys, case_id, args, needle):
    out_dir = tmp_path / "run"
    code, out, err = _run(capsys, ["compare", "--out", str(out_dir), "--no-mcap", "--static-states", "0", *args] if case_id != "static-states-negative" else ["compare", "--out", str(out_dir), "--no-mcap", *args])
    assert code == 2, (code, out, err)
    assert "Traceback" not in out + err
    line = _error_line(err)
    assert needle in line, line
    assert not out_dir.exists()


def test_output_folder_whose_parent_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder\n")
    target = blocker / "run"
    code, out, err = _run(capsys, ["compare", "--out", str(target), "--no-mcap", "--static-states", "0"])
    assert code == 2 and "Traceback" not in err
    line = _error_line(err)
    assert str(target) in line and "cannot be written" in line
    assert blocker.read_text() == "not a folder\n"


def test_output_folder_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "report_here"
    f.write_text("keep me\n")
    code, out, err = _run(capsys, ["compare", "--out", str(f), "--no-mcap", "--static-states", "0"])
    assert code == 2
    assert str(f) in _error_line(err)
    assert f.read_text() == "keep me\n"


def test_missing_robot_file(tmp_path, capsys):
    missing = tmp_path / "nowhere.toml"
    code, out, err = _run(capsys, ["compare", str(missing), "--out", str(tmp_path / "run"), "--no-mcap", "--static-states", "0"])
    assert code == 2 and "Traceback" not in err
    line = _error_line(err)
    assert str(missing) in line and "cannot be read" in line
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("content", ["", "{not json", "[1, 2]", '{"schema_version": 999}', "\x00\x01", '{"schema_version": 1}'])
def test_bad_baseline(tmp_path, capsys, content):
    base = tmp_path / "baseline.json"
    base.write_bytes(content.encode())
    code, out, err = _run(capsys, ["compare", "--baseline", str(base), "--out", str(tmp_path / "run"), "--no-mcap", "--static-states", "0"])
    assert code == 2, (code, err)
    assert "Traceback" not in err
    assert str(base) in _error_line(err)
    assert not (tmp_path / "run").exists()


def test_missing_baseline(tmp_path, capsys):
    base = tmp_path / "nope.json"
    code, out, err = _run(capsys, ["compare", "--baseline", str(base), "--out", str(tmp_path / "run"), "--no-mcap", "--static-states", "0"])
    assert code == 2
    assert str(base) in _error_line(err)


def test_check_with_missing_model_file(tmp_path, capsys):
    f = tmp_path / "absent.urdf"
    code, out, err = _run(capsys, ["check", "--urdf", str(f), "--states", "3"])
    assert code == 2 and "Traceback" not in err
    assert str(f) in _error_line(err)
