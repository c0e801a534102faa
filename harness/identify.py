"""Identification of the base parameters from engine data: the derivation checked from the data side.

If the base parameters derived symbolically are right, least squares on any
engine's data recovers exactly the values the derivation computes from the
physical parameters, and fails in the expected way when the model is made
wrong on purpose (:func:`xval.harness.identify_fit.negative_controls`).

Any serial robot of 1-12 joints, fully or under-actuated: the excitation is
optimised for it (:mod:`xval.harness.excitation`), tracked in each engine in a
worker process (:mod:`xval.harness.excitation_run`, :mod:`xval.harness.isolation`) and
regressed on (:mod:`xval.harness.identify_fit`).  What identification needs to
know about an engine (integrator, substeps, declared tolerances, whether it
has its own forward dynamics) comes from its registry entry; the control
period and the paper relations come from the robot's bundle.

The engine name ``reference`` (:data:`REFERENCE`) runs the excitation on the
symbolic model itself (:func:`xval.harness.excitation_run.run_excitation_reference`,
the exact Coulomb law with sticking), in this process: the data of a perfect
engine, with the tolerances declared in :data:`REFERENCE_IDENTIFICATION`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from xval.harness.atomic import write_text
from xval.harness.engines.registry import ENGINE_NAMES, IdentificationSpec, engine_spec
from xval.harness.excitation import DURATION, Excitation, excitation_problem, optimize_excitation
from xval.harness.excitation_run import REFERENCE_INTEGRATOR, ExcitationRun, run_excitation, run_excitation_reference
from xval.harness.identify_fit import MODELS, estimate, negative_controls, noise_study
from xval.harness.isolation import EngineFailed, preload_engine, run_isolated
from xval.harness.progress import silent
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import XvalError
from xval.harness.errors import EngineUnavailable, UsageError
from xval.symbolic.model import CompiledModel

DEFAULT_NOISE = (1e-5, 1e-4, 1e-3)
#: The symbolic model's own data (not an engine of the registry).
REFERENCE = "reference"
REFERENCE_IDENTIFICATION = IdentificationSpec(
    "dop853", 1, 1e-9, 1e-4,
    "measured on the SCARA pendulum with rotor inertia, viscous and Coulomb friction on its arm joints (10 s, dt 8.4 ms, "
    "10 reversals, 7 sticks): dynamic <= 1.2e-14; energy <= 4.4e-6, the dissipated work integrated on the samples "
    "(O(dt^2) across a reversal or a stick)")
#: Declared bound on max |mean error| of the judged base parameters at noise level 1e-4 (q noise 1e-4 rad, torque noise
#: 1e-4 x its rms; :func:`xval.harness.identify_fit.noise_study`), per model.  Measured on the reference data of the
#: SCARA pendulum with friction: dynamic 5.5e-5, energy 1.5e-2 (the energy model differences the noisy q).
NOISE_LEVEL = 1e-4
NOISE_TOLERANCE = {"dynamic": 1e-3, "energy": 5e-2}
#: Floor of the energy model's tolerance on a robot with Coulomb friction: the dissipated work is integrated on the
#: samples, O(dt^2) across a reversal or a stick (acceleration jumps there).  Measured on the SCARA pendulum with
#: friction: reference 4.5e-6; Pinocchio RK4 at dt/8 8.7e-5 (its regularised law Fs tanh(qd / 1e-3) creeps where the
#: exact law sticks: part of it is that model-form difference).
COULOMB_ENERGY_FLOOR = 2e-4


def _identification_spec(engine: str) -> IdentificationSpec:
    return REFERENCE_IDENTIFICATION if engine == REFERENCE else engine_spec(engine).identification


def tolerance(engine: str, which: str, coulomb: bool = False) -> float:
    """The declared tolerance of an engine's identification for one model (registry; :data:`REFERENCE_IDENTIFICATION`).

    ``coulomb``: the robot has Coulomb friction (the energy model's tolerance is at least :data:`COULOMB_ENERGY_FLOOR`).
    """
    spec = _identification_spec(engine)
    if which == "dynamic":
        return float(spec.tolerance_dynamic)
    return float(max(spec.tolerance_energy, COULOMB_ENERGY_FLOOR) if coulomb else spec.tolerance_energy)


def printed_relations(desc: RobotDescription) -> list[dict[str, Any]]:
    """The robot's printed relations (its bundle's paper relations file) that differ from the derived ones.

    Each entry is ``{name, base, printed, derived, shift}``, ``shift`` being
    ``printed - derived`` evaluated at this robot's parameter values (SI).
    Empty when the description names no relations file.
    """
    if "relations" not in desc.paper:
        return []
    from xval.symbolic.expressions import ExpressionProblem, parse_formula
    from xval.symbolic.paper_check import paper_check

    out = []
    for rel in paper_check(desc.path):
        if rel["agrees"] or rel["derived"] is None:
            continue
        try:
            diff = parse_formula(rel["printed"], desc.symbols) - parse_formula(rel["derived"], desc.symbols)
        except ExpressionProblem:  # a symbol this robot does not have: no like-for-like value
            continue
        out.append({"name": rel["name"], "base": rel["base"], "printed": rel["printed"], "derived": rel["derived"], "shift": desc.value(diff)})
    return out


def _check_options(engines: tuple[str, ...], model: str, noise: tuple[float, ...], duration: float) -> tuple[str, ...]:
    if model not in (*MODELS, "both"):
        raise UsageError(f"--model must be dynamic, energy or both, got {model!r}")
    for e in engines:
        try:
            _identification_spec(e)
        except KeyError:
            raise UsageError(f"unknown engine {e!r}; choose from {', '.join((*ENGINE_NAMES, REFERENCE))}") from None
    if any((not math.isfinite(x)) or x < 0 for x in noise):
        raise UsageError("noise levels must be finite and >= 0")
    if not (math.isfinite(duration) and duration > 0):
        raise UsageError(f"--duration must be positive, got {duration}")
    return MODELS if model == "both" else (model,)


def identify(robot: str | Path | None = None, engines: tuple[str, ...] = ENGINE_NAMES, model: str = "both",
             noise: tuple[float, ...] = DEFAULT_NOISE, out: Path | None = None, *, duration: float = DURATION, seed: int = 0,
             max_iter: int = 25, excitation_cache: dict[tuple[Any, ...], Excitation] | None = None,
             progress: Callable[[str], None] = silent) -> dict[str, Any]:
    """Optimise the excitation, run it in each engine, identify, and write ``identification.json`` (and .html).

    ``excitation_cache``: a dict in which optimised excitations are looked up
    and kept (see :func:`xval.harness.excitation.optimize_excitation`); None
    optimises afresh.  ``progress`` is called with a short message as each
    stage starts (see :mod:`xval.harness.progress`).
    """
    from xval.harness.bundle import load_bundle
    from xval.symbolic.model import DEFAULT_ROBOT, load_model

    which = _check_options(tuple(engines), model, tuple(noise), duration)
    robot = Path(robot or DEFAULT_ROBOT)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    progress(f"{robot.name}: loading the model")
    bundle = load_bundle(robot)
    desc, dt = bundle.description, bundle.controller.dt
    cm = load_model(robot)
    timings["load_model"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    progress("optimising the excitation trajectory")
    problem = excitation_problem(cm, desc, duration=duration)
    ex = optimize_excitation(cm, problem, seed=seed, max_iter=max_iter, cache=excitation_cache)
    timings["trajectory_optimisation"] = time.perf_counter() - t0
    printed = printed_relations(desc)
    coulomb = any(b["kind"] == "coulomb" for b in cm.meta["base_parameters"])
    result: dict[str, Any] = {
        "schema": "xval.identification/2", "robot": cm.name, "n": cm.n, "actuated": list(cm.actuated), "base_names": cm.base_names,
        "true_values": {n: float(v) for n, v in zip(cm.base_names, cm.a)},
        "kinds": {b["name"]: b["kind"] for b in cm.meta["base_parameters"]},
        "derivation": {b["name"]: b["expression"] for b in cm.meta["base_parameters"]},
        "condition_number": {"before": ex.cond_before, "after": ex.cond_after, "of": "proxy regressor (see xval.harness.excitation)"},
        "excitation": {**ex.as_dict(), "duration_s": duration, "dt_s": dt},
        "tolerances": {e: {m: tolerance(e, m, coulomb) for m in which} for e in engines},
        "noise_tolerance": {"level": NOISE_LEVEL, **{m: NOISE_TOLERANCE[m] for m in which}},
        "engine_settings": {e: _settings(e) for e in engines},
        "tolerance_note": "max |error| over the identifiable base parameters, no noise (relative; absolute in SI where the true value is 0); "
                          "declared per engine in its registry entry (harness/engines/registry.py), with how it was measured",
        "printed_relations": printed,
        "engines": {}, "negative_control": {}, "noise_study": {}, "timings_s": timings, "unavailable": {}, "failed": {},
    }
    runs: dict[str, ExcitationRun] = {}
    for e in engines:
        spec = _identification_spec(e)
        progress(f"{e}: running the excitation")
        t0 = time.perf_counter()
        try:
            if e == REFERENCE:   # the symbolic model itself, in this process
                run = run_excitation_reference(cm, ex, duration=duration, dt=dt)
            else:
                preload_engine(e)  # imported once here, inherited by the worker
                # the engine's data are collected in a worker process: a crash,
                # abort or hang in its native code is this engine's failure
                run = run_isolated(run_excitation, e, desc, cm, ex, duration=duration, dt=dt, substeps=spec.substeps, integrator=spec.integrator)
        except EngineUnavailable as exc:
            result["unavailable"][e] = str(exc)
            continue
        except EngineFailed as exc:
            result["failed"][e] = exc.reason
            timings[f"run_{e}"] = time.perf_counter() - t0
            continue
        except XvalError:
            raise
        except Exception as exc:  # the engine raised, or its state became NaN (FloatingPointError)
            result["failed"][e] = f"raised {type(exc).__name__}: {exc}"
            timings[f"run_{e}"] = time.perf_counter() - t0
            continue
        runs[e] = run
        timings[f"run_{e}"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        progress(f"{e}: identifying, negative controls, noise study")
        res: dict[str, Any] = {"engine": run.info, "qdd_source": run.qdd_source,
                               "max_abs_q": np.abs(run.q).max(axis=0).tolist(), "max_abs_qd": np.abs(run.qd).max(axis=0).tolist(),
                               "max_abs_tau": np.abs(run.tau).max(axis=0).tolist()}
        for m in which:
            r = estimate(cm, run, m)
            r["tolerance"] = tolerance(e, m, coulomb)
            r["within_tolerance"] = r["max_abs_error"] is not None and bool(r["max_abs_error"] <= r["tolerance"])
            res[m] = r
        result["engines"][e] = res
        result["negative_control"][e] = {m: negative_controls(cm, run, m, printed) for m in which}
        result["noise_study"][e] = {m: noise_study(cm, run, m, tuple(noise)) for m in which}
        timings[f"identify_{e}"] = time.perf_counter() - t0
    if "dynamic" in which and "energy" in which:
        result["agreement"] = {e: _agreement(cm, result["engines"][e]) for e in result["engines"]}
    result["ok"] = not result["failed"] and all(result["engines"][e][m]["within_tolerance"] for e in result["engines"] for m in which)
    if out is not None:
        progress("writing identification.json and .html")
        _write_outputs(Path(out), cm, result, runs)
    return result


def _settings(engine: str) -> dict[str, Any]:
    """How identification runs an engine (its registry entry)."""
    if engine == REFERENCE:
        ident = REFERENCE_IDENTIFICATION
        return {"integrator": REFERENCE_INTEGRATOR, "substeps": ident.substeps, "own_forward_dynamics": True, "why": ident.why}
    spec = engine_spec(engine)
    ident = spec.identification
    return {"integrator": ident.integrator, "substeps": ident.substeps, "own_forward_dynamics": spec.capabilities.own_forward_dynamics,
            "why": ident.why}


def _write_outputs(out: Path, cm: CompiledModel, result: dict[str, Any], runs: dict[str, ExcitationRun]) -> None:
    """identification.json and .html into ``out``; into a compare run, its report re-rendered with the section.

    The files are added through :func:`xval.harness.run_folder.updating`: the run
    folder and its manifest change as a whole or not at all.
    """
    from xval.harness.run_folder import updating

    with updating(out, "identify") as work:
        write_text(work / "identification.json", json.dumps(result, indent=1, allow_nan=False, default=_json_default))
        write_text(work / "identification.html", html_fragment(cm, result, runs))
        if (work / "report.json").is_file():  # a compare run: add the section to its report
            from xval.harness.report import render

            render(work)


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _agreement(cm: CompiledModel, res: dict[str, Any]) -> dict[str, Any]:
    """Largest difference between the dynamic-model and energy-model estimates (parameters both identify).

    Relative to the true value; absolute (SI) where the true value is 0, as the errors are.
    """
    d = {}
    for i, n in enumerate(cm.base_names):
        a, b = res["dynamic"]["estimates"][n], res["energy"]["estimates"][n]
        if a is None or b is None:
            continue
        d[n] = abs(a - b) / (abs(cm.a[i]) if cm.a[i] != 0 else 1.0)
    return {"relative_difference": d, "max": max(d.values()) if d else None}


def html_fragment(cm: CompiledModel, result: dict[str, Any], runs: dict[str, ExcitationRun]) -> str:
    """``identification.html``: the identification page in the shared template, the torque plot embedded."""
    from xval.harness.identify_page import identification_markdown
    from xval.harness.page import to_html

    png = _torque_plot(cm, result, runs)
    name = "identification_torque.png"
    return to_html(f"xval identification — {result.get('robot', '')}", identification_markdown(result, torque_image=name if png else None), {name: png} if png else None)


def _torque_plot(cm: CompiledModel, result: dict[str, Any], runs: dict[str, ExcitationRun]) -> bytes | None:
    """Measured torques of the first engine against those the identified dynamic model predicts (PNG), or None."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return None
    if not runs:
        return None
    e = next(iter(runs))
    run = runs[e]
    if "dynamic" not in result["engines"].get(e, {}):
        return None
    from xval.harness import plots, plots_studies

    a = np.nan_to_num(np.array([np.nan if (v := result["engines"][e]["dynamic"]["estimates"][n]) is None else v for n in cm.base_names], dtype=float))
    pred = np.einsum("kij,j->ki", cm.phi_d_many(run.q[:-1], run.qd[:-1], run.qdd), a)
    return plots.png(plots_studies.torque_fit(run.t[:-1], run.tau, pred, e, list(cm.actuated)))
