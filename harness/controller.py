"""The discrete LQ controller of the paper's List 5, designed with python-control.

The continuous linearization ``(A, B)`` at the operating point comes from the
symbolic model; it is discretised with a zero-order hold (``control.c2d``) and
the discrete LQ gain is computed by ``control.dlqr``.  The law is List 6's::

    u = [F (x - op); 0; 0]      held constant over each control period

with ``F = -K`` in python-control's sign convention (``u = -K x``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import write_text

#: List 5 of the paper.
PAPER_DT = 0.0084
PAPER_Q = (12000.0, 3000.0, 5000.0, 1000.0, 800.0, 500.0, 500.0, 300.0)
PAPER_R = (1.0, 1.0)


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

    @property
    def n(self) -> int:
        """Degrees of freedom of the plant."""
        return self.op.size // 2

    def command(self, x: np.ndarray) -> np.ndarray:
        """Generalized force for state ``x``: ``F (x - op)`` on the actuated joints, 0 elsewhere."""
        tau = np.zeros(self.n)
        tau[list(self.actuated)] = self.F @ (np.asarray(x) - self.op)
        return tau

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form: F, dt, op, Q, R, the model hash and the closed-loop poles."""
        return {
            "designed_with": self.designed_with,
            "kind": "discrete-lq",
            "F": self.F.tolist(),
            "dt": self.dt,
            "op": self.op.tolist(),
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
    dt: float = PAPER_DT,
    Q: tuple[float, ...] = PAPER_Q,
    R: tuple[float, ...] = PAPER_R,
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
    )


def design_lq_cached(
    A: np.ndarray,
    B: np.ndarray,
    op: np.ndarray,
    actuated: tuple[int, ...],
    model_key: str,
    *,
    dt: float = PAPER_DT,
    Q: tuple[float, ...] = PAPER_Q,
    R: tuple[float, ...] = PAPER_R,
) -> LQController:
    """:func:`design_lq`, remembered in the model cache like the seed's ``ctrl.mx``.

    Importing python-control costs about 1-2 s; the design depends only on
    the model and the weights, so it is stored under a hash of
    ``(model_key, A, B, op, dt, Q, R)`` and redone when any of them changes
    (the paper's Makefile rule ``ctrl.mx: lin.mm ... A.mmx B.mmx``).  A
    corrupt entry is ignored and rewritten.
    """
    import hashlib

    from symbolic.cache import cache_root

    h = hashlib.sha256()
    for part in (model_key, repr(float(dt)), repr(tuple(map(float, Q))), repr(tuple(map(float, R))), repr(tuple(actuated))):
        h.update(part.encode() + b"\0")
    for arr in (A, B, op):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    key = h.hexdigest()
    path = cache_root() / "controllers" / f"{key}.json"
    try:
        d = json.loads(path.read_text())
        if d.get("key") == key:
            return LQController.from_dict(d)
    except (OSError, ValueError, KeyError, TypeError):
        pass
    ctrl = design_lq(A, B, op, actuated, model_key, dt=dt, Q=Q, R=R)
    entry = {"key": key, **ctrl.to_dict()}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(entry))
    except OSError:
        pass  # a read-only cache only costs the import next time
    return ctrl
