"""The figure workers draw the bytes the report draws in-process, however the tasks are shared and whatever dies."""

from __future__ import annotations

import os
import signal

import pytest

from xval.harness.bundle import load_bundle
from xval.harness.compare import CompareOptions, run_compare
from xval.harness.figure_worker import FigureWorker
from xval.harness.report import _load_runs, plot_inputs
from xval.harness.report_figures import PlotInputs, figures, overall_tasks, scenario_tasks
from xval.harness.report_schema import Report
from xval.symbolic.model import DEFAULT_ROBOT


@pytest.fixture(scope="module")
def runs(tmp_path_factory, xval_cache_dir):
    """One short comparison (no MCAP, no render): its trajectories by scenario and its plot inputs."""
    out = tmp_path_factory.mktemp("figures") / "run"
    run_compare(CompareOptions(out=out, simulators=("reference", "mujoco", "pinocchio"), mcap=False, render=False, static_states=0, duration=0.6))
    report = Report.from_json((out / "report.json").read_text(), "report.json")
    trajs, notes = {}, []
    for s in report.scenario_names:
        trajs[s], n = _load_runs(out, s, report.simulators)
        notes += n
    return plot_inputs(report, out), trajs, notes


def _expected(inputs: PlotInputs, trajs, notes):
    n = list(notes)
    return figures(inputs, trajs, n), n


def _through_workers(inputs: PlotInputs, trajs, notes, workers: int, kill: int | None = None):
    desc = load_bundle(DEFAULT_ROBOT).description
    fw = FigureWorker(desc, workers=workers)
    try:
        if kill is not None:  # a worker dies (a native crash) before it draws anything: its tasks are drawn in the caller
            os.kill(fw._jobs[kill][0]._proc.pid, signal.SIGKILL)
        for s, runs in trajs.items():
            fw.add(inputs.scenarios, inputs.conserve_energy, s, runs, notes if s == next(iter(trajs)) else [])
        fw.close(inputs.scenarios, inputs.conserve_energy)
        return fw.result()
    finally:
        fw.cancel()


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_shared_tasks_give_the_same_bytes(runs, workers):
    inputs, trajs, notes = runs
    want_figs, want_notes = _expected(inputs, trajs, notes)
    got_figs, got_notes = _through_workers(inputs, trajs, notes, workers)
    assert [f[0] for f in got_figs] == [f[0] for f in want_figs]
    assert got_figs == want_figs
    assert got_notes == want_notes


def test_every_figure_kind_is_drawn(runs):
    inputs, trajs, _ = runs
    tasks = [t for s, r in trajs.items() for t in scenario_tasks(inputs, s, r)] + overall_tasks(trajs)
    kinds = {k for k, _ in tasks}
    assert kinds == {"angles", "drift", "snapshot", "errors", "residuals"}  # the default bundle: a passive run conserves energy
    names = [f[0] for f in _through_workers(inputs, trajs, [], 2)[0]]
    assert len(names) == len(tasks) and all(name.endswith(".png") for name in names)


@pytest.mark.parametrize("kill", [0, 1])
def test_a_dead_worker_costs_only_time(runs, kill):
    inputs, trajs, notes = runs
    assert _through_workers(inputs, trajs, notes, 2, kill=kill) == _expected(inputs, trajs, notes)


def test_result_before_close_is_refused():
    fw = FigureWorker(None, workers=1)
    try:
        with pytest.raises(RuntimeError, match="before close"):
            fw.result()
    finally:
        fw.cancel()


def test_no_scenario_has_runs(runs):
    inputs, trajs, _ = runs
    empty = {s: {} for s in trajs}
    want = _expected(inputs, empty, [])
    assert want[0] == [] and want[1] == [f"3-D snapshot skipped: no reference trajectory of {inputs.scenarios[0]}"]
    assert _through_workers(inputs, empty, [], 2) == want


def test_an_unknown_task_is_an_error(runs):
    from xval.harness.report_figures import draw, plotting

    inputs, trajs, _ = runs
    with plotting(), pytest.raises(ValueError, match="unknown figure task"):
        draw(inputs, ("histogram", ""), trajs)

