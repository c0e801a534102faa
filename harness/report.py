"""Render a run folder's ``report.json`` and trajectories as ``report.md`` and ``report.html``.

:func:`render` reads ``<run>/report.json`` and the ``<run>/<scenario>/<sim>.npz``
files written by ``xval compare`` and writes, atomically:

* ``<run>/plots/*.png`` — the paper's Figure 4 (θ1, θ4 of the ``lq`` run), the
  error against the reference (log scale), the energy-balance residual
  ΔH − W (log |·|), the passive energy drift H(t) − H(0) and a 3-D snapshot of
  the arm and pendulum (the paper's Figure 5 stand-in);
* ``<run>/report.md`` — the tables, with the plots linked from ``plots/``;
* ``<run>/report.html`` — the same, self-contained: the plots are embedded as
  base64 ``data:`` URIs and the only style is a small inline ``<style>``.

The output depends only on the run folder's contents (no clock, no host, no
random state; the PNGs carry no ``Software`` or date metadata), so rendering
twice gives byte-identical files.  A simulator without a trajectory (engine
unavailable, run failed before its first sample, a missing or unreadable
``.npz``) is left out of the plots with a note; it never stops the rendering.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import write_bytes

#: Simulator colours, as in the MCAP scene (see ``mcap_README_section.md``).
COLOURS = {"reference": "#7f7f7f", "mujoco": "#ff7f0e", "dart": "#1f77b4", "bullet": "#2ca02c"}
LINESTYLES = {"reference": "-", "mujoco": "--", "dart": "-.", "bullet": ":"}
#: At most this many points per plotted line.
MAX_POINTS = 600
#: Instants (s) of the 3-D snapshot of the reference ``lq`` run.
SNAPSHOT_TIMES = (0.0, 0.25, 0.5, 1.0, 2.0, 5.0)
#: Samples of the rod-tip path drawn in the 3-D snapshot.
TIP_PATH_POINTS = 150
DPI = 100
_PNG_META = {"Software": None}

_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;max-width:1100px;margin:1.5em auto;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em}h2{font-size:1.3em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}h3{font-size:1.1em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .55em;text-align:left;vertical-align:top}
th{background:#f2f2f2}td.num{text-align:right;font-family:ui-monospace,Menlo,Consolas,monospace}
code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.92em}
pre{background:#f6f6f6;padding:.6em;overflow-x:auto}
tr.bad td{background:#fde2e2}
.ok{color:#17803d;font-weight:600}.bad{color:#c62828;font-weight:600}
.note{color:#555;font-style:italic}
img{max-width:100%;height:auto;display:block;margin:.5em 0}
""".strip()


# --------------------------------------------------------------------------- formatting


def _num(v: Any, digits: int = 3) -> str:
    """A compact number: ``—`` for None/NaN, scientific for very small or large."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "✓" if v else "✗"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "—"
        if v == 0.0:
            return "0"
        a = abs(v)
        if a < 1e-3 or a >= 1e5:
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits + 1}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_num(x, digits) for x in v) + "]"
    return str(v)


class _Doc:
    """Builds the Markdown and the HTML text side by side."""

    def __init__(self) -> None:
        self.md: list[str] = []
        self.html: list[str] = []

    # -- blocks
    def heading(self, level: int, text: str, anchor: str | None = None) -> None:
        self.md.append("#" * level + " " + text + "\n")
        aid = f' id="{anchor}"' if anchor else ""
        self.html.append(f"<h{level}{aid}>{html.escape(text)}</h{level}>")

    def para(self, md: str, html_text: str | None = None, cls: str | None = None) -> None:
        self.md.append(md + "\n")
        c = f' class="{cls}"' if cls else ""
        self.html.append(f"<p{c}>{html_text if html_text is not None else _inline_html(md)}</p>")

    def note(self, text: str) -> None:
        self.para(f"*{text}*", html.escape(text), cls="note")

    def status(self, sim: str, status: str, reason: str) -> None:
        """A prominent line for a status other than ok."""
        r = f": {reason}" if reason else ""
        self.md.append(f"> **⚠ {sim}: status `{status}`**{_md_cell(r)}\n")
        self.html.append(f'<p class="bad">⚠ {html.escape(sim)}: status <code>{html.escape(status)}</code>{html.escape(r)}</p>')

    def table(self, header: list[str], rows: list[list[Any]], bad_rows: set[int] | None = None, num_cols: set[int] | None = None) -> None:
        """Rows of cells; a cell is a str or a ``(md, html)`` pair."""
        bad_rows = bad_rows or set()
        num_cols = num_cols or set()
        md = ["| " + " | ".join(_md_cell(h) for h in header) + " |", "|" + "|".join(" ---: " if i in num_cols else " --- " for i in range(len(header))) + "|"]
        h = ["<table>", "<tr>" + "".join(f"<th>{html.escape(x)}</th>" for x in header) + "</tr>"]
        for k, row in enumerate(rows):
            md_cells, html_cells = [], []
            for i, cell in enumerate(row):
                m, t = cell if isinstance(cell, tuple) else (_md_cell(str(cell)), html.escape(str(cell)))
                md_cells.append(m)
                cls = ' class="num"' if i in num_cols else ""
                html_cells.append(f"<td{cls}>{t}</td>")
            md.append("| " + " | ".join(md_cells) + " |")
            tr = ' class="bad"' if k in bad_rows else ""
            h.append(f"<tr{tr}>" + "".join(html_cells) + "</tr>")
        h.append("</table>")
        self.md.append("\n".join(md) + "\n")
        self.html.append("\n".join(h))

    def image(self, name: str, png: bytes, alt: str) -> None:
        self.md.append(f"![{alt}](plots/{name})\n")
        b64 = base64.b64encode(png).decode("ascii")
        self.html.append(f'<img src="data:image/png;base64,{b64}" alt="{html.escape(alt)}">')

    def raw_markdown(self, text: str) -> None:
        self.md.append(text.rstrip() + "\n")
        self.html.append(_markdown_to_html(text))


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _code(text: Any) -> tuple[str, str]:
    s = str(text)
    return (f"`{_md_cell(s)}`" if s else "", f"<code>{html.escape(s)}</code>" if s else "")


def _status_cell(status: str, reason: str = "") -> tuple[str, str]:
    if status == "ok":
        return ("ok", '<span class="ok">ok</span>')
    r = f" — {reason}" if reason else ""
    return (f"**{_md_cell(status)}**{_md_cell(r)}", f'<span class="bad">{html.escape(status)}</span>{html.escape(r)}')


def _agree_cell(ok: Any) -> tuple[str, str]:
    if ok is None:
        return ("—", "—")
    return ("✓", '<span class="ok">✓</span>') if ok else ("**✗**", '<span class="bad">✗</span>')


_INLINE = [
    (re.compile(r"\*\*([^*]+)\*\*"), lambda m: f"<strong>{m.group(1)}</strong>"),
    (re.compile(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])"), lambda m: f"<em>{m.group(1)}</em>"),
]


def _inline_html(text: str) -> str:
    """Inline Markdown (code, bold, italic) to HTML; code spans are not re-processed."""
    parts = re.split(r"(`[^`]+`)", text)
    out = []
    for p in parts:
        if p.startswith("`") and p.endswith("`") and len(p) > 1:
            out.append(f"<code>{html.escape(p[1:-1])}</code>")
        else:
            s = html.escape(p, quote=False)
            for rx, fn in _INLINE:
                s = rx.sub(fn, s)
            out.append(s)
    return "".join(out)


def _markdown_to_html(text: str) -> str:
    """The small Markdown subset of ``mcap_README_section.md``: headings, paragraphs,
    pipe tables, bullet lists (with continuation lines), fenced code, inline code/bold/italic."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        if line.startswith("```"):
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            out.append("<pre><code>" + html.escape("\n".join(lines[i + 1 : j])) + "</code></pre>")
            i = j + 1
            continue
        m = re.match(r"(#{1,6})\s+(.*)", line)
        if m:
            lvl = len(m.group(1))
            out.append(f"<h{lvl}>{_inline_html(m.group(2))}</h{lvl}>")
            i += 1
            continue
        if line.lstrip().startswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(lines[i].strip())
                i += 1
            cells = [[c.strip() for c in re.split(r"(?<!\\)\|", r.strip("|"))] for r in rows]
            body = [r for r in cells[1:] if not all(re.fullmatch(r":?-+:?", c) for c in r if c)]
            h = ["<table>", "<tr>" + "".join(f"<th>{_inline_html(c)}</th>" for c in cells[0]) + "</tr>"]
            h += ["<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in r) + "</tr>" for r in body]
            out.append("\n".join(h + ["</table>"]))
            continue
        if re.match(r"\s*[*-]\s+", line):
            items: list[str] = []
            while i < len(lines) and lines[i].strip():
                m = re.match(r"\s*[*-]\s+(.*)", lines[i])
                if m:
                    items.append(m.group(1))
                elif items:
                    items[-1] += " " + lines[i].strip()
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline_html(t)}</li>" for t in items) + "</ul>")
            continue
        para = []
        while i < len(lines) and lines[i].strip() and not lines[i].startswith(("```", "#", "|")) and not re.match(r"\s*[*-]\s+", lines[i]):
            para.append(lines[i].strip())
            i += 1
        out.append(f"<p>{_inline_html(' '.join(para))}</p>")
    return "\n".join(out)


# --------------------------------------------------------------------------- data


def _load_runs(run_dir: Path, scenario: str, sims: list[str]) -> tuple[dict[str, Any], list[str]]:
    """Trajectories of ``sims`` in ``scenario`` that exist; notes for the others."""
    from harness.run_files import read_npz

    out: dict[str, Any] = {}
    notes: list[str] = []
    for sim in sims:
        path = run_dir / scenario / f"{sim}.npz"
        if not path.exists():
            notes.append(f"{scenario}: no trajectory for {sim} ({path.name} missing)")
            continue
        try:
            traj = read_npz(path)
        except Exception as exc:  # a damaged file is reported, not fatal
            notes.append(f"{scenario}: {path.name} could not be read ({type(exc).__name__}: {exc})")
            continue
        if len(traj.t) == 0:
            notes.append(f"{scenario}: {sim} has an empty trajectory")
            continue
        out[sim] = traj
    return out, notes


def _thin(*arrays: np.ndarray) -> list[np.ndarray]:
    """Every k-th sample so that at most :data:`MAX_POINTS` remain (the last one kept)."""
    n = len(arrays[0])
    if n <= MAX_POINTS:
        return list(arrays)
    idx = np.unique(np.r_[np.arange(0, n, math.ceil(n / MAX_POINTS)), n - 1])
    return [a[idx] for a in arrays]


def _positive(y: np.ndarray) -> np.ndarray:
    """``y`` with non-positive and non-finite values masked (NaN) for a log axis."""
    y = np.asarray(y, float).copy()
    y[~(np.isfinite(y) & (y > 0))] = np.nan
    return y


# --------------------------------------------------------------------------- plots


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata=_PNG_META)
    return buf.getvalue()


def _new_figure(w: float, h: float, nrows: int = 1, ncols: int = 1, sharex: bool = False, margins: dict[str, float] | None = None, **kw):
    """A figure with fixed margins (inches), no layout engine: one draw per figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI)
    m = {"left": 0.95, "right": 0.2, "top": 0.35, "bottom": 0.5, "gap": 0.9}
    m.update(margins or {})
    avail = h - m["top"] - m["bottom"]
    axis_h = max((avail - (nrows - 1) * m["gap"]) / nrows, 0.1)
    fig.subplots_adjust(left=m["left"] / w, right=1 - m["right"] / w, top=1 - m["top"] / h, bottom=m["bottom"] / h, hspace=m["gap"] / axis_h)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False, **kw)
    return fig, axes.ravel()


def _log_y(ax) -> None:
    """A log y axis with plain ``1e-05`` labels on whole decades and no minor ticks.

    The default log ticks are mathtext (``$10^{-5}$``) with minor ticks: parsing
    and laying those out dominated the rendering time.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=7))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"1e{round(math.log10(v)):+03d}" if v > 0 else ""))


def _style(sim: str) -> dict[str, Any]:
    return {"color": COLOURS.get(sim, "#9467bd"), "linestyle": LINESTYLES.get(sim, "-"), "linewidth": 1.4, "label": sim}


def _finite_range(arrays: list[np.ndarray]) -> tuple[float, float] | None:
    vals = [a[np.isfinite(a)] for a in arrays]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    return float(min(v.min() for v in vals)), float(max(v.max() for v in vals))


def _clipped_note(ax) -> None:
    ax.text(0.01, 0.97, "some values beyond the axes (diverged run?)", transform=ax.transAxes, ha="left", va="top", fontsize="small", color="#c62828")


def _limit_linear(ax, arrays: list[np.ndarray], ref: np.ndarray | None, beyond: float) -> None:
    """Keep the axes within ``beyond`` of the reference's range, so a diverged run cannot flatten the others."""
    rng = _finite_range(arrays)
    if rng is None:
        return
    lo, hi = rng
    anchor = _finite_range([ref]) if ref is not None else None
    if anchor is None:
        anchor = (0.0, 0.0)
    clo, chi = max(lo, anchor[0] - beyond), min(hi, anchor[1] + beyond)
    clipped = clo > lo or chi < hi or any(np.isinf(a).any() for a in arrays)
    if clipped:
        pad = 0.05 * max(chi - clo, 1e-12)
        ax.set_ylim(clo - pad, chi + pad)
        _clipped_note(ax)


def _limit_log(ax, arrays: list[np.ndarray], top: float) -> None:
    """Cap a log axis at ``top`` (errors or residuals larger than that mean divergence)."""
    rng = _finite_range(arrays)
    if rng is not None and (rng[1] > top or any(np.isinf(a).any() for a in arrays)):
        ax.set_ylim(max(min(rng[0], top / 10), 1e-300) / 2, top)
        _clipped_note(ax)


def _plot_figure4(runs: dict[str, Any]):
    fig, (a1, a4) = _new_figure(8.0, 5.0, 2, 1, sharex=True)
    n = next(iter(runs.values())).n if runs else 4
    last = n - 1
    series: dict[int, list[np.ndarray]] = {0: [], last: []}
    for sim, tr in runs.items():
        t, q1, qn = _thin(tr.t, tr.q[:, 0], tr.q[:, last])
        a1.plot(t, q1, **_style(sim))
        a4.plot(t, qn, **_style(sim))
        series[0].append(q1)
        series[last].append(qn)
    ref = runs.get("reference")
    for ax, j in ((a1, 0), (a4, last)):
        _limit_linear(ax, series[j], ref.q[:, j] if ref is not None else None, beyond=math.pi)
        ax.grid(True, alpha=0.3)
    a1.set_ylabel("θ1 (rad)")
    a4.set_ylabel(f"θ{n} (rad)")
    a4.set_xlabel("t (s)")
    a1.set_title(f"lq: θ1 and θ{n} against time (the paper's Figure 4)")
    a1.legend(loc="upper right", fontsize="small", ncol=len(runs) or 1)
    return fig


def _plot_errors(per_scenario: dict[str, dict[str, Any]]):
    from harness.metrics import error_series

    names = list(per_scenario)
    fig, axes = _new_figure(8.0, 2.6 * len(names), len(names), 1)
    for ax, scen in zip(axes, names):
        runs = per_scenario[scen]
        ref = runs.get("reference")
        drawn = False
        series: list[np.ndarray] = []
        if ref is not None:
            for sim, tr in runs.items():
                if sim == "reference":
                    continue
                t, e = error_series(tr, ref)
                t, e = _thin(t, _positive(e))
                if np.isfinite(e).any():
                    ax.plot(t, e, **_style(sim))
                    series.append(e)
                    drawn = True
        if not drawn:
            ax.text(0.5, 0.5, "no reference or no engine trajectory", transform=ax.transAxes, ha="center", va="center")
        else:
            _log_y(ax)
            _limit_log(ax, series, top=10.0)
            ax.legend(loc="lower right", fontsize="small", ncol=3)
        ax.set_title(f"{scen}: max over joints of |q − q_ref|")
        ax.set_ylabel("error (rad)")
        ax.set_xlabel("t (s)")
        ax.grid(True, which="major", alpha=0.3)
    return fig


def _plot_residuals(per_scenario: dict[str, dict[str, Any]]):
    from harness.metrics import residual_series

    names = list(per_scenario)
    fig, axes = _new_figure(8.0, 2.6 * len(names), len(names), 1)
    for ax, scen in zip(axes, names):
        drawn = False
        series: list[np.ndarray] = []
        for sim, tr in per_scenario[scen].items():
            if len(tr.t) < 2:
                continue
            r, _ = residual_series(tr)
            t, r = _thin(tr.t[1:], _positive(np.abs(r)))
            if np.isfinite(r).any():
                ax.plot(t, r, **_style(sim))
                series.append(r)
                drawn = True
        if drawn:
            _log_y(ax)
            _limit_log(ax, series, top=1e3)
            ax.legend(loc="lower right", fontsize="small", ncol=4)
        else:
            ax.text(0.5, 0.5, "no trajectory", transform=ax.transAxes, ha="center", va="center")
        ax.set_title(f"{scen}: energy-balance residual |ΔH − W| per control interval")
        ax.set_ylabel("|ΔH − W| (J)")
        ax.set_xlabel("t (s)")
        ax.grid(True, which="major", alpha=0.3)
    return fig


def _plot_drift(runs: dict[str, Any]):
    fig, (ax,) = _new_figure(8.0, 3.0)
    series = []
    for sim, tr in runs.items():
        t, d = _thin(tr.t, tr.H - tr.H[0])
        ax.plot(t, d, **_style(sim))
        series.append(d)
    ref = runs.get("reference")
    h0 = abs(float(ref.H[0])) if ref is not None and np.isfinite(ref.H[0]) else 1.0
    _limit_linear(ax, series, np.zeros(1), beyond=max(h0, 1e-3))
    ax.set_title("passive: energy drift H(t) − H(0) (no input: should stay 0)")
    ax.set_ylabel("H − H(0) (J)")
    ax.set_xlabel("t (s)")
    ax.grid(True, alpha=0.3)
    if runs:
        ax.legend(loc="lower left", fontsize="small", ncol=4)
    return fig


def _plot_snapshot(desc, traj):
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)
    from matplotlib import colormaps

    from symbolic.kinematics import forward_kinematics, numeric_chain, numeric_motions

    n = desc.n
    rod = float(desc.values.get("l", 0.5))
    fig, (ax,) = _new_figure(6.0, 5.5, subplot_kw={"projection": "3d"})
    cmap = colormaps["viridis"]
    dt = float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else 0.0
    times = [s for s in SNAPSHOT_TIMES if s <= traj.t[-1] + dt]
    pts_all = []
    # the path of the rod's tip over the whole run, thin grey; forward_kinematics
    # re-evaluates the D-H constants with sympy (~3 ms a call): build the chain once
    chain = numeric_chain(desc)
    zero = np.zeros(n)
    tips = []
    for i in np.unique(np.linspace(0, len(traj.t) - 1, min(len(traj.t), TIP_PATH_POINTS)).astype(int)):
        R4, p4, _, _ = numeric_motions(chain, traj.q[i, :n], zero)[-1]
        tips.append(p4 + rod * R4[:, 0])
    tips = np.array(tips)
    ax.plot(tips[:, 0], tips[:, 1], tips[:, 2], "-", color="#999999", linewidth=0.8, label="rod tip path")
    pts_all.append(tips)
    ax.plot([0, 0], [0, 0], [-0.1, 0], "-", color="#444444", linewidth=4, label="base (frame 0)")
    for k, ts in enumerate(times):
        i = int(np.argmin(np.abs(traj.t - ts)))
        frames = forward_kinematics(desc, traj.q[i, :n])
        origins = np.array([p for _, p in frames])
        R_last, p_last = frames[-1]
        tip = p_last + rod * R_last[:, 0]
        col = cmap(k / max(len(times) - 1, 1))
        ax.plot(origins[:, 0], origins[:, 1], origins[:, 2], "-o", color=col, linewidth=2.0, markersize=3)
        ax.plot([p_last[0], tip[0]], [p_last[1], tip[1]], [p_last[2], tip[2]], "-", color=col, linewidth=2.5, label=f"t = {traj.t[i]:.2f} s")
        pts_all.append(origins)
        pts_all.append(tip[None, :])
    pts = np.vstack(pts_all + [np.array([[0.0, 0.0, -0.1]])])
    centre = (pts.max(axis=0) + pts.min(axis=0)) / 2
    half = max(float((pts.max(axis=0) - pts.min(axis=0)).max()) / 2, 0.05) * 1.1
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=22, azim=-60)
    ax.set_title("reference lq run: arm and pendulum (Figure 5 stand-in)")
    ax.legend(loc="upper left", fontsize="small")
    return fig


def _load_desc(report: dict[str, Any], run_dir: Path):
    """The robot description named in ``report.json``, or ``(None, why)``."""
    p = (report.get("robot") or {}).get("description")
    if not p:
        return None, "report.json names no robot description"
    candidates = [Path(p)]
    if not Path(p).is_absolute():
        candidates.append(Path(__file__).resolve().parent.parent / p)
    for c in candidates:
        if c.is_file():
            try:
                from symbolic.description import load_description

                return load_description(c), ""
            except Exception as exc:
                return None, f"the robot description {p} could not be loaded ({type(exc).__name__}: {exc})"
    return None, f"the robot description {p} was not found"


# --------------------------------------------------------------------------- sections


def _sim_names(report: dict[str, Any]) -> list[str]:
    engines = report.get("engines") or {}
    order = list((report.get("config") or {}).get("simulators") or [])
    return [s for s in order if s in engines] + [s for s in engines if s not in order]


def _summary(doc: _Doc, report: dict[str, Any], sims: list[str]) -> None:
    engines = report.get("engines") or {}
    doc.heading(2, "Summary", "summary")
    overall = report.get("agrees")
    doc.para(
        f"Overall: **{'agrees' if overall else 'DISAGREES'}** (engines with status unavailable are not counted).",
        f'Overall: <span class="{"ok" if overall else "bad"}">{"agrees" if overall else "DISAGREES"}</span> (engines with status unavailable are not counted).',
    )
    rows = []
    bad = set()
    for k, sim in enumerate(sims):
        e = engines[sim]
        status = e.get("status", "?")
        verdict = e.get("verdict") or {}
        if status != "ok" or not verdict.get("agrees", False):
            bad.add(k)
        ts = e.get("timestep_s")
        rows.append(
            [
                _code(sim),
                _status_cell(status, e.get("reason", "")),
                _agree_cell(verdict.get("agrees")),
                str(verdict.get("summary", "")),
                str(e.get("integrator") or "—"),
                _num(ts) if ts is not None else "adaptive" if sim == "reference" else "—",
                _num(e.get("wall_s")),
            ]
        )
    doc.table(["simulator", "status", "agrees", "verdict", "integrator", "timestep (s)", "wall (s)"], rows, bad_rows=bad, num_cols={5, 6})
    for sim in sims:
        e = engines[sim]
        if e.get("status", "ok") != "ok":
            doc.status(sim, e.get("status", "?"), e.get("reason", ""))


def _paper_check(doc: _Doc, report: dict[str, Any]) -> None:
    doc.heading(2, "Paper check", "paper-check")
    pc = report.get("paper_check") or []
    if not pc:
        doc.note("no paper check in this run")
        return
    doc.para("The base parameters printed in the paper against the ones derived here; differing rows are highlighted.")
    rows, bad = [], set()
    for k, p in enumerate(pc):
        ok = p.get("agrees")
        if not ok:
            bad.add(k)
        name = str(p.get("name", ""))
        rows.append(
            [
                (f"**{_md_cell(name)}**" if not ok else _md_cell(name), html.escape(name)),
                _code(p.get("base", "")),
                _code(p.get("printed", "")),
                _code(p.get("derived", "")),
                ("✓", '<span class="ok">✓</span>') if ok else ("**✗ differs**", '<span class="bad">✗ differs</span>'),
                _code(p.get("difference", "")),
            ]
        )
    doc.table(["relation", "base", "printed", "derived", "agrees", "difference"], rows, bad_rows=bad)


def _model(doc: _Doc, report: dict[str, Any]) -> None:
    robot = report.get("robot") or {}
    doc.heading(2, "Model and controller", "model")
    doc.para(
        f"Robot `{robot.get('name', '?')}`, n = {robot.get('n', '?')}, description `{robot.get('description', '?')}` "
        f"(hash `{str(robot.get('description_hash', ''))[:16]}…`), {robot.get('n_base', '?')} base parameters "
        f"({robot.get('n_base_inertial', '?')} inertial), backend `{robot.get('backend', '?')}`."
    )
    doc.heading(3, "Base parameters")
    bp = robot.get("base_parameters") or []
    doc.table(["name", "expression", "value"], [[_code(p.get("name", "")), _code(p.get("expression", "")), _num(p.get("value"), 6)] for p in bp], num_cols={2})
    ctrl = report.get("controller") or {}
    doc.heading(3, "Controller")
    if not ctrl:
        doc.note("no controller in this run")
        return
    doc.para(
        f"{ctrl.get('kind', 'controller')}, dt = {_num(ctrl.get('dt'))} s, actuated joints {[a + 1 for a in ctrl.get('actuated', [])]}; "
        f"Q = diag{_num(ctrl.get('Q'))}, R = diag{_num(ctrl.get('R'))}; operating point op = {_num(ctrl.get('op'))}."
    )
    F = ctrl.get("F") or []
    if F:
        nx = len(F[0])
        nq = nx // 2
        head = ["u"] + [f"q{i + 1}" for i in range(nq)] + [f"qd{i + 1}" for i in range(nx - nq)]
        act = ctrl.get("actuated") or list(range(len(F)))
        rows = [[f"u{(act[k] if k < len(act) else k) + 1}"] + [_num(float(v), 4) for v in row] for k, row in enumerate(F)]
        doc.para("Feedback u = −F (x − op):")
        doc.table(head, rows, num_cols=set(range(1, nx + 1)))
    poles = ctrl.get("closed_loop_poles") or []
    if poles:
        mods = [math.hypot(float(p[0]), float(p[1])) if isinstance(p, (list, tuple)) else abs(float(p)) for p in poles]
        mx = ctrl.get("max_pole_modulus", max(mods))
        doc.para(
            f"Closed-loop pole moduli |z| (discrete, stable when < 1): {', '.join(f'{m:.4f}' for m in sorted(mods, reverse=True))}; max {mx:.6f}."
        )


def _scenario_tables(doc: _Doc, report: dict[str, Any], sims: list[str], scen: str) -> None:
    engines = report.get("engines") or {}
    n = int((report.get("robot") or {}).get("n") or 4)
    sc = ((report.get("config") or {}).get("scenarios") or {}).get(scen, {})
    if sc.get("description"):
        doc.para(_md_cell(sc["description"]) + ".")
    header = ["simulator", "status"] + [f"max |q{i + 1} err| (rad)" for i in range(n)] + [
        "first > tol (s)",
        "lock-step gap (rad)",
        "|ΔH−W| max (J)",
        "Σ(ΔH−W) (J)",
        "max |H−H0| (J)",
        "own-energy gap (J)",
        "final |x−op| (rad)",
        "effort Δ",
        "wall (s)",
    ]
    rows, bad = [], set()
    for k, sim in enumerate(sims):
        m = (engines[sim].get("scenarios") or {}).get(scen)
        if m is None:
            rows.append([_code(sim), _status_cell(engines[sim].get("status", "?"), engines[sim].get("reason", ""))] + ["—"] * (len(header) - 2))
            bad.add(k)
            continue
        tr = m.get("trajectory") or {}
        en = m.get("energy") or {}
        qmax = tr.get("q_max") or [None] * n
        status = m.get("status", "?")
        if status != "ok":
            bad.add(k)
        reason = m.get("reason", "")
        if m.get("diverged_at_s") is not None:
            reason = f"{reason} (at {m['diverged_at_s']:.3f} s)".strip()
        rows.append(
            [_code(sim), _status_cell(status, reason)]
            + [_num(v) for v in qmax]
            + [
                _num(tr.get("first_exceed_s")),
                _num(m.get("lockstep_gap_rad")),
                _num(en.get("balance_residual_max_J")),
                _num(en.get("balance_residual_cumulative_J")),
                _num(en.get("drift_max_J")),
                _num((m.get("model_energy") or {}).get("max_abs_J")),
                _num(m.get("final_error_from_op_rad")),
                _num(m.get("control_effort_difference")),
                _num(m.get("wall_s")),
            ]
        )
    doc.table(header, rows, bad_rows=bad, num_cols=set(range(2, len(header))))
    tol = report.get("tolerances") or {}
    doc.para(
        f"Errors are against the reference at the control instants (integration error; tolerance for “first > tol” {_num(tol.get('trajectory_exceed_rad'))} rad). "
        f"The lock-step gap is the engine against the symbolic model stepped with the engine's own scheme (tolerance {_num(tol.get('lockstep_gap_rad'))} rad); "
        f"the own-energy gap is the engine's T + U against the symbolic H on the same states (tolerance {_num(tol.get('engine_energy_J'))} J). "
        "“effort Δ” is ∫|u|² dt minus the reference's."
    )


def _static(doc: _Doc, report: dict[str, Any], sims: list[str]) -> None:
    doc.heading(2, "Static check", "static-check")
    st = report.get("static_check") or {}
    per = dict(st.get("engines") or {})
    for sim in sims:
        sc = (report.get("engines") or {}).get(sim, {}).get("static_check")
        if sc and sim not in per:
            per[sim] = sc
    if not per:
        doc.note("no static check in this run")
        return
    doc.para(
        f"M(q), C(q, qd) qd, G(q), T and U of each engine against the symbolic model on {st.get('n_states', '?')} random states "
        f"(seed {st.get('seed', '?')}, tolerance {_num(st.get('tol'))}); the largest error of each term."
    )
    terms: list[str] = []
    for v in per.values():
        for t in (v or {}).get("errors") or {}:
            if t not in terms:
                terms.append(t)
    rows, bad = [], set()
    for k, (sim, v) in enumerate(per.items()):
        v = v or {}
        errs = v.get("errors") or {}
        verdict = v.get("verdict") or ("ok" if v.get("ok") else "unavailable" if not v.get("available", True) else "failed")
        reason = v.get("reason") or ""
        if v.get("install"):
            reason = f"{reason} (install: {v['install']})".strip()
        if verdict != "ok":
            bad.add(k)
        off = ", ".join(str(x) for x in (v.get("off_terms") or []) + [b.get("body", b) if isinstance(b, dict) else b for b in (v.get("off_bodies") or [])])
        rows.append([_code(sim), _status_cell(str(verdict), reason)] + [_num(errs.get(t)) for t in terms] + [off or "—"])
    doc.table(["engine", "verdict"] + [f"max err {t}" for t in terms] + ["off terms / bodies"], rows, bad_rows=bad, num_cols=set(range(2, 2 + len(terms))))
    for note in st.get("notes") or []:
        doc.note(str(note))


def _settings(doc: _Doc, report: dict[str, Any], sims: list[str]) -> None:
    doc.heading(2, "Engine settings", "settings")
    doc.para("Every setting that differs from the engine's default, and why.")
    engines = report.get("engines") or {}
    rows = []
    for sim in sims:
        settings = engines[sim].get("settings") or {}
        for name, s in settings.items():
            if not isinstance(s, dict):
                rows.append([_code(sim), _code(name), _code(json.dumps(s)), "—", ""])
                continue
            if "default" in s and s.get("value") == s.get("default"):
                continue
            rows.append([_code(sim), _code(name), _code(json.dumps(s.get("value"), ensure_ascii=False)), _code(json.dumps(s.get("default"), ensure_ascii=False)), str(s.get("why", ""))])
    if rows:
        doc.table(["simulator", "setting", "value", "default", "why"], rows)
    else:
        doc.note("no non-default settings recorded")
    cfg = report.get("config") or {}
    ref = cfg.get("reference") or {}
    doc.para(
        f"Control period {_num(cfg.get('dt_s'))} s, {cfg.get('substeps', '?')} engine steps per period (engine timestep {_num(cfg.get('engine_timestep_s'))} s), "
        f"MuJoCo integrator `{cfg.get('mujoco_integrator', '?')}`; reference {ref.get('integrator', '?')} rtol {_num(ref.get('rtol'))}, atol {_num(ref.get('atol'))}."
    )


def _versions(doc: _Doc, report: dict[str, Any]) -> None:
    doc.heading(2, "Versions", "versions")
    v = report.get("versions") or {}
    doc.table(["package", "version"], [[k, str(x)] for k, x in v.items()])
    doc.para(f"Report schema {report.get('schema_version', '?')}, xval {report.get('xval_version', '?')}.")


# --------------------------------------------------------------------------- render


def render(run_dir: Path) -> list[Path]:
    """Write ``report.md``, ``report.html`` and ``plots/*.png`` for the run folder ``run_dir``.

    Parameters
    ----------
    run_dir : pathlib.Path
        A folder written by ``xval compare`` (it must hold ``report.json``).

    Returns
    -------
    list of pathlib.Path
        ``report.md``, ``report.html`` and the PNG files, in that order.
    """
    import matplotlib

    matplotlib.use("Agg")

    run_dir = Path(run_dir)
    report = json.loads((run_dir / "report.json").read_text(encoding="utf-8"))
    sims = _sim_names(report)
    scenarios = list(((report.get("config") or {}).get("scenarios") or {}).keys())
    if not scenarios:
        scenarios = sorted({s for e in (report.get("engines") or {}).values() for s in (e.get("scenarios") or {})})

    trajs: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    for scen in scenarios:
        trajs[scen], n = _load_runs(run_dir, scen, sims)
        notes += n

    pngs: list[tuple[str, bytes, str, str]] = []  # (file, bytes, alt, section)
    rc = {"font.size": 9, "axes.titlesize": 10, "path.simplify": True, "axes.prop_cycle": matplotlib.rcParamsDefault["axes.prop_cycle"]}
    # a diverged run holds NaN/inf: its arithmetic is expected, not worth a warning
    with matplotlib.rc_context(rc), np.errstate(all="ignore"):
        if trajs.get("lq"):
            pngs.append(("figure4_lq_theta1_theta4.png", _png(_plot_figure4(trajs["lq"])), "lq: θ1 and θ4 against time (Figure 4)", "time"))
        err_scen = {s: trajs[s] for s in ("lq", "passive") if trajs.get(s)}
        if err_scen:
            pngs.append(("error_vs_reference.png", _png(_plot_errors(err_scen)), "max |q − q_ref| against time", "error"))
            pngs.append(("energy_residual.png", _png(_plot_residuals(err_scen)), "energy-balance residual |ΔH − W|", "energy"))
        if trajs.get("passive"):
            pngs.append(("passive_energy_drift.png", _png(_plot_drift(trajs["passive"])), "passive energy drift H(t) − H(0)", "energy"))
        ref_lq = trajs.get("lq", {}).get("reference")
        if ref_lq is not None:
            desc, why = _load_desc(report, run_dir)
            if desc is not None:
                try:
                    pngs.append(("pendulum_3d_lq.png", _png(_plot_snapshot(desc, ref_lq)), "3-D snapshot of the reference lq run (Figure 5 stand-in)", "snapshot"))
                except Exception as exc:
                    notes.append(f"3-D snapshot skipped: {type(exc).__name__}: {exc}")
            else:
                notes.append(f"3-D snapshot skipped: {why}")
        else:
            notes.append("3-D snapshot skipped: no reference trajectory of lq")

    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    written_png = [write_bytes(plots / name, data) for name, data, _, _ in pngs]

    robot = report.get("robot") or {}
    doc = _Doc()
    doc.heading(1, f"xval comparison — {robot.get('name', 'robot')}")
    doc.para(f"Simulators: {', '.join(sims)}; scenarios: {', '.join(scenarios)}.")
    _summary(doc, report, sims)
    _paper_check(doc, report)
    _model(doc, report)

    doc.heading(2, "Scenarios", "scenarios")
    for scen in scenarios:
        doc.heading(3, scen)
        _scenario_tables(doc, report, sims, scen)

    doc.heading(2, "Plots", "plots")
    for section, title in (("time", "Joint angles"), ("error", "Error against the reference"), ("energy", "Energy"), ("snapshot", "3-D snapshot")):
        items = [p for p in pngs if p[3] == section]
        if not items:
            continue
        doc.heading(3, title)
        for name, data, alt, _ in items:
            doc.image(name, data, alt)
    if notes:
        doc.heading(3, "Notes")
        for nt in notes:
            doc.note(nt)

    _static(doc, report, sims)
    ident = run_dir / "identification.html"
    if ident.is_file():  # written by `xval identify --out <this run>`
        doc.md.append("## Base-parameter identification\n\nSee `identification.html` and `identification.json` in this folder.\n")
        doc.html.append(ident.read_text(encoding="utf-8"))
    _settings(doc, report, sims)
    _versions(doc, report)

    foxglove = Path(__file__).with_name("mcap_README_section.md")
    if foxglove.is_file():
        text = foxglove.read_text(encoding="utf-8")
        if not text.lstrip().startswith("#"):
            doc.heading(2, "Open in Foxglove", "foxglove")
        doc.raw_markdown(text)

    md = "\n".join(doc.md)
    title = html.escape(f"xval comparison — {robot.get('name', 'robot')}")
    page = (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{title}</title>\n<style>\n{_STYLE}\n</style>\n</head>\n<body>\n" + "\n".join(doc.html) + "\n</body>\n</html>\n"
    )
    out_md = write_bytes(run_dir / "report.md", md.encode("utf-8"))
    out_html = write_bytes(run_dir / "report.html", page.encode("utf-8"))
    return [out_md, out_html, *written_png]
