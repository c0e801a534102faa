"""``xval compare``: run the scenarios on every simulator, measure, report.

The run is written into a private temporary folder next to the output folder
and moved into place only when every file is complete, so an interrupted run
(SIGINT, a full disk) leaves the previous results or nothing, never a
truncated file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import shutil
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness import __version__
from harness.atomic import write_text
from harness.controller import LQController, design_lq_cached
from harness.metrics import control_effort, energy_balance, model_energy_gap, trajectory_errors
from harness.results import RunResult
from harness.run_files import write_run_files
from harness.scenarios import load_scenarios
from harness.simulate import REF_ATOL, REF_RTOL, RunConfig, max_gap, run_cvodes, run_engine, run_lockstep, run_reference, scheme_for
from symbolic.errors import XvalError
from symbolic.model import DEFAULT_ROBOT, load_model
from harness.jsonable import to_jsonable

SCHEMA_VERSION = 1
ALL_SIMULATORS = ("reference", "mujoco", "dart", "bullet")
ENGINE_NAMES = ("mujoco", "dart", "bullet")
MUJOCO_INTEGRATORS = ("euler", "implicitfast", "rk4")

#: Declared tolerances of the verdict.  An engine "agrees" when its lock-step
#: gap and its own energy are within these; trajectory errors against the
#: reference are integration error and are reported, and guarded by the
#: baseline comparison.
TOLERANCES: dict[str, float] = {
    "lockstep_gap_rad": 1e-8,
    "engine_energy_J": 1e-9,
    "reference_convergence_rad": 1e-9,
    "reference_vs_cvodes_rad": 1e-8,
    "reference_balance_residual_J": 1e-9,
    "lq_final_error_rad": 1e-3,
    "trajectory_exceed_rad": 1e-3,
}

#: Keys whose values are timing or environment: excluded from determinism
#: and baseline comparisons.
VOLATILE_KEYS = frozenset({"wall_s", "time_s", "cvodes_wall_s", "timings_s", "generated", "environment", "wall_per_sim_s", "cache_hit"})


@dataclass
class CompareOptions:
    """Options of ``xval compare`` (see the CLI for their meaning)."""

    robot: Path = DEFAULT_ROBOT
    simulators: tuple[str, ...] = ALL_SIMULATORS
    scenarios: tuple[str, ...] = ("lq", "passive")
    duration: float | None = None
    substeps: int = 8
    integrator: str | None = None
    out: Path = Path("reports/latest")
    timeout_s: float | None = None
    mcap: bool = True
    engine_steps: bool = False
    static_states: int = 200
    render: bool = True
    progress: Callable[[str], None] = field(default=lambda msg: None)


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version(), "xval": __version__}
    for dist in ("mujoco", "dartpy", "pybullet", "control", "casadi", "mcap", "sympy", "numpy", "scipy", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _scenario_metrics(run: RunResult, ref: RunResult | None, twin: RunResult | None, op: np.ndarray, scenario: str) -> dict[str, Any]:
    traj = run.trajectory
    m: dict[str, Any] = {"status": run.status, "reason": run.reason, "diverged_at_s": run.diverged_at, "wall_s": run.wall_s, "steps": run.n_steps}
    if traj is None:
        return m
    if ref is not None and ref.trajectory is not None and run is not ref:
        m["trajectory"] = trajectory_errors(traj, ref.trajectory, tol_rad=TOLERANCES["trajectory_exceed_rad"])
        m["control_effort_difference"] = control_effort(traj) - control_effort(ref.trajectory)
    m["control_effort"] = control_effort(traj)
    m["energy"] = energy_balance(traj)
    m["model_energy"] = model_energy_gap(traj)
    if twin is not None:
        m["lockstep_gap_rad"] = max_gap(run, twin)
        m["lockstep_scheme"] = twin.info.get("integrator")
        m["lockstep_twin"] = twin.simulator
    n = traj.n
    m["final_error_from_op_rad"] = float(np.abs(traj.x[-1, :n] - op[:n]).max()) if np.isfinite(traj.x[-1]).all() else None
    m["duration_s"] = float(traj.t[-1])
    return m


def _worst(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return max(vals) if vals else None


def _verdict(name: str, entry: dict[str, Any]) -> dict[str, Any]:
    """One line: does this simulator agree, and within what."""
    status = entry["status"]
    if status != "ok":
        return {"agrees": False, "summary": f"{status}: {entry.get('reason', '')}"}
    problems = []
    parts = []
    if name == "reference":
        conv = entry.get("convergence_rad")
        cv = entry.get("cvodes_gap_rad")
        res = entry["energy"]["balance_residual_max_J"]
        if conv is not None and conv > TOLERANCES["reference_convergence_rad"]:
            problems.append(f"not converged ({conv:.1e} rad)")
        if cv is not None and cv > TOLERANCES["reference_vs_cvodes_rad"]:
            problems.append(f"CVODES differs by {cv:.1e} rad")
        if res is not None and res > TOLERANCES["reference_balance_residual_J"]:
            problems.append(f"energy balance residual {res:.1e} J")
        parts.append(f"converged to {conv:.1e} rad, CVODES within {cv:.1e} rad, energy residual {res:.1e} J")
    else:
        gap = entry.get("lockstep_gap_rad")
        eg = entry["energy"].get("model_energy_max_abs_J")
        if gap is None or gap > TOLERANCES["lockstep_gap_rad"]:
            problems.append(f"lock-step gap {gap:.1e} rad" if gap is not None else "no lock-step twin")
        if eg is not None and eg > TOLERANCES["engine_energy_J"]:
            problems.append(f"own energy differs from H by {eg:.1e} J")
        sc = entry.get("static_check")
        if sc and sc.get("ok") is False:
            problems.append("static check: " + str(sc.get("summary", "failed")))
        parts.append(f"lock-step gap {gap:.1e} rad" if gap is not None else "no lock-step twin")
        if eg is not None:
            parts.append(f"own energy within {eg:.1e} J of H")
        err = entry["trajectory"].get("max_abs_error_rad")
        if err is not None:
            parts.append(f"integration error vs reference {err:.1e} rad")
    fe = entry.get("lq_final_error_rad")
    if entry.get("lq_full_length") and fe is not None and fe > TOLERANCES["lq_final_error_rad"]:
        problems.append(f"lq not stabilized ({fe:.1e} rad at the end)")
    return {"agrees": not problems, "summary": ("DISAGREES: " + "; ".join(problems)) if problems else "agrees: " + ", ".join(parts)}


def all_lq_duration(scen) -> float:
    """Duration of the lq scenario in this run (0 if not run)."""
    return next((s.duration for s in scen if s.name == "lq"), 0.0)


_INTERRUPTED = [False]


def _on_sigint(signum: int, frame: Any) -> None:
    _INTERRUPTED[0] = True
    raise KeyboardInterrupt


def _raise_if_interrupted() -> None:
    if _INTERRUPTED[0]:
        raise KeyboardInterrupt


def run_compare(opts: CompareOptions) -> dict[str, Any]:
    """Run everything, write the run folder, and return the report dict.

    Ctrl-C always stops the run, even when a library swallows the
    KeyboardInterrupt (SciPy's DOPRI5 and CasADi's CVODES call back into
    Python and turn it into a failed solver step, which a run would record as
    "failed" and carry on): the handler remembers the signal, and it is
    raised again before the next run starts and before anything is written.
    """
    prev = None
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        prev = signal.signal(signal.SIGINT, _on_sigint)
    _INTERRUPTED[0] = False
    user_progress = opts.progress

    def progress(msg: str) -> None:
        _raise_if_interrupted()
        user_progress(msg)

    try:
        return _run_compare(dataclasses.replace(opts, progress=progress))
    finally:
        if prev is not None:
            signal.signal(signal.SIGINT, prev)


def _run_compare(opts: CompareOptions) -> dict[str, Any]:
    """Run everything, write the run folder, and return the report dict."""
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    from symbolic.description import load_description

    t = time.perf_counter()
    model = load_model(opts.robot)
    desc = load_description(opts.robot)
    timings["model"] = time.perf_counter() - t
    all_scenarios = load_scenarios()
    scen = []
    for name in opts.scenarios:
        s = all_scenarios[name]
        scen.append(s.with_duration(opts.duration) if opts.duration else s)
    A, B = model.linearization()
    controller = design_lq_cached(A, B, model.op, model.actuated, model.key)
    cfg = RunConfig(dt=controller.dt, substeps=opts.substeps, integrator=opts.integrator, timeout_s=opts.timeout_s, engine_steps=opts.engine_steps)
    ref_cfg = RunConfig(dt=controller.dt, timeout_s=opts.timeout_s)

    runs: dict[str, dict[str, RunResult]] = {s.name: {} for s in scen}
    twins: dict[str, dict[str, RunResult]] = {s.name: {} for s in scen}
    ref_extra: dict[str, dict[str, Any]] = {}
    engines = [e for e in opts.simulators if e != "reference"]
    t = time.perf_counter()
    for s in scen:
        opts.progress(f"{s.name}: reference")
        ref = run_reference(model, controller, s, ref_cfg)
        runs[s.name]["reference"] = ref
        if "reference" in opts.simulators and ref.status == "ok":
            tight = run_reference(model, controller, s, ref_cfg, rtol=REF_RTOL / 10, atol=REF_ATOL / 10, name="reference-tight")
            cv = run_cvodes(model, controller, s, ref_cfg)
            ref_extra[s.name] = {"convergence_rad": max_gap(ref, tight), "cvodes_gap_rad": max_gap(ref, cv), "cvodes_wall_s": cv.wall_s}
        for e in engines:
            opts.progress(f"{s.name}: {e}")
            r = run_engine(e, desc, model, controller, s, cfg)
            runs[s.name][e] = r
            if r.status in ("ok", "diverged", "failed") and r.info:
                try:
                    scheme = scheme_for(r.info)
                except KeyError:
                    continue
                # engines that share a scheme and a step share one twin (the
                # default run: MuJoCo Euler, DART and Bullet are all
                # semi-implicit Euler at dt / substeps)
                twin = next((t for t in twins[s.name].values() if t.info.get("integrator") == scheme), None)
                twins[s.name][e] = twin or run_lockstep(model, controller, s, cfg, scheme, name=f"lockstep-{scheme}")
    timings["simulation"] = time.perf_counter() - t

    static: dict[str, Any] = {}
    if engines and opts.static_states > 0:
        opts.progress("static check")
        t = time.perf_counter()
        try:
            from harness.check import run_check

            static = run_check(opts.robot, engines=tuple(engines), n_states=opts.static_states).to_dict()
        except ImportError:
            static = {}
        timings["static_check"] = time.perf_counter() - t

    report = _build_report(opts, model, desc, controller, scen, runs, twins, ref_extra, static)
    t = time.perf_counter()
    _raise_if_interrupted()
    _write_run(opts, report, runs, twins, desc, controller, timings, t_start)
    return report


def _build_report(opts, model, desc, controller: LQController, scen, runs, twins, ref_extra, static) -> dict[str, Any]:
    from symbolic.paper_check import paper_check

    engines_out: dict[str, Any] = {}
    for sim in opts.simulators:
        per: dict[str, Any] = {}
        status, reason, info = "ok", "", {}
        for s in scen:
            r = runs[s.name].get(sim)
            if r is None:
                continue
            ref = runs[s.name]["reference"]
            m = _scenario_metrics(r, ref, twins[s.name].get(sim), model.op, s.name)
            if sim == "reference":
                m.update(ref_extra.get(s.name, {}))
            per[s.name] = m
            info = r.info or info
            if r.status != "ok" and status == "ok":
                status, reason = r.status, r.reason
        entry: dict[str, Any] = {
            "status": status,
            "reason": reason,
            "settings": info.get("settings", {}),
            "integrator": info.get("integrator"),
            "timestep_s": info.get("timestep"),
            "version": info.get("version"),
            "wall_s": sum(float(per[s].get("wall_s") or 0.0) for s in per),
            "scenarios": per,
            "trajectory": {"max_abs_error_rad": _worst([per[s].get("trajectory", {}).get("max_abs_error_rad") for s in per])},
            "energy": {
                "balance_residual_max_J": _worst([per[s].get("energy", {}).get("balance_residual_max_J") for s in per]),
                "passive_drift_max_J": per.get("passive", {}).get("energy", {}).get("drift_max_J"),
                "model_energy_max_abs_J": _worst([per[s].get("model_energy", {}).get("max_abs_J") for s in per]),
            },
        }
        if sim != "reference":
            entry["lockstep_gap_rad"] = _worst([per[s].get("lockstep_gap_rad") for s in per])
            if static:
                entry["static_check"] = static.get("engines", {}).get(sim)
        else:
            entry["convergence_rad"] = _worst([per[s].get("convergence_rad") for s in per])
            entry["cvodes_gap_rad"] = _worst([per[s].get("cvodes_gap_rad") for s in per])
        if "lq" in per:
            entry["lq_final_error_rad"] = per["lq"].get("final_error_from_op_rad")
            # stabilization is judged on the paper's full 5 s run only
            lq_len = all_lq_duration(scen)
            entry["lq_full_length"] = lq_len >= 5.0 - 1e-9 and (per["lq"].get("duration_s") or 0.0) >= lq_len - 1e-9
        entry["verdict"] = _verdict(sim, entry)
        engines_out[sim] = entry
    try:
        pcheck = paper_check(opts.robot)
    except Exception as exc:  # the paper check never stops a comparison
        pcheck = [{"name": "(paper check)", "agrees": False, "difference": f"could not run: {exc}"}]
    return {
        "schema_version": SCHEMA_VERSION,
        "xval_version": __version__,
        "robot": {
            "name": model.name,
            "description": _portable(Path(opts.robot)),
            "description_hash": desc.digest,
            "model_key": model.key,
            "n": model.n,
            "base_parameters": [{"name": p["name"], "expression": p["expression"], "value": p["value"]} for p in model.meta["base_parameters"]],
            "n_base": model.meta["n_base"],
            "n_base_inertial": model.meta["n_base_inertial"],
            "backend": model.backend,
        },
        "controller": controller.to_dict(),
        "config": {
            "dt_s": controller.dt,
            "substeps": opts.substeps,
            "engine_timestep_s": controller.dt / opts.substeps,
            "mujoco_integrator": opts.integrator or "euler",
            "scenarios": {s.name: {"description": s.description, "duration_s": s.duration, "x0_offset": s.x0_offset.tolist(), "controller": s.controller} for s in scen},
            "simulators": list(opts.simulators),
            "reference": {"integrator": "dopri5", "rtol": REF_RTOL, "atol": REF_ATOL},
        },
        "tolerances": TOLERANCES,
        "engines": engines_out,
        "static_check": static,
        "paper_check": pcheck,
        "agrees": all(e["verdict"]["agrees"] for e in engines_out.values() if e["status"] != "unavailable"),
        "versions": _versions(),
        "generated": {"host": platform.node(), "platform": platform.platform(), "time_unix": time.time()},
    }


class RunWriteError(XvalError):
    """The run folder could not be written (disk full, permissions); nothing was published."""

    exit_code = 2


def _write_run(opts, report, runs, twins, desc, controller, timings, t_start) -> None:
    out = Path(opts.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        t = time.perf_counter()
        controller.save(tmp / "ctrl.json")
        for scen_name, sims in runs.items():
            all_runs = list(sims.values()) + _unique(twins[scen_name].values())
            write_run_files(tmp / scen_name, all_runs, desc)
        timings["run_files"] = time.perf_counter() - t
        report["timings_s"] = timings
        report.update(to_jsonable(report))
        report_text = json.dumps(report, indent=1, allow_nan=False) + "\n"
        if opts.mcap:
            t = time.perf_counter()
            try:
                from harness.mcap_log import write_scenario_mcap

                meta = {
                    "description_hash": report["robot"]["description_hash"],
                    "controller": json.dumps(report["controller"]),
                    "settings": json.dumps({k: v.get("settings", {}) for k, v in report["engines"].items()}),
                    "versions": json.dumps(report["versions"]),
                }
                for scen_name, sims in runs.items():
                    all_runs = list(sims.values()) + _unique(twins[scen_name].values())
                    write_scenario_mcap(tmp / f"{scen_name}.mcap", scen_name, all_runs, desc, metadata=meta, attachments={"report.json": report_text.encode()}, engine_steps=opts.engine_steps)
            except ImportError:
                pass
            timings["mcap"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t_start
        report["timings_s"] = to_jsonable(timings)
        write_text(tmp / "report.json", json.dumps(report, indent=1, allow_nan=False) + "\n")
        if opts.render:
            t = time.perf_counter()
            try:
                from harness.report import render

                render(tmp)
            except ImportError:
                pass
            timings["render"] = time.perf_counter() - t
        _publish(tmp, out)
    except OSError as exc:  # a full disk, a vanished folder: one message, the previous run kept
        shutil.rmtree(tmp, ignore_errors=True)
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        raise RunWriteError(f"cannot write the run folder {out}: {exc.strerror or exc}{where}; "
                            f"nothing was published, and {out} holds the previous run (if any) unchanged") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _portable(path: Path) -> str:
    """A description path relative to the project root when it lies inside it (reports move between machines)."""
    root = Path(__file__).resolve().parent.parent
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path)


def _unique(runs) -> list[RunResult]:
    """Each twin once, in first-use order (engines may share one)."""
    out: list[RunResult] = []
    for r in runs:
        if all(r is not o for o in out):
            out.append(r)
    return out


def _publish(tmp: Path, out: Path) -> None:
    """Replace ``out`` by the complete folder ``tmp`` (two renames)."""
    trash = out.with_name(f".{out.name}.old-{os.getpid()}")
    moved = False
    if out.exists():
        os.replace(out, trash)
        moved = True
    try:
        os.replace(tmp, out)
    except BaseException:
        if moved:  # put the previous run back under its name
            os.replace(trash, out)
        raise
    if moved:
        shutil.rmtree(trash, ignore_errors=True)
