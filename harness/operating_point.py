"""The operating point a robot is held, linearized and checked about, and whether it can be.

The operating point ``x_op = [q_op, qd_op]`` is the description's ``op``.
Its holding torque is ``u_op = F(q_op, qd_op)`` -- gravity plus friction at
the operating velocities (zero at rest) -- the generalized force that keeps
the robot there (``M qdd = u - F = 0``).  The LQ controller
(``u = u_op + F_lq (x - x_op)``), the symbolic linearization (eq. 6, about
``(op, tau_op = F(op))``) and ``xval check``'s linearization check all use
this same pair.

On an unactuated joint ``u_op`` must be zero (nothing can apply it): an op
where it is not is not an equilibrium, and no controller can hold it.  A
pair ``(A, B)`` with an uncontrollable mode (PBH test) cannot be placed by
any feedback either.  Both are refused with one line naming the file, the
field and the fix, before a run starts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from xval.symbolic.errors import DescriptionError

#: |u_op| on an unactuated joint below which the op counts as an equilibrium,
#: relative to the largest holding torque on any joint (absolute floor
#: 1e-9 N m): far above roundoff (1e-16 relative), far below any real torque.
EQUILIBRIUM_RTOL = 1e-9
#: Relative singular-value threshold of the rank tests (PBH and the
#: controllability matrix with each block A^k B scaled to unit norm).
RANK_RTOL = 1e-9


def holding_torque(model: Any) -> np.ndarray:
    """``u_op = F(q_op, qd_op)``, the generalized force that holds the operating point, shape (n,), N m or N.

    Gravity plus friction at the operating velocities, as the symbolic model
    computes it (the model's ``meta["tau_op"]`` is the same vector).
    """
    n = model.n
    return np.asarray(model.bias(model.op[:n], model.op[n:]), dtype=float).reshape(n)


def check_equilibrium(model: Any, file: str | Path, joint_names: tuple[str, ...] | None = None) -> np.ndarray:
    """``u_op`` restricted to the actuated joints (zero elsewhere); DescriptionError if an unactuated joint needs torque.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The holding torque, zero on the unactuated joints.

    Raises
    ------
    DescriptionError
        ``robot.op``: the op is not an equilibrium of the unactuated joints.
    """
    u = holding_torque(model)
    act = set(model.actuated)
    scale = max(float(np.abs(u).max()), 1.0)
    names = list(joint_names) if joint_names else [f"q{k + 1}" for k in range(model.n)]
    for j in range(model.n):
        if j not in act and abs(u[j]) > max(EQUILIBRIUM_RTOL * scale, 1e-9):
            n = model.n
            rest = "at rest" if not np.any(model.op[n:]) else "with these velocities"
            raise DescriptionError(
                str(file), "robot.op",
                f"not an equilibrium: unactuated joint {j + 1} ({names[j]}) needs a holding torque of {u[j]:.4g} "
                f"(N m or N) {rest} at q_op = [{', '.join(f'{v:.4g}' for v in model.op[:n])}]; choose an op where the "
                f"unactuated joints are at rest, e.g. with the links beyond them hanging straight down or balanced straight up along gravity",
            )
    out = np.zeros(model.n)
    for j in act:
        out[j] = u[j]
    return out


def controllability(A: np.ndarray, B: np.ndarray) -> tuple[int, list[complex]]:
    """The rank of the controllability matrix and the uncontrollable eigenvalues of ``(A, B)``.

    The decision is the PBH test (``rank [A - lambda I, B] < 2n`` for an
    eigenvalue ``lambda``), which is well conditioned; the rank reported is
    that of ``[B, AB, ..., A^(2n-1) B]`` with each block scaled to unit norm,
    for the message, computed only when a mode is uncontrollable (the common
    case costs no Krylov matrix, and python-control's 1-2 s import is left to
    the cached LQ design).
    """
    n2 = A.shape[0]
    scale = max(float(np.abs(np.hstack([A, B])).max()), 1.0)
    bad: list[complex] = []
    for lam in np.linalg.eigvals(A):
        s = np.linalg.svd(np.hstack([A - lam * np.eye(n2), B]), compute_uv=False)  # n2 values, descending
        if s[n2 - 1] <= RANK_RTOL * scale and all(abs(lam - b) > 1e-8 * scale for b in bad):
            bad.append(complex(lam))
    if not bad:
        return n2, bad  # PBH says controllable
    blocks, blk = [], np.asarray(B, dtype=float)
    for _ in range(n2):  # [B, AB, ..., A^(2n-1) B], each block scaled to unit norm
        nrm = np.linalg.norm(blk)
        blocks.append(blk / nrm if nrm > 0 else blk)
        blk = A @ blk
    sv = np.linalg.svd(np.hstack(blocks), compute_uv=False)
    rank = int(np.sum(sv > RANK_RTOL * (sv[0] if sv.size and sv[0] > 0 else 1.0)))
    return min(rank, n2 - len(bad)), bad


def check_controllable(A: np.ndarray, B: np.ndarray, file: str | Path) -> None:
    """DescriptionError (``robot.actuated``) when ``(A, B)`` has an uncontrollable mode."""
    rank, bad = controllability(A, B)
    if bad:
        modes = ", ".join(f"{b.real:.3g}" + (f"{b.imag:+.3g}j" if abs(b.imag) > 1e-12 else "") for b in bad[:4])
        raise DescriptionError(
            str(file), "robot.actuated",
            f"the linearization about the op is not controllable: the controllability matrix has rank {rank} of {A.shape[0]} "
            f"(uncontrollable eigenvalues {modes}), so no LQ controller can hold it; actuate more joints, or choose an op "
            f"where gravity couples the unactuated joints to the actuated ones (or give the scenarios controller = \"none\")",
        )
