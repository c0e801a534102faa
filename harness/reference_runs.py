"""xval's own simulators: the symbolic model integrated with error control.

* ``reference`` — scipy's ``ode('dopri5')`` (Hairer's DOPRI5), restarted at every
  control instant because the held input jumps there; with joint friction the
  dissipated work is integrated beside it (:mod:`xval.harness.reference_dissipation`);
* ``cvodes`` — the same model through CasADi's CVODES (cross-check only).

Both run on :func:`xval.harness.simulate.closed_loop`, like every simulator.
"""

from __future__ import annotations

import numpy as np

from xval.harness.controller import LQController
from xval.harness.interval_dopri5 import IntervalDopri5
from xval.harness.defaults import COULOMB_EPS
from xval.harness.metrics_dissipation import JointFriction
from xval.harness.reference_dissipation import SETTING, reference_dissipation, reference_friction, reference_rhs
from xval.harness.results import RunResult
from xval.harness.scenarios import Scenario
from xval.harness.simulate import RunConfig, closed_loop, command_fn, finish_trajectory, timed_out
from xval.symbolic.model import CompiledModel

#: Reference tolerances: tightening them tenfold moves the lq trajectory by
#: less than 1e-12 rad on this model (see tests/test_reference.py).
REF_RTOL = 1.0e-12
REF_ATOL = 1.0e-14


def run_reference(
    model: CompiledModel,
    controller: LQController | None,
    scenario: Scenario,
    cfg: RunConfig,
    *,
    rtol: float = REF_RTOL,
    atol: float = REF_ATOL,
    name: str = "reference",
    dissipated_work: bool = True,
) -> RunResult:
    """The symbolic model integrated by adaptive Dormand–Prince (DOPRI5).

    Coulomb friction ``Fs sign(qd)`` is integrated regularised, ``Fs tanh(qd / COULOMB_EPS)``
    (:data:`xval.harness.defaults.COULOMB_EPS`): the exact law is discontinuous at ``qd = 0``.
    ``dissipated_work``: integrate the friction's work W_d beside the run into ``trajectory.dissipated``
    (:mod:`xval.harness.reference_dissipation`; None without friction or after a timeout).
    """
    n = model.n
    held = np.zeros(n)
    f = reference_rhs(model, reference_friction(model))   # Fs tanh(qd / COULOMB_EPS) in place of the model's Fs sign(qd)
    solver = IntervalDopri5(lambda y: f(y, held), 2 * n, rtol=rtol, atol=atol)   # a Ctrl-C in f stops it
    command = command_fn(controller, scenario, model)
    evals = [0]

    def advance(t0: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        held[:] = u
        y = solver.integrate(x, t0, t0 + cfg.dt)
        if y is None:
            raise FloatingPointError(f"DOPRI5 failed with code {solver.return_code}")
        evals[0] += 1
        return y

    x0 = scenario.x0(model.op)
    traj, status, reason, t_div, wall = closed_loop(scenario, x0, cfg.dt, command, advance, cfg.timeout_s)
    info = {
        "name": name,
        "version": "scipy " + __import__("scipy").__version__,
        "integrator": "dopri5 (Dormand-Prince 5(4), adaptive, error control)",
        "timestep": None,
        "settings": {
            "rtol": {"value": rtol, "default": 1e-6, "why": "tight enough that tightening tenfold changes the trajectory by < 1e-9 rad"},
            "atol": {"value": atol, "default": 1e-12, "why": "same as rtol"},
            "restart": {"value": "every control instant", "default": None, "why": "the held input jumps there; restarting keeps the error control honest"},
        },
        "backend": model.backend,
    }
    traj = finish_trajectory(model, traj)
    # W_d integrated beside this integration (same f, held u, tolerances; None without friction);
    # not after a timeout, whose budget it would double
    diss = reference_dissipation(model, traj, cfg.dt, rtol=rtol, atol=atol) if dissipated_work and not timed_out(status, reason) else None
    if diss is not None:
        traj.dissipated = diss.work
        info["settings"]["dissipated_work"] = SETTING
    return RunResult(name, scenario.name, status, reason, traj, wall, evals[0], info, t_div)


def run_cvodes(model: CompiledModel, controller: LQController | None, scenario: Scenario, cfg: RunConfig, *, tol: float = 1e-13) -> RunResult:
    """The symbolic model through CasADi's CVODES, called once per control interval.

    CVODES runs its Adams–Moulton method (the problem is not stiff): at
    rtol 1e-13 it matches DOPRI5 to ~2e-10 rad on the passive fall, where BDF
    at 1e-12 only reaches ~8e-9 rad, and it is faster.
    """
    import casadi as ca

    n = model.n
    xdot = model.casadi_function("xdot")
    x = ca.MX.sym("x", 2 * n)
    u = ca.MX.sym("u", n)
    a = ca.DM(model.a)
    fs = ca.DM(JointFriction.of_model(model).coulomb)
    qd = x[n:]
    # the same regularised Coulomb law as run_reference (harness.defaults.COULOMB_EPS); 0 without Coulomb friction
    u_eff = u + fs * (ca.sign(qd) - ca.tanh(qd / COULOMB_EPS))
    integ = ca.integrator("ref_cvodes", "cvodes", {"x": x, "p": u, "ode": xdot(x, u_eff, a)}, 0.0, cfg.dt, {"abstol": tol * 1e-2, "reltol": tol, "max_num_steps": 100000, "linear_multistep_method": "adams"})
    command = command_fn(controller, scenario, model)

    def advance(t0: float, xk: np.ndarray, uk: np.ndarray) -> np.ndarray:
        return np.asarray(integ(x0=xk, p=uk)["xf"]).ravel()

    x0 = scenario.x0(model.op)
    traj, status, reason, t_div, wall = closed_loop(scenario, x0, cfg.dt, command, advance, cfg.timeout_s)
    info = {"name": "cvodes", "version": "casadi " + ca.__version__, "integrator": "CVODES (Adams)", "timestep": None, "settings": {"reltol": {"value": tol, "default": 1e-6, "why": "cross-check of the reference"}, "linear_multistep_method": {"value": "adams", "default": "bdf", "why": "the problem is not stiff; Adams is more accurate per step here"}}}
    return RunResult("cvodes", scenario.name, status, reason, finish_trajectory(model, traj), wall, len(traj.t) - 1, info, t_div)
