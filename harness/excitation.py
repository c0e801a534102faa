"""Exciting trajectories for identification, and their execution in every engine.

The actuated joints 1 and 2 follow finite Fourier series (Swevers et al.)::

    q_j(t)   = q0_j + c_j + sum_l  a_jl/(w l) sin(w l t) - b_jl/(w l) cos(w l t)
    qd_j(t)  =              sum_l  a_jl cos(w l t) + b_jl sin(w l t)

with ``w = 2 pi f0`` (f0 = 0.1 Hz, one period in a 10 s run), ``c_j`` chosen so
that ``q_j(0) = q0_j``, and the linear constraints ``sum_l a_jl = 0`` (rest at
t = 0) and ``sum_l l b_jl = 0`` (zero acceleration at t = 0).  The pendulum
joints 3 and 4 are free (zero torque); the run starts with the pendulum
hanging (q3 = -pi/2, q4 = 0), well away from the spherical joint's singularity
at q4 = +-pi/2.

Optimisation proxy
------------------
Simulating the engines' tracking loop inside IPOPT would be far too slow, so
the coefficients minimise the conditioning of a *proxy* regressor: the
dynamic-model regressor ``phi_d`` stacked at the points of a coarse grid
(h = 0.1 s) along the commanded arm trajectory, with the pendulum states
obtained from a fixed-step RK4 simulation (same grid) of the pendulum driven by
the commanded arm motion (perfect tracking assumed).  The whole simulation
is a CasADi expression of the coefficients, so IPOPT gets exact gradients.
The smooth objective is ``log tr(A) + log tr(A^-1)`` with ``A = Y^T Y``, which
bounds ``cond(A) = cond(Y)^2`` from above (``cond(A) <= tr(A) tr(A^-1) <= n^2
cond(A)``); the reported numbers are the true ``cond(Y)`` (2-norm) of the
proxy regressor before and after.  Constraints: joint speed ``|qd_j| <=
QD_MAX`` and arm torque ``|tau_j| <= TAU_MAX`` on the grid, and a bounded
pendulum swing (``|q4| <= Q4_MAX``, ``|q3 + pi/2| <= Q3_SWING``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from symbolic.model import CompiledModel

#: Control period (List 5 of the paper), s.
DT = 0.0084
F0 = 0.1          # Hz, base frequency
HARMONICS = 5
DURATION = 10.0   # s, one period of the base frequency
QD_MAX = 1.5      # rad/s, joint speed bound (arm joints)
TAU_MAX = 5.0     # N m, arm torque bound
Q4_MAX = 0.8      # rad, keeps the spherical joint far from q4 = +-pi/2
Q3_SWING = 1.0    # rad, |q3 + pi/2|
GRID_H = 0.1      # s, grid of the optimisation proxy
#: Start: arm at the paper's operating point, pendulum hanging.
Q_START = np.array([0.0, math.pi / 2, -math.pi / 2, 0.0])
#: Tracking gains (computed torque outer loop), 1/s^2 and 1/s.
KP = 100.0
KD = 20.0


@dataclass
class Excitation:
    """Fourier coefficients of the arm joints: ``a``, ``b`` of shape (2, HARMONICS)."""

    a: np.ndarray
    b: np.ndarray
    q0: np.ndarray = field(default_factory=lambda: Q_START[:2].copy())
    f0: float = F0
    cond_before: float = math.nan
    cond_after: float = math.nan
    info: dict[str, Any] = field(default_factory=dict)

    def _c(self) -> np.ndarray:
        w = 2 * math.pi * self.f0
        ls = np.arange(1, self.a.shape[1] + 1)
        return (self.b / (w * ls)).sum(axis=1)

    def desired(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commanded (q, qd, qdd) of joints 1-2 at time(s) ``t``; each (..., 2)."""
        t = np.asarray(t, dtype=float)[..., None, None]
        w = 2 * math.pi * self.f0
        ls = np.arange(1, self.a.shape[1] + 1)
        s, c = np.sin(w * ls * t), np.cos(w * ls * t)
        q = self.q0 + self._c() + (self.a / (w * ls) * s - self.b / (w * ls) * c).sum(-1)
        qd = (self.a * c + self.b * s).sum(-1)
        qdd = (-self.a * w * ls * s + self.b * w * ls * c).sum(-1)
        return q, qd, qdd

    def as_dict(self) -> dict[str, Any]:
        return {"f0_Hz": self.f0, "harmonics": int(self.a.shape[1]), "q0": self.q0.tolist(), "a": self.a.tolist(), "b": self.b.tolist(),
                "cond_before": self.cond_before, "cond_after": self.cond_after, **self.info}


def _proxy(model: CompiledModel, x: Any, ca: Any, duration: float, h: float) -> tuple[Any, Any, Any]:
    """CasADi expressions of the proxy: stacked regressor, arm speeds, arm torques and pendulum angles."""
    Mf, Ff, phif = model.casadi_function("M"), model.casadi_function("F"), model.casadi_function("phi_d")
    p = ca.DM(model.a)
    H = HARMONICS
    w = 2 * math.pi * F0
    A = ca.reshape(x[: 2 * H], 2, H)
    B = ca.reshape(x[2 * H :], 2, H)
    ls = np.arange(1, H + 1)
    cvec = ca.sum2(B / ca.DM(np.tile(w * ls, (2, 1))))

    def arm(t: float) -> tuple[Any, Any, Any]:
        s = ca.DM(np.sin(w * ls * t)).T
        c = ca.DM(np.cos(w * ls * t)).T
        wl = ca.DM(w * ls).T
        q = ca.DM(Q_START[:2]) + cvec + ca.sum2((A * ca.repmat(s / wl, 2, 1)) - (B * ca.repmat(c / wl, 2, 1)))
        qd = ca.sum2(A * ca.repmat(c, 2, 1) + B * ca.repmat(s, 2, 1))
        qdd = ca.sum2(-A * ca.repmat(wl * s, 2, 1) + B * ca.repmat(wl * c, 2, 1))
        return q, qd, qdd

    def pend_state(t: float, xp: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
        """Full (q, qd), the commanded arm acceleration, the free pendulum's acceleration, M and F."""
        qa, qda, qdda = arm(t)
        q = ca.vertcat(qa, xp[0:2])
        qd = ca.vertcat(qda, xp[2:4])
        M = Mf(q, p)
        F = Ff(q, qd, p)
        return q, qd, qdda, ca.solve(M[2:4, 2:4], -(M[2:4, 0:2] @ qdda + F[2:4])), M, F

    def pend_rhs(t: float, xp: Any) -> Any:
        return ca.vertcat(xp[2:4], pend_state(t, xp)[3])

    N = int(round(duration / h))
    xp = ca.DM([Q_START[2], Q_START[3], 0.0, 0.0])
    rows, speeds, torques, pend = [], [], [], []
    for k in range(N + 1):
        t = k * h
        q, qd, qdda, qddp, M, F = pend_state(t, xp)
        qda = qd[0:2]
        qdd = ca.vertcat(qdda, qddp)
        rows.append(phif(q, qd, qdd))
        speeds.append(qda)
        torques.append((M @ qdd + F)[0:2])
        pend.append(xp[0:2])
        if k < N:
            k1 = pend_rhs(t, xp)
            k2 = pend_rhs(t + h / 2, xp + h / 2 * k1)
            k3 = pend_rhs(t + h / 2, xp + h / 2 * k2)
            k4 = pend_rhs(t + h, xp + h * k3)
            xp = xp + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.vertcat(*rows), ca.vertcat(*speeds), ca.vertcat(*torques), ca.vertcat(*pend)


_CACHE: dict[tuple, Excitation] = {}


def optimize_excitation(model: CompiledModel, *, seed: int = 0, max_iter: int = 25, duration: float = DURATION, columns: str = "all", cache: bool = True) -> Excitation:
    """Fourier coefficients minimising the proxy regressor's conditioning (IPOPT).

    ``columns``: ``"all"`` (inertial and friction) or ``"inertial"``.  The
    result is deterministic (fixed seed); with ``cache`` it is memoised in
    this process by (model key, seed, max_iter, duration, columns).
    """
    key = (model.key, seed, max_iter, duration, columns)
    if cache and key in _CACHE:
        return _CACHE[key]
    ex = _optimize(model, seed=seed, max_iter=max_iter, duration=duration, columns=columns)
    if cache:
        _CACHE[key] = ex
    return ex


def _optimize(model: CompiledModel, *, seed: int, max_iter: int, duration: float, columns: str) -> Excitation:
    import casadi as ca

    t0 = time.perf_counter()
    H = HARMONICS
    nx = 4 * H
    x = ca.MX.sym("x", nx)
    Y, speeds, torques, pend = _proxy(model, x, ca, duration, GRID_H)
    inertial = [i for i, b in enumerate(model.meta["base_parameters"]) if b["kind"] == "inertial"]
    cols = list(range(model.n_base)) if columns == "all" else inertial
    Ysel = Y[:, cols]
    A = Ysel.T @ Ysel
    obj = ca.log(ca.trace(A)) + ca.log(ca.trace(ca.solve(A, ca.DM.eye(len(cols)))))
    Am = ca.reshape(x[: 2 * H], 2, H)
    Bm = ca.reshape(x[2 * H :], 2, H)
    eq = ca.vertcat(ca.sum2(Am), Bm @ ca.DM(np.arange(1, H + 1)))
    pend_dev = pend - ca.repmat(ca.DM([Q_START[2], Q_START[3]]), pend.shape[0] // 2, 1)
    g = ca.vertcat(eq, speeds, torques, pend_dev)
    n_eq, n_s, n_t, n_p = eq.shape[0], speeds.shape[0], torques.shape[0], pend_dev.shape[0]
    pend_bound = np.tile([Q3_SWING, Q4_MAX], n_p // 2)
    lbg = np.concatenate([np.zeros(n_eq), -QD_MAX * np.ones(n_s), -TAU_MAX * np.ones(n_t), -pend_bound])
    ubg = -lbg
    evalf = ca.Function("proxy", [x], [Ysel, g])

    def cond_of(xv: np.ndarray) -> float:
        return float(np.linalg.cond(np.asarray(evalf(xv)[0])))

    def feasible(xv: np.ndarray) -> bool:
        gv = np.asarray(evalf(xv)[1]).ravel()
        return bool(np.all(gv >= lbg - 1e-9) and np.all(gv <= ubg + 1e-9))

    # random start, projected on the equality constraints, shrunk until feasible
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(2, H))
    b = rng.normal(size=(2, H))
    a -= a.mean(axis=1, keepdims=True)
    ls = np.arange(1, H + 1)
    b -= np.outer(b @ ls / (ls @ ls), ls)
    xv0 = np.concatenate([a.ravel(order="F"), b.ravel(order="F")])
    scale = 0.5 * QD_MAX / np.abs(xv0).sum()
    xv0 *= scale * 2
    for _ in range(30):
        if feasible(xv0):
            break
        xv0 *= 0.7
    t_built = time.perf_counter()
    before = cond_of(xv0)
    solver = ca.nlpsol("excite", "ipopt", {"x": x, "f": obj, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter,
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-6, "ipopt.sb": "yes"})
    sol = solver(x0=xv0, lbg=lbg, ubg=ubg)
    xv = np.asarray(sol["x"]).ravel()
    status = solver.stats().get("return_status", "")
    if not feasible(xv) or cond_of(xv) > before:   # never return something worse than the start
        xv, status = xv0, status + " (start kept)"
    after = cond_of(xv)
    ex = Excitation(a=np.reshape(xv[: 2 * H], (2, H), order="F"), b=np.reshape(xv[2 * H :], (2, H), order="F"))
    ex.cond_before, ex.cond_after = before, after
    ex.info = {"proxy": "phi_d stacked on a 0.1 s grid along the commanded arm trajectory; pendulum states from an RK4 simulation "
                        "of the pendulum driven by the commanded arm motion (perfect tracking); objective log tr(A) + log tr(A^-1), A = Y^T Y",
               "columns": [model.base_names[i] for i in cols], "seed": seed, "ipopt_status": status, "ipopt_iterations": int(solver.stats().get("iter_count", -1)),
               "bounds": {"qd_max_rad_s": QD_MAX, "tau_max_Nm": TAU_MAX, "q4_max_rad": Q4_MAX, "q3_swing_rad": Q3_SWING},
               "build_s": t_built - t0, "solve_s": time.perf_counter() - t_built}
    return ex


# --------------------------------------------------------------------------- execution


@dataclass
class ExcitationRun:
    """One engine's run: per control period k, the state at its start, the held torque and the paired acceleration.

    ``q``, ``qd``: (K + 1, n) at t_k = k dt (the last row is the final state);
    ``tau``: (K, n) held over [t_k, t_k+1); ``qdd``: (K, n) the engine's
    acceleration at (q_k, qd_k, tau_k); ``qdd_source`` says where it came from.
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


def tracking_torque(model: CompiledModel, q: np.ndarray, qd: np.ndarray, qa_d: np.ndarray, qda_d: np.ndarray, qdda_d: np.ndarray) -> np.ndarray:
    """Computed torque for the arm joints of the underactuated model (pendulum torque 0)."""
    M = model.mass_matrix(q)
    F = model.bias(q, qd)
    v = qdda_d + KD * (qda_d - qd[:2]) + KP * (qa_d - q[:2])
    qddp = np.linalg.solve(M[2:, 2:], -(M[2:, :2] @ v + F[2:]))
    tau = np.zeros(model.n)
    tau[:2] = M[:2, :2] @ v + M[:2, 2:] @ qddp + F[:2]
    return tau


def run_excitation(engine_name: str, desc: Any, model: CompiledModel, ex: Excitation, *, duration: float = DURATION,
                   dt: float = DT, substeps: int = 8, integrator: str | None = None) -> ExcitationRun:
    """Track the excitation in one engine; torques held over each control period.

    The acceleration paired with (q_k, qd_k, tau_k) is the engine's own after
    the first engine step of the period (MuJoCo's ``qacc``, DART's
    ``getAccelerations``: both computed at the step's starting state), or,
    where the engine exposes none (Bullet), the forward difference of qd over
    that first step, which is exactly the acceleration a semi-implicit Euler
    step used (``qd+ = qd + h qdd(q, qd)``).
    """
    from harness.engines import open_engine

    h = dt / substeps
    eng = open_engine(engine_name, desc, timestep=h, integrator=integrator)
    K = int(round(duration / dt))
    n = model.n
    Q = np.zeros((K + 1, n))
    QD = np.zeros((K + 1, n))
    U = np.zeros((K, n))
    QDD = np.zeros((K, n))
    source = ""
    start = time.perf_counter()
    try:
        eng.apply(np.zeros(n))
        eng.reset(Q_START, np.zeros(n))
        q, qd = eng.state()
        for k in range(K):
            Q[k], QD[k] = q, qd
            qa_d, qda_d, qdda_d = ex.desired(k * dt)
            u = tracking_torque(model, q, qd, qa_d, qda_d, qdda_d)
            U[k] = u
            eng.apply(u)
            if engine_name == "mujoco":
                # MuJoCo's qacc after an RK4 step belongs to a later stage, not to
                # the starting state: ask the engine's own forward dynamics there
                acc = eng.forward_acceleration(q, qd, u)
                source = "MuJoCo d.qacc from mj_forward at the period's starting state (with the held torque)"
                eng.step(1)
            else:
                eng.step(1)
                acc = eng.acceleration()
            if acc is None:
                _, qd1 = eng.state()
                acc = (qd1 - qd) / h
                source = "forward difference of qd over the first engine step"
            elif engine_name != "mujoco":
                source = "engine acceleration of the first engine step (at the step's starting state)"
            QDD[k] = acc
            if substeps > 1:
                eng.step(substeps - 1)
            q, qd = eng.state()
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                raise FloatingPointError(f"{engine_name}: state became NaN at t = {(k + 1) * dt:.3f} s")
        Q[K], QD[K] = q, qd
        info = eng.info()
    finally:
        eng.close()
    info = {k: v for k, v in info.items() if k in ("name", "version", "integrator", "timestep")}
    info["substeps"] = substeps
    return ExcitationRun(engine_name, np.arange(K + 1) * dt, Q, QD, U, QDD, source, info, time.perf_counter() - start)
