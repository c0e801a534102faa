"""The figures of the studies: the sweeps' error against step and cost, the identification's torque fit.

Drawn in the style of :mod:`xval.harness.plots` (the simulators' colours, fixed margins, no metadata).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from xval.harness.plots import log_axis, new_figure, sim_style, thin


# --------------------------------------------------------------------------- sweeps


def _group_styles(cells: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Style of each ``engine-integrator`` sweep group: the engine's colour, one line style per integrator."""
    styles = ("-", "--", ":", "-.")
    integrators = sorted({r["integrator"] for r in cells})
    pairs = sorted({(r["engine"], r["integrator"]) for r in cells})
    return {f"{e}-{i}": {"color": sim_style(e)["color"], "linestyle": styles[integrators.index(i) % len(styles)], "marker": "o", "markersize": 3.5} for e, i in pairs}


def sweep_error_vs_h(panels: list[tuple[str, str, str]], cells: list[dict[str, Any]], orders: dict[tuple[str, str], dict[str, Any]], threshold: float | None):
    """Error against the engine step h, one panel per ``(scenario, metric, axis label)``, log-log.

    ``orders[(scenario, group)]`` holds the fitted order shown in the legend;
    ``threshold`` (the first panel's fit threshold) is drawn as a dotted line.
    """
    style = _group_styles(cells)
    groups = sorted(style)
    fig, axes = new_figure(5.2 * len(panels), 5.4, 1, len(panels))
    fig.subplots_adjust(bottom=1.5 / 5.4)  # room for the legend under the axes
    for k, (ax, (scen, metric, label)) in enumerate(zip(axes, panels)):
        for g in groups:
            rs = sorted((r for r in cells if r["scenario"] == scen and f"{r['engine']}-{r['integrator']}" == g and r.get("status") == "ok" and r.get(metric)), key=lambda r: r["h_s"])
            if rs:
                o = orders.get((scen, g)) or {}
                lab = g + (f" (order {o['order']:.2f})" if o.get("order") is not None else "")
                ax.plot([r["h_s"] for r in rs], [r[metric] for r in rs], label=lab, **style[g])
        if k == 0 and threshold is not None:
            ax.axhline(threshold, color="grey", ls=":", lw=1, label="fit threshold")
        log_axis(ax, "x")
        log_axis(ax, "y")
        ax.set(xlabel="engine step h (s)", ylabel=label, title=f"{scen}: {label} against h")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    return fig


def sweep_pareto(scenarios: list[str], cells: list[dict[str, Any]]):
    """Trajectory error against wall time per simulated second, with the Pareto front, one panel per scenario."""
    style = _group_styles(cells)
    groups = sorted(style)
    fig, axes = new_figure(5.2 * len(scenarios), 5.4, 1, len(scenarios))
    fig.subplots_adjust(bottom=1.5 / 5.4)  # room for the legend under the axes
    for ax, s in zip(axes, scenarios):
        pts = []
        for g in groups:
            rs = sorted((r for r in cells if r["scenario"] == s and f"{r['engine']}-{r['integrator']}" == g and r.get("status") == "ok" and r.get("traj_error_rad") and r.get("wall_per_sim_s")), key=lambda r: r["wall_per_sim_s"])
            if rs:
                ax.plot([r["wall_per_sim_s"] for r in rs], [r["traj_error_rad"] for r in rs], label=g, **style[g])
                pts += [(r["wall_per_sim_s"], r["traj_error_rad"]) for r in rs]
        front, best = [], math.inf
        for w, e in sorted(pts):
            if e < best:
                front.append((w, e))
                best = e
        if front:
            ax.plot(*zip(*front), "k--", lw=1, label="Pareto front")
        log_axis(ax, "x")
        log_axis(ax, "y")
        ax.set(xlabel="wall time per simulated second (s/s)", ylabel="max |q − q_ref| (rad)", title=f"{s}: accuracy against cost")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    return fig


# --------------------------------------------------------------------------- identification


def torque_fit(t: np.ndarray, measured: np.ndarray, predicted: np.ndarray, engine: str, joints: list[int]):
    """Measured joint torques of ``engine`` against those predicted by the identified parameters (N m)."""
    fig, (ax,) = new_figure(8.0, 4.0)
    fig.subplots_adjust(bottom=1.15 / 4.0)  # room for the legend under the axes
    colours = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
    for k, j in enumerate(joints):
        c = colours[k % len(colours)]
        ax.plot(*thin(t, measured[:, j]), color=c, lw=2.2, alpha=0.45, label=f"measured tau{j + 1} ({sim_style(engine)['label']})")
        ax.plot(*thin(t, predicted[:, j]), color=c, ls="--", lw=1.0, label=f"predicted tau{j + 1}")
    ax.set(xlabel="t (s)", ylabel="N m", title="identified model: measured and predicted torque")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    return fig
