"""Numeric recursive Newton–Euler inverse dynamics in standard parameters.

This is the independent numeric side of the derivation: it never sees the
symbolic Lagrangian.  It is used to confirm the base-parameter set (the rank
of the stacked standard regressor) and to check that the model written in
base parameters reproduces the full model.

The link wrench is linear in the standard parameters of the link,
``(XX XY XZ YY YZ ZZ MX MY MZ M)``, so the regressor is built per link as a
6 x 10 matrix and carried down the chain.
"""

from __future__ import annotations

import numpy as np

from symbolic.description import RobotDescription
from symbolic.kinematics import numeric_chain


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _dot_j(w: np.ndarray) -> np.ndarray:
    """Matrix K with ``J w = K @ (XX XY XZ YY YZ ZZ)``."""
    x, y, z = w
    return np.array(
        [[x, y, z, 0, 0, 0], [0, x, 0, y, z, 0], [0, 0, x, 0, y, z]], dtype=float
    )


class NumericChain:
    """Numeric kinematics and inverse dynamics of a description.

    Parameters
    ----------
    desc : RobotDescription
        The robot; its numeric D-H constants and gravity are used.
    """

    def __init__(self, desc: RobotDescription) -> None:
        self.rows = numeric_chain(desc)
        self.n = len(self.rows)
        self.gravity = desc.gravity_values()

    def _local(self, i: int, qi: float) -> tuple[np.ndarray, np.ndarray]:
        a, d, alpha, theta, kind = self.rows[i]
        th = theta + (qi if kind == "revolute" else 0.0)
        dd = d + (qi if kind == "prismatic" else 0.0)
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(th), np.sin(th)
        R = np.array([[ct, -st, 0.0], [ca * st, ca * ct, -sa], [sa * st, sa * ct, ca]])
        p = np.array([a, -sa * dd, ca * dd])
        return R, p

    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Standard inertial regressor ``Y`` with ``tau = Y @ p_std``; shape (n, 10 n).

        Gravity is included (as a base acceleration), friction is not.
        """
        n = self.n
        ez = np.array([0.0, 0.0, 1.0])
        w = np.zeros(3)
        wd = np.zeros(3)
        vd = -self.gravity.astype(float)  # base acceleration that stands for gravity
        Rs, ps, own = [], [], []
        for i in range(n):
            R, p = self._local(i, q[i])
            Rt = R.T
            kind = self.rows[i][4]
            vd = Rt @ (vd + np.cross(wd, p) + np.cross(w, np.cross(w, p)))
            w_prev = Rt @ w
            wd = Rt @ wd
            if kind == "revolute":
                w = w_prev + qd[i] * ez
                wd = wd + qdd[i] * ez + np.cross(w_prev, qd[i] * ez)
            else:
                w = w_prev
                vd = vd + qdd[i] * ez + 2.0 * np.cross(w, qd[i] * ez)
            # wrench of link i about its origin, in its frame: [f; n] = A @ p_i
            A = np.zeros((6, 10))
            Sw, Swd = _skew(w), _skew(wd)
            A[0:3, 6:9] = Swd + Sw @ Sw
            A[0:3, 9] = vd
            A[3:6, 0:6] = _dot_j(wd) + Sw @ _dot_j(w)
            A[3:6, 6:9] = -_skew(vd)
            Rs.append(R)
            ps.append(p)
            own.append(A)
        Y = np.zeros((n, 10 * n))
        # carry every link's wrench regressor down to each joint below it
        for j in range(n):
            W = own[j].copy()
            for i in range(j, -1, -1):
                kind = self.rows[i][4]
                Y[i, 10 * j : 10 * j + 10] = W[5] if kind == "revolute" else W[2]
                if i > 0:
                    R, p = Rs[i], ps[i]
                    f = R @ W[0:3]
                    W = np.vstack([f, R @ W[3:6] + _skew(p) @ f])
        return Y

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p_std: np.ndarray) -> np.ndarray:
        """Joint torques for the standard parameter vector ``p_std`` (10 n,), friction excluded."""
        return self.regressor(q, qd, qdd) @ p_std


def random_states(n: int, count: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeded random ``(q, qd, qdd)``, each of shape (count, n)."""
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-np.pi, np.pi, (count, n)),
        rng.normal(0.0, 1.0, (count, n)),
        rng.normal(0.0, 1.0, (count, n)),
    )


def numeric_standard_regressor(desc: RobotDescription, count: int = 40, seed: int = 7) -> np.ndarray:
    """Stacked standard inertial regressor over ``count`` random states; shape (count n, 10 n)."""
    chain = NumericChain(desc)
    q, qd, qdd = random_states(desc.n, count, seed)
    return np.vstack([chain.regressor(q[k], qd[k], qdd[k]) for k in range(count)])
