"""``xval sweep``: convergence and cost over engines x integrators x step sizes x scenarios.

Every *cell* (engine, integrator, substeps, scenario) runs one engine with
``substeps`` steps per control period (engine step ``h = dt / substeps``)
and is measured against the reference (adaptive DOPRI5 on the symbolic
model):

* ``traj_error_rad``: max |q - q_ref| over the run (rad);
* ``energy_drift_J``: max |H(t) - H(0)| of the symbolic energy on the
  engine's states (the passive scenario's natural metric, J);
* ``energy_residual_J``: max per-interval energy-balance residual
  ``dH_k - u_k . dq_k`` (J; meaningful for the closed loop);
* ``wall_per_sim_s``: wall time of the engine's stepping per simulated second;
* ``lockstep_gap_rad``: the engine against the symbolic model advanced with
  the engine's own scheme at the same step (model error, not integration error).

The reference is computed **once per scenario in the parent** and its
trajectory arrays (``t``, ``x``, ``H``; a few hundred rows) are shipped to the
workers inside each cell's argument.  The compiled model is not picklable,
so each worker process loads it itself by path (a warm cache hit) and
designs the (deterministic) LQ controller once per process.

Cells run in a local process pool (``jobs``; ``jobs == 1`` runs in-process)
or, with ``scheduler="tcp://host:port"``, on a Dask distributed cluster
through ``client.map`` of the same top-level :func:`run_cell`.  A cell that
raises is recorded with its error; the others finish.

Convergence orders are fitted per engine-integrator on the passive
scenario's energy drift (see :func:`fit_order` for the fit range).
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
import platform
import random
import re
import tempfile
import time
import tomllib
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import write_bytes, write_text
from harness.jsonable import to_jsonable

#: Integrators per engine; DART and Bullet have only semi-implicit Euler
#: (labelled ``euler`` here, passed to the adapter as its default).
ENGINE_INTEGRATORS: dict[str, tuple[str, ...]] = {
    "mujoco": ("euler", "implicitfast", "rk4"),
    "dart": ("euler",),
    "bullet": ("euler",),
}
DEFAULT_SUBSTEPS: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64)
DEFAULT_SCENARIOS: tuple[str, ...] = ("lq", "passive")
#: Expected order of each integrator and the accepted band of the fitted order.
ORDER_BANDS: dict[str, tuple[float, float]] = {
    "euler": (0.7, 1.5),
    "implicitfast": (0.7, 1.5),
    "rk4": (3.0, 5.0),
}
#: Fit only on points whose error is above FLOOR_FACTOR x the floor.
FLOOR_FACTOR = 100.0
#: Round-off floor of the energy drift relative to the energy scale |H0| (double precision,
#: a few hundred operations per evaluation, accumulated over the run).
ENERGY_ROUNDOFF_REL = 1e-13
#: Reference accuracy floor for trajectory errors: the reference moves by
#: < 1e-12 rad when its tolerances are tightened tenfold (harness/simulate.py).
TRAJ_FLOOR_RAD = 1e-12


# --------------------------------------------------------------------------- cells


@dataclass(frozen=True)
class Cell:
    """One grid point of the sweep."""

    engine: str
    integrator: str
    substeps: int
    scenario: str
    robot: str = ""
    duration: float | None = None
    lockstep: bool = True
    timeout_s: float | None = None

    @property
    def key(self) -> str:
        """``<engine>-<integrator>/<scenario>/<substeps>``."""
        return f"{self.engine}-{self.integrator}/{self.scenario}/{self.substeps}"


def cells(
    engines: tuple[str, ...] | list[str],
    substeps: tuple[int, ...] | list[int],
    scenarios: tuple[str, ...] | list[str],
    *,
    integrators: tuple[str, ...] | list[str] | None = None,
    robot: str | Path = "",
    duration: float | None = None,
    lockstep: bool = True,
    timeout_s: float | None = None,
) -> list[Cell]:
    """The grid in a fixed order: scenario, engine, integrator, substeps.

    ``integrators`` restricts MuJoCo's integrators (DART and Bullet always run
    their only one, ``euler``); an engine not in :data:`ENGINE_INTEGRATORS`
    gets a single ``default`` cell per step size (it will fail and be recorded).
    """
    out = []
    for s in scenarios:
        for e in engines:
            ints = ENGINE_INTEGRATORS.get(e, ("default",))
            if integrators is not None and e == "mujoco":
                ints = tuple(i for i in ints if i in integrators)
            for i in ints:
                for n in substeps:
                    out.append(Cell(e, i, int(n), s, str(robot), duration, lockstep, timeout_s))
    return out


# --------------------------------------------------------------------------- worker side

_CTX: dict[str, Any] = {}


def _context(robot: str) -> tuple[Any, Any, Any]:
    """(model, description, controller) of ``robot``, loaded once per process."""
    if robot not in _CTX:
        from harness.controller import design_lq_cached
        from symbolic.description import load_description
        from symbolic.model import DEFAULT_ROBOT, load_model

        path = robot or DEFAULT_ROBOT
        model = load_model(path)
        desc = load_description(path)
        A, B = model.linearization()
        ctrl = design_lq_cached(A, B, model.op, model.actuated, model.key)
        _CTX[robot] = (model, desc, ctrl)
    return _CTX[robot]


def _scenario(name: str, duration: float | None):
    from harness.scenarios import load_scenarios

    s = load_scenarios()[name]
    return s.with_duration(duration) if duration else s


def _num(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def run_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Run one cell; never raises (an exception is recorded as ``status: failed``).

    ``cell`` is :func:`dataclasses.asdict` of a :class:`Cell` plus
    ``reference``: ``{"t", "x", "H"}`` arrays of the scenario's reference run.
    """
    c = Cell(**{k: cell[k] for k in Cell.__dataclass_fields__ if k in cell})
    out: dict[str, Any] = {"key": c.key, "engine": c.engine, "integrator": c.integrator, "substeps": c.substeps, "scenario": c.scenario, "h_s": None, "status": "failed", "error": "", "pid": os.getpid()}
    t0 = time.perf_counter()
    try:
        from harness.metrics import energy_balance, trajectory_errors
        from harness.results import Trajectory
        from harness.simulate import RunConfig, max_gap, run_engine, run_lockstep, scheme_for

        model, desc, ctrl = _context(c.robot)
        scen = _scenario(c.scenario, c.duration)
        out["h_s"] = ctrl.dt / c.substeps
        integ = c.integrator if c.engine == "mujoco" else None
        cfg = RunConfig(dt=ctrl.dt, substeps=c.substeps, integrator=integ, timeout_s=c.timeout_s)
        run = run_engine(c.engine, desc, model, ctrl, scen, cfg)
        out["status"], out["error"] = run.status, run.reason
        out["diverged_at_s"] = run.diverged_at
        if run.status == "unavailable" or run.trajectory is None:
            return out
        traj = run.trajectory
        ref = cell["reference"]
        rt = Trajectory(t=np.asarray(ref["t"]), x=np.asarray(ref["x"]), u=np.zeros((len(ref["t"]), model.n)), H=np.asarray(ref["H"]))
        te = trajectory_errors(traj, rt, tol_rad=1e-3)
        eb = energy_balance(traj)
        out["traj_error_rad"] = te["max_abs_error_rad"]
        out["traj_error_rad_s"] = te.get("max_abs_error_rad_s")
        out["energy_drift_J"] = eb["drift_max_J"]
        out["energy_residual_J"] = eb["balance_residual_max_J"]
        out["simulated_s"] = float(traj.t[-1])
        out["wall_s"] = run.wall_s
        out["wall_per_sim_s"] = run.wall_s / scen.duration
        out["engine_steps"] = run.n_steps
        out["engine_integrator"] = (run.info or {}).get("integrator")
        if c.lockstep and run.info:
            twin = run_lockstep(model, ctrl, scen, cfg, scheme_for(run.info), name=f"lockstep-{c.engine}")
            out["lockstep_gap_rad"] = _num(max_gap(run, twin))
            out["lockstep_scheme"] = twin.info.get("integrator")
    except Exception as exc:  # recorded, never propagated: one cell must not stop the others
        out["status"] = "failed"
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=4)
    out["cell_wall_s"] = time.perf_counter() - t0
    return out


# --------------------------------------------------------------------------- order fit


def fit_order(h: Any, err: Any, floor: float | None = None, *, factor: float = FLOOR_FACTOR) -> dict[str, Any]:
    """Least-squares slope of log(err) against log(h): the convergence order.

    Fit range: the points with a finite, positive error above
    ``factor * floor`` (the floor is the round-off / reference-error level of
    the metric; below it the error no longer measures the integrator).  At
    least two points are needed; with fewer the order is None.

    Returns ``{"order", "points", "h_min_s", "h_max_s", "floor", "n_total", "residual_max"}``.
    """
    h = np.asarray(h, float)
    e = np.asarray([np.nan if v is None else v for v in err], float)
    ok = np.isfinite(h) & np.isfinite(e) & (h > 0) & (e > 0)
    if floor is not None and floor > 0:
        ok &= e > factor * floor
    res: dict[str, Any] = {"order": None, "points": int(ok.sum()), "h_min_s": None, "h_max_s": None, "floor": floor, "floor_factor": factor, "n_total": int(h.size), "residual_max": None}
    if ok.sum() < 2:
        res["reason"] = "fewer than two points above the floor"
        return res
    x, y = np.log(h[ok]), np.log(e[ok])
    p, c0 = np.polyfit(x, y, 1)
    res.update(order=float(p), h_min_s=float(h[ok].min()), h_max_s=float(h[ok].max()), residual_max=float(np.abs(y - (p * x + c0)).max()))
    return res


def _orders(results: list[dict], metric: str, scenario: str, floor: float) -> dict[str, dict]:
    out: dict[str, dict] = {}
    groups: dict[str, list[dict]] = {}
    for r in results:
        if r["scenario"] == scenario:
            groups.setdefault(f"{r['engine']}-{r['integrator']}", []).append(r)
    for k, rs in groups.items():
        good = [r for r in rs if r.get("status") == "ok" and r.get(metric) is not None]
        f = fit_order([r["h_s"] for r in good], [r[metric] for r in good], floor)
        f["metric"], f["scenario"] = metric, scenario
        f["excluded"] = [{"substeps": r["substeps"], "status": r.get("status"), "error": r.get("error", "")} for r in rs if r not in good]
        integ = k.split("-", 1)[1]
        band = ORDER_BANDS.get(integ)
        f["expected_band"] = list(band) if band else None
        f["ok"] = bool(band and f["order"] is not None and band[0] <= f["order"] <= band[1])
        out[k] = f
    return out


# --------------------------------------------------------------------------- Monte Carlo


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: dict[str, Any]) -> str:
    """A minimal TOML writer for robot descriptions (scalars, tables, arrays of tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list)) or (isinstance(v, list) and not (v and isinstance(v[0], dict)))]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def _uses(name: str, obj: Any) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", json.dumps(obj)) is not None


def perturb_description(data: dict[str, Any], rel: float, rng: random.Random) -> dict[str, Any]:
    """A copy of a parsed description with its inertial parameters scaled by U(1-rel, 1+rel).

    Perturbed: the ``[parameters]`` that enter only the links (not the
    kinematics, gravity or operating point), and every nonzero numeric mass,
    centre-of-mass coordinate of the links, and the nonzero entries of each
    numeric inertia through its second-moment matrix ``S`` (``I = tr(S) 1 - S``)
    so the triangle inequality holds by construction.  Zeros stay zero (the
    zero pattern).  ``[paper]`` is dropped (its paths are relative).
    """
    d = json.loads(json.dumps(data))
    d.pop("paper", None)
    not_inertial = [d.get("joints", []), d.get("robot", {}).get("gravity"), d.get("robot", {}).get("op")]
    for k, v in list(d.get("parameters", {}).items()):
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v != 0 and not _uses(k, not_inertial):
            d["parameters"][k] = v * rng.uniform(1 - rel, 1 + rel)
    f = lambda v: v * rng.uniform(1 - rel, 1 + rel) if isinstance(v, (int, float)) and not isinstance(v, bool) and v != 0 else v  # noqa: E731
    for link in d.get("links", []):
        link["mass"] = f(link["mass"])
        link["com"] = [f(v) for v in link["com"]]
        I = link["inertia"]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for row in I for v in row):
            # Perturb the second-moment matrix S (I = tr(S) 1 - S) rather than I itself:
            # a PSD S keeps the triangle inequality, and a planar body (S_zz = 0) stays planar.
            Im = np.array(I, float)
            S = 0.5 * np.trace(Im) * np.eye(3) - Im
            for i in range(3):
                S[i, i] = f(float(S[i, i]))
            for i, j in ((0, 1), (0, 2), (1, 2)):
                S[i, j] = S[j, i] = f(float(S[i, j]))
            In = np.trace(S) * np.eye(3) - S
            link["inertia"] = [[float(In[i, j]) for j in range(3)] for i in range(3)]
    return d


def _physically_valid(path: Path) -> str:
    """'' if every link has mass >= 0 and a positive semi-definite inertia obeying the triangle inequality."""
    from symbolic.description import load_description

    desc = load_description(path)
    for i, link in enumerate(desc.links):
        m = desc.link_mass(i)
        I = desc.link_inertia(i)
        ev = np.linalg.eigvalsh(I)
        if m < 0 or ev.min() < -1e-15:
            return f"{link.name}: mass {m:g}, principal moments {ev}"
        if m > 0 and ev.sum() > 0 and not all(ev[a] + ev[b] >= ev[c] * (1 - 1e-12) for a, b, c in ((0, 1, 2), (0, 2, 1), (1, 2, 0))):
            return f"{link.name}: principal moments {ev} violate the triangle inequality"
    return ""


def make_samples(robot: Path, rel: float, n: int, folder: Path, seed: int = 0) -> list[Path]:
    """Write ``n`` perturbed descriptions (fixed seed) into ``folder``; redraw invalid ones."""
    data = tomllib.loads(Path(robot).read_text())
    rng = random.Random(seed)
    out = []
    for k in range(n):
        for attempt in range(100):
            d = perturb_description(data, rel, rng)
            p = folder / f"sample{k:03d}" / Path(robot).name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(dump_toml(d))
            try:
                if not _physically_valid(p):
                    break
            except Exception:  # the loader rejects it (e.g. the triangle inequality): redraw
                continue
        else:
            raise RuntimeError(f"could not draw a physically valid sample {k} in 100 attempts")
        out.append(p)
    return out


def run_sample(job: dict[str, Any]) -> dict[str, Any]:
    """Static model check of one perturbed description with regenerated engine models; never raises."""
    path = Path(job["path"])
    out: dict[str, Any] = {"sample": job["index"], "path": str(path), "ok": False, "error": ""}
    t0 = time.perf_counter()
    try:
        from harness.check import run_check
        from harness.export import write_mjcf, write_urdf
        from symbolic.description import load_description

        desc = load_description(path)
        mjcf, urdf = path.with_suffix(".xml"), path.with_suffix(".urdf")
        mjcf.write_text(write_mjcf(desc))
        urdf.write_text(write_urdf(desc))
        res = run_check(path, engines=tuple(job["engines"]), n_states=job["n_states"], urdf=urdf, mjcf=mjcf)
        out["ok"] = bool(res.ok)
        out["engines"] = {k: {"ok": r.ok, "available": r.available, "max_rel_error": _num(r.max_error), "verdict": r.verdict} for k, r in res.engines.items()}
        errs = [v["max_rel_error"] for v in out["engines"].values() if v["max_rel_error"] is not None]
        out["max_rel_error"] = max(errs) if errs else None
        vals = desc.values
        out["parameters"] = {k: vals[k] for k in sorted(vals) if re.fullmatch(r"m\d|rho|l\d?|r", k)}
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    out["wall_s"] = time.perf_counter() - t0
    return out


# --------------------------------------------------------------------------- the sweep


@dataclass
class SweepOptions:
    """Options of ``xval sweep`` (see the CLI)."""

    robot: Path | None = None
    engines: tuple[str, ...] = ("mujoco", "dart", "bullet")
    integrators: tuple[str, ...] = ("euler", "implicitfast", "rk4")
    substeps: tuple[int, ...] = DEFAULT_SUBSTEPS
    scenarios: tuple[str, ...] = DEFAULT_SCENARIOS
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


def _map_local(fn, jobs: list[dict], n_jobs: int) -> list[dict]:
    if n_jobs <= 1:
        return [fn(j) for j in jobs]
    import multiprocessing as mp

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    if ctx is not None:
        # import the engines (and the controller design) once before forking,
        # so that every worker inherits them instead of paying ~1 s each
        from harness.engines import available_engines

        available_engines()
    results: list[dict | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx) as pool:
        # longest first (cost ~ substeps): keeps the tail of the pool busy on both workers
        order = sorted(range(len(jobs)), key=lambda i: -int(jobs[i].get("substeps") or 0))
        futs = {pool.submit(fn, jobs[i]): i for i in order}
        for f in as_completed(futs):
            i = futs[f]
            try:
                results[i] = f.result()
            except Exception as exc:  # a worker died (segfault, OOM): record, keep the rest
                results[i] = _crashed(jobs[i], exc)
    return results  # type: ignore[return-value]


def _map_dask(fn, jobs: list[dict], address: str) -> list[dict]:
    from dask.distributed import Client

    with Client(address, timeout="20s") as client:
        futs = client.map(fn, jobs, pure=False)
        out = []
        for j, f in zip(jobs, futs):
            try:
                out.append(f.result())
            except Exception as exc:
                out.append(_crashed(j, exc))
        return out


def _crashed(job: dict, exc: BaseException) -> dict:
    base = {k: job.get(k) for k in ("engine", "integrator", "substeps", "scenario", "index", "path") if k in job}
    if "engine" in job:
        base["key"] = Cell(**{k: job[k] for k in Cell.__dataclass_fields__ if k in job}).key
    base.update(status="failed", ok=False, error=f"worker lost: {type(exc).__name__}: {exc}")
    return base


def _map(fn, jobs: list[dict], opts: SweepOptions) -> list[dict]:
    if opts.scheduler:
        return _map_dask(fn, jobs, opts.scheduler)
    return _map_local(fn, jobs, opts.jobs or os.cpu_count() or 1)


def run_sweep(opts: SweepOptions) -> dict[str, Any]:
    """Run the grid (and the Monte Carlo check), fit the orders, write the outputs; return the report."""
    from harness.simulate import RunConfig, run_reference
    from symbolic.model import DEFAULT_ROBOT

    t_start = time.perf_counter()
    robot = Path(opts.robot or DEFAULT_ROBOT)
    model, _desc, ctrl = _context(str(robot) if opts.robot else "")
    refs: dict[str, dict] = {}
    ref_info: dict[str, dict] = {}
    from harness.metrics import energy_balance

    for s in opts.scenarios:
        scen = _scenario(s, opts.duration)
        r = run_reference(model, ctrl, scen, RunConfig(dt=ctrl.dt))
        tr = r.trajectory
        refs[s] = {"t": tr.t, "x": tr.x, "H": tr.H}
        eb = energy_balance(tr)
        ref_info[s] = {"status": r.status, "duration_s": scen.duration, "wall_s": r.wall_s, "energy_drift_J": eb["drift_max_J"], "energy_residual_J": eb["balance_residual_max_J"], "H0_J": eb["H0_J"]}
    t_ref = time.perf_counter() - t_start
    grid = cells(opts.engines, opts.substeps, opts.scenarios, integrators=opts.integrators, robot=str(robot) if opts.robot else "", duration=opts.duration, lockstep=opts.lockstep, timeout_s=opts.timeout_s)
    jobs = [dict(asdict(c), reference=refs[c.scenario]) for c in grid]
    for extra in opts.extra_cells:
        jobs.append(dict(extra, reference=refs[extra["scenario"]]))
    t = time.perf_counter()
    results = _map(run_cell, jobs, opts)
    t_cells = time.perf_counter() - t

    fit_scen = "passive" if "passive" in opts.scenarios else opts.scenarios[0]
    fi = ref_info[fit_scen]
    energy_floor = max(fi["energy_drift_J"] or 0.0, ENERGY_ROUNDOFF_REL * max(abs(fi["H0_J"] or 0.0), 1.0))
    metric = "energy_drift_J" if fit_scen == "passive" else "traj_error_rad"
    orders = _orders(results, metric, fit_scen, energy_floor if metric == "energy_drift_J" else TRAJ_FLOOR_RAD)
    orders_traj = {s: _orders(results, "traj_error_rad", s, TRAJ_FLOOR_RAD) for s in opts.scenarios}

    mc: dict[str, Any] | None = None
    t_mc = 0.0
    if opts.perturb > 0 and opts.samples > 0:
        t = time.perf_counter()
        folder = Path(tempfile.mkdtemp(prefix="xval-sweep-mc-"))
        paths = make_samples(robot, opts.perturb, opts.samples, folder, seed=opts.seed)
        engines = [e for e in opts.engines if e in ENGINE_INTEGRATORS]
        samples = _map(run_sample, [{"index": i, "path": str(p), "engines": engines, "n_states": opts.mc_states} for i, p in enumerate(paths)], opts)
        worst = max(samples, key=lambda s: (not s.get("ok"), s.get("max_rel_error") or 0.0))
        mc = {"perturb": opts.perturb, "samples": opts.samples, "seed": opts.seed, "states": opts.mc_states, "folder": str(folder),
              "agree": all(s.get("ok") for s in samples), "worst": worst, "results": samples}
        t_mc = time.perf_counter() - t

    failed = [r["key"] for r in results if r.get("status") not in ("ok", "diverged", "unavailable")]
    orders_ok = all(o["ok"] for o in orders.values())
    report: dict[str, Any] = {
        "schema": "xval.sweep/1",
        "robot": str(robot),
        "dt_s": ctrl.dt,
        "grid": {"engines": list(opts.engines), "integrators": list(opts.integrators), "substeps": list(opts.substeps), "scenarios": list(opts.scenarios), "duration_override_s": opts.duration, "cells": len(jobs)},
        "executor": f"dask {opts.scheduler}" if opts.scheduler else f"local process pool, {opts.jobs or os.cpu_count()} jobs",
        "reference": ref_info,
        "reference_shipping": "computed once per scenario in the parent; t, x, H arrays shipped inside each cell's argument",
        "orders": orders,
        "orders_fit": {"scenario": fit_scen, "metric": metric, "floor": energy_floor if metric == "energy_drift_J" else TRAJ_FLOOR_RAD, "floor_factor": FLOOR_FACTOR,
                       "rule": f"least squares of log(metric) on log(h) over the ok cells whose metric exceeds {FLOOR_FACTOR:g} x floor; floor = max(reference's own value, {ENERGY_ROUNDOFF_REL:g} x max(|H0|, 1 J)) for the energy drift, {TRAJ_FLOOR_RAD:g} rad for trajectory errors"},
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
        report["files"] = [str(p) for p in write_outputs(report, Path(opts.out))]
    return report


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


def _figures(report: dict) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells_ = [r for r in report["cells"] if r.get("h_s") is not None]
    scen = report["grid"]["scenarios"]
    groups = sorted({f"{r['engine']}-{r['integrator']}" for r in cells_})
    figs: dict[str, bytes] = {}

    def png(fig) -> bytes:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
        plt.close(fig)
        return buf.getvalue()

    # error vs step size
    fit = report["orders_fit"]
    panels = [(fit["scenario"], fit["metric"])] + [(s, "traj_error_rad") for s in scen if (s, "traj_error_rad") != (fit["scenario"], fit["metric"])]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, (s, m) in zip(axes[0], panels):
        for g in groups:
            rs = sorted((r for r in cells_ if r["scenario"] == s and f"{r['engine']}-{r['integrator']}" == g and r.get("status") == "ok" and r.get(m)), key=lambda r: r["h_s"])
            if not rs:
                continue
            o = report["orders"].get(g) if m == fit["metric"] and s == fit["scenario"] else report["orders_trajectory"].get(s, {}).get(g)
            lab = g + (f" (order {o['order']:.2f})" if o and o.get("order") is not None else "")
            ax.loglog([r["h_s"] for r in rs], [r[m] for r in rs], "o-", label=lab, ms=4)
        if m == fit["metric"] and s == fit["scenario"]:
            ax.axhline(fit["floor"] * fit["floor_factor"], color="grey", ls=":", lw=1, label="fit threshold")
        ax.set_xlabel("engine step h (s)")
        ax.set_ylabel({"energy_drift_J": "max |H - H0| (J)", "traj_error_rad": "max |q - q_ref| (rad)"}[m])
        ax.set_title(f"{s}: {m}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    figs["error_vs_h.png"] = png(fig)

    # Pareto: error vs CPU time per simulated second
    fig, axes = plt.subplots(1, len(scen), figsize=(5.2 * len(scen), 4.2), squeeze=False)
    for ax, s in zip(axes[0], scen):
        pts = []
        for g in groups:
            rs = sorted((r for r in cells_ if r["scenario"] == s and f"{r['engine']}-{r['integrator']}" == g and r.get("status") == "ok" and r.get("traj_error_rad") and r.get("wall_per_sim_s")), key=lambda r: r["wall_per_sim_s"])
            if rs:
                ax.loglog([r["wall_per_sim_s"] for r in rs], [r["traj_error_rad"] for r in rs], "o-", label=g, ms=4)
                pts += [(r["wall_per_sim_s"], r["traj_error_rad"]) for r in rs]
        pts.sort()
        front, best = [], math.inf
        for w, e in pts:
            if e < best:
                front.append((w, e))
                best = e
        if front:
            ax.loglog(*zip(*front), "k--", lw=1, label="Pareto front")
        ax.set_xlabel("wall time per simulated second (s/s)")
        ax.set_ylabel("max |q - q_ref| (rad)")
        ax.set_title(f"{s}: accuracy vs cost")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    figs["pareto.png"] = png(fig)
    return figs


def _markdown(report: dict, figs: dict[str, bytes]) -> str:
    t = orders_table(report)
    lines = ["# xval sweep", "", f"robot `{report['robot']}`, control period {report['dt_s'] * 1e3:.2f} ms, {report['grid']['cells']} cells, {report['executor']}.", "",
             f"Orders fitted on **{report['orders_fit']['scenario']}** `{report['orders_fit']['metric']}`: {report['orders_fit']['rule']}.", ""]
    lines += ["| " + " | ".join(t[0]) + " |", "|" + "---|" * len(t[0])] + ["| " + " | ".join(r) + " |" for r in t[1:]]
    lines += ["", f"Failed cells: {', '.join(report['failed_cells']) or 'none'}; diverged: {', '.join(report['diverged_cells']) or 'none'}."]
    mc = report.get("monte_carlo")
    if mc:
        w = mc["worst"]
        lines += ["", f"Monte Carlo (±{mc['perturb'] * 100:g}% inertial parameters, {mc['samples']} samples, seed {mc['seed']}): "
                  + ("all agree" if mc["agree"] else "DISAGREEMENT") + f"; worst sample {w.get('sample')}: max relative error {_fmt(w.get('max_rel_error'))} {w.get('error', '')}"]
    lines += [""] + [f"![{n}]({n})" for n in figs]
    return "\n".join(lines) + "\n"


def _html(report: dict, figs: dict[str, bytes]) -> str:
    t = orders_table(report)
    rows = "".join("<tr>" + "".join(f"<{'th' if i == 0 else 'td'}>{c}</{'th' if i == 0 else 'td'}>" for c in r) + "</tr>" for i, r in enumerate(t))
    md = _markdown(report, figs)
    paras = "".join(f"<p>{ln}</p>" for ln in md.splitlines() if ln and not ln.startswith(("|", "#", "![")))
    imgs = "".join(f'<figure><img alt="{n}" src="data:image/png;base64,{base64.b64encode(b).decode()}"><figcaption>{n}</figcaption></figure>' for n, b in figs.items())
    return f"<!doctype html><html><head><meta charset='utf-8'><title>xval sweep</title><style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}td,th{{border:1px solid #ccc;padding:2px 6px}}table{{border-collapse:collapse}}img{{max-width:100%}}</style></head><body><h1>xval sweep</h1>{paras}<table>{rows}</table>{imgs}</body></html>\n"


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
