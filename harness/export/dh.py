"""Constant D-H transforms of a description, with exact quarter-turn trigonometry.

Frame ``i`` relative to frame ``i-1`` at ``q_i = 0`` is
``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)``.  Cosines and sines are evaluated
from the description's sympy expressions, so ``alpha = pi/2`` gives exactly
``cos = 0.0`` and ``sin = 1.0`` instead of ``6.1e-17``.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from xval.symbolic.description import RobotDescription


def _cos_sin(desc: RobotDescription, angle: sp.Expr) -> tuple[float, float]:
    """Cosine and sine of an angle expression (rad), exact for multiples of pi/2."""
    c = desc.value(sp.cos(angle))
    s = desc.value(sp.sin(angle))
    return c, s


def rot_x(c: float, s: float) -> np.ndarray:
    """Rotation about x from its cosine and sine, (3, 3)."""
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(c: float, s: float) -> np.ndarray:
    """Rotation about z from its cosine and sine, (3, 3)."""
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def joint_constant(desc: RobotDescription, i: int) -> np.ndarray:
    """Homogeneous transform of frame ``i`` in frame ``i-1`` at ``q_i = 0``, (4, 4), m.

    Parameters
    ----------
    desc : RobotDescription
        The robot.
    i : int
        0-based joint index.
    """
    j = desc.joints[i]
    ca, sa = _cos_sin(desc, j.alpha)
    ct, st = _cos_sin(desc, j.theta)
    a = desc.value(j.a)
    d = desc.value(j.d)
    T = np.eye(4)
    Rx = rot_x(ca, sa)
    T[:3, :3] = Rx @ rot_z(ct, st)
    # Rx(alpha) Tx(a) Rz(theta) Tz(d): the origin is Rx(alpha) (a, 0, 0) + R (0, 0, d).
    T[:3, 3] = np.array([a, -sa * d, ca * d])
    return T


def joint_xyz_rpy(desc: RobotDescription, i: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """URDF origin (xyz in m, rpy in rad, fixed-axis roll-pitch-yaw) of joint ``i``.

    When ``theta`` or ``alpha`` is zero the angles are copied unchanged, so the
    file carries the description's numbers exactly.
    """
    T = joint_constant(desc, i)
    xyz = (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]))
    v = desc.dh_values(i)
    if v["theta"] == 0.0:
        return xyz, (v["alpha"], 0.0, 0.0)
    if v["alpha"] == 0.0:
        return xyz, (0.0, 0.0, v["theta"])
    R = T[:3, :3]
    # R = Rz(yaw) Ry(pitch) Rx(roll)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return xyz, (roll, pitch, yaw)


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid homogeneous transform, (4, 4)."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def is_massless(desc: RobotDescription, i: int) -> bool:
    """True when link ``i`` has zero mass and zero inertia numerically (a virtual link).

    Unlike ``LinkSpec.is_massless`` this also catches a link whose zero mass is
    a plain number rather than a ``[zero_pattern]`` entry.
    """
    return desc.link_mass(i) == 0.0 and not np.any(desc.link_inertia(i))
