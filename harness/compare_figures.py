"""The figures of one simulator's runs in ``xval compare``, and its one-line verdict.

:func:`scenario_metrics` measures one run against the reference and its
lock-step twin; :func:`verdict` judges a simulator's figures by the declared
tolerances (:class:`xval.harness.report_schema.Tolerances`).
"""

from __future__ import annotations

import numpy as np

from xval.harness.engines.registry import engine_spec
from xval.harness.jsonable import to_jsonable
from xval.harness.metrics import control_effort, energy_balance, energy_series, model_energy_gap, trajectory_errors
from xval.harness.metrics_dissipation import JointFriction, coulomb_eps_of, coulomb_reversals
from xval.harness.report_codec import decode
from xval.harness.report_schema import EnergyBalance, ModelEnergy, ScenarioMetrics, SimulatorEntry, StaticEngine, Tolerances, TrajectoryErrors, Verdict
from xval.harness.results import RunResult
from xval.harness.scenarios import Scenario
from xval.harness.simulate import max_gap


def run_friction(model, run: RunResult) -> JointFriction:
    """The joint friction of ``model`` with the Coulomb law ``run`` integrated (:func:`coulomb_eps_of`).

    The reference and CVODES integrate ``Fs tanh(qd / COULOMB_EPS)``, a twin its scheme's law, an
    engine the exact ``Fs sign(qd)`` (its own constraint or impulse; the tanh and the exact law's
    dissipated work differ by ~1e-5 J on the SCARA pendulum's passive fall, far below an engine's residual).
    """
    return JointFriction.of_model(model, coulomb_eps_of(run.simulator, (run.info or {}).get("integrator")))


def energy_figures(traj, friction: JointFriction | None) -> EnergyBalance:
    """The energy balance ``ΔH − W + W_d`` of a trajectory, Coulomb reversals apart (see :class:`EnergyBalance`)."""
    eb = decode(EnergyBalance, to_jsonable(energy_balance(traj, friction)), "energy_balance")
    rev = coulomb_reversals(traj.qd, friction)
    if traj.dissipated is not None:   # W_d integrated beside the run (the reference): a reversal closes like any interval
        rev[:] = False
    if rev.any():
        r = np.abs(energy_series(traj, friction).residual[1:])
        with np.errstate(invalid="ignore"):
            eb.balance_residual_max_J = float(np.nanmax(r[~rev])) if (~rev).any() else None
            eb.coulomb_reversal_residual_max_J = float(np.nanmax(r[rev]))
        eb.coulomb_reversal_intervals = int(rev.sum())
    elif friction is not None and friction.coulomb.any():
        eb.coulomb_reversal_intervals = 0
    return eb


def scenario_metrics(run: RunResult, ref: RunResult | None, twin: RunResult | None, op: np.ndarray, scenario: Scenario,
                     friction: JointFriction | None, tol: Tolerances) -> ScenarioMetrics:
    """The figures of one simulator's run of ``scenario`` (against the reference run ``ref`` and the lock-step ``twin``).

    ``friction``: the joint friction with the Coulomb law the run integrated (:func:`run_friction`; None: none);
    ``tol``: the declared tolerances the expectations are judged by.
    """
    traj = run.trajectory
    m = ScenarioMetrics(status=run.status, reason=run.reason, diverged_at_s=run.diverged_at, wall_s=run.wall_s, steps=run.n_steps)
    if traj is None:
        return m
    if ref is not None and ref.trajectory is not None and run is not ref:
        errors = trajectory_errors(traj, ref.trajectory, tol_rad=tol.trajectory_exceed_rad)
        m.trajectory = decode(TrajectoryErrors, to_jsonable(errors), "trajectory_errors")
        m.control_effort_difference = control_effort(traj) - control_effort(ref.trajectory)
    m.control_effort = control_effort(traj)
    m.energy = energy_figures(traj, friction)
    m.model_energy = decode(ModelEnergy, to_jsonable(model_energy_gap(traj)), "model_energy_gap")
    if twin is not None:
        m.lockstep_gap_rad = max_gap(run, twin)
        m.lockstep_scheme = twin.info.get("integrator")
        m.lockstep_twin = twin.simulator
    n = traj.n
    m.final_error_from_op_rad = float(np.abs(traj.x[-1, :n] - op[:n]).max()) if np.isfinite(traj.x[-1]).all() else None
    m.duration_s = float(traj.t[-1])
    declared = scenario.duration if scenario.declared_duration is None else scenario.declared_duration
    # an expectation is judged on a run of the scenario's full declared length
    # only (``--duration`` may shorten it); the last control instant lies
    # within one control period of the end
    full_length = scenario.duration >= declared - 1e-9 and run.status == "ok"
    if scenario.expect == "stabilize" and full_length and m.final_error_from_op_rad is not None:
        m.stabilized = m.final_error_from_op_rad <= tol.stabilize_final_error_rad
    if scenario.trajectory is not None:
        from xval.harness.computed_torque import tracking_error

        m.tracking_error_rad = tracking_error(traj.t, traj.x, scenario.trajectory, op[:n])
        if scenario.expect == "track" and full_length:
            m.tracked = m.tracking_error_rad <= tol.track_error_rad
    return m


def verdict(name: str, entry: SimulatorEntry, static: StaticEngine | None, tol: Tolerances) -> Verdict:
    """One line: does this simulator agree, and within what (judged by the tolerances ``tol``)."""
    if entry.status != "ok":
        return Verdict(False, f"{entry.status}: {entry.reason}")
    problems = []
    parts = []
    if name == "reference":
        conv = entry.worst(lambda m: m.convergence_rad)
        cv = entry.worst(lambda m: m.cvodes_gap_rad)
        res = entry.balance_residual_max_J
        if conv is not None and conv > tol.reference_convergence_rad:
            problems.append(f"not converged ({conv:.1e} rad)")
        if cv is not None and cv > tol.reference_vs_cvodes_rad:
            problems.append(f"CVODES differs by {cv:.1e} rad")
        if res is not None and res > tol.reference_balance_residual_J:
            problems.append(f"energy balance residual {res:.1e} J")
        rev = entry.worst(lambda m: m.energy.coulomb_reversal_residual_max_J if m.energy else None)
        wd = entry.worst(lambda m: m.energy.dissipated_total_J if m.energy and m.energy.dissipated_total_J else None)
        parts.append(f"converged to {_e(conv)} rad, CVODES within {_e(cv)} rad, energy residual {_e(res)} J"
                     + (f" with the dissipated work W_d (up to {wd:.2e} J)" if wd else "")
                     + (f", {rev:.1e} J across Coulomb reversals (the samples' interpolant misses the kink; not judged)" if rev is not None else ""))
    else:
        gap = entry.lockstep_gap_rad
        eg = entry.model_energy_max_abs_J
        err = entry.max_abs_error_rad
        ref_tol = reference_tolerance(name, entry.integrator) if gap is None else None
        if ref_tol is not None:  # error-controlled: no twin, judged against the reference
            if err is None or err > ref_tol:
                problems.append(f"error-controlled run differs from the reference by {_e(err)} rad (> {ref_tol:g})")
        elif gap is None or gap > tol.lockstep_gap_rad:
            problems.append(f"lock-step gap {gap:.1e} rad" if gap is not None else "no lock-step twin")
        if eg is not None and eg > tol.engine_energy_J:
            problems.append(f"own energy differs from H by {eg:.1e} J")
        if static is not None and static.ok is False:
            problems.append("static check: " + (static.summary or "failed"))
        if ref_tol is not None:
            parts.append(f"error-controlled, within {_e(err)} rad of the reference (tolerance {ref_tol:g})")
        else:
            parts.append(f"lock-step gap {gap:.1e} rad" if gap is not None else "no lock-step twin")
        if eg is not None:
            parts.append(f"own energy within {eg:.1e} J of H")
        if err is not None and ref_tol is None:
            parts.append(f"integration error vs reference {err:.1e} rad")
    for scen, m in entry.scenarios.items():
        if m.stabilized is False:
            problems.append(f"{scen} not stabilized ({m.final_error_from_op_rad:.1e} rad at the end)")
        if m.tracked is False:
            problems.append(f"{scen} not tracked ({m.tracking_error_rad:.1e} rad from the trajectory > {tol.track_error_rad:g})")
    # the description's drive terms this engine cannot represent (or applies in another form), named apart
    # from the figures so a gap they cause is never read as a silent model error (harness.engines.ledger)
    notes = "".join(
        f"[{u.verdict}: {u.term} on {', '.join(u.joints)}, up to {u.largest:.3g}] " for u in (entry.ledger.unrepresented if entry.ledger else [])
    )
    return Verdict(not problems, notes + (("DISAGREES: " + "; ".join(problems)) if problems else "agrees: " + ", ".join(parts)))


def reference_tolerance(engine: str, integrator: str | None) -> float | None:
    """The registry's reference tolerance of an engine's error-controlled integrator, or None."""
    try:
        return engine_spec(engine).integrator(integrator).reference_tolerance_rad
    except KeyError:
        return None


def _e(v: float | None) -> str:
    """``v`` as ``1.2e-03``, or ``-`` when missing."""
    return "-" if v is None else f"{v:.1e}"
