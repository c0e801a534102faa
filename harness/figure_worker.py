"""A comparison's plots drawn in a worker process, each scenario's as soon as it ends.

The worker is forked before the runs and imports matplotlib while the caller
goes on.  :meth:`FigureWorker.add` sends it one finished scenario's
trajectories, which it draws at once (:func:`xval.harness.report_figures.scenario_figures`)
while the next scenario runs; :meth:`FigureWorker.close` says there are no
more, and the worker draws the figures over every scenario and puts them in
the report's order.  :meth:`FigureWorker.result` gives ``(figures, notes)``,
the bytes :func:`xval.harness.report_figures.figures` gives in this process.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
from collections.abc import Mapping
from typing import Any

from xval.harness.report_figures import Figure, PlotInputs, ScenarioFigures, all_figures, figures, plotting, scenario_figures

__all__ = ["FigureWorker"]


class FigureWorker:
    """The plots of one comparison, drawn beside its runs.

    With isolation off (``XVAL_IN_PROCESS=1``, inside a worker) the plots are
    drawn in :meth:`result`, in this process, and so they are when the worker
    dies (a native crash in the plotting).

    Parameters
    ----------
    robot : RobotDescription
        The robot of the 3-D snapshot.
    """

    def __init__(self, robot: Any) -> None:
        from xval.harness.isolation import isolation_enabled, start_isolated

        self._robot = robot
        self._job: Any = None
        self._inputs: PlotInputs | None = None
        self._trajs: dict[str, dict[str, Any]] = {}
        self._notes: list[str] = []
        self._closed = False
        if isolation_enabled():
            ctx = mp.get_context("fork")
            reader, self._writer = ctx.Pipe(duplex=False)
            # the worker beats while it waits for the runs (every wait bounded: a lost parent or a stuck
            # worker is a stall, and the figures are then drawn here)
            self._job = start_isolated(_draw_in_worker, reader, self._writer, robot)
            reader.close()

    def add(self, scenarios: tuple[str, ...], conserve_energy: frozenset[str], scenario: str, trajs: Mapping[str, Any], notes: list[str]) -> None:
        """Send one finished scenario's trajectories (by simulator, as :func:`xval.harness.report.trajectories_of` gives them).

        ``scenarios`` (every scenario, in run order) and ``conserve_energy``
        are :class:`PlotInputs`'; ``notes`` are the scenario's (e.g. runs without a trajectory).
        """
        robot = self._robot
        self._inputs = PlotInputs(tuple(scenarios), frozenset(conserve_energy), lambda: (robot, ""))
        self._trajs[scenario] = dict(trajs)
        self._notes += notes
        self._send(("scenario", tuple(scenarios), frozenset(conserve_energy), scenario, dict(trajs), list(notes)))

    def close(self, scenarios: tuple[str, ...], conserve_energy: frozenset[str]) -> None:
        """No more scenarios (``scenarios`` and ``conserve_energy`` as in :meth:`add`): the worker finishes the figures."""
        robot = self._robot
        self._inputs = PlotInputs(tuple(scenarios), frozenset(conserve_energy), lambda: (robot, ""))
        self._closed = True
        self._send(("end", tuple(scenarios), frozenset(conserve_energy)))
        if self._job is not None:
            self._writer.close()

    def _send(self, msg: tuple[Any, ...]) -> None:
        if self._job is None or self._writer.closed:
            return
        try:
            self._writer.send(msg)
        except OSError:  # the worker has already ended: result() says why
            pass

    def result(self) -> tuple[list[Figure], list[str]]:
        """``(figures, notes)``; the worker's exception is raised here."""
        if not self._closed or self._inputs is None:
            raise RuntimeError("FigureWorker.result() before close()")
        if self._job is not None:
            from xval.harness.isolation import EngineFailed

            try:
                return self._job.result()  # type: ignore[no-any-return]
            except EngineFailed:  # the worker died: drawn here, as without it
                pass
        notes = list(self._notes)
        return figures(self._inputs, self._trajs, notes), notes

    def cancel(self) -> None:
        """Stop the worker if it still runs."""
        if self._job is not None:
            self._job.cancel()
            self._writer.close()


def _draw_in_worker(reader: Any, writer: Any, robot: Any) -> tuple[list[Figure], list[str]]:
    """The worker side of :class:`FigureWorker`: import the plotting libraries, draw each scenario as it comes, then the rest."""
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
    parts: dict[str, ScenarioFigures] = {}
    notes: list[str] = []
    while True:
        while not reader.poll(10.0):
            heartbeat()
        msg = reader.recv()
        if msg[0] == "end":
            inputs = PlotInputs(msg[1], msg[2], lambda: (robot, ""))
            break
        _, scenarios, conserve, scenario, runs, scenario_notes = msg
        # matplotlib allocates ~10^5 short-lived objects per figure; the cyclic GC would
        # rescan the inherited heap (sympy, the runs) at every full collection, ~0.15 s each.
        # This process ends after the figures, so its garbage is never collected.
        gc.disable()
        inputs = PlotInputs(scenarios, conserve, lambda: (robot, ""))
        trajs[scenario] = runs
        notes += scenario_notes
        with plotting():
            parts[scenario] = scenario_figures(inputs, scenario, runs)
    with plotting():
        return all_figures(inputs, trajs, parts, notes), notes
