"""The sweep's Monte Carlo check: perturbed inertial parameters, regenerated engine models, the static check on each.

Each sample is a copy of the robot's description with its inertial
parameters scaled by ``U(1 - rel, 1 + rel)`` (a fixed seed), written as TOML
by ``tomli_w``, checked for physical validity (redrawn otherwise), exported
to MJCF and URDF, and statically checked against its own symbolic model in
every engine (:func:`xval.harness.check.run_check`).
"""

from __future__ import annotations

import json
import math
import random
import re
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

#: Draws allowed per sample before giving up on a physically valid one.
MAX_ATTEMPTS = 100


def _uses(name: str, obj: Any) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", json.dumps(obj)) is not None


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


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
        if _is_number(v) and v != 0 and not _uses(k, not_inertial):
            d["parameters"][k] = v * rng.uniform(1 - rel, 1 + rel)

    def f(v: Any) -> Any:
        return v * rng.uniform(1 - rel, 1 + rel) if _is_number(v) and v != 0 else v

    for link in d.get("links", []):
        link["mass"] = f(link["mass"])
        link["com"] = [f(v) for v in link["com"]]
        inertia = link["inertia"]
        if all(_is_number(v) for row in inertia for v in row):
            # Perturb the second-moment matrix S (I = tr(S) 1 - S) rather than I itself:
            # a PSD S keeps the triangle inequality, and a planar body (S_zz = 0) stays planar.
            Im = np.array(inertia, float)
            S = 0.5 * np.trace(Im) * np.eye(3) - Im
            for i in range(3):
                S[i, i] = f(float(S[i, i]))
            for i, j in ((0, 1), (0, 2), (1, 2)):
                S[i, j] = S[j, i] = f(float(S[i, j]))
            In = np.trace(S) * np.eye(3) - S
            link["inertia"] = [[float(In[i, j]) for j in range(3)] for i in range(3)]
    return d


def physically_valid(path: Path) -> str:
    """'' if every link has mass >= 0 and a positive semi-definite inertia obeying the triangle inequality, else why not."""
    from xval.symbolic.description import load_description

    desc = load_description(path)
    for i, link in enumerate(desc.links):
        m = desc.link_mass(i)
        ev = np.linalg.eigvalsh(desc.link_inertia(i))
        if m < 0 or ev.min() < -1e-15:
            return f"{link.name}: mass {m:g}, principal moments {ev}"
        if m > 0 and ev.sum() > 0 and not all(ev[a] + ev[b] >= ev[c] * (1 - 1e-12) for a, b, c in ((0, 1, 2), (0, 2, 1), (1, 2, 0))):
            return f"{link.name}: principal moments {ev} violate the triangle inequality"
    return ""


def make_samples(robot: Path, rel: float, n: int, folder: Path, seed: int = 0) -> list[Path]:
    """Write ``n`` perturbed descriptions (fixed seed) into ``folder/sampleNNN/``; redraw invalid ones."""
    import tomli_w

    data = tomllib.loads(Path(robot).read_text(encoding="utf-8"))
    rng = random.Random(seed)
    out = []
    for k in range(n):
        p = folder / f"sample{k:03d}" / Path(robot).name
        p.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(MAX_ATTEMPTS):
            p.write_text(tomli_w.dumps(perturb_description(data, rel, rng)), encoding="utf-8")
            try:
                if not physically_valid(p):
                    break
            except Exception:  # the loader rejects it (e.g. the triangle inequality): redraw
                continue
        else:
            raise RuntimeError(f"could not draw a physically valid sample {k} in {MAX_ATTEMPTS} attempts")
        out.append(p)
    return out


def _num(v: Any) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def run_sample(job: dict[str, Any]) -> dict[str, Any]:
    """Static check of one perturbed description with regenerated engine models; never raises.

    ``job``: ``{"index", "path", "engines", "n_states"}``.  Returns the
    sample's verdict per engine, its largest relative error and its
    ``[parameters]`` values.
    """
    path = Path(job["path"])
    out: dict[str, Any] = {"sample": job["index"], "path": str(path), "ok": False, "error": ""}
    t0 = time.perf_counter()
    try:
        from xval.harness.check import run_check
        from xval.harness.export import write_mjcf, write_urdf
        from xval.symbolic.description import load_description

        desc = load_description(path)
        mjcf, urdf = path.with_suffix(".xml"), path.with_suffix(".urdf")
        mjcf.write_text(write_mjcf(desc), encoding="utf-8")
        urdf.write_text(write_urdf(desc), encoding="utf-8")
        res = run_check(path, engines=tuple(job["engines"]), n_states=job["n_states"], urdf=urdf, mjcf=mjcf)
        out["ok"] = bool(res.ok)
        out["engines"] = {k: {"ok": r.ok, "available": r.available, "max_rel_error": _num(r.max_error), "verdict": r.verdict} for k, r in res.engines.items()}
        errs = [v["max_rel_error"] for v in out["engines"].values() if v["max_rel_error"] is not None]
        out["max_rel_error"] = max(errs) if errs else None
        table = tomllib.loads(path.read_text(encoding="utf-8")).get("parameters", {})
        out["parameters"] = {k: float(v) for k, v in table.items() if _is_number(v)}
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    out["wall_s"] = time.perf_counter() - t0
    return out


def summarize(samples: list[dict[str, Any]], *, perturb: float, seed: int, states: int, folder: Path) -> dict[str, Any]:
    """The report's ``monte_carlo`` entry: whether all samples agree, and the worst one."""
    worst = max(samples, key=lambda s: (not s.get("ok"), s.get("max_rel_error") or 0.0))
    return {"perturb": perturb, "samples": len(samples), "seed": seed, "states": states, "folder": str(folder), "agree": all(s.get("ok") for s in samples), "worst": worst, "results": samples}
