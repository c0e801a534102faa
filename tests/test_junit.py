"""`--junit FILE`: JUnit XML read back with junitparser and validated against the Apache Ant JUnit schema.

The schema is the windyroad ``JUnit.xsd`` (Apache-2.0), copied unmodified into
tests/data/junit/ (see its LICENSE-NOTICE.txt).
"""

from __future__ import annotations

import json
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import xmlschema
from hypothesis import given, settings
from hypothesis import strategies as st
from junitparser import Failure, JUnitXml, Skipped

from xval.harness import compare as compare_mod
from xval.harness.cli import main
from xval.harness.junit import Case, Suite, to_xml
from xval.harness.report_schema import Tolerances
from xval.symbolic.description import load_description
from xval.symbolic.model import DEFAULT_ROBOT

XSD = Path(__file__).resolve().parent / "data" / "junit" / "JUnit.xsd"
SHORT = ["--duration", "0.2", "--no-mcap", "--engines", "reference,mujoco"]


@pytest.fixture(scope="module")
def schema() -> xmlschema.XMLSchema:
    return xmlschema.XMLSchema(str(XSD))


def _exit(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(args)
    return int(exc.value.code or 0)


def _cases(path: Path) -> dict[tuple[str, str], object]:
    return {(c.classname, c.name): c for s in JUnitXml.fromfile(str(path)) for c in s}


def _names(cases: dict, classname: str) -> set[str]:
    return {n for (c, n) in cases if c == classname}


def _system_out(path: Path, suite: str) -> str:
    el = ET.parse(path).getroot().find(f"testsuite[@name='{suite}']/system-out")
    return "" if el is None or el.text is None else el.text


@pytest.fixture(scope="module")
def compare_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("junit")
    junit = base / "ci" / "junit.xml"  # its folder does not exist yet: created when written
    code = _exit(["compare", *SHORT, "--static-states", "5", "--out", str(base / "run"), "--junit", str(junit)])
    return base, code, junit


def test_compare_has_one_case_per_simulator_scenario_and_check(compare_run):
    _, code, junit = compare_run
    assert code == 0
    xml = JUnitXml.fromfile(str(junit))
    assert {s.name for s in xml} == {"xval.compare.lq", "xval.compare.passive", "xval.compare.static"}
    cases = _cases(junit)
    for scen in ("lq", "passive"):
        assert _names(cases, f"xval.compare.{scen}.reference") == {"run", "convergence", "CVODES gap", "energy balance"}
        assert _names(cases, f"xval.compare.{scen}.mujoco") == {"run", "lock-step gap", "own energy"}
    bodies = {f"read-back {link.name}" for link in load_description(DEFAULT_ROBOT).links}
    assert _names(cases, "xval.compare.static.mujoco") == {"M", "C qd", "G", "T", "U"} | bodies
    assert all(c.is_passed for c in cases.values())
    for s in xml:
        assert s.tests == len(list(s)) and s.failures == 0 and s.errors == 0 and s.skipped == 0


def test_passing_figures_are_listed_with_their_tolerance(compare_run):
    base, _, junit = compare_run
    report = json.loads((base / "run" / "report.json").read_text())
    gap = report["engines"]["mujoco"]["scenarios"]["lq"]["lockstep_gap_rad"]
    tol = report["tolerances"]["lockstep_gap_rad"]
    assert f"xval.compare.lq.mujoco lock-step gap: lock-step gap {gap:.3g} rad <= {tol:g} rad" in _system_out(junit, "xval.compare.lq")


def test_compare_file_validates_against_the_junit_schema(compare_run, schema):
    _, _, junit = compare_run
    schema.validate(str(junit))


def test_forced_discrepancy_gives_a_failure_with_figure_and_tolerance(tmp_path, monkeypatch, schema):
    monkeypatch.setattr(compare_mod, "TOLERANCES", Tolerances(lockstep_gap_rad=-1.0))  # every gap is beyond it
    junit = tmp_path / "junit.xml"
    code = _exit(["compare", *SHORT, "--scenario", "passive", "--static-states", "0", "--out", str(tmp_path / "run"), "--junit", str(junit)])
    assert code == 1
    schema.validate(str(junit))
    case = _cases(junit)[("xval.compare.passive.mujoco", "lock-step gap")]
    (failure,) = case.result
    assert isinstance(failure, Failure)
    assert re.fullmatch(r"lock-step gap \S+ rad > -1 rad", failure.message), failure.message
    others = [c for k, c in _cases(junit).items() if k != ("xval.compare.passive.mujoco", "lock-step gap")]
    assert others and all(c.is_passed for c in others)


def test_a_regression_against_the_baseline_is_a_failure(compare_run, tmp_path, schema):
    base, _, _ = compare_run
    tight = json.loads((base / "run" / "report.json").read_text())
    tight["engines"]["mujoco"]["scenarios"]["passive"]["trajectory"]["max_abs_error_rad"] /= 100
    (tmp_path / "tight.json").write_text(json.dumps(tight))
    junit = tmp_path / "junit.xml"
    code = _exit(["compare", *SHORT, "--static-states", "5", "--out", str(tmp_path / "run"), "--baseline", str(tmp_path / "tight.json"), "--junit", str(junit)])
    assert code == 1
    schema.validate(str(junit))
    cases = _cases(junit)
    failed = {k for k, c in cases.items() if c.is_failure}
    assert failed == {("xval.compare.passive.mujoco", "baseline figures")}
    (failure,) = cases[("xval.compare.passive.mujoco", "baseline figures")].result
    assert "trajectory.max_abs_error_rad" in failure.message and "worse than the baseline" in failure.message
    # every simulator and scenario of the baseline has its baseline case
    for scen in ("lq", "passive"):
        for sim in ("reference", "mujoco"):
            assert (f"xval.compare.{scen}.{sim}", "baseline figures") in cases
    assert ("xval.compare.baseline.run", "run figures") in cases


def test_unavailable_engine_is_skipped_with_its_install_command(tmp_path, monkeypatch, schema):
    monkeypatch.setitem(sys.modules, "pybullet", None)  # import pybullet now raises ImportError
    junit = tmp_path / "junit.xml"
    code = _exit(["compare", "--duration", "0.2", "--no-mcap", "--engines", "reference,bullet", "--scenario", "passive", "--static-states", "0", "--out", str(tmp_path / "run"), "--junit", str(junit)])
    assert code == 0  # an engine that is not installed is not counted
    schema.validate(str(junit))
    cases = _cases(junit)
    (skipped,) = cases[("xval.compare.passive.bullet", "run")].result
    assert isinstance(skipped, Skipped) and "pip install pybullet" in skipped.message
    assert _names(cases, "xval.compare.passive.bullet") == {"run"}


def test_check_unavailable_engine_is_skipped_off_ci_and_fails_on_ci(tmp_path, monkeypatch, schema):
    monkeypatch.setitem(sys.modules, "dartpy", None)
    monkeypatch.delenv("CI", raising=False)
    junit = tmp_path / "junit.xml"
    assert _exit(["check", "--engines", "dart", "--states", "5", "--no-linearization", "--junit", str(junit)]) == 0
    schema.validate(str(junit))
    (r,) = _cases(junit)[("xval.check.static.dart", "static check")].result
    assert isinstance(r, Skipped) and "pip install dartpy" in r.message
    monkeypatch.setenv("CI", "true")
    assert _exit(["check", "--engines", "dart", "--states", "5", "--no-linearization", "--junit", str(junit)]) == 1
    (r,) = _cases(junit)[("xval.check.static.dart", "static check")].result  # the file written before is replaced
    assert isinstance(r, Failure) and "pip install dartpy" in r.message


def test_check_has_a_case_per_term_body_and_linearization(tmp_path, schema):
    junit = tmp_path / "junit.xml"
    code = _exit(["check", "--engines", "mujoco", "--states", "5", "--junit", str(junit)])
    schema.validate(str(junit))
    cases = _cases(junit)
    bodies = {f"read-back {link.name}" for link in load_description(DEFAULT_ROBOT).links}
    assert _names(cases, "xval.check.static.mujoco") == {"M", "C qd", "G", "T", "U"} | bodies
    assert _names(cases, "xval.check.linearization.mujoco") == {"discrete (Ad, Bd)"}
    assert code == (1 if any(c.is_failure for c in cases.values()) else 0)
    assert re.search(r"xval\.check\.static\.mujoco M: max relative \|M − symbolic\| \S+ <= 1e-12", _system_out(junit, "xval.check.static"))


def test_identify_has_a_case_per_engine_and_model(tmp_path, schema):
    junit = tmp_path / "junit.xml"
    code = _exit(["identify", "--engines", "mujoco", "--model", "dynamic", "--noise", "0", "--duration", "1", "--out", str(tmp_path / "id"), "--junit", str(junit)])
    schema.validate(str(junit))
    cases = _cases(junit)
    assert set(cases) == {("xval.identify.mujoco", "dynamic")}
    result = json.loads((tmp_path / "id" / "identification.json").read_text())
    r = result["engines"]["mujoco"]["dynamic"]
    assert cases[("xval.identify.mujoco", "dynamic")].is_passed == r["within_tolerance"] == (code == 0)
    if r["within_tolerance"]:
        assert f"{r['max_abs_error']:.3g} <= {r['tolerance']:g}" in _system_out(junit, "xval.identify")


SWEEP = ["sweep", "--engines", "mujoco", "--integrators", "euler", "--substeps", "2,4,8", "--scenario", "passive", "--duration", "0.5", "--jobs", "1"]


def test_sweep_has_a_case_per_fitted_order(tmp_path, schema):
    junit = tmp_path / "junit.xml"
    code = _exit([*SWEEP, "--out", str(tmp_path / "sweep"), "--junit", str(junit)])
    schema.validate(str(junit))
    cases = _cases(junit)
    assert set(cases) == {("xval.sweep.orders.mujoco", "order euler")}
    fit = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["orders"]["mujoco-euler"]
    assert cases[("xval.sweep.orders.mujoco", "order euler")].is_passed == fit["ok"] == (code == 0)
    lo, hi = fit["expected_band"]
    verb = "within" if fit["ok"] else "outside"
    text = _system_out(junit, "xval.sweep.orders") if fit["ok"] else cases[("xval.sweep.orders.mujoco", "order euler")].result[0].message
    assert f"fitted order {fit['order']:.3g} {verb} {lo:g}–{hi:g}" in text


@pytest.mark.slow
def test_sweep_has_a_case_per_monte_carlo_sample_and_engine(tmp_path, schema):
    junit = tmp_path / "junit.xml"
    code = _exit([*SWEEP, "--perturb", "0.02", "--samples", "2", "--out", str(tmp_path / "sweep"), "--junit", str(junit)])
    schema.validate(str(junit))
    cases = _cases(junit)
    assert {k for k in cases if k[0].startswith("xval.sweep.monte_carlo")} == {("xval.sweep.monte_carlo.mujoco", "sample 0"), ("xval.sweep.monte_carlo.mujoco", "sample 1")}
    mc = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["monte_carlo"]
    for s in mc["results"]:
        assert cases[("xval.sweep.monte_carlo.mujoco", f"sample {s['sample']}")].is_passed == bool(s["ok"])
    assert any(c.is_failure for c in cases.values()) == (code == 1)


# --------------------------------------------------------------------------- bad --junit paths


def _refused(capsys, args: list[str]) -> str:
    capsys.readouterr()
    assert _exit(args) == 2
    out = capsys.readouterr()
    assert "Traceback" not in out.err and len(out.err.strip().splitlines()) == 1, out.err
    assert "--junit" in out.err
    return out.err


def test_unwritable_junit_paths_exit_2_before_the_run(tmp_path, capsys):
    run = tmp_path / "run"
    notes = tmp_path / "notes.xml"
    notes.write_text("<notes>mine</notes>\n")
    (tmp_path / "a-file").write_text("x")
    for junit in (tmp_path, notes, tmp_path / "a-file" / "junit.xml", run / "junit.xml"):
        _refused(capsys, ["compare", *SHORT, "--out", str(run), "--junit", str(junit)])
        assert not run.exists()  # refused before the run: no run folder
    assert notes.read_text() == "<notes>mine</notes>\n"  # a file xval did not write is never overwritten
    for cmd in (["identify", "--out", str(run)], ["sweep", "--out", str(run)], ["check"]):
        err = _refused(capsys, [*cmd, "--junit", str(notes)])
        assert str(notes) in err
        assert not run.exists()
    assert notes.read_text() == "<notes>mine</notes>\n"


# --------------------------------------------------------------------------- the writer


_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=40)


@settings(max_examples=60, deadline=None)
@given(name=_text, classname=_text.filter(str.strip), message=_text, outcome=st.sampled_from(["passed", "failure", "skipped"]))
def test_any_text_gives_a_valid_file_that_reads_back(name, classname, message, outcome, tmp_path_factory, schema):
    """Engine output in messages (terminal escapes, NUL, markup) never breaks the file."""
    path = tmp_path_factory.mktemp("prop") / "junit.xml"
    path.write_bytes(to_xml([Suite("xval.compare.lq", [Case(classname, name, outcome, message)])], "compare", "0"))
    schema.validate(str(path))
    (case,) = [c for s in JUnitXml.fromfile(str(path)) for c in s]
    allowed = re.compile("[\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")
    keep = "".join(ch if allowed.fullmatch(ch) else "\ufffd" for ch in message)
    if outcome == "passed":
        assert case.is_passed
    else:
        (r,) = case.result
        assert isinstance(r, Failure if outcome == "failure" else Skipped)
        assert r.message.replace("\r\n", "\n").replace("\r", "\n") == keep.replace("\r\n", "\n").replace("\r", "\n")
