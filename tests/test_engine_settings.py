"""Each non-default engine setting matters: leaving it at the default breaks agreement."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from engine_helpers import REPO, capture_fds, pendulum, require_engine
from xval.harness.engines import ENGINES, Engine, open_engine

Q = np.array([0.1, 0.2, 0.3, 0.4])
#: A state that stays away from the q4 = +-pi/2 gimbal singularity for 2 s.
X_BENIGN = (np.array([0.0, 1.0, -np.pi / 2 + 0.3, 0.2]), np.array([1.0, -1.0, 0.5, 0.5]))
ALL = [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ENGINES]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# ---------------------------------------------------------------- Bullet


@pytest.fixture
def bullet() -> Iterator[Callable[..., Any]]:
    require_engine("bullet")
    from xval.harness.engines.bullet import BulletEngine

    made = []

    def make(**raw: bool) -> Any:
        e = BulletEngine(pendulum(), timestep=1e-3, raw_settings={k for k, v in raw.items() if v})
        made.append(e)
        return e

    yield make
    for e in made:
        e.close()


@pytest.mark.bullet
def test_bullet_inertia_from_file(bullet: Callable[..., Any]) -> None:
    """Without URDF_USE_INERTIA_FROM_FILE Bullet's M is off by more than 1 %."""
    good, raw = bullet(), bullet(inertia_from_file=True)
    assert _rel(raw.mass_matrix(Q), good.mass_matrix(Q)) > 0.01
    assert _rel(good.mass_matrix(Q), open_engine_matrix("bullet")) < 1e-12


def open_engine_matrix(name: str) -> np.ndarray:
    e = open_engine(name, pendulum(), timestep=1e-3)
    try:
        return e.mass_matrix(Q)
    finally:
        e.close()


@pytest.mark.bullet
def test_bullet_default_damping_drains_energy(bullet: Callable[..., Any]) -> None:
    """linear/angularDamping 0.04 (default) loses energy; zero damping conserves it."""
    losses = {}
    for raw in (False, True):
        e = bullet(damping=raw)
        e.reset(*X_BENIGN)
        H0 = sum(e.energy(*X_BENIGN))
        e.step(2000)
        losses[raw] = (H0 - sum(e.energy(*e.state()))) / H0
    assert abs(losses[False]) < 1e-3
    assert losses[True] > 0.02


@pytest.mark.bullet
def test_bullet_default_velocity_motors_lock_joints(bullet: Callable[..., Any]) -> None:
    moving, locked = bullet(), bullet(motors=True)
    for e in (moving, locked):
        e.reset(Q, np.zeros(4))
        e.apply(np.array([0.5, 0.2, 0.0, 0.0]))
        e.step(100)
    assert np.abs(moving.state()[1]).max() > 0.5
    assert np.abs(locked.state()[1]).max() < 1e-2


@pytest.mark.bullet
def test_bullet_max_joint_velocity_clamps(bullet: Callable[..., Any]) -> None:
    fast, clamped = bullet(), bullet(max_joint_velocity=True)
    for e in (fast, clamped):
        e.reset(np.zeros(4), np.array([0.0, 0.0, 0.0, 150.0]))
        e.step(1)
    assert fast.state()[1][3] > 140.0
    assert clamped.state()[1][3] <= 100.0 + 1e-9


@pytest.mark.bullet
def test_bullet_torque_control_lasts_one_step(bullet: Callable[..., Any]) -> None:
    """TORQUE_CONTROL sent once acts for one step only; the adapter re-sends it."""
    import pybullet as p

    held, once, none = bullet(), bullet(), bullet()
    tau = np.array([0.3, 0.0, 0.0, 0.0])
    for e in (held, once, none):
        e.reset(Q, np.zeros(4))
    none.step(50)
    held.apply(tau)
    held.step(50)
    c = once._sim
    p.setJointMotorControlArray(c.body, once._joints, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=c.cid)
    for _ in range(50):
        p.stepSimulation(physicsClientId=c.cid)
    effect_held = held.state()[1][0] - none.state()[1][0]
    effect_once = once.state()[1][0] - none.state()[1][0]
    assert 0 < 10 * effect_once < effect_held  # about 1 step of torque against 50


@pytest.mark.bullet
def test_bullet_gravity_timestep_and_private_client(bullet: Callable[..., Any]) -> None:
    """A fresh client has no gravity and a 1/240 s step; adapters use their own clients."""
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        params = p.getPhysicsEngineParameters(physicsClientId=cid)
    finally:
        p.disconnect(physicsClientId=cid)
    assert params["gravityAccelerationZ"] == 0.0 and params["fixedTimeStep"] == pytest.approx(1 / 240)
    a, b = bullet(), bullet()
    pa = p.getPhysicsEngineParameters(physicsClientId=a._sim.cid)
    assert pa["gravityAccelerationZ"] == -9.81 and pa["fixedTimeStep"] == 1e-3
    assert len({a._sim.cid, a._scratch.cid, b._sim.cid, b._scratch.cid}) == 4
    a.reset(Q, np.zeros(4))
    b.reset(Q, np.zeros(4))
    a.step(100)
    np.testing.assert_array_equal(b.state()[0], Q)


# ---------------------------------------------------------------- DART


@pytest.mark.dart
def test_dart_default_root_joint_is_free() -> None:
    require_engine("dart")
    from xval.harness.engines.dart import load_skeleton

    path = str(REPO / "urdf/scara_pendulum/scara_pendulum.urdf")
    with capture_fds():
        floating, fixed = load_skeleton(path, root="floating"), load_skeleton(path, root="fixed")
    assert floating.getNumDofs() == 10 and floating.getRootJoint().getType() == "FreeJoint"
    assert fixed.getNumDofs() == 4 and fixed.getRootJoint().getType() == "WeldJoint"


@pytest.mark.dart
def test_dart_step_resets_forces_by_default() -> None:
    require_engine("dart")
    with capture_fds():
        e = open_engine("dart", pendulum(), timestep=1e-3)
    tau = np.array([0.3, 0.1, 0.0, 0.0])
    e.skel.setForces(tau)
    e.world.step()  # default resetCommand=True
    assert np.all(np.asarray(e.skel.getForces()) == 0.0)
    e.skel.setForces(tau)
    e.world.step(False)  # what the adapter uses
    np.testing.assert_array_equal(e.skel.getForces(), tau)
    e.close()


# ---------------------------------------------------------------- MuJoCo


@pytest.mark.mujoco
def test_mujoco_energy_needs_enable_flag() -> None:
    require_engine("mujoco")
    import mujoco

    e = open_engine("mujoco", pendulum(), timestep=1e-3)
    m = mujoco.MjModel.from_xml_path(str(REPO / "mjcf/scara_pendulum/scara_pendulum.xml"))
    d = mujoco.MjData(m)
    d.qpos[:] = Q
    d.qvel[:] = 1.0
    mujoco.mj_forward(m, d)
    assert np.all(d.energy == 0.0)
    T, U = e.energy(Q, np.ones(4))
    assert T > 0.0 and U != 0.0
    assert e.info()["settings"]["enable.energy"]["value"] is True


@pytest.mark.mujoco
def test_mujoco_timestep_and_integrator_set_in_code() -> None:
    require_engine("mujoco")
    desc = pendulum()
    euler = open_engine("mujoco", desc, timestep=5e-4)
    rk4 = open_engine("mujoco", desc, timestep=5e-4, integrator="rk4")
    assert euler.model.opt.timestep == 5e-4 and euler.info()["integrator"] == "euler"
    assert rk4.info()["integrator"] == "rk4" and "integrator" in rk4.info()["settings"]
    for e in (euler, rk4):
        e.reset(*X_BENIGN)
        e.step(200)
    assert 0 < np.abs(euler.state()[0] - rk4.state()[0]).max() < 1e-2


# ---------------------------------------------------------------- every adapter


@pytest.mark.parametrize("engine", ALL)
def test_torque_is_held_over_steps(engine: str) -> None:
    require_engine(engine)
    desc = pendulum()
    tau = np.array([0.2, -0.1, 0.01, 0.0])
    with capture_fds():
        once, each, none = (open_engine(engine, desc, timestep=1e-3) for _ in range(3))
    for e in (once, each, none):
        e.reset(Q, np.zeros(4))
    once.apply(tau)
    once.step(200)
    for _ in range(200):
        each.apply(tau)
        each.step()
    none.step(200)
    np.testing.assert_array_equal(np.concatenate(once.state()), np.concatenate(each.state()))
    assert np.abs(once.state()[0] - none.state()[0]).max() > 1e-3
    for e in (once, each, none):
        e.close()


@pytest.mark.parametrize("engine", ALL)
def test_queries_do_not_disturb_and_settings_are_listed(engine: str) -> None:
    require_engine(engine)
    desc = pendulum()
    with capture_fds():
        a, b = open_engine(engine, desc, timestep=1e-3), open_engine(engine, desc, timestep=1e-3)
    for e in (a, b):
        e.reset(*X_BENIGN)
        e.apply(np.array([0.1, 0.0, 0.0, 0.0]))
        e.step(10)
    a.mass_matrix(Q)
    a.bias(Q, np.ones(4))
    a.energy(Q, np.ones(4))
    a.step(10)
    b.step(10)
    np.testing.assert_array_equal(np.concatenate(a.state()), np.concatenate(b.state()))
    assert isinstance(a, Engine)
    info = a.info()
    assert {"name", "version", "integrator", "timestep", "settings"} <= set(info)
    assert info["settings"], "every adapter changes at least one default"
    for key, s in info["settings"].items():
        assert set(s) == {"value", "default", "why"} and s["why"] and s["value"] != s["default"], key
    for e in (a, b):
        e.close()
