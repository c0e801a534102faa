"""DART adapter (dartpy 6.20): loads the URDF with a fixed root, steps ``World.step``.

Settings (all in code, each listed in ``info()["settings"]``):

* ``root_joint``: ``DartLoaderRootJointType.FIXED`` (default ``FLOATING``, a
  6-DOF free joint that lets the whole arm fall).
* ``step(resetCommand=False)``: DART's ``World.step()`` clears joint forces
  after every step (default ``resetCommand=True``); the adapter steps with
  ``False`` so the applied force holds, and also re-sends it each step.
* ``timestep`` (default 0.001 s) and ``gravity`` (default (0, 0, -9.81)) are
  set from the caller and the description, listed when they differ.

DART integrates with semi-implicit Euler only.  Loading prints a
"negative or zero mass" warning for each zero-mass link (the virtual link
and the base): harmless, the zero inertia is what the description says.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import dartpy as dart
import numpy as np

from xval.harness.engines.base import BodyInertial, EngineBase, as_vector
from xval.symbolic.description import RobotDescription
from xval.harness.engines.output_capture import quiet_known_notices
from xval.symbolic.errors import DescriptionError

_JOINT_TYPE = {"revolute": "RevoluteJoint", "prismatic": "PrismaticJoint"}
_DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
_DEFAULT_TIMESTEP = 0.001


def load_skeleton(path: str, root: str = "fixed") -> Any:
    """Parse a URDF into a DART skeleton with a ``"fixed"`` or ``"floating"`` root joint."""
    loader = dart.utils.DartLoader()
    opts = dart.utils.DartLoaderOptions()
    opts.mDefaultRootJointType = (
        dart.utils.DartLoaderRootJointType.FIXED if root == "fixed" else dart.utils.DartLoaderRootJointType.FLOATING
    )
    loader.setOptions(opts)
    # DART logs a harmless zero-mass notice for the virtual link3 and the base
    with quiet_known_notices():
        skel = loader.parseSkeleton(dart.common.Uri(str(Path(path).resolve())))
    if skel is None:
        raise DescriptionError(path, "(file)", "DART cannot parse it as URDF")
    return skel


class DartEngine(EngineBase):
    """DART simulation of one description.

    Parameters
    ----------
    desc : RobotDescription
        The robot; its joints are found in the URDF by name.
    timestep : float
        Step, s.
    integrator : str, optional
        Only ``"euler"``, semi-implicit Euler (DART's only integrator).
    model_path : str or Path, optional
        URDF file; default the committed ``urdf/<robot>/<robot>.urdf``.
    """

    name = "dart"

    def __init__(
        self,
        desc: RobotDescription,
        *,
        timestep: float,
        integrator: str | None = None,
        model_path: str | Path | None = None,
    ) -> None:
        self._init_common(desc, timestep, integrator, model_path)
        self._set_default("root_joint", "FIXED", "FLOATING", "the default root is a 6-DOF free joint: the arm would fall and M would be 10x10")
        self._set_default("step.resetCommand", False, True, "World.step() clears joint forces after each step; the applied force must hold")
        g = np.array(desc.gravity_values(), dtype=float)
        self._set_default("gravity", g.tolist(), list(_DEFAULT_GRAVITY), "from the description")
        self._set_default("timestep", self.timestep, _DEFAULT_TIMESTEP, "the scenario's engine step; every engine uses the same one")
        self.skel = load_skeleton(self.model_path)
        self._scratch = load_skeleton(self.model_path)  # answers queries without touching the world
        self._joints = self._map_joints(self.skel)
        self._scratch_joints = self._map_joints(self._scratch)
        self._sdofs = np.array([j.getIndexInSkeleton(0) for j in self._scratch_joints])
        self._dofs = np.array([j.getIndexInSkeleton(0) for j in self._joints])
        self.world = dart.simulation.World()
        self.world.setTimeStep(self.timestep)
        self.world.setGravity(g)
        self.world.addSkeleton(self.skel)
        self._scratch.setGravity(g)
        self._tau = np.zeros(self.n)
        self._stepped = False

    def _map_joints(self, skel: Any) -> list[Any]:
        """The skeleton's joint for each description joint (by name), checked for type and extras."""
        joints = []
        for j in self.desc.joints:
            jj = skel.getJoint(j.name)
            if jj is None:
                raise DescriptionError(self.model_path, f"joint {j.name}", f"the description's joint {j.name!r} is missing from the model")
            if jj.getType() != _JOINT_TYPE[j.kind]:
                raise DescriptionError(
                    self.model_path, f"joint {j.name}", f"expected a {_JOINT_TYPE[j.kind]} for the {j.kind} joint, got {jj.getType()}"
                )
            joints.append(jj)
        if skel.getNumDofs() != self.desc.n:
            known = {j.name for j in self.desc.joints}
            extra = [skel.getJoint(k).getName() for k in range(skel.getNumJoints()) if skel.getJoint(k).getNumDofs() > 0]
            extra = [x for x in extra if x not in known]
            raise DescriptionError(self.model_path, f"joint {extra[0] if extra else '?'}", "unknown joint: not in the description")
        return joints

    # ------------------------------------------------------------------ simulation
    def _set(self, skel: Any, dofs: np.ndarray, q: np.ndarray, qd: np.ndarray) -> None:
        pos = np.zeros(skel.getNumDofs())
        vel = np.zeros(skel.getNumDofs())
        pos[dofs] = as_vector(q, self.n, "q")
        vel[dofs] = as_vector(qd, self.n, "qd")
        skel.setPositions(pos)
        skel.setVelocities(vel)

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the state (rad, m, rad/s, m/s); the applied force is kept."""
        self.skel.resetAccelerations()
        self._set(self.skel, self._dofs, q, qd)
        self._stepped = False

    def apply(self, tau: np.ndarray) -> None:
        """Set the generalized force (N m, N), held until changed."""
        self._tau = as_vector(tau, self.n, "tau")

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``timestep`` s (semi-implicit Euler)."""
        forces = np.zeros(self.skel.getNumDofs())
        forces[self._dofs] = self._tau
        for _ in range(int(n)):
            self.skel.setForces(forces)  # re-sent every step as well as resetCommand=False
            self.world.step(False)
        self._stepped = True

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``(q, qd)``."""
        return (
            np.asarray(self.skel.getPositions(), dtype=float)[self._dofs].copy(),
            np.asarray(self.skel.getVelocities(), dtype=float)[self._dofs].copy(),
        )

    def acceleration(self) -> np.ndarray | None:
        """``getAccelerations()`` of the last step (at the state it started from), or None before a step."""
        if not self._stepped:
            return None
        return np.asarray(self.skel.getAccelerations(), dtype=float)[self._dofs].copy()

    # ------------------------------------------------------------------ queries (scratch skeleton)
    def forward_acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """``computeForwardDynamics()`` at ``(q, qd)`` with forces ``tau`` (scratch skeleton), (n,)."""
        sk = self._scratch
        self._set(sk, self._sdofs, q, qd)
        forces = np.zeros(sk.getNumDofs())
        forces[self._sdofs] = as_vector(tau, self.n, "tau")
        sk.setForces(forces)
        sk.computeForwardDynamics()
        out = np.asarray(sk.getAccelerations(), dtype=float)[self._sdofs].copy()
        sk.setForces(np.zeros(sk.getNumDofs()))
        return out

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``getMassMatrix()``, (n, n)."""
        self._set(self._scratch, self._sdofs, q, np.zeros(self.n))
        M = np.asarray(self._scratch.getMassMatrix(), dtype=float)
        return M[np.ix_(self._sdofs, self._sdofs)].copy()

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``getCoriolisAndGravityForces()`` plus joint damping times ``qd`` (zero here), (n,)."""
        self._set(self._scratch, self._sdofs, q, qd)
        h = np.asarray(self._scratch.getCoriolisAndGravityForces(), dtype=float)[self._sdofs]
        damping = np.array([j.getDampingCoefficient(0) for j in self._scratch_joints])
        return h + damping * as_vector(qd, self.n, "qd")

    def energy(self, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
        """``computeKineticEnergy()``, ``computePotentialEnergy()`` (= sum m g z for g = (0, 0, -g)), J."""
        self._set(self._scratch, self._sdofs, q, qd)
        return float(self._scratch.computeKineticEnergy()), float(self._scratch.computePotentialEnergy())

    def body_inertials(self) -> dict[str, BodyInertial]:
        """Mass, COM and inertia of each joint's child body node, in its frame."""
        out: dict[str, BodyInertial] = {}
        for link, j in zip(self.desc.links, self._joints):
            b = j.getChildBodyNode()
            inertia = b.getInertia()
            out[link.name] = {
                "mass": float(inertia.getMass()),
                "com": np.asarray(inertia.getLocalCOM(), dtype=float).copy(),
                "inertia": np.asarray(inertia.getMoment(), dtype=float).copy(),
            }
        return out

    def close(self) -> None:
        """Remove the skeleton from the world and drop references."""
        world = self.__dict__.pop("world", None)
        if world is not None:
            world.removeAllSkeletons()
        self.__dict__.pop("_scratch", None)
