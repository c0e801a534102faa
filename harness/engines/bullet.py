"""Bullet adapter (pybullet): a private DIRECT client, Featherstone multibody from the URDF.

Settings (all in code, each listed in ``info()["settings"]``):

* ``connect``: ``p.DIRECT`` with the client id kept and passed to every call
  (never the global default client, so adapters do not share a world).
* ``loadURDF.useFixedBase = True`` (default False: the arm would fall).
* ``loadURDF.flags = URDF_USE_INERTIA_FROM_FILE`` (default: inertia recomputed
  from collision shapes: with no collision shapes it falls back to a tiny inertia, M off by ~11 % at the test state).
* ``gravity`` from the description (default (0, 0, 0)) and ``timestep`` from
  the caller (default 1/240 s).
* ``linearDamping = angularDamping = 0`` on every link including the base
  (default 0.04: lost 5.7 % of the energy in 2 s from the test state, tests/test_engine_settings.py); ``jointDamping = 0``.
* ``maxJointVelocity = 1e4`` rad/s (default 100 rad/s, a silent clamp).
* Default velocity motors disabled (``VELOCITY_CONTROL`` with force 0);
  otherwise every joint is held near zero velocity.
* ``TORQUE_CONTROL`` re-sent before every ``stepSimulation``: Bullet applies
  it for one step only.

Bullet has no energy API: :meth:`BulletEngine.energy` computes ``T`` and ``U``
from ``getLinkState`` (centre-of-mass position, linear and angular velocity,
inertial-frame orientation) and the masses and principal inertias read back
with ``getDynamicsInfo``.  Integration is Bullet's semi-implicit Euler.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p

from xval.harness.engines.base import BodyInertial, EngineBase, Setting, as_vector
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import DescriptionError

_JOINT_TYPE = {"revolute": p.JOINT_REVOLUTE, "prismatic": p.JOINT_PRISMATIC}
_DEFAULT_TIMESTEP = 1.0 / 240.0
_DEFAULT_DAMPING = 0.04
_DEFAULT_MAX_JOINT_VELOCITY = 100.0
MAX_JOINT_VELOCITY = 1.0e4


def _quat_to_mat(q: tuple[float, ...]) -> np.ndarray:
    """Rotation matrix of a Bullet quaternion (x, y, z, w), (3, 3)."""
    return np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)


class _Client:
    """One DIRECT client holding the robot, configured with every non-default setting.

    Parameters follow :class:`BulletEngine`; ``raw`` leaves a named setting at
    the engine default (used by the settings tests).
    """

    def __init__(self, path: str, gravity: np.ndarray, timestep: float, raw: frozenset[str] = frozenset()) -> None:
        self.cid = p.connect(p.DIRECT)
        if self.cid < 0:
            raise RuntimeError("pybullet: cannot open a DIRECT client")
        cid = self.cid
        flags = 0 if "inertia_from_file" in raw else p.URDF_USE_INERTIA_FROM_FILE
        self.body = p.loadURDF(path, useFixedBase="fixed_base" not in raw, flags=flags, physicsClientId=cid)
        if self.body < 0:
            raise DescriptionError(path, "(file)", "Bullet cannot load it as URDF")
        p.setGravity(*gravity, physicsClientId=cid)
        p.setTimeStep(timestep, physicsClientId=cid)
        self.n_joints = p.getNumJoints(self.body, physicsClientId=cid)
        for link in range(-1, self.n_joints):
            kw: dict[str, float] = {}
            if "damping" not in raw:
                kw.update(linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
            if "max_joint_velocity" not in raw and link >= 0:
                kw.update(maxJointVelocity=MAX_JOINT_VELOCITY)
            if kw:
                p.changeDynamics(self.body, link, physicsClientId=cid, **kw)
        if "motors" not in raw:
            idx = list(range(self.n_joints))
            p.setJointMotorControlArray(
                self.body, idx, p.VELOCITY_CONTROL, forces=[0.0] * len(idx), physicsClientId=cid
            )

    def joint_index(self) -> dict[str, tuple[int, int]]:
        """Joint name -> (Bullet joint index, Bullet joint type)."""
        out = {}
        for j in range(self.n_joints):
            ji = p.getJointInfo(self.body, j, physicsClientId=self.cid)
            out[ji[1].decode()] = (j, int(ji[2]))
        return out

    def close(self) -> None:
        if self.cid >= 0:
            p.disconnect(physicsClientId=self.cid)
            self.cid = -1


class BulletEngine(EngineBase):
    """Bullet simulation of one description.

    Parameters
    ----------
    desc : RobotDescription
        The robot; its joints are found in the URDF by name.
    timestep : float
        Step, s.
    integrator : str, optional
        Only ``"euler"``, semi-implicit Euler (btMultiBody's only integrator).
    model_path : str or Path, optional
        URDF file; default the committed ``urdf/<robot>/<robot>.urdf``.
    raw_settings : iterable of str, optional
        Settings to leave at Bullet's default, for demonstrating that they
        matter: ``inertia_from_file``, ``damping``, ``max_joint_velocity``,
        ``motors``, ``fixed_base``.
    """

    name = "bullet"

    def __init__(
        self,
        desc: RobotDescription,
        *,
        timestep: float,
        integrator: str | None = None,
        model_path: str | Path | None = None,
        raw_settings: frozenset[str] | set[str] | tuple[str, ...] = (),
    ) -> None:
        self._init_common(desc, timestep, integrator, model_path)
        self._gravity = np.asarray(desc.gravity_values(), dtype=float)  # evaluated once: sympy is slow per call
        raw = frozenset(raw_settings)
        self._raw = raw
        g = np.array(desc.gravity_values(), dtype=float)
        self._sim = _Client(self.model_path, g, self.timestep, raw)
        self._scratch = _Client(self.model_path, g, self.timestep, raw)  # answers queries
        self._joints = self._map_joints(self._sim)
        self._link_ids = list(range(-1, self._sim.n_joints))
        self._settings = self._describe_settings(g, raw)
        self._tau = np.zeros(self.n)
        self._dyn = [p.getDynamicsInfo(self._scratch.body, k, physicsClientId=self._scratch.cid) for k in self._link_ids]
        try:
            self._check_loaded()
        except DescriptionError:
            self.close()
            raise

    def _check_loaded(self) -> None:
        """Refuse what Bullet loads without complaint but cannot simulate (it would fail mid-query)."""
        c = self._scratch
        for k, dyn in zip(self._link_ids, self._dyn):
            name = "base" if k < 0 else p.getJointInfo(c.body, k, physicsClientId=c.cid)[12].decode()
            mass, inertia = float(dyn[0]), np.asarray(dyn[2], dtype=float)
            if not (np.isfinite(mass) and mass >= 0.0 and np.all(np.isfinite(inertia)) and np.all(inertia >= 0.0)):
                raise DescriptionError(self.model_path, f"link {name} inertial", f"expected a finite mass >= 0 kg and inertia >= 0, got mass {mass!r}, principal inertia {inertia.tolist()}")
        for j, dj in zip(self._joints, self.desc.joints):
            axis = np.asarray(p.getJointInfo(c.body, j, physicsClientId=c.cid)[13], dtype=float)
            if not (np.all(np.isfinite(axis)) and np.linalg.norm(axis) > 0.0):
                raise DescriptionError(self.model_path, f"joint {dj.name} axis", f"expected a non-zero axis, got {axis.tolist()}")

    def _describe_settings(self, g: np.ndarray, raw: frozenset[str]) -> dict[str, Setting]:
        s: dict[str, Setting] = {
            "connect": {"value": "DIRECT (own client id)", "default": "GUI/global client", "why": "no shared global world"},
            "torque_control": {
                "value": "re-sent before every step",
                "default": "applied for one step",
                "why": "TORQUE_CONTROL holds for one stepSimulation only",
            },
        }
        if "fixed_base" not in raw:
            s["loadURDF.useFixedBase"] = {"value": True, "default": False, "why": "the base is fixed to the world"}
        if "inertia_from_file" not in raw:
            s["loadURDF.flags"] = {
                "value": "URDF_USE_INERTIA_FROM_FILE",
                "default": 0,
                "why": "without it Bullet recomputes inertia from collision shapes (none here): M off by ~11 % at the test state",
            }
        if np.any(g != 0.0):
            s["gravity"] = {"value": g.tolist(), "default": [0.0, 0.0, 0.0], "why": "from the description (Bullet default is none)"}
        if self.timestep != _DEFAULT_TIMESTEP:
            s["timestep"] = {"value": self.timestep, "default": _DEFAULT_TIMESTEP, "why": "the scenario's engine step"}
        if "damping" not in raw:
            why = "the 0.04 default lost 5.7 % of the energy in 2 s from the test state; the description has none"
            s["linearDamping"] = {"value": 0.0, "default": _DEFAULT_DAMPING, "why": why + " (every link and the base)"}
            s["angularDamping"] = {"value": 0.0, "default": _DEFAULT_DAMPING, "why": why + " (every link and the base)"}
        if "max_joint_velocity" not in raw:
            s["maxJointVelocity"] = {
                "value": MAX_JOINT_VELOCITY,
                "default": _DEFAULT_MAX_JOINT_VELOCITY,
                "why": "the default silently clamps joint speeds at 100 rad/s",
            }
        if "motors" not in raw:
            s["velocity_motors"] = {
                "value": "VELOCITY_CONTROL force 0",
                "default": "VELOCITY_CONTROL target 0 with a finite force",
                "why": "the default motors hold every joint near zero velocity",
            }
        return s

    def _map_joints(self, client: _Client) -> list[int]:
        """Bullet joint index of each description joint (by name), checked for type and extras."""
        index = client.joint_index()
        out = []
        for j in self.desc.joints:
            if j.name not in index:
                raise DescriptionError(self.model_path, f"joint {j.name}", f"the description's joint {j.name!r} is missing from the model")
            k, kind = index[j.name]
            if kind != _JOINT_TYPE[j.kind]:
                raise DescriptionError(
                    self.model_path, f"joint {j.name}", f"expected a {j.kind} joint, got Bullet joint type {kind}"
                )
            out.append(k)
        movable = [nm for nm, (_, kind) in index.items() if kind != p.JOINT_FIXED]
        extra = sorted(set(movable) - {j.name for j in self.desc.joints})
        if extra:
            raise DescriptionError(self.model_path, f"joint {extra[0]}", "unknown joint: not in the description")
        if len(movable) != self.desc.n or out != sorted(out) or out != list(range(len(out))):
            # Bullet's generalized coordinates (calculateMassMatrix) follow the movable joints in file order.
            raise DescriptionError(self.model_path, "(joints)", "expected the movable joints in description order, without fixed joints between them")
        return out

    # ------------------------------------------------------------------ simulation
    def _set(self, client: _Client, q: np.ndarray, qd: np.ndarray) -> None:
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "qd")
        for k, j in enumerate(self._joints):
            p.resetJointState(client.body, j, float(q[k]), float(qd[k]), physicsClientId=client.cid)

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the state (rad, m, rad/s, m/s); the applied force is kept."""
        self._set(self._sim, q, qd)

    def apply(self, tau: np.ndarray) -> None:
        """Set the generalized force (N m, N); re-sent before every step."""
        self._tau = as_vector(tau, self.n, "tau")

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``timestep`` s."""
        c = self._sim
        forces = self._tau.tolist()
        for _ in range(int(n)):
            p.setJointMotorControlArray(c.body, self._joints, p.TORQUE_CONTROL, forces=forces, physicsClientId=c.cid)
            p.stepSimulation(physicsClientId=c.cid)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``(q, qd)``."""
        st = p.getJointStates(self._sim.body, self._joints, physicsClientId=self._sim.cid)
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    def acceleration(self) -> np.ndarray | None:
        """Bullet does not expose its joint accelerations: None."""
        return None

    # ------------------------------------------------------------------ queries (scratch client)
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``calculateMassMatrix``, (n, n)."""
        c = self._scratch
        M = p.calculateMassMatrix(c.body, as_vector(q, self.n, "q").tolist(), physicsClientId=c.cid)
        return np.array(M, dtype=float)

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``calculateInverseDynamics(q, qd, 0)`` plus joint damping times ``qd`` (zero), (n,)."""
        c = self._scratch
        qd = as_vector(qd, self.n, "qd")
        h = p.calculateInverseDynamics(
            c.body, as_vector(q, self.n, "q").tolist(), qd.tolist(), [0.0] * self.n, physicsClientId=c.cid
        )
        damping = np.array([p.getJointInfo(c.body, j, physicsClientId=c.cid)[6] for j in self._joints])
        return np.array(h, dtype=float) + damping * qd

    def forward_acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """None: pybullet exposes no forward-dynamics query (only stepping)."""
        return None

    def energy(self, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
        """``(T, U)`` from link states: ``T = sum m v.v/2 + w.(R I R^T w)/2``, ``U = -sum m g.p``, J."""
        c = self._scratch
        self._set(c, q, qd)
        grav = self._gravity
        T = 0.0
        U = 0.0
        base_pos, base_orn = p.getBasePositionAndOrientation(c.body, physicsClientId=c.cid)
        base_dyn = self._dyn[0]
        Rb = _quat_to_mat(base_orn)
        U -= base_dyn[0] * float(grav @ (np.array(base_pos) + Rb @ np.array(base_dyn[3])))
        states = p.getLinkStates(
            c.body, list(range(c.n_joints)), computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=c.cid
        )
        for k, st in enumerate(states):
            mass = self._dyn[k + 1][0]
            I = np.diag(self._dyn[k + 1][2])
            R = _quat_to_mat(st[1])  # orientation of the inertial (principal) frame
            v = np.array(st[6])
            w = np.array(st[7])
            T += 0.5 * mass * float(v @ v) + 0.5 * float(w @ (R @ I @ R.T @ w))
            U -= mass * float(grav @ np.array(st[0]))
        return T, U

    def body_inertials(self) -> dict[str, BodyInertial]:
        """Mass, COM and inertia from ``getDynamicsInfo`` (local inertial frame), in the URDF link frame."""
        out: dict[str, BodyInertial] = {}
        for link, j in zip(self.desc.links, self._joints):
            d = self._dyn[j + 1]
            R = _quat_to_mat(d[4])
            out[link.name] = {
                "mass": float(d[0]),
                "com": np.array(d[3], dtype=float),
                "inertia": R @ np.diag(d[2]) @ R.T,
            }
        return out

    def close(self) -> None:
        """Disconnect both DIRECT clients."""
        for c in (getattr(self, "_sim", None), getattr(self, "_scratch", None)):
            if c is not None:
                c.close()
