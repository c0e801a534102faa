"""The general description schema: origin/axis joints, trees, fixed-joint merging, floating bases, sources.

Known answers are computed here independently with numpy (rotation matrices from their definition,
the parallel-axis theorem written out), never read back from the code under test.
"""

from __future__ import annotations

import math
import sys
import types

import numpy as np
import pytest

from xval.symbolic.description import load_description, parse_description
from xval.symbolic.errors import DescriptionError
from xval.symbolic.frames import axis_alignment
from xval.symbolic.source_description import description_data, description_from_source
from xval.symbolic.source_model import SourceInertial, SourceJoint, SourceLink, SourceModel


# --------------------------------------------------------------------------- independent numpy helpers


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rpy(r, p, y):
    return rz(y) @ ry(p) @ rx(r)


def rot_axis(a, q):
    a = np.asarray(a, float) / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * K @ K


def world_poses(desc, q):
    """World pose (R, p) of every xval link frame: T(parent->i) = [origin] * Rz(q) | Tz(q) (interface convention)."""
    poses = []
    for i, j in enumerate(desc.joints):
        R0, p0 = desc.origin_values(i)
        Rp, pp = (np.eye(3), np.zeros(3)) if j.parent < 0 else poses[j.parent]
        R, p = Rp @ R0, pp + Rp @ p0
        if j.kind == "revolute":
            R = R @ rz(q[i])
        else:
            p = p + R[:, 2] * q[i]
        poses.append((R, p))
    return poses


def toml(joints: str, links: str, n: int, robot_extra: str = "") -> str:
    return f"""schema = "xval.robot/1"
[robot]
name = "t"
gravity = [0.0, 0.0, -9.81]
op = [{", ".join(["0.0"] * 2 * n)}]
actuated = [{", ".join(str(k + 1) for k in range(n))}]
{robot_extra}
[parameters]
{joints}
{links}"""


def link(name, m=1.0, com=(0.1, 0.0, 0.0), J=(0.01, 0.02, 0.03), off=(0.0, 0.0, 0.0)):
    return (f'[[links]]\nname = "{name}"\nmass = {m}\ncom = [{com[0]}, {com[1]}, {com[2]}]\n'
            f"inertia = [[{J[0]}, {off[0]}, {off[1]}], [{off[0]}, {J[1]}, {off[2]}], [{off[1]}, {off[2]}, {J[2]}]]\n")


def inertia_of(m, com, J, off):
    return m, np.array(com, float), np.array([[J[0], off[0], off[1]], [off[0], J[1], off[2]], [off[1], off[2], J[2]]])


# --------------------------------------------------------------------------- axis alignment


@pytest.mark.parametrize("axis", [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, -1), (0, 0, 1)])
def test_alignment_of_principal_axes_is_exact(axis):
    R = axis_alignment(np.array(axis, float))
    assert all(x in (-1, 0, 1) and x.is_Integer for x in R), R  # exact integers, no rounding
    Rn = np.array(R, dtype=float)
    assert np.array_equal(Rn @ [0, 0, 1], np.array(axis, float))
    assert np.array_equal(Rn @ Rn.T, np.eye(3)) and round(np.linalg.det(Rn)) == 1


@pytest.mark.parametrize("axis", [(0, 0.6, 0.8), (0.48, -0.6, 0.64), (1e-7, 0, -1), (0.6, 0, -0.8)])
def test_alignment_is_the_smallest_rotation(axis):
    a = np.array(axis) / np.linalg.norm(axis)
    R = np.array(axis_alignment(a), dtype=float)
    assert np.allclose(R @ [0, 0, 1], a, atol=1e-15)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-15)
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))
    assert angle == pytest.approx(math.acos(a[2]), abs=1e-7)  # the angle between z and a, no more


# --------------------------------------------------------------------------- fixed-joint merging


RPY = (0.3, -0.7, 1.1)
OFFSET = (0.12, -0.05, 0.31)
PARENT = dict(m=2.0, com=(0.1, 0.02, -0.03), J=(0.02, 0.03, 0.04), off=(0.001, -0.002, 0.0015))
CHILD = dict(m=0.7, com=(0.05, -0.04, 0.02), J=(0.004, 0.005, 0.006), off=(0.0004, 0.0002, -0.0003))


def welded_text(extra_joint=""):
    joints = ('[[joints]]\nname = "j1"\ntype = "revolute"\norigin = { xyz = [0.0, 0.0, 0.2] }\naxis = [0, 0, 1]\n'
              f'[[joints]]\nname = "weld"\ntype = "fixed"\nparent = "p"\norigin = {{ xyz = {list(OFFSET)}, rpy = {list(RPY)} }}\n'
              f'{extra_joint}')
    return joints


def test_rotated_child_merges_by_the_parallel_axis_theorem():
    text = toml(welded_text(), link("p", **PARENT) + link("c", **CHILD), 1)
    desc = parse_description(text, "weld.toml")
    assert desc.n == 1 and desc.links[0].merged == ("p", "c")
    # by hand: child inertial in the parent's frame, then the union about the common centre
    m1, c1, J1 = inertia_of(**PARENT)
    m2, c2l, J2l = inertia_of(**CHILD)
    R = rpy(*RPY)
    c2 = R @ c2l + np.array(OFFSET)
    J2 = R @ J2l @ R.T
    m = m1 + m2
    c = (m1 * c1 + m2 * c2) / m

    def shift(J, mass, d):
        return J + mass * (d @ d * np.eye(3) - np.outer(d, d))

    J = shift(J1, m1, c1 - c) + shift(J2, m2, c2 - c)
    assert desc.link_mass(0) == pytest.approx(m, rel=1e-15)
    assert np.allclose(desc.link_com(0), c, rtol=0, atol=1e-15)
    assert np.allclose(desc.link_inertia(0), J, rtol=0, atol=1e-15)


def test_children_of_a_welded_link_get_the_composed_origin():
    extra = '[[joints]]\nname = "j2"\ntype = "revolute"\nparent = "c"\norigin = { xyz = [0.1, 0.2, 0.0], rpy = [0.2, 0.0, 0.0] }\naxis = [0, 1, 0]\n'
    desc = parse_description(toml(welded_text(extra), link("p", **PARENT) + link("c", **CHILD) + link("d"), 2), "w.toml")
    assert desc.n == 2 and desc.joints[1].parent == 0
    q = np.array([0.4, -0.9])
    R1, p1 = world_poses(desc, q)[1]
    # by hand in the source frames: p --(rz q1)-- then weld, then origin of j2, then rotation about y
    Rp = rz(q[0])
    pp = np.array([0, 0, 0.2])
    Rc, pc = Rp @ rpy(*RPY), pp + Rp @ np.array(OFFSET)
    Rd, pd = Rc @ rx(0.2) @ rot_axis([0, 1, 0], q[1]), pc + Rc @ np.array([0.1, 0.2, 0.0])
    Fa = np.array(desc.links[1].frame_in_source[0])
    assert np.allclose(p1, pd, atol=1e-14)
    assert np.allclose(R1, Rd @ Fa, atol=1e-14)
    assert np.allclose(Fa @ [0, 0, 1], [0, 1, 0])


def test_a_chain_of_fixed_links_collapses():
    joints = ('[[joints]]\nname = "j1"\ntype = "revolute"\naxis = [0, 0, 1]\n'
              '[[joints]]\nname = "f1"\ntype = "fixed"\norigin = { xyz = [0.1, 0, 0], rpy = [0, 0, 0.5] }\n'
              '[[joints]]\nname = "f2"\ntype = "fixed"\norigin = { xyz = [0.1, 0, 0], rpy = [0.5, 0, 0] }\n'
              '[[joints]]\nname = "f3"\ntype = "fixed"\norigin = { xyz = [0, 0, 0.1] }\n'
              '[[joints]]\nname = "j2"\ntype = "prismatic"\naxis = [0, 0, 1]\n')
    links = link("a") + link("b", m=0.5) + link("c", m=0.25) + link("d", m=0.125) + link("e")
    desc = parse_description(toml(joints, links, 2), "c.toml")
    assert [j.name for j in desc.joints] == ["j1", "j2"]
    assert desc.links[0].merged == ("a", "b", "c", "d")
    assert desc.link_mass(0) == pytest.approx(1.875, rel=1e-15)
    R, p = desc.origin_values(1)
    R_hand = rz(0.5) @ rx(0.5)
    p_hand = np.array([0.1, 0, 0]) + rz(0.5) @ np.array([0.1, 0, 0]) + R_hand @ np.array([0, 0, 0.1])
    assert np.allclose(R, R_hand, atol=1e-15) and np.allclose(p, p_hand, atol=1e-15)


def test_a_fixed_joint_at_the_root_leaves_the_dynamics():
    joints = ('[[joints]]\nname = "mount"\ntype = "fixed"\norigin = { xyz = [0, 0, 0.5], rpy = [0, 0, 1.0] }\n'
              '[[joints]]\nname = "j1"\ntype = "revolute"\nparent = "plate"\norigin = { xyz = [0.1, 0, 0] }\naxis = [0, 0, 1]\n')
    desc = parse_description(toml(joints, link("plate", m=30.0) + link("arm"), 1), "m.toml")
    assert desc.n == 1 and desc.joints[0].name == "j1" and desc.joints[0].parent == -1
    assert desc.link_mass(0) == 1.0 and "plate" in desc.notes
    R, p = desc.origin_values(0)
    assert np.allclose(R, rz(1.0), atol=1e-15) and np.allclose(p, [0.1 * math.cos(1.0), 0.1 * math.sin(1.0), 0.5], atol=1e-15)


# --------------------------------------------------------------------------- trees, axes, standard form


def test_tree_with_turned_axes_matches_source_kinematics():
    joints = ('[[joints]]\nname = "j1"\ntype = "revolute"\norigin = { xyz = [0, 0, 0.1], rpy = [0.3, -0.7, 1.1] }\naxis = [1, 0, 0]\n'
              '[[joints]]\nname = "f1"\ntype = "continuous"\nparent = "l1"\norigin = { xyz = [0.2, 0, 0] }\naxis = [0, -1, 0]\n'
              '[[joints]]\nname = "f2"\ntype = "prismatic"\nparent = "l1"\norigin = { xyz = [0, 0.2, 0], rpy = [0, 0.4, 0] }\naxis = [0, 0.6, 0.8]\nlimits = [-0.1, 0.1]\n')
    desc = parse_description(toml(joints, link("l1") + link("f1l") + link("f2l"), 3), "tree.toml")
    assert desc.parents() == (-1, 0, 0) and not desc.is_chain() and desc.children(0) == (1, 2)
    assert desc.joints[2].limits == (-0.1, 0.1) and desc.joints[1].kind == "revolute"
    q = np.array([0.5, -1.2, 0.07])
    poses = world_poses(desc, q)
    R1 = rpy(0.3, -0.7, 1.1) @ rot_axis([1, 0, 0], q[0])
    p1 = np.array([0, 0, 0.1])
    src = [(R1, p1),
           (R1 @ rot_axis([0, -1, 0], q[1]), p1 + R1 @ [0.2, 0, 0]),
           (R1 @ ry(0.4), p1 + R1 @ [0, 0.2, 0] + R1 @ ry(0.4) @ (np.array([0, 0.6, 0.8]) * q[2]))]
    for i, ((R, p), (Rs, ps)) in enumerate(zip(poses, src)):
        F = np.array(desc.links[i].frame_in_source[0])
        assert np.allclose(R, Rs @ F, atol=1e-14), i
        assert np.allclose(p, ps, atol=1e-14), i
        # the link's centre of mass lands on the same world point
        assert np.allclose(p + R @ desc.link_com(i), ps + Rs @ [0.1, 0, 0], atol=1e-14), i
        # and its inertia is the same in world axes
        Jw = R @ desc.link_inertia(i) @ R.T
        assert np.allclose(Jw, Rs @ np.diag([0.01, 0.02, 0.03]) @ Rs.T, atol=1e-15), i


def test_standard_form_equals_the_com_form():
    m, c, Jc = 1.5, np.array([0.1, -0.05, 0.2]), np.array([[0.02, 0.001, 0.0], [0.001, 0.03, -0.002], [0.0, -0.002, 0.025]])
    JO = (Jc + m * (c @ c * np.eye(3) - np.outer(c, c))).tolist()
    c = c.tolist()
    std = (f'[[links]]\nname = "l1"\nstandard = {{ XX = {JO[0][0]!r}, XY = {JO[0][1]!r}, XZ = {JO[0][2]!r}, YY = {JO[1][1]!r}, '
           f'YZ = {JO[1][2]!r}, ZZ = {JO[2][2]!r}, MX = {m*c[0]!r}, MY = {m*c[1]!r}, MZ = {m*c[2]!r}, M = {m} }}\n')
    desc = parse_description(toml('[[joints]]\nname = "j1"\ntype = "revolute"\naxis = [0, 0, 1]\n', std, 1), "s.toml")
    assert desc.link_mass(0) == m
    assert np.allclose(desc.link_com(0), c, atol=1e-15)
    assert np.allclose(desc.link_inertia(0), Jc, atol=1e-15)


# --------------------------------------------------------------------------- floating base


def test_floating_first_joint_becomes_the_six_joint_chain():
    joints = ('[[joints]]\nname = "free"\ntype = "floating"\n'
              '[[joints]]\nname = "hip"\ntype = "revolute"\nparent = "torso"\norigin = { xyz = [0.1, 0.2, -0.3] }\naxis = [0, 1, 0]\n')
    desc = parse_description(toml(joints, link("torso", m=5.0) + link("leg"), 7, "floating = true"), "f.toml")
    assert desc.floating and desc.n == 7
    assert [j.name for j in desc.joints[:6]] == ["torso_x", "torso_y", "torso_z", "torso_rz", "torso_ry", "torso_rx"]
    assert [j.kind for j in desc.joints[:6]] == ["prismatic"] * 3 + ["revolute"] * 3
    assert all(desc.links[k].is_massless for k in range(5)) and desc.links[5].name == "torso"
    assert all(x.is_Integer for k in range(6) for x in desc.joints[k].origin_R)  # exact quarter turns
    x, y, z, yaw, pitch, roll, qh = 0.3, -0.2, 1.1, 0.7, -0.4, 0.25, 0.9
    poses = world_poses(desc, np.array([x, y, z, yaw, pitch, roll, qh]))
    R, p = poses[5]
    Rsrc = rz(yaw) @ ry(pitch) @ rx(roll)
    assert np.allclose(p, [x, y, z], atol=1e-15)
    assert np.allclose(R, Rsrc @ np.array(desc.links[5].frame_in_source[0]), atol=1e-15)
    assert np.allclose(p + R @ desc.link_com(5), [x, y, z] + Rsrc @ [0.1, 0, 0], atol=1e-15)
    Rh, ph = poses[6]
    assert np.allclose(ph, [x, y, z] + Rsrc @ [0.1, 0.2, -0.3], atol=1e-15)
    assert np.allclose(Rh @ [0, 0, 1], Rsrc @ rot_axis([0, 1, 0], qh) @ [0, 1, 0], atol=1e-15)


# --------------------------------------------------------------------------- errors

J1 = '[[joints]]\nname = "j1"\ntype = "revolute"\naxis = [0, 0, 1]\n'
J2 = '[[joints]]\nname = "j2"\ntype = "revolute"\naxis = [0, 0, 1]\n'
L2 = link("l1") + link("l2")
ERRORS = [
    ("zero axis", toml(J1.replace("[0, 0, 1]", "[0, 0, 0]"), link("l1"), 1), "joints[0].axis", "zero"),
    ("non-unit axis", toml(J1.replace("[0, 0, 1]", "[0, 0.7, 0.7]"), link("l1"), 1), "joints[0].axis", "0.707106781"),
    ("unknown parent", toml(J1 + J2 + 'parent = "nowhere"\n', L2, 2), "joints[1].parent", "names no link"),
    ("parent after child", toml(J1 + 'parent = "l2"\n' + J2 + 'parent = "base"\n', L2, 2), "joints[0].parent", "before"),
    ("cycle", toml(J1 + 'parent = "l2"\n' + J2 + 'parent = "l1"\n', L2, 2), "joints[0].parent", "cycle"),
    ("own link", toml(J1 + 'parent = "l1"\n', link("l1"), 1), "joints[0].parent", "cycle"),
    ("floating not first", toml(J1 + '[[joints]]\nname = "f"\ntype = "floating"\n', L2, 7), "joints[1].type", "first"),
    ("two roots", toml('[[joints]]\nname = "f"\ntype = "floating"\n' + J2 + 'parent = "base"\n', L2, 7), "joints[1].parent", "root"),
    ("floating flag without joint", toml(J1, link("l1"), 1, "floating = true"), "robot.floating", "floating"),
    ("D-H and origin", toml(J1 + "a = 0.0\nd = 0.0\nalpha = 0.0\n", link("l1"), 1), "joints[0].axis", "not both"),
    ("continuous with limits", toml(J1.replace("revolute", "continuous") + "limits = [0, 1]\n", link("l1"), 1), "joints[0].limits", "continuous"),
    ("limits reversed", toml(J1 + "limits = [1, 0]\n", link("l1"), 1), "joints[0].limits", "lower <= upper"),
    ("fixed with axis", toml(J1 + J2.replace("revolute", "fixed"), L2, 1), "joints[1].axis", "no axis"),
    ("only fixed joints", toml(J1.replace("revolute", "fixed").replace("axis = [0, 0, 1]\n", ""), link("l1"), 0), "joints", "moving"),
    ("negative inertia", toml(J1, link("l1", J=(-0.01, 0.02, 0.03)), 1), "links[0].inertia", "positive semi-definite"),
    ("standard negative mass", toml(J1, '[[links]]\nname = "l1"\nstandard = { XX = 0.1, XY = 0, XZ = 0, YY = 0.1, YZ = 0, ZZ = 0.1, MX = 0, MY = 0, MZ = 0, M = -1.0 }\n', 1), "links[0].standard.M", ">= 0"),
    ("standard COM inertia not PSD", toml(J1, '[[links]]\nname = "l1"\nstandard = { XX = 0.01, XY = 0, XZ = 0, YY = 0.01, YZ = 0, ZZ = 0.01, MX = 0.5, MY = 0, MZ = 0, M = 1.0 }\n', 1), "links[0].standard", "not physical"),
    ("standard massless with moment", toml(J1, '[[links]]\nname = "l1"\nstandard = { XX = 0, XY = 0, XZ = 0, YY = 0, YZ = 0, ZZ = 0, MX = 0.5, MY = 0, MZ = 0, M = 0.0 }\n', 1), "links[0].standard.MX", "first moment"),
    ("standard and mass", toml(J1, '[[links]]\nname = "l1"\nmass = 1.0\nstandard = { XX = 0, XY = 0, XZ = 0, YY = 0, YZ = 0, ZZ = 0, MX = 0, MY = 0, MZ = 0, M = 0.0 }\n', 1), "links[0].mass", "not both"),
    ("floating with origin", toml('[[joints]]\nname = "f"\ntype = "floating"\norigin = { xyz = [0, 0, 1] }\n', link("l1"), 6), "joints[0].origin", "floating"),
]


@pytest.mark.parametrize("text, field, words", [c[1:] for c in ERRORS], ids=[c[0] for c in ERRORS])
def test_bad_general_description(text, field, words):
    with pytest.raises(DescriptionError) as info:
        parse_description(text, "bad.toml")
    assert info.value.field == field, str(info.value)
    assert words in info.value.expected and info.value.file == "bad.toml"


# --------------------------------------------------------------------------- sources


def _inertial(m=1.0):
    return SourceInertial(m, np.array([0.05, 0.0, 0.0]), np.diag([0.01, 0.02, 0.03]))


def _joint(name, kind, parent, child, xyz=(0, 0, 0.1), axis=(0, 0, 1), line=None, R=None):
    return SourceJoint(name, kind, parent, child, np.eye(3) if R is None else R, np.array(xyz, float), np.array(axis, float), line=line)


def _source(links, joints, root="base_link"):
    return SourceModel("src", "robot.urdf", "urdf", root, tuple(links), tuple(joints), np.array([0, 0, -9.81]))


def test_source_model_to_description():
    links = [SourceLink("base_link", None), SourceLink("l1", _inertial(), 10), SourceLink("tool", None, 20), SourceLink("l2", _inertial(0.5), 30)]
    joints = [_joint("j1", "revolute", "base_link", "l1", axis=(0, 1, 0)), _joint("tool_joint", "fixed", "l1", "tool"),
              _joint("j2", "continuous", "tool", "l2", axis=(1, 0, 0))]
    data = description_data(_source(links, joints), floating_base=False)
    assert data["robot"]["base"] == "base_link" and data["robot"]["actuated"] == [1, 2] and data["robot"]["op"] == [0.0] * 4
    desc = description_from_source(_source(links, joints))
    assert desc.source_format == "urdf" and desc.n == 2 and not desc.floating
    assert desc.links[0].merged == ("l1", "tool") and "tool" in desc.notes
    assert desc.gravity_values().tolist() == [0, 0, -9.81]
    with pytest.raises(DescriptionError) as info:  # a massless free body carrying a joint
        description_from_source(_source(links, joints), floating_base=True)
    assert "base_link" in info.value.field
    links[0] = SourceLink("base_link", _inertial(4.0))
    free = description_from_source(_source(links, joints), floating_base=True)
    assert free.floating and free.n == 8 and free.links[5].name == "base_link" and free.actuated == (6, 7)


def test_source_errors_name_the_element():
    links = [SourceLink("base_link", None), SourceLink("l1", None, 10), SourceLink("l2", _inertial(), 30)]
    joints = [_joint("j1", "revolute", "base_link", "l1", line=5), _joint("j2", "revolute", "l1", "l2", line=7)]
    with pytest.raises(DescriptionError) as info:
        description_from_source(_source(links, joints))
    assert "link 'l1'" in info.value.field and "line 10" in info.value.field and "<inertial>" in info.value.expected
    links[1] = SourceLink("l1", _inertial(), 10)
    joints[1] = _joint("j2", "revolute", "l1", "l2", line=7, R=None)
    joints[1] = SourceJoint("j2", "revolute", "l1", "l2", np.eye(3), np.zeros(3), np.array([0, 0, 1.0]), limits=(1.0, -1.0), line=7)
    with pytest.raises(DescriptionError) as info:
        description_from_source(_source(links, joints))
    assert info.value.field == "joint 'j2'.limits (line 7)"


def test_urdf_floating_joint_frees_the_root():
    links = [SourceLink("world", None), SourceLink("body", _inertial(3.0)), SourceLink("leg", _inertial())]
    joints = [_joint("free", "floating", "world", "body"), _joint("knee", "revolute", "body", "leg", axis=(0, 1, 0))]
    desc = description_from_source(_source(links, joints, root="world"))
    assert desc.floating and desc.base_link == "world" and desc.n == 7 and desc.links[5].name == "body"


def test_load_description_dispatches_on_the_suffix(tmp_path, monkeypatch):
    links = [SourceLink("base_link", _inertial(2.0)), SourceLink("l1", _inertial())]
    src = _source(links, [_joint("j1", "revolute", "base_link", "l1")])
    calls = []
    for modname, fn in (("xval.symbolic.urdf_reader", "read_urdf"), ("xval.symbolic.mjcf_reader", "read_mjcf")):
        mod = types.ModuleType(modname)
        setattr(mod, fn, lambda p, fn=fn, **kw: calls.append((fn, str(p))) or src)
        monkeypatch.setitem(sys.modules, modname, mod)
    for name in ("r.urdf", "r.xml", "r.MJCF"):
        d = load_description(tmp_path / name)
        assert d.n == 1
    assert [c[0] for c in calls] == ["read_urdf", "read_mjcf", "read_mjcf"]
    assert load_description(tmp_path / "r.urdf", floating_base=True).floating


def test_digest_is_canonical_and_names_the_format():
    links = [SourceLink("base_link", None), SourceLink("l1", _inertial())]
    a = description_from_source(_source(links, [_joint("j1", "revolute", "base_link", "l1")]))
    b = description_from_source(_source(links, [_joint("j1", "revolute", "base_link", "l1")]))
    c = description_from_source(_source(links, [_joint("j1", "revolute", "base_link", "l1", xyz=(0, 0, 0.2))]))
    assert a.digest == b.digest != c.digest
    mj = SourceModel("src", "robot.xml", "mjcf", "base_link", tuple(links), (_joint("j1", "revolute", "base_link", "l1"),), np.array([0, 0, -9.81]))
    assert description_from_source(mj).digest != a.digest


def test_a_text_parsed_again_is_an_equal_independent_description():
    """parse_description keeps what it parsed: a second parse of the same text must equal a first, share nothing
    a caller can change, and a bad text must fail every time (nothing kept)."""
    from xval.symbolic.model import ROBOTS

    path = ROBOTS / "scara_pendulum.toml"
    text = path.read_text()
    first = parse_description(text, str(path))
    first.values[next(iter(first.values))] = -123.0
    first.op[0] = 99.0
    first.source_names["x"] = "y"
    second = parse_description(text, str(path))
    assert second is not first and second.values is not first.values and second.op is not first.op
    assert -123.0 not in second.values.values() and second.op[0] != 99.0 and "x" not in second.source_names
    fresh = __import__("xval.symbolic.description", fromlist=["_parse_toml"])._parse_toml(text, str(path))
    assert second.digest == fresh.digest and second.values == fresh.values and np.array_equal(second.op, fresh.op)
    assert [j.name for j in second.joints] == [j.name for j in fresh.joints] and second.links == fresh.links
    bad = text.replace("[robot]", "[robot", 1)
    for _ in range(2):
        with pytest.raises(DescriptionError):
            parse_description(bad, "bad.toml")
