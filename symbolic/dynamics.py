"""Energies, equations of motion and regressors, written in base parameters.

Everything is linear in the parameters, so the derivation works one base
parameter at a time: for each one it takes the coefficient of that
parameter in the kinetic energy (a quadratic form ``qd^T K_b qd / 2``) and in
the potential energy, and builds its column of the energy regressor
``phi_e`` and of the dynamic regressor ``phi_d`` by the Lagrange equation (2).
No ``simplify`` is ever called; expressions are expanded polynomials in the
sines and cosines of the joint angles.

Results (eq. 3 and 4 of the paper)::

    M(q) qdd + F(q, qd) = tau,      F = C(q, qd) qd + V qd + G(q)
    H = T + U = phi_e(q, qd)^T a    (up to a constant)
    phi_d(q, qd, qdd)^T a = tau
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from symbolic.base_parameters import BaseParameterSet
from symbolic.description import RobotDescription
from symbolic.kinematics import JointVariables, link_motions


@dataclass(frozen=True)
class SymbolicModel:
    """The derived model of one robot, in base parameters ``a``.

    Attributes
    ----------
    jv : JointVariables
        Symbols of q, qd, qdd.
    a : tuple of sympy.Symbol
        Base-parameter symbols, in the order of the base parameter set.
    M : sympy.Matrix (n, n)
        Mass matrix.
    F : sympy.Matrix (n, 1)
        ``C qd + V qd + G``.
    G : sympy.Matrix (n, 1)
        Gravity torques.
    T, U : sympy.Expr
        Kinetic and potential energy (U is zero with every link at the base origin).
    phi_e : sympy.Matrix (n_base, 1)
        Energy regressor: ``H = phi_e^T a``.
    phi_d : sympy.Matrix (n, n_base)
        Dynamic regressor: ``phi_d a = M qdd + F``.  (The paper writes
        ``phi_d^T a``; here rows are joints.)
    A, B : sympy.Matrix
        Linearization (eq. 6) at the operating point, shapes (2n, 2n) and
        (2n, n_actuated), symbolic in ``a``.
    tau_op : sympy.Matrix (n, 1)
        Torque that holds the operating point (``F`` there).
    """

    jv: JointVariables
    a: tuple[sp.Symbol, ...]
    M: sp.Matrix
    F: sp.Matrix
    G: sp.Matrix
    T: sp.Expr
    U: sp.Expr
    phi_e: sp.Matrix
    phi_d: sp.Matrix
    A: sp.Matrix
    B: sp.Matrix
    tau_op: sp.Matrix


def _quadratic_coefficients(link_w: sp.Matrix, link_v: sp.Matrix, qd: tuple[sp.Symbol, ...]):
    """Jacobians of w and v with respect to qd (both are linear in qd)."""
    Jw = link_w.jacobian(qd)
    Jv = link_v.jacobian(qd)
    return Jw, Jv


def _sym_outer(x: sp.Matrix, y: sp.Matrix) -> sp.Matrix:
    """``x^T y + y^T x`` for row vectors x, y (the Hessian of (x.qd)(y.qd))."""
    P = x.T * y
    return (P + P.T).applyfunc(sp.expand)


def derive_model(desc: RobotDescription, base: BaseParameterSet, *, linearize: bool = True) -> SymbolicModel:
    """Derive the equations of motion and regressors of ``desc`` in base parameters.

    Parameters
    ----------
    desc : RobotDescription
        The robot.
    base : BaseParameterSet
        Its base parameters (:func:`symbolic.base_parameters.derive_base_parameters`).
    linearize : bool
        Also derive A and B at the operating point.
    """
    n = desc.n
    jv = JointVariables.for_dof(n)
    motions = link_motions(desc, jv)
    g = sp.Matrix(desc.gravity)
    qd = sp.Matrix(jv.qd)
    qdd = sp.Matrix(jv.qdd)

    jac_cache: dict[int, tuple[sp.Matrix, sp.Matrix]] = {}

    def jacobians(j: int) -> tuple[sp.Matrix, sp.Matrix]:
        if j not in jac_cache:
            jac_cache[j] = _quadratic_coefficients(motions[j].w, motions[j].v, jv.qd)
        return jac_cache[j]

    a_syms = tuple(sp.Symbol(p.name, real=True) for p in base.parameters)
    K_list: list[sp.Matrix] = []
    U_list: list[sp.Expr] = []
    for bp in base.parameters:
        if bp.kind != "inertial":
            K_list.append(sp.zeros(n, n))
            U_list.append(sp.Integer(0))
            continue
        kind = bp.standard.rstrip("0123456789")
        j = int(bp.standard[len(kind) :]) - 1
        Jw, Jv = jacobians(j)
        mo = motions[j]
        rows = {"X": 0, "Y": 1, "Z": 2}
        if kind in ("XX", "YY", "ZZ"):
            r = Jw[rows[kind[0]], :]
            K = (r.T * r).applyfunc(sp.expand)
            U = sp.Integer(0)
        elif kind in ("XY", "XZ", "YZ"):
            K = _sym_outer(Jw[rows[kind[0]], :], Jw[rows[kind[1]], :])
            U = sp.Integer(0)
        elif kind in ("MX", "MY", "MZ"):
            # T term: MS . (v x w); (v x w)_x = v_y w_z - v_z w_y, cyclic
            c = rows[kind[1]]
            a1, a2 = (c + 1) % 3, (c + 2) % 3
            K = (_sym_outer(Jv[a1, :], Jw[a2, :]) - _sym_outer(Jv[a2, :], Jw[a1, :])).applyfunc(sp.expand)
            U = sp.expand(-(g.T * mo.R[:, c])[0])
        else:  # M
            K = (Jv.T * Jv).applyfunc(sp.expand)
            U = sp.expand(-(g.T * mo.p)[0])
        K_list.append(K)
        U_list.append(U)

    nb = len(a_syms)
    phi_e = sp.zeros(nb, 1)
    phi_d = sp.zeros(n, nb)
    q = jv.q
    for b, bp in enumerate(base.parameters):
        if bp.kind == "friction":
            j = int(bp.standard[1:]) - 1
            phi_d[j, b] = jv.qd[j]
            continue
        K, U = K_list[b], U_list[b]
        Kqd = (K * qd).applyfunc(sp.expand)
        T_b = sp.expand((qd.T * Kqd)[0] / 2)
        phi_e[b] = sp.expand(T_b + U)
        # d/dt (dT/dqd) - dT/dq + dU/dq
        col = K * qdd
        for i in range(n):
            dd = sum((sp.diff(Kqd[i], q[k]) * jv.qd[k] for k in range(n)), sp.Integer(0))
            col[i] = sp.expand(col[i] + dd - sp.diff(T_b, q[i]) + sp.diff(U, q[i]))
        for i in range(n):
            phi_d[i, b] = col[i]

    a_vec = sp.Matrix(a_syms)
    M = sp.zeros(n, n)
    for b in range(nb):
        if base.parameters[b].kind == "inertial":
            M += K_list[b] * a_syms[b]
    M = M.applyfunc(sp.expand)
    H = sp.expand((phi_e.T * a_vec)[0])
    U_tot = sp.expand(sum((U_list[b] * a_syms[b] for b in range(nb)), sp.Integer(0)))
    T_tot = sp.expand(H - U_tot)
    full = (phi_d * a_vec).applyfunc(sp.expand)
    zero_qdd = {s: 0 for s in jv.qdd}
    F = full.xreplace(zero_qdd).applyfunc(sp.expand)
    zero_qd = {s: 0 for s in jv.qd}
    G = F.xreplace(zero_qd).applyfunc(sp.expand)

    A = sp.zeros(2 * n, 2 * n)
    B = sp.zeros(2 * n, len(desc.actuated))
    tau_op = sp.zeros(n, 1)
    if linearize:
        A, B, tau_op = linearize_at(desc, jv, M, F)
    return SymbolicModel(jv=jv, a=a_syms, M=M, F=F, G=G, T=T_tot, U=U_tot, phi_e=phi_e, phi_d=phi_d, A=A, B=B, tau_op=tau_op)


def _exact(v: float) -> sp.Expr:
    """A float as an exact number, recognising multiples of pi/4."""
    for k in range(-8, 9):
        if abs(v - k * np.pi / 4) < 1e-15:
            return sp.pi * sp.Rational(k, 4)
    return sp.nsimplify(v, rational=True)


def linearize_at(desc: RobotDescription, jv: JointVariables, M: sp.Matrix, F: sp.Matrix):
    """Linearize ``x' = [qd; M^-1 (tau - F)]`` at the operating point (eq. 6).

    The expansion is about ``(op, tau_op)`` with ``tau_op = F(op)``, the torque
    that holds the operating point, so the term in ``dM/dq`` vanishes.

    Returns
    -------
    A : sympy.Matrix (2n, 2n)
    B : sympy.Matrix (2n, n_actuated)
    tau_op : sympy.Matrix (n, 1)
    """
    n = desc.n
    at = {s: _exact(float(v)) for s, v in zip(jv.q + jv.qd, desc.op)}
    x = sp.Matrix(jv.q + jv.qd)
    dF = F.jacobian(x).xreplace(at).applyfunc(sp.expand)
    Mop = M.xreplace(at).applyfunc(sp.expand)
    tau_op = F.xreplace(at).applyfunc(sp.expand)
    S = sp.zeros(n, len(desc.actuated))
    for c, j in enumerate(desc.actuated):
        S[j, c] = 1
    rhs = (-dF).row_join(S)
    sol = Mop.LUsolve(rhs)
    A = sp.zeros(n, n).row_join(sp.eye(n)).col_join(sol[:, : 2 * n])
    B = sp.zeros(n, len(desc.actuated)).col_join(sol[:, 2 * n :])
    return A, B, tau_op
