"""Exciting trajectories for identification: parametrization, start posture, bounds and optimisation.

Any serial chain, fully or under-actuated.  Each actuated joint ``j`` follows
a finite Fourier series (Swevers et al.)::

    q_j(t)   = q0_j + c_j + sum_l  a_jl/(w l) sin(w l t) - b_jl/(w l) cos(w l t)
    qd_j(t)  =              sum_l  a_jl cos(w l t) + b_jl sin(w l t)

with ``w = 2 pi f0`` (f0 = 0.1 Hz, one period in a 10 s run), ``c_j`` chosen
so that ``q_j(0) = q0_j``, and the linear constraints ``sum_l a_jl = 0``
(rest at t = 0) and ``sum_l l b_jl = 0`` (zero acceleration at t = 0).  The
unactuated ("free") joints get no torque: they move as the actuated joints
drive them.

Start posture
-------------
The actuated joints start at the robot's operating point (``op``).  The free
joints start at rest under gravity: at the op itself when it is a stable rest
posture of theirs (the Hessian of the potential energy in the free joints is
positive semi-definite there), else at the minimum of the potential energy
reached from the op along its most unstable direction (an upright pendulum
starts hanging).  A free joint with no such minimum (a prismatic joint
falling without bound) makes identification inapplicable.

Bounds
------
Descriptions carry no joint limits, so the bounds are documented defaults per
joint type (:data:`DEFAULT_BOUNDS`): the speed and the excursion from the
start of each actuated joint, and the swing of each free joint about its
start.  No torque bound is imposed (descriptions carry no torque limits).

Optimisation proxy
------------------
Simulating the engines' tracking loop inside IPOPT would be far too slow, so
the coefficients minimise the conditioning of a *proxy* regressor: the
dynamic-model regressor ``phi_d`` stacked on a coarse grid (h = 0.1 s) along
the commanded trajectory, the free joints' states from a fixed-step RK4
simulation (same grid) of the free joints driven by the commanded motion
(perfect tracking assumed; none for a fully actuated robot).  The whole proxy
is a CasADi expression of the coefficients, so IPOPT gets exact gradients.
The smooth objective is ``log tr(A) + log tr(A^-1)`` with ``A = Y^T Y``,
which bounds ``cond(A) = cond(Y)^2`` from above; the reported numbers are the
true ``cond(Y)`` (2-norm) of the proxy regressor before and after.

The optimiser keeps no state between calls: pass a dict as ``cache`` to
reuse results (keyed by model, problem and solver settings).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import DescriptionError
from xval.symbolic.model import CompiledModel

F0 = 0.1          # Hz, base frequency
HARMONICS = 5
DURATION = 10.0   # s, one period of the base frequency
GRID_H = 0.1      # s, grid of the optimisation proxy
#: Relative tolerance of the start posture's potential-energy minimisation, and the
#: eigenvalue (J per rad^2 or m^2, relative to the largest) below which a direction is neutral.
_REST_NEUTRAL = 1e-9


@dataclass(frozen=True)
class JointBounds:
    """Default bounds of one joint type (no joint limits in descriptions).

    Attributes
    ----------
    speed : float
        Largest |qd| of an actuated joint, rad/s or m/s.
    excursion : float
        Largest |q - q_start| of an actuated joint, rad or m.
    swing : float
        Largest |q - q_start| of a free joint, rad or m (keeps it near its rest
        posture, e.g. away from a spherical joint's singularity).
    """

    speed: float
    excursion: float
    swing: float


#: Bounds by joint type: a revolute joint at 1.5 rad/s within 1.5 rad of its start
#: (a free one within 0.8 rad), a prismatic one at 0.3 m/s within 0.15 m (free: 0.1 m).
DEFAULT_BOUNDS: dict[str, JointBounds] = {"revolute": JointBounds(1.5, 1.5, 0.8), "prismatic": JointBounds(0.3, 0.15, 0.1)}


@dataclass(frozen=True)
class ExcitationProblem:
    """What the excitation must respect: joints, start posture, bounds and timing.

    Attributes
    ----------
    actuated, free : tuple of int
        0-based actuated and unactuated joints.
    q_start : numpy.ndarray
        Start posture (rad, m), shape (n,); the run starts at rest there.
    speed, excursion : numpy.ndarray
        Bounds of the actuated joints, shape (len(actuated),).
    swing : numpy.ndarray
        Bounds of the free joints, shape (len(free),).
    duration, f0, grid_h : float
        Run length (s), base frequency (Hz) and proxy grid (s).
    harmonics : int
    start_note : str
        How the free joints' start was found.
    """

    actuated: tuple[int, ...]
    free: tuple[int, ...]
    q_start: np.ndarray
    speed: np.ndarray
    excursion: np.ndarray
    swing: np.ndarray
    duration: float = DURATION
    f0: float = F0
    harmonics: int = HARMONICS
    grid_h: float = GRID_H
    start_note: str = ""

    def key(self) -> tuple[Any, ...]:
        """A hashable summary (for a cache)."""
        return (self.actuated, self.free, tuple(np.round(self.q_start, 12)), tuple(self.speed), tuple(self.excursion), tuple(self.swing),
                self.duration, self.f0, self.harmonics, self.grid_h)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"actuated": list(self.actuated), "free": list(self.free), "q_start": self.q_start.tolist(), "start": self.start_note,
                "bounds": {"speed": self.speed.tolist(), "excursion": self.excursion.tolist(), "free_swing": self.swing.tolist(),
                           "source": "defaults per joint type (descriptions carry no joint limits): " + ", ".join(
                               f"{k}: speed {b.speed:g}, excursion {b.excursion:g}, free swing {b.swing:g}" for k, b in DEFAULT_BOUNDS.items())},
                "duration_s": self.duration, "f0_Hz": self.f0, "harmonics": self.harmonics, "proxy_grid_s": self.grid_h}


def rest_posture(model: CompiledModel, q_op: np.ndarray, free: tuple[int, ...], where: str, revolute: tuple[bool, ...] = ()) -> tuple[np.ndarray, str]:
    """The free joints at rest under gravity nearest ``q_op`` (the actuated joints held there).

    Returns the posture (n,) and a sentence saying how it was found.  The
    angle of a free joint flagged in ``revolute`` (one flag per free joint) is
    brought within pi of its operating-point value.

    Raises
    ------
    DescriptionError
        When the free joints have no rest posture (their potential energy is unbounded below).
    """
    q = np.asarray(q_op, dtype=float).copy()
    if not free:
        return q, "every joint actuated: the operating point"
    idx = list(free)
    zero = np.zeros(model.n)

    def potential(qf: np.ndarray) -> float:
        x = q.copy()
        x[idx] = qf
        return float(model.energy(x, zero)[1])

    def grad(qf: np.ndarray) -> np.ndarray:
        x = q.copy()
        x[idx] = qf
        return np.asarray(model.gravity(x))[idx]

    def hessian(qf: np.ndarray) -> np.ndarray:
        eps = 1e-6
        Hm = np.empty((len(idx), len(idx)))
        for i in range(len(idx)):
            d = np.zeros(len(idx))
            d[i] = eps
            Hm[:, i] = (grad(qf + d) - grad(qf - d)) / (2 * eps)
        return 0.5 * (Hm + Hm.T)

    q0 = q[idx]
    w, V = np.linalg.eigh(hessian(q0))
    scale = max(float(np.max(np.abs(w))), 1e-300)
    if np.linalg.norm(grad(q0)) <= 1e-9 * max(scale, 1.0) and w[0] >= -_REST_NEUTRAL * scale:
        return q, "the operating point: a rest posture of the free joints"
    from scipy.optimize import minimize

    start = q0 + (0.1 * V[:, 0] if w[0] < -_REST_NEUTRAL * scale else 0.0)
    with np.errstate(over="ignore", invalid="ignore"):  # a joint falling without bound overflows: refused below
        sol = minimize(potential, start, jac=grad, method="BFGS", options={"gtol": 1e-12, "maxiter": 2000})
    qf = np.asarray(sol.x, dtype=float)
    w2 = np.linalg.eigvalsh(hessian(qf))
    if not (np.all(np.isfinite(qf)) and np.max(np.abs(qf - q0)) < 1e3 and np.linalg.norm(grad(qf)) <= 1e-6 * max(scale, 1.0)
            and w2[0] >= -_REST_NEUTRAL * max(float(np.max(np.abs(w2))), 1e-300)):
        names = ", ".join(f"q{j + 1}" for j in idx)
        raise DescriptionError(where, "robot.actuated", f"identification needs a rest posture of the unactuated joints ({names}) and gravity gives them none; actuate them")
    turn = np.array(revolute, dtype=bool) if revolute else np.zeros(len(idx), dtype=bool)
    qf[turn] = q0[turn] + np.mod(qf[turn] - q0[turn] + math.pi, 2 * math.pi) - math.pi
    q[idx] = qf
    return q, "the free joints at the minimum of the potential energy reached from the operating point along its most unstable direction"


def excitation_problem(model: CompiledModel, desc: RobotDescription, *, duration: float = DURATION) -> ExcitationProblem:
    """The excitation problem of a robot: its actuated joints, start posture and default bounds."""
    n = model.n
    actuated = tuple(int(j) for j in model.actuated)
    free = tuple(j for j in range(n) if j not in actuated)
    kinds = [j.kind for j in desc.joints]
    q_start, note = rest_posture(model, np.asarray(model.op[:n], dtype=float), free, desc.path,
                                  tuple(kinds[j] == "revolute" for j in free))
    return ExcitationProblem(
        actuated, free, q_start,
        speed=np.array([DEFAULT_BOUNDS[kinds[j]].speed for j in actuated]),
        excursion=np.array([DEFAULT_BOUNDS[kinds[j]].excursion for j in actuated]),
        swing=np.array([DEFAULT_BOUNDS[kinds[j]].swing for j in free]),
        duration=float(duration), start_note=note,
    )


@dataclass
class Excitation:
    """Fourier coefficients of the actuated joints: ``a``, ``b`` of shape (len(actuated), harmonics)."""

    a: np.ndarray
    b: np.ndarray
    q_start: np.ndarray
    actuated: tuple[int, ...]
    free: tuple[int, ...]
    f0: float = F0
    cond_before: float = math.nan
    cond_after: float = math.nan
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def q0(self) -> np.ndarray:
        """Start of the actuated joints, shape (len(actuated),)."""
        return self.q_start[list(self.actuated)]

    def _c(self) -> np.ndarray:
        w = 2 * math.pi * self.f0
        ls = np.arange(1, self.a.shape[1] + 1)
        return (self.b / (w * ls)).sum(axis=1)

    def desired(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commanded (q, qd, qdd) of the actuated joints at time(s) ``t``; each (..., len(actuated))."""
        t = np.asarray(t, dtype=float)[..., None, None]
        w = 2 * math.pi * self.f0
        ls = np.arange(1, self.a.shape[1] + 1)
        s, c = np.sin(w * ls * t), np.cos(w * ls * t)
        q = self.q0 + self._c() + (self.a / (w * ls) * s - self.b / (w * ls) * c).sum(-1)
        qd = (self.a * c + self.b * s).sum(-1)
        qdd = (-self.a * w * ls * s + self.b * w * ls * c).sum(-1)
        return q, qd, qdd

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"f0_Hz": self.f0, "harmonics": int(self.a.shape[1]), "q_start": self.q_start.tolist(), "actuated": list(self.actuated),
                "a": self.a.tolist(), "b": self.b.tolist(), "cond_before": self.cond_before, "cond_after": self.cond_after, **self.info}


def _proxy(model: CompiledModel, pb: ExcitationProblem, x: Any, ca: Any) -> tuple[Any, Any, Any, Any]:
    """CasADi expressions of the proxy: stacked regressor, actuated speeds and excursions, free-joint swings."""
    Mf, Ff, phif = model.casadi_function("M"), model.casadi_function("F"), model.casadi_function("phi_d")
    p = ca.DM(model.a)
    n, act, free = model.n, list(pb.actuated), list(pb.free)
    na, nf, H = len(act), len(free), pb.harmonics
    eye = np.eye(n)
    Pa, Pf = ca.DM(eye[:, act]), ca.DM(eye[:, free]) if nf else None
    w = 2 * math.pi * pb.f0
    ls = np.arange(1, H + 1)
    A = ca.reshape(x[: na * H], na, H)
    B = ca.reshape(x[na * H :], na, H)
    cvec = ca.sum2(B / ca.DM(np.tile(w * ls, (na, 1))))
    q0a, q0f = ca.DM(pb.q_start[act]), ca.DM(pb.q_start[free]) if nf else None

    def commanded(t: float) -> tuple[Any, Any, Any]:
        s, c, wl = ca.DM(np.sin(w * ls * t)).T, ca.DM(np.cos(w * ls * t)).T, ca.DM(w * ls).T
        q = q0a + cvec + ca.sum2(A * ca.repmat(s / wl, na, 1) - B * ca.repmat(c / wl, na, 1))
        qd = ca.sum2(A * ca.repmat(c, na, 1) + B * ca.repmat(s, na, 1))
        qdd = ca.sum2(-A * ca.repmat(wl * s, na, 1) + B * ca.repmat(wl * c, na, 1))
        return q, qd, qdd

    def full(t: float, xf: Any) -> tuple[Any, ...]:
        """(q, qd, qdd, commanded q_a, qd_a, the free joints' qdd) with the free joints at ``xf = [q_f, qd_f]``."""
        qa, qda, qdda = commanded(t)
        if not nf:
            return Pa @ qa, Pa @ qda, Pa @ qdda, qa, qda, None
        q, qd = Pa @ qa + Pf @ xf[:nf], Pa @ qda + Pf @ xf[nf:]
        M, F = Mf(q, p), Ff(q, qd, p)
        qddf = ca.solve(M[free, free], -(M[free, act] @ qdda + F[free]))
        return q, qd, Pa @ qdda + Pf @ qddf, qa, qda, qddf

    def rhs(t: float, xf: Any) -> Any:
        return ca.vertcat(xf[nf:], full(t, xf)[5])

    N = int(round(pb.duration / pb.grid_h))
    h = pb.grid_h
    xf = ca.vertcat(q0f, ca.DM.zeros(nf)) if nf else None
    rows, speeds, excursions, swings = [], [], [], []
    for k in range(N + 1):
        t = k * h
        q, qd, qdd, qa, qda, _ = full(t, xf)
        rows.append(phif(q, qd, qdd))
        speeds.append(qda)
        excursions.append(qa - q0a)
        if nf:
            swings.append(xf[:nf] - q0f)
            if k < N:
                k1 = rhs(t, xf)
                k2 = rhs(t + h / 2, xf + h / 2 * k1)
                k3 = rhs(t + h / 2, xf + h / 2 * k2)
                k4 = rhs(t + h, xf + h * k3)
                xf = xf + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.vertcat(*rows), ca.vertcat(*speeds), ca.vertcat(*excursions), ca.vertcat(*swings) if swings else ca.DM.zeros(0, 1)


def optimize_excitation(model: CompiledModel, problem: ExcitationProblem, *, seed: int = 0, max_iter: int = 25, columns: str = "all",
                        cache: dict[tuple[Any, ...], Excitation] | None = None) -> Excitation:
    """Fourier coefficients minimising the proxy regressor's conditioning (IPOPT).

    ``columns``: ``"all"`` (inertial and friction) or ``"inertial"``.  The
    result is deterministic (fixed seed).  With a ``cache`` dict, a result is
    looked up and stored there by (model key, problem, seed, max_iter,
    columns); without one nothing is kept.
    """
    key = (model.key, problem.key(), seed, max_iter, columns)
    if cache is not None and key in cache:
        return cache[key]
    ex = _optimize(model, problem, seed=seed, max_iter=max_iter, columns=columns)
    if cache is not None:
        cache[key] = ex
    return ex


def _optimize(model: CompiledModel, pb: ExcitationProblem, *, seed: int, max_iter: int, columns: str) -> Excitation:
    import casadi as ca

    t0 = time.perf_counter()
    na, H = len(pb.actuated), pb.harmonics
    if na == 0:
        raise DescriptionError("(robot)", "robot.actuated", "identification needs at least one actuated joint")
    x = ca.MX.sym("x", 2 * na * H)
    Y, speeds, excursions, swings = _proxy(model, pb, x, ca)
    inertial = [i for i, b in enumerate(model.meta["base_parameters"]) if b["kind"] == "inertial"]
    wanted = list(range(model.n_base)) if columns == "all" else inertial
    Am = ca.reshape(x[: na * H], na, H)
    Bm = ca.reshape(x[na * H :], na, H)
    eq = ca.vertcat(ca.sum2(Am), Bm @ ca.DM(np.arange(1, H + 1)))
    g = ca.vertcat(eq, speeds, excursions, swings)
    n_pts = speeds.shape[0] // na
    bound = np.concatenate([np.zeros(eq.shape[0]), np.tile(pb.speed, n_pts), np.tile(pb.excursion, n_pts),
                            np.tile(pb.swing, swings.shape[0] // max(len(pb.free), 1)) if pb.free else np.zeros(0)])
    lbg, ubg = -bound, bound
    probe = ca.Function("proxy", [x], [Y, g])

    # random start, projected on the equality constraints, each joint scaled to its speed bound, shrunk until feasible
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(na, H)), rng.normal(size=(na, H))
    a -= a.mean(axis=1, keepdims=True)
    ls = np.arange(1, H + 1)
    b -= np.outer(b @ ls / (ls @ ls), ls)
    s = pb.speed / (np.abs(a).sum(axis=1) + np.abs(b).sum(axis=1))
    a, b = a * s[:, None], b * s[:, None]
    xv0 = np.concatenate([a.ravel(order="F"), b.ravel(order="F")])

    def feasible(xv: np.ndarray) -> bool:
        gv = np.asarray(probe(xv)[1]).ravel()
        return bool(np.all(np.isfinite(gv)) and np.all(gv >= lbg - 1e-9) and np.all(gv <= ubg + 1e-9))

    for _ in range(40):
        if feasible(xv0):
            break
        xv0 *= 0.7
    Y0 = np.asarray(probe(xv0)[0])
    cols = [i for i in wanted if np.linalg.norm(Y0[:, i]) > 1e-12 * max(np.linalg.norm(Y0), 1e-300)]  # excitable at all
    Ysel = Y[:, cols]
    A = Ysel.T @ Ysel
    obj = ca.log(ca.trace(A)) + ca.log(ca.trace(ca.solve(A, ca.DM.eye(len(cols)))))
    evalY = ca.Function("proxy_Y", [x], [Ysel])

    def cond_of(xv: np.ndarray) -> float:
        return float(np.linalg.cond(np.asarray(evalY(xv))))

    t_built = time.perf_counter()
    before = cond_of(xv0)
    solver = ca.nlpsol("excite", "ipopt", {"x": x, "f": obj, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter,
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-6, "ipopt.sb": "yes"})
    sol = solver(x0=xv0, lbg=lbg, ubg=ubg)
    xv = np.asarray(sol["x"]).ravel()
    status = solver.stats().get("return_status", "")
    if not feasible(xv) or not cond_of(xv) <= before:   # never return something worse than the start
        xv, status = xv0, status + " (start kept)"
    ex = Excitation(a=np.reshape(xv[: na * H], (na, H), order="F"), b=np.reshape(xv[na * H :], (na, H), order="F"),
                    q_start=pb.q_start.copy(), actuated=pb.actuated, free=pb.free, f0=pb.f0)
    ex.cond_before, ex.cond_after = before, cond_of(xv)
    ex.info = {"proxy": f"phi_d stacked on a {pb.grid_h:g} s grid along the commanded trajectory; free joints from an RK4 simulation "
                        "driven by the commanded motion (perfect tracking); objective log tr(A) + log tr(A^-1), A = Y^T Y",
               "columns": [model.base_names[i] for i in cols], "seed": seed, "ipopt_status": status,
               "ipopt_iterations": int(solver.stats().get("iter_count", -1)), "problem": pb.as_dict(),
               "build_s": t_built - t0, "solve_s": time.perf_counter() - t_built}
    return ex
