"""Regression check of a report against a committed baseline.

Every "lower is better" figure of the baseline (errors, gaps, residuals,
drifts, under ``engines``) is compared with the new report; a figure
regresses when ``new > old * (1 + relative) + absolute``.  A simulator whose
status or verdict got worse (``ok`` to anything else, agrees to disagrees)
regresses too.  Timing and environment fields are ignored.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from symbolic.errors import DescriptionError

#: Declared tolerances of the baseline comparison.
BASELINE_TOLERANCE = {"relative": 1.0, "absolute": 1e-10}
_LOWER_IS_BETTER = ("error", "gap", "residual_max", "drift", "model_energy_max_abs", "max_abs_J", "convergence", "q_max", "qd_max", "q_rms", "qd_rms", "final_q", "final_qd")
_SKIP = {"wall_s", "timings_s", "steps", "cvodes_wall_s", "duration_s", "tolerance_rad", "compared_until_s", "first_exceed_s", "diverged_at_s"}


@dataclass(frozen=True)
class Regression:
    """One figure that got worse."""

    path: str
    old: Any
    new: Any
    note: str


def _leaves(obj: Any, prefix: str = ""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k in _SKIP:
                continue
            yield from _leaves(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


def _lookup(obj: Any, path: str) -> Any:
    cur = obj
    for part in path.replace("[", ".[").split("."):
        if part.startswith("["):
            idx = int(part[1:-1])
            if not isinstance(cur, list) or idx >= len(cur):
                return None
            cur = cur[idx]
        else:
            if not isinstance(cur, dict) or part not in cur:
                return None
            cur = cur[part]
    return cur


def load_baseline(path: str | Path) -> dict[str, Any]:
    """Read a baseline report (a ``report.json``)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DescriptionError(str(path), "(file)", f"expected a readable report.json baseline: {exc}") from None
    if not isinstance(data, dict) or "schema_version" not in data or "engines" not in data:
        raise DescriptionError(str(path), "schema_version", "expected a report.json written by `xval compare`")
    return data


def compare_to_baseline(report: dict[str, Any], baseline: dict[str, Any], tol: dict[str, float] = BASELINE_TOLERANCE) -> list[Regression]:
    """Figures of ``report`` that are worse than in ``baseline``."""
    out: list[Regression] = []
    for sim, old in baseline.get("engines", {}).items():
        new = report.get("engines", {}).get(sim)
        if new is None:
            if old.get("status") == "ok":
                out.append(Regression(f"engines.{sim}", "ok", "missing", "simulator not run"))
            continue
        if old.get("status") == "ok" and new.get("status") != "ok":
            out.append(Regression(f"engines.{sim}.status", "ok", new.get("status"), new.get("reason", "")))
            continue
        if old.get("verdict", {}).get("agrees") and not new.get("verdict", {}).get("agrees"):
            out.append(Regression(f"engines.{sim}.verdict.agrees", True, False, new["verdict"].get("summary", "")))
        for path, oval in _leaves(old, f"engines.{sim}"):
            leaf = path.rsplit(".", 1)[-1].split("[")[0]
            if not isinstance(oval, (int, float)) or isinstance(oval, bool) or not any(s in leaf for s in _LOWER_IS_BETTER):
                continue
            nval = _lookup(report, path)
            if nval is None:
                continue
            if not isinstance(nval, (int, float)) or (isinstance(nval, float) and math.isnan(nval)):
                out.append(Regression(path, oval, nval, "not a number any more"))
                continue
            limit = abs(oval) * (1 + tol["relative"]) + tol["absolute"]
            if abs(nval) > limit:
                ratio = abs(nval) / abs(oval) if oval else math.inf
                out.append(Regression(path, oval, nval, f"{ratio:.3g}x the baseline (limit {limit:.3g})"))
    return out


def format_regressions(regs: list[Regression]) -> str:
    """A plain-text table of regressions."""
    if not regs:
        return "baseline: no regressions"
    w = max(len(r.path) for r in regs)
    lines = [f"baseline: {len(regs)} regression(s)", f"{'figure':<{w}}  {'baseline':>12}  {'now':>12}  note"]
    for r in regs:
        fmt = lambda v: f"{v:.4g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)  # noqa: E731
        lines.append(f"{r.path:<{w}}  {fmt(r.old):>12}  {fmt(r.new):>12}  {r.note}")
    return "\n".join(lines)
