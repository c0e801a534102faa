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

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from xval.harness import report_sections
from xval.harness.atomic import write_bytes
from xval.harness.page import cell, write_page
from xval.harness.report_figures import Figure, PlotInputs, figures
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


def plot_inputs(report: Report, run_dir: Path) -> PlotInputs:
    """The plot inputs of a run folder's report (the robot loaded from the path the report names)."""
    conserve = frozenset(s for s, sc in report.config.scenarios.items() if sc.expect == "conserve-energy")
    return PlotInputs(tuple(report.scenario_names), conserve, lambda: _load_desc(report, run_dir))


def trajectories_of(scenario: str, sims: list[str], runs: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Like :func:`_load_runs`, from runs in memory (:class:`xval.harness.results.RunResult` by simulator).

    Each trajectory goes through the same NPZ encoding as the run folder's
    files, so the plots get the arrays :func:`render` would read back.
    """
    from xval.harness.run_files import read_npz

    out: dict[str, Any] = {}
    notes: list[str] = []
    for sim in sims:
        run = runs.get(sim)
        traj = run.trajectory if run is not None else None
        if traj is None:
            notes.append(f"{scenario}: no trajectory for {sim} ({sim}.npz missing)")
            continue
        buf = io.BytesIO()
        arrays = {"t": traj.t, "x": traj.x, "u": traj.u, "H": traj.H}
        arrays.update({k: getattr(traj, k) for k in ("engine_energy", "fine_t", "fine_x", "dissipated") if getattr(traj, k) is not None})
        np.savez(buf, **arrays)
        buf.seek(0)
        traj = read_npz(buf)  # type: ignore[arg-type]
        if len(traj.t) == 0:
            notes.append(f"{scenario}: {sim} has an empty trajectory")
            continue
        out[sim] = traj
    return out, notes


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


def render(run_dir: Path, drawn: tuple[list[Figure], list[str]] | None = None) -> list[Path]:
    """Write ``report.md``, ``report.html`` and ``plots/*.png`` for the run folder ``run_dir``.

    Parameters
    ----------
    run_dir : pathlib.Path
        The run folder (``report.json`` and the ``<scenario>/<sim>.npz`` files).
    drawn : (figures, notes), optional
        The plots already drawn from the same runs (:class:`FigureWorker`); by
        default they are drawn here from the folder's files.

    Returns
    -------
    list of pathlib.Path
        ``report.md``, ``report.html`` and the PNG files, in that order.
    """
    run_dir = Path(run_dir)
    source = run_dir / "report.json"
    report = Report.from_json(source.read_text(encoding="utf-8"), str(source))
    sims, scenarios = report.simulators, report.scenario_names
    if drawn is None:
        trajs: dict[str, dict[str, Any]] = {}
        notes: list[str] = []
        for scen in scenarios:
            trajs[scen], n = _load_runs(run_dir, scen, sims)
            notes += n
        figs = figures(plot_inputs(report, run_dir), trajs, notes)
    else:
        figs, notes = drawn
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
