"""The numeric model's equations of motion as CasADi ``SX`` graphs.

The recursive Newton–Euler pass of :func:`xval.symbolic.dynamics.newton_euler_columns`
runs here directly on ``casadi.SX`` symbols, with the D-H constants and gravity
fixed at their numeric values: every intermediate quantity (rotations, link
velocities and accelerations, wrenches) is one graph node shared by everything
that uses it, so the graph grows like the recursion (``O(n)`` per pass) instead
of like expanded formulas.  sympy is not involved; it keeps only the formulas
that are shown (base-parameter expressions, the paper check).

Frames and conventions are those of :mod:`xval.symbolic.kinematics`: modified D-H,
``w_i`` and ``v_i`` (angular velocity, velocity of the frame origin) in frame
``i`` axes, gravity as a base acceleration.  A base parameter takes the
regressor column of the standard parameter it keeps
(:mod:`xval.symbolic.base_parameters`), so a link's wrench is the sum of its kept
columns weighted by their base parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import sympy as sp

from xval.symbolic.base_parameters import BaseParameterSet
from xval.symbolic.description import RobotDescription
from xval.symbolic.standard_parameters import KINDS

_AXIS = {"X": 0, "Y": 1, "Z": 2}


@dataclass(frozen=True)
class Column:
    """The regressor column of one base inertial parameter.

    Attributes
    ----------
    base : int
        Index of the base parameter in the base parameter set.
    link : int
        0-based link whose standard parameter it keeps.
    kind : int
        Index into :data:`xval.symbolic.standard_parameters.KINDS`.
    """

    base: int
    link: int
    kind: int


def kept_columns(base: BaseParameterSet) -> list[Column]:
    """The columns of the base inertial parameters, in base-parameter order."""
    out = []
    for b, p in enumerate(base.parameters):
        if p.kind == "inertial":
            kind = p.standard.rstrip("0123456789")
            out.append(Column(b, int(p.standard[len(kind) :]) - 1, KINDS.index(kind)))
    return out


def _exact_cos_sin(desc: RobotDescription, angle: sp.Expr) -> tuple[float, float]:
    """cos and sin of a constant angle, exact (0, +-1) for multiples of pi/2 (sympy evaluates them)."""
    return desc.value(sp.cos(angle)), desc.value(sp.sin(angle))


def _quarter_turns(angle: sp.Expr) -> int | None:
    """k if ``angle`` is exactly ``k pi/2``, else None."""
    k = sp.sympify(angle) / (sp.pi / 2)
    return int(k) % 4 if k.is_Integer else None


class Joints:
    """Numeric D-H geometry of a description, evaluated on SX joint variables."""

    def __init__(self, desc: RobotDescription) -> None:
        self.n = desc.n
        self.kinds = [j.kind for j in desc.joints]
        self.gravity = ca.DM([float(g) for g in desc.gravity_values()])
        self.rows = []
        for i, j in enumerate(desc.joints):
            v = desc.dh_values(i)
            ca_, sa = _exact_cos_sin(desc, j.alpha)
            theta = sp.sympify(j.theta).xreplace(desc.substitution())
            ct, st = _exact_cos_sin(desc, theta)
            self.rows.append((v["a"], v["d"], ca_, sa, v["theta"], _quarter_turns(theta), ct, st))

    def transform(self, i: int, qi: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``^{i-1}R_i`` (3x3 SX) and ``^{i-1}P_i`` (3x1 SX, m) of joint ``i`` (0-based)."""
        a, d, ca_, sa, theta, quarter, ct, st = self.rows[i]
        if self.kinds[i] == "revolute":
            c, s = ca.cos(qi), ca.sin(qi)
            if quarter is not None:  # cos(q + k pi/2) without rounding pi/2
                c, s = [(c, s), (-s, c), (-c, -s), (s, -c)][quarter]
            elif theta != 0.0:
                c, s = ca.cos(qi + theta), ca.sin(qi + theta)
            dd = d
        else:
            c, s = ct, st
            dd = d + qi
        # Rx(alpha) Rz(theta): exact zeros stay structural, so products with them are never formed
        Rx = _sparse(ca.DM([[1.0, 0.0, 0.0], [0.0, ca_, -sa], [0.0, sa, ca_]]))
        Rz = ca.SX(3, 3)
        Rz[0, 0], Rz[0, 1], Rz[1, 0], Rz[1, 1], Rz[2, 2] = c, -s, s, c, 1.0
        p = ca.SX(3, 1)
        for k, val in enumerate((a, -sa * dd, ca_ * dd)):
            if not (isinstance(val, float) and val == 0.0):
                p[k] = val
        return ca.mtimes(Rx, Rz), p


def _sparse(m: ca.DM) -> ca.SX:
    """``m`` as SX with its exact zeros structural."""
    out = ca.SX(*m.shape)
    for r in range(m.shape[0]):
        for c in range(m.shape[1]):
            if float(m[r, c]) != 0.0:
                out[r, c] = float(m[r, c])
    return out


def _unit(k: int) -> ca.SX:
    e = ca.SX(3, 1)
    e[k] = 1.0
    return e


def _ez(x) -> ca.SX:
    """``(0, 0, x)``, structurally empty if ``x`` is the number 0."""
    e = ca.SX(3, 1)
    if not (isinstance(x, float) and x == 0.0):
        e[2] = x
    return e


@dataclass
class LinkState:
    """Kinematic state of one link from the forward recursion (frame-``i`` axes, 3x1 SX)."""

    R: ca.SX  # ^{i-1}R_i
    p: ca.SX  # ^{i-1}P_i, m
    w: ca.SX  # angular velocity, rad/s
    wd: ca.SX  # angular acceleration, rad/s^2
    vd: ca.SX  # acceleration of the origin (gravity included), m/s^2


def forward_pass(j: Joints, q, qd, qdd, gravity: ca.DM | None) -> list[LinkState]:
    """Newton–Euler forward recursion; ``qd``/``qdd`` entries may be the number 0 (pruned)."""
    w = ca.SX(3, 1)
    wd = ca.SX(3, 1)
    vd = _sparse(-gravity) if gravity is not None else ca.SX(3, 1)
    out = []
    for i in range(j.n):
        R, p = j.transform(i, q[i])
        Rt = R.T
        vd = ca.mtimes(Rt, vd + ca.cross(wd, p) + ca.cross(w, ca.cross(w, p)))
        w_prev = ca.mtimes(Rt, w)
        wd = ca.mtimes(Rt, wd)
        ez = _ez(qd[i])
        if j.kinds[i] == "revolute":
            w = w_prev + ez
            wd = wd + _ez(qdd[i]) + ca.cross(w_prev, ez)
        else:
            w = w_prev
            vd = vd + _ez(qdd[i]) + 2 * ca.cross(w, ez)
        out.append(LinkState(R, p, w, wd, vd))
    return out


def column_wrench(s: LinkState, kind: int) -> ca.SX:
    """Wrench ``[f; n]`` (6x1, frame axes, about the origin) per unit standard parameter ``KINDS[kind]``.

    ``f = M vd + (S(wd) + S(w)^2) MS`` and ``n = J wd + w x J w - S(vd) MS``.
    """
    w, wd, vd = s.w, s.wd, s.vd
    name = KINDS[kind]
    if name == "M":
        return ca.vertcat(vd, ca.SX(3, 1))
    if name in ("MX", "MY", "MZ"):
        e = _unit(_AXIS[name[1]])
        return ca.vertcat(ca.cross(wd, e) + ca.cross(w, ca.cross(w, e)), -ca.cross(vd, e))
    # inertia: dJ/dparam is the symmetric unit tensor of this entry
    a, b = _AXIS[name[0]], _AXIS[name[1]]
    E = ca.SX(3, 3)
    E[a, b] = 1.0
    E[b, a] = 1.0
    return ca.vertcat(ca.SX(3, 1), ca.mtimes(E, wd) + ca.cross(w, ca.mtimes(E, w)))


def _down(s: LinkState, W: ca.SX) -> ca.SX:
    """Wrench ``W`` of frame ``i`` about its origin, expressed in frame ``i-1`` about its origin."""
    f = ca.mtimes(s.R, W[0:3])
    return ca.vertcat(f, ca.mtimes(s.R, W[3:6]) + ca.cross(s.p, f))


def _torque(j: Joints, i: int, W: ca.SX) -> ca.SX:
    return W[5] if j.kinds[i] == "revolute" else W[2]


def inverse_dynamics(j: Joints, cols: list[Column], states: list[LinkState], a: ca.SX) -> list:
    """Joint torques of the inertial part, ``sum_c a_c Y_c`` (one backward pass), list of n SX."""
    own = [ca.SX(6, 1) for _ in range(j.n)]
    for c in cols:
        own[c.link] = own[c.link] + a[c.base] * column_wrench(states[c.link], c.kind)
    tau = [None] * j.n
    W = ca.SX(6, 1)
    for i in range(j.n - 1, -1, -1):
        W = own[i] + W
        tau[i] = _torque(j, i, W)
        if i > 0:
            W = _down(states[i], W)
    return tau


def regressor(j: Joints, cols: list[Column], states: list[LinkState], nb: int) -> ca.SX:
    """Dynamic regressor columns of the base inertial parameters, (n, nb) SX (friction columns 0)."""
    Y = ca.SX(j.n, nb)
    for c in cols:
        W = column_wrench(states[c.link], c.kind)
        for i in range(c.link, -1, -1):
            Y[i, c.base] = _torque(j, i, W)
            if i > 0:
                W = _down(states[i], W)
    return Y


@dataclass(frozen=True)
class SXModel:
    """The numeric model's graphs (functions of the SX symbols ``q, qd, qdd, a``).

    Attributes
    ----------
    M : casadi.SX (n, n)
        Mass matrix.
    F, G : casadi.SX (n, 1)
        ``C qd + V qd + G`` and gravity torques.
    h : casadi.SX (n, 1)
        Coriolis and centrifugal torques ``C qd`` (quadratic in qd).
    tau : casadi.SX (n, 1)
        Inverse dynamics ``M qdd + F``.
    phi_d : casadi.SX (n, nb)
        Dynamic regressor, ``phi_d a = tau``.
    phi_e : casadi.SX (nb, 1)
        Energy regressor, ``phi_e^T a = T + U`` (U up to a constant).
    T, U : casadi.SX (1, 1)
        Kinetic and potential energy, J.
    """

    q: ca.SX
    qd: ca.SX
    qdd: ca.SX
    a: ca.SX
    M: ca.SX
    F: ca.SX
    G: ca.SX
    h: ca.SX
    tau: ca.SX
    phi_d: ca.SX
    phi_e: ca.SX
    T: ca.SX
    U: ca.SX


def build_sx_model(desc: RobotDescription, base: BaseParameterSet) -> SXModel:
    """Newton–Euler on SX symbols: M, F, G, inverse dynamics, regressors and energies of ``desc``."""
    n = desc.n
    nb = len(base.parameters)
    q, qd, qdd, a = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n), ca.SX.sym("a", nb)
    j = Joints(desc)
    cols = kept_columns(base)
    qs, qds, qdds = [q[i] for i in range(n)], [qd[i] for i in range(n)], [qdd[i] for i in range(n)]
    zero = [0.0] * n
    friction = ca.SX(n, 1)
    for b, p in enumerate(base.parameters):
        if p.kind == "friction":
            k = int(p.standard[1:]) - 1
            friction[k] = a[b] * qd[k]

    full = forward_pass(j, qs, qds, qdds, j.gravity)
    phi_d = regressor(j, cols, full, nb)
    for b, p in enumerate(base.parameters):
        if p.kind == "friction":
            k = int(p.standard[1:]) - 1
            phi_d[k, b] = qd[k]
    tau = ca.vertcat(*inverse_dynamics(j, cols, full, a)) + friction
    F = ca.vertcat(*inverse_dynamics(j, cols, forward_pass(j, qs, qds, zero, j.gravity), a)) + friction
    G = ca.vertcat(*inverse_dynamics(j, cols, forward_pass(j, qs, zero, zero, j.gravity), a))
    h = ca.vertcat(*inverse_dynamics(j, cols, forward_pass(j, qs, qds, zero, None), a))
    M = ca.SX(n, n)
    for k in range(n):
        e_k = [1.0 if i == k else 0.0 for i in range(n)]
        M[:, k] = ca.vertcat(*inverse_dynamics(j, cols, forward_pass(j, qs, zero, e_k, None), a))
    phi_e, T, U = _energies(j, cols, qs, qds, a, nb)
    return SXModel(q=q, qd=qd, qdd=qdd, a=a, M=M, F=F, G=G, h=h, tau=tau, phi_d=phi_d, phi_e=phi_e, T=T, U=U)


def _energies(j: Joints, cols: list[Column], q, qd, a: ca.SX, nb: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Energy regressor and ``(T, U)``, eq. (1): each kept parameter's coefficient in T and in U."""
    R0 = ca.SX.eye(3)
    p0 = ca.SX(3, 1)
    w = ca.SX(3, 1)
    v = ca.SX(3, 1)
    motions = []
    for i in range(j.n):
        Rl, pl = j.transform(i, q[i])
        v = ca.mtimes(Rl.T, v + ca.cross(w, pl))
        w = ca.mtimes(Rl.T, w)
        if j.kinds[i] == "revolute":
            w = w + _ez(qd[i])
        else:
            v = v + _ez(qd[i])
        p0 = p0 + ca.mtimes(R0, pl)
        R0 = ca.mtimes(R0, Rl)
        motions.append((R0, p0, w, v))
    g = ca.SX(j.gravity)
    phi_e = ca.SX(nb, 1)
    U = ca.SX(0)
    for c in cols:
        R, p, w, v = motions[c.link]
        name = KINDS[c.kind]
        if name in ("XX", "YY", "ZZ"):
            T_b, U_b = w[_AXIS[name[0]]] * w[_AXIS[name[0]]] / 2, ca.SX(0)
        elif name in ("XY", "XZ", "YZ"):
            T_b, U_b = w[_AXIS[name[0]]] * w[_AXIS[name[1]]], ca.SX(0)
        elif name in ("MX", "MY", "MZ"):
            k = _AXIS[name[1]]
            T_b, U_b = ca.cross(v, w)[k], -ca.dot(g, R[:, k])
        else:
            T_b, U_b = ca.dot(v, v) / 2, -ca.dot(g, p)
        phi_e[c.base] = T_b + U_b
        U = U + U_b * a[c.base]
    H = ca.dot(phi_e, a)
    return phi_e, H - U, U
