"""CI summaries: ``$GITHUB_STEP_SUMMARY`` is appended to, and the example workflow runs real xval commands."""

from __future__ import annotations

import shlex
from pathlib import Path

import click
import pytest
import yaml

from xval.harness.cli import cli, main

ROOT = Path(__file__).resolve().parent.parent
WORKFLOW = ROOT / "examples" / "github-actions" / "xval.yml"
SHORT = ["--duration", "0.2", "--no-mcap", "--engines", "reference,mujoco", "--static-states", "0"]


def _exit(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(args)
    return int(exc.value.code or 0)


def test_summary_is_appended_and_earlier_content_kept(tmp_path, monkeypatch):
    summary = tmp_path / "step_summary.md"
    earlier = "# an earlier step\n\nits own summary, with ✓ and | pipes\n"
    summary.write_text(earlier, encoding="utf-8")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    assert _exit(["compare", *SHORT, "--scenario", "passive", "--out", str(tmp_path / "run")]) == 0
    text = summary.read_text(encoding="utf-8")
    assert text.startswith(earlier)
    chunk = text[len(earlier):]
    assert "## xval compare — " in chunk and "all simulators agree" in chunk
    assert "| xval.compare.passive |" in chunk  # the table of suites
    assert "`mujoco`" in chunk  # the simulator table of the report
    # a second command adds its own chunk after the first
    assert _exit(["check", "--engines", "mujoco", "--states", "5", "--no-linearization"]) == 0
    again = summary.read_text(encoding="utf-8")
    assert again.startswith(text) and "## xval check — " in again[len(text):]


def test_a_failing_check_is_listed_in_the_summary(tmp_path, monkeypatch):
    summary = tmp_path / "step_summary.md"
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))  # not there yet: created
    assert _exit(["check", "--engines", "mujoco", "--states", "5", "--no-linearization", "--tol", "0"]) == 1
    text = summary.read_text(encoding="utf-8")
    assert "✗ the static check fails" in text and "**Failed checks**" in text
    assert "`xval.check.static.mujoco`" in text and "> 0" in text


def test_unusable_step_summary_exits_2_before_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(tmp_path))  # a folder
    assert _exit(["compare", *SHORT, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "GITHUB_STEP_SUMMARY" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "run").exists()


# --------------------------------------------------------------------------- the example workflow


def _workflow() -> dict:
    data = yaml.safe_load(WORKFLOW.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _steps() -> list[dict]:
    jobs = _workflow()["jobs"]
    assert len(jobs) == 1
    (job,) = jobs.values()
    return job["steps"]


def _xval_commands() -> list[click.Context]:
    """Every ``xval ...`` line of the workflow, parsed by the CLI's own click parser (unknown options raise)."""
    out = []
    for step in _steps():
        for line in str(step.get("run", "")).splitlines():
            args = shlex.split(line)
            if args and args[0] == "xval":
                cmd = cli.commands[args[1]]
                out.append(cmd.make_context(args[1], args[2:]))
    return out


def test_workflow_parses_and_triggers_on_push_and_pull_requests():
    data = _workflow()
    triggers = data.get("on", data.get(True))  # YAML 1.1 reads the key `on` as true
    assert {"push", "pull_request"} <= set(triggers)
    assert data["permissions"]["checks"] == "write"  # the JUnit publisher creates a check run
    steps = _steps()
    assert all(("uses" in s) != ("run" in s) for s in steps)
    assert any("pip install" in s.get("run", "") and "-e ." in s["run"] for s in steps)


def test_workflow_runs_real_xval_commands_with_real_options():
    (ctx,) = _xval_commands()
    assert ctx.command.name == "compare"
    assert ctx.params["baseline"] == Path("reports/baseline.json")
    junit = ctx.params["junit"]
    assert junit == Path("reports/junit.xml")
    steps = _steps()
    upload = next(s for s in steps if s.get("uses", "").startswith("actions/upload-artifact@"))
    paths = upload["with"]["path"].split()
    assert str(ctx.params["out"]) in paths and str(junit) in paths  # the run folder compare writes, and the JUnit file
    assert upload["if"] == "always()"  # uploaded also when the comparison failed
    publish = next(s for s in steps if "junit" in s.get("uses", ""))
    assert publish["with"]["report_paths"] == str(junit) and publish["if"] == "always()"


def test_the_readme_shows_the_workflow_and_its_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Use in CI", 1)[1].split("\n## ", 1)[0]
    assert "examples/github-actions/xval.yml" in section
    assert len(_xval_commands()) == 1
    line = next(ln for s in _steps() for ln in str(s.get("run", "")).splitlines() if ln.startswith("xval "))
    assert line in section
