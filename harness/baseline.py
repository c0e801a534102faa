"""Regression check of a report against a committed baseline.

Every figure the schema declares a :class:`xval.harness.report_schema.Metric`
is compared in its declared direction; nothing is decided by a field's name.

* ``lower``: regresses when ``|new| > |old| (1 + relative) + absolute``;
* ``higher``: a number regresses when ``new < old / (1 + relative) - absolute``,
  a flag when it turns from true to false, a status when it ranks lower;
* ``equal``: regresses on any change.

A value missing on either side (not measured) is not compared.  A simulator
that ran in the baseline with status ``ok`` must run again; when its status
got worse, its other figures are not compared.  Volatile fields (timings,
environment) carry no metric and are never compared.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from xval.harness.report_schema import Metric, Report, SimulatorEntry
from xval.symbolic.errors import DescriptionError

#: Declared tolerances of the baseline comparison.
BASELINE_TOLERANCE = {"relative": 1.0, "absolute": 1e-10}


@dataclass(frozen=True)
class Regression:
    """One figure that got worse."""

    path: str
    old: Any
    new: Any
    note: str


def load_baseline(path: str | Path) -> Report:
    """Read a baseline report (a ``report.json`` of schema 1 or 2)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DescriptionError(str(path), "(file)", f"expected a readable report.json baseline: {exc}") from None
    return Report.from_json(text, str(path))


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _compare_value(path: str, metric: Metric, old: Any, new: Any, tol: dict[str, float]) -> Iterator[Regression]:
    """Regressions of one declared figure (a number, flag, string, or a list/dict of them)."""
    if old is None or new is None:
        return
    if isinstance(old, list):
        for i, o in enumerate(old):
            if isinstance(new, list) and i < len(new):
                yield from _compare_value(f"{path}[{i}]", metric, o, new[i], tol)
        return
    if isinstance(old, dict):
        for k, o in old.items():
            if isinstance(new, dict) and k in new:
                yield from _compare_value(f"{path}.{k}", metric, o, new[k], tol)
        return
    if metric.direction == "equal":
        if new != old:
            yield Regression(path, old, new, "changed; it must stay equal")
        return
    if isinstance(old, str):
        rank = lambda v: metric.rank.index(v) if v in metric.rank else -1  # noqa: E731
        if rank(new) < rank(old):
            yield Regression(path, old, new, "worse than the baseline")
        return
    if isinstance(old, bool):
        if old and not new:
            yield Regression(path, old, new, "was true")
        return
    if not _number(new) or math.isnan(new):
        yield Regression(path, old, new, "not a number any more")
        return
    if metric.direction == "lower":
        limit = abs(old) * (1 + tol["relative"]) + tol["absolute"]
        if abs(new) > limit:
            ratio = abs(new) / abs(old) if old else math.inf
            yield Regression(path, old, new, f"{ratio:.3g}x the baseline (limit {limit:.3g})")
    else:
        limit = old / (1 + tol["relative"]) - tol["absolute"]
        if new < limit:
            yield Regression(path, old, new, f"below the baseline (limit {limit:.3g})")


def _walk(path: str, old: Any, new: Any, tol: dict[str, float]) -> Iterator[Regression]:
    """Regressions of every declared figure under two values of the same schema type."""
    if old is None or new is None:
        return
    if dataclasses.is_dataclass(old):
        for f in dataclasses.fields(old):
            sub = f"{path}.{f.name}" if path else f.name
            o, n = getattr(old, f.name), getattr(new, f.name)
            metric = f.metadata.get("metric")
            if metric is not None:
                yield from _compare_value(sub, metric, o, n, tol)
            elif not f.metadata:
                yield from _walk(sub, o, n, tol)
    elif isinstance(old, dict):
        for k, o in old.items():
            if k in new:
                yield from _walk(f"{path}.{k}", o, new[k], tol)
    elif isinstance(old, list):
        for i, (o, n) in enumerate(zip(old, new)):
            yield from _walk(f"{path}[{i}]", o, n, tol)


def _simulator(sim: str, old: SimulatorEntry, new: SimulatorEntry | None, tol: dict[str, float]) -> list[Regression]:
    path = f"engines.{sim}"
    if new is None:
        return [Regression(path, "ok", "missing", "simulator not run")] if old.status == "ok" else []
    if old.status == "ok" and new.status != "ok":
        return [Regression(f"{path}.status", "ok", new.status, new.reason)]
    regs = list(_walk(path, old, new, tol))
    return [dataclasses.replace(r, note=new.verdict.summary) if r.path == f"{path}.verdict.agrees" else r for r in regs]


def compare_to_baseline(report: Report, baseline: Report, tol: dict[str, float] = BASELINE_TOLERANCE) -> list[Regression]:
    """Figures of ``report`` that are worse than in ``baseline``."""
    out: list[Regression] = []
    for f in dataclasses.fields(baseline):
        if f.name == "engines":
            for sim, old in baseline.engines.items():
                out += _simulator(sim, old, report.engines.get(sim), tol)
        elif "metric" in f.metadata:
            out += _compare_value(f.name, f.metadata["metric"], getattr(baseline, f.name), getattr(report, f.name), tol)
        elif not f.metadata:
            out += _walk(f.name, getattr(baseline, f.name), getattr(report, f.name), tol)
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


# --------------------------------------------------------------------------- the diff of a baseline update


@dataclass(frozen=True)
class FigureChange:
    """One declared figure that differs between two reports.

    ``direction`` is the figure's :class:`xval.harness.report_schema.Metric`
    direction (``lower``, ``higher``, ``equal``), or ``""`` for a whole entry
    (a simulator, a scenario, a body) that appeared or disappeared;
    ``verdict`` is ``better``, ``worse``, ``changed``, ``added`` or ``removed``.
    """

    path: str
    old: Any
    new: Any
    direction: str
    verdict: str


def _same(a: Any, b: Any) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def _judge(metric: Metric, old: Any, new: Any) -> str:
    if metric.direction == "equal" or old is None or new is None:
        return "changed" if old is not None and new is not None else "added" if old is None else "removed"
    if isinstance(old, str) or isinstance(new, str):
        rank = lambda v: metric.rank.index(v) if v in metric.rank else -1  # noqa: E731
        return "changed" if rank(new) == rank(old) else "better" if rank(new) > rank(old) else "worse"
    if isinstance(old, bool) or isinstance(new, bool):
        return "better" if new else "worse"
    if not (_number(old) and _number(new)) or math.isnan(old) or math.isnan(new):
        return "changed"
    if metric.direction == "lower":
        return "better" if abs(new) < abs(old) else "worse" if abs(new) > abs(old) else "changed"
    return "better" if new > old else "worse" if new < old else "changed"


def _value_changes(path: str, metric: Metric, old: Any, new: Any) -> Iterator[FigureChange]:
    """Changes of one declared figure (a number, flag, string, or a list/dict of them)."""
    if isinstance(old, list) or isinstance(new, list):
        o, n = (old if isinstance(old, list) else []), (new if isinstance(new, list) else [])
        for i in range(max(len(o), len(n))):
            yield from _value_changes(f"{path}[{i}]", metric, o[i] if i < len(o) else None, n[i] if i < len(n) else None)
    elif isinstance(old, dict) or isinstance(new, dict):
        o, n = (old if isinstance(old, dict) else {}), (new if isinstance(new, dict) else {})
        for k in list(o) + [k for k in n if k not in o]:
            yield from _value_changes(f"{path}.{k}", metric, o.get(k), n.get(k))
    elif not _same(old, new):
        yield FigureChange(path, old, new, metric.direction, _judge(metric, old, new))


def _entry_changes(path: str, old: Any, new: Any) -> Iterator[FigureChange]:
    """Changes of every declared figure under two values of the same schema type (either may be missing)."""
    if old is None and new is None:
        return
    obj = old if old is not None else new
    if dataclasses.is_dataclass(obj):
        if old is None or new is None:
            yield FigureChange(path, "absent" if old is None else "present", "present" if old is None else "absent", "", "added" if old is None else "removed")
            return
        for f in dataclasses.fields(obj):
            sub = f"{path}.{f.name}" if path else f.name
            if "metric" in f.metadata:
                yield from _value_changes(sub, f.metadata["metric"], getattr(old, f.name), getattr(new, f.name))
            elif not f.metadata:
                yield from _entry_changes(sub, getattr(old, f.name), getattr(new, f.name))
    elif isinstance(obj, dict):
        o, n = old or {}, new or {}
        for k in list(o) + [k for k in n if k not in o]:
            yield from _entry_changes(f"{path}.{k}", o.get(k), n.get(k))
    elif isinstance(obj, list):
        o, n = old or [], new or []
        for i in range(max(len(o), len(n))):
            yield from _entry_changes(f"{path}[{i}]", o[i] if i < len(o) else None, n[i] if i < len(n) else None)


def figure_changes(old: Report, new: Report) -> list[FigureChange]:
    """Every declared figure (see :class:`xval.harness.report_schema.Metric`) whose value differs from ``old`` to ``new``.

    Volatile and descriptive fields are not figures and are left out; a
    simulator, scenario or body present on one side only is one change.
    """
    return list(_entry_changes("", old, new))


def format_changes(changes: list[FigureChange]) -> str:
    """A plain-text table of the changes: figure, old -> new, direction and whether it got better or worse."""
    if not changes:
        return "baseline: no figure changed"
    counts = {v: sum(c.verdict == v for c in changes) for v in ("better", "worse", "changed", "added", "removed")}
    head = f"baseline: {len(changes)} figure(s) changed (" + ", ".join(f"{n} {v}" for v, n in counts.items() if n) + ")"
    fmt = lambda v: f"{v:.4g}" if _number(v) else str(v)  # noqa: E731
    w = max(len(c.path) for c in changes)
    wo = max(len(fmt(c.old)) for c in changes)
    what = {"lower": "lower is better", "higher": "higher is better", "equal": "must stay equal", "": "entry"}
    lines = [head] + [f"{c.path:<{w}}  {fmt(c.old):>{wo}} -> {fmt(c.new)}  ({what.get(c.direction, c.direction)}: {c.verdict})" for c in changes]
    return "\n".join(lines)
