"""The worker processes of one ``xval compare`` run, and how a Ctrl-C stops them.

A comparison forks workers: one per engine run, and, overlapped
(:attr:`xval.harness.compare.CompareOptions.overlap`), one for the reference
runs (:mod:`xval.harness.reference_worker`), one drawing the plots, one per
scenario's MCAP log and one for the static check.  :class:`Workers`
starts each and records how to stop it as one step that a Ctrl-C cannot cut in
two (:meth:`xval.harness.interrupts.SigintLatch.deferred`): every worker
starts with SIGINT blocked, so the parent alone is interrupted, and
:meth:`Workers.stop` then stops every worker, each wait bounded, before the
run's private folder is removed.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from xval.harness.interrupts import SigintLatch

if TYPE_CHECKING:  # imported where used: only a run that overlaps its work needs them
    from xval.harness.isolation import IsolatedJob
    from xval.harness.mcap_pending import PendingMcap
    from xval.harness.figure_worker import FigureWorker

T = TypeVar("T")

#: Longest wait for a killed worker to be reaped, s (SIGKILL ends it at once; the bound is for the pathological).
REAP_S = 5.0


class Workers:
    """The workers of one run: started and recorded as one step, stopped together (bounded) when the run ends early.

    Parameters
    ----------
    latch : SigintLatch
        The run's Ctrl-C latch (holds a Ctrl-C back while a worker is started or the workers are stopped).
    """

    def __init__(self, latch: SigintLatch) -> None:
        self.latch = latch
        self._stops: list[Callable[[], None]] = []
        self._before = {p.pid for p in mp.active_children()}  # the caller's own children are left alone

    def start(self, make: Callable[[], T], stop: Callable[[T], None]) -> T:
        """``make()`` (which forks a worker) and record ``stop`` for it, with no Ctrl-C in between."""
        with self.latch.deferred():
            obj = make()
            self._stops.append(lambda: stop(obj))
        return obj

    def stop(self) -> None:
        """Stop every recorded worker (a finished one is only reaped), then kill any child the run forked and left.

        A Ctrl-C during this is held back and raised at its end.  Safe to call twice.
        """
        with self.latch.deferred():
            while self._stops:
                try:
                    self._stops.pop()()
                except Exception:  # a worker that cannot be stopped politely is killed below
                    pass
            for proc in mp.active_children():  # e.g. one forked by a library call that was cut short
                if proc.pid not in self._before:
                    proc.kill()
                    proc.join(REAP_S)


@dataclass
class Overlapped:
    """The plots and MCAP logs being made in worker processes while the run goes on."""

    figures: FigureWorker | None = None
    static: IsolatedJob | None = None  # the static check
    facts: IsolatedJob | None = None  # the paper check and the versions (harness.compare_report.robot_facts)
    mcap: dict[str, PendingMcap] = field(default_factory=dict)  # by scenario


def start_static_check(robot: Path, engines: list[str], n_states: int) -> IsolatedJob:
    """The static check (:func:`xval.harness.check.run_check`) started in one worker, beside the runs.

    Inside that worker every engine is checked in the worker's own process; a
    native crash there would take the whole check down, so then
    :func:`static_result` checks again with one worker per engine, as the
    serial path does, and the report names the engine that failed.
    """
    from xval.harness.check import run_check
    from xval.harness.isolation import start_isolated

    return start_isolated(run_check, robot, engines=tuple(engines), n_states=n_states)


def start_robot_facts(robot: Path) -> IsolatedJob:
    """:func:`xval.harness.compare_report.robot_facts` started in a worker (it needs no run)."""
    from xval.harness.compare_report import robot_facts
    from xval.harness.isolation import start_isolated

    return start_isolated(robot_facts, robot)


def robot_facts_result(job: IsolatedJob, robot: Path) -> tuple[list[Any], dict[str, str]]:
    """The result of :func:`start_robot_facts` (made here if its worker died)."""
    from xval.harness.compare_report import robot_facts
    from xval.harness.isolation import EngineFailed

    try:
        return job.result()  # type: ignore[no-any-return]
    except EngineFailed:
        return robot_facts(robot)


def static_result(job: IsolatedJob, robot: Path, engines: list[str], n_states: int) -> dict[str, Any]:
    """The static check's result from :func:`start_static_check` (checked again engine by engine if its worker died)."""
    from xval.harness.check import run_check
    from xval.harness.isolation import EngineFailed

    try:
        return job.result().to_dict()  # type: ignore[no-any-return]
    except EngineFailed:
        return run_check(robot, engines=tuple(engines), n_states=n_states).to_dict()
