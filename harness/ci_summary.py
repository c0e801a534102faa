"""The GitHub Actions job summary: a command's verdict as Markdown, appended to ``$GITHUB_STEP_SUMMARY``.

GitHub sets ``GITHUB_STEP_SUMMARY`` to a file per step; whatever a step
appends there is shown on the run's summary page.  xval appends (never
overwrites: earlier steps' summaries are kept) one complete chunk with a
single ``write`` on a file opened with ``O_APPEND``, so a concurrent writer
cannot interleave inside it (an append cannot be made atomic by renaming).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from xval.harness.junit import Suite
from xval.harness.page import BAD, OK, cell, table
from xval.harness.errors import UsageError
ENV = "GITHUB_STEP_SUMMARY"
#: Failing cases listed in the summary at most (the JUnit file has them all).
MAX_LISTED = 40


def step_summary_path() -> Path | None:
    """The file named by ``$GITHUB_STEP_SUMMARY``, checked before any work; None when it is unset or empty.

    Raises
    ------
    UsageError
        The variable names a folder, or a file that cannot be appended to.
    """
    value = os.environ.get(ENV, "")
    if not value:
        return None
    path = Path(value)
    if path.is_dir():
        raise UsageError(f"{ENV}={value} is a folder; it must name a file (GitHub sets it), or unset it")
    target = path if path.exists() else path.parent
    if not os.access(target, os.W_OK):
        raise UsageError(f"{ENV}={value} cannot be appended to (no write permission or no such folder); unset it or name a writable file")
    return path


def markdown(title: str, verdict: str, suites: list[Suite], sections: Iterable[str] = ()) -> str:
    """The summary: a heading with the verdict, the given sections, a table of the suites and the failing cases."""
    out = [f"## {cell(title)}\n", f"{verdict}\n"]
    out += [s.strip() + "\n" for s in sections if s.strip()]
    rows = []
    for s in suites:
        passed = s.count("passed")
        failed = s.count("failure")
        rows.append([cell(s.name), str(len(s.cases)), str(passed), f"**{BAD} {failed}**" if failed else "0", str(s.count("skipped"))])
    if rows:
        out.append(table(["suite", "checks", f"{OK} passed", "failed", "skipped"], rows, {1, 2, 3, 4}))
    failures = [c for s in suites for c in s.cases if c.outcome == "failure"]
    if failures:
        out.append("\n**Failed checks**\n")
        out += [f"* `{cell(c.classname)}` {cell(c.name)}: {cell(c.message)}" for c in failures[:MAX_LISTED]]
        if len(failures) > MAX_LISTED:
            out.append(f"* … and {len(failures) - MAX_LISTED} more (see the JUnit file)")
    skipped = [c for s in suites for c in s.cases if c.outcome == "skipped"]
    if skipped:
        out.append("\n**Skipped**\n")
        out += [f"* `{cell(c.classname)}` {cell(c.name)}: {cell(c.message)}" for c in skipped[:MAX_LISTED]]
    return "\n".join(out) + "\n\n"


def append_step_summary(path: Path, text: str) -> None:
    """Append ``text`` to ``path`` in one write (the file is created when missing; its content is kept)."""
    data = text.encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        written = os.write(fd, data)
        while written < len(data):  # a short write (a signal, a full pipe): the rest, still appended
            written += os.write(fd, data[written:])
    finally:
        os.close(fd)
