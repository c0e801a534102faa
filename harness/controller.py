"""The discrete LQ controller of the paper's List 5, designed with python-control.

The continuous linearization ``(A, B)`` at the operating point comes from the
symbolic model; it is discretised with a zero-order hold (``control.c2d``) and
the discrete LQ gain is computed by ``control.dlqr``.  The law is List 6's,
about the operating point and its holding torque (:mod:`xval.harness.operating_point`)::

    u = u_op + [F (x - op); 0; 0]      held constant over each control period

with ``F = -K`` in python-control's sign convention (``u = -K x``) and
``u_op = G(q_op)`` (plus friction at the op velocities) on the actuated
joints, zero on the others (zero for the upright pendulum).

Weights a bundle does not give come from Bryson's rule (:func:`bryson_weights`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from xval.harness.atomic import write_text



@dataclass(frozen=True)
class LQController:
    """A designed discrete LQ controller (the seed's ``ctrl.mx``).

    Attributes
    ----------
    F : numpy.ndarray, shape (n_actuated, 2n)
        Feedback gain, ``u_actuated = F (x - op)``, N m per rad (per rad/s).
    dt : float
        Control period, s.
    op : numpy.ndarray, shape (2n,)
        Operating point.
    u_op : numpy.ndarray, shape (n,)
        Holding torque at the operating point, zero on the unactuated joints
        (N m or N); empty in artifacts of earlier versions (read as zero).
    Q, R : numpy.ndarray
        LQ weights (state and input).
    actuated : tuple of int
        0-based actuated joints.
    model_key : str
        Hash of the model it was designed on.
    Phi, Gamma : numpy.ndarray
        The ZOH-discretised model.
    P : numpy.ndarray
        The solution of the discrete Riccati equation.
    poles : numpy.ndarray (complex)
        Closed-loop eigenvalues of ``Phi + Gamma F``.
    """

    F: np.ndarray
    dt: float
    op: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    actuated: tuple[int, ...]
    model_key: str
    Phi: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    Gamma: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    P: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    poles: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    designed_with: str = ""
    u_op: np.ndarray = field(default_factory=lambda: np.zeros(0))
    weights_from: str = ""

    @property
    def n(self) -> int:
        """Degrees of freedom of the plant."""
        return self.op.size // 2

    def command(self, x: np.ndarray) -> np.ndarray:
        """Generalized force for state ``x``: ``u_op + F (x - op)`` on the actuated joints, 0 elsewhere."""
        tau = np.zeros(self.n) if self.u_op.size == 0 else self.u_op.astype(float).copy()
        tau[list(self.actuated)] += self.F @ (np.asarray(x) - self.op)
        return tau

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form: F, dt, op, Q, R, the model hash and the closed-loop poles."""
        return {
            "designed_with": self.designed_with,
            "kind": "discrete-lq",
            "F": self.F.tolist(),
            "dt": self.dt,
            "op": self.op.tolist(),
            "u_op": self.u_op.tolist(),
            "weights_from": self.weights_from,
            "Q": np.diag(self.Q).tolist(),
            "R": np.diag(self.R).tolist(),
            "actuated": list(self.actuated),
            "model_key": self.model_key,
            "closed_loop_poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "max_pole_modulus": float(np.abs(self.poles).max()) if self.poles.size else None,
            "Phi": self.Phi.tolist(),
            "Gamma": self.Gamma.tolist(),
            "P": self.P.tolist(),
        }

    def save(self, path: str | Path) -> Path:
        """Write the controller artifact (``ctrl.json``) atomically."""
        return write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "LQController":
        """Inverse of :meth:`to_dict`."""
        return cls(
            F=np.array(d["F"]),
            dt=float(d["dt"]),
            op=np.array(d["op"]),
            Q=np.diag(d["Q"]),
            R=np.diag(d["R"]),
            actuated=tuple(d["actuated"]),
            model_key=d["model_key"],
            Phi=np.array(d.get("Phi", [])),
            Gamma=np.array(d.get("Gamma", [])),
            P=np.array(d.get("P", [])),
            poles=np.array([complex(a, b) for a, b in d.get("closed_loop_poles", [])]),
            designed_with=d.get("designed_with", ""),
            u_op=np.array(d.get("u_op", []), dtype=float),
            weights_from=d.get("weights_from", ""),
        )

    @classmethod
    def load(cls, path: str | Path) -> "LQController":
        """Read a controller artifact written by :meth:`save`."""
        return cls.from_dict(json.loads(Path(path).read_text()))


def design_lq(
    A: np.ndarray,
    B: np.ndarray,
    op: np.ndarray,
    actuated: tuple[int, ...],
    model_key: str,
    *,
    dt: float,
    Q: tuple[float, ...],
    R: tuple[float, ...],
    u_op: np.ndarray | None = None,
    weights_from: str = "",
) -> LQController:
    """Design the discrete LQ controller of List 5.

    Parameters
    ----------
    A, B : numpy.ndarray
        Continuous linearization at ``op`` (B: actuated columns).
    op : numpy.ndarray
        Operating point, shape (2n,).
    actuated : tuple of int
        0-based actuated joints.
    model_key : str
        Hash of the model, recorded in the artifact.
    dt : float
        Control period, s.
    Q, R : tuple of float
        Diagonals of the LQ weights.
    u_op : numpy.ndarray, optional
        Holding torque, shape (n,) (default zero).
    weights_from : str
        Where the weights came from (recorded).
    """
    import control

    n2 = A.shape[0]
    if len(Q) != n2 or len(R) != B.shape[1]:
        raise ValueError(f"Q needs {n2} entries and R {B.shape[1]}, got {len(Q)} and {len(R)}")
    sysd = control.c2d(control.ss(A, B, np.eye(n2), np.zeros((n2, B.shape[1]))), dt, method="zoh")
    Phi, Gamma = np.asarray(sysd.A), np.asarray(sysd.B)
    Qm, Rm = np.diag(Q), np.diag(R)
    K, P, poles = control.dlqr(Phi, Gamma, Qm, Rm)
    F = -np.asarray(K)
    return LQController(
        F=F,
        dt=float(dt),
        op=np.asarray(op, float),
        Q=Qm,
        R=Rm,
        actuated=tuple(actuated),
        model_key=model_key,
        Phi=Phi,
        Gamma=Gamma,
        P=np.asarray(P),
        poles=np.asarray(poles),
        designed_with=f"python-control {control.__version__} (c2d zoh, dlqr)",
        u_op=np.zeros(n2 // 2) if u_op is None else np.asarray(u_op, float).copy(),
        weights_from=weights_from,
    )


def design_lq_cached(
    A: np.ndarray,
    B: np.ndarray,
    op: np.ndarray,
    actuated: tuple[int, ...],
    model_key: str,
    *,
    dt: float,
    Q: tuple[float, ...],
    R: tuple[float, ...],
    u_op: np.ndarray | None = None,
    weights_from: str = "",
) -> LQController:
    """:func:`design_lq`, remembered in the model cache like the seed's ``ctrl.mx``.

    Importing python-control costs about 1-2 s; the design depends only on
    the model and the weights, so it is stored under a hash of
    ``(model_key, A, B, op, dt, Q, R)`` and redone when any of them changes
    (the paper's Makefile rule ``ctrl.mx: lin.mm ... A.mmx B.mmx``).  A
    corrupt entry is ignored and rewritten.
    """
    import hashlib

    from xval.symbolic.cache import cache_root

    h = hashlib.sha256()
    u_op = np.zeros(A.shape[0] // 2) if u_op is None else np.asarray(u_op, float)
    for part in (model_key, repr(float(dt)), repr(tuple(map(float, Q))), repr(tuple(map(float, R))), repr(tuple(actuated)), weights_from):
        h.update(part.encode() + b"\0")
    for arr in (A, B, op, u_op):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    key = h.hexdigest()
    path = cache_root() / "controllers" / f"{key}.json"
    try:
        d = json.loads(path.read_text())
        if d.get("key") == key:
            return LQController.from_dict(d)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    ctrl = design_lq(A, B, op, actuated, model_key, dt=dt, Q=Q, R=R, u_op=u_op, weights_from=weights_from)
    entry = {"key": key, **ctrl.to_dict()}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(entry))
    except OSError:
        pass  # a read-only cache only costs the import next time
    return ctrl


def bryson_weights(model: Any, weights: Any) -> tuple[tuple[float, ...], tuple[float, ...], str]:
    """The LQ weights ``(Q, R, where_from)``: the bundle's, or Bryson's rule.

    Bryson's rule: ``Q_ii = 1 / e_i^2`` for the largest acceptable deviation
    ``e_i`` of each state, ``R_jj = 1 / u_j^2`` for the largest acceptable
    torque deviation ``u_j`` of each input.  ``e`` and ``u`` are the bundle's
    ``max_error``, ``max_rate`` and ``max_torque`` when given, else
    (:mod:`xval.harness.defaults`) 0.1 rad or 0.05 m on a joint, 1 rad/s or
    0.5 m/s on its rate, and ``u_j = M_jj(q_op) * 10 + 0.1 |G_j(q_op)|``:
    every joint then closes near 10 rad/s.

    Parameters
    ----------
    model : CompiledModel
    weights : xval.harness.bundle.ControllerWeights
        With the joint types (``joint_kinds``; none given: every joint revolute).
    """
    from xval.harness import defaults as D

    if weights.Q is not None and weights.R is not None:
        return tuple(weights.Q), tuple(weights.R), "the bundle's [controller] Q and R"
    n = model.n
    kinds = list(weights.joint_kinds) or ["revolute"] * n
    e = weights.max_error or tuple(D.BRYSON_MAX_ERROR[k] for k in kinds)
    v = weights.max_rate or tuple(D.BRYSON_MAX_RATE[k] for k in kinds)
    if weights.max_torque:
        u = tuple(weights.max_torque)
    else:
        q_op = model.op[:n]
        M = np.asarray(model.mass_matrix(q_op)).reshape(n, n)
        G = np.asarray(model.gravity(q_op)).reshape(n)
        u = tuple(max(float(M[j, j]) * D.BRYSON_ACCEL + D.BRYSON_GRAVITY_SHARE * abs(float(G[j])), 1e-9) for j in model.actuated)
    Q = tuple(1.0 / x**2 for x in (*e, *v))
    R = tuple(1.0 / x**2 for x in u)
    given = [k for k, val in (("max_error", weights.max_error), ("max_rate", weights.max_rate), ("max_torque", weights.max_torque)) if val]
    return Q, R, "Bryson's rule from " + (", ".join(given) + " of the bundle and " if given else "") + "xval's defaults (harness/defaults.py)"


def design_for(model: Any, weights: Any) -> LQController:
    """The LQ controller a robot's bundle asks for, about the operating point and its holding torque (cached).

    Parameters
    ----------
    model : CompiledModel
        The robot's compiled model (its ``linearization()`` at ``op``).
    weights : xval.harness.bundle.ControllerWeights
        Control period and LQ weights (or Bryson's inputs) from the bundle,
        with the file and the joints named in errors.

    Raises
    ------
    DescriptionError
        When the op is not an equilibrium of the unactuated joints, or
        ``(A, B)`` is not controllable.
    """
    from xval.harness.operating_point import check_controllable, check_equilibrium

    where = getattr(weights, "file", "") or model.name
    u_op = check_equilibrium(model, where, getattr(weights, "joint_names", ()) or None)
    A, B = model.linearization()
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)  # one actuated joint: a column, not a vector
    check_controllable(A, B, where)
    Q, R, source = bryson_weights(model, weights)
    n2 = 2 * model.n
    if len(Q) != n2 or len(R) != B.shape[1]:  # a bundle's weights are checked against the description when read
        raise ValueError(f"Q needs {n2} entries and R {B.shape[1]}, got {len(Q)} and {len(R)}")
    return design_lq_cached(A, B, model.op, model.actuated, model.key, dt=weights.dt, Q=Q, R=R, u_op=u_op, weights_from=source)
