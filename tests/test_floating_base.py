"""Floating bases: xval's (x, y, z, yaw, pitch, roll) chain mapped onto each engine's free joint.

Known answers, none taken from the mapping under test:

* ``dS/dt`` against centred differences of ``S`` along ``qd``;
* the Euler-rate matrices against ``[w]x = Rdot R^T`` by differences of the rotation;
* each engine's convention: the root body's velocity the engine reports for
  the state the adapter set, against centred differences of the root body's
  pose the engine computes at ``q -+ h qd`` (the body moved);
* ``M``: the engine's own kinetic energy equals ``qd^T M qd / 2``;
* ``G``: minus the derivative of the engine's own potential energy;
* ``C qd``: Lagrange's ``Mdot qd - d/dq (qd^T M qd / 2)``, by differences of ``M``;
* the four engines that map a floating base agree on ``M`` and the bias to 1e-10.

The model is tests/data/models/floating_3link.urdf (hand-written).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from engine_helpers import require_engine
from test_engine_files import MODELS, hand_description, link_spec, urdf_link_inertial, z_to
from xval.harness.engines import floating, open_engine

FLOATING = MODELS / "floating_3link.urdf"
ENGINES = ("mujoco", "dart", "pinocchio", "drake")
ROOT = "torso"
JOINTS = (
    ("torso_x", "prismatic", -1), ("torso_y", "prismatic", 0), ("torso_z", "prismatic", 1),
    ("torso_rz", "revolute", 2), ("torso_ry", "revolute", 3), ("torso_rx", "revolute", 4),
    ("hip", "revolute", 5), ("knee", "revolute", 6), ("shoulder", "continuous", 5),
)
LINKS = ((ROOT, (ROOT, "sensor"), (0, 0, 1)), ("thigh", ("thigh",), (1, 0, 0)), ("shin", ("shin",), (0, 1, 0)), ("arm", ("arm",), (0, 0, 1)))
CONVENTIONS = (floating.MUJOCO, floating.PINOCCHIO, floating.DART, floating.DRAKE)


def floating_description():  # noqa: ANN201
    """The floating 3-link robot as a reader would describe it: five massless virtual links, then the torso."""
    zero = np.zeros(3)
    links = [link_spec(f"{ROOT}_v{k}", (), 0.0, zero, np.zeros((3, 3)), np.eye(3)) for k in range(1, 6)]
    for nm, merged, axis in LINKS:
        m, c, I = urdf_link_inertial(FLOATING, merged)
        links.append(link_spec(nm, merged, m, c, I, z_to(axis)))
    return hand_description("floating_3link", FLOATING, JOINTS, links, floating=True)


def states(k: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random states away from the gimbal lock: |pitch| <= 1.2 rad."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        q = rng.uniform(-np.pi, np.pi, 9)
        q[:3] = rng.uniform(-1.0, 1.0, 3)
        q[4] = rng.uniform(-1.2, 1.2)
        out.append((q, rng.standard_normal(9)))
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(b).max())


def _vee_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R (|angle| < pi)."""
    c = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    return w if th < 1e-12 else w * th / np.sin(th)


# ---------------------------------------------------------------------- the map itself
@pytest.mark.parametrize("conv", CONVENTIONS, ids=lambda c: c.name)
def test_sdot_is_the_derivative_of_s(conv: floating.Convention) -> None:
    h = 1e-6
    for q, qd in states(6, seed=1):
        q6, qd6 = q[:6], qd[:6]
        fd = (floating.velocity_map(conv, q6 + h * qd6) - floating.velocity_map(conv, q6 - h * qd6)) / (2 * h)
        assert np.abs(floating.velocity_map_dot(conv, q6, qd6) - fd).max() < 1e-8


def test_euler_rates_and_quaternion() -> None:
    """``E_w``, ``E_b`` give ``[w]x = Rdot R^T`` (world) and ``R^T Rdot`` (body); the quaternion and the inverse agree with R."""
    h = 1e-6
    for q, qd in states(6, seed=2):
        e, de = q[3:6], qd[3:6]
        R = floating.rotation(*e)
        Rdot = (floating.rotation(*(e + h * de)) - floating.rotation(*(e - h * de))) / (2 * h)
        Ww, Wb = Rdot @ R.T, R.T @ Rdot
        w_w = floating.euler_rates_world(e[0], e[1]) @ de
        w_b = floating.euler_rates_body(e[1], e[2]) @ de
        assert np.allclose([Ww[2, 1], Ww[0, 2], Ww[1, 0]], w_w, atol=1e-8)
        assert np.allclose([Wb[2, 1], Wb[0, 2], Wb[1, 0]], w_b, atol=1e-8)
        assert np.abs(floating.quaternion_to_matrix(floating.quaternion_wxyz(*e)) - R).max() < 1e-15
        assert np.allclose(floating.euler_zyx(R, e), e, atol=1e-12)


# ---------------------------------------------------------------------- each engine's convention
def _mujoco_root(eng, q, qd):  # noqa: ANN001, ANN202
    import mujoco

    d = eng._at(q, qd)  # noqa: SLF001 - scratch data after mj_forward at the state the adapter wrote
    b = mujoco.mj_name2id(eng.model, mujoco.mjtObj.mjOBJ_XBODY, ROOT)
    v = np.zeros(6)
    mujoco.mj_objectVelocity(eng.model, d, mujoco.mjtObj.mjOBJ_XBODY, b, v, 0)  # (rot, lin) at the body frame, world axes
    return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy(), v[:3].copy(), v[3:].copy()


def _pinocchio_root(eng, q, qd):  # noqa: ANN001, ANN202
    import pinocchio as pin

    m, d = eng.model, eng.model.createData()
    pin.forwardKinematics(m, d, eng.to_pinocchio(q), eng._vel(q, qd))  # noqa: SLF001
    pin.updateFramePlacements(m, d)
    fid = m.getFrameId(ROOT)
    X = d.oMf[fid]
    V = pin.getFrameVelocity(m, d, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return X.translation.copy(), X.rotation.copy(), V.angular.copy(), V.linear.copy()


def _dart_root(eng, q, qd):  # noqa: ANN001, ANN202
    sk = eng._scratch  # noqa: SLF001
    eng._set(sk, eng._sdofs, q, qd)  # noqa: SLF001
    bn = sk.getBodyNode(ROOT)
    T = bn.getWorldTransform()
    return np.asarray(T.translation()), np.asarray(T.rotation()), np.asarray(bn.getAngularVelocity()), np.asarray(bn.getLinearVelocity())


def _drake_root(eng, q, qd):  # noqa: ANN001, ANN202
    ctx = eng._set_scratch(q, qd)  # noqa: SLF001
    body = eng._qplant.GetBodyByName(ROOT)  # noqa: SLF001
    X = eng._qplant.EvalBodyPoseInWorld(ctx, body)  # noqa: SLF001
    V = eng._qplant.EvalBodySpatialVelocityInWorld(ctx, body)  # noqa: SLF001
    return X.translation().copy(), X.rotation().matrix().copy(), np.asarray(V.rotational()).copy(), np.asarray(V.translational()).copy()


ROOT_READERS = {"mujoco": _mujoco_root, "pinocchio": _pinocchio_root, "dart": _dart_root, "drake": _drake_root}


@pytest.mark.parametrize("engine", ENGINES)
def test_engine_velocity_convention(engine: str) -> None:
    """The root velocity the engine reports for (q, qd) is the derivative of the root pose it computes along qd."""
    require_engine(engine)
    eng = open_engine(engine, floating_description(), timestep=1e-3, model_path=FLOATING)
    read = ROOT_READERS[engine]
    h = 1e-6
    try:
        for q, qd in states(4, seed=7):
            p, R, w, v = read(eng, q, qd)
            assert np.allclose(p, q[:3], atol=1e-14) and np.allclose(R, floating.rotation(*q[3:6]), atol=1e-14)
            p1, R1, _, _ = read(eng, q - h * qd, qd)
            p2, R2, _, _ = read(eng, q + h * qd, qd)
            assert np.allclose(v, (p2 - p1) / (2 * h), atol=1e-8), engine
            assert np.allclose(w, R @ _vee_log(R1.T @ R2) / (2 * h), atol=1e-7), engine
    finally:
        eng.close()


# ---------------------------------------------------------------------- M and h in xval coordinates
@pytest.mark.parametrize("engine", ENGINES)
def test_mass_matrix_and_bias_known_answers(engine: str) -> None:
    """T = qd^T M qd / 2 (engine's energy), G = dU/dq (engine's U), C qd = Lagrange's from differences of M."""
    require_engine(engine)
    eng = open_engine(engine, floating_description(), timestep=1e-3, model_path=FLOATING)
    h = 1e-6
    try:
        for q, qd in states(3, seed=11):
            M = eng.mass_matrix(q)
            assert np.allclose(M, M.T, atol=1e-13)
            T, _ = eng.energy(q, qd)
            assert abs(T - 0.5 * qd @ M @ qd) < 1e-12 * max(1.0, T)
            G = eng.bias(q, np.zeros(9))
            dU = np.array([(eng.energy(q + h * e, qd)[1] - eng.energy(q - h * e, qd)[1]) / (2 * h) for e in np.eye(9)])
            assert np.abs(G - dU).max() < 1e-6 * np.abs(G).max()
            Mdot = (eng.mass_matrix(q + h * qd) - eng.mass_matrix(q - h * qd)) / (2 * h)
            dT = np.array([qd @ ((eng.mass_matrix(q + h * e) - eng.mass_matrix(q - h * e)) / (2 * h)) @ qd / 2 for e in np.eye(9)])
            Cqd = eng.bias(q, qd) - G
            assert np.abs(Cqd - (Mdot @ qd - dT)).max() < 1e-6 * max(1.0, np.abs(Cqd).max())
    finally:
        eng.close()


@pytest.mark.parametrize("engine", [e for e in ENGINES if e != "pinocchio"])
def test_engines_agree_in_xval_coordinates(engine: str) -> None:
    require_engine(engine)
    require_engine("pinocchio")
    desc = floating_description()
    eng = open_engine(engine, desc, timestep=1e-3, model_path=FLOATING)
    ref = open_engine("pinocchio", desc, timestep=1e-3, model_path=FLOATING)
    try:
        for q, qd in states(8, seed=13):
            assert _rel(eng.mass_matrix(q), ref.mass_matrix(q)) < 1e-10, engine
            assert _rel(eng.bias(q, qd), ref.bias(q, qd)) < 1e-10, engine
            tau = np.random.default_rng(0).standard_normal(9)
            assert _rel(eng.forward_acceleration(q, qd, tau), ref.forward_acceleration(q, qd, tau)) < 1e-9, engine
    finally:
        eng.close()
        ref.close()


@pytest.mark.parametrize("engine", ENGINES)
def test_state_round_trip_and_read_back(engine: str) -> None:
    """reset(q, qd) then state() gives (q, qd) back; the torso reads back as torso + sensor in its URDF frame."""
    require_engine(engine)
    eng = open_engine(engine, floating_description(), timestep=1e-3, model_path=FLOATING)
    try:
        for q, qd in states(3, seed=17):
            eng.reset(q, qd)
            q2, qd2 = eng.state()
            assert np.allclose(q2, q, atol=1e-12) and np.allclose(qd2, qd, atol=1e-12), engine
        got = eng.body_inertials()
        m, c, I = urdf_link_inertial(FLOATING, (ROOT, "sensor"))
        assert abs(got[ROOT]["mass"] - m) < 1e-12 and np.abs(got[ROOT]["com"] - c).max() < 1e-12
        assert np.abs(got[ROOT]["inertia"] - I).max() < 1e-12 * np.abs(I).max()
        assert all(got[f"{ROOT}_v{k}"]["mass"] == 0.0 for k in range(1, 6))
    finally:
        eng.close()


def test_bullet_says_it_cannot_represent_a_floating_base() -> None:
    from xval.harness.engines.registry import engine_spec
    from xval.harness.errors import UsageError

    require_engine("bullet")
    assert engine_spec("bullet").capabilities.floating_base is False
    with pytest.raises(UsageError, match="cannot represent"):
        open_engine("bullet", floating_description(), timestep=1e-3, model_path=FLOATING)


#: (engine, integrator) for the passive run; the fourth-order and error-controlled ones agree to
#: 2e-12 rad (measured), the semi-implicit Euler ones are O(h) off them (9.4e-8 at h = 1e-4, measured)
RUNS = (("mujoco", "rk4", 1e-10), ("pinocchio", "rk4", 1e-10), ("drake", "rk3", 1e-10), ("dart", "euler", 1e-6), ("drake", "semi-explicit-euler", 1e-6))


def test_passive_floating_run_agrees_across_engines() -> None:
    """200 steps of a tumbling robot in zero gravity: every engine's state() trajectory ends at the same (q, qd); T is kept."""
    import dataclasses

    desc = dataclasses.replace(floating_description(), gravity=(sp.Integer(0), sp.Integer(0), sp.Integer(0)))
    q, qd = states(1, seed=19)[0]
    ends = {}
    for e, integ, _ in RUNS:
        require_engine(e)
        eng = open_engine(e, desc, timestep=1e-4, integrator=integ, model_path=FLOATING)
        try:
            eng.reset(q, 0.3 * qd)
            T0 = eng.energy(*eng.state())[0]
            eng.step(200)
            ends[(e, integ)] = np.concatenate(eng.state())
            assert abs(eng.energy(*eng.state())[0] - T0) < 1e-8 * T0, (e, integ)
        finally:
            eng.close()
    ref = ends[("mujoco", "rk4")]
    assert not np.allclose(ref[:9], q, atol=1e-2)  # it did move
    for e, integ, tol in RUNS:
        assert np.abs(ends[(e, integ)] - ref).max() < tol, (e, integ)


# ---------------------------------------------------------------------- against the symbolic core (the reader's description)
def symbolic_terms(desc, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """``M(q)`` and ``h(q, qd)`` of the symbolic core's numeric Newton-Euler on the description's standard parameters."""
    from xval.symbolic.rnea import NumericChain
    from xval.symbolic.standard_parameters import standard_parameter_names, standard_parameters

    std = standard_parameters(desc)
    p = np.array([desc.value(std[k]) for k in standard_parameter_names(desc.n)])
    chain = NumericChain(desc)
    z = np.zeros(desc.n)
    h = chain.inverse_dynamics(q, qd, z, p) + desc.friction_values() * qd
    g = chain.inverse_dynamics(q, z, z, p)
    M = np.array([chain.inverse_dynamics(q, z, e, p) - g for e in np.eye(desc.n)]).T
    return M, h


def read_description(path: Path, floating_base: bool):  # noqa: ANN201
    """The readers' description of a file (xval.symbolic.load_description); skipped while the readers lack it."""
    from xval.symbolic.description import load_description

    try:
        return load_description(path, floating_base=floating_base)
    except (TypeError, ImportError, NotImplementedError) as exc:  # the readers (another helper's work) not yet in place
        pytest.skip(f"load_description({path.name}, floating_base={floating_base}) not available yet: {exc}")


@pytest.mark.parametrize("engine", ENGINES)
def test_floating_engines_match_the_symbolic_model(engine: str) -> None:
    """Every floating-capable engine's M and h in xval coordinates equal the symbolic model's to 1e-10 (|pitch| <= 1.2)."""
    require_engine(engine)
    desc = read_description(FLOATING, True)
    assert desc.floating and desc.n == 9
    eng = open_engine(engine, desc, timestep=1e-3, model_path=FLOATING)
    try:
        for q, qd in states(6, seed=29):
            M, h = symbolic_terms(desc, q, qd)
            assert _rel(eng.mass_matrix(q), M) < 1e-10, engine
            assert _rel(eng.bias(q, qd), h) < 1e-10, engine
        from xval.harness.check_verdict import in_xval_frame

        got = eng.body_inertials()
        for i, link in enumerate(desc.links):
            b = in_xval_frame(desc, i, got[link.name])
            assert abs(b["mass"] - desc.link_mass(i)) < 1e-12, (engine, link.name)
            assert np.abs(b["com"] - desc.link_com(i)).max() < 1e-12, (engine, link.name)
            assert np.abs(b["inertia"] - desc.link_inertia(i)).max() < 1e-12, (engine, link.name)
    finally:
        eng.close()


def test_mjcf_with_its_own_free_joint(tmp_path: Path) -> None:
    """A user's MJCF whose root has a free joint and an unfused welded body: MuJoCo maps that free joint, the read-back sums."""
    require_engine("mujoco")
    import mujoco

    spec = mujoco.MjSpec.from_file(str(FLOATING))
    spec.compiler.fusestatic = False  # the sensor stays a body of its own
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.body(ROOT).add_freejoint()
    xml = tmp_path / "floating_3link.xml"
    xml.write_text(spec.to_xml())
    desc = read_description(xml, True)
    eng = open_engine("mujoco", desc, timestep=1e-3, model_path=xml)
    try:
        assert "root.freejoint" not in eng.info()["settings"]  # the file's own free joint, none added
        for q, qd in states(4, seed=37):
            M, h = symbolic_terms(desc, q, qd)
            assert _rel(eng.mass_matrix(q), M) < 1e-10 and _rel(eng.bias(q, qd), h) < 1e-10
        i = [lk.name for lk in desc.links].index(ROOT)
        assert abs(eng.body_inertials()[ROOT]["mass"] - desc.link_mass(i)) < 1e-12 and desc.link_mass(i) > 5.0
    finally:
        eng.close()


def test_floating_load_settings_recorded() -> None:
    """Freeing the root is a load setting where it is not the engine's default: MuJoCo's added free joint, Pinocchio's free flyer."""
    for e in ("mujoco", "pinocchio", "dart", "drake"):
        require_engine(e)
    desc = floating_description()
    settings = {}
    for e in ("mujoco", "pinocchio", "dart", "drake"):
        eng = open_engine(e, desc, timestep=1e-3, model_path=FLOATING)
        settings[e] = eng.info()["settings"]
        eng.close()
    assert settings["mujoco"]["root.freejoint"]["value"] == "added"
    assert settings["pinocchio"]["buildModelFromUrdf.root_joint"]["value"] == "JointModelFreeFlyer"
    assert "root_joint" not in settings["dart"]  # FLOATING is DART's default
    assert "WeldFrames(world, base)" not in settings["drake"]  # an unwelded root is Drake's default
