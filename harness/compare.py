"""``xval compare``: run the scenarios on every simulator, measure, report.

The run is written into a private temporary folder next to the output folder
and moved into place only when every file is complete, so an interrupted run
(SIGINT, a full disk) leaves the previous results or nothing, never a
truncated file.  The figures and verdicts are :mod:`xval.harness.compare_figures`,
the report :mod:`xval.harness.compare_report`, the worker processes and their
stopping :mod:`xval.harness.compare_overlap`.
"""

from __future__ import annotations

import dataclasses
import gc
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from xval.harness.atomic import write_text
from xval.harness.bundle import load_bundle
from xval.harness.compare_figures import energy_figures, run_friction, verdict
from xval.harness.compare_overlap import Overlapped, Workers, robot_facts_result, start_robot_facts, start_static_check, static_result
from xval.harness.compare_report import build_report, mcap_metadata
from xval.harness.controller import LQController, design_for
from xval.harness.defaults import DEFAULT_SUBSTEPS
from xval.harness.engines.registry import ENGINE_NAMES
from xval.harness.interrupts import SigintLatch
from xval.harness.isolation import preload_engine
from xval.harness.lockstep import run_lockstep, scheme_for
from xval.harness.report_schema import Report, SimulatorEntry, StaticEngine, Tolerances, Verdict
from xval.harness.results import RunResult
from xval.harness.run_files import write_run_files
from xval.harness.scenarios import Scenario
from xval.harness.reference_worker import ReferenceRuns
from xval.harness.simulate import PendingRun, RunConfig, start_engine
from xval.symbolic.errors import DescriptionError, XvalError
from xval.symbolic.model import DEFAULT_ROBOT, load_model

__all__ = ["ALL_SIMULATORS", "REFERENCE", "TOLERANCES", "CompareOptions", "RunWriteError", "energy_figures", "run_compare", "run_friction"]

#: xval's own simulator: the symbolic model integrated with error control.
REFERENCE = "reference"
ALL_SIMULATORS = (REFERENCE, *ENGINE_NAMES)

#: Declared tolerances of the verdict (see :class:`xval.harness.report_schema.Tolerances`); read at each run.
TOLERANCES = Tolerances()


@dataclass
class CompareOptions:
    """Options of ``xval compare`` (see the CLI for their meaning)."""

    robot: Path = DEFAULT_ROBOT
    simulators: tuple[str, ...] = ALL_SIMULATORS
    scenarios: tuple[str, ...] | None = None
    duration: float | None = None
    substeps: int = DEFAULT_SUBSTEPS
    integrators: Mapping[str, str] = field(default_factory=dict)
    out: Path = Path("reports/latest")
    timeout_s: float | None = None
    mcap: bool = True
    engine_steps: bool = False
    static_states: int = 200
    render: bool = True
    #: Draw the plots and write the MCAP logs in worker processes that overlap
    #: the runs and each other (False: one after the other in this process).
    #: Either way the files hold the same numbers and bytes (timings and the
    #: MCAP attachment's creation time aside), and a Ctrl-C stops either
    #: (harness.compare_overlap; tests/test_interrupt_overlap.py).
    overlap: bool = True
    progress: Callable[[str], None] = field(default=lambda msg: None)
    #: Called as ``on_scenario(name, runs, desc)`` as soon as every simulator of a scenario is
    #: done, with its runs and lock-step twins as the MCAP log gets them (``xval compare --live``).
    on_scenario: Callable[[str, list[RunResult], Any], None] | None = None


def _verdict(name: str, entry: SimulatorEntry, static: StaticEngine | None) -> Verdict:
    """:func:`xval.harness.compare_figures.verdict` by this module's :data:`TOLERANCES`."""
    return verdict(name, entry, static, TOLERANCES)


def run_compare(opts: CompareOptions) -> Report:
    """Run everything, write the run folder, and return the typed report.

    Ctrl-C always stops the run (:class:`xval.harness.interrupts.SigintLatch`): it
    is raised again before the next run starts and before anything is written,
    and every worker process is stopped before the private folder is removed.
    """
    with SigintLatch() as latch:
        user_progress = opts.progress

        def progress(msg: str) -> None:
            latch.check()
            user_progress(msg)

        workers = Workers(latch)
        # the objects made so far (the imported modules) live for the whole run: kept
        # out of the cyclic GC's scans (and, unwritten, shared with the forked workers);
        # given back at the end, so that a caller running compare again collects them
        gc.freeze()
        try:
            return _run_compare(dataclasses.replace(opts, progress=progress), workers)
        finally:
            workers.stop()  # any worker still running is stopped (a Ctrl-C or a failure)
            gc.unfreeze()


def _run_compare(opts: CompareOptions, workers: Workers) -> Report:
    """Run everything, write the run folder, and return the typed report."""
    t_start = time.perf_counter()
    aside = Overlapped()
    timings: dict[str, float] = {}

    t = time.perf_counter()
    bundle = load_bundle(opts.robot)
    model = load_model(opts.robot)
    desc = bundle.description
    timings["model"] = time.perf_counter() - t
    if opts.overlap and opts.render:  # forked first: it imports matplotlib while this process goes on
        from xval.harness.figure_worker import FigureWorker

        aside.figures = workers.start(lambda: FigureWorker(desc), FigureWorker.cancel)
    if opts.overlap:  # the paper check and versions, on a core the imports below leave idle
        aside.facts = workers.start(lambda: start_robot_facts(opts.robot), lambda job: job.cancel())
    scen = []
    for name in opts.scenarios or tuple(bundle.scenarios):
        s = bundle.scenario(name)
        scen.append(s.with_duration(opts.duration) if opts.duration else s)
    try:  # about (x_op, u_op); refused (exit 2) when the op is no equilibrium or (A, B) is uncontrollable
        controller: LQController | None = design_for(model, bundle.controller)
    except DescriptionError:
        if any(s.controller == "lq" for s in scen):
            raise
        controller = None  # passive and computed-torque runs need no LQ design
    dt = controller.dt if controller is not None else bundle.controller.dt
    cfg = RunConfig(dt=dt, substeps=opts.substeps, integrators=dict(opts.integrators), timeout_s=opts.timeout_s, engine_steps=opts.engine_steps)
    ref_cfg = RunConfig(dt=dt, timeout_s=opts.timeout_s)

    runs: dict[str, dict[str, RunResult]] = {s.name: {} for s in scen}
    twins: dict[str, dict[str, RunResult]] = {s.name: {} for s in scen}
    ref_extra: dict[str, dict[str, Any]] = {}
    engines = [e for e in opts.simulators if e != "reference"]
    t = time.perf_counter()
    # the reference runs and their checks: overlapped, in one worker forked now, which imports
    # scipy's integrators there while this process imports the engines (harness.reference_worker)
    refs = workers.start(lambda: ReferenceRuns(model, controller, scen, ref_cfg, checks="reference" in opts.simulators, worker=opts.overlap),
                         ReferenceRuns.cancel)
    if not opts.overlap:
        # what the reference imports, imported before the engine workers start: a
        # Ctrl-C while they run then lands in this process's own loop, never
        # inside an import (which would turn it into an ImportError)
        import casadi  # noqa: F401
        import scipy.integrate  # noqa: F401
    gc.freeze()  # the model and these modules, as in run_compare (unfrozen there at the end)

    scenario_names = tuple(dict.fromkeys(s.name for s in scen))
    conserve = frozenset(s.name for s in scen if s.expect == "conserve-energy")
    for s in scen:
        done = _simulate(opts, workers, aside, engines, desc, model, controller, s, cfg, refs, runs, ref_extra)
        for e, r in zip(engines, done):
            runs[s.name][e] = r
            if r.status in ("ok", "diverged", "failed") and r.info:
                try:
                    scheme = scheme_for(r.info)
                except KeyError:
                    continue
                # engines that share a scheme and a step share one twin (the
                # default run: MuJoCo Euler, DART and Bullet are all
                # semi-implicit Euler at dt / substeps)
                twin = next((t for t in twins[s.name].values() if t.info.get("integrator") == scheme), None)
                twins[s.name][e] = twin or run_lockstep(model, controller, s, cfg, scheme, name=f"lockstep-{scheme}")
        if aside.figures is not None:  # drawn while the next scenario runs
            from xval.harness.report import trajectories_of

            drawn, notes = trajectories_of(s.name, list(opts.simulators), runs[s.name])
            aside.figures.add(scenario_names, conserve, s.name, drawn, notes)
        if opts.on_scenario is not None:
            opts.on_scenario(s.name, list(runs[s.name].values()) + _unique(twins[s.name].values()), desc)
        if opts.overlap and opts.mcap:
            from xval.harness.mcap_pending import PendingMcap

            logged = list(runs[s.name].values()) + _unique(twins[s.name].values())
            aside.mcap[s.name] = workers.start(lambda: PendingMcap(s.name, logged, desc, engine_steps=opts.engine_steps), PendingMcap.cancel)
    timings["simulation"] = time.perf_counter() - t
    if aside.figures is not None:
        aside.figures.close(scenario_names, conserve)

    static: dict[str, Any] = {}
    if engines and opts.static_states > 0:
        opts.progress("static check")
        t = time.perf_counter()
        from xval.harness.check import run_check

        static = static_result(aside.static, opts.robot, engines, opts.static_states) if aside.static is not None else \
            run_check(opts.robot, engines=tuple(engines), n_states=opts.static_states).to_dict()
        timings["static_check"] = time.perf_counter() - t

    facts = robot_facts_result(aside.facts, opts.robot) if aside.facts is not None else None
    report = build_report(opts, model, desc, controller, scen, runs, twins, ref_extra, static, dt, TOLERANCES, facts)
    workers.latch.check()
    _write_run(opts, report, runs, twins, desc, controller, timings, t_start, aside, workers)
    return report


def _simulate(opts: CompareOptions, workers: Workers, aside: Overlapped, engines: list[str], desc, model, controller: LQController | None,
              s: Scenario, cfg: RunConfig, refs: ReferenceRuns, runs: dict[str, dict[str, RunResult]],
              ref_extra: dict[str, dict[str, Any]]) -> list[RunResult]:
    """One scenario: the engines side by side in their workers, beside the reference's (``refs``).

    Records the reference run in ``runs`` (and its convergence and CVODES gaps
    in ``ref_extra``) and returns the engines' runs, in ``engines``' order;
    results do not depend on the overlap.
    """
    pending: list[PendingRun] = []
    try:
        for e in engines:
            preload_engine(e)  # imported here, where a Ctrl-C may land, and inherited by the workers
            pending.append(workers.start(lambda e=e: start_engine(e, desc, model, controller, s, cfg), PendingRun.cancel))
        if opts.overlap and aside.static is None and engines and opts.static_states > 0:
            # the engines are imported now: its worker inherits them
            aside.static = workers.start(lambda: start_static_check(opts.robot, engines, opts.static_states), lambda job: job.cancel())
        opts.progress(f"{s.name}: reference")
        runs[s.name]["reference"], extra = refs.get(s)  # run here meanwhile when it has no worker
        if extra is not None:
            ref_extra[s.name] = extra
        done = []
        for p in pending:
            opts.progress(f"{s.name}: {p.engine_name}")
            done.append(p.result())
    except BaseException:  # Ctrl-C or a failure here: no worker is left running
        workers.stop()
        raise
    return done


class RunWriteError(XvalError):
    """The run folder could not be written (disk full, permissions); nothing was published."""

    exit_code = 2


def _write_run(opts, report, runs, twins, desc, controller, timings, t_start, aside: Overlapped, workers: Workers) -> None:
    """Write every file of the run into a private folder and publish it as ``opts.out`` (harness.run_folder)."""
    out = Path(opts.out)
    try:
        with _publishing(out) as tmp:
            try:
                _write_files(tmp, opts, report, runs, twins, desc, controller, timings, t_start, aside)
            except BaseException:  # the workers writing into tmp stopped before it is removed
                workers.stop()
                raise
    except OSError as exc:  # a full disk, a vanished folder: one message, the previous run kept
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        raise RunWriteError(f"cannot write the run folder {out}: {exc.strerror or exc}{where}; "
                            f"nothing was published, and {out} holds the previous run (if any) unchanged") from None


def _write_files(tmp: Path, opts, report, runs, twins, desc, controller, timings, t_start, aside: Overlapped) -> None:
    """Every file of the run, into the private folder ``tmp``: controller, run files, MCAP, report.json, report.md/html."""
    t = time.perf_counter()
    if controller is not None:
        controller.save(tmp / "ctrl.json")
    for scen_name, sims in runs.items():
        if scen_name not in aside.mcap:  # else its MCAP worker writes them (below)
            write_run_files(tmp / scen_name, list(sims.values()) + _unique(twins[scen_name].values()), desc)
    timings["run_files"] = time.perf_counter() - t
    report.timings_s = timings
    report_text = report.to_json()
    if opts.mcap:
        t = time.perf_counter()
        from xval.harness.mcap_log import write_scenario_mcap

        meta = mcap_metadata(report)
        attachments = {"report.json": report_text.encode()}
        for scen_name, pending in aside.mcap.items():  # first: their workers finish side by side
            pending.submit(tmp / f"{scen_name}.mcap", metadata=meta, attachments=attachments, layout=True, run_folder=tmp / scen_name)
        for scen_name, sims in runs.items():
            if scen_name in aside.mcap:
                aside.mcap[scen_name].result()
            else:
                write_scenario_mcap(tmp / f"{scen_name}.mcap", scen_name, list(sims.values()) + _unique(twins[scen_name].values()), desc,
                                    metadata=meta, attachments=attachments, engine_steps=opts.engine_steps, layout=True)
        timings["mcap"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start
    report.timings_s = timings
    write_text(tmp / "report.json", report.to_json())
    if opts.render:
        t = time.perf_counter()
        from xval.harness.report import render

        render(tmp, drawn=aside.figures.result() if aside.figures is not None else None)
        timings["render"] = time.perf_counter() - t


def _unique(runs) -> list[RunResult]:
    """Each twin once, in first-use order (engines may share one)."""
    out: list[RunResult] = []
    for r in runs:
        if all(r is not o for o in out):
            out.append(r)
    return out


def _publishing(out: Path):
    """The run folder's publishing transaction: written aside, swapped in whole, never over a user's files."""
    from xval.harness.run_folder import publishing

    return publishing(out, "compare")
