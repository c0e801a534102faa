"""One engine's answers against the reference: the figure per term, the read-back per body, and the verdict.

Each term's figure is the maximum over states of the relative difference at
the state (``max|engine - symbolic| / max|symbolic|`` for ``M``; against the
reference's scales for ``C qd`` and ``G``; against ``|T| + |U|`` for the
energies).  Each link's read-back (the engine's ``body_inertials()``, in the
source file's frame) is turned into xval's frame and compared with the
description, relative to the larger of the two magnitudes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from xval.harness.check_result import TERMS, BodyCheck
from xval.harness.engines.registry import engine_spec
from xval.symbolic.description import RobotDescription


def _rel_rows(got: np.ndarray, ref: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
    """Per state ``max|got - ref| / max|ref|`` (or ``/ scale``) over all but the first axis (0/0 = 0)."""
    k = got.shape[0]
    d = np.abs(got - ref).reshape(k, -1).max(axis=1)
    s = np.abs(ref).reshape(k, -1).max(axis=1) if scale is None else scale
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(s > 0, d / np.where(s > 0, s, 1.0), np.where(d > 0, np.inf, 0.0))
    return r


def _rel_pair(got: Any, ref: Any) -> float:
    """``max|got - ref| / max(max|got|, max|ref|)``, 0 when both are zero."""
    g = np.asarray(got, dtype=float)
    r = np.asarray(ref, dtype=float)
    d = float(np.abs(g - r).max())
    s = max(float(np.abs(g).max()), float(np.abs(r).max()))
    return 0.0 if d == 0.0 else (d / s if s > 0 else math.inf)


def in_xval_frame(desc: RobotDescription, i: int, got: dict[str, Any]) -> dict[str, Any]:
    """An engine's read-back of link ``i`` (source file's frame of the link) in xval's frame of it.

    With ``(R, p)`` = the link's ``frame_in_source`` (xval's frame in the
    source frame): ``com = R^T (com_src - p)``, ``inertia = R^T I_src R``.
    """
    R_t, p_t = desc.links[i].frame_in_source
    R = np.asarray(R_t, dtype=float)
    p = np.asarray(p_t, dtype=float)
    return {
        "mass": float(got["mass"]),
        "com": R.T @ (np.asarray(got["com"], dtype=float) - p),
        "inertia": R.T @ np.asarray(got["inertia"], dtype=float) @ R,
    }


def term_figures(
    M: np.ndarray, F: np.ndarray, G: np.ndarray, E: np.ndarray, ref: dict[str, np.ndarray]
) -> tuple[dict[str, float], dict[str, int]]:
    """The figure of each of :data:`TERMS` and the state where it is largest (-1: no states).

    ``M`` (K, n, n), ``F`` = bias at ``(q, qd)`` and ``G`` = bias at ``(q, 0)``
    (K, n), ``E`` = (T, U) on the first ``len(E)`` states, all from the engine.
    """
    n_energy = len(E)
    per_state = {
        "M": _rel_rows(M, ref["M"]),
        # C qd is the difference of two queries: its roundoff scales with the larger of them, not with C qd
        # itself (which nearly vanishes at some states), so it is measured against max(|C qd|, |bias|, |G|).
        "C qd": _rel_rows(F - G, ref["Cqd"], ref["Cqd_scale"]),
        "G": _rel_rows(G, ref["G"], ref["G_scale"]),
    }
    scale = np.abs(ref["E"][:n_energy, 0]) + np.abs(ref["E"][:n_energy, 1])
    scale = np.where(scale > 0, scale, 1.0)
    per_state["T"] = np.abs(E[:, 0] - ref["E"][:n_energy, 0]) / scale
    per_state["U"] = np.abs(E[:, 1] - ref["E"][:n_energy, 1]) / scale
    errors: dict[str, float] = {}
    worst: dict[str, int] = {}
    for term in TERMS:
        r = per_state[term]
        if r.size == 0:
            errors[term] = 0.0
            worst[term] = -1
            continue
        r = np.where(np.isnan(r), np.inf, r)  # a NaN from the engine is a failure, not a pass
        worst[term] = int(np.argmax(r))
        errors[term] = float(r[worst[term]])
    return errors, worst


def body_checks(desc: RobotDescription, inertials: dict[str, Any], tol: float) -> tuple[list[BodyCheck], list[dict[str, Any]]]:
    """Each link's read-back against the description, and one entry per quantity off by more than ``tol``."""
    bodies: list[BodyCheck] = []
    off_bodies: list[dict[str, Any]] = []
    for i, link in enumerate(desc.links):
        exp = {"mass": desc.link_mass(i), "com": desc.link_com(i), "inertia": desc.link_inertia(i)}
        if link.name not in inertials:
            got = {"mass": math.nan, "com": np.full(3, math.nan), "inertia": np.full((3, 3), math.nan)}
            b = BodyCheck(link.name, math.inf, math.inf, math.inf, exp, got)
        else:
            got = in_xval_frame(desc, i, inertials[link.name])
            b = BodyCheck(
                link.name,
                mass=_rel_pair(got["mass"], exp["mass"]),
                com=_rel_pair(got["com"], exp["com"]),
                inertia=_rel_pair(got["inertia"], exp["inertia"]),
                expected=exp,
                got={"mass": float(got["mass"]), "com": np.asarray(got["com"]), "inertia": np.asarray(got["inertia"])},
            )
        bodies.append(b)
        for qty in b.off(tol):
            off_bodies.append(
                {"body": link.name, "quantity": qty, "rel": getattr(b, qty), "expected": exp[qty], "got": b.got[qty]}
            )
    return bodies, off_bodies


def verdict(name: str, errors: dict[str, float], off_bodies: list[dict[str, Any]], tol: float) -> tuple[bool, list[str], str]:
    """``(ok, off_terms, verdict)``: ``ok`` when every figure is at most ``tol``; the verdict names what is off."""
    off_terms = [t for t in TERMS if not errors[t] <= tol]
    ok = not off_terms and not off_bodies
    if ok:
        return ok, off_terms, "ok"
    parts = []
    if off_terms:
        parts.append(", ".join(off_terms) + (" is" if len(off_terms) == 1 else " are") + " off")
    if off_bodies:
        by_body: dict[str, list[str]] = {}
        for ob in off_bodies:
            by_body.setdefault(ob["body"], []).append(ob["quantity"])
        parts.append("read-back: " + "; ".join(f"body {b} {', '.join(q)} differs" for b, q in by_body.items()))
    elif off_terms:
        parts.append("read-back matches the description (the difference is in the engine's dynamics or the model's joints)")
    known = engine_spec(name).known_differences
    return ok, off_terms, "off: " + "; ".join(parts) + (f" (known of {name}: {'; '.join(known)})" if known else "")
