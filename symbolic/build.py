"""Cold path of :func:`xval.symbolic.model.load_model`: derive, generate, compile, record."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from xval.symbolic import __version__
from xval.symbolic.base_parameters import BaseParameterSet, derive_base_parameters
from xval.symbolic.codegen import (COLD_LEVEL, HOT, HOT_LEVEL, VECTOR_LEVEL, FunctionSpec, build_functions, deferred_names, generate_c,
                                   save_function)
from xval.symbolic.vector_kernel import ISAS, VectorPlan, plan
from xval.symbolic.extension import module_name
from xval.symbolic.compiler import COMMON_FLAGS, compile_units, cpu_flags, find_compiler, has_libmvec
from xval.symbolic.description import RobotDescription, load_description
from xval.symbolic.sx_dynamics import build_sx_model


def potential_offset(desc: RobotDescription, energy: Any, base: BaseParameterSet) -> float:
    """``U_full - U_base``: the constant the grouping drops from the potential energy, J.

    The energy regressor gives H up to a constant; adding this constant makes
    ``energy()`` absolute (zero potential with every mass at the base origin,
    as in the engines).  ``energy`` is the CasADi function ``(q, qd, a) -> [T, U, H]``.
    """
    from xval.symbolic.kinematics import numeric_chain, numeric_motions

    q0 = np.zeros(desc.n)
    g = desc.gravity_values()
    U_full = 0.0
    for i, (R, p, _, _) in enumerate(numeric_motions(numeric_chain(desc), q0, q0)):
        U_full -= desc.link_mass(i) * float(g @ (p + R @ desc.link_com(i)))
    U_base = float(np.asarray(energy(q0, q0, base.values)).ravel()[1])
    return U_full - U_base


def build_entry(path: Path, folder: Path, *, compiler: str | None | bool = True) -> dict[str, Any]:
    """Derive the model of ``path`` and write a cache entry into ``folder``.

    Writes ``model.json`` (metadata, expressions, checks, timings), one
    ``<fn>.casadi`` file per function (CasADi's serialized form, used by the
    fallback evaluator and by CVODES), and with a compiler the C sources
    (:func:`xval.symbolic.codegen.generate_c`) and ``model.so``, without the
    functions :func:`xval.symbolic.codegen.deferred_names` leaves to
    :func:`build_deferred` (listed in ``meta["deferred"]``).
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    desc = load_description(path)
    timings["load_description"] = time.perf_counter() - t0
    t = time.perf_counter()
    base = derive_base_parameters(desc)
    timings["base_parameters"] = time.perf_counter() - t
    t = time.perf_counter()
    sx = build_sx_model(desc, base)
    timings["equations_of_motion"] = time.perf_counter() - t
    timings["derivation"] = time.perf_counter() - t0
    t = time.perf_counter()
    functions, specs = build_functions(desc, sx)
    by_name = {f.name(): f for f in functions}
    n = desc.n
    tau_op = [float(v) for v in np.asarray(by_name["F"](desc.op[:n], desc.op[n:], base.values)).ravel()]
    # A fingerprint of this model, computed by CasADi: the loader checks that the
    # compiled library it opened answers with these numbers (never another model's).
    q_print = np.linspace(0.3, 1.1, n)
    fingerprint = {"q": q_print.tolist(), "F": [float(v) for v in np.asarray(by_name["F"](q_print, q_print[::-1], base.values)).ravel()]}
    for f in functions:
        save_function(f, folder)
    timings["casadi_functions"] = time.perf_counter() - t
    backend = "casadi"
    deferred = deferred_names(functions)
    cc = find_compiler() if compiler is True else (compiler or None)
    fallback_reason = "no C compiler found" if cc is None else ""
    entry_points, entry_problem, unit_seconds, library_name = "", "", {}, ""
    vector_meta: dict[str, Any] = {}
    if cc:
        t = time.perf_counter()
        now = [i for i, f in enumerate(functions) if f.name() not in deferred]
        vplan = vector_plan([functions[i] for i in now], cc)
        units = generate_c([functions[i] for i in now], [specs[i] for i in now], folder, identity=desc.digest, vplan=vplan)
        timings["c_generation"] = time.perf_counter() - t
        t = time.perf_counter()
        try:
            library, entry_problem, unit_seconds, left_out = compile_units(units, cc)
            vector_meta = _vector_meta(vplan, left_out)
            library_name = library.name
            backend = "c"
            entry_points = "ctypes" if entry_problem else "cpython"
        except RuntimeError as exc:
            fallback_reason = f"compilation failed: {exc}"
        timings["c_compilation"] = time.perf_counter() - t
    if compiler is False or compiler is None:
        fallback_reason = "CasADi evaluator requested"
    meta: dict[str, Any] = {
        "xval_version": __version__,
        "name": desc.name,
        "description": str(path),
        "description_digest": desc.digest,
        "n": desc.n,
        "joint_names": [j.name for j in desc.joints],
        "link_names": [l.name for l in desc.links],
        "actuated": list(desc.actuated),
        "op": desc.op.tolist(),
        "backend": backend,
        "library": library_name,
        "fingerprint": fingerprint,
        "module": module_name(desc.digest),
        "fallback_reason": fallback_reason,
        # a compiler was wanted and none was found: load_model rebuilds once one appears
        "built_without_compiler": compiler is True and cc is None,
        "entry_points": entry_points,
        "entry_point_problem": entry_problem,
        "compiler": cc or "",
        "compile_flags": {"hot": [HOT_LEVEL, *COMMON_FLAGS], "cold": [COLD_LEVEL, *COMMON_FLAGS], "hot_functions": list(HOT),
                          "vector": [VECTOR_LEVEL, *COMMON_FLAGS, *ISAS[vector_meta.get("isa", "avx2")][1]]},
        # batches through SIMD kernels (symbolic/vector_kernel.py); "used" is filled in at load time
        "vector_kernels": vector_meta,
        # A and B are built on first use, never compiled (CompiledModel.linearization)
        "linearization": "casadi, built on first use",
        # compiled into a second library on first use (CompiledModel._deferred, build_deferred)
        "deferred": list(deferred) if backend == "c" else [],
        "platform": platform.platform(),
        "base_parameters": [
            {
                "name": p.name,
                "standard": p.standard,
                "expression": str(p.expression),
                "srepr": sp.srepr(p.expression),
                "value": p.value,
                "kind": p.kind,
            }
            for p in base.parameters
        ],
        "n_base": len(base.parameters),
        "n_base_inertial": base.n_inertial,
        "regressor_rank": base.rank,
        "regressor_rank_general": base.rank_general,
        "n_base_general": base.n_general,
        "eliminated": base.eliminated,
        "numeric_groupings": list(base.numeric_groupings),
        "base_model_reproduction": {"max_rel_error": base.reproduction_error, "states": base.n_check_states},
        "potential_offset_J": potential_offset(desc, by_name["energy"], base),
        "tau_op": tau_op,
        "functions": [
            {"name": s.name, "label": s.label, "inputs": [list(i) for i in s.inputs], "output": list(s.output)} for s in specs
        ],
        "graph_instructions": {f.name(): f.n_instructions() for f in functions},
        "compile_seconds": unit_seconds,
        "timings_s": timings,
    }
    (folder / "model.json").write_text(json.dumps(meta, indent=1))
    return meta


def vector_plan(functions: list[Any], cc: str) -> VectorPlan:
    """The vector kernels to build for ``functions`` with ``cc``.

    For the widest instruction set of this CPU (8 lanes with AVX-512: the
    7-joint arm's mass matrix takes 52 ns a state against 86 with AVX2's 4,
    fast trigonometry); none off x86-64 or without AVX2; fast trigonometry if
    libmvec links.  The entry points check the CPU again when they load (a
    cache read on another machine).
    """
    flags = cpu_flags()
    isa = "avx512f" if "avx512f" in flags else "avx2"
    ok = platform.machine().lower() in ("x86_64", "amd64") and (isa in flags or not flags)
    return plan(functions, fast=ok and has_libmvec(cc), enabled=ok, isa=isa)


def _vector_meta(vplan: VectorPlan, left_out: dict[str, str]) -> dict[str, Any]:
    """``meta["vector_kernels"]``: the plan, or why its unit is not in the library."""
    out = vplan.as_meta()
    if left_out.get("vector.c"):
        out["skipped"].update({n: f"vector.c did not compile: {left_out['vector.c']}" for n in out["functions"]})
        out["functions"], out["fast"] = [], False
    return out


def build_deferred(source: Path, names: tuple[str, ...], folder: Path, *, identity: str, compiler: str) -> dict[str, Any]:
    """Compile the functions ``names`` of the cache entry ``source`` into a second library in ``folder``.

    The functions are the entry's own serialized ones (``<name>.casadi``), so
    the library holds exactly what the entry was built with.  Writes
    ``deferred.json``: the library, its module, how it is called and a probe
    (each function's value at one point, computed by CasADi) that the loader
    checks the library against.

    Raises
    ------
    RuntimeError
        If a unit other than the CPython entry points fails to compile, or the link fails.
    """
    import casadi as ca

    from xval.symbolic.codegen import DERIVED

    t0 = time.perf_counter()
    meta = json.loads((source / "model.json").read_text())
    by_spec = {s["name"]: s for s in meta["functions"]}
    functions = [ca.Function.deserialize((source / f"{n}.casadi").read_text()) for n in names]
    specs = [FunctionSpec(n, tuple(tuple(i) for i in by_spec[n]["inputs"]), tuple(by_spec[n]["output"])) for n in names]
    a = np.array([p["value"] for p in meta["base_parameters"]], dtype=float)
    probe = {}
    for f, spec in zip(functions, specs):
        if f.name() in DERIVED:
            continue
        args = [a if nm == "a" else np.linspace(0.3, 1.1, size) for nm, size, _ in spec.inputs]
        probe[f.name()] = {"inputs": [x.tolist() for x in args], "output": np.asarray(f(*args), dtype=float).ravel(order="F").tolist()}
    t1 = time.perf_counter()
    vplan = vector_plan(functions, compiler)
    units = generate_c(functions, specs, folder, identity=identity, part="deferred", vplan=vplan)
    t2 = time.perf_counter()
    library, problem, seconds, left_out = compile_units(units, compiler)
    out = {
        "vector_kernels": _vector_meta(vplan, left_out),
        "functions": list(names),
        "library": library.name,
        "module": module_name(identity, "deferred"),
        "entry_points": "ctypes" if problem else "cpython",
        "entry_point_problem": problem,
        "probe": probe,
        "compile_seconds": seconds,
        "timings_s": {"casadi_functions": t1 - t0, "c_generation": t2 - t1, "c_compilation": time.perf_counter() - t2},
    }
    (folder / "deferred.json").write_text(json.dumps(out, indent=1))
    return out
