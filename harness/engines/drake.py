"""Drake adapter (pydrake 1.51): ``MultibodyPlant`` from the URDF, stepped by Drake's ``Simulator``.

Integrators (``integrator=``), each Drake's own: ``"rk3"`` (default, Drake's
default, error controlled), ``"rk2"``, ``"semi-explicit-euler"`` and
``"implicit-euler"`` (fixed step), the ``Simulator``'s integrators on a
continuous plant (what each is and how it is set:
:mod:`xval.harness.engines.drake_integrators`), and

* ``"discrete"``: a discrete plant (``time_step = h``).  With no contact and no
  joint damping its SAP step (Drake's default solver, ``lagged`` contact
  approximation) is ``v1 = v0 + h M(q0)^-1 (tau - C(q0, v0) v0 + tau_g(q0))``,
  ``q1 = q0 + h v1``: semi-implicit Euler.  SAP treats joint damping
  implicitly (``- h D v1``), so with damping it is no longer that scheme
  (6.4e-3 rad off the semi-implicit twin in 1 s on the damped RPR test arm).
  A discrete plant enforces the URDF's joint limits (limit constraints); xval's
  model has none, so the discrete plant's joints get infinite limits
  (:func:`~xval.harness.engines.drake_import.unlimit_joints`); a continuous
  plant ignores them.

Settings that differ from Drake's defaults are set in code and listed in
``info()["settings"]``: strict parsing (default: warn and load a substitute
for an invalid inertia), the base welded to the world (default: a floating
base), gravity from the description (default (0, 0, -9.81)), ``time_step``
(``MultibodyPlantConfig`` default 0.001 s), and the integrator's own
(:func:`~xval.harness.engines.drake_integrators.integrator_settings`).

Drive terms: a joint with armature gets a ``JointActuator`` (added in code,
the URDF has no transmissions) with the description's rotor inertia and gear
ratio, Drake's own reflected inertia ``N^2 Ia``; its actuation input is fixed
at zero.  Joint damping comes from ``<dynamics damping>``.  Coulomb friction:
cannot represent (MultibodyPlant warns about ``<dynamics friction>`` and
ignores it; the file loads, and :mod:`xval.harness.engines.ledger` reports it).

Loading the URDF (strict parsing and its fallback, the base weld, the rotors'
actuators): :mod:`xval.harness.engines.drake_import`.

Torque enters through ``get_applied_generalized_force_input_port()``.  The
static queries (``mass_matrix``, ``bias``, ``energy``, ``forward_acceleration``)
run on a scratch context (of a second, continuous plant loaded from the same
file when the simulated plant is discrete), so they never touch the
simulation and always answer the continuous dynamics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointIndex
from pydrake.systems.analysis import Simulator

from xval.harness.engines import floating
from xval.harness.engines.base import (
    ZERO_INERTIAL,
    BodyInertial,
    EngineBase,
    as_vector,
    combine_inertials,
    is_virtual_link,
    joint_kind,
    source_joint,
    source_joints,
    source_links,
)
from xval.harness.engines.drake_import import _load_plant, import_settings, load_plant  # noqa: F401 - _load_plant re-exported (tests)
from xval.harness.engines.drake_integrators import integrator_settings, set_integrator
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import DescriptionError

_JOINT_TYPE = {"revolute": "revolute", "prismatic": "prismatic"}


class DrakeEngine(EngineBase):
    """Drake simulation of one description.

    Parameters
    ----------
    desc : RobotDescription
        The robot; its joints are found in the URDF by name.
    timestep : float
        Engine step ``h``, s: the fixed step of the fixed-step integrators,
        the discrete plant's ``time_step``, and the interval at which the
        error-controlled RK3 is stopped.
    integrator : str, optional
        One of :data:`INTEGRATORS`; default ``"rk3"`` (Drake's default).
    model_path : str or Path, optional
        URDF file; default the committed ``urdf/<robot>/<robot>.urdf``.
    """

    name = "drake"

    def __init__(
        self,
        desc: RobotDescription,
        *,
        timestep: float,
        integrator: str | None = None,
        model_path: str | Path | None = None,
    ) -> None:
        self._init_common(desc, timestep, integrator, model_path)
        if not Path(self.model_path).is_file():
            raise DescriptionError(self.model_path, "(file)", "an existing URDF file")
        g = np.asarray(desc.gravity_values(), dtype=float)
        discrete = self.integrator == "discrete"
        self._nf = floating.N_FLOAT if desc.floating else 0
        self._map = floating.FloatingMap(floating.DRAKE, desc.n) if desc.floating else None
        # the floating root: the description's root link (a fixed base: its base link, welded)
        self._root = source_links(desc, floating.N_FLOAT - 1)[0] if desc.floating else desc.source_name(desc.base_link)
        # a joint with armature gets an actuator carrying its rotor inertia and gear ratio (none otherwise)
        rotors = {
            source_joint(desc, i): (desc.value(j.rotor_inertia), desc.value(j.gear_ratio))
            for i, j in enumerate(desc.joints) if i >= self._nf and desc.value(j.armature) != 0.0
        }  # by the file's joint names
        load = (self.model_path, 0.0, g, self._root, bool(desc.floating), rotors)
        plant_step = self.timestep if discrete else 0.0
        self.plant, self._ignored_tags = load_plant(self.model_path, plant_step, g, self._root, bool(desc.floating), rotors)
        # the scratch plant is always continuous: queries answer the continuous dynamics
        self._qplant = self.plant if not discrete else load_plant(*load)[0]
        self._qidx, self._vidx = self._map_joints(self.plant)
        self._qidx_s, self._vidx_s = self._map_joints(self._qplant)
        self._joints_s = [self._qplant.GetJointByName(nm) for nm in source_joints(desc)[self._nf :]]
        self._near = np.zeros(desc.n)
        self._nq, self._nv = self.plant.num_positions(), self.plant.num_velocities()
        self._settings = import_settings(desc, plant_step, g, self._ignored_tags) | integrator_settings(self.integrator, self.timestep)
        if rotors:
            self._settings["JointActuator.rotor_inertia, gear_ratio"] = {
                "value": {k: list(v) for k, v in rotors.items()}, "default": "no actuators (the URDF has no transmissions)",
                "why": "the description's rotor inertia Ia and gear ratio N, Drake's own reflected inertia N^2 Ia",
            }

        self.simulator = Simulator(self.plant)
        self.context = self.simulator.get_mutable_context()
        self._force_port = self.plant.get_applied_generalized_force_input_port()
        self._tau = np.zeros(self.n)
        # kept and written in place: a fresh FixValue per apply costs ~14 us, the in-place write ~2 us
        self._force = self._force_port.FixValue(self.context, np.zeros(self._nv))
        if self.plant.num_actuators():  # the rotors' actuators: zero actuation, the torque is the applied force
            self.plant.get_actuation_input_port().FixValue(self.context, np.zeros(self.plant.num_actuated_dofs()))
        integ = set_integrator(self.simulator, self.integrator, self.timestep)
        if integ is not None:
            self._integ = integ

        self._scratch = self._qplant.CreateDefaultContext()
        self._force_port_s = self._qplant.get_applied_generalized_force_input_port()
        self._force_s = self._force_port_s.FixValue(self._scratch, np.zeros(self._nv))
        if self._qplant.num_actuators():
            self._qplant.get_actuation_input_port().FixValue(self._scratch, np.zeros(self._qplant.num_actuated_dofs()))
        self._acc_port = self._qplant.get_generalized_acceleration_output_port()
        self._k = 0  # engine steps since the last reset; the context time is k h
        self._last_start: np.ndarray | None = None
        self.simulator.Initialize()

    # ------------------------------------------------------------------ setup
    def _map_joints(self, plant: MultibodyPlant) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity indices of each description joint (by name); types and extras checked.

        Floating: the root body's quaternion floating joint first, positions
        ``(qw, qx, qy, qz, x, y, z)`` (7) and velocities ``(w_W, v_W)`` (6).
        """
        qidx, vidx = [], []
        known = set(source_joints(self.desc))
        if self._nf:
            body = plant.GetBodyByName(self._root)
            if not body.is_floating_base_body():
                raise DescriptionError(self.model_path, f"link {self._root}", "a free root body for the floating base")
            qs, vs = body.floating_positions_start(), body.floating_velocities_start_in_v()
            qidx.extend(range(qs, qs + 7))
            vidx.extend(range(vs, vs + 6))
            for k in range(plant.num_joints()):
                jj = plant.get_joint(JointIndex(k))
                if jj.child_body().index() == body.index() and jj.num_velocities() == 6:
                    known.add(jj.name())  # Drake's own floating joint (named after the body)
        for i in range(self._nf, self.desc.n):
            j = self.desc.joints[i]
            name = source_joint(self.desc, i)  # the file's name
            if not plant.HasJointNamed(name):
                raise DescriptionError(self.model_path, f"joint {name}", f"the description's joint {name!r} is missing from the model")
            jj = plant.GetJointByName(name)
            if jj.type_name() != _JOINT_TYPE[joint_kind(self.desc, i)] or jj.num_velocities() != 1:
                raise DescriptionError(self.model_path, f"joint {name}", f"expected a {j.kind} joint, got Drake joint type {jj.type_name()!r}")
            qidx.append(jj.position_start())
            vidx.append(jj.velocity_start())
        extra = sorted(
            plant.get_joint(JointIndex(k)).name()
            for k in range(plant.num_joints())
            if plant.get_joint(JointIndex(k)).num_velocities() > 0 and plant.get_joint(JointIndex(k)).name() not in known
        )
        if extra or plant.num_velocities() != self.desc.n:
            raise DescriptionError(self.model_path, f"joint {extra[0] if extra else '?'}", "unknown joint: not in the description")
        return np.array(qidx), np.array(vidx)

    # ------------------------------------------------------------------ simulation
    def _x(self, qidx: np.ndarray, vidx: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        x = np.zeros(self._nq + self._nv)
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "qd")
        if self._map is None:
            x[qidx] = q
            x[self._nq + vidx] = qd
            return x
        x[qidx[:4]] = floating.quaternion_wxyz(*q[3:6])
        x[qidx[4:7]] = q[:3]
        x[qidx[7:]] = q[6:]
        x[self._nq + vidx] = self._map.engine_velocity(q, qd)
        return x

    def _from_x(self, x: np.ndarray, qidx: np.ndarray, vidx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Description ``(q, qd)`` of a plant state; floating: yaw and roll continuous from the last read."""
        if self._map is None:
            return x[qidx].copy(), x[self._nq + vidx].copy()
        R = floating.quaternion_to_matrix(x[qidx[:4]])
        q, qd = self._map.from_engine(x[qidx[4:7]], R, x[self._nq + vidx], x[qidx[7:]], self._near)
        self._near = q.copy()
        return q, qd

    def _gen_force(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return tau if self._map is None else self._map.engine_force(np.asarray(q, float), tau)

    def reset(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the state (rad, m, rad/s, m/s) at time 0; the applied force is kept."""
        x = self._x(self._qidx, self._vidx, q, qd)
        self._near = as_vector(q, self.n, "q")
        self.context.SetTime(0.0)
        self.plant.SetPositionsAndVelocities(self.context, x)
        self._k = 0
        self._last_start = None
        self.simulator.Initialize()  # drops the integrator's cached derivatives and step-size guess

    def apply(self, tau: np.ndarray) -> None:
        """Set the generalized force (N m, N), held until changed."""
        self._tau = as_vector(tau, self.n, "tau")
        full = np.zeros(self._nv)
        # floating: S^-T tau at the current state (held over the steps; the base force is normally zero)
        full[self._vidx] = self._gen_force(self.state()[0] if self._map is not None else None, self._tau)
        self._force.GetMutableData().get_mutable_value().SetFromVector(full)  # marks the input changed

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps of ``timestep`` s (``Simulator.AdvanceTo`` to the next multiples of h)."""
        n = int(n)
        if n <= 0:
            return
        h = self.timestep
        for _ in range(n - 1):
            self._k += 1
            self.simulator.AdvanceTo(self._k * h)
        self._last_start = self.plant.GetPositionsAndVelocities(self.context).copy()
        self._last_tau = self._tau.copy()
        self._k += 1
        self.simulator.AdvanceTo(self._k * h)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``(q, qd)``."""
        x = self.plant.GetPositionsAndVelocities(self.context)
        return self._from_x(x, self._qidx, self._vidx)

    def acceleration(self) -> np.ndarray | None:
        """``qdd`` of the last step at the state it started from, or None before a step.

        Continuous plant: the generalized-acceleration output port of Drake's
        forward dynamics at that state and force.  Discrete plant: the step's
        ``(v1 - v0) / h``, which is what its output port reports.
        """
        if self._last_start is None or self._map is not None:
            return None
        x0 = self._last_start
        if self.integrator == "discrete":
            v1 = self.plant.GetVelocities(self.context)
            return ((v1 - x0[self._nq :]) / self.timestep)[self._vidx].copy()
        return self.forward_acceleration(x0[self._qidx], x0[self._nq + self._vidx], self._last_tau)

    # ------------------------------------------------------------------ queries (scratch context)
    def _set_scratch(self, q: np.ndarray, qd: np.ndarray) -> Any:
        self._qplant.SetPositionsAndVelocities(self._scratch, self._x(self._qidx_s, self._vidx_s, q, qd))
        return self._scratch

    def forward_acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray | None:
        """Drake's generalized-acceleration output port at ``(q, qd)`` with force ``tau``, (n,)."""
        ctx = self._set_scratch(q, qd)
        full = np.zeros(self._nv)
        full[self._vidx_s] = self._gen_force(q, as_vector(tau, self.n, "tau"))
        self._force_s.GetMutableData().get_mutable_value().SetFromVector(full)
        a = np.asarray(self._acc_port.Eval(ctx), dtype=float)[self._vidx_s].copy()
        return a if self._map is None else self._map.acceleration(np.asarray(q, float), np.asarray(qd, float), a)

    def _mass(self, ctx: Any) -> np.ndarray:
        return np.asarray(self._qplant.CalcMassMatrix(ctx), dtype=float)[np.ix_(self._vidx_s, self._vidx_s)].copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``CalcMassMatrix``, (n, n); floating: ``S^T M_e S``."""
        M = self._mass(self._set_scratch(q, np.zeros(self.n)))
        return M if self._map is None else self._map.mass_matrix(np.asarray(q, float), M)

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``CalcBiasTerm - CalcGravityGeneralizedForces`` plus joint damping times ``qd``, (n,).

        Drake's ``tau_g`` is the force gravity applies (right-hand side), so
        ``G = -tau_g``.
        """
        ctx = self._set_scratch(q, qd)
        c = np.asarray(self._qplant.CalcBiasTerm(ctx), dtype=float)
        tau_g = np.asarray(self._qplant.CalcGravityGeneralizedForces(ctx), dtype=float)
        damping = np.array([j.GetDampingVector(ctx)[0] for j in self._joints_s])
        qd = as_vector(qd, self.n, "qd")
        h = (c - tau_g)[self._vidx_s]
        h[self._nf :] += damping * qd[self._nf :]
        return h if self._map is None else self._map.bias(np.asarray(q, float), qd, self._mass(ctx), h)

    def _fixed_potential(self) -> float:
        """Gravity's potential energy of the bodies welded to the world (the base and what it merged), J: a constant."""
        plant = self._qplant
        ctx = plant.CreateDefaultContext()
        g = plant.gravity_field().gravity_vector()
        U = 0.0
        for body in plant.GetBodiesWeldedTo(plant.world_body()):
            M = body.default_spatial_inertia()
            if body.index() == plant.world_body().index() or M.get_mass() == 0.0:
                continue
            U -= float(M.get_mass()) * float(g @ (plant.EvalBodyPoseInWorld(ctx, body) @ M.get_com()))
        return U

    def energy(self, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
        """``CalcKineticEnergy``, ``CalcPotentialEnergy`` (gravity's, zero at the world origin), J.

        The potential of the bodies welded to the world (a massive URDF base)
        is taken out: the description's ``U`` sums its moving links only.
        """
        if not hasattr(self, "_U_fixed"):
            self._U_fixed = self._fixed_potential()
        ctx = self._set_scratch(q, qd)
        return float(self._qplant.CalcKineticEnergy(ctx)), float(self._qplant.CalcPotentialEnergy(ctx)) - self._U_fixed

    def body_inertials(self) -> dict[str, BodyInertial]:
        """Mass, COM and inertia about the COM of each description link in its URDF frame, from Drake's default spatial inertias.

        Drake keeps a URDF fixed joint's child as a welded body; the bodies
        named in the link's ``merged`` list are summed with their relative
        pose (``CalcRelativeTransform`` at the default context).
        """
        plant = self._qplant
        ctx = plant.CreateDefaultContext()
        out: dict[str, BodyInertial] = {}
        for i, link in enumerate(self.desc.links):
            if is_virtual_link(self.desc, i):
                out[link.name] = dict(ZERO_INERTIAL)  # type: ignore[assignment]
                continue
            names = [nm for nm in source_links(self.desc, i) if plant.HasBodyNamed(nm)]
            if not names or names[0] != source_links(self.desc, i)[0]:
                continue  # not in the model: the check reports it missing
            own = plant.GetBodyByName(names[0]).body_frame()
            parts = []
            for nm in names:
                body = plant.GetBodyByName(nm)
                M = body.default_spatial_inertia()
                com = np.asarray(M.get_com(), dtype=float)
                about_com = M.Shift(com)  # Drake's own shift from the body origin to the centre of mass
                X = plant.CalcRelativeTransform(ctx, own, body.body_frame())
                parts.append((X.rotation().matrix(), X.translation(), {
                    "mass": float(M.get_mass()),
                    "com": com.copy(),
                    "inertia": np.asarray(about_com.CalcRotationalInertia().CopyToFullMatrix3(), dtype=float),
                }))
            out[link.name] = combine_inertials(parts) if len(parts) > 1 else parts[0][2]
        return out

    def close(self) -> None:
        """Drop the simulator, contexts and plants."""
        for k in ("simulator", "context", "_integ", "_force", "_force_s", "_scratch", "_force_port", "_force_port_s", "_acc_port", "_qplant", "plant"):
            self.__dict__.pop(k, None)
