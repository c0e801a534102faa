"""Lock-step twins: the symbolic model advanced with an engine's own integration scheme.

A twin runs the same zero-order-hold loop as every other simulator
(:func:`xval.harness.simulate.closed_loop`) but advances the symbolic model
with the scheme the engine uses, at the engine's step ``dt / substeps``, and
with the engine's own friction laws where they differ from the model's
(:func:`semi_implicit_step`).  The gap between an engine and its twin is then
model error only; the gap between the twin and the reference is integration
error only.  :func:`scheme_for` picks the twin of an engine's ``info()`` from
the engine registry.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from xval.harness.controller import LQController
from xval.harness.defaults import COULOMB_EPS
from xval.harness.metrics_dissipation import JointFriction
from xval.harness.results import RunResult
from xval.harness.scenarios import Scenario
from xval.harness.simulate import STEP_CHUNK, BudgetExceeded, RunConfig, closed_loop, command_fn, deadline_after, finish_trajectory
from xval.symbolic.model import CompiledModel


def scheme_for(engine_info: dict) -> str:
    """The lock-step scheme matching an engine's ``info()`` (from the engine registry); KeyError if none."""
    from xval.harness.engines.registry import twin_scheme

    scheme = twin_scheme(str(engine_info.get("name")), engine_info.get("integrator"))
    if scheme is None:
        raise KeyError(f"no lock-step scheme reproduces {engine_info.get('name')}'s {engine_info.get('integrator')}")
    return scheme


def run_lockstep(
    model: CompiledModel,
    controller: LQController | None,
    scenario: Scenario,
    cfg: RunConfig,
    scheme: str,
    *,
    name: str,
) -> RunResult:
    """The symbolic model advanced with an engine's own scheme at the engine's step.

    ``semi-implicit-euler``: ``qd += h qdd(q, qd, u); q += h qd`` (Bullet's
    step, Pinocchio's Euler, Drake's semi-explicit Euler);
    ``semi-implicit-euler-implicit-damping``: the same with the joint damping
    at the new velocity (MuJoCo's Euler, DART, Drake's discrete plant); in
    both, Coulomb friction is a joint impulse bounded by ``h Fs``
    (:func:`semi_implicit_step`).  The other schemes integrate the reference's
    regularised Coulomb law ``Fs tanh(qd / COULOMB_EPS)``.  ``rk4``: CasADi's fixed-step ``rk``
    integrator (classical 4-stage Runge–Kutta), ``substeps`` finite elements.
    ``rk2``: Drake's ``RungeKutta2Integrator``, the explicit trapezoid (Heun)
    ``x += h/2 (f(x) + f(x + h f(x)))`` with ``f`` the state derivative.
    ``implicit-euler``: backward Euler ``x1 = x0 + h f(x1)``, by CasADi's
    ``collocation`` integrator with one Radau point (Radau IIA of degree 1 is
    backward Euler; its Newton rootfinder solves each step), one finite element
    per engine step.  ``implicit-euler-half-steps``: the same with two
    backward-Euler steps of ``h/2`` per engine step, which is what Drake's
    ``ImplicitEulerIntegrator`` propagates (its default error estimate pairs
    one step of ``h`` with two of ``h/2`` and keeps the latter).
    """
    n = model.n
    h = cfg.dt / cfg.substeps
    command = command_fn(controller, scenario, model)
    fs = JointFriction.of_model(model).coulomb
    if scheme in ("semi-implicit-euler", "semi-implicit-euler-implicit-damping"):
        step = semi_implicit_step(model, h, implicit_damping=scheme.endswith("implicit-damping"))
        deadline: list[float | None] = [None]

        def advance(t0: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            if deadline[0] is None and cfg.timeout_s is not None:
                deadline[0] = deadline_after(cfg.timeout_s)
            q, qd = x[:n].copy(), x[n:].copy()
            for s in range(cfg.substeps):
                q, qd = step(q, qd, u)
                if (s + 1) % STEP_CHUNK == 0 and deadline[0] is not None and time.perf_counter() > deadline[0]:
                    raise BudgetExceeded  # a huge --substeps must not outrun --timeout
            return np.concatenate([q, qd])

    elif scheme == "rk4":
        import casadi as ca

        xdot = model.casadi_function("xdot")
        xs = ca.MX.sym("x", 2 * n)
        us = ca.MX.sym("u", n)
        integ = ca.integrator("twin_" + "".join(ch if ch.isalnum() else "_" for ch in name).replace("__", "_"), "rk", {"x": xs, "p": us, "ode": xdot(xs, _regularised(ca, us, xs[n:], fs), ca.DM(model.a))}, 0.0, cfg.dt, {"number_of_finite_elements": cfg.substeps})

        def advance(t0: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            return np.asarray(integ(x0=x, p=u)["xf"]).ravel()

    elif scheme == "rk2":
        f = model.state_derivative
        if fs.any():  # the reference's regularised Coulomb law (harness.defaults.COULOMB_EPS)
            f0 = f

            def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
                qd = x[n:]
                return f0(x, u + fs * (np.sign(qd) - np.tanh(qd / COULOMB_EPS)))
        rk2_deadline: list[float | None] = [None]

        def advance(t0: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            if rk2_deadline[0] is None and cfg.timeout_s is not None:
                rk2_deadline[0] = deadline_after(cfg.timeout_s)
            x = x.copy()
            for s in range(cfg.substeps):
                k1 = f(x, u)
                k2 = f(x + h * k1, u)
                x = x + (h / 2) * (k1 + k2)
                if (s + 1) % STEP_CHUNK == 0 and rk2_deadline[0] is not None and time.perf_counter() > rk2_deadline[0]:
                    raise BudgetExceeded  # a huge --substeps must not outrun --timeout
            return x

    elif scheme in ("implicit-euler", "implicit-euler-half-steps"):
        import casadi as ca

        per_step = 1 if scheme == "implicit-euler" else 2
        xdot = model.casadi_function("xdot")
        xs = ca.MX.sym("x", 2 * n)
        us = ca.MX.sym("u", n)
        be = ca.integrator(
            "twin_" + "".join(ch if ch.isalnum() else "_" for ch in name).replace("__", "_"),
            "collocation",
            {"x": xs, "p": us, "ode": xdot(xs, _regularised(ca, us, xs[n:], fs), ca.DM(model.a))},
            0.0,
            cfg.dt,
            {"collocation_scheme": "radau", "interpolation_order": 1, "number_of_finite_elements": per_step * cfg.substeps},
        )

        def advance(t0: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            return np.asarray(be(x0=x, p=u)["xf"]).ravel()

    else:
        raise ValueError(f"unknown scheme {scheme!r}")
    x0 = scenario.x0(model.op)
    traj, status, reason, t_div, wall = closed_loop(scenario, x0, cfg.dt, command, advance, cfg.timeout_s)
    info = {"name": name, "version": "xval", "integrator": scheme, "timestep": h, "settings": {}}
    return RunResult(name, scenario.name, status, reason, finish_trajectory(model, traj), wall, (len(traj.t) - 1) * cfg.substeps, info, t_div)


def _regularised(ca: Any, u: Any, qd: Any, fs: np.ndarray) -> Any:
    """CasADi ``u + Fs (sign(qd) - tanh(qd / COULOMB_EPS))``: the model's exact Coulomb term traded for the reference's regularised one."""
    if not fs.any():
        return u
    return u + ca.DM(fs) * (ca.sign(qd) - ca.tanh(qd / COULOMB_EPS))


def semi_implicit_step(model: CompiledModel, h: float, *, implicit_damping: bool) -> Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """One semi-implicit Euler step ``(q, qd, u) -> (q1, qd1)`` with an engine's own friction laws.

    Without Coulomb friction and (or) with explicit damping it is ``qd1 = qd + h qdd(q, qd, u)``,
    ``q1 = q + h qd1``.  ``implicit_damping``: the viscous term at the new velocity,
    ``(M + h D) (qd1 - qd) = h (u - bias(q, qd))`` (MuJoCo's Euler with its default ``eulerdamp``,
    DART's joint damping, Drake's discrete SAP step; measured to 1e-15).  Coulomb friction
    ``Fs``: :func:`coulomb_impulse` on the unconstrained velocities with ``M^-1`` (DART's
    Coulomb joint constraint and Bullet's velocity motor with force ``Fs``), in place of the
    model's ``Fs sign(qd)``.
    """
    from xval.harness.engines.base import coulomb_impulse

    fd, mass = model.forward_dynamics, model.mass_matrix
    friction = JointFriction.of_model(model)
    fs, fv = friction.coulomb, friction.viscous
    implicit = implicit_damping and bool(fv.any())

    def step(q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = fd(q, qd, u + fs * np.sign(qd) if fs.any() else u)
        if implicit or fs.any():
            M = mass(q)
        dv = h * np.linalg.solve(M + h * np.diag(fv), M @ a) if implicit else h * a
        v = qd + dv
        if fs.any():
            v = coulomb_impulse(np.linalg.inv(M), v, fs, h)
        return q + h * v, v

    return step
