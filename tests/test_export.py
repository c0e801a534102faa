"""The MJCF/URDF exporters: committed files are fresh, other arms export and load correctly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine_helpers import REPO, pendulum, require_engine
from xval.harness.export import model_paths, write_mjcf, write_urdf
from xval.harness.export.__main__ import main as export_main
from xval.harness.export.dh import joint_constant
from xval.harness.export.mjcf import body_groups
from xval.symbolic.description import RobotDescription, parse_description
from xval.symbolic.errors import DescriptionError

PLANAR_2R = """
schema = "xval.robot/1"
[robot]
name = "planar2r"
gravity = [0.0, -9.81, 0.0]
op = [0.0, 0.0, 0.0, 0.0]
actuated = [1, 2]
[parameters]
L1 = 0.5
[[joints]]
name = "shoulder"
type = "revolute"
a = 0.0
d = 0.0
alpha = 0.0
[[joints]]
name = "elbow"
type = "revolute"
a = "L1"
d = 0.0
alpha = 0.0
[[links]]
name = "upper"
mass = 1.0
com = ["L1/2", 0.0, 0.0]
inertia = [[0.001, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.021]]
[[links]]
name = "fore"
mass = 0.7
com = [0.2, 0.0, 0.0]
inertia = [[0.0007, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.0105]]
"""

# Six joints: a prismatic joint, non-zero theta and d offsets, off-diagonal
# inertia, and two consecutive massless links (4 and 5) merged into link 6.
SIX_JOINT = """
schema = "xval.robot/1"
[robot]
name = "arm6"
gravity = [0.0, 0.0, -9.81]
op = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
actuated = [1, 2, 3, 4, 5, 6]
[parameters]
[[joints]]
name = "j1"
type = "revolute"
a = 0.0
d = 0.3
alpha = 0.0
[[joints]]
name = "j2"
type = "revolute"
a = 0.0
d = 0.0
alpha = "-pi/2"
theta = "-pi/2"
[[joints]]
name = "j3"
type = "prismatic"
a = 0.4
d = 0.1
alpha = 0.0
[[joints]]
name = "j4"
type = "revolute"
a = 0.05
d = 0.2
alpha = "pi/2"
theta = 0.3
[[joints]]
name = "j5"
type = "revolute"
a = 0.0
d = 0.0
alpha = "-pi/2"
[[joints]]
name = "j6"
type = "revolute"
a = 0.02
d = 0.1
alpha = "pi/2"
theta = 0.1
[[links]]
name = "l1"
mass = 3.0
com = [0.0, 0.01, -0.1]
inertia = [[0.03, 0.001, 0.0], [0.001, 0.03, 0.0], [0.0, 0.0, 0.01]]
[[links]]
name = "l2"
mass = 2.0
com = [0.1, 0.0, 0.02]
inertia = [[0.01, 0.0, 0.002], [0.0, 0.02, 0.0], [0.002, 0.0, 0.015]]
[[links]]
name = "l3"
mass = 1.5
com = [0.0, 0.0, -0.05]
inertia = [[0.008, 0.0, 0.0], [0.0, 0.008, 0.0005], [0.0, 0.0005, 0.002]]
[[links]]
name = "l4"
mass = 0.0
com = [0.0, 0.0, 0.0]
inertia = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
[[links]]
name = "l5"
mass = 0.0
com = [0.0, 0.0, 0.0]
inertia = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
[[links]]
name = "l6"
mass = 0.5
com = [0.01, 0.02, 0.05]
inertia = [[0.002, 0.0001, 0.0002], [0.0001, 0.003, 0.0003], [0.0002, 0.0003, 0.0025]]
"""


def _dh_frames(desc: RobotDescription, q: np.ndarray) -> list[np.ndarray]:
    """World transforms of every D-H frame at ``q`` (independent of the exporters' layout)."""
    T = np.eye(4)
    out = []
    for i, j in enumerate(desc.joints):
        Q = np.eye(4)
        if j.kind == "revolute":
            c, s = np.cos(q[i]), np.sin(q[i])
            Q[:2, :2] = [[c, -s], [s, c]]
        else:
            Q[2, 3] = q[i]
        T = T @ joint_constant(desc, i) @ Q
        out.append(T)
    return out


def test_committed_files_are_fresh() -> None:
    desc = pendulum()
    mjcf, urdf = model_paths(desc.name)
    assert mjcf.read_text(encoding="utf-8") == write_mjcf(desc), f"regenerate: python -m xval.harness.export {desc.path}"
    assert urdf.read_text(encoding="utf-8") == write_urdf(desc), f"regenerate: python -m xval.harness.export {desc.path}"


def test_cli_writes_byte_identical_files(tmp_path: Path) -> None:
    assert export_main([str(REPO / "symbolic/robots/scara_pendulum.toml"), "--out", str(tmp_path)]) == 0
    for fresh, committed in zip(model_paths("scara_pendulum", tmp_path), model_paths("scara_pendulum")):
        assert fresh.read_bytes() == committed.read_bytes()
    assert not [p for p in tmp_path.rglob("*.tmp")], "temporary files left behind"


def test_export_is_deterministic() -> None:
    desc = parse_description(SIX_JOINT, "arm6.toml")
    assert write_mjcf(desc) == write_mjcf(parse_description(SIX_JOINT, "arm6.toml"))
    assert write_urdf(desc) == write_urdf(parse_description(SIX_JOINT, "arm6.toml"))


def test_pendulum_virtual_link_merged() -> None:
    desc = pendulum()
    assert body_groups(desc) == [(0, [0]), (1, [1]), (3, [2, 3])]
    text = write_mjcf(desc)
    assert '<body name="link3"' not in text and '<frame name="link3"' in text
    assert '<link name="link3">' in write_urdf(desc)


def test_massless_leaf_is_refused() -> None:
    text = PLANAR_2R.replace('mass = 0.7', 'mass = 0.0').replace(
        "inertia = [[0.0007, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.0105]]",
        "inertia = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]",
    ).replace('com = [0.2, 0.0, 0.0]', 'com = [0.0, 0.0, 0.0]')
    desc = parse_description(text, "leaf.toml")
    with pytest.raises(DescriptionError) as err:
        write_mjcf(desc)
    assert err.value.file == "leaf.toml" and err.value.field == "links[1]"


@pytest.mark.mujoco
@pytest.mark.parametrize("text", [PLANAR_2R, SIX_JOINT, None], ids=["2R", "6-joint", "pendulum"])
def test_mjcf_bodies_are_dh_frames(text: str | None) -> None:
    """MuJoCo's body frames and joint coordinates equal the D-H frames and q (random q)."""
    require_engine("mujoco")
    import mujoco

    desc = pendulum() if text is None else parse_description(text, "arm.toml")
    m = mujoco.MjModel.from_xml_string(write_mjcf(desc))
    d = mujoco.MjData(m)
    assert m.nq == desc.n
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, desc.n)
        for i, j in enumerate(desc.joints):
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)]] = q[i]
        mujoco.mj_kinematics(m, d)
        frames = _dh_frames(desc, q)
        for k, _ in body_groups(desc):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, desc.links[k].name)
            np.testing.assert_allclose(d.xpos[b], frames[k][:3, 3], atol=1e-12)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), frames[k][:3, :3], atol=1e-12)


@pytest.mark.mujoco
@pytest.mark.dart
@pytest.mark.bullet
@pytest.mark.parametrize("text", [PLANAR_2R, SIX_JOINT], ids=["2R", "6-joint"])
def test_exported_arms_agree_across_engines(tmp_path: Path, text: str) -> None:
    """MJCF (MuJoCo) and URDF (DART, Bullet) of another arm give the same M and bias."""
    from xval.harness.engines import open_engine

    desc = parse_description(text, str(tmp_path / "arm.toml"))
    mjcf, urdf = tmp_path / "arm.xml", tmp_path / "arm.urdf"
    mjcf.write_text(write_mjcf(desc))
    urdf.write_text(write_urdf(desc))
    engines = []
    for name in ("mujoco", "dart", "bullet"):
        require_engine(name)
        engines.append(open_engine(name, desc, timestep=1e-3, model_path=mjcf if name == "mujoco" else urdf))
    rng = np.random.default_rng(2)
    for _ in range(10):
        q, qd = rng.uniform(-2, 2, desc.n), rng.uniform(-2, 2, desc.n)
        Ms = [e.mass_matrix(q) for e in engines]
        hs = [e.bias(q, qd) for e in engines]
        for M, h in zip(Ms[1:], hs[1:]):
            assert np.abs(M - Ms[0]).max() <= 1e-10 * np.abs(Ms[0]).max()
            assert np.abs(h - hs[0]).max() <= 1e-10 * np.abs(hs[0]).max()
    for e in engines:
        e.close()
