"""Modified Denavit–Hartenberg kinematics, symbolic and numeric.

Frame ``i`` relative to frame ``i-1`` is ``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)``
(Craig's convention; the paper's Table 1).  Angular velocity ``w_i`` and the
velocity ``v_i`` of the origin of frame ``i`` are expressed in frame ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from xval.symbolic.description import RobotDescription


@dataclass(frozen=True)
class JointVariables:
    """The sympy symbols of the generalized coordinates and their rates."""

    q: tuple[sp.Symbol, ...]
    qd: tuple[sp.Symbol, ...]
    qdd: tuple[sp.Symbol, ...]

    @classmethod
    def for_dof(cls, n: int) -> "JointVariables":
        """Symbols ``q1..qn``, ``qd1..qdn``, ``qdd1..qddn``."""
        return cls(
            q=tuple(sp.symbols(f"q1:{n + 1}", real=True)),
            qd=tuple(sp.symbols(f"qd1:{n + 1}", real=True)),
            qdd=tuple(sp.symbols(f"qdd1:{n + 1}", real=True)),
        )


def _rot_x(c: sp.Expr, s: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(c: sp.Expr, s: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _cos_sin(angle: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """cos and sin, exact for numeric multiples of pi/2."""
    return sp.cos(angle), sp.sin(angle)


def local_transform(desc: RobotDescription, i: int, qi: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """Rotation and origin of frame ``i`` in frame ``i-1`` (0-based ``i``).

    Returns
    -------
    R : sympy.Matrix (3, 3)
        ``^{i-1}R_i``.
    p : sympy.Matrix (3, 1)
        ``^{i-1}P_i``, m.
    """
    j = desc.joints[i]
    theta = j.theta + (qi if j.kind == "revolute" else 0)
    d = j.d + (qi if j.kind == "prismatic" else 0)
    ca, sa = _cos_sin(j.alpha)
    ct, st = _cos_sin(theta)
    R = _rot_x(ca, sa) * _rot_z(ct, st)
    p = sp.Matrix([j.a, -sa * d, ca * d])
    return R, p


@dataclass(frozen=True)
class LinkMotion:
    """Symbolic motion of one link frame.

    Attributes
    ----------
    R : sympy.Matrix (3, 3)
        Orientation of the frame in the base frame.
    p : sympy.Matrix (3, 1)
        Origin of the frame in the base frame, m.
    w : sympy.Matrix (3, 1)
        Angular velocity in the frame's own axes, rad/s (linear in qd).
    v : sympy.Matrix (3, 1)
        Velocity of the origin in the frame's own axes, m/s (linear in qd).
    """

    R: sp.Matrix
    p: sp.Matrix
    w: sp.Matrix
    v: sp.Matrix


def link_motions(desc: RobotDescription, jv: JointVariables) -> list[LinkMotion]:
    """Forward recursion of positions and velocities for every link."""
    R0 = sp.eye(3)
    p0 = sp.zeros(3, 1)
    w = sp.zeros(3, 1)
    v = sp.zeros(3, 1)
    ez = sp.Matrix([0, 0, 1])
    out: list[LinkMotion] = []
    for i, joint in enumerate(desc.joints):
        Rl, pl = local_transform(desc, i, jv.q[i])
        Rt = Rl.T
        v = Rt * (v + w.cross(pl))
        w = Rt * w
        if joint.kind == "revolute":
            w = w + jv.qd[i] * ez
        else:
            v = v + jv.qd[i] * ez
        # no expand: nested products stay compact (expanding multiplies terms
        # link after link; a 6-joint arm went from seconds to minutes)
        p0 = p0 + R0 * pl
        R0 = R0 * Rl
        out.append(LinkMotion(R=R0, p=p0, w=w, v=v))
    return out


# --------------------------------------------------------------------------- numeric


def numeric_chain(desc: RobotDescription) -> list[tuple[float, float, float, float, str]]:
    """Numeric D-H rows ``(a, d, alpha, theta, kind)`` for fast numeric kinematics."""
    rows = []
    for i, j in enumerate(desc.joints):
        v = desc.dh_values(i)
        rows.append((v["a"], v["d"], v["alpha"], v["theta"], j.kind))
    return rows


def numeric_motions(
    chain: list[tuple[float, float, float, float, str]], q: np.ndarray, qd: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Numeric ``(R, p, w, v)`` per link for one state (same frames as :func:`link_motions`)."""
    R0 = np.eye(3)
    p0 = np.zeros(3)
    w = np.zeros(3)
    v = np.zeros(3)
    out = []
    for i, (a, d, alpha, theta, kind) in enumerate(chain):
        th = theta + (q[i] if kind == "revolute" else 0.0)
        dd = d + (q[i] if kind == "prismatic" else 0.0)
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(th), np.sin(th)
        Rl = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]]) @ np.array([[ct, -st, 0], [st, ct, 0], [0, 0, 1]])
        pl = np.array([a, -sa * dd, ca * dd])
        v = Rl.T @ (v + np.cross(w, pl))
        w = Rl.T @ w
        if kind == "revolute":
            w = w + np.array([0.0, 0.0, qd[i]])
        else:
            v = v + np.array([0.0, 0.0, qd[i]])
        p0 = p0 + R0 @ pl
        R0 = R0 @ Rl
        out.append((R0, p0, w, v))
    return out


def link_poses(chain: list[tuple[float, float, float, float, str]], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of every link frame for many configurations at once.

    Same frames and arithmetic as :func:`numeric_motions`, vectorized over configurations.

    Parameters
    ----------
    chain : list
        :func:`numeric_chain` rows ``(a, d, alpha, theta, kind)`` (m, rad).
    q : numpy.ndarray, shape (K, n)
        Joint positions, rad (m).

    Returns
    -------
    R : numpy.ndarray, shape (K, n, 3, 3)
        Orientation of link frame i in the base (world) frame.
    p : numpy.ndarray, shape (K, n, 3)
        Origin of link frame i in the base frame, m.
    """
    q = np.atleast_2d(np.asarray(q, float))
    K, n = q.shape[0], len(chain)
    Rs = np.empty((K, n, 3, 3))
    ps = np.empty((K, n, 3))
    R0 = np.broadcast_to(np.eye(3), (K, 3, 3))
    p0 = np.zeros((K, 3))
    for i, (a, d, alpha, theta, kind) in enumerate(chain):
        th = theta + (q[:, i] if kind == "revolute" else 0.0)
        dd = d + (q[:, i] if kind == "prismatic" else 0.0)
        th = np.broadcast_to(th, (K,))
        dd = np.broadcast_to(dd, (K,))
        ca, sa = np.cos(alpha), np.sin(alpha)
        ct, st = np.cos(th), np.sin(th)
        Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        Rz = np.zeros((K, 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = ct, -st, st, ct, 1.0
        Rl = Rx @ Rz
        pl = np.stack([np.full(K, a), -sa * dd, ca * dd], -1)
        p0 = p0 + np.einsum("kij,kj->ki", R0, pl)
        R0 = R0 @ Rl
        Rs[:, i], ps[:, i] = R0, p0
    return Rs, ps


def forward_kinematics(desc: RobotDescription, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Numeric pose ``(R, p)`` of every link frame in the base frame (rad, m)."""
    Rs, ps = link_poses(numeric_chain(desc), np.asarray(q, float)[None])
    return [(Rs[0, i], ps[0, i]) for i in range(Rs.shape[1])]
