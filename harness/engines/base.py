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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypedDict, runtime_checkable

import numpy as np


class Setting(TypedDict):
    """One engine setting that differs from the engine's default."""

    value: Any
    default: Any
    why: str


class BodyInertial(TypedDict):
    """Inertial data of one description link as the engine holds it, in the source file's frame of the link.

    ``mass`` in kg, ``com`` (3,) in m, ``inertia`` (3, 3) in kg m^2 about the
    centre of mass in those axes: the sum of the engine bodies the link
    merged (``LinkSpec.merged``).  For a TOML description the frame is the
    D-H frame; :func:`xval.harness.check_verdict.in_xval_frame` turns it into xval's
    frame with ``LinkSpec.frame_in_source``.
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

    def step_jacobian(self, x0: np.ndarray, tau0: np.ndarray, columns: Sequence[int], eps_x: float, eps_u: float) -> "StepJacobian":
        """Jacobians ``(Ad, Bd)`` of one engine step at ``(x0, tau0)``; ``Bd`` in ``tau[columns]``."""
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


@dataclass(frozen=True)
class StepJacobian:
    """Jacobians of one engine step ``x' = step(x, tau)`` at a state.

    ``Ad`` is (2n, 2n) with respect to ``x = [q, qd]``; ``Bd`` is (2n, k)
    with respect to the ``k`` forces named by ``columns`` (joint indices).
    ``method_A`` / ``method_B`` say how each was obtained; ``cross_check``
    holds a second ``Ad`` by another route where the engine offers one.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    method_A: str
    method_B: str
    cross_check: np.ndarray | None = None


def central_differences(
    step: Callable[[np.ndarray, np.ndarray], np.ndarray],
    x0: np.ndarray,
    tau0: np.ndarray,
    columns: Sequence[int],
    eps_x: float,
    eps_u: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of a one-step map ``step(x, tau)`` in ``x`` and in ``tau[columns]``, by centred differences."""
    n2 = len(x0)
    Ad = np.empty((n2, n2))
    for i in range(n2):
        dx = np.zeros(n2)
        dx[i] = eps_x
        Ad[:, i] = (step(x0 + dx, tau0) - step(x0 - dx, tau0)) / (2 * eps_x)
    Bd = np.empty((n2, len(columns)))
    for c, j in enumerate(columns):
        du = np.zeros(len(tau0))
        du[j] = eps_u
        Bd[:, c] = (step(x0, tau0 + du) - step(x0, tau0 - du)) / (2 * eps_u)
    return Ad, Bd


class EngineBase:
    """Behaviour every adapter shares: the registry entry, settings, ``info()`` and the step Jacobian.

    A subclass sets :attr:`name` (its registry name), fills :attr:`_settings`
    through :meth:`_set_default` while it loads, and implements the
    simulation and query methods of :class:`Engine`.
    """

    name: str = ""

    def _init_common(self, desc: Any, timestep: float, integrator: str | None, model_path: str | Path | None) -> None:
        """Record the description, step, integrator (checked against the registry) and model file.

        ``model_path`` None: the robot's committed model in the engine's format,
        or one generated from the description into the cache
        (:func:`xval.harness.export.models.model_file`); ``model_source`` says which.
        """
        from xval.harness.engines.registry import engine_spec
        from xval.harness.errors import UsageError
        self.spec = engine_spec(self.name)
        if desc.floating and not self.spec.capabilities.floating_base:
            raise UsageError(f"{self.name} {self.spec.capabilities.floating_base_note}")
        if model_path is None:
            from xval.harness.export.models import model_file  # the exporters only when a file is to be made

            # the user's own format when the adapter loads it (MuJoCo a URDF), else the engine's
            fmt = desc.source_format if desc.source_format in self.spec.also_loads else self.spec.model_format
            mf = model_file(desc, fmt)
            model_path, self.model_source = mf.path, mf.source
        else:
            self.model_source = "given by the user"
            if not Path(model_path).is_file():
                from xval.symbolic.errors import DescriptionError

                raise DescriptionError(str(model_path), "(file)", "missing: no such file; check the path given for the model")
        self.desc = desc
        self.timestep = float(timestep)
        if not (np.isfinite(self.timestep) and self.timestep > 0.0):
            raise UsageError(f"{self.name}: the timestep must be a positive number of seconds, got {timestep!r}")
        try:
            self.integrator = self.spec.integrator(integrator).name
        except KeyError as exc:
            raise UsageError(f"{self.name}: {exc.args[0]}") from None
        self.model_path = str(model_path)
        self._settings: dict[str, Setting] = {}
        self._stepped = False

    def _set_default(self, key: str, value: Any, default: Any, why: str) -> None:
        """Record a setting that differs from the engine's default (no-op when it does not)."""
        if value != default:
            self._settings[key] = {"value": value, "default": default, "why": why}

    @property
    def n(self) -> int:
        """Number of joints (generalized coordinates)."""
        return int(self.desc.n)

    def info(self) -> dict[str, Any]:
        """``name``, ``version``, ``integrator``, ``timestep`` (s), ``model_path`` and ``settings``."""
        import importlib.metadata

        from xval.harness.engines.ledger import ledger_record

        return {
            "name": self.name,
            "version": importlib.metadata.version(self.spec.distribution),
            "integrator": self.integrator,
            "timestep": self.timestep,
            "model_path": self.model_path,
            "model_source": self.model_source,
            "settings": {k: dict(v) for k, v in self._settings.items()},
            # how this engine holds each drive term, its hidden defaults, and what of the description it cannot represent
            "ledger": ledger_record(self.name, self.desc),
        }

    def step_jacobian(self, x0: np.ndarray, tau0: np.ndarray, columns: Sequence[int], eps_x: float, eps_u: float) -> StepJacobian:
        """Jacobians of one step at ``(x0, tau0)`` by centred differences of ``reset``, ``apply``, ``step(1)``, ``state``.

        Leaves the adapter with ``tau0`` applied; the state is the last perturbed one.
        """
        n = self.n

        def step(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
            self.apply(tau)  # type: ignore[attr-defined]
            self.reset(x[:n], x[n:])  # type: ignore[attr-defined]
            self.step(1)  # type: ignore[attr-defined]
            q, qd = self.state()  # type: ignore[attr-defined]
            return np.concatenate([q, qd])

        Ad, Bd = central_differences(step, np.asarray(x0, float), np.asarray(tau0, float), columns, eps_x, eps_u)
        self.apply(tau0)  # type: ignore[attr-defined]
        return StepJacobian(
            Ad,
            Bd,
            f"centred differences of one adapter step (reset, apply, step(1), state), eps={eps_x:g}",
            f"centred differences of one adapter step in the applied force, eps={eps_u:g}",
        )


# ---------------------------------------------------------------------- Coulomb friction as a joint constraint
def coulomb_impulse(inv_mass: np.ndarray, v_star: np.ndarray, fs: np.ndarray, h: float, *, tol: float = 1e-15, sweeps: int = 10_000) -> np.ndarray:
    """Velocities after Coulomb friction as a velocity-level joint constraint (DART's and Bullet's law).

    Each joint with ``Fs > 0`` gets an impulse ``lam_i``, ``|lam_i| <= h Fs_i``, such that its
    velocity ``v_i = (v_star + inv_mass lam)_i`` is 0 where the bound allows (sticking) and the
    impulse is at the bound opposing ``v_i`` otherwise: a boxed LCP, solved here by projected
    Gauss-Seidel to convergence (``inv_mass`` is symmetric positive definite).

    Parameters
    ----------
    inv_mass : (n, n) inverse joint-space inertia, 1/(kg m^2).
    v_star : (n,) velocities after the unconstrained step, rad/s (m/s).
    fs : (n,) Coulomb friction, N m (N).
    h : step, s.
    """
    J = np.flatnonzero(fs > 0.0)
    lam = np.zeros(len(v_star))
    bound = h * fs
    for _ in range(sweeps):
        change = 0.0
        for i in J:
            r = v_star[i] + inv_mass[i] @ lam
            new = min(max(lam[i] - r / inv_mass[i, i], -bound[i]), bound[i])
            change = max(change, abs(new - lam[i]))
            lam[i] = new
        if change <= tol * max(1.0, float(bound.max())):
            break
    return v_star + inv_mass @ lam


# ---------------------------------------------------------------------- body read-back helpers
ZERO_INERTIAL: BodyInertial = {"mass": 0.0, "com": np.zeros(3), "inertia": np.zeros((3, 3))}


def source_links(desc: Any, i: int) -> tuple[str, ...]:
    """Names of the source-file links that make up description link ``i``: its ``merged`` list, or its own name."""
    link = desc.links[i]
    names = tuple(link.merged) if link.merged else (link.name,)
    return tuple(desc.source_name(nm) for nm in names)  # the file's names (xval renames links that clash with a joint)


def source_joint(desc: Any, i: int) -> str:
    """The model file's name of description joint ``i`` (xval renames a joint whose name is not an identifier)."""
    return str(desc.source_name(desc.joints[i].name))


def source_joints(desc: Any) -> tuple[str, ...]:
    """The model file's names of every description joint, in description order."""
    return tuple(source_joint(desc, i) for i in range(len(desc.joints)))


def is_virtual_link(desc: Any, i: int) -> bool:
    """True for the massless links of a floating root's virtual chain (the first five links), which no engine holds."""
    return bool(getattr(desc, "floating", False)) and i < 5


def combine_inertials(parts: Sequence[tuple[np.ndarray, np.ndarray, BodyInertial]]) -> BodyInertial:
    """Sum rigidly attached bodies into one inertial, in a common frame.

    Parameters
    ----------
    parts : sequence of (R, p, inertial)
        Each body's inertial (mass kg, com m and inertia about it kg m^2, both
        in the body's frame) with the pose ``(R (3, 3), p (3,))`` of that
        frame in the common frame.

    Returns
    -------
    BodyInertial
        Total mass, centre of mass and inertia about it, in the common frame
        (parallel-axis theorem, exact).
    """
    mass = float(sum(b["mass"] for _, _, b in parts))
    if mass == 0.0:
        return {"mass": 0.0, "com": np.zeros(3), "inertia": np.zeros((3, 3))}
    coms = [np.asarray(R, float) @ np.asarray(b["com"], float) + np.asarray(p, float) for R, p, b in parts]
    com = sum(b["mass"] * c for (_, _, b), c in zip(parts, coms)) / mass
    inertia = np.zeros((3, 3))
    for (R, _, b), c in zip(parts, coms):
        R = np.asarray(R, float)
        r = c - com
        inertia += R @ np.asarray(b["inertia"], float) @ R.T + b["mass"] * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return {"mass": mass, "com": np.asarray(com, float), "inertia": 0.5 * (inertia + inertia.T)}


def relative_pose(R_a: np.ndarray, p_a: np.ndarray, R_b: np.ndarray, p_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of frame b in frame a, from both world poses: ``(R_a^T R_b, R_a^T (p_b - p_a))``."""
    R_a = np.asarray(R_a, float)
    return R_a.T @ np.asarray(R_b, float), R_a.T @ (np.asarray(p_b, float) - np.asarray(p_a, float))


def joint_kind(desc: Any, i: int) -> str:
    """``"revolute"`` or ``"prismatic"`` for joint ``i`` (a description's "continuous" is a revolute without limits)."""
    kind = str(desc.joints[i].kind)
    return "revolute" if kind == "continuous" else kind
