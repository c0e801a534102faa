"""``xval compare --update-baseline``: rewrite the committed baseline with the new run's report.

Rules
-----
* The file rewritten is ``--baseline FILE`` (default
  :data:`DEFAULT_BASELINE`).  It must be an xval ``report.json`` (schema 1
  or 2) or not exist yet; anything else is refused with exit 2 before the
  run, and left untouched.  It must lie outside the run folder ``--out``.
* After the run the baseline becomes byte for byte the run's
  ``report.json``, written atomically; the figures that changed are printed,
  old -> new with their direction (:func:`xval.harness.baseline.figure_changes`).
  The exit code is 0 even when figures got worse: the update is explicit.
* A run that disagrees (a simulator beyond its tolerance) is not recorded:
  the baseline is left as it was and the exit code is 1.  Fix the
  discrepancy, or compare without ``--update-baseline``, first.
"""

from __future__ import annotations

import os
from pathlib import Path

from xval.harness.atomic import write_bytes
from xval.harness.baseline import load_baseline
from xval.harness.report_schema import Report
from xval.symbolic.errors import XvalError
from xval.harness.errors import UsageError
#: The committed baseline ``--update-baseline`` rewrites when no ``--baseline`` is given.
DEFAULT_BASELINE = Path("reports/baseline.json")


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def _existing_report(path: Path) -> Report:
    try:
        return load_baseline(path)
    except XvalError as exc:
        raise UsageError(
            f"--update-baseline: {path} is not an xval report ({exc}); xval rewrites only a report.json it wrote: "
            "give the path of the baseline report with --baseline"
        ) from None


def check_target(path: Path, out: Path) -> Report | None:
    """Before the run: the baseline to rewrite, read (None when it does not exist yet); UsageError (exit 2) if refused."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"--update-baseline: {path} is a folder; give the baseline file, e.g. --baseline {path / 'baseline.json'}")
    if _inside(path, Path(out)):
        raise UsageError(f"--update-baseline: the baseline {path} lies inside the run folder {out}; keep it outside, e.g. reports/baseline.json")
    if path.exists():
        old = _existing_report(path)
        if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK):
            raise UsageError(f"--update-baseline: {path} cannot be replaced (no write permission)")
        return old
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"--update-baseline: {path} cannot be created: {folder} is not a writable folder")
    return None


def write_baseline(path: Path, report_json: bytes) -> Path:
    """Replace ``path`` atomically with ``report_json`` (the run's ``report.json`` bytes).

    The file is checked again right before: one that has meanwhile become
    something other than an xval report is refused and left untouched.
    """
    path = Path(path)
    if path.exists():
        _existing_report(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_bytes(path, report_json)
