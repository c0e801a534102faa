"""Orders of convergence: the log-log fit of an error against the step, and the band it must fall in.

The band of an integrator follows from its nominal order ``p`` (from the
engine registry) by one rule, :func:`order_band`::

    (p - max(0.3, p / 4),  p + max(0.5, p / 4))

which gives today's bands exactly — ``(0.7, 1.5)`` for the first-order
schemes (semi-implicit Euler, MuJoCo's implicitfast, Drake's implicit Euler
and discrete plant) and ``(3.0, 5.0)`` for RK4 — and ``(1.5, 2.5)`` for a
second-order scheme (Drake's RK2).  The upper side is the wider for low
orders: on the energy drift a fit over pre-asymptotic points steepens more
often than it flattens.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: Fit only on points whose error is above FLOOR_FACTOR x the floor.
FLOOR_FACTOR = 100.0
#: Round-off floor of the energy drift relative to the energy scale |H0| (double precision,
#: a few hundred operations per evaluation, accumulated over the run).
ENERGY_ROUNDOFF_REL = 1e-13
#: Reference accuracy floor for trajectory errors: the reference moves by
#: < 1e-12 rad when its tolerances are tightened tenfold (harness/reference_runs.py).
TRAJ_FLOOR_RAD = 1e-12


def order_band(order: int) -> tuple[float, float]:
    """Accepted range of the fitted order of a scheme of nominal order ``order`` (see the module docstring)."""
    p = float(order)
    return (p - max(0.3, p / 4), p + max(0.5, p / 4))


def energy_floor(reference_drift_J: float | None, H0_J: float | None) -> float:
    """Floor of the energy-drift metric, J: the reference's own drift, or round-off on the energy scale if larger."""
    return max(reference_drift_J or 0.0, ENERGY_ROUNDOFF_REL * max(abs(H0_J or 0.0), 1.0))


def fit_order(h: Any, err: Any, floor: float | None = None, *, factor: float = FLOOR_FACTOR) -> dict[str, Any]:
    """Least-squares slope of log(err) against log(h): the convergence order.

    Fit range: the points with a finite, positive error above
    ``factor * floor`` (the floor is the round-off / reference-error level of
    the metric; below it the error no longer measures the integrator).  At
    least two points are needed; with fewer the order is None.

    Returns ``{"order", "points", "h_min_s", "h_max_s", "floor", "floor_factor", "n_total", "residual_max"}``
    (h in s), plus ``"reason"`` when no order was fitted.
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


def fit_orders(results: Sequence[dict], metric: str, scenario: str, floor: float, nominal: Mapping[str, int]) -> dict[str, dict]:
    """One fit per engine-integrator group of ``scenario``'s cells, judged against the band of its nominal order.

    Parameters
    ----------
    results : sequence of dict
        Cell results (``engine``, ``integrator``, ``scenario``, ``h_s``, ``status`` and the metric).
    metric : str
        The result key fitted, e.g. ``energy_drift_J`` or ``traj_error_rad``.
    floor : float
        The metric's floor (see :func:`fit_order`).
    nominal : mapping of str to int
        Nominal order by ``"<engine>-<integrator>"``; a group without one
        gets no band and is not ok.
    """
    groups: dict[str, list[dict]] = {}
    for r in results:
        if r.get("scenario") == scenario:
            groups.setdefault(f"{r.get('engine')}-{r.get('integrator')}", []).append(r)
    out: dict[str, dict] = {}
    for g, rs in groups.items():
        good = [r for r in rs if r.get("status") == "ok" and r.get(metric) is not None and r.get("h_s") is not None]
        f = fit_order([r["h_s"] for r in good], [r[metric] for r in good], floor)
        f["metric"], f["scenario"] = metric, scenario
        f["excluded"] = [{"substeps": r.get("substeps"), "status": r.get("status"), "error": r.get("error", "")} for r in rs if r not in good]
        order = nominal.get(g)
        band = order_band(order) if order is not None else None
        f["nominal_order"] = order
        f["expected_band"] = list(band) if band else None
        f["ok"] = bool(band and f["order"] is not None and band[0] <= f["order"] <= band[1])
        out[g] = f
    return out
