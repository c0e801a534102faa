"""Discrete linearization at the operating point: symbolic model against each engine's one-step map.

The symbolic side starts from the compiled model's continuous ``(A, B)`` at
the operating point (``tau = 0``; the upright pendulum is an equilibrium) and
takes the exact Jacobian of one step of the engine's integrator:

* ``"euler"`` (MuJoCo's default; DART's and Bullet's only scheme), the
  semi-implicit step ``qd' = qd + h qdd``, ``q' = q + h qd'``, whose Jacobian
  is, with ``A = [[0, I], [A21, A22]]`` and ``B = [[0], [B2]]``::

      Ad = [[I + h^2 A21, h I + h^2 A22],     Bd = [[h^2 B2],
            [h A21,       I + h A22    ]]           [h B2  ]]

* ``"rk4"`` (MuJoCo's classical RK4 with the force held over the step): the
  Jacobian of the RK4 step map, built symbolically with CasADi from the
  compiled model's ``xdot`` function and differentiated exactly (no finite
  differences on the symbolic side).

Engine side:

* MuJoCo: ``mujoco.mjd_transitionFD`` (centred differences) for ``A``
  (with RK4, which ``mjd_transitionFD`` rejects, by hand as below).  Its
  state for hinge joints is ``[qpos, qvel]`` (no activations here), mapped to
  the description's order by joint name.  Its ``B`` is with respect to
  ``ctrl`` and needs actuators; the committed MJCF has none (``nu = 0``), so
  ``B`` comes from centred differences of ``mj_step`` in ``qfrc_applied``
  instead (always, for the same meaning as the other engines).  ``A`` is also
  computed that way by hand as a cross-check of the two MuJoCo paths.
* DART and Bullet: centred differences of one step through the adapter
  (``reset(x)``, ``apply(tau)``, ``step(1)``, ``state()``), compared with the
  Euler discretization (their integrator).

Reported per engine: ``max|Ad_engine - Ad_symbolic|`` and the same for ``B``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from harness.engines import ENGINES, open_engine
from symbolic.description import load_description
from symbolic.errors import EngineUnavailable, UsageError
from symbolic.model import CompiledModel, load_model
from harness.jsonable import to_jsonable

#: Default step: the paper's control period 8.4 ms divided into 8 engine steps.
DEFAULT_TIMESTEP = 0.0084 / 8
#: Symbolic discretizations available, by MuJoCo integrator name.
DISCRETIZATIONS = ("euler", "rk4")


# ---------------------------------------------------------------------- symbolic side
def discretize_euler(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact Jacobian of one semi-implicit Euler step from continuous ``(A, B)`` (``A = [[0, I], [A21, A22]]``)."""
    n2 = A.shape[0]
    n = n2 // 2
    A21, A22, B2 = A[n:, :n], A[n:, n:], B[n:, :]
    I = np.eye(n)
    Ad = np.block([[I + h * h * A21, h * I + h * h * A22], [h * A21, I + h * A22]])
    Bd = np.vstack([h * h * B2, h * B2])
    return Ad, Bd


def discretize_rk4(model: CompiledModel, h: float, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Exact Jacobian of one classical RK4 step (force held) at ``x0`` (default the operating point), by CasADi AD.

    ``B`` has the actuated columns.
    """
    import casadi as ca

    n = model.n
    act = list(model.actuated)
    f = model.casadi_function("xdot")
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", len(act))
    tau = ca.SX.zeros(n)
    for c, j in enumerate(act):
        tau[j] = u[c]
    a = ca.DM(model.a)
    k1 = f(x, tau, a)
    k2 = f(x + (h / 2) * k1, tau, a)
    k3 = f(x + (h / 2) * k2, tau, a)
    k4 = f(x + h * k3, tau, a)
    xn = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    jac = ca.Function("rk4_jac", [x, u], [ca.jacobian(xn, x), ca.jacobian(xn, u)])
    x0 = model.op if x0 is None else np.asarray(x0, dtype=float)
    Ad, Bd = jac(x0, np.zeros(len(act)))
    return np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float)


def symbolic_discrete(model: CompiledModel, h: float, integrator: str) -> tuple[np.ndarray, np.ndarray, str]:
    """``(Ad, Bd, method)`` of the symbolic model for an integrator of :data:`DISCRETIZATIONS`."""
    if integrator == "euler":
        A, B = model.linearization()
        return (*discretize_euler(A, B, h), "semi-implicit Euler step Jacobian, closed form from the symbolic continuous (A, B)")
    if integrator == "rk4":
        return (*discretize_rk4(model, h), "RK4 step map of the compiled xdot, Jacobian by CasADi automatic differentiation")
    raise UsageError(f"linearization check: integrator {integrator!r} not supported; expected one of {', '.join(DISCRETIZATIONS)}")


# ---------------------------------------------------------------------- engine side
def _central_differences(
    step: Any, x0: np.ndarray, tau0: np.ndarray, act: Sequence[int], eps_x: float, eps_u: float
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of a one-step map ``step(x, tau)`` in x and in the actuated torques, by centred differences."""
    n = len(x0) // 2
    Ad = np.empty((2 * n, 2 * n))
    for i in range(2 * n):
        dx = np.zeros(2 * n)
        dx[i] = eps_x
        Ad[:, i] = (step(x0 + dx, tau0) - step(x0 - dx, tau0)) / (2 * eps_x)
    Bd = np.empty((2 * n, len(act)))
    for c, j in enumerate(act):
        du = np.zeros(n)
        du[j] = eps_u
        Bd[:, c] = (step(x0, tau0 + du) - step(x0, tau0 - du)) / (2 * eps_u)
    return Ad, Bd


def _fd_step(eng: Any, x0: np.ndarray, act: Sequence[int], eps_x: float, eps_u: float) -> tuple[np.ndarray, np.ndarray]:
    """Centred differences of one adapter step: ``reset(x)``, ``apply(tau)``, ``step(1)``, ``state()``."""
    n = len(x0) // 2
    tau0 = np.zeros(n)

    def step(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        eng.apply(tau)
        eng.reset(x[:n], x[n:])
        eng.step(1)
        q, qd = eng.state()
        return np.concatenate([q, qd])

    Ad, Bd = _central_differences(step, x0, tau0, act, eps_x, eps_u)
    eng.apply(tau0)
    return Ad, Bd


def _mujoco(eng: Any, x0: np.ndarray, act: Sequence[int], eps_x: float, eps_u: float) -> dict[str, Any]:
    """MuJoCo: ``mjd_transitionFD`` for A; B (and a second A) by centred differences of ``mj_step`` in ``qfrc_applied``."""
    import mujoco

    m, d = eng.model, eng.data
    n = len(x0) // 2
    dadr = eng.dof_addresses
    qadr = eng.qpos_addresses
    if m.nq != m.nv:
        raise UsageError("linearization check: the MJCF has ball or free joints (nq != nv); only hinge/slide joints are supported")
    eng.apply(np.zeros(n))
    eng.reset(x0[:n], x0[n:])
    rk4 = int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4)
    A_mjd = None
    if not rk4:  # mjd_transitionFD raises "RK4 integrator is not supported"
        nx = 2 * m.nv + m.na
        A_full = np.zeros((nx, nx))
        B_full = np.zeros((nx, m.nu))
        mujoco.mjd_transitionFD(m, d, eps_x, True, A_full, None if m.nu == 0 else B_full, None, None)
        idx = np.concatenate([dadr, m.nv + dadr])  # tangent-space position index = dof index for hinge/slide
        A_mjd = A_full[np.ix_(idx, idx)]
    # By hand: reset the full state, set qfrc_applied, one mj_step.
    scratch = mujoco.MjData(m)

    def step(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(m, scratch)
        scratch.qpos[qadr] = x[:n]
        scratch.qvel[dadr] = x[n:]
        scratch.qfrc_applied[dadr] = tau
        mujoco.mj_step(m, scratch)
        return np.concatenate([scratch.qpos[qadr], scratch.qvel[dadr]])

    tau0 = np.zeros(n)
    A_hand, Bd = _central_differences(step, x0, tau0, act, eps_x, eps_u)
    if A_mjd is None:
        method_A = (
            f"mjd_transitionFD does not support RK4 (MuJoCo {mujoco.__version__}): centred differences of mj_step "
            f"(RK4) in [qpos, qvel], eps={eps_x:g}"
        )
    else:
        method_A = f"mujoco.mjd_transitionFD(eps={eps_x:g}, centred); state [qpos, qvel], na = {int(m.na)}"
    return {
        "Ad": A_hand if A_mjd is None else A_mjd,
        "Bd": Bd,
        "A_by_hand": A_hand,
        "nu": int(m.nu),
        "method_A": method_A,
        "method_B": (
            f"the MJCF has no actuators (nu = 0), so mjd_transitionFD gives no B: centred differences of mj_step "
            f"in qfrc_applied (eps={eps_u:g} N m)"
            if m.nu == 0
            else f"centred differences of mj_step in qfrc_applied (eps={eps_u:g} N m); the MJCF's {int(m.nu)} "
            "actuators' B (w.r.t. ctrl) is not used"
        ),
    }


# ---------------------------------------------------------------------- entry point
def run_linearization_check(
    desc_path: str | Path,
    timestep: float = DEFAULT_TIMESTEP,
    *,
    integrator: str = "euler",
    engines: Sequence[str] = ENGINES,
    eps_x: float = 1e-5,
    eps_u: float = 1e-3,
) -> dict[str, Any]:
    """Compare the symbolic discrete ``(Ad, Bd)`` at the operating point with each engine's.

    Parameters
    ----------
    desc_path : str or Path
        The robot description (TOML).
    timestep : float
        Engine step ``h``, s.
    integrator : str
        MuJoCo's integrator, ``"euler"`` or ``"rk4"``; DART and Bullet
        always use semi-implicit Euler and are compared with the Euler
        discretization.
    engines : sequence of str
        Engines to compare.
    eps_x, eps_u : float
        Centred-difference steps in the state (rad, rad/s) and in the force
        (N m).  ``eps_x = 1e-5`` balances truncation (~1e-12 at 1e-5, growing
        as eps^2: 1e-10 at 1e-4) against roundoff in the positions (q ~ pi/2:
        ~1e-10 at 1e-6); the step map is affine in the force for Euler, so
        ``eps_u`` only sets roundoff.

    Returns
    -------
    dict
        JSON-serializable: ``timestep``, ``integrator``, ``op``, ``actuated``,
        ``symbolic`` (``Ad``, ``Bd`` and ``method`` per discretization used)
        and ``engines``: per engine ``available``, ``A_max_abs_diff``,
        ``B_max_abs_diff``, the engine's ``Ad``, ``Bd``, the reference
        discretization and the methods; ``time_s``.
    """
    t0 = time.perf_counter()
    if integrator not in DISCRETIZATIONS:
        raise UsageError(f"linearization check: integrator {integrator!r} not supported; expected one of {', '.join(DISCRETIZATIONS)}")
    desc = load_description(desc_path)
    model = load_model(desc_path)
    h = float(timestep)
    x0 = np.asarray(model.op, dtype=float)
    act = list(model.actuated)
    sym: dict[str, dict[str, Any]] = {}
    for scheme in sorted({integrator, "euler"} if any(e != "mujoco" for e in engines) else {integrator}):
        Ad, Bd, method = symbolic_discrete(model, h, scheme)
        sym[scheme] = {"Ad": Ad, "Bd": Bd, "method": method}

    out_engines: dict[str, dict[str, Any]] = {}
    for name in engines:
        scheme = integrator if name == "mujoco" else "euler"
        te = time.perf_counter()
        try:
            eng = open_engine(name, desc, timestep=h, integrator=scheme if name == "mujoco" else None)
        except EngineUnavailable as exc:
            out_engines[name] = {"available": False, "reason": exc.reason, "install": exc.install}
            continue
        try:
            if name == "mujoco":
                r = _mujoco(eng, x0, act, eps_x, eps_u)
            else:
                Ad, Bd = _fd_step(eng, x0, act, eps_x, eps_u)
                r = {
                    "Ad": Ad,
                    "Bd": Bd,
                    "method_A": f"centred differences of one adapter step (reset, apply, step(1), state), eps={eps_x:g}",
                    "method_B": f"centred differences of one adapter step in the applied force, eps={eps_u:g} N m",
                }
            info = eng.info()
        finally:
            eng.close()
        ref = sym[scheme]
        r["available"] = True
        r["reference"] = scheme
        r["A_max_abs_diff"] = float(np.abs(r["Ad"] - ref["Ad"]).max())
        r["B_max_abs_diff"] = float(np.abs(r["Bd"] - ref["Bd"]).max())
        r["A_max_abs"] = float(np.abs(ref["Ad"]).max())
        r["B_max_abs"] = float(np.abs(ref["Bd"]).max())
        # Ad is I + O(h): the difference relative to the part a step adds.
        r["A_rel_to_step"] = r["A_max_abs_diff"] / float(np.abs(ref["Ad"] - np.eye(len(x0))).max())
        r["B_rel"] = r["B_max_abs_diff"] / r["B_max_abs"]
        if "A_by_hand" in r:
            r["A_by_hand_max_abs_diff"] = float(np.abs(r["A_by_hand"] - ref["Ad"]).max())
            r["A_mjd_vs_by_hand"] = float(np.abs(r["A_by_hand"] - r["Ad"]).max())
        r["integrator"] = info.get("integrator")
        r["version"] = info.get("version")
        r["time_s"] = time.perf_counter() - te
        out_engines[name] = r

    result = {
        "description": str(desc_path),
        "robot": desc.name,
        "timestep": h,
        "integrator": integrator,
        "op": x0,
        "actuated": act,
        "eps_x": eps_x,
        "eps_u": eps_u,
        "symbolic": sym,
        "engines": out_engines,
        "time_s": time.perf_counter() - t0,
    }
    return to_jsonable(result)


def format_summary(result: dict[str, Any]) -> str:
    """A few lines: max abs differences of Ad and Bd per engine."""
    lines = [
        f"discrete linearization at the operating point, h = {result['timestep']:.6g} s, MuJoCo integrator {result['integrator']}",
        f"{'engine':8}  {'reference':9}  {'max|dAd|':>9}  {'max|dBd|':>9}",
    ]
    for name, r in result["engines"].items():
        if not r.get("available"):
            lines.append(f"{name:8}  unavailable ({r['install']})")
            continue
        lines.append(f"{name:8}  {r['reference']:9}  {r['A_max_abs_diff']:9.1e}  {r['B_max_abs_diff']:9.1e}")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    from symbolic.model import DEFAULT_ROBOT

    args = sys.argv[1:]
    print(format_summary(run_linearization_check(args[0] if args else DEFAULT_ROBOT)))
    print(format_summary(run_linearization_check(args[0] if args else DEFAULT_ROBOT, integrator="rk4", engines=("mujoco",))))
