"""The typed report of one ``xval compare`` run (:class:`xval.harness.report_schema.Report`).

:func:`build_report` gathers every simulator's figures and verdict
(:mod:`xval.harness.compare_figures`), the configuration, the static and
paper checks and the environment; :func:`mcap_metadata` is what of it the
MCAP logs carry.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any

from xval.harness import __version__
from xval.harness.compare_figures import run_friction, scenario_metrics, verdict
from xval.harness.controller import LQController
from xval.harness.engines.ledger import EngineLedger
from xval.harness.engines.registry import ENGINES
from xval.harness.jsonable import to_jsonable
from xval.harness.report_codec import decode, encode
from xval.harness.report_schema import (
    BaseParameter,
    Config,
    Controller,
    Environment,
    PaperRelation,
    ReferenceConfig,
    Report,
    Robot,
    ScenarioConfig,
    Setting,
    SimulatorEntry,
    Tolerances,
    static_check_from_dict,
)
from xval.harness.reference_runs import REF_ATOL, REF_RTOL


def versions() -> dict[str, str]:
    """The versions of Python, xval and every library a run depends on ("not installed" when missing)."""
    from importlib import metadata

    out = {"python": platform.python_version(), "xval": __version__}
    for dist in (*(e.distribution for e in ENGINES), "control", "casadi", "mcap", "sympy", "numpy", "scipy", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def paper_relations(robot: Path) -> list[PaperRelation]:
    """The paper check of the description ``robot`` (:func:`xval.symbolic.paper_check.paper_check`); one failed relation if it cannot run."""
    from xval.symbolic.paper_check import paper_check

    try:
        return [decode(PaperRelation, to_jsonable(p), "paper check") for p in paper_check(robot)]
    except Exception as exc:  # the paper check never stops a comparison
        return [PaperRelation(name="(paper check)", agrees=False, difference=f"could not run: {exc}")]


def robot_facts(robot: Path) -> tuple[list[PaperRelation], dict[str, str]]:
    """What the report takes from the description file and the installation alone: ``(paper_relations, versions)``.

    Both depend on no run, so an overlapped comparison has them made in a worker from the start.
    """
    return paper_relations(robot), versions()


def build_report(opts, model, desc, controller: LQController | None, scen, runs, twins, ref_extra, static, dt: float | None,
                 tol: Tolerances, facts: tuple[list[PaperRelation], dict[str, str]] | None = None) -> Report:
    """The typed report of the run (see :mod:`xval.harness.report_schema`), judged by the tolerances ``tol``.

    ``facts``: :func:`robot_facts` of ``opts.robot`` when already made (else made here).
    """
    static_check = static_check_from_dict(static) if static else None
    engines_out: dict[str, SimulatorEntry] = {}
    for sim in opts.simulators:
        entry = SimulatorEntry()
        info: dict[str, Any] = {}
        for s in scen:
            r = runs[s.name].get(sim)
            if r is None:
                continue
            m = scenario_metrics(r, runs[s.name]["reference"], twins[s.name].get(sim), model.op, s, run_friction(model, r), tol)
            if sim == "reference":
                extra = ref_extra.get(s.name, {})
                m.convergence_rad, m.cvodes_gap_rad, m.cvodes_wall_s = extra.get("convergence_rad"), extra.get("cvodes_gap_rad"), extra.get("cvodes_wall_s")
            entry.scenarios[s.name] = m
            info = r.info or info
            if r.status != "ok" and entry.status == "ok":
                entry.status, entry.reason = r.status, r.reason
        entry.settings = decode(dict[str, Setting], to_jsonable(info.get("settings", {})), f"{sim} settings")
        if "ledger" in info:  # engines only (harness.engines.ledger)
            entry.ledger = decode(EngineLedger, to_jsonable(info["ledger"]), f"{sim} ledger")
        entry.integrator = info.get("integrator")
        entry.timestep_s = info.get("timestep")
        entry.version = info.get("version")
        entry.model_source, entry.model_path = info.get("model_source"), info.get("model_path")
        entry.wall_s = sum(float(m.wall_s or 0.0) for m in entry.scenarios.values())
        entry.verdict = verdict(sim, entry, static_check.engines.get(sim) if static_check else None, tol)
        engines_out[sim] = entry
    pcheck, installed = facts if facts is not None else robot_facts(opts.robot)
    meta = model.meta
    return Report(
        xval_version=__version__,
        robot=Robot(
            name=model.name,
            description=portable(Path(opts.robot)),
            description_hash=desc.digest,
            model_key=model.key,
            n=model.n,
            base_parameters=[BaseParameter(str(p["name"]), str(p["expression"]), float(p["value"])) for p in meta["base_parameters"]],
            n_base=meta["n_base"],
            n_base_inertial=meta["n_base_inertial"],
            backend=model.backend,
        ),
        controller=decode(Controller, to_jsonable(controller.to_dict()), "controller") if controller is not None else None,
        config=Config(
            dt_s=dt if controller is None else controller.dt,
            substeps=opts.substeps,
            engine_timestep_s=(dt if controller is None else controller.dt) / opts.substeps,
            integrators=dict(opts.integrators),
            scenarios={
                s.name: ScenarioConfig(s.description, s.duration, s.x0_offset.tolist(), s.controller, s.expect, s.declared_duration,
                                       *((s.trajectory.amplitude.tolist(), s.trajectory.frequency_hz.tolist()) if s.trajectory is not None else ()))
                for s in scen
            },
            simulators=list(opts.simulators),
            reference=ReferenceConfig("dopri5", REF_RTOL, REF_ATOL),
        ),
        tolerances=tol,
        engines=engines_out,
        static_check=static_check,
        paper_check=pcheck,
        agrees=all(e.verdict.agrees for e in engines_out.values() if e.status != "unavailable"),
        versions=installed,
        environment=Environment(host=platform.node(), platform=platform.platform(), time_unix=time.time()),
    )


def mcap_metadata(report: Report) -> dict[str, str]:
    """The ``xval.run`` metadata record of the MCAP logs: hashes, controller, settings, versions (JSON strings)."""
    return {
        "description_hash": report.robot.description_hash,
        "controller": json.dumps(encode(report.controller, as_text=False)),
        "settings": json.dumps({k: encode(v.settings, as_text=False) for k, v in report.engines.items()}),
        "versions": json.dumps(report.versions),
    }


def portable(path: Path) -> str:
    """A description path relative to the project root when it lies inside it (reports move between machines)."""
    root = Path(__file__).resolve().parent.parent
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path)
