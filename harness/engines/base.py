"""The interface every physics-engine adapter implements.

Conventions
-----------
* Generalized coordinates are the description's ``q`` (rad for revolute, m for
  prismatic joints), in description order, mapped onto the model file by joint
  name; velocities ``qd`` in rad/s or m/s; forces ``tau`` in N m or N.
* Dynamics are ``M(q) qdd + bias(q, qd) = tau`` with
  ``bias = C(q, qd) qd + V qd + G(q)``.
* Energies are in J: kinetic ``T`` and potential ``U = -sum_i m_i g . p_i``
  (zero when every centre of mass is at the world origin).
* Query methods (``mass_matrix``, ``bias``, ``energy``) never disturb the
  simulation: each adapter answers them on a second, scratch instance of the
  same model with the same settings.
"""

from __future__ import annotations

from typing import Any, Protocol, TypedDict, runtime_checkable

import numpy as np


class Setting(TypedDict):
    """One engine setting that differs from the engine's default."""

    value: Any
    default: Any
    why: str


class BodyInertial(TypedDict):
    """Inertial data of one link as the engine holds it, in the link (D-H) frame.

    ``mass`` in kg, ``com`` (3,) in m, ``inertia`` (3, 3) in kg m^2 about the
    centre of mass in link axes.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


@runtime_checkable
class Engine(Protocol):
    """A simulator of one serial robot, driven by generalized forces."""

    name: str
    timestep: float

    @property
    def n(self) -> int:
        """Number of joints (generalized coordinates)."""
        ...

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the state (rad, m, rad/s, m/s); the applied force is kept."""
        ...

    def apply(self, tau: np.ndarray) -> None:
        """Set the generalized force, shape (n,), held over the following steps until changed."""
        ...

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``timestep`` seconds."""
        ...

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``(q, qd)``, each shape (n,)."""
        ...

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia ``M(q)``, shape (n, n), kg m^2 (kg for prismatic)."""
        ...

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``C(q, qd) qd + V qd + G(q)``, shape (n,), N m."""
        ...

    def energy(self, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
        """Kinetic and potential energy ``(T, U)`` at a state, J."""
        ...

    def acceleration(self) -> np.ndarray | None:
        """The engine's own ``qdd`` from the last step, shape (n,), or None if not exposed."""
        ...

    def forward_acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """The engine's own forward dynamics ``qdd(q, qd, tau)``, shape (n,), or None if it has none.

        A query: it does not disturb the simulation state.
        """
        ...

    def body_inertials(self) -> dict[str, BodyInertial]:
        """Per-link inertial data read back from the loaded model, keyed by link name."""
        ...

    def info(self) -> dict[str, Any]:
        """``name``, ``version``, ``integrator``, ``timestep`` (s), ``model_path`` and ``settings``.

        ``settings`` maps every setting that differs from the engine default to
        a :class:`Setting`.
        """
        ...

    def close(self) -> None:
        """Release the engine's resources; the adapter is unusable afterwards."""
        ...


def as_vector(x: Any, n: int, what: str) -> np.ndarray:
    """``x`` as a float64 array of shape (n,); ValueError naming ``what`` otherwise."""
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (n,):
        raise ValueError(f"{what}: expected shape ({n},), got {np.shape(x)}")
    return v.copy()
