"""The plots of a comparison: drawn scenario by scenario, put in one order at the end.

A scenario's own figures (its joint angles, its energy drift when it is
expected to conserve energy, and for the first scenario the 3-D snapshot of
its reference run) need only that scenario's runs: :func:`scenario_figures`
draws them as soon as it ends (:class:`xval.harness.figure_worker.FigureWorker`
does, while the next scenario runs).  :func:`all_figures` then draws the
figures over every scenario and puts everything in the report's order.
:func:`figures` does both in one call; either way the bytes are the same.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from xval.harness import plots

__all__ = ["Figure", "PlotInputs", "ScenarioFigures", "all_figures", "figures", "plotting", "scenario_figures"]

#: One figure: ``(file name, PNG bytes, caption, section)``.
Figure = tuple[str, bytes, str, str]


@dataclass(frozen=True)
class PlotInputs:
    """What the plots take besides the trajectories.

    Attributes
    ----------
    scenarios : tuple of str
        Scenario names in run order; the 3-D snapshot shows the first one's reference run.
    conserve_energy : frozenset of str
        Scenarios expected to conserve energy (they get an energy-drift plot).
    robot : callable
        Returns ``(description, "")``, or ``(None, why)`` when the robot cannot be
        loaded; called only when the snapshot is drawn.
    """

    scenarios: tuple[str, ...]
    conserve_energy: frozenset[str]
    robot: Callable[[], tuple[Any, str]]


@dataclass
class ScenarioFigures:
    """One scenario's own figures (``None``: not drawn) and the notes on what was left out."""

    angles: Figure | None = None
    drift: Figure | None = None
    snapshot: Figure | None = None
    notes: list[str] = field(default_factory=list)


@contextlib.contextmanager
def plotting() -> Iterator[None]:
    """Matplotlib's Agg backend and the report's style; a diverged run's NaN/inf arithmetic is expected, not warned of."""
    import matplotlib

    matplotlib.use("Agg")
    rc = {"font.size": 9, "axes.titlesize": 10, "path.simplify": True, "axes.prop_cycle": matplotlib.rcParamsDefault["axes.prop_cycle"]}
    with matplotlib.rc_context(rc), np.errstate(all="ignore"):
        yield


def scenario_figures(inputs: PlotInputs, scenario: str, runs: Mapping[str, Any]) -> ScenarioFigures:
    """The figures of ``scenario`` that need only its runs (trajectories by simulator); call inside :func:`plotting`."""
    out = ScenarioFigures()
    if runs:
        out.angles = (f"joint_angles_{scenario}.png", plots.png(plots.joint_angles(scenario, dict(runs))), f"{scenario}: first and last joint against time", "time")
        if scenario in inputs.conserve_energy:
            out.drift = (f"energy_drift_{scenario}.png", plots.png(plots.drift(scenario, dict(runs))), f"{scenario}: energy drift H(t) − H(0)", "energy")
    if inputs.scenarios and scenario == inputs.scenarios[0]:
        ref = runs.get("reference")
        if ref is None:
            out.notes.append(f"3-D snapshot skipped: no reference trajectory of {scenario}")
            return out
        desc, why = inputs.robot()
        if desc is None:
            out.notes.append(f"3-D snapshot skipped: {why}")
            return out
        try:
            out.snapshot = (f"snapshot_3d_{scenario}.png", plots.png(plots.snapshot(desc, ref, scenario)), f"3-D snapshot of the reference {scenario} run", "snapshot")
        except Exception as exc:
            out.notes.append(f"3-D snapshot skipped: {type(exc).__name__}: {exc}")
    return out


def all_figures(inputs: PlotInputs, trajs: Mapping[str, Mapping[str, Any]], parts: Mapping[str, ScenarioFigures], notes: list[str]) -> list[Figure]:
    """Every plot in the report's order, from each scenario's :func:`scenario_figures` (``parts``) and the figures over all scenarios.

    ``notes`` gets what was left out and why; call inside :func:`plotting`.
    """
    with_runs = {s: dict(r) for s, r in trajs.items() if r}
    figs: list[Figure] = [parts[s].angles for s in with_runs if parts[s].angles is not None]  # type: ignore[misc]
    if with_runs:
        figs.append(("error_vs_reference.png", plots.png(plots.errors(with_runs)), "max over joints of |q − q_ref| against time", "error"))
        figs.append(("energy_residual.png", plots.png(plots.residuals(with_runs, inputs.robot()[0])), "energy-balance residual |ΔH − W + W_d|", "energy"))
    figs += [parts[s].drift for s in with_runs if parts[s].drift is not None]  # type: ignore[misc]
    first = inputs.scenarios[0] if inputs.scenarios else None
    if first is None or first not in parts:
        notes.append(f"3-D snapshot skipped: no reference trajectory of {first or 'any scenario'}")
    else:
        notes += parts[first].notes
        if parts[first].snapshot is not None:
            figs.append(parts[first].snapshot)  # type: ignore[arg-type]
    return figs


def figures(inputs: PlotInputs, trajs: Mapping[str, Mapping[str, Any]], notes: list[str]) -> list[Figure]:
    """Every plot of a comparison (``notes`` gets what was left out and why); drawing twice gives the same bytes."""
    with plotting():
        parts = {s: scenario_figures(inputs, s, r) for s, r in trajs.items()}
        return all_figures(inputs, trajs, parts, notes)
