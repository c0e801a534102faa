"""A comparison's plots drawn in worker processes, each scenario's as soon as it ends.

The workers are forked before the runs and import matplotlib while the
caller goes on.  :meth:`FigureWorker.add` sends them one finished scenario's
trajectories; :meth:`FigureWorker.close` says there are no more.  The
drawing tasks (:mod:`xval.harness.report_figures`) are numbered in the order
they become known, a scenario's as it arrives and those over every scenario
at the close, and worker ``k`` of ``K`` draws task ``i`` when ``i % K == k``:
a scenario's figures are drawn while the next one runs, and the last ones
side by side.  :meth:`FigureWorker.result` gives ``(figures, notes)``, the
bytes :func:`xval.harness.report_figures.figures` gives in this process.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
from collections.abc import Mapping
from typing import Any

from xval.harness.report_figures import Drawn, Figure, PlotInputs, Task, all_tasks, draw, in_order, overall_tasks, plotting, scenario_tasks

__all__ = ["FIGURE_WORKERS", "FigureWorker"]

#: Worker processes drawing one comparison's plots: the last scenario's figures and those over
#: every scenario are drawn side by side on two cores (benchmarks/bench_compare.py).
FIGURE_WORKERS = 1


class FigureWorker:
    """The plots of one comparison, drawn beside its runs.

    With isolation off (``XVAL_IN_PROCESS=1``, inside a worker) the plots are
    drawn in :meth:`result`, in this process; so are the tasks of a worker
    that died (a native crash in the plotting).

    Parameters
    ----------
    robot : RobotDescription
        The robot of the 3-D snapshot.
    workers : int, optional
        Worker processes (default :data:`FIGURE_WORKERS`).
    """

    def __init__(self, robot: Any, workers: int | None = None) -> None:
        from xval.harness.isolation import isolation_enabled, start_isolated

        self._robot = robot
        self._jobs: list[tuple[Any, Any]] = []  # (job, the pipe's writing end)
        self._inputs: PlotInputs | None = None  # set by close()
        self._trajs: dict[str, dict[str, Any]] = {}
        self._notes: list[str] = []
        if isolation_enabled():
            ctx = mp.get_context("fork")
            workers = FIGURE_WORKERS if workers is None else workers
            for k in range(workers):
                reader, writer = ctx.Pipe(duplex=False)
                # a worker beats while it waits for the runs (every wait bounded: a lost parent or a stuck
                # worker is a stall, and its figures are then drawn here)
                self._jobs.append((start_isolated(_draw_in_worker, reader, writer, robot, k, workers), writer))
                reader.close()

    def add(self, scenarios: tuple[str, ...], conserve_energy: frozenset[str], scenario: str, trajs: Mapping[str, Any], notes: list[str]) -> None:
        """Send one finished scenario's trajectories (by simulator, as :func:`xval.harness.report.trajectories_of` gives them).

        ``scenarios`` (every scenario, in run order) and ``conserve_energy``
        are :class:`PlotInputs`'; ``notes`` are the scenario's (e.g. runs without a trajectory).
        """
        self._trajs[scenario] = dict(trajs)
        self._notes += notes
        self._send(("scenario", tuple(scenarios), frozenset(conserve_energy), scenario, dict(trajs)))

    def close(self, scenarios: tuple[str, ...], conserve_energy: frozenset[str]) -> None:
        """No more scenarios (``scenarios`` and ``conserve_energy`` as in :meth:`add`): the workers finish the figures."""
        self._inputs = _plot_inputs(self._robot, scenarios, conserve_energy)
        self._send(("end", tuple(scenarios), frozenset(conserve_energy)))
        for _, writer in self._jobs:
            writer.close()

    def _send(self, msg: tuple[Any, ...]) -> None:
        for _, writer in self._jobs:
            if writer.closed:
                continue
            try:
                writer.send(msg)
            except OSError:  # the worker has already ended: result() says why
                pass

    def result(self) -> tuple[list[Figure], list[str]]:
        """``(figures, notes)``; a worker's exception is raised here."""
        from xval.harness.isolation import EngineFailed

        if self._inputs is None:
            raise RuntimeError("FigureWorker.result() before close()")
        inputs, trajs = self._inputs, self._trajs
        drawn: dict[Task, Drawn] = {}
        for job, _ in self._jobs:
            try:
                drawn.update(job.result())
            except EngineFailed:  # the worker died: its tasks are drawn below
                pass
        tasks = all_tasks(inputs, trajs)
        missing = [t for t in tasks if t not in drawn]
        if missing:
            with plotting():
                drawn.update({t: draw(inputs, t, trajs) for t in missing})
        notes = list(self._notes)
        return in_order(inputs, trajs, {t: drawn[t] for t in tasks}, notes), notes

    def cancel(self) -> None:
        """Stop the workers that still run."""
        for job, writer in self._jobs:
            job.cancel()
            writer.close()


def _plot_inputs(robot: Any, scenarios: tuple[str, ...], conserve_energy: frozenset[str]) -> PlotInputs:
    return PlotInputs(tuple(scenarios), frozenset(conserve_energy), lambda: (robot, ""))


def _draw_in_worker(reader: Any, writer: Any, robot: Any, k: int, workers: int) -> dict[Task, Drawn]:
    """The worker side of :class:`FigureWorker`: import the plotting libraries, draw its share of each task as it becomes known."""
    writer.close()  # the parent's end: EOF here when the parent is gone
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import mpl_toolkits.mplot3d  # noqa: F401

    import xval.harness.metrics  # noqa: F401
    import xval.symbolic.kinematics  # noqa: F401

    from xval.harness.isolation import heartbeat

    trajs: dict[str, dict[str, Any]] = {}
    drawn: dict[Task, Drawn] = {}
    known = 0  # tasks numbered so far

    def share(inputs: PlotInputs, tasks: list[Task]) -> None:
        nonlocal known
        with plotting():
            for t in tasks:
                if known % workers == k:
                    drawn[t] = draw(inputs, t, trajs)
                known += 1

    while True:
        while not reader.poll(10.0):
            heartbeat()
        msg = reader.recv()
        inputs = _plot_inputs(robot, msg[1], msg[2])
        if msg[0] == "end":
            share(inputs, overall_tasks(trajs))
            return drawn
        scenario, runs = msg[3], msg[4]
        # matplotlib allocates ~10^5 short-lived objects per figure; the cyclic GC would
        # rescan the inherited heap (sympy, the runs) at every full collection, ~0.15 s each.
        # This process ends after the figures, so its garbage is never collected.
        gc.disable()
        trajs[scenario] = runs
        share(inputs, scenario_tasks(inputs, scenario, runs))
