"""The JUnit test cases of each command, from its results (see :mod:`xval.harness.junit`).

Each case mirrors one criterion the command's exit code is decided on, with
the tolerance the command uses, so a CI system shows the same verdict the
exit code gives:

* ``compare``: per scenario (suite ``xval.compare.<scenario>``) and
  simulator (classname ``xval.compare.<scenario>.<simulator>``) the run, the
  lock-step gap and the engine's own energy (engines), convergence, CVODES
  and the energy balance (the reference), the stabilization when judged, and
  with a baseline the scenario's baseline figures; the static check per
  engine and term (``xval.compare.static``); the baseline figures outside a
  scenario (``xval.compare.baseline``);
* ``check``: the static check per engine and term and per body read back,
  and the discrete linearization per engine;
* ``identify``: per engine and model;
* ``sweep``: per fitted order and per Monte Carlo sample and engine.

A simulator that is not installed gives ``skipped`` cases carrying its
install command (a failure when ``xval check`` runs with ``CI=true``, as its
exit code does).
"""

from __future__ import annotations

from typing import Any

from xval.harness.baseline import BASELINE_TOLERANCE, Regression
from xval.harness.junit import Case, Suite, judged
from xval.harness.report_schema import Report, ScenarioMetrics, SimulatorEntry, StaticCheck


def _install(engine: str, reason: str) -> str:
    """``reason``, with the engine's install command when it does not name one."""
    from xval.harness.engines.registry import engine_spec

    try:
        cmd = engine_spec(engine).install
    except KeyError:
        return reason
    return reason if cmd in reason else f"{reason}; install it with: {cmd}"


def _fmt(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


# --------------------------------------------------------------------------- compare


def _run_case(cls: str, sim: str, entry: SimulatorEntry, m: ScenarioMetrics | None) -> Case:
    status, reason = (entry.status, entry.reason) if m is None else (m.status, m.reason)
    if status == "unavailable":
        return Case(cls, "run", "skipped", "not installed: " + _install(sim, reason))
    if status != "ok":
        at = f" at t = {m.diverged_at_s:.6g} s" if m is not None and m.diverged_at_s is not None else ""
        return Case(cls, "run", "failure", f"{status}{at}: {reason}", kind="engine-failed", time_s=(m.wall_s or 0.0) if m else 0.0)
    if m is None:
        return Case(cls, "run", "failure", "the scenario was not run", kind="engine-failed")
    return Case(cls, "run", "passed", f"ran {m.duration_s or 0.0:.6g} s simulated in {m.wall_s or 0.0:.3g} s", time_s=m.wall_s or 0.0)


def _scenario_checks(cls: str, sim: str, m: ScenarioMetrics, report: Report) -> list[Case]:
    tol = report.tolerances
    out: list[Case] = []
    if sim == "reference":
        if m.convergence_rad is not None:
            out.append(judged(cls, "convergence", "gap to a tenfold tighter tolerance", m.convergence_rad, tol.reference_convergence_rad, "rad"))
        if m.cvodes_gap_rad is not None:
            out.append(judged(cls, "CVODES gap", "gap to CVODES", m.cvodes_gap_rad, tol.reference_vs_cvodes_rad, "rad"))
        if m.energy is not None and m.energy.balance_residual_max_J is not None:
            out.append(judged(cls, "energy balance", "energy balance residual |ΔH − W|", m.energy.balance_residual_max_J, tol.reference_balance_residual_J, "J"))
    else:
        if m.lockstep_gap_rad is None:
            out.append(Case(cls, "lock-step gap", "failure", "no lock-step twin: the gap was not measured"))
        else:
            out.append(judged(cls, "lock-step gap", "lock-step gap", m.lockstep_gap_rad, tol.lockstep_gap_rad, "rad"))
        me = m.model_energy
        if me is not None and me.engine_energy and me.max_abs_J is not None:
            out.append(judged(cls, "own energy", "engine's own T + U against H", me.max_abs_J, tol.engine_energy_J, "J"))
    if m.stabilized is not None:
        out.append(judged(cls, "stabilized", "final |x − op|", m.final_error_from_op_rad, tol.stabilize_final_error_rad, "rad"))
    return out


def _regression_case(cls: str, name: str, regs: list[Regression], prefix: str) -> Case:
    limit = f"relative {BASELINE_TOLERANCE['relative']:g}, absolute {BASELINE_TOLERANCE['absolute']:g}"
    if not regs:
        return Case(cls, name, "passed", f"no figure worse than the baseline (tolerance {limit})")
    lines = [f"{r.path.removeprefix(prefix)}: {_fmt(r.old)} -> {_fmt(r.new)} ({r.note})" for r in regs]
    head = f"{len(regs)} figure(s) worse than the baseline (tolerance {limit}): " + "; ".join(lines[:3]) + ("; ..." if len(lines) > 3 else "")
    return Case(cls, name, "failure", head, kind="regression", detail="\n".join(lines))


def _baseline_cases(report: Report, baseline: Report, regressions: list[Regression], suites: dict[str, Suite]) -> None:
    """Add the baseline cases: per simulator and scenario of the baseline, per simulator, and the rest."""
    left = list(regressions)

    def take(prefix: str) -> list[Regression]:
        got = [r for r in left if r.path == prefix.rstrip(".") or r.path.startswith(prefix)]
        for r in got:
            left.remove(r)
        return got

    sims = baseline.simulators
    for sim in sims:
        new = report.engines.get(sim)
        if new is None or new.status != "ok" or baseline.engines[sim].status != "ok":
            continue  # a simulator that did not run is one failure, in its engine case below
        for scen in sorted(baseline.engines[sim].scenarios, key=len, reverse=True):
            prefix = f"engines.{sim}.scenarios.{scen}."
            suite = suites.setdefault(scen, Suite(f"xval.compare.{scen}"))
            suite.cases.append(_regression_case(f"xval.compare.{scen}.{sim}", "baseline figures", take(prefix), prefix))
    extra = Suite("xval.compare.baseline")
    for sim in sims:
        regs = take(f"engines.{sim}.") + take(f"static_check.engines.{sim}.")
        extra.cases.append(_regression_case(f"xval.compare.baseline.{sim}", "engine figures", regs, ""))
    extra.cases.append(_regression_case("xval.compare.baseline.run", "run figures", left, ""))
    suites["(baseline)"] = extra


def compare_suites(report: Report, baseline: Report | None = None, regressions: list[Regression] | None = None) -> list[Suite]:
    """The suites of ``xval compare``: scenarios, the static check, the baseline figures."""
    suites: dict[str, Suite] = {}
    for scen in report.scenario_names:
        suite = suites.setdefault(scen, Suite(f"xval.compare.{scen}"))
        for sim in report.simulators:
            entry = report.engines[sim]
            cls = f"xval.compare.{scen}.{sim}"
            m = entry.scenarios.get(scen)
            run = _run_case(cls, sim, entry, m)
            suite.cases.append(run)
            if run.outcome == "passed" and m is not None:
                suite.cases += _scenario_checks(cls, sim, m, report)
    if report.static_check is not None:
        suites["(static)"] = static_suite(report.static_check, "xval.compare.static")
    if baseline is not None:
        _baseline_cases(report, baseline, regressions or [], suites)
    return list(suites.values())


# --------------------------------------------------------------------------- check


def static_suite(check: StaticCheck, prefix: str) -> Suite:
    """Per engine: M, C qd, G, T, U and each body read back, against ``check.tol`` (relative)."""
    suite = Suite(prefix)
    for name, e in check.engines.items():
        cls = f"{prefix}.{name}"
        if not e.available:
            why = "not installed: " + _install(name, e.reason or e.verdict)
            suite.cases.append(Case(cls, "static check", "failure" if check.ci else "skipped", why + (" (CI=true: every engine must run)" if check.ci else ""), kind="engine-unavailable"))
            continue
        if not e.errors and not e.bodies:
            ok = e.ok is not False
            suite.cases.append(Case(cls, "static check", "passed" if ok else "failure", e.verdict or e.reason, kind="engine-failed", time_s=e.time_s))
            continue
        for term, v in e.errors.items():
            suite.cases.append(judged(cls, term, f"max relative |{term} − symbolic|", v, check.tol, time_s=0.0))
        for b in e.bodies:
            vals = {k: getattr(b, k) for k in ("mass", "com", "inertia")}
            worst = max(vals, key=lambda k: float("inf") if vals[k] is None else vals[k])
            suite.cases.append(judged(cls, f"read-back {b.body}", f"{b.body} {worst} read back, relative difference", vals[worst], check.tol))
    return suite


def linearization_suite(lin: dict[str, Any], prefix: str = "xval.check.linearization") -> Suite:
    """Per engine: the discrete (Ad, Bd) at the operating point and its holding torque.

    Judged as ``xval check``'s exit code judges it: the worse of
    ``A_rel_to_step`` and ``B_rel`` against the declared tolerance
    (:data:`xval.harness.linearization_check.LINEARIZATION_TOLERANCE`, recorded in
    the result); an engine that could not be differentiated fails.
    """
    from xval.harness.linearization_check import LINEARIZATION_TOLERANCE

    suite = Suite(prefix)
    for name, r in lin.get("engines", {}).items():
        cls = f"{prefix}.{name}"
        if not r.get("available"):
            suite.cases.append(Case(cls, "discrete (Ad, Bd)", "skipped", "not installed: " + _install(name, r.get("reason", "")), kind="engine-unavailable"))
        elif r.get("failed"):
            suite.cases.append(Case(cls, "discrete (Ad, Bd)", "failure", f"failed: {r.get('reason', '')}", kind="engine-failed", time_s=r.get("time_s") or 0.0))
        else:
            tol = float(r.get("tolerance", lin.get("tolerance", LINEARIZATION_TOLERANCE)))
            worst = max(float(r.get("A_rel_to_step", float("inf"))), float(r.get("B_rel", float("inf"))))
            msg = (f"max|ΔAd| {_fmt(r.get('A_max_abs_diff'))} ({_fmt(r.get('A_rel_to_step'))} of the step), max|ΔBd| {_fmt(r.get('B_max_abs_diff'))} "
                   f"({_fmt(r.get('B_rel'))} relative) against the {r.get('reference')} discretization; tolerance {tol:g}")
            ok = worst <= tol
            suite.cases.append(Case(cls, "discrete (Ad, Bd)", "passed" if ok else "failure", msg, kind="tolerance", time_s=r.get("time_s") or 0.0))
    return suite


def check_suites(check: StaticCheck, lin: dict[str, Any] | None = None) -> list[Suite]:
    """The suites of ``xval check``."""
    return [static_suite(check, "xval.check.static")] + ([linearization_suite(lin)] if lin is not None else [])


# --------------------------------------------------------------------------- identify, sweep


def identify_suites(res: dict[str, Any]) -> list[Suite]:
    """Per engine and model: max |error| over the identifiable base parameters against its tolerance."""
    suite = Suite("xval.identify")
    for e, per in res.get("tolerances", {}).items():
        cls = f"xval.identify.{e}"
        for m, tol in per.items():
            if e in res.get("unavailable", {}):
                suite.cases.append(Case(cls, m, "skipped", "not installed: " + _install(e, str(res["unavailable"][e])), kind="engine-unavailable"))
            elif e in res.get("failed", {}):
                suite.cases.append(Case(cls, m, "failure", f"failed: {res['failed'][e]}", kind="engine-failed"))
            else:
                r = res.get("engines", {}).get(e, {}).get(m, {})
                suite.cases.append(judged(cls, m, "max |base-parameter error| (relative; absolute where the true value is 0)", r.get("max_abs_error"), tol))
    return [suite]


def sweep_suites(rep: dict[str, Any]) -> list[Suite]:
    """Per fitted order (engine-integrator) against its band, and per Monte Carlo sample and engine."""
    orders = Suite("xval.sweep.orders")
    fit = rep.get("orders_fit", {})
    for key, o in rep.get("orders", {}).items():
        engine, integ = key.split("-", 1)
        cls, name = f"xval.sweep.orders.{engine}", f"order {integ}"
        band = o.get("expected_band")
        where = f"{fit.get('metric', '')} on {fit.get('scenario', '')}, {o.get('points')}/{o.get('n_total')} points"
        if not band:
            orders.cases.append(Case(cls, name, "failure", f"no expected order band for {integ} ({where})"))
        elif o.get("order") is None:
            orders.cases.append(Case(cls, name, "failure", f"no order fitted: too few points above the floor; expected {band[0]:g}–{band[1]:g} ({where})"))
        else:
            inside = bool(o.get("ok"))
            verb = "within" if inside else "outside"
            orders.cases.append(Case(cls, name, "passed" if inside else "failure", f"fitted order {o['order']:.3g} {verb} {band[0]:g}–{band[1]:g} ({where})"))
    suites = [orders]
    mc = rep.get("monte_carlo")
    if mc:
        from xval.harness.check import run_check

        tol = float((run_check.__kwdefaults__ or {}).get("tol", 0.0))  # run_sample checks with run_check's default
        s = Suite("xval.sweep.monte_carlo")
        for sample in mc.get("results", []):
            name = f"sample {sample.get('sample')}"
            if sample.get("error"):
                s.cases.append(Case("xval.sweep.monte_carlo", name, "failure", f"failed: {sample['error']}", kind="engine-failed", time_s=sample.get("wall_s") or 0.0))
                continue
            for e, r in sample.get("engines", {}).items():
                cls = f"xval.sweep.monte_carlo.{e}"
                if not r.get("available"):
                    s.cases.append(Case(cls, name, "skipped", "not installed: " + _install(e, r.get("verdict", "")), kind="engine-unavailable"))
                elif r.get("ok") is False and r.get("max_rel_error") is not None and r["max_rel_error"] <= tol:
                    s.cases.append(Case(cls, name, "failure", str(r.get("verdict")), kind="engine-failed"))
                else:
                    s.cases.append(judged(cls, name, "static check, max relative error", r.get("max_rel_error"), tol))
        suites.append(s)
    return suites
