"""Cold path of :func:`symbolic.model.load_model`: derive, generate, compile, record."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from symbolic import __version__
from symbolic.base_parameters import derive_base_parameters
from symbolic.codegen import build_functions, compile_shared, find_compiler, generate_c
from symbolic.description import load_description
from symbolic.dynamics import derive_model


def potential_offset(desc, model, base) -> float:
    """``U_full - U_base``: the constant the grouping drops from the potential energy, J.

    The energy regressor gives H up to a constant; adding this constant makes
    ``energy()`` absolute (zero potential with every mass at the base origin,
    as in the engines).
    """
    from symbolic.kinematics import numeric_chain, numeric_motions
    import numpy as np

    q0 = np.zeros(desc.n)
    g = desc.gravity_values()
    U_full = 0.0
    for i, (R, p, _, _) in enumerate(numeric_motions(numeric_chain(desc), q0, q0)):
        U_full -= desc.link_mass(i) * float(g @ (p + R @ desc.link_com(i)))
    at = {s: 0 for s in model.jv.q}
    at.update(dict(zip(model.a, base.values)))
    U_base = float(model.U.xreplace(at).xreplace(desc.substitution()))
    return U_full - U_base


def build_entry(path: Path, folder: Path, *, compiler: str | None | bool = True) -> dict[str, Any]:
    """Derive the model of ``path`` and write a cache entry into ``folder``.

    Writes ``model.json`` (metadata, expressions, checks, timings), one
    ``<fn>.casadi`` file per function (CasADi's serialized form, used by the
    fallback evaluator and by CVODES), and with a compiler ``model.c`` and
    ``model.so``.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    desc = load_description(path)
    timings["load_description"] = time.perf_counter() - t0
    t = time.perf_counter()
    base = derive_base_parameters(desc)
    timings["base_parameters"] = time.perf_counter() - t
    t = time.perf_counter()
    model = derive_model(desc, base)
    timings["equations_of_motion"] = time.perf_counter() - t
    timings["derivation"] = time.perf_counter() - t0
    t = time.perf_counter()
    functions, specs = build_functions(desc, model)
    fF = next(f for f in functions if f.name() == "F")
    n = desc.n
    tau_op = [float(v) for v in np.asarray(fF(desc.op[:n], desc.op[n:], base.values)).ravel()]
    for f in functions:
        f.save(str(folder / f"{f.name()}.casadi"))
    timings["casadi_functions"] = time.perf_counter() - t
    backend = "casadi"
    cc = find_compiler() if compiler is True else (compiler or None)
    fallback_reason = "no C compiler found" if cc is None else ""
    if cc:
        t = time.perf_counter()
        src = generate_c(functions, specs, folder)
        timings["c_generation"] = time.perf_counter() - t
        t = time.perf_counter()
        try:
            compile_shared(src, cc)
            backend = "c"
        except RuntimeError as exc:
            fallback_reason = f"compilation failed: {exc}"
        timings["c_compilation"] = time.perf_counter() - t
    if compiler is False or compiler is None:
        fallback_reason = "CasADi evaluator requested"
    meta_u_offset = potential_offset(desc, model, base)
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
        "fallback_reason": fallback_reason,
        "compiler": cc or "",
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
        "potential_offset_J": meta_u_offset,
        "tau_op": tau_op,
        "functions": [{"name": s.name, "inputs": [list(i) for i in s.inputs], "output": list(s.output)} for s in specs],
        "timings_s": timings,
    }
    (folder / "model.json").write_text(json.dumps(meta, indent=1))
    return meta
