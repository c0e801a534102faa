"""Robot descriptions: a tree of joints (modified D-H rows or origin + axis) plus inertial data.

One TOML file (schema ``xval.robot/1``), or a URDF / MJCF file read into the same data, describes one
robot.  Loading checks everything and stops with a :class:`xval.symbolic.errors.DescriptionError` that
names the file, the field (or the URDF/MJCF element) and the fix.

Conventions
-----------
* Each joint has a constant transform ``(origin_R, origin_p)`` of its frame in its parent link's frame,
  then turns about (slides along) its own z axis.  A D-H row gives it as
  ``Rx(alpha) Tx(a) Rz(theta) Tz(d)`` (Craig's modified D-H); an ``origin = { xyz, rpy }`` with
  ``axis`` gives the URDF form, and xval's link frame is then the source frame turned so z is the axis
  (``LinkSpec.frame_in_source``).
* Link ``i`` is rigidly attached to frame ``i``.  Its centre of mass ``com`` (m) and its inertia about
  the centre of mass (kg m^2) are in the axes of frame ``i``; ``standard = { XX .. ZZ, MX, MY, MZ, M }``
  gives them about the frame origin instead.
* Fixed joints are merged away; a ``floating`` first joint becomes six virtual joints
  (:mod:`xval.symbolic.free_flyer`).  ``op``, ``actuated`` and ``measurements`` count the joints after
  that (a floating joint counts six, a fixed one none).
* Symbols follow the paper's List 3: ``m1``, ``s1x``, ``J1xx``, ``J1xy``, ``V1``; a joint's rotor
  inertia, Coulomb friction and friction offset, when given, are ``Ia1``, ``Fs1``, ``Fo1``.
  A plain number in a link field becomes such a symbol with that value; a
  string is a formula over ``[parameters]``; a name in ``[zero_pattern]`` is
  structurally zero.
* Joints, links and the actuated list are 1-based in the file, 0-based in code.
"""

from __future__ import annotations

import copy

import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from xval.symbolic.description_checks import HUGE, TINY  # noqa: F401  (re-exported)
from xval.symbolic.errors import DescriptionError

SCHEMA = "xval.robot/1"
#: Moving joints after floating expansion (fixed joints excluded).
MAX_JOINTS = 64
INERTIA_COMPONENTS = ("xx", "xy", "xz", "yy", "yz", "zz")


@dataclass(frozen=True)
class JointSpec:
    """One row of the modified D-H table.

    Attributes
    ----------
    name : str
        Joint name, used to map onto URDF/MJCF joints.
    kind : str
        ``"revolute"`` or ``"prismatic"``.
    a, d, alpha, theta : sympy.Expr
        D-H constants (m, m, rad, rad); the joint variable is added to
        ``theta`` (revolute) or ``d`` (prismatic).
    friction : sympy.Expr
        Viscous friction coefficient ``V_i`` (N m s/rad or N s/m).
    """

    name: str
    kind: str
    a: sp.Expr | None
    d: sp.Expr | None
    alpha: sp.Expr | None
    theta: sp.Expr | None
    friction: sp.Expr
    #: 0-based index of the parent link (its joint), -1 for the base.  Parents come before children.
    parent: int = -1
    #: Constant rotation ``R`` (3x3) and origin ``p`` (3x1, m) of this joint's frame in the parent's
    #: frame, before the joint motion; the joint turns about (slides along) the frame's own z axis.
    #: For a D-H row: ``R = Rx(alpha) Rz(theta)``, ``p = (a, -sin(alpha) d, cos(alpha) d)``.
    origin_R: sp.Matrix | None = None
    origin_p: sp.Matrix | None = None
    #: Joint limits as read (lower, upper in rad or m; None when absent); reported, not in the dynamics.
    limits: tuple[float | None, float | None] = (None, None)
    #: Rotor inertia ``Ia`` of the joint's motor about its own axis (kg m^2, or kg for a prismatic
    #: joint's drive), on the motor side of the gear; 0 when not given (structurally absent).
    rotor_inertia: sp.Expr = sp.Integer(0)
    #: Gear ratio ``N`` (motor turns per joint turn); the reflected inertia ``N^2 Ia`` enters the mass
    #: matrix's diagonal as armature.  1 when not given.
    gear_ratio: sp.Expr = sp.Integer(1)
    #: Coulomb friction ``Fs`` (N m or N): the torque ``Fs sign(qd)`` opposes the motion.
    coulomb: sp.Expr = sp.Integer(0)
    #: Constant friction offset (N m or N), added to the joint torque whatever the motion.
    coulomb_offset: sp.Expr = sp.Integer(0)

    @property
    def armature(self) -> sp.Expr:
        """Reflected rotor inertia ``N^2 Ia`` (kg m^2 or kg), added to ``M[i, i]``."""
        return self.gear_ratio ** 2 * self.rotor_inertia


@dataclass(frozen=True)
class LinkSpec:
    """Inertial parameters of one link, in the axes of its own frame.

    Attributes
    ----------
    name : str
        Link name.
    mass : sympy.Expr
        Mass (kg).
    com : tuple of sympy.Expr
        Centre of mass in link axes (m).
    inertia : dict of sympy.Expr
        Inertia about the centre of mass, keys ``xx xy xz yy yz zz`` (kg m^2).
    """

    name: str
    mass: sp.Expr
    com: tuple[sp.Expr, sp.Expr, sp.Expr]
    inertia: dict[str, sp.Expr]
    #: Pose of xval's frame of this link in the source file's frame of the same link: rotation (3, 3)
    #: and origin (3,), m.  Identity for a TOML description and whenever the joint axis is the
    #: source frame's z; otherwise the source frame turned so that z lies along the joint axis.
    frame_in_source: tuple[tuple[tuple[float, ...], ...], tuple[float, ...]] = (((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (0.0, 0.0, 0.0))
    #: Names of the source links rigidly merged into this one (fixed joints), this link first.
    merged: tuple[str, ...] = ()

    def inertia_matrix(self) -> sp.Matrix:
        """The symmetric 3x3 inertia tensor about the centre of mass."""
        I = self.inertia
        return sp.Matrix(
            [[I["xx"], I["xy"], I["xz"]], [I["xy"], I["yy"], I["yz"]], [I["xz"], I["yz"], I["zz"]]]
        )

    @property
    def is_massless(self) -> bool:
        """True when the link is structurally massless (a virtual link)."""
        return self.mass == 0 and all(v == 0 for v in self.inertia.values())


@dataclass(frozen=True)
class RobotDescription:
    """A checked robot description.

    Attributes
    ----------
    name : str
        Robot name.
    path : str
        The file it was read from.
    joints, links : tuple
        The D-H rows and the links, in chain order.
    gravity : tuple of sympy.Expr
        Gravity in the base frame (m/s^2).
    values : dict
        Numeric value (SI) of every symbol, declared and automatic.
    symbols : dict
        The sympy symbol of every name in ``values``.
    op : numpy.ndarray
        Operating point ``[q, qd]`` (rad, m, rad/s, m/s), shape (2n,).
    actuated : tuple of int
        0-based indices of the actuated joints.
    measurements : tuple of int
        0-based indices of the measured joint coordinates.
    zero_pattern : frozenset of str
        Parameter names known to be zero (List 3).
    paper : dict
        Optional ``[paper]`` table: ``like_for_like`` and ``relations`` paths.
    digest : str
        SHA-256 of the canonical content; the cache key of derived models.
    """

    name: str
    path: str
    joints: tuple[JointSpec, ...]
    links: tuple[LinkSpec, ...]
    gravity: tuple[sp.Expr, sp.Expr, sp.Expr]
    values: dict[str, float]
    symbols: dict[str, sp.Symbol]
    op: np.ndarray
    actuated: tuple[int, ...]
    measurements: tuple[int, ...]
    zero_pattern: frozenset[str]
    notes: str = ""
    paper: dict[str, str] = field(default_factory=dict)
    digest: str = ""
    #: True when the root is a free-flyer: the first six joints are then the virtual chain
    #: x, y, z (prismatic, world axes) and z, y, x rotations (revolute, ZYX Euler angles) of the
    #: root link, whose links are massless; engines map it onto their own floating joint.
    floating: bool = False
    #: Format of the file read: ``"toml"``, ``"urdf"`` or ``"mjcf"``.
    source_format: str = "toml"
    #: Name of the base (world-fixed, or free-flying root's parent) link in the source file.
    base_link: str = "base"
    #: The source file's name of a joint or link, keyed by xval's name, where they differ (xval
    #: names must be identifiers, joints and links distinct); engines find elements by these.
    source_names: dict[str, str] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @functools.cached_property
    def _substitution(self) -> dict[sp.Symbol, sp.Float]:
        return {self.symbols[k]: sp.Float(v) for k, v in self.values.items()}

    def substitution(self) -> dict[sp.Symbol, sp.Float]:
        """Map from every symbol to its numeric value (a copy; built once)."""
        return dict(self._substitution)

    def value(self, expr: sp.Expr) -> float:
        """Numeric value of an expression over the description's symbols."""
        return float(sp.sympify(expr).xreplace(self.substitution()).evalf())

    def link_mass(self, i: int) -> float:
        """Mass of link ``i`` (0-based), kg."""
        return self.value(self.links[i].mass)

    def link_com(self, i: int) -> np.ndarray:
        """Centre of mass of link ``i`` in its own axes, m, shape (3,)."""
        return np.array([self.value(c) for c in self.links[i].com])

    def link_inertia(self, i: int) -> np.ndarray:
        """Inertia of link ``i`` about its centre of mass in its own axes, kg m^2, (3, 3)."""
        sub = self.substitution()
        return np.array(self.links[i].inertia_matrix().xreplace(sub).evalf(), dtype=float)

    def dh_values(self, i: int) -> dict[str, float]:
        """Numeric D-H constants of joint ``i`` (0-based): a, d, alpha, theta."""
        j = self.joints[i]
        return {k: self.value(getattr(j, k)) for k in ("a", "d", "alpha", "theta")}

    def origin_values(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Numeric constant transform of joint ``i`` (0-based): ``R`` (3, 3) and ``p`` (3,), m, in the parent's frame."""
        j = self.joints[i]
        sub = self.substitution()
        R = np.array(j.origin_R.xreplace(sub).evalf(), dtype=float)
        p = np.array(j.origin_p.xreplace(sub).evalf(), dtype=float).reshape(3)
        return R, p

    def parents(self) -> tuple[int, ...]:
        """Parent index (0-based, -1 for the base) of every joint."""
        return tuple(j.parent for j in self.joints)

    def children(self, i: int) -> tuple[int, ...]:
        """Indices of the joints whose parent is link ``i`` (-1: the base)."""
        return tuple(k for k, j in enumerate(self.joints) if j.parent == i)

    def source_name(self, name: str) -> str:
        """The name the model file gives the joint or link that xval calls ``name``."""
        return self.source_names.get(name, name)

    def is_chain(self) -> bool:
        """True for a serial chain (every joint's parent is the previous one)."""
        return all(j.parent == i - 1 for i, j in enumerate(self.joints))

    def friction_values(self) -> np.ndarray:
        """Viscous friction per joint, shape (n,)."""
        return np.array([self.value(j.friction) for j in self.joints])

    def armature_values(self) -> np.ndarray:
        """Reflected rotor inertia ``N^2 Ia`` per joint, kg m^2 (kg for prismatic joints), shape (n,)."""
        return np.array([self.value(j.armature) for j in self.joints])

    def coulomb_values(self) -> np.ndarray:
        """Coulomb friction ``Fs`` per joint, N m (N), shape (n,)."""
        return np.array([self.value(j.coulomb) for j in self.joints])

    def coulomb_offset_values(self) -> np.ndarray:
        """Constant friction offset per joint, N m (N), shape (n,)."""
        return np.array([self.value(j.coulomb_offset) for j in self.joints])

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        """Joint friction ``Fv qd + Fs sign(qd) + offset`` (N m or N) at rates ``qd`` (..., n); ``sign(0) = 0``."""
        qd = np.asarray(qd, dtype=float)
        return self.friction_values() * qd + self.coulomb_values() * np.sign(qd) + self.coulomb_offset_values()

    def gravity_values(self) -> np.ndarray:
        """Gravity vector in the base frame, m/s^2, shape (3,)."""
        return np.array([self.value(g) for g in self.gravity])


# --------------------------------------------------------------------------- loading


def dh_origin(alpha: sp.Expr, a: sp.Expr, theta: sp.Expr, d: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """``R = Rx(alpha) Rz(theta)`` and ``p = (a, -sin(alpha) d, cos(alpha) d)`` of a modified D-H row."""
    ca_, sa = sp.cos(alpha), sp.sin(alpha)
    ct, st = sp.cos(theta), sp.sin(theta)
    Rx = sp.Matrix([[1, 0, 0], [0, ca_, -sa], [0, sa, ca_]])
    Rz = sp.Matrix([[ct, -st, 0], [st, ct, 0], [0, 0, 1]])
    return Rx * Rz, sp.Matrix([a, -sa * d, ca_ * d])


#: File suffixes read as URDF and as MJCF; anything else is a description TOML.
URDF_SUFFIXES = (".urdf",)
MJCF_SUFFIXES = (".xml", ".mjcf")


def load_description(path: str | Path, *, floating_base: bool | None = None) -> RobotDescription:
    """Read and check a robot description: a TOML file, a URDF (``.urdf``) or an MJCF (``.xml``, ``.mjcf``).

    Parameters
    ----------
    path : str or Path
        The file.
    floating_base : bool, optional
        Make the root link of a URDF/MJCF free (a 6-DOF floating base) even if the file fixes it;
        default the process's :func:`xval.symbolic.read_options.read_options` (the CLI's ``--floating-base``).
        A TOML states it itself (a first joint of type ``"floating"``).

    Raises
    ------
    DescriptionError
        For any problem, naming the file, the field (or the URDF/MJCF element) and what was expected.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in URDF_SUFFIXES + MJCF_SUFFIXES:
        from xval.symbolic.read_options import read_options
        from xval.symbolic.source_description import description_from_source

        opts = read_options()
        floating_base = opts.floating_base if floating_base is None else floating_base
        if suffix in URDF_SUFFIXES:
            from xval.symbolic.urdf_reader import read_urdf

            src = read_urdf(path, mimic=opts.mimic)
        else:
            from xval.symbolic.mjcf_reader import read_mjcf

            src = read_mjcf(path)
        return description_from_source(src, floating_base=floating_base)
    if floating_base:
        raise DescriptionError(str(path), "(file)", "floating_base applies to URDF and MJCF files; in a description TOML "
                               "make the first joint type = \"floating\"")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DescriptionError(str(path), "(file)", f"cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DescriptionError(str(path), "(file)", "expected UTF-8 text") from None
    return parse_description(text, str(path))


def parse_description(text: str, path: str = "<string>") -> RobotDescription:
    """Check a description given as TOML text; see :func:`load_description`.

    The same text and path give an equal, independent description (a deep copy of the one parsed
    first in this process: nothing a caller changes in it reaches another).  A command reads the
    same TOML several times (bundle, check, paper check): 70 ms each for the default robot, 3 ms a copy.
    """
    return copy.deepcopy(_parsed(text, path))


def _parse_toml(text: str, path: str) -> RobotDescription:
    """:func:`parse_description` without the copy (a raised error is never kept); remembered in the cache
    (:mod:`xval.symbolic.description_memo`)."""
    from xval.symbolic.description_memo import remembered_description

    return remembered_description(text, path, lambda: _parse_toml_text(text, path))


def _parse_toml_text(text: str, path: str) -> RobotDescription:
    """Parse and check the TOML ``text``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(path, "(syntax)", f"expected valid TOML: {exc}") from None
    except RecursionError:
        raise DescriptionError(path, "(syntax)", "expected valid TOML: nested too deeply") from None
    return parse_description_data(data, path)


_parsed = functools.lru_cache(maxsize=16)(_parse_toml)


def parse_description_data(data: Any, path: str, *, source_format: str = "toml",
                           names: dict[str, tuple[str, int | None]] | None = None) -> RobotDescription:
    """The one checked builder; see :func:`xval.symbolic.description_reader.parse_description_data`."""
    from xval.symbolic.description_reader import parse_description_data as build

    return build(data, path, source_format=source_format, names=names)
