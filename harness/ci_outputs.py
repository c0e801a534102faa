"""What a command hands a CI system: the ``--junit`` file and the GitHub job summary.

The command line calls :func:`prepare` before any work (an unwritable
``--junit`` path or ``$GITHUB_STEP_SUMMARY`` exits 2 with one line, nothing
run) and :meth:`CiOutputs.publish` once the results are in, whatever they
are: a failing run is exactly what CI must see.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from xval.harness.junit import Suite, check_junit_path, write_junit
from xval.harness.errors import UsageError
if TYPE_CHECKING:
    from xval.harness.check_result import CheckResult
    from xval.harness.report_schema import Report


@dataclass(frozen=True)
class CiOutputs:
    """Where the JUnit file and the job summary go (None: not wanted)."""

    junit: Path | None
    step_summary: Path | None

    def publish(self, command: str, suites: Callable[[], list[Suite]], title: str, verdict: str, sections: Iterable[str] = ()) -> None:
        """Write the JUnit file and append the job summary (built only when one of them is wanted)."""
        if self.junit is None and self.step_summary is None:
            return
        built = suites()
        try:
            if self.junit is not None:
                write_junit(self.junit, built, command)
            if self.step_summary is not None:
                from xval.harness.ci_summary import append_step_summary, markdown

                append_step_summary(self.step_summary, markdown(title, verdict, built, sections))
        except OSError as exc:  # checked before the run; the disk filled up or the folder went away since
            raise UsageError(f"could not write the CI output ({exc.filename or self.junit}): {exc.strerror or exc}") from None


def prepare(junit: Path | None, out: Path | None = None) -> CiOutputs:
    """Check the ``--junit`` path and ``$GITHUB_STEP_SUMMARY`` before any work (UsageError, exit 2)."""
    from xval.harness.ci_summary import step_summary_path

    return CiOutputs(check_junit_path(junit, out) if junit is not None else None, step_summary_path())


# --------------------------------------------------------------------------- one call per command


def publish_compare(ci: CiOutputs, report: Report, baseline: Report | None, regressions: list, baseline_text: str = "") -> None:
    """``xval compare``: the scenarios, the static check and, with a baseline, its figures."""
    from xval.harness import report_sections
    from xval.harness.junit_cases import compare_suites

    verdict = "Overall: **all simulators agree**" if report.agrees else "Overall: **✗ DISCREPANCY beyond tolerance**"
    if regressions:
        verdict += f"; **✗ {len(regressions)} figure(s) worse than the baseline**"
    table = report_sections.summary(report).replace("## Summary", "### Simulators", 1)
    extra = ["\n".join(ln for ln in table.splitlines() if not ln.startswith("Overall:"))]  # the verdict is already the heading's
    if baseline_text:
        extra.append("### Baseline\n\n```\n" + baseline_text + "\n```")
    ci.publish("compare", lambda: compare_suites(report, baseline, regressions), f"xval compare — {report.robot.name}", verdict, extra)


def publish_check(ci: CiOutputs, result: CheckResult, linearization: dict | None, ok: bool) -> None:
    """``xval check``: the static check per engine and term, and the linearization."""
    from xval.harness.junit_cases import check_suites
    from xval.harness.report_schema import static_check_from_dict

    static = static_check_from_dict(result.to_dict(), "static check")
    verdict = "Overall: **the static check passes**" if ok else "Overall: **✗ the static check fails**"
    ci.publish("check", lambda: check_suites(static, linearization), f"xval check — {result.robot}", verdict)


def publish_identify(ci: CiOutputs, result: dict) -> None:
    """``xval identify``: per engine and model."""
    from xval.harness.junit_cases import identify_suites

    verdict = "Overall: **every identification within its tolerance**" if result.get("ok") else "Overall: **✗ an identification misses its tolerance**"
    ci.publish("identify", lambda: identify_suites(result), f"xval identify — {result.get('robot', '')}", verdict)


def publish_sweep(ci: CiOutputs, report: dict) -> None:
    """``xval sweep``: the fitted orders and the Monte Carlo check."""
    from xval.harness.junit_cases import sweep_suites

    verdict = "Overall: **every fitted order within its band**" if report.get("ok") else "Overall: **✗ a fitted order or the Monte Carlo check fails**"
    ci.publish("sweep", lambda: sweep_suites(report), f"xval sweep — {Path(str(report.get('robot', ''))).stem}", verdict)
