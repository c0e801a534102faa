"""The figures of a comparison, as PNG bytes, and the style every figure of xval shares.

The sweeps' and the identification's figures are :mod:`xval.harness.plots_studies`.

Simulator colours, labels and line styles come from the engine registry
(:func:`xval.harness.engines.registry.engine_spec`); xval's own reference is grey
and a lock-step twin ``lockstep-<engine>`` is a lighter tint of its engine's
colour.  Figures use fixed margins and no layout engine, and the PNGs carry
no ``Software`` or date metadata, so drawing twice gives the same bytes.
Titles name what the data are (scenario, joint); nothing here knows a
particular robot, engine or scenario.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from xval.harness.engines.registry import ENGINE_NAMES, engine_spec

DPI = 100
#: At most this many points per plotted line.
MAX_POINTS = 600
#: Samples of the last link's centre-of-mass path in the 3-D snapshot.
PATH_POINTS = 150
#: Fractions of the run at which the 3-D snapshot draws the robot (the motion is fastest early).
SNAPSHOT_FRACTIONS = (0.0, 0.125, 0.25, 0.5, 1.0)
REFERENCE_COLOUR = "#7f7f7f"
OTHER_COLOUR = "#9467bd"


def sim_style(name: str) -> dict[str, Any]:
    """Matplotlib line style of a simulator: registry colour and line style, grey reference, tinted twins."""
    base = name.removeprefix("lockstep-")
    if name == "reference":
        return {"color": REFERENCE_COLOUR, "linestyle": "-", "linewidth": 1.6, "label": "reference (xval)"}
    if base in ENGINE_NAMES:
        spec = engine_spec(base)
        if base != name:  # a lock-step twin: the engine's colour, lighter
            return {"color": _tint(spec.colour, 0.55), "linestyle": "-", "linewidth": 1.0, "label": f"{spec.label} lock-step twin"}
        return {"color": spec.colour, "linestyle": spec.linestyle, "linewidth": 1.4, "label": spec.label}
    return {"color": OTHER_COLOUR, "linestyle": "-", "linewidth": 1.0, "label": name}


def _tint(colour: str, amount: float) -> str:
    """``colour`` (``#rrggbb``) mixed with white by ``amount`` (0: unchanged, 1: white)."""
    rgb = [int(colour[i : i + 2], 16) for i in (1, 3, 5)]
    return "#" + "".join(f"{round(c + (255 - c) * amount):02x}" for c in rgb)


def png(fig: Any) -> bytes:
    """The figure as PNG bytes without metadata."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def new_figure(w: float, h: float, nrows: int = 1, ncols: int = 1, sharex: bool = False, gap: float = 0.9, right: float = 0.2, **kw: Any):
    """A figure of ``w`` x ``h`` inches with fixed margins, ``gap`` inches between rows and ``right`` inches for a legend."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI)
    left, top, bottom = 0.95, 0.35, 0.5
    axis_h = max((h - top - bottom - (nrows - 1) * gap) / nrows, 0.1)
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h, hspace=gap / axis_h, wspace=0.35)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False, **kw)
    return fig, axes.ravel()


def log_axis(ax: Any, which: str = "y") -> None:
    """A log axis with plain ``1e-05`` labels on whole decades and no minor labels (they overlap).

    Call it after plotting: data spanning less than two decades get ticks at
    1, 2 and 5 of each decade (``2e-03``), so the axis is never left with a
    single label.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    axis = ax.yaxis if which == "y" else ax.xaxis
    (ax.set_yscale if which == "y" else ax.set_xscale)("log")
    lo, hi = axis.get_data_interval()
    narrow = bool(np.isfinite([lo, hi]).all() and 0 < lo < hi and math.log10(hi / lo) < 2)
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0) if narrow else (1.0,), numticks=12 if narrow else 7))
    axis.set_minor_locator(NullLocator())
    fmt = (lambda v, _pos: f"{v:.0e}" if v > 0 else "") if narrow else (lambda v, _pos: f"1e{round(math.log10(v)):+03d}" if v > 0 else "")
    axis.set_major_formatter(FuncFormatter(fmt))


def thin(*arrays: np.ndarray) -> list[np.ndarray]:
    """Every k-th sample so that at most :data:`MAX_POINTS` remain (the last one kept)."""
    n = len(arrays[0])
    if n <= MAX_POINTS:
        return list(arrays)
    idx = np.unique(np.r_[np.arange(0, n, math.ceil(n / MAX_POINTS)), n - 1])
    return [a[idx] for a in arrays]


def _positive(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, float).copy()
    y[~(np.isfinite(y) & (y > 0))] = np.nan
    return y


def _finite_range(arrays: list[np.ndarray]) -> tuple[float, float] | None:
    vals = [a[np.isfinite(a)] for a in arrays if a is not None]
    vals = [v for v in vals if v.size]
    return (float(min(v.min() for v in vals)), float(max(v.max() for v in vals))) if vals else None


def _note(ax: Any, text: str, y: float = 0.97, colour: str = "#c62828") -> None:
    ax.text(0.01, y, text, transform=ax.transAxes, ha="left", va="top", fontsize="small", color=colour)


def _limit_linear(ax: Any, arrays: list[np.ndarray], anchor: np.ndarray | None, beyond: float) -> None:
    """Keep the axes within ``beyond`` of the anchor's range, so a diverged run cannot flatten the others."""
    rng = _finite_range(arrays)
    if rng is None:
        return
    a = _finite_range([anchor]) if anchor is not None else None
    a = a or (0.0, 0.0)
    lo, hi = max(rng[0], a[0] - beyond), min(rng[1], a[1] + beyond)
    if lo > rng[0] or hi < rng[1] or any(np.isinf(x).any() for x in arrays):
        pad = 0.05 * max(hi - lo, 1e-12)
        ax.set_ylim(lo - pad, hi + pad)
        _note(ax, "some values beyond the axes (diverged run?)")


def _limit_log(ax: Any, arrays: list[np.ndarray], top: float) -> None:
    rng = _finite_range(arrays)
    if rng is not None and (rng[1] > top or any(np.isinf(a).any() for a in arrays)):
        ax.set_ylim(max(min(rng[0], top / 10), 1e-300) / 2, top)
        _note(ax, "some values beyond the axes (diverged run?)")


def _coincide_note(ax: Any, series: dict[str, np.ndarray]) -> None:
    """Say which lines lie on each other (within 0.2 % of the axis range): they hide each other."""
    rng = _finite_range(list(series.values()))
    if rng is None or len(series) < 2:
        return
    tol = 2e-3 * max(rng[1] - rng[0], 1e-300)
    names, groups = list(series), []
    while names:
        a = names.pop(0)
        same = [b for b in names if series[a].shape == series[b].shape and np.nanmax(np.abs(series[a] - series[b]), initial=0.0) <= tol]
        names = [b for b in names if b not in same]
        if same:
            groups.append([a] + same)
    if groups:
        text = "; ".join(" = ".join(sim_style(s)["label"] for s in g) for g in groups)
        _note(ax, f"lines on top of each other: {text}", y=0.06, colour="#444444")


#: Inches right of the axes kept for the legend (it never covers a curve).
LEGEND_W = 1.9
#: Markers that tell apart lines lying on each other (each drawn at its own offset).
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def _legend(ax: Any, loc: str = "upper left", n: int = 0) -> None:
    """The legend outside the axes, on the right (``loc`` and ``n`` kept for the callers; it is one column)."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", ncol=1, frameon=False, borderaxespad=0.0)


def _marks(sim: str, points: int) -> dict[str, Any]:
    """Sparse markers of simulator ``sim`` (one marker shape each, in every figure), staggered so that lines on top of each other stay visible."""
    order = ("reference", *ENGINE_NAMES)
    base = sim.removeprefix("lockstep-")
    k = order.index(base) if base in order else len(order)
    step = max(points // 8, 1)
    return {"marker": MARKERS[k % len(MARKERS)], "markevery": (k * step // (len(order) + 1), step), "markersize": 4.5, "markerfacecolor": "none"}


# --------------------------------------------------------------------------- comparison runs


def joint_angles(scenario: str, runs: dict[str, Any]):
    """The first and the last joint coordinate of every simulator against time (the paper's Figure 4 for its scenario)."""
    n = next(iter(runs.values())).n
    joints = sorted({0, n - 1})
    fig, axes = new_figure(8.0, 1.0 + 2.0 * len(joints), len(joints), 1, sharex=True, gap=0.15, right=LEGEND_W)
    ref = runs.get("reference")
    for ax, j in zip(axes, joints):
        series = {}
        for sim, tr in runs.items():
            t, q = thin(tr.t, tr.q[:, j])
            ax.plot(t, q, **sim_style(sim), **_marks(sim, len(t)))
            series[sim] = q
        _limit_linear(ax, list(series.values()), ref.q[:, j] if ref is not None else None, beyond=math.pi)
        _coincide_note(ax, series)
        ax.set_ylabel(f"q{j + 1} (rad)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"{scenario}: q1 and q{n} against time")
    axes[-1].set_xlabel("t (s)")
    _legend(axes[0], "upper right", len(runs))
    return fig


def errors(per_scenario: dict[str, dict[str, Any]]):
    """max over joints of |q − q_ref| against time, one panel per scenario, log scale."""
    from xval.harness.metrics import error_series

    fig, axes = new_figure(8.0, 2.6 * len(per_scenario), len(per_scenario), 1, right=LEGEND_W)
    for ax, (scen, runs) in zip(axes, per_scenario.items()):
        ref, series = runs.get("reference"), {}
        for sim, tr in runs.items():
            if ref is not None and sim != "reference":
                t, e = thin(*error_series(tr, ref))
                e = _positive(e)
                if np.isfinite(e).any():
                    ax.plot(t, e, **sim_style(sim), **_marks(sim, len(t)))
                    series[sim] = e
        if series:
            log_axis(ax)
            _limit_log(ax, list(series.values()), top=10.0)
            _legend(ax, "lower right", len(series))
        else:
            ax.text(0.5, 0.5, "no reference or no engine trajectory", transform=ax.transAxes, ha="center", va="center")
        ax.set(title=f"{scen}: max over joints of |q − q_ref|", ylabel="error (rad)", xlabel="t (s)")
        ax.grid(True, which="major", alpha=0.3)
    return fig


def residuals(per_scenario: dict[str, dict[str, Any]], desc: Any = None):
    """The energy-balance residual |ΔH − W + W_d| per control interval, one panel per scenario, log scale.

    ``desc``: the robot description whose joint friction dissipates ``W_d`` (each simulator with the
    Coulomb law :func:`xval.harness.metrics_dissipation.coulomb_eps_of` gives it); None: ``W_d = 0``.
    """
    from xval.harness.metrics import residual_series
    from xval.harness.metrics_dissipation import JointFriction, coulomb_eps_of

    fig, axes = new_figure(8.0, 2.6 * len(per_scenario), len(per_scenario), 1, right=LEGEND_W)
    for ax, (scen, runs) in zip(axes, per_scenario.items()):
        series = []
        for sim, tr in runs.items():
            if len(tr.t) >= 2:
                friction = JointFriction.of_description(desc, coulomb_eps_of(sim)) if desc is not None else None
                t, r = thin(tr.t[1:], _positive(np.abs(residual_series(tr, friction)[0])))
                if np.isfinite(r).any():
                    ax.plot(t, r, **sim_style(sim), **_marks(sim, len(t)))
                    series.append(r)
        if series:
            log_axis(ax)
            _limit_log(ax, series, top=1e3)
            _legend(ax, "lower right", len(series))
        else:
            ax.text(0.5, 0.5, "no trajectory", transform=ax.transAxes, ha="center", va="center")
        ax.set(title=f"{scen}: energy-balance residual |ΔH − W + W_d| per control interval", ylabel="|ΔH − W + W_d| (J)", xlabel="t (s)")
        ax.grid(True, which="major", alpha=0.3)
    return fig


def drift(scenario: str, runs: dict[str, Any]):
    """H(t) − H(0) of every simulator: for a scenario without input it should stay 0."""
    fig, (ax,) = new_figure(8.0, 3.0, right=LEGEND_W)
    series = {}
    for sim, tr in runs.items():
        t, d = thin(tr.t, tr.H - tr.H[0])
        ax.plot(t, d, **sim_style(sim), **_marks(sim, len(t)))
        series[sim] = d
    ref = runs.get("reference")
    h0 = abs(float(ref.H[0])) if ref is not None and np.isfinite(ref.H[0]) else 1.0
    _limit_linear(ax, list(series.values()), np.zeros(1), beyond=max(h0, 1e-3))
    _coincide_note(ax, series)
    ax.set(title=f"{scenario}: energy drift H(t) − H(0) (no input: should stay 0)", ylabel="H − H(0) (J)", xlabel="t (s)")
    ax.grid(True, alpha=0.3)
    _legend(ax, "lower left", len(series))
    return fig


def snapshot(desc: Any, traj: Any, scenario: str):
    """The robot at a few instants of ``traj``, drawn from its link frames and centres of mass, in 3-D.

    Beside it, a top view (x, y) zoomed on the last link, where small motions
    that overlap in the 3-D view are told apart.
    """
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)
    from matplotlib import colormaps

    from xval.symbolic.kinematics import link_poses, numeric_chain

    n = desc.n
    chain = numeric_chain(desc)
    coms = np.array([desc.link_com(i) for i in range(n)])  # link axes, m

    def skeleton(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R, p = link_poses(chain, q)
        return p, p + np.einsum("kiab,ib->kia", R, coms)  # frame origins and centres of mass, (K, n, 3)

    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 5.5), dpi=DPI)
    ax = fig.add_axes((0.0, 0.03, 0.56, 0.88), projection="3d")
    top = fig.add_axes((0.64, 0.42, 0.33, 0.48))
    cmap = colormaps["viridis"]
    styles = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)))
    path_idx = np.unique(np.linspace(0, len(traj.t) - 1, min(len(traj.t), PATH_POINTS)).astype(int))
    _, path = skeleton(traj.q[path_idx, :n])
    ax.plot(*path[:, -1].T, "-", color="#aaaaaa", linewidth=0.8, label=f"path of link {n}'s centre of mass")
    idx = sorted({int(np.argmin(np.abs(traj.t - f * traj.t[-1]))) for f in SNAPSHOT_FRACTIONS})
    origins, centres = skeleton(traj.q[idx, :n])
    pts = [path[:, -1], np.zeros((1, 3))]
    for k, i in enumerate(idx):
        col = cmap(0.9 * k / max(len(idx) - 1, 1))  # dark early, yellow late; each slice its own line style and marker
        o = np.vstack([np.zeros(3), origins[k]])
        ax.plot(*o.T, color=col, linestyle=styles[k % len(styles)], marker=MARKERS[k % len(MARKERS)], linewidth=2.0, markersize=5, label=f"t = {traj.t[i]:.2f} s")
        for j in range(n):
            ax.plot(*np.stack([origins[k, j], centres[k, j]]).T, color=col, linestyle=styles[k % len(styles)], linewidth=1.0)
        ax.scatter(*centres[k].T, color=col, s=12, marker="s")
        last = np.stack([origins[k, -1], centres[k, -1]]) if n < 2 else np.stack([origins[k, -2], origins[k, -1], centres[k, -1]])
        top.plot(last[:, 0], last[:, 1], color=col, linestyle=styles[k % len(styles)], marker=MARKERS[k % len(MARKERS)], linewidth=1.6, markersize=5)
        pts += [o, centres[k]]
    pts_all = np.vstack(pts)
    centre = (pts_all.max(axis=0) + pts_all.min(axis=0)) / 2
    half = max(float((pts_all.max(axis=0) - pts_all.min(axis=0)).max()) / 2, 0.05) * 1.1
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    ax.view_init(elev=22, azim=-60)
    ax.set_title(f"reference {scenario} run: joints (markers), centres of mass (squares)", fontsize=9)
    top.plot(path[:, -1, 0], path[:, -1, 1], "-", color="#aaaaaa", linewidth=0.8)
    top.set_aspect("equal", adjustable="datalim")
    top.set(xlabel="x (m)", ylabel="y (m)", title=f"top view of link {n} (zoomed)")
    top.title.set_fontsize(9)
    top.grid(True, alpha=0.3)
    top.ticklabel_format(useOffset=False)
    h, lab = ax.get_legend_handles_labels()
    fig.legend(h, lab, loc="upper left", bbox_to_anchor=(0.62, 0.27), fontsize="small", frameon=False, ncol=2, title="robot at", title_fontsize="small")
    return fig
