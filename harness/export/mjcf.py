"""MJCF (MuJoCo XML) exporter for a serial modified-D-H description.

Frames
------
Every MuJoCo body frame equals the D-H frame of its link at ``q = 0``, so the
body's ``<inertial>`` takes the description's centre of mass (m) and inertia
about it (kg m^2, body axes) unchanged.  Hinge/slide joints act along the
local ``z`` axis of their D-H frame, so ``qpos`` equals the description's ``q``
(same sign, same zero).

Massless links
--------------
MuJoCo rejects massless moving bodies, so a massless (virtual) link does not
become a body: its D-H transform becomes a ``<frame>`` and its joint moves into
the next massive link's body, before that body's own joint.  MuJoCo applies
several joints of one body in order, each with its ``pos``/``axis`` in the body
frame (at ``q = 0``), which reproduces ``T_i(q_i) T_{i+1}(q_{i+1})`` exactly.
A massless last link has no child to merge into: :class:`DescriptionError`.

Nothing else is added: no armature, damping, friction, limits or contacts
(visual geoms have ``contype = conaffinity = 0`` and the compiler ignores geoms
for inertia).  The timestep and integrator are set by the adapter in code.
"""

from __future__ import annotations

import numpy as np

from xval.harness.export._format import num, nums, source_name
from xval.harness.export.dh import inverse, is_massless, joint_constant
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import DescriptionError

#: Placeholder step (s); :mod:`xval.harness.engines.mujoco` overrides it in code.
DEFAULT_TIMESTEP = 0.001
_VISUAL_RADIUS = 0.01


def body_groups(desc: RobotDescription) -> list[tuple[int, list[int]]]:
    """Massive links and the joints their body carries.

    Returns
    -------
    list of (link index, joint indices)
        One entry per MuJoCo body, in chain order; the joints are 0-based and
        include those of the massless links merged into the body.

    Raises
    ------
    DescriptionError
        When the last link is massless (nothing to merge it into).
    """
    groups: list[tuple[int, list[int]]] = []
    pending: list[int] = []
    for i in range(desc.n):
        pending.append(i)
        if not is_massless(desc, i):
            groups.append((i, pending))
            pending = []
    if pending:
        i = pending[-1]
        raise DescriptionError(
            desc.path,
            f"links[{i}]",
            f"the last link {desc.links[i].name!r} is massless and has no child link to merge its joint "
            "into; give it a mass and inertia, or remove the joint",
        )
    return groups


def _euler_attr(desc: RobotDescription, i: int) -> str:
    """``pos``/``euler`` attributes of joint ``i``'s constant transform (xyz intrinsic)."""
    T = joint_constant(desc, i)
    v = desc.dh_values(i)
    attrs = f'pos="{nums(T[:3, 3])}"'
    if v["alpha"] != 0.0 or v["theta"] != 0.0:
        attrs += f' euler="{nums((v["alpha"], 0.0, v["theta"]))}"'
    return attrs


def _joint_line(desc: RobotDescription, i: int, in_body: np.ndarray, indent: str, merged: bool) -> str:
    """One ``<joint>``; ``in_body`` is D-H frame ``i`` in the body frame, (4, 4)."""
    j = desc.joints[i]
    kind = "hinge" if j.kind == "revolute" else "slide"
    pos = in_body[:3, 3]
    axis = in_body[:3, 2]
    note = f"  <!-- joint of massless link {desc.links[i].name}, merged -->" if merged else ""
    return f'{indent}<joint name="{j.name}" type="{kind}" pos="{nums(pos)}" axis="{nums(axis)}"/>{note}'


def _body_lines(desc: RobotDescription, k: int, joints: list[int], indent: str) -> tuple[list[str], str, int]:
    """Opening lines of the body of link ``k`` (frames of merged links, joints, inertial, geoms).

    Returns the lines, the body's indent and the number of ``<frame>`` elements opened.
    """
    lines: list[str] = []
    ind = indent
    for i in joints[:-1]:
        lines.append(f'{ind}<frame name="{desc.links[i].name}" {_euler_attr(desc, i)}>')
        ind += "  "
    lines.append(f'{ind}<body name="{desc.links[k].name}" {_euler_attr(desc, k)}>')
    inner = ind + "  "
    # D-H frame i in body frame k: inverse of T_{i+1} ... T_k at q = 0.
    for i in joints:
        chain = np.eye(4)
        for m in range(i + 1, k + 1):
            chain = chain @ joint_constant(desc, m)
        lines.append(_joint_line(desc, i, inverse(chain), inner, merged=i != k))
    com = desc.link_com(k)
    J = desc.link_inertia(k)
    full = (J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])
    lines.append(
        f'{inner}<inertial pos="{nums(com)}" mass="{num(desc.link_mass(k))}" fullinertia="{nums(full)}"/>'
    )
    lines.append(f'{inner}<geom type="sphere" size="{num(2 * _VISUAL_RADIUS)}" pos="{nums(com)}"/>')
    if float(np.linalg.norm(com)) > 1e-9:
        lines.append(
            f'{inner}<geom type="capsule" size="{num(_VISUAL_RADIUS)}" fromto="0.0 0.0 0.0 {nums(com)}"/>'
        )
    return lines, ind, len(joints) - 1


def write_mjcf(desc: RobotDescription) -> str:
    """MJCF text of a serial description (deterministic; floats written with ``repr``).

    Parameters
    ----------
    desc : RobotDescription
        The robot; gravity in the base (world) frame, m/s^2.

    Returns
    -------
    str
        The XML, ending with a newline.
    """
    groups = body_groups(desc)
    g = desc.gravity_values()
    out = [
        f'<mujoco model="{desc.name}">',
        f"  <!-- Generated by `python -m xval.harness.export {source_name(desc)}`; do not edit.",
        f"       Description digest: {desc.digest}",
        "       Units: m, kg, kg m^2, rad, s.  Body frames are the D-H frames at q = 0. -->",
        '  <compiler angle="radian" eulerseq="xyz" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{num(DEFAULT_TIMESTEP)}" gravity="{nums(g)}"/>',
        "  <default>",
        '    <joint armature="0" damping="0" frictionloss="0" stiffness="0" limited="false"/>',
        '    <geom contype="0" conaffinity="0" density="0" mass="0" group="1" rgba="0.6 0.6 0.7 1"/>',
        "  </default>",
        "  <worldbody>",
    ]
    closers: list[tuple[str, int]] = []
    indent = "    "
    for k, joints in groups:
        lines, ind, n_frames = _body_lines(desc, k, joints, indent)
        out.extend(lines)
        closers.append((ind, n_frames))
        indent = ind + "  "
    for ind, n_frames in reversed(closers):
        out.append(f"{ind}</body>")
        for f in range(n_frames):
            out.append(f"{ind[: len(ind) - 2 * (f + 1)]}</frame>")
    out.append("  </worldbody>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"
