"""Drake's integrators: which of the ``Simulator``'s schemes each name is, how the adapter sets it, and why.

Integrators (``integrator=``), each Drake's own:

* ``"rk3"`` (default, Drake's default): ``RungeKutta3Integrator``, error
  controlled, on a continuous plant (``time_step = 0``).  No lock-step twin:
  it is compared against the reference, with its target accuracy recorded.
* ``"rk2"``: ``RungeKutta2Integrator``, fixed step ``h``: explicit
  trapezoid (Heun), ``x1 = x0 + h/2 (f(x0) + f(x0 + h f(x0)))``
  (Butcher tableau 0 | ; 1 | 1 ; 1/2 1/2 in runge_kutta2_integrator.h).
* ``"semi-explicit-euler"``: ``SemiExplicitEulerIntegrator``, fixed step:
  ``v += h vdot(q, v); q += h v`` (symplectic Euler, which this project calls
  semi-implicit Euler).
* ``"implicit-euler"``: ``ImplicitEulerIntegrator``, fixed step.  With its
  default error estimation (``use_implicit_trapezoid_error_estimation`` off,
  not settable from Python) Drake takes one backward-Euler step of ``h`` for
  the error estimate and *propagates two backward-Euler steps of h/2*
  (``AttemptStepPaired`` in implicit_euler_integrator.cc).  Its Newton
  iteration stops at a tolerance set by the target accuracy, even in fixed-step
  mode, so the accuracy is tightened (below).
* ``"discrete"``: a discrete plant (``time_step = h``), stepped by the plant
  itself (no integrator; see :mod:`xval.harness.engines.drake`).

Settings that differ from ``SimulatorConfig``'s defaults (runge_kutta3, error
control on, maximum step 0.1 s, target accuracy 1e-4) are set here and listed
by :func:`integrator_settings`: the scheme, fixed-step mode, the maximum step
size and the target accuracy.
"""

from __future__ import annotations

from typing import Any

from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

from xval.harness.engines.base import Setting

#: Integrator name -> Drake integration scheme (``GetIntegrationSchemes()``), None for the discrete plant.
INTEGRATORS: dict[str, str | None] = {
    "rk3": "runge_kutta3",
    "rk2": "runge_kutta2",
    "semi-explicit-euler": "semi_explicit_euler",
    "implicit-euler": "implicit_euler",
    "discrete": None,
}
FIXED_STEP: frozenset[str] = frozenset({"rk2", "semi-explicit-euler", "implicit-euler"})
_DEFAULT_SCHEME = "runge_kutta3"  # SimulatorConfig() defaults
_DEFAULT_MAX_STEP = 0.1
_DEFAULT_ACCURACY = 1.0e-4
#: Target accuracy of the error-controlled RK3.  Measured on the 2 s passive
#: run at h = 8.4 ms: max |q - q_ref| 8.8e-4 rad at Drake's default 1e-4,
#: 1.5e-5 at 1e-6, 1.6e-7 at 1e-8, 1.6e-9 at 1e-10 (about 16 x the accuracy).
RK3_ACCURACY = 1.0e-8
#: Newton tolerance of the implicit Euler, through its accuracy setting: at the
#: integrator's own 0.1 the two-half-step result is ~1e-5 rad off the exact
#: backward-Euler root; at 1e-12 the lock-step gap is < 1e-10 rad.
IMPLICIT_ACCURACY = 1.0e-12


def set_integrator(simulator: Simulator, integrator: str, h: float) -> Any | None:
    """Give ``simulator`` the integrator named ``integrator`` with step ``h`` (s); it, or None for the discrete plant."""
    scheme = INTEGRATORS[integrator]
    if scheme is None:
        return None
    integ = ResetIntegratorFromFlags(simulator, scheme, h)
    if integrator in FIXED_STEP:
        integ.set_fixed_step_mode(True)  # exactly one step of h per engine step
    if integrator == "rk3":
        integ.set_target_accuracy(RK3_ACCURACY)
    elif integrator == "implicit-euler":
        integ.set_target_accuracy(IMPLICIT_ACCURACY)
    return integ


def integrator_settings(integrator: str, h: float) -> dict[str, Setting]:
    """The settings :func:`set_integrator` makes that differ from Drake's defaults ({} for the discrete plant)."""
    scheme = INTEGRATORS[integrator]
    if scheme is None:
        return {}
    s: dict[str, Setting] = {}
    if scheme != _DEFAULT_SCHEME:
        s["integration_scheme"] = {"value": scheme, "default": _DEFAULT_SCHEME, "why": "chosen by the caller"}
    s["max_step_size"] = {
        "value": h,
        "default": _DEFAULT_MAX_STEP,
        "why": "the engine step (the fixed step for fixed-step integrators; an upper bound for RK3)",
    }
    if integrator in FIXED_STEP:
        s["fixed_step_mode"] = {"value": True, "default": False, "why": "one step of exactly h per engine step, for the lock-step twin"}
    if integrator == "rk3":
        s["accuracy"] = {
            "value": RK3_ACCURACY,
            "default": _DEFAULT_ACCURACY,
            "why": "compared against the reference: the default left 8.8e-4 rad on the passive run, 1e-8 leaves 1.6e-7 rad",
        }
    elif integrator == "implicit-euler":
        s["accuracy"] = {
            "value": IMPLICIT_ACCURACY,
            "default": _DEFAULT_ACCURACY,
            "why": "sets the Newton tolerance even in fixed-step mode; looser leaves the step ~1e-5 rad off the backward-Euler root",
        }
    return s
