"""``xval sweep``: convergence and cost over engines x integrators x step sizes x scenarios.

Every *cell* (engine, integrator, substeps, scenario; :mod:`xval.harness.sweep_grid`)
runs one engine with ``substeps`` steps per control period (engine step
``h = dt / substeps``) and is measured against the reference (adaptive DOPRI5
on the symbolic model) by :func:`xval.harness.sweep_worker.run_cell`:

* ``traj_error_rad``: max |q - q_ref| over the run (rad);
* ``energy_drift_J``: max |H(t) - H(0)| of the symbolic energy on the
  engine's states (the natural metric of a scenario that conserves energy, J);
* ``energy_residual_J``: max per-interval energy-balance residual
  ``dH_k - u_k . dq_k`` (J; meaningful for the closed loop);
* ``wall_per_sim_s``: wall time of the engine's stepping per simulated second;
* ``lockstep_gap_rad``: the engine against the symbolic model advanced with
  the engine's own scheme at the same step (model error, not integration error).

The grid comes from the engine registry (every engine, each integrator with a
fixed step) and the robot's bundle (its scenarios, by default all of them).
The reference is computed **once per scenario in the parent** and its
trajectory arrays (``t``, ``x``, ``H``; a few hundred rows) are shipped to the
workers inside each cell's argument.  Cells run in a local process pool or on
a Dask cluster (:mod:`xval.harness.sweep_pools`); a cell that fails is recorded
with its error and the others finish.

Convergence orders are fitted per engine-integrator (:mod:`xval.harness.convergence`)
on the energy drift of the first scenario that expects energy conservation
(else on the trajectory error of the first scenario), and judged against the
band of the integrator's nominal order in the registry.  With ``perturb`` the
Monte Carlo check of :mod:`xval.harness.monte_carlo` runs too.  This module
orchestrates and writes the output files.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from xval.harness.atomic import write_bytes, write_text
from xval.harness.convergence import (
    ENERGY_ROUNDOFF_REL,
    FLOOR_FACTOR,
    TRAJ_FLOOR_RAD,
    energy_floor,
    fit_order,
    fit_orders,
    order_band,
)
from xval.harness.engines.registry import ENGINE_NAMES, ENGINES
from xval.harness.jsonable import to_jsonable
from xval.harness.progress import silent
from xval.harness.sweep_grid import (
    SWEEP_SUBSTEPS,
    Cell,
    cells,
    nominal_orders,
    swept_integrator_names,
)
from xval.harness.sweep_pools import executor_label, map_jobs
from xval.harness.sweep_worker import clear_context, energy_figures, robot_context, run_cell, run_friction
from xval.harness.errors import UsageError
__all__ = ["ENERGY_ROUNDOFF_REL", "Cell", "SweepOptions", "cells", "fit_order", "order_band", "orders_table", "run_cell", "run_sweep", "write_outputs"]

#: The scenario expectation whose runs conserve energy: orders are fitted on their energy drift.
CONSERVING = "conserve-energy"


@dataclass
class SweepOptions:
    """Options of ``xval sweep`` (see the CLI).

    ``engines`` default to every engine of the registry, ``integrators`` (a
    filter by name) to every fixed-step integrator, ``substeps`` to
    :data:`xval.harness.sweep_grid.SWEEP_SUBSTEPS` (up to an integrator's
    ``sweep_max_substeps`` in the registry), ``scenarios`` to every scenario
    of the robot's bundle.  ``duration`` (s) overrides every
    scenario's duration; ``perturb`` > 0 adds the Monte Carlo check.
    """

    robot: Path | None = None
    engines: tuple[str, ...] = ENGINE_NAMES
    integrators: tuple[str, ...] | None = None
    substeps: tuple[int, ...] | None = None
    scenarios: tuple[str, ...] | None = None
    duration: float | None = None
    jobs: int | None = None
    scheduler: str | None = None
    perturb: float = 0.0
    samples: int = 4
    mc_states: int = 50
    seed: int = 0
    lockstep: bool = True
    timeout_s: float | None = None
    out: Path | None = Path("reports/sweep")
    write: bool = True
    extra_cells: list[dict] = field(default_factory=list)
    #: Called with a short message as each reference run and each cell is done (see harness.progress).
    progress: Callable[[str], None] = field(default=silent, repr=False, compare=False)


def _fit_scenario(scenarios: dict[str, Any], names: tuple[str, ...]) -> tuple[str, str]:
    """(scenario, metric) the orders are fitted on."""
    for s in names:
        if scenarios[s].expect == CONSERVING:
            return s, "energy_drift_J"
    return names[0], "traj_error_rad"


def run_sweep(opts: SweepOptions) -> dict[str, Any]:
    """Run the grid (and the Monte Carlo check), fit the orders, write the outputs; return the report.

    Raises
    ------
    UsageError
        For an engine the registry does not know, or a grid left empty by
        ``integrators`` (an engine without any of them is left out).
    DescriptionError
        For a robot file that does not load, or a scenario its bundle lacks.
    """
    unknown = [e for e in opts.engines if e not in ENGINE_NAMES]
    if unknown:
        raise UsageError(f"unknown engine {unknown[0]!r}; choose from {', '.join(ENGINE_NAMES)}")
    try:
        return _run(opts)
    finally:
        clear_context()  # no robot stays loaded in this process after the sweep


def _run(opts: SweepOptions) -> dict[str, Any]:
    from xval.harness.simulate import RunConfig
    from xval.harness.reference_runs import run_reference

    t_start = time.perf_counter()
    robot_arg = str(opts.robot) if opts.robot else ""
    opts.progress("loading the robot and its model")
    ctx = robot_context(robot_arg)
    bundle, model, ctrl = ctx.bundle, ctx.model, ctx.controller
    scen_names = tuple(opts.scenarios) if opts.scenarios else tuple(bundle.scenarios)
    grid = cells(opts.engines, opts.substeps, scen_names, integrators=opts.integrators, robot=robot_arg, duration=opts.duration, lockstep=opts.lockstep, timeout_s=opts.timeout_s)
    if not grid and not opts.extra_cells:
        raise UsageError(f"no cell to run: none of the engines {', '.join(opts.engines)} has a fixed-step integrator among --integrators {','.join(opts.integrators or ())}")
    refs: dict[str, dict] = {}
    ref_info: dict[str, dict] = {}
    for s in scen_names:
        scen = bundle.scenario(s)
        if opts.duration:
            scen = scen.with_duration(opts.duration)
        opts.progress(f"reference run: {s}")
        r = run_reference(model, ctrl, scen, RunConfig(dt=ctrl.dt))
        tr = r.trajectory
        refs[s] = {"t": tr.t, "x": tr.x, "H": tr.H}
        drift, residual = energy_figures(tr, run_friction(model, "reference"))
        ref_info[s] = {"status": r.status, "duration_s": scen.duration, "wall_s": r.wall_s, "energy_drift_J": drift, "energy_residual_J": residual, "H0_J": _finite(tr.H[0]) if len(tr.t) else None}
    t_ref = time.perf_counter() - t_start
    jobs = [dict(asdict(c), reference=refs[c.scenario]) for c in grid]
    jobs += [dict(extra, reference=refs[extra["scenario"]]) for extra in opts.extra_cells]
    t = time.perf_counter()
    n_cells = len(jobs)
    results = map_jobs(run_cell, jobs, n_jobs=opts.jobs, scheduler=opts.scheduler, preload=opts.engines,
                       on_done=lambda k, r: opts.progress(f"cell {k}/{n_cells}: {r.get('key', '')}"))
    t_cells = time.perf_counter() - t

    fit_scen, metric = _fit_scenario(bundle.scenarios, scen_names)
    fi = ref_info[fit_scen]
    floor = energy_floor(fi["energy_drift_J"], fi["H0_J"]) if metric == "energy_drift_J" else TRAJ_FLOOR_RAD
    nominal = nominal_orders(ENGINES)
    orders = fit_orders(results, metric, fit_scen, floor, nominal)
    orders_traj = {s: fit_orders(results, "traj_error_rad", s, TRAJ_FLOOR_RAD, nominal) for s in scen_names}

    mc, t_mc = _monte_carlo(opts, bundle.path)
    failed = [r["key"] for r in results if r.get("status") not in ("ok", "diverged", "unavailable")]
    orders_ok = all(o["ok"] for o in orders.values())
    report: dict[str, Any] = {
        "schema": "xval.sweep/1",
        "robot": str(opts.robot or bundle.path),
        "dt_s": ctrl.dt,
        "grid": {"engines": list(opts.engines), "integrators": list(opts.integrators or swept_integrator_names([e for e in ENGINES if e.name in opts.engines])), "substeps": list(opts.substeps or SWEEP_SUBSTEPS), "substeps_capped": {} if opts.substeps else _caps(opts.engines), "scenarios": list(scen_names), "duration_override_s": opts.duration, "cells": len(jobs)},
        "executor": executor_label(opts.jobs, opts.scheduler),
        "reference": ref_info,
        "reference_shipping": "computed once per scenario in the parent; t, x, H arrays shipped inside each cell's argument",
        "orders": orders,
        "orders_fit": {"scenario": fit_scen, "metric": metric, "floor": floor, "floor_factor": FLOOR_FACTOR,
                       "rule": f"least squares of log(metric) on log(h) over the ok cells whose metric exceeds {FLOOR_FACTOR:g} x floor; floor = max(reference's own value, {ENERGY_ROUNDOFF_REL:g} x max(|H0|, 1 J)) for the energy drift, {TRAJ_FLOOR_RAD:g} rad for trajectory errors; band from the nominal order p: (p - max(0.3, p/4), p + max(0.5, p/4))"},
        "orders_trajectory": orders_traj,
        "orders_ok": orders_ok,
        "cells": results,
        "failed_cells": failed,
        "diverged_cells": [r["key"] for r in results if r.get("status") == "diverged"],
        "monte_carlo": mc,
        "ok": orders_ok and (mc is None or mc["agree"]),
        "timings_s": {"reference": t_ref, "cells": t_cells, "monte_carlo": t_mc, "total": time.perf_counter() - t_start},
        "environment": {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()},
    }
    if opts.write and opts.out is not None:
        from xval.harness.run_folder import publishing

        out = Path(opts.out)
        with publishing(out, "sweep") as work:  # written aside, swapped in whole, never over a user's files
            opts.progress("writing sweep.json, sweep.csv and sweep.html")
            written = write_outputs(report, work)
        report["files"] = [str(out / p.relative_to(work)) for p in written]
    return report


def _caps(engines: tuple[str, ...]) -> dict[str, int]:
    """``{"<engine>-<integrator>": largest substeps}`` of the integrators the default grid runs short."""
    return {f"{e.name}-{i.name}": i.sweep_max_substeps for e in ENGINES if e.name in engines for i in e.integrators if i.order is not None and i.sweep_max_substeps is not None}


def _monte_carlo(opts: SweepOptions, robot: Path) -> tuple[dict[str, Any] | None, float]:
    """The Monte Carlo entry of the report (None without ``perturb``) and its wall time, s."""
    if not (opts.perturb > 0 and opts.samples > 0):
        return None, 0.0
    from xval.harness import monte_carlo

    t = time.perf_counter()
    folder = Path(tempfile.mkdtemp(prefix="xval-sweep-mc-"))
    paths = monte_carlo.make_samples(robot, opts.perturb, opts.samples, folder, seed=opts.seed)
    jobs = [{"index": i, "path": str(p), "engines": list(opts.engines), "n_states": opts.mc_states} for i, p in enumerate(paths)]
    samples = map_jobs(monte_carlo.run_sample, jobs, n_jobs=opts.jobs, scheduler=opts.scheduler, preload=opts.engines,
                       on_done=lambda k, _r: opts.progress(f"monte carlo sample {k}/{len(jobs)}"))
    mc = monte_carlo.summarize(samples, perturb=opts.perturb, seed=opts.seed, states=opts.mc_states, folder=folder)
    return mc, time.perf_counter() - t


# --------------------------------------------------------------------------- outputs

CSV_COLUMNS = ("key", "engine", "integrator", "scenario", "substeps", "h_s", "status", "traj_error_rad", "energy_drift_J", "energy_residual_J", "lockstep_gap_rad", "wall_per_sim_s", "wall_s", "engine_steps", "diverged_at_s", "error")


def _fmt(v: Any, spec: str = ".2e") -> str:
    return "-" if v is None else format(v, spec)


def orders_table(report: dict) -> list[list[str]]:
    """Rows of the fitted-order table (header first)."""
    rows = [["engine-integrator", "order", "expected", "points", "h range (ms)", "ok"]]
    for k, o in report["orders"].items():
        rng = f"{o['h_min_s'] * 1e3:.3g}-{o['h_max_s'] * 1e3:.3g}" if o["h_min_s"] is not None else "-"
        rows.append([k, _fmt(o["order"], ".2f"), "-".join(f"{b:g}" for b in o["expected_band"] or []), f"{o['points']}/{o['n_total']}", rng, "yes" if o["ok"] else "NO"])
    return rows


#: Axis labels of the sweep metrics.
METRIC_LABELS = {"energy_drift_J": "max |H − H0| (J)", "traj_error_rad": "max |q − q_ref| (rad)"}


def _figures(report: dict) -> dict[str, bytes]:
    """``error_vs_h.png`` and ``pareto.png`` (see :mod:`xval.harness.plots_studies`)."""
    import matplotlib

    matplotlib.use("Agg")
    from xval.harness import plots, plots_studies

    cells_ = [r for r in report["cells"] if r.get("h_s") is not None]
    scen = report["grid"]["scenarios"]
    fit = report["orders_fit"]
    panels = [(fit["scenario"], fit["metric"])] + [(s, "traj_error_rad") for s in scen if (s, "traj_error_rad") != (fit["scenario"], fit["metric"])]
    orders = {(fit["scenario"], g): o for g, o in report["orders"].items()}
    for s, per in report["orders_trajectory"].items():
        for g, o in per.items():
            orders.setdefault((s, g), o)
    with matplotlib.rc_context({"font.size": 9, "axes.titlesize": 10}):
        err = plots_studies.sweep_error_vs_h([(s, m, METRIC_LABELS.get(m, m)) for s, m in panels], cells_, orders, fit["floor"] * fit["floor_factor"])
        pareto = plots_studies.sweep_pareto(list(scen), cells_)
        return {"error_vs_h.png": plots.png(err), "pareto.png": plots.png(pareto)}


#: Captions of the sweep figures.
CAPTIONS = {
    "error_vs_h.png": "Error against the engine step h (log-log); the slope is the order of convergence, fitted above the dotted threshold.",
    "pareto.png": "Accuracy against cost: trajectory error against wall time per simulated second; the dashed line is the Pareto front.",
}


def _markdown(report: dict, figs: dict[str, bytes]) -> str:
    """sweep.md: the run, the fitted orders, failed cells, the Monte Carlo study and the figures."""
    from xval.harness.page import BAD, OK, cell, table

    t = orders_table(report)
    rows = [[cell(c) for c in r[:-1]] + [OK if r[-1] == "yes" else f"**{BAD}**"] for r in t[1:]]
    fit = report["orders_fit"]
    lines = ["# xval sweep", "", f"Robot `{cell(report['robot'])}`, control period {report['dt_s'] * 1e3:.2f} ms, {report['grid']['cells']} cells, {cell(report['executor'])}.", "",
             f"Orders fitted on **{cell(fit['scenario'])}** `{cell(fit['metric'])}`: {cell(fit['rule'])}.", "", table(t[0], rows, {1, 3})]
    lines += [f"Failed cells: {cell(', '.join(report['failed_cells']) or 'none')}; diverged: {cell(', '.join(report['diverged_cells']) or 'none')}."]
    mc = report.get("monte_carlo")
    if mc:
        w = mc["worst"]
        lines += ["", f"Monte Carlo (±{mc['perturb'] * 100:g}% inertial parameters, {mc['samples']} samples, seed {mc['seed']}): "
                  + ("all agree" if mc["agree"] else f"{BAD} DISAGREEMENT") + f"; worst sample {w.get('sample')}: max relative error {_fmt(w.get('max_rel_error'))} {cell(w.get('error', ''))}"]
    for n in figs:
        lines += ["", f"![{CAPTIONS.get(n, n)}]({n})", "", f"*{CAPTIONS.get(n, n)}*"]
    return "\n".join(lines) + "\n"


def _html(report: dict, figs: dict[str, bytes]) -> str:
    """sweep.html: sweep.md in the shared page template, figures embedded."""
    from xval.harness.page import to_html

    return to_html("xval sweep", _markdown(report, figs), figs)


def write_outputs(report: dict, out: Path) -> list[Path]:
    """sweep.json, sweep.csv, the PNGs, sweep.md and sweep.html, each written atomically."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    clean = to_jsonable({k: v for k, v in report.items() if k != "files"})
    paths.append(write_text(out / "sweep.json", json.dumps(clean, indent=1, sort_keys=False) + "\n"))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in report["cells"]:
        w.writerow(["" if r.get(c) is None else (f"{r[c]:.6e}" if isinstance(r.get(c), float) else r[c]) for c in CSV_COLUMNS])
    paths.append(write_text(out / "sweep.csv", buf.getvalue()))
    figs = _figures(report)
    for name, data in figs.items():
        paths.append(write_bytes(out / name, data))
    paths.append(write_text(out / "sweep.md", _markdown(report, figs)))
    paths.append(write_text(out / "sweep.html", _html(report, figs)))
    return paths


def _finite(v: float) -> float | None:
    """``v`` as a float, None when it is NaN or infinite (JSON)."""
    import math

    v = float(v)
    return v if math.isfinite(v) else None
