"""Render a run folder's ``report.json`` and trajectories as ``report.md`` and ``report.html``.

:func:`render` reads ``<run>/report.json`` (any schema :meth:`Report.from_json`
reads) and the ``<run>/<scenario>/<sim>.npz`` files written by
``xval compare``, and writes, atomically:

* ``<run>/plots/*.png`` -- per scenario the first and last joint against
  time (the paper's Figure 4 for its scenario) and, for a scenario expected
  to conserve energy, the drift H(t) − H(0); over all scenarios the error
  against the reference and the energy-balance residual (log scale); a 3-D
  snapshot of the reference run of the first scenario;
* ``<run>/report.md`` and the self-contained ``<run>/report.html``
  (:mod:`xval.harness.page`), the sections from :mod:`xval.harness.report_sections`.

The output depends only on the run folder's contents, so rendering twice
gives byte-identical files.  A simulator without a trajectory (engine
unavailable, run failed before its first sample, a missing or unreadable
``.npz``) is left out of the plots with a note; it never stops the rendering.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from xval.harness import plots, report_sections
from xval.harness.atomic import write_bytes
from xval.harness.page import cell, write_page
from xval.harness.report_schema import Report

#: The Foxglove how-to appended to every report.
FOXGLOVE_SECTION = Path(__file__).with_name("mcap_README_section.md")


def _load_runs(run_dir: Path, scenario: str, sims: list[str]) -> tuple[dict[str, Any], list[str]]:
    """Trajectories of ``sims`` in ``scenario`` that exist; notes for the others."""
    from xval.harness.run_files import read_npz

    out: dict[str, Any] = {}
    notes: list[str] = []
    for sim in sims:
        path = run_dir / scenario / f"{sim}.npz"
        if not path.exists():
            notes.append(f"{scenario}: no trajectory for {sim} ({path.name} missing)")
            continue
        try:
            traj = read_npz(path)
        except Exception as exc:  # a damaged file is reported, not fatal
            notes.append(f"{scenario}: {path.name} could not be read ({type(exc).__name__}: {exc})")
            continue
        if len(traj.t) == 0:
            notes.append(f"{scenario}: {sim} has an empty trajectory")
            continue
        out[sim] = traj
    return out, notes


def _load_desc(report: Report, run_dir: Path) -> tuple[Any, str]:
    """The robot description named in the report, or ``(None, why)``."""
    p = report.robot.description
    if not p:
        return None, "report.json names no robot description"
    candidates = [Path(p)] if Path(p).is_absolute() else [run_dir / p, Path(p), Path(__file__).resolve().parent.parent / p]
    for c in candidates:
        if c.is_file():
            try:
                from xval.symbolic.description import load_description

                return load_description(c), ""
            except Exception as exc:
                return None, f"the robot description {p} could not be loaded ({type(exc).__name__}: {exc})"
    return None, f"the robot description {p} was not found"


def _figures(report: Report, run_dir: Path, trajs: dict[str, dict[str, Any]], notes: list[str]) -> list[tuple[str, bytes, str, str]]:
    """``(file name, PNG, caption, section)`` of every plot."""
    figs: list[tuple[str, bytes, str, str]] = []
    with_runs = {s: r for s, r in trajs.items() if r}
    for scen, runs in with_runs.items():
        figs.append((f"joint_angles_{scen}.png", plots.png(plots.joint_angles(scen, runs)), f"{scen}: first and last joint against time", "time"))
    if with_runs:
        figs.append(("error_vs_reference.png", plots.png(plots.errors(with_runs)), "max over joints of |q − q_ref| against time", "error"))
        figs.append(("energy_residual.png", plots.png(plots.residuals(with_runs)), "energy-balance residual |ΔH − W|", "energy"))
    for scen, runs in with_runs.items():
        sc = report.config.scenarios.get(scen)
        if sc is not None and sc.expect == "conserve-energy":
            figs.append((f"energy_drift_{scen}.png", plots.png(plots.drift(scen, runs)), f"{scen}: energy drift H(t) − H(0)", "energy"))
    first = report.scenario_names[0] if report.scenario_names else None
    ref = trajs.get(first, {}).get("reference") if first else None
    if ref is None:
        notes.append(f"3-D snapshot skipped: no reference trajectory of {first or 'any scenario'}")
        return figs
    desc, why = _load_desc(report, run_dir)
    if desc is None:
        notes.append(f"3-D snapshot skipped: {why}")
        return figs
    try:
        figs.append((f"snapshot_3d_{first}.png", plots.png(plots.snapshot(desc, ref, first)), f"3-D snapshot of the reference {first} run", "snapshot"))
    except Exception as exc:
        notes.append(f"3-D snapshot skipped: {type(exc).__name__}: {exc}")
    return figs


def _identification(run_dir: Path) -> str:
    """The identification section when ``xval identify`` wrote into this run folder, else ''."""
    path = run_dir / "identification.json"
    if not path.is_file():
        return ""
    from xval.harness.identify_page import identification_markdown

    try:
        result = json.loads(path.read_text(encoding="utf-8"))
        text = identification_markdown(result, level=2)
    except Exception as exc:  # a damaged file is reported, not fatal
        return f"## Base-parameter identification\n\n*identification.json could not be read ({cell(type(exc).__name__)}: {cell(exc)})*\n"
    return text + "\nThe torque plot is in `identification.html` in this folder.\n"


def render(run_dir: Path) -> list[Path]:
    """Write ``report.md``, ``report.html`` and ``plots/*.png`` for the run folder ``run_dir``.

    Returns
    -------
    list of pathlib.Path
        ``report.md``, ``report.html`` and the PNG files, in that order.
    """
    import matplotlib

    matplotlib.use("Agg")
    run_dir = Path(run_dir)
    source = run_dir / "report.json"
    report = Report.from_json(source.read_text(encoding="utf-8"), str(source))
    sims, scenarios = report.simulators, report.scenario_names
    trajs: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    for scen in scenarios:
        trajs[scen], n = _load_runs(run_dir, scen, sims)
        notes += n
    rc = {"font.size": 9, "axes.titlesize": 10, "path.simplify": True, "axes.prop_cycle": matplotlib.rcParamsDefault["axes.prop_cycle"]}
    # a diverged run holds NaN/inf: its arithmetic is expected, not worth a warning
    with matplotlib.rc_context(rc), np.errstate(all="ignore"):
        figs = _figures(report, run_dir, trajs, notes)
    (run_dir / "plots").mkdir(exist_ok=True)
    written = [write_bytes(run_dir / "plots" / name, data) for name, data, _, _ in figs]

    title = f"xval comparison — {report.robot.name}"
    md = [f"# {cell(title)}\n", f"Simulators: {', '.join(sims)}; scenarios: {', '.join(scenarios)}.\n"]
    md += [report_sections.summary(report), report_sections.paper_check(report), report_sections.model(report), "## Scenarios\n"]
    md += [report_sections.scenario(report, s) for s in scenarios]
    md.append("## Plots\n")
    for section, heading in (("time", "Joint angles"), ("error", "Error against the reference"), ("energy", "Energy"), ("snapshot", "3-D snapshot")):
        items = [f for f in figs if f[3] == section]
        if items:
            md.append(f"### {heading}\n")
            md += [f"![{cell(caption)}](plots/{name})\n\n*{cell(caption)}*\n" for name, _, caption, _ in items]
    if notes:
        md += ["### Notes\n"] + [f"* {cell(n)}" for n in notes] + [""]
    md += [report_sections.static(report), _identification(run_dir), report_sections.settings(report), report_sections.versions(report)]
    if FOXGLOVE_SECTION.is_file():
        text = FOXGLOVE_SECTION.read_text(encoding="utf-8")
        md.append(text if text.lstrip().startswith("#") else "## Open in Foxglove\n\n" + text)
    images = {f"plots/{name}": data for name, data, _, _ in figs}
    return write_page(run_dir, "report", title, "\n".join(m for m in md if m), images) + written
