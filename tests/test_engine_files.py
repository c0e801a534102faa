"""Engine adapters on a user's own URDF / MJCF: trees, fixed joints, continuous joints, skew axes, read-back.

The model is tests/data/models/tree_branch.urdf (hand-written): a branch at
link1, a fixed joint with rpy whose child has a rotated inertial (merged into
link1), a continuous joint about y, a prismatic joint on the skew axis
(0.6, 0.8, 0) and a revolute joint about -z.  The description is built here
by hand (joint names, kinds, parents; the links' inertials computed from the
file with yourdfpy and plain numpy), independent of the readers.

Known answers: the read-back of every engine against yourdfpy's numbers
merged by hand; the mass matrix and bias of every engine against
Pinocchio's; the kinetic energy against ``qd^T M qd / 2``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from engine_helpers import require_engine
from xval.harness.engines import open_engine
from xval.symbolic.description import JointSpec, LinkSpec, RobotDescription

MODELS = Path(__file__).resolve().parent / "data" / "models"
TREE = MODELS / "tree_branch.urdf"
URDF_ENGINES = ("mujoco", "dart", "bullet", "pinocchio", "drake")
#: Relative tolerance of the inertia read-back and of M and the bias.  Bullet keeps each inertia in
#: principal axes (getDynamicsInfo: diagonal + quaternion) and its URDF importer diagonalizes a full
#: tensor by Jacobi sweeps stopped at 1e-6: it comes back 1.1e-9 off relative (measured on link1 and
#: link3; diagonal ones exact), M then 3.8e-11.
INERTIA_TOL = {"bullet": 1e-8}
DYNAMICS_TOL = {"bullet": 1e-9}

#: description order (deliberately not MuJoCo's depth-first order j1, j2, j4, j3): name, kind, parent index
TREE_JOINTS = (("j1", "revolute", -1), ("j2", "continuous", 0), ("j3", "prismatic", 0), ("j4", "revolute", 1))
#: description links: name, merged source links, joint axis in the source frame
TREE_LINKS = (("link1", ("link1", "link1_tool"), (0, 0, 1)), ("link2", ("link2",), (0, 1, 0)),
              ("link3", ("link3",), (0.6, 0.8, 0)), ("link4", ("link4",), (0, 0, -1)))


# ---------------------------------------------------------------------- known answers from the file (yourdfpy + numpy)
def _urdf(path: Path):  # noqa: ANN202
    import yourdfpy

    return yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False, build_collision_scene_graph=False)


def urdf_link_inertial(path: Path, names: tuple[str, ...]) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM and inertia about it of the links ``names`` welded together, in the frame of ``names[0]``.

    Each further link hangs from an earlier one by a fixed joint; poses from
    the joints' ``origin``; parallel axes written out here (not xval's helper).
    """
    robot = _urdf(path)
    pose = {names[0]: np.eye(4)}
    for j in robot.robot.joints:
        if j.child in names[1:]:
            assert j.type == "fixed" and j.parent in pose
            pose[j.child] = pose[j.parent] @ j.origin
    masses, coms, inertias = [], [], []
    for nm in names:
        inert = robot.link_map[nm].inertial
        T = pose[nm] @ (inert.origin if inert.origin is not None else np.eye(4))
        masses.append(inert.mass)
        coms.append(T[:3, 3])
        inertias.append(T[:3, :3] @ inert.inertia @ T[:3, :3].T)
    m = float(sum(masses))
    c = sum(mk * ck for mk, ck in zip(masses, coms)) / m
    I = sum(Ik + mk * ((ck - c) @ (ck - c) * np.eye(3) - np.outer(ck - c, ck - c)) for mk, ck, Ik in zip(masses, coms, inertias))
    return m, np.asarray(c), np.asarray(I)


def z_to(axis: tuple[float, ...]) -> np.ndarray:
    """A rotation whose z column is the unit ``axis`` (the description's frame turned onto the joint axis)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(a, z):
        return np.eye(3)
    if np.allclose(a, -z):
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(z, a)
    s, c = np.linalg.norm(k), float(z @ a)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]]) / s
    return np.eye(3) + s * K + (1 - c) * K @ K


def link_spec(name: str, merged: tuple[str, ...], mass: float, com: np.ndarray, inertia: np.ndarray, R_fs: np.ndarray) -> LinkSpec:
    """A description link with the given inertial (source frame) stated in xval's frame ``R_fs`` (origin shared)."""
    c = R_fs.T @ com
    I = R_fs.T @ inertia @ R_fs
    keys = {"xx": (0, 0), "xy": (0, 1), "xz": (0, 2), "yy": (1, 1), "yz": (1, 2), "zz": (2, 2)}
    return LinkSpec(
        name=name,
        mass=sp.Float(mass, 17),
        com=tuple(sp.Float(float(x), 17) for x in c),  # type: ignore[arg-type]
        inertia={k: sp.Float(float(I[ij]), 17) for k, ij in keys.items()},
        frame_in_source=(tuple(tuple(float(x) for x in row) for row in R_fs), (0.0, 0.0, 0.0)),
        merged=merged,
    )


def hand_description(
    name: str, path: Path, joints: tuple[tuple[str, str, int], ...], links: list[LinkSpec], *, floating: bool = False, fmt: str = "urdf"
) -> RobotDescription:
    """A RobotDescription for a model file, built by hand (what a reader would give, geometry left out)."""
    js = tuple(
        JointSpec(name=nm, kind=kind, a=None, d=None, alpha=None, theta=None, friction=sp.Integer(0), parent=par)
        for nm, kind, par in joints
    )
    n = len(js)
    return RobotDescription(
        name=name, path=str(path), joints=js, links=tuple(links), gravity=(sp.Integer(0), sp.Integer(0), sp.Float(-9.81)),
        values={}, symbols={}, op=np.zeros(2 * n), actuated=tuple(range(n)), measurements=tuple(range(n)),
        zero_pattern=frozenset(), floating=floating, source_format=fmt, base_link="base",
    )


def tree_description(path: Path = TREE, fmt: str = "urdf") -> RobotDescription:
    links = []
    for nm, merged, axis in TREE_LINKS:
        m, c, I = urdf_link_inertial(TREE, merged)
        links.append(link_spec(nm, merged, m, c, I, z_to(axis)))
    return hand_description("tree_branch", path, TREE_JOINTS, links, fmt=fmt)


def random_states(n: int, k: int, seed: int, prismatic: tuple[int, ...] = (2,)) -> list[tuple[np.ndarray, np.ndarray]]:
    """``k`` states: angles uniform in [-pi, pi], prismatic joints in [-0.3, 0.3] m, rates N(0, 1)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        q = rng.uniform(-np.pi, np.pi, n)
        q[list(prismatic)] *= 0.3 / np.pi
        out.append((q, rng.standard_normal(n)))
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300))


# ---------------------------------------------------------------------- tests
@pytest.mark.parametrize("engine", URDF_ENGINES)
def test_tree_urdf_matches_pinocchio(engine: str) -> None:
    """M, bias and T of a tree with fixed, continuous, skew and -z joints: each engine against Pinocchio, by joint name."""
    require_engine(engine)
    require_engine("pinocchio")
    desc = tree_description()
    ref = open_engine("pinocchio", desc, timestep=1e-3, model_path=TREE)
    eng = open_engine(engine, desc, timestep=1e-3, model_path=TREE)
    try:
        tol = DYNAMICS_TOL.get(engine, 1e-12)
        for q, qd in random_states(desc.n, 8, seed=3):
            M_ref = ref.mass_matrix(q)
            assert _rel(eng.mass_matrix(q), M_ref) < tol, engine
            assert _rel(eng.bias(q, qd), ref.bias(q, qd)) < 10 * tol, engine
            T, U = eng.energy(q, qd)
            assert abs(T - 0.5 * qd @ M_ref @ qd) <= 10 * tol * max(1.0, abs(T)), engine
            # U of the moving links only: the 2 kg base is welded to the world (Pinocchio leaves it out too)
            assert abs(U - ref.energy(q, qd)[1]) <= 10 * tol * max(1.0, abs(U)), engine
    finally:
        eng.close()
        ref.close()


def test_joint_coordinates_are_the_files(tmp_path: Path) -> None:
    """q is the file's joint coordinate in every engine: moving j4 (axis -z) by +0.3 turns link4 by -0.3 about link2's z."""
    require_engine("mujoco")
    import mujoco

    desc = tree_description()
    eng = open_engine("mujoco", desc, timestep=1e-3, model_path=TREE)
    try:
        q = np.zeros(desc.n)
        q[3] = 0.3
        d = eng._at(q, np.zeros(desc.n))  # noqa: SLF001 - the scratch data after mj_forward
        m = eng.model
        b2, b4 = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, nm) for nm in ("link2", "link4"))
        R = d.xmat[b2].reshape(3, 3).T @ d.xmat[b4].reshape(3, 3)
        c, s = np.cos(-0.3 - 0.3), np.sin(-0.3 - 0.3)  # origin rpy yaw -0.3, then -0.3 about z
        assert np.allclose(R, [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-14)
    finally:
        eng.close()


@pytest.mark.parametrize("engine", URDF_ENGINES)
def test_read_back_sums_merged_links(engine: str) -> None:
    """body_inertials(): link1 is link1 + link1_tool (fixed, rotated), in link1's URDF frame, as yourdfpy's numbers merged by hand."""
    require_engine(engine)
    desc = tree_description()
    eng = open_engine(engine, desc, timestep=1e-3, model_path=TREE)
    try:
        got = eng.body_inertials()
    finally:
        eng.close()
    for nm, merged, _ in TREE_LINKS:
        m, c, I = urdf_link_inertial(TREE, merged)
        assert abs(got[nm]["mass"] - m) <= 1e-12 * m, (engine, nm)
        assert np.abs(got[nm]["com"] - c).max() <= 1e-12, (engine, nm)
        assert np.abs(got[nm]["inertia"] - I).max() <= INERTIA_TOL.get(engine, 1e-12) * np.abs(I).max(), (engine, nm)


def test_mjcf_with_welded_bodies(tmp_path: Path) -> None:
    """A user's MJCF keeping link1_tool as its own jointless body: the read-back sums it as MuJoCo's fusestatic does.

    The MJCF is MuJoCo's own export of the URDF without fusing (its numbers
    rounded to ~1e-9 by the writer); the known answer is MuJoCo's compiler
    fusing the same file.  M and the bias are Pinocchio's on the URDF to that rounding.
    """
    require_engine("mujoco")
    require_engine("pinocchio")
    import mujoco

    spec = mujoco.MjSpec.from_file(str(TREE))
    spec.compiler.fusestatic = False  # the user's MJCF keeps the welded body
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    xml = tmp_path / "tree_branch.xml"
    xml.write_text(spec.to_xml())
    fused_spec = mujoco.MjSpec.from_file(str(xml))
    fused_spec.compiler.fusestatic = True
    fused = fused_spec.compile()
    assert mujoco.mj_name2id(mujoco.MjModel.from_xml_path(str(xml)), mujoco.mjtObj.mjOBJ_BODY, "link1_tool") >= 0
    assert mujoco.mj_name2id(fused, mujoco.mjtObj.mjOBJ_BODY, "link1_tool") < 0
    desc = tree_description(xml, fmt="mjcf")
    eng = open_engine("mujoco", desc, timestep=1e-3, model_path=xml)
    ref = open_engine("pinocchio", tree_description(), timestep=1e-3, model_path=TREE)
    try:
        got = eng.body_inertials()["link1"]
        b = mujoco.mj_name2id(fused, mujoco.mjtObj.mjOBJ_BODY, "link1")
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, fused.body_iquat[b])
        I = R.reshape(3, 3) @ np.diag(fused.body_inertia[b]) @ R.reshape(3, 3).T
        assert abs(got["mass"] - fused.body_mass[b]) < 1e-14
        assert np.abs(got["com"] - fused.body_ipos[b]).max() < 1e-14
        assert np.abs(got["inertia"] - I).max() < 1e-12 * np.abs(I).max()
        for q, qd in random_states(desc.n, 4, seed=5):
            # MuJoCo's XML writer keeps ~6 significant digits: measured 4e-7 here
            assert _rel(eng.mass_matrix(q), ref.mass_matrix(q)) < 1e-5
            assert _rel(eng.bias(q, qd), ref.bias(q, qd)) < 1e-5
        assert "compiler.inertiafromgeom" not in eng.info()["settings"]  # an MJCF compiles as the file says
        assert eng.info()["import"]["fusestatic"] is False
    finally:
        eng.close()
        ref.close()


def test_load_settings_recorded() -> None:
    """The settings that decide the dynamics of a URDF are in info()["settings"] (hence report.json)."""
    for e in ("mujoco", "dart", "bullet"):
        require_engine(e)
    desc = tree_description()
    infos = {}
    for e in ("mujoco", "dart", "bullet"):
        eng = open_engine(e, desc, timestep=1e-3, model_path=TREE)
        infos[e] = eng.info()
        eng.close()
    mj = infos["mujoco"]["settings"]["compiler.inertiafromgeom"]
    assert (mj["value"], mj["default"]) == ("false", "auto")
    assert infos["mujoco"]["import"] == {"fusestatic": True, "discardvisual": True, "inertiafromgeom": "false", "balanceinertia": False, "autolimits": True}
    assert infos["bullet"]["settings"]["loadURDF.flags"]["value"] == "URDF_USE_INERTIA_FROM_FILE"
    assert infos["bullet"]["settings"]["loadURDF.useFixedBase"]["value"] is True
    assert infos["dart"]["settings"]["root_joint"]["value"] == "FIXED"


def test_missing_joint_names_the_joint() -> None:
    """A description joint the file lacks: DescriptionError naming it, in every URDF engine."""
    from xval.symbolic.errors import DescriptionError

    desc = tree_description()
    import dataclasses

    bad = dataclasses.replace(desc, joints=(dataclasses.replace(desc.joints[0], name="nope"),) + desc.joints[1:])
    for e in URDF_ENGINES:
        require_engine(e)
        with pytest.raises(DescriptionError, match="nope"):
            open_engine(e, bad, timestep=1e-3, model_path=TREE).close()


def _reference(desc: RobotDescription, Q: np.ndarray, QD: np.ndarray) -> dict[str, np.ndarray]:
    """The check's reference arrays from Pinocchio on the URDF (the symbolic model's stand-in here)."""
    ref_eng = open_engine("pinocchio", desc, timestep=1e-3, model_path=TREE)
    try:
        M = np.array([ref_eng.mass_matrix(q) for q in Q])
        F = np.array([ref_eng.bias(q, qd) for q, qd in zip(Q, QD)])
        G = np.array([ref_eng.bias(q, np.zeros(desc.n)) for q in Q])
        E = np.array([ref_eng.energy(q, qd) for q, qd in zip(Q, QD)])
    finally:
        ref_eng.close()
    scale = np.max(np.abs(np.concatenate([F - G, F, G], axis=1)), axis=1)
    return {"M": M, "G": G, "Cqd": F - G, "Cqd_scale": scale, "G_scale": np.abs(G).max(axis=1), "E": E}


@pytest.mark.parametrize("engine", ("mujoco", "drake"))
def test_check_compares_read_back_in_xval_frames(engine: str) -> None:
    """check.py turns the engine's read-back (source frames) into xval's frames with frame_in_source; settings reach --json."""
    require_engine(engine)
    require_engine("pinocchio")
    import dataclasses

    from xval.harness.check_engine import check_engine_here as _check_engine_here
    from xval.harness.jsonable import to_jsonable

    desc = tree_description()
    Q = np.array([q for q, _ in random_states(desc.n, 4, seed=23)])
    QD = np.array([qd for _, qd in random_states(desc.n, 4, seed=23)])
    ref = _reference(desc, Q, QD)
    res = _check_engine_here(engine, desc, TREE, Q, QD, ref, 1e-11, 4)
    assert res.ok, res.verdict
    assert max(max(b.mass, b.com, b.inertia) for b in res.bodies) <= 1e-12
    as_json = to_jsonable(dataclasses.asdict(res))
    if engine == "mujoco":
        assert as_json["info"]["settings"]["compiler.inertiafromgeom"]["value"] == "false"
    # the same read-back against a description that forgot to turn link3's frame onto its skew axis
    links = list(desc.links)
    links[2] = dataclasses.replace(links[2], frame_in_source=LinkSpec.__dataclass_fields__["frame_in_source"].default)
    wrong = _check_engine_here(engine, dataclasses.replace(desc, links=tuple(links)), TREE, Q, QD, ref, 1e-11, 4)
    assert not wrong.ok and {(b["body"], b["quantity"]) for b in wrong.off_bodies} == {("link3", "com"), ("link3", "inertia")}


@pytest.mark.parametrize("engine", URDF_ENGINES)
def test_tree_matches_the_symbolic_model(engine: str) -> None:
    """The readers' description of the tree: each engine's M, h and read-back (in xval's frames) equal the symbolic core's."""
    require_engine(engine)
    from test_floating_base import read_description, symbolic_terms

    from xval.harness.check_verdict import in_xval_frame

    desc = read_description(TREE, False)
    tol = DYNAMICS_TOL.get(engine, 1e-12)
    eng = open_engine(engine, desc, timestep=1e-3, model_path=TREE)
    try:
        prismatic = tuple(i for i, j in enumerate(desc.joints) if j.kind == "prismatic")
        for q, qd in random_states(desc.n, 6, seed=31, prismatic=prismatic):
            M, h = symbolic_terms(desc, q, qd)
            assert _rel(eng.mass_matrix(q), M) < tol, engine
            assert _rel(eng.bias(q, qd), h) < 10 * tol, engine
        got = eng.body_inertials()
        for i, link in enumerate(desc.links):
            b = in_xval_frame(desc, i, got[link.name])
            I = desc.link_inertia(i)
            assert abs(b["mass"] - desc.link_mass(i)) < 1e-12 and np.abs(b["com"] - desc.link_com(i)).max() < 1e-12, (engine, link.name)
            assert np.abs(b["inertia"] - I).max() <= INERTIA_TOL.get(engine, 1e-12) * np.abs(I).max(), (engine, link.name)
    finally:
        eng.close()


def test_drake_loads_a_file_with_tags_it_ignores(tmp_path: Path) -> None:
    """A <safety_controller> (which Drake's strict parsing refuses as an ignored tag) loads, and the setting says why."""
    require_engine("drake")
    require_engine("pinocchio")
    text = TREE.read_text().replace(
        '<limit lower="-3" upper="3" effort="100" velocity="10"/>',
        '<limit lower="-3" upper="3" effort="100" velocity="10"/><safety_controller k_velocity="10"/>',
    )
    f = tmp_path / "tree_branch.urdf"
    f.write_text(text)
    desc = tree_description(f)
    eng = open_engine("drake", desc, timestep=1e-3, model_path=f)
    ref = open_engine("pinocchio", desc, timestep=1e-3, model_path=TREE)
    try:
        s = eng.info()["settings"]["Parser.SetStrictParsing"]
        assert s["value"] is False and "safety_controller" in s["why"]
        q = np.array([0.3, -0.2, 0.1, 0.7])
        assert _rel(eng.mass_matrix(q), ref.mass_matrix(q)) < 1e-12
    finally:
        eng.close()
        ref.close()


def _tree_with_massless_tool(tmp_path: Path) -> Path:
    """tree_branch.urdf with link1_tool's <inertial> removed: a massless link (URDF spec) welded to link1."""
    import re

    text = re.sub(r'(<link name="link1_tool">)\s*<inertial>.*?</inertial>', r"\1", TREE.read_text(), flags=re.S)
    assert text.count("<inertial>") == TREE.read_text().count("<inertial>") - 1
    f = tmp_path / "tree_massless_tool.urdf"
    f.write_text(text)
    return f


def test_copy_writes_a_zero_inertial_for_a_link_without_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Only non-root links without <inertial> get one, mass 0 and inertia 0 (yourdfpy reads the copy)."""
    import re

    from xval.harness.export.source_copy import MASSLESS_NOTE, stripped_urdf

    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    f = _tree_with_massless_tool(tmp_path)
    f.write_text(re.sub(r'(<link name="base">)\s*<inertial>.*?</inertial>', r"\1", f.read_text(), flags=re.S))  # the root bare too
    copy = stripped_urdf(f)
    assert copy.path != f and not copy.stripped and copy.massless == ("link1_tool",)
    assert copy.notes == (f"{MASSLESS_NOTE}: link1_tool",)
    robot = _urdf(copy.path).robot
    links = {lk.name: lk for lk in robot.links}
    assert links["base"].inertial is None  # the root is welded to the world: left as it is
    tool = links["link1_tool"].inertial
    assert tool is not None and tool.mass == 0.0 and not np.any(tool.inertia) and not np.any(tool.origin[:3, 3])
    assert stripped_urdf(TREE).path == TREE  # every link with an inertial, no geometry: the file itself


@pytest.mark.parametrize("engine", URDF_ENGINES)
def test_massless_link_is_massless_in_every_engine(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, engine: str) -> None:
    """A link without <inertial> welded to link1: M and link1's read-back as the symbolic model's (no engine default mass)."""
    require_engine(engine)
    from test_floating_base import read_description, symbolic_terms

    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    f = _tree_with_massless_tool(tmp_path)
    desc = read_description(f, False)
    m1, _, _ = urdf_link_inertial(TREE, ("link1",))
    assert desc.link_mass(0) == pytest.approx(m1, rel=1e-15)  # the description: link1 alone, the tool massless
    eng = open_engine(engine, desc, timestep=1e-3)  # the model file xval makes: the geometry-free copy
    tol = DYNAMICS_TOL.get(engine, 1e-12)
    try:
        prismatic = tuple(i for i, j in enumerate(desc.joints) if j.kind == "prismatic")
        for q, qd in random_states(desc.n, 4, seed=11, prismatic=prismatic):
            M, h = symbolic_terms(desc, q, qd)
            assert _rel(eng.mass_matrix(q), M) < tol, engine
            assert _rel(eng.bias(q, qd), h) < 10 * tol, engine
        assert eng.body_inertials()[desc.links[0].name]["mass"] == pytest.approx(m1, rel=1e-12), engine
    finally:
        eng.close()
