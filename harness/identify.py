"""Identification of the base parameters from engine data: the derivation checked from the data side.

If the base parameters derived symbolically are right, least squares on any
engine's data recovers exactly the values the derivation computes from the
physical parameters, and fails in the expected way when one is left out.

* dynamic model (eq. 5 of Hoshino & Furuta): ``phi_d(q, qd, qdd) a = tau``
  stacked over every control period; ``qdd`` is paired with the state it was
  computed at (see :func:`harness.excitation.run_excitation`);
* energy model (eq. 1): ``(phi_e(q_k+1, qd_k+1) - phi_e(q_k, qd_k)) a = W_k``
  with ``W_k = tau_k . (q_k+1 - q_k)``, exact because the torque is held over
  the interval.  Viscous friction does not enter the Hamiltonian, so V1 and V2
  are not identifiable from this model (their columns are zero) and are
  reported as null.

Errors are relative, ``(est - true) / |true|``, except for parameters whose
true value is 0 (the friction coefficients), where they are absolute (SI).
``std`` is the regression's own standard deviation, ``sqrt(diag(sigma^2
(Y^T Y)^-1))`` with ``sigma^2 = |r|^2 / (m - p)``.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import write_text
from harness.excitation import DT, DURATION, ExcitationRun, optimize_excitation, run_excitation
from symbolic.errors import UsageError
from symbolic.model import CompiledModel

MODELS = ("dynamic", "energy")
#: Engine settings of the identification runs: (integrator, substeps per control period).
#: DART and Bullet integrate semi-implicit Euler only; their energy error is O(h),
#: so they run 32 engine steps per control period (8 gave a 3.3e-2 energy-model error).
ENGINE_SETTINGS: dict[str, tuple[str | None, int]] = {"mujoco": ("rk4", 8), "dart": (None, 32), "bullet": (None, 32)}
#: Declared tolerances on max |error| over the identifiable base parameters,
#: noise-free, 10 s run.  MEASURED on this machine (x86_64, MuJoCo 3 RK4,
#: dartpy, pybullet), then given a margin:
#:
#: * dynamic model, every engine: measured 1e-14 (each acceleration is paired
#:   with the state and torque it was computed at, so the regression is exact
#:   up to rounding) -> 1e-9;
#: * energy model, MuJoCo RK4 at dt/8: measured 4.8e-12 (RK4's energy error)
#:   -> 1e-9;
#: * energy model, DART and Bullet (semi-implicit Euler at dt/32): measured
#:   8.3e-3 (XXR3; the integrator's O(h) energy error: 3.3e-2 at dt/8)
#:   -> 2e-2.
TOLERANCES: dict[str, dict[str, float]] = {
    "mujoco": {"dynamic": 1e-9, "energy": 1e-9},
    "dart": {"dynamic": 1e-9, "energy": 2e-2},
    "bullet": {"dynamic": 1e-9, "energy": 2e-2},
}
NOISE_REPEATS = 5
DEFAULT_NOISE = (1e-5, 1e-4, 1e-3)


def _printed_zzr2(desc: Any, true_zzr2: float) -> float:
    """ZZR2 by the paper's printed relation: rho l a2^2 in place of rho l a3^2."""
    v = desc.values
    return float(true_zzr2 + (float(v["a2"]) ** 2 - float(v["a3"]) ** 2) * float(v["l"]) * float(v["rho"]))


def _errors(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    out = np.empty_like(est)
    nz = np.abs(true) > 0
    out[nz] = (est[nz] - true[nz]) / np.abs(true[nz])
    out[~nz] = est[~nz] - true[~nz]
    return out


def _lstsq(Y: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Estimate, its std and the residual norm."""
    x, *_ = np.linalg.lstsq(Y, y, rcond=None)
    r = y - Y @ x
    dof = max(Y.shape[0] - Y.shape[1], 1)
    sigma2 = float(r @ r) / dof
    try:
        cov = sigma2 * np.linalg.inv(Y.T @ Y)
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        std = np.full(Y.shape[1], np.nan)
    return x, std, float(np.linalg.norm(r))


def regression(model: CompiledModel, run: ExcitationRun, which: str, *, q_noise: float = 0.0, tau_noise: float = 0.0,
               rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The stacked regressor, the right-hand side and the identifiable columns of one run."""
    Q, QD, U = run.q, run.qd, run.tau
    if q_noise or tau_noise:
        rng = rng or np.random.default_rng(0)
        Q = Q + rng.normal(scale=q_noise, size=Q.shape)
        U = U + rng.normal(scale=tau_noise, size=U.shape) * (np.arange(U.shape[1]) < 2)   # only the actuated joints carry a torque
    if which == "dynamic":
        Y = model.phi_d_many(Q[:-1], QD[:-1], run.qdd).reshape(-1, model.n_base)
        y = U.reshape(-1)
    elif which == "energy":
        P = model.phi_e_many(Q, QD)
        Y = P[1:] - P[:-1]
        y = np.einsum("kj,kj->k", U, Q[1:] - Q[:-1])
    else:
        raise ValueError(which)
    cols = [i for i in range(model.n_base) if np.linalg.norm(Y[:, i]) > 1e-12 * max(np.linalg.norm(Y), 1e-300)]
    return Y, y, cols


def estimate(model: CompiledModel, run: ExcitationRun, which: str, **noise: Any) -> dict[str, Any]:
    """Least squares of one model on one run: estimates, errors, std, residual."""
    Y, y, cols = regression(model, run, which, **noise)
    x, std, res = _lstsq(Y[:, cols], y)
    est = np.full(model.n_base, np.nan)
    sd = np.full(model.n_base, np.nan)
    est[cols], sd[cols] = x, std
    err = _errors(est, model.a)
    names = model.base_names
    left = [names[i] for i in range(model.n_base) if i not in cols]

    def tab(v: np.ndarray) -> dict[str, float | None]:
        return {names[i]: (None if not np.isfinite(v[i]) else float(v[i])) for i in range(model.n_base)}

    return {"estimates": tab(est), "relative_error": tab(err), "std": tab(sd), "residual_norm": res,
            "rhs_norm": float(np.linalg.norm(y)), "rows": int(Y.shape[0]), "condition_number": float(np.linalg.cond(Y[:, cols])),
            "max_abs_error": float(np.nanmax(np.abs(err[cols]))), "not_identifiable": left,
            "error_kind": {n: ("absolute" if model.a[i] == 0 else "relative") for i, n in enumerate(names)}}


def negative_control(model: CompiledModel, desc: Any, run: ExcitationRun, which: str) -> dict[str, Any]:
    """Leave MXR2 out; separately, fix ZZR2 to the paper's printed value and identify the rest."""
    Y, y, cols = regression(model, run, which)
    names = model.base_names
    _, _, r_full = _lstsq(Y[:, cols], y)
    out: dict[str, Any] = {"full_residual_norm": r_full}
    i_mx, i_zz = names.index("MXR2"), names.index("ZZR2")
    # (a) MXR2 left out of the regressor
    keep = [c for c in cols if c != i_mx]
    x, _, r = _lstsq(Y[:, keep], y)
    est = np.full(model.n_base, np.nan)
    est[keep] = x
    err = _errors(est, model.a)
    out["without_MXR2"] = {"residual_norm": r, "residual_ratio": r / max(r_full, 1e-300),
                           "relative_error": {names[c]: float(err[c]) for c in keep}, "max_abs_error": float(np.nanmax(np.abs(err[keep])))}
    # (b) ZZR2 constrained to the printed relation (rho l a2^2 in place of rho l a3^2)
    z = _printed_zzr2(desc, float(model.a[i_zz]))
    keep = [c for c in cols if c != i_zz]
    x, _, r = _lstsq(Y[:, keep], y - Y[:, i_zz] * z)
    est = np.full(model.n_base, np.nan)
    est[keep] = x
    err = _errors(est, model.a)
    out["ZZR2_printed"] = {"ZZR2_printed_value": z, "ZZR2_true_value": float(model.a[i_zz]), "residual_norm": r,
                           "residual_ratio": r / max(r_full, 1e-300),
                           "relative_error": {names[c]: float(err[c]) for c in keep}, "max_abs_error": float(np.nanmax(np.abs(err[keep])))}
    return out


def noise_study(model: CompiledModel, run: ExcitationRun, which: str, levels: tuple[float, ...], repeats: int = NOISE_REPEATS) -> dict[str, Any]:
    """Gaussian noise on q (std = level, rad) and on tau (std = level x rms(tau)); mean and spread of the errors."""
    tau_rms = float(np.sqrt(np.mean(run.tau[:, :2] ** 2)))
    out: dict[str, Any] = {}
    for lev in levels:
        if lev == 0:
            continue
        errs, stds = [], []
        for rep in range(repeats):
            r = estimate(model, run, which, q_noise=lev, tau_noise=lev * tau_rms, rng=np.random.default_rng(1000 + rep))
            errs.append([np.nan if v is None else v for v in r["relative_error"].values()])
            stds.append([np.nan if v is None else v for v in r["std"].values()])
        E, S = np.array(errs, dtype=float), np.array(stds, dtype=float)
        ident = np.isfinite(E).all(axis=0)
        out[f"{lev:g}"] = {
            "q_noise_rad": lev, "tau_noise_Nm": lev * tau_rms,
            "mean_error": {n: _f(np.mean(E[:, i])) for i, n in enumerate(model.base_names)},
            "spread_of_error": {n: _f(np.std(E[:, i])) for i, n in enumerate(model.base_names)},
            "mean_regression_std": {n: _f(np.mean(S[:, i])) for i, n in enumerate(model.base_names)},
            "max_abs_mean_error": _f(np.max(np.abs(np.mean(E[:, ident], axis=0)))),
            "max_spread_of_error": _f(np.max(np.std(E[:, ident], axis=0))),
        }
    return out


def _f(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


def identify(robot: str | Path | None = None, engines: tuple[str, ...] = ("mujoco", "dart", "bullet"), model: str = "both",
             noise: tuple[float, ...] = DEFAULT_NOISE, out: Path | None = None, *, duration: float = DURATION, seed: int = 0,
             max_iter: int = 25) -> dict[str, Any]:
    """Optimise the excitation, run it in each engine, identify, and write ``identification.json`` (and .html)."""
    from symbolic.description import load_description
    from symbolic.model import DEFAULT_ROBOT, load_model

    if model not in (*MODELS, "both"):
        raise UsageError(f"--model must be dynamic, energy or both, got {model!r}")
    for e in engines:
        if e not in ENGINE_SETTINGS:
            raise UsageError(f"unknown engine {e!r}; choose from {', '.join(ENGINE_SETTINGS)}")
    if any((not math.isfinite(x)) or x < 0 for x in noise):
        raise UsageError("noise levels must be finite and >= 0")
    which = MODELS if model == "both" else (model,)
    robot = Path(robot or DEFAULT_ROBOT)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    cm = load_model(robot)
    desc = load_description(robot)
    timings["load_model"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ex = optimize_excitation(cm, seed=seed, max_iter=max_iter, duration=duration)
    timings["trajectory_optimisation"] = time.perf_counter() - t0
    result: dict[str, Any] = {
        "schema": "xval.identification/1", "robot": cm.name, "base_names": cm.base_names,
        "true_values": {n: float(v) for n, v in zip(cm.base_names, cm.a)},
        "derivation": {b["name"]: b["expression"] for b in cm.meta["base_parameters"]},
        "condition_number": {"before": ex.cond_before, "after": ex.cond_after, "of": "proxy regressor (see excitation.proxy)"},
        "excitation": {**ex.as_dict(), "duration_s": duration, "dt_s": DT},
        "tolerances": {e: {m: TOLERANCES[e][m] for m in which} for e in engines},
        "engine_settings": {e: {"integrator": ENGINE_SETTINGS[e][0], "substeps": ENGINE_SETTINGS[e][1]} for e in engines},
        "tolerance_note": "max |error| over identifiable base parameters, no noise (relative; absolute in SI for V1, V2 whose true value is 0); measured on this machine, with margin (see harness/identify.py TOLERANCES)",
        "engines": {}, "negative_control": {}, "noise_study": {}, "timings_s": timings, "unavailable": {},
    }
    runs: dict[str, ExcitationRun] = {}
    from symbolic.errors import EngineUnavailable

    for e in engines:
        integ, sub = ENGINE_SETTINGS[e]
        t0 = time.perf_counter()
        try:
            run = run_excitation(e, desc, cm, ex, duration=duration, substeps=sub, integrator=integ)
        except EngineUnavailable as exc:
            result["unavailable"][e] = str(exc)
            continue
        runs[e] = run
        timings[f"run_{e}"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res: dict[str, Any] = {"engine": run.info, "qdd_source": run.qdd_source,
                               "max_abs_q": np.abs(run.q).max(axis=0).tolist(), "max_abs_qd": np.abs(run.qd).max(axis=0).tolist(),
                               "max_abs_tau": np.abs(run.tau).max(axis=0).tolist()}
        for m in which:
            r = estimate(cm, run, m)
            r["tolerance"] = TOLERANCES[e][m]
            r["within_tolerance"] = bool(r["max_abs_error"] <= TOLERANCES[e][m])
            res[m] = r
        result["engines"][e] = res
        result["negative_control"][e] = {m: negative_control(cm, desc, run, m) for m in which}
        result["noise_study"][e] = {m: noise_study(cm, run, m, tuple(noise)) for m in which}
        timings[f"identify_{e}"] = time.perf_counter() - t0
    if "dynamic" in which and "energy" in which:
        result["agreement"] = {e: _agreement(cm, result["engines"][e]) for e in result["engines"]}
    result["ok"] = all(result["engines"][e][m]["within_tolerance"] for e in result["engines"] for m in which)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "identification.json", json.dumps(result, indent=1, allow_nan=False, default=_json_default))
        write_text(out / "identification.html", html_fragment(cm, result, runs))
    return result


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _agreement(cm: CompiledModel, res: dict[str, Any]) -> dict[str, Any]:
    """Largest relative difference between the dynamic-model and energy-model estimates (inertial parameters)."""
    d = {}
    for i, n in enumerate(cm.base_names):
        a, b = res["dynamic"]["estimates"][n], res["energy"]["estimates"][n]
        if a is None or b is None:
            continue
        d[n] = abs(a - b) / max(abs(cm.a[i]), 1e-300)
    return {"relative_difference": d, "max": max(d.values()) if d else None}


def html_fragment(cm: CompiledModel, result: dict[str, Any], runs: dict[str, ExcitationRun]) -> str:
    """A section for the report: true values, each engine's estimates and errors, and a torque plot."""
    engines = list(result["engines"])
    models = [m for m in MODELS if any(m in result["engines"][e] for e in engines)]
    h = ["<section id=\"identification\">", "<h2>Base-parameter identification</h2>",
         f"<p>Excitation: {result['excitation']['harmonics']}-harmonic Fourier series at {result['excitation']['f0_Hz']:g} Hz on joints 1-2, "
         f"pendulum free; cond of the proxy regressor {result['condition_number']['before']:.3g} &rarr; {result['condition_number']['after']:.3g}. "
         "Errors relative, absolute (SI) for V1, V2 (true value 0).</p>"]
    h.append("<table><tr><th>parameter</th><th>derivation</th><th>true</th>")
    for e in engines:
        for m in models:
            h.append(f"<th>{html.escape(e)} {m}</th><th>error</th>")
    h.append("</tr>")
    for n in cm.base_names:
        h.append(f"<tr><td>{n}</td><td><code>{html.escape(result['derivation'][n])}</code></td><td>{result['true_values'][n]:.6g}</td>")
        for e in engines:
            for m in models:
                r = result["engines"][e][m]
                est, err = r["estimates"][n], r["relative_error"][n]
                h.append("<td>&ndash;</td><td>not in H</td>" if est is None else f"<td>{est:.6g}</td><td>{err:.1e}</td>")
        h.append("</tr>")
    h.append("<tr><td colspan=3>declared tolerance / ok</td>")
    for e in engines:
        for m in models:
            r = result["engines"][e][m]
            h.append(f"<td colspan=2>{r['tolerance']:g} / {'yes' if r['within_tolerance'] else '<b>NO</b>'}</td>")
    h.append("</tr></table>")
    nc = []
    for e in engines:
        for m in models:
            c = result["negative_control"][e][m]
            nc.append(f"{e} {m}: residual x{c['without_MXR2']['residual_ratio']:.3g} without MXR2, x{c['ZZR2_printed']['residual_ratio']:.3g} with the printed ZZR2")
    h.append("<p>Negative control: " + "; ".join(html.escape(s) for s in nc) + ".</p>")
    png = _torque_plot(cm, result, runs)
    if png:
        h.append(f'<img src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}" alt="measured and predicted torque">')
    h.append("</section>")
    return "\n".join(h) + "\n"


def _torque_plot(cm: CompiledModel, result: dict[str, Any], runs: dict[str, ExcitationRun]) -> bytes | None:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return None
    if not runs:
        return None
    e = next(iter(runs))
    run = runs[e]
    if "dynamic" not in result["engines"][e]:
        return None
    a = np.array([result["engines"][e]["dynamic"]["estimates"][n] for n in cm.base_names], dtype=float)
    a = np.nan_to_num(a)
    pred = np.einsum("kij,j->ki", cm.phi_d_many(run.q[:-1], run.qd[:-1], run.qdd), a)
    fig = Figure(figsize=(8, 3.2))
    ax = fig.subplots()
    t = run.t[:-1]
    for j in range(2):
        ax.plot(t, run.tau[:, j], lw=2, alpha=0.5, label=f"measured tau{j + 1} ({e})")
        ax.plot(t, pred[:, j], "--", lw=1, label=f"predicted tau{j + 1}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("N m")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    return buf.getvalue()
