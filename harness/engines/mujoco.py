"""MuJoCo adapter: loads the MJCF, maps joints by name, steps with ``mj_step``.

Settings (all in code, each listed in ``info()["settings"]``):

* ``timestep``: from the caller (MuJoCo default 0.002 s).
* ``integrator``: from the caller, default ``"euler"`` (MuJoCo's default,
  semi-implicit Euler); also ``"implicitfast"``, ``"implicit"``, ``"rk4"``.
* ``enable.energy``: on (default off); without it ``d.energy`` stays zero.
* ``gravity``: from the description, listed only when it differs from
  MuJoCo's default (0, 0, -9.81).
* ``disable.limit``: on when the model has limited joints (default off):
  limits are read and reported, they do not enter xval's dynamics.

The applied force goes to ``qfrc_applied``, which MuJoCo keeps between steps.

Model files: :mod:`xval.harness.engines.mujoco_import` (MjSpec, the URDF
compiler options, the free joint of a floating root).

Joints are found by the file's names; a joint the description merged (fixed) is not
one.  A floating description (:mod:`xval.harness.engines.floating`) maps
its six virtual joints onto the root body's free joint, added by the
adapter when a URDF (or an MJCF without one) gives none:
``qpos = (p, quaternion w x y z)``, ``qvel = (linear velocity, world frame;
angular velocity, body frame)``.

MuJoCo's warnings ("Nan, Inf or huge value in QACC ...") go through a user
warning handler installed on import (:mod:`xval.harness.engines.mujoco_warnings`):
each is kept by the engine whose call raised it and listed in its
``info()["warnings"]`` (so in the run's report), instead of being printed and
appended to ``MUJOCO_LOG.TXT`` in the current directory.  A warning outside any
engine's call goes to this module's logger.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from xval.harness.engines import floating
from xval.harness.engines.base import (
    ZERO_INERTIAL,
    BodyInertial,
    EngineBase,
    StepJacobian,
    as_vector,
    combine_inertials,
    is_virtual_link,
    joint_kind,
    relative_pose,
    source_joint,
    source_joints,
    source_links,
)
from xval.harness.engines.mujoco_import import compile_model
from xval.harness.engines.mujoco_warnings import Collecting
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import DescriptionError

INTEGRATORS: dict[str, int] = {
    "euler": int(mujoco.mjtIntegrator.mjINT_EULER),
    "implicitfast": int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
    "implicit": int(mujoco.mjtIntegrator.mjINT_IMPLICIT),
    "rk4": int(mujoco.mjtIntegrator.mjINT_RK4),
}
_JOINT_TYPE = {"revolute": int(mujoco.mjtJoint.mjJNT_HINGE), "prismatic": int(mujoco.mjtJoint.mjJNT_SLIDE)}
_DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
_DEFAULT_TIMESTEP = 0.002


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), (3, 3)."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=float))
    return R.reshape(3, 3)


class MujocoEngine(EngineBase):
    """MuJoCo simulation of one description.

    Parameters
    ----------
    desc : RobotDescription
        The robot; its joints are found in the MJCF by name.
    timestep : float
        Step, s.
    integrator : str, optional
        One of :data:`INTEGRATORS`; default ``"euler"``.
    model_path : str or Path, optional
        MJCF file; default the committed ``mjcf/<robot>/<robot>.xml`` (or, if
        missing, :func:`write_mjcf` of the description).
    """

    name = "mujoco"

    def __init__(
        self,
        desc: RobotDescription,
        *,
        timestep: float,
        integrator: str | None = None,
        model_path: str | Path | None = None,
    ) -> None:
        self._init_common(desc, timestep, integrator, model_path)
        self.warnings: list[str] = []  # MuJoCo's warnings raised by this engine's calls, in order
        self._collect = Collecting(self.warnings)
        imported = compile_model(self.model_path, desc, self._collect, self._set_default)
        self.model, self.compiler, self._root_body = imported.model, imported.compiler, imported.root_body
        m = self.model
        # Step size: the caller's, not the file's or MuJoCo's default.
        m.opt.timestep = self.timestep
        self._set_default("timestep", self.timestep, _DEFAULT_TIMESTEP, "the scenario's engine step; every engine uses the same one")
        m.opt.integrator = INTEGRATORS[self.integrator]
        self._set_default("integrator", self.integrator, "euler", "chosen by the caller")
        # Energy is only computed with the enable flag; otherwise d.energy stays 0.
        m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
        self._set_default("enable.energy", True, False, "d.energy (T, U) is computed only with mjENBL_ENERGY; it stays zero otherwise")
        if np.any(m.jnt_limited):
            # joint limits are read and reported, never part of xval's dynamics: MuJoCo would add
            # limit constraint forces to qacc (and the steps) once a joint leaves its range
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
            self._set_default("disable.limit", True, False, "joint limits do not enter xval's dynamics; MuJoCo would add constraint forces past a joint's range")
        g = tuple(float(x) for x in desc.gravity_values())
        m.opt.gravity[:] = g
        self._set_default("gravity", list(g), list(_DEFAULT_GRAVITY), "from the description")
        self._map_joints()
        self.data = mujoco.MjData(m)
        self._scratch = mujoco.MjData(m)  # answers mass_matrix/bias/energy without touching self.data
        self._tau = np.zeros(self.n)
        with self._collect:
            mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------ setup
    def _map_joints(self) -> None:
        """Find each description joint in the model by name (a floating root: the root body's free joint); check types and extras."""
        m = self.model
        qadr, dadr, jids = [], [], []
        first = 0
        self._free_q = self._free_d = -1
        if self.desc.floating:
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self._root_body)
            jid = int(m.body_jntadr[b])
            self._free_q, self._free_d = int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])
            self._root_id = b
            dadr.extend(range(self._free_d, self._free_d + 6))
            jids.append(jid)
            first = floating.N_FLOAT
        for i in range(first, self.desc.n):
            j = self.desc.joints[i]
            name = source_joint(self.desc, i)  # the file's name
            kind = joint_kind(self.desc, i)
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise DescriptionError(self.model_path, f"joint {name}", f"the description's joint {name!r} is missing from the model")
            if int(m.jnt_type[jid]) != _JOINT_TYPE[kind]:
                raise DescriptionError(
                    self.model_path,
                    f"joint {name}",
                    f"expected a {'hinge' if kind == 'revolute' else 'slide'} joint for the {j.kind} joint, "
                    f"got MuJoCo joint type {int(m.jnt_type[jid])}",
                )
            qadr.append(int(m.jnt_qposadr[jid]))
            dadr.append(int(m.jnt_dofadr[jid]))
            jids.append(jid)
        if m.nv != self.desc.n:
            names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(m.njnt)}
            extra = sorted(str(x) for x in names - set(source_joints(self.desc)))
            raise DescriptionError(self.model_path, f"joint {extra[0] if extra else '?'}", "unknown joint: not in the description")
        self._qadr = np.array(qadr, dtype=int)  # joints after the floating root
        self._dadr = np.array(dadr, dtype=int)  # every description velocity (free joint first when floating)
        self._jadr = self._dadr[first:]
        self._jid = jids
        self._map = floating.FloatingMap(floating.MUJOCO, self.desc.n) if self.desc.floating else None
        self._last_q = np.zeros(self.desc.n)

    def _write_state(self, d: mujoco.MjData, q: np.ndarray, qd: np.ndarray) -> None:
        """Description ``(q, qd)`` into ``d.qpos`` / ``d.qvel`` (through the free joint's convention when floating)."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "qd")
        if self._map is None:
            d.qpos[self._qadr] = q
            d.qvel[self._dadr] = qd
            return
        a = self._free_q
        d.qpos[a : a + 3] = q[:3]
        d.qpos[a + 3 : a + 7] = floating.quaternion_wxyz(*q[3:6])
        d.qpos[self._qadr] = q[floating.N_FLOAT :]
        d.qvel[self._dadr] = self._map.engine_velocity(q, qd)

    def _engine_force(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return tau if self._map is None else self._map.engine_force(q, tau)

    # ------------------------------------------------------------------ simulation
    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the state (rad, m, rad/s, m/s); the applied force is kept."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        self._write_state(d, q, qd)
        self._last_q = as_vector(q, self.n, "q")
        d.qfrc_applied[self._dadr] = self._engine_force(self._last_q, self._tau)
        with self._collect:
            mujoco.mj_forward(self.model, d)
        self._stepped = False

    def apply(self, tau: np.ndarray) -> None:
        """Set the generalized force (N m, N); ``qfrc_applied`` persists across steps.

        Floating: the free joint's force doing the same power, ``S^-T tau``, at
        the current state, re-evaluated before every step.
        """
        self._tau = as_vector(tau, self.n, "tau")
        self.data.qfrc_applied[self._dadr] = self._engine_force(self._last_q, self._tau)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``timestep`` s."""
        moving_base_force = self._map is not None and bool(np.any(self._tau[: floating.N_FLOAT] != 0.0))
        with self._collect:
            for _ in range(int(n)):
                if moving_base_force:
                    self.data.qfrc_applied[self._dadr] = self._engine_force(self.state()[0], self._tau)
                mujoco.mj_step(self.model, self.data)
        self._stepped = True
        if self._map is not None:
            self._last_q = self.state()[0]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``(q, qd)``; floating: the root pose as (x, y, z, yaw, pitch, roll), yaw and roll continuous."""
        d = self.data
        if self._map is None:
            return d.qpos[self._qadr].copy(), d.qvel[self._dadr].copy()
        a = self._free_q
        R = _quat_to_mat(d.qpos[a + 3 : a + 7])
        return self._map.from_engine(d.qpos[a : a + 3].copy(), R, d.qvel[self._dadr].copy(), d.qpos[self._qadr].copy(), self._last_q)

    def acceleration(self) -> np.ndarray | None:
        """``d.qacc`` of the last step, or None before a step.

        With Euler and implicitfast it was computed at the state the step
        started from.  With RK4 MuJoCo leaves the acceleration of an
        intermediate stage in ``qacc`` (measured: it does not pair with the
        start state), so None is returned: compute it from the state instead.
        """
        if not self._stepped or self.integrator == "rk4" or self._map is not None:
            return None  # floating: the step's start state is not kept; compute it from the state instead
        return self.data.qacc[self._dadr].copy()

    # ------------------------------------------------------------------ queries (scratch data)
    def _at(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray | None = None) -> mujoco.MjData:
        """The scratch data after ``mj_forward`` at ``(q, qd)`` with ``qfrc_applied = tau`` (default 0)."""
        s = self._scratch
        s.qpos[:] = self.model.qpos0
        s.qvel[:] = 0.0
        s.qfrc_applied[:] = 0.0
        self._write_state(s, q, qd)
        if tau is not None:
            s.qfrc_applied[self._dadr] = self._engine_force(np.asarray(q, float), as_vector(tau, self.n, "tau"))
        with self._collect:
            mujoco.mj_forward(self.model, s)
        return s

    def _full_mass(self, s: mujoco.MjData) -> np.ndarray:
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, s, M)
        return M[np.ix_(self._dadr, self._dadr)].copy()

    @property
    def qpos_addresses(self) -> np.ndarray:
        """Indices into ``data.qpos`` of the description's joints, in description order (after a floating root)."""
        return self._qadr.copy()

    @property
    def dof_addresses(self) -> np.ndarray:
        """Indices into ``data.qvel`` (and qacc, qfrc_*) of the description's joints."""
        return self._dadr.copy()

    def forward_acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """``qacc`` of ``mj_forward`` at ``(q, qd)`` with ``qfrc_applied = tau`` (scratch data), (n,)."""
        a = self._at(q, qd, tau).qacc[self._dadr].copy()
        return a if self._map is None else self._map.acceleration(np.asarray(q, float), np.asarray(qd, float), a)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` from ``mj_fullM``, (n, n); floating: ``S^T M_e S``."""
        M = self._full_mass(self._at(q, np.zeros(self.n)))
        return M if self._map is None else self._map.mass_matrix(np.asarray(q, float), M)

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``qfrc_bias - qfrc_passive`` (Coriolis, centrifugal, gravity, damping), (n,); floating: ``S^T (h_e + M_e Sdot qd)``."""
        s = self._at(q, qd)
        h = (s.qfrc_bias - s.qfrc_passive)[self._dadr].copy()
        if self._map is None:
            return h
        return self._map.bias(np.asarray(q, float), np.asarray(qd, float), self._full_mass(s), h)

    def energy(self, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
        """MuJoCo's ``d.energy``: ``(T, U)``, J."""
        s = self._at(q, qd)
        return float(s.energy[1]), float(s.energy[0])

    def body_inertials(self) -> dict[str, BodyInertial]:
        """Mass, COM and inertia of each description link, in the source file's frame of the link.

        A URDF's or MJCF's link: the sum of the MuJoCo bodies named in its
        ``merged`` list (bodies fused by the compiler are already inside their
        parent), in its own body's frame.  A description exported from TOML:
        each joint's body; a massless link merged into its child's body has
        no MuJoCo body and is reported with zero mass and inertia.
        """
        if self.desc.source_format != "toml" or self.desc.floating:
            return self._merged_inertials()
        m = self.model
        out: dict[str, BodyInertial] = {}
        for i, link in enumerate(self.desc.links):
            jid = self._jid[i]
            b = int(m.jnt_bodyid[jid])
            last_joint = int(m.body_jntadr[b]) + int(m.body_jntnum[b]) - 1
            if last_joint != jid:  # merged massless link: its joint sits in the child's body
                out[link.name] = {"mass": 0.0, "com": np.zeros(3), "inertia": np.zeros((3, 3))}
                continue
            R = _quat_to_mat(m.body_iquat[b])
            out[link.name] = {
                "mass": float(m.body_mass[b]),
                "com": m.body_ipos[b].copy(),
                "inertia": R @ np.diag(m.body_inertia[b]) @ R.T,
            }
        return out

    def _merged_inertials(self) -> dict[str, BodyInertial]:
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)  # bodies merged into one link are welded: any configuration gives their relative pose
        out: dict[str, BodyInertial] = {}
        for i, link in enumerate(self.desc.links):
            if is_virtual_link(self.desc, i):
                out[link.name] = dict(ZERO_INERTIAL)  # type: ignore[assignment]
                continue
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, nm) for nm in source_links(self.desc, i)]
            if ids[0] < 0:
                continue  # not in the model: the check reports it missing
            own = ids[0]
            parts = []
            for b in (b for b in ids if b >= 0):
                R, p = relative_pose(d.xmat[own].reshape(3, 3), d.xpos[own], d.xmat[b].reshape(3, 3), d.xpos[b])
                Ri = _quat_to_mat(m.body_iquat[b])
                parts.append((R, p, {"mass": float(m.body_mass[b]), "com": m.body_ipos[b].copy(), "inertia": Ri @ np.diag(m.body_inertia[b]) @ Ri.T}))
            out[link.name] = combine_inertials(parts)
        return out

    def info(self) -> dict[str, Any]:
        """The shared ``info()`` plus MuJoCo's warnings so far and the compiler options in effect (``import``)."""
        out = super().info()
        out["warnings"] = list(self.warnings)
        out["import"] = dict(self.compiler)
        return out

    def step_jacobian(self, x0: np.ndarray, tau0: np.ndarray, columns: Sequence[int], eps_x: float, eps_u: float) -> StepJacobian:
        """``A`` from ``mjd_transitionFD`` (centred) where MuJoCo supports the integrator, ``B`` by centred differences.

        ``mjd_transitionFD`` gives ``B`` with respect to ``ctrl`` only, and a
        model without actuators has none, so ``B`` (with respect to
        ``qfrc_applied``, the force every engine takes) comes from centred
        differences of one step.  MuJoCo 4.0 refuses RK4 there; ``A`` is then
        the differences too.  The differences' ``A`` is kept as a cross-check.
        """
        fd = super().step_jacobian(x0, tau0, columns, eps_x, eps_u)
        m = self.model
        if self.integrator == "rk4" or m.nq != m.nv:
            why = "MuJoCo does not support RK4 in mjd_transitionFD" if self.integrator == "rk4" else "nq != nv"
            return StepJacobian(fd.Ad, fd.Bd, fd.method_A + f" ({why})", fd.method_B)
        n = self.n
        d = mujoco.MjData(m)
        d.qpos[self._qadr] = np.asarray(x0, float)[:n]
        d.qvel[self._dadr] = np.asarray(x0, float)[n:]
        d.qfrc_applied[self._dadr] = np.asarray(tau0, float)
        nx = 2 * m.nv + m.na
        A_full = np.zeros((nx, nx))
        with self._collect:
            mujoco.mj_forward(m, d)
            mujoco.mjd_transitionFD(m, d, eps_x, True, A_full, None, None, None)
        idx = np.concatenate([self._dadr, m.nv + self._dadr])  # tangent position index = dof index for hinge/slide
        return StepJacobian(A_full[np.ix_(idx, idx)], fd.Bd, f"mujoco.mjd_transitionFD(eps={eps_x:g}, centred)", fd.method_B, cross_check=fd.Ad)

    def close(self) -> None:
        """Drop the model and data."""
        self.__dict__.pop("data", None)
        self.__dict__.pop("_scratch", None)
