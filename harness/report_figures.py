"""The plots of a comparison as a list of drawing tasks, each drawn as soon as its runs exist.

A scenario's own figures (its joint angles, its energy drift when it is
expected to conserve energy, and for the first scenario the 3-D snapshot of
its reference run) need only that scenario's runs (:func:`scenario_tasks`);
the error and energy-residual figures need every scenario's
(:func:`overall_tasks`).  :func:`draw` draws one task; :func:`in_order` puts
the drawn figures in the report's order.  The tasks are independent, so
:class:`xval.harness.figure_worker.FigureWorker` shares them between workers
and draws a scenario's while the next one runs; :func:`figures` draws them
all here.  Either way the bytes are the same.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from xval.harness import plots

__all__ = ["Drawn", "Figure", "PlotInputs", "Task", "all_tasks", "draw", "figures", "in_order", "overall_tasks", "plotting", "scenario_tasks"]

#: One figure: ``(file name, PNG bytes, caption, section)``.
Figure = tuple[str, bytes, str, str]

#: One drawing task: ``(kind, scenario)``; kind ``angles``, ``drift``, ``snapshot``, ``errors`` or ``residuals``
#: (the last two over every scenario, with scenario ``""``).
Task = tuple[str, str]

#: A drawn task: its figure (``None``: left out) and the notes on what was left out and why.
Drawn = tuple[Figure | None, list[str]]

#: The report's order of the kinds (the snapshot, of the first scenario only, last).
ORDER = ("angles", "errors", "residuals", "drift", "snapshot")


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


@contextlib.contextmanager
def plotting() -> Iterator[None]:
    """Matplotlib's Agg backend and the report's style; a diverged run's NaN/inf arithmetic is expected, not warned of."""
    import matplotlib

    matplotlib.use("Agg")
    rc = {"font.size": 9, "axes.titlesize": 10, "path.simplify": True, "axes.prop_cycle": matplotlib.rcParamsDefault["axes.prop_cycle"]}
    with matplotlib.rc_context(rc), np.errstate(all="ignore"):
        yield


def scenario_tasks(inputs: PlotInputs, scenario: str, runs: Mapping[str, Any]) -> list[Task]:
    """The tasks that need only ``scenario``'s runs (its trajectories by simulator)."""
    tasks: list[Task] = []
    if runs:
        tasks.append(("angles", scenario))
        if scenario in inputs.conserve_energy:
            tasks.append(("drift", scenario))
    if inputs.scenarios and scenario == inputs.scenarios[0]:
        tasks.append(("snapshot", scenario))
    return tasks


def overall_tasks(trajs: Mapping[str, Mapping[str, Any]]) -> list[Task]:
    """The tasks over every scenario's runs (none when no scenario has a run)."""
    return [("errors", ""), ("residuals", "")] if any(trajs.values()) else []


def all_tasks(inputs: PlotInputs, trajs: Mapping[str, Mapping[str, Any]]) -> list[Task]:
    """Every task of a comparison: each scenario's in run order, then those over every scenario."""
    return [t for s, runs in trajs.items() for t in scenario_tasks(inputs, s, runs)] + overall_tasks(trajs)


def draw(inputs: PlotInputs, task: Task, trajs: Mapping[str, Mapping[str, Any]]) -> Drawn:
    """Draw one task from the trajectories (by scenario, then simulator); call inside :func:`plotting`."""
    kind, scen = task
    if kind == "angles":
        return (f"joint_angles_{scen}.png", plots.png(plots.joint_angles(scen, dict(trajs[scen]))), f"{scen}: first and last joint against time", "time"), []
    if kind == "drift":
        return (f"energy_drift_{scen}.png", plots.png(plots.drift(scen, dict(trajs[scen]))), f"{scen}: energy drift H(t) − H(0)", "energy"), []
    with_runs = {s: dict(r) for s, r in trajs.items() if r}
    if kind == "errors":
        return ("error_vs_reference.png", plots.png(plots.errors(with_runs)), "max over joints of |q − q_ref| against time", "error"), []
    if kind == "residuals":
        return ("energy_residual.png", plots.png(plots.residuals(with_runs, inputs.robot()[0])), "energy-balance residual |ΔH − W + W_d|", "energy"), []
    if kind != "snapshot":
        raise ValueError(f"unknown figure task {task!r}")
    ref = trajs.get(scen, {}).get("reference")
    if ref is None:
        return None, [f"3-D snapshot skipped: no reference trajectory of {scen}"]
    desc, why = inputs.robot()
    if desc is None:
        return None, [f"3-D snapshot skipped: {why}"]
    try:
        return (f"snapshot_3d_{scen}.png", plots.png(plots.snapshot(desc, ref, scen)), f"3-D snapshot of the reference {scen} run", "snapshot"), []
    except Exception as exc:
        return None, [f"3-D snapshot skipped: {type(exc).__name__}: {exc}"]


def in_order(inputs: PlotInputs, trajs: Mapping[str, Mapping[str, Any]], drawn: Mapping[Task, Drawn], notes: list[str]) -> list[Figure]:
    """The drawn figures in the report's order; ``notes`` gets the tasks' notes (and a snapshot left out for want of a scenario)."""
    if not inputs.scenarios or inputs.scenarios[0] not in trajs:
        first = inputs.scenarios[0] if inputs.scenarios else None
        notes.append(f"3-D snapshot skipped: no reference trajectory of {first or 'any scenario'}")
    order = {kind: i for i, kind in enumerate(ORDER)}
    scen_index = {s: i for i, s in enumerate(trajs)}
    figs: list[Figure] = []
    for task in sorted(drawn, key=lambda t: (order[t[0]], scen_index.get(t[1], -1))):
        fig, task_notes = drawn[task]
        notes += task_notes
        if fig is not None:
            figs.append(fig)
    return figs


def figures(inputs: PlotInputs, trajs: Mapping[str, Mapping[str, Any]], notes: list[str]) -> list[Figure]:
    """Every plot of a comparison (``notes`` gets what was left out and why); drawing twice gives the same bytes."""
    with plotting():
        drawn = {t: draw(inputs, t, trajs) for t in all_tasks(inputs, trajs)}
    return in_order(inputs, trajs, drawn, notes)
