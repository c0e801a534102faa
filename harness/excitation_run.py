"""An excitation tracked in one engine: the data identification regresses on.

The actuated joints track the excitation under computed torque with the
free joints' coupling (collocated partial feedback linearisation: the
commanded actuated acceleration ``v`` fixes the free joints' acceleration
through ``M_ff qdd_f = -(M_fa v + F_f)``); the free joints get no torque.
Torques are held over each control period ``dt``, the engine steps
``dt / substeps`` at a time.

The acceleration paired with the state and torque at the start of each
period comes, by the engine's registry capabilities, from

1. its own forward dynamics at that state with the held torque
   (``forward_acceleration``), where it has one;
2. else its ``acceleration()`` after the period's first step (computed at
   the step's starting state);
3. else the forward difference of ``qd`` over that first step, which is
   exactly the acceleration a semi-implicit Euler step used
   (``qd+ = qd + h qdd(q, qd)``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from xval.harness.excitation import Excitation
from xval.symbolic.description import RobotDescription
from xval.symbolic.model import CompiledModel

#: Tracking gains of the computed-torque outer loop, 1/s^2 and 1/s.
KP = 100.0
KD = 20.0
SOURCES = {
    "own": "the engine's own forward dynamics at the period's starting state, with the held torque",
    "step": "the engine's acceleration of the period's first step (at the step's starting state)",
    "difference": "forward difference of qd over the period's first engine step",
}


@dataclass
class ExcitationRun:
    """One engine's run: per control period k, the state at its start, the held torque and the paired acceleration.

    ``q``, ``qd``: (K + 1, n) at t_k = k dt (the last row is the final state);
    ``tau``: (K, n) held over [t_k, t_k+1) (zero on the free joints); ``qdd``:
    (K, n) the engine's acceleration at (q_k, qd_k, tau_k); ``qdd_source``
    says where it came from; ``actuated`` lists the actuated joints.
    """

    engine: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    qdd: np.ndarray
    qdd_source: str
    info: dict[str, Any]
    wall_s: float
    actuated: tuple[int, ...] = ()


def tracking_torque(model: CompiledModel, ex: Excitation, q: np.ndarray, qd: np.ndarray, qa_d: np.ndarray, qda_d: np.ndarray,
                    qdda_d: np.ndarray) -> np.ndarray:
    """Computed torque on the actuated joints (free joints' torque 0), shape (n,), N m or N."""
    a, f = list(ex.actuated), list(ex.free)
    M = model.mass_matrix(q)
    F = model.bias(q, qd)
    v = qdda_d + KD * (qda_d - qd[a]) + KP * (qa_d - q[a])
    tau = np.zeros(model.n)
    if f:
        qddf = np.linalg.solve(M[np.ix_(f, f)], -(M[np.ix_(f, a)] @ v + F[f]))
        tau[a] = M[np.ix_(a, a)] @ v + M[np.ix_(a, f)] @ qddf + F[a]
    else:
        tau[a] = M[np.ix_(a, a)] @ v + F[a]
    return tau


def run_excitation(engine_name: str, desc: RobotDescription, model: CompiledModel, ex: Excitation, *, duration: float, dt: float,
                   substeps: int, integrator: str | None = None) -> ExcitationRun:
    """Track the excitation in one engine for ``duration`` s at control period ``dt`` s; see the module notes."""
    from xval.harness.engines import open_engine
    from xval.harness.engines.registry import engine_spec
    from xval.harness.isolation import heartbeat

    own = engine_spec(engine_name).capabilities.own_forward_dynamics
    h = dt / substeps
    eng = open_engine(engine_name, desc, timestep=h, integrator=integrator)
    K = int(round(duration / dt))
    n = model.n
    Q, QD = np.zeros((K + 1, n)), np.zeros((K + 1, n))
    U, QDD = np.zeros((K, n)), np.zeros((K, n))
    used: set[str] = set()
    start = time.perf_counter()
    try:
        eng.apply(np.zeros(n))
        eng.reset(ex.q_start, np.zeros(n))
        q, qd = eng.state()
        for k in range(K):
            Q[k], QD[k] = q, qd
            u = tracking_torque(model, ex, q, qd, *ex.desired(k * dt))
            U[k] = u
            eng.apply(u)
            acc = eng.forward_acceleration(q, qd, u) if own else None
            kind = "own"
            eng.step(1)
            if acc is None:
                acc, kind = eng.acceleration(), "step"
            if acc is None:
                acc, kind = (eng.state()[1] - qd) / h, "difference"
            used.add(kind)
            QDD[k] = acc
            if substeps > 1:
                eng.step(substeps - 1)
            q, qd = eng.state()
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(acc))):
                raise FloatingPointError(f"{engine_name}: state became NaN at t = {(k + 1) * dt:.3f} s")
            heartbeat()
        Q[K], QD[K] = q, qd
        info = eng.info()
    finally:
        eng.close()
    info = {k: v for k, v in info.items() if k in ("name", "version", "integrator", "timestep", "model_path", "settings")}
    info["substeps"] = substeps
    source = "; ".join(SOURCES[k] for k in SOURCES if k in used)
    return ExcitationRun(engine_name, np.arange(K + 1) * dt, Q, QD, U, QDD, source, info, time.perf_counter() - start, tuple(ex.actuated))
