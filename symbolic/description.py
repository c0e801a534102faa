"""Robot descriptions: a modified Denavit–Hartenberg table plus inertial data.

One TOML file describes one serial robot.  Loading checks everything and
stops with a :class:`xval.symbolic.errors.DescriptionError` that names the file,
the field and the fix.

Conventions
-----------
* Frame ``i`` relative to frame ``i-1`` is ``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)``
  (Craig's modified D-H, the paper's Table 1).  For a revolute joint the
  joint variable ``q_i`` is added to ``theta_i``; for a prismatic joint to ``d_i``.
* Link ``i`` is rigidly attached to frame ``i``.  Its centre of mass ``com``
  (m) and its inertia tensor about the centre of mass (kg m^2) are in the
  axes of frame ``i`` (Table 2).
* Symbols follow the paper's List 3: ``m1``, ``s1x``, ``J1xx``, ``J1xy``, ``V1``.
  A plain number in a link field becomes such a symbol with that value; a
  string is a formula over ``[parameters]``; a name in ``[zero_pattern]`` is
  structurally zero.
* Joints, links and the actuated list are 1-based in the file, 0-based in code.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from xval.symbolic.errors import DescriptionError
from xval.symbolic.expressions import ExpressionProblem, double_value, identifier_problem, parse_formula

SCHEMA = "xval.robot/1"
MAX_JOINTS = 12
#: Magnitudes outside [TINY, HUGE] (other than 0) are refused: they are typos or
#: hostile, and double-precision dynamics cannot resolve them.
HUGE = 1.0e6
TINY = 1.0e-12

#: Top-level tables; ``controller`` and ``scenarios`` belong to the harness (the robot's bundle) and are not read here.
_TOP_KEYS = {"schema", "robot", "parameters", "joints", "links", "zero_pattern", "paper", "controller", "scenarios"}
_ROBOT_KEYS = {"name", "notes", "gravity", "op", "actuated", "measurements"}
_JOINT_KEYS = {"name", "type", "a", "d", "alpha", "theta", "friction"}
_LINK_KEYS = {"name", "mass", "com", "inertia", "notes"}
_ZERO_KEYS = {"parameters"}
_PAPER_KEYS = {"like_for_like", "relations"}
_AXES = "xyz"
INERTIA_COMPONENTS = ("xx", "xy", "xz", "yy", "yz", "zz")
_INERTIA_INDEX = {"xx": (0, 0), "xy": (0, 1), "xz": (0, 2), "yy": (1, 1), "yz": (1, 2), "zz": (2, 2)}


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
    a: sp.Expr
    d: sp.Expr
    alpha: sp.Expr
    theta: sp.Expr
    friction: sp.Expr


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

    def friction_values(self) -> np.ndarray:
        """Viscous friction per joint, shape (n,)."""
        return np.array([self.value(j.friction) for j in self.joints])

    def gravity_values(self) -> np.ndarray:
        """Gravity vector in the base frame, m/s^2, shape (3,)."""
        return np.array([self.value(g) for g in self.gravity])


# --------------------------------------------------------------------------- loading


class _Reader:
    """Holds the file name so every check can raise a precise error."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, fieldname: str, expected: str) -> DescriptionError:
        return DescriptionError(self.path, fieldname, expected)

    def table(self, value: Any, fieldname: str, allowed: set[str], required: set[str]) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(fieldname, f"expected a table, got {type(value).__name__}")
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise self.fail(
                f"{fieldname}.{unknown[0]}" if fieldname else unknown[0],
                f"unknown key; the allowed keys are: {', '.join(sorted(allowed))}",
            )
        missing = sorted(required - set(value))
        if missing:
            raise self.fail(f"{fieldname}.{missing[0]}" if fieldname else missing[0], "missing; this key is required")
        return value

    def number(self, value: Any, fieldname: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(fieldname, f"expected a number, got {type(value).__name__} {value!r}")
        try:
            v = float(value)
        except OverflowError:  # a TOML integer beyond the float range
            raise self.fail(fieldname, f"expected a magnitude between {TINY:g} and {HUGE:g} in SI units (or exactly 0)") from None
        self.check_finite(v, fieldname)
        return v

    def check_finite(self, v: float, fieldname: str) -> None:
        if not math.isfinite(v):
            raise self.fail(fieldname, f"expected a finite number, got {v}")
        if v != 0.0 and not (TINY <= abs(v) <= HUGE):
            raise self.fail(
                fieldname,
                f"expected a magnitude between {TINY:g} and {HUGE:g} in SI units (or exactly 0), got {v!r}",
            )

    def array(self, value: Any, fieldname: str, length: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(fieldname, f"expected an array, got {type(value).__name__}")
        if length is not None and len(value) != length:
            raise self.fail(fieldname, f"expected an array of {length} entries, got {len(value)}")
        return value


def _check_double(
    r: _Reader, fieldname: str, text: str, exact: sp.Expr, v: float, dv: float, is_zero: Callable[[], bool]
) -> None:
    """Refuse a formula whose value is lost in double precision.

    ``exact`` is sympy's value (arbitrary exponent range), ``v`` its double and
    ``dv`` the formula evaluated as written in doubles; ``is_zero`` says whether
    the formula is identically zero once the parameters declared as 0 are 0.
    A formula that is not zero but becomes 0, inf or NaN in floating point is
    refused: it is a scale or cancellation error that the engines, computing
    in doubles, would silently get wrong.
    """
    if v == 0.0 and not is_zero():
        why = f"its value {sp.Float(exact, 4)} underflows to 0" if exact != 0 else "it cancels to 0"
        raise r.fail(
            fieldname,
            f"the formula {text!r} is not identically zero but {why} in double precision; write 0 if zero is meant, or rescale it",
        )
    if not math.isfinite(dv):
        raise r.fail(fieldname, f"the formula {text!r} gives {dv} when evaluated in double precision; rewrite it so no step overflows")
    if dv == 0.0 and v != 0.0:
        raise r.fail(fieldname, f"the formula {text!r} underflows to 0 in double precision as written, although its value is {v!r}; rewrite it")


def _canonical_digest(data: dict[str, Any]) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def load_description(path: str | Path) -> RobotDescription:
    """Read and check a robot description.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Raises
    ------
    DescriptionError
        For any problem, naming the file, the field and what was expected.
    """
    path = Path(path)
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
    """Check a description given as TOML text; see :func:`load_description`."""
    r = _Reader(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise r.fail("(syntax)", f"expected valid TOML: {exc}") from None
    except RecursionError:
        raise r.fail("(syntax)", "expected valid TOML: nested too deeply") from None
    r.table(data, "", _TOP_KEYS, {"schema", "robot", "parameters", "joints", "links"})
    if data["schema"] != SCHEMA:
        raise r.fail("schema", f"expected {SCHEMA!r}, got {data['schema']!r}")
    robot = r.table(data["robot"], "robot", _ROBOT_KEYS, {"name", "gravity", "op", "actuated"})
    name = robot["name"]
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,63}", name):
        raise r.fail("robot.name", f"expected a name of letters, digits and underscores, got {name!r}")
    notes = robot.get("notes", "")
    if not isinstance(notes, str):
        raise r.fail("robot.notes", "expected text")

    # ---- parameters
    params = data["parameters"]
    if not isinstance(params, dict):
        raise r.fail("parameters", "expected a table of name = value")
    values: dict[str, float] = {}
    symbols: dict[str, sp.Symbol] = {}
    for key, val in params.items():
        problem = identifier_problem(key)
        if problem:
            raise r.fail(f"parameters.{key}", problem)
        values[key] = r.number(val, f"parameters.{key}")
        symbols[key] = sp.Symbol(key, real=True)

    def expr(value: Any, fieldname: str) -> sp.Expr:
        """A number or a formula over the declared parameters."""
        if isinstance(value, str):
            try:
                e = parse_formula(value, symbols)
            except ExpressionProblem as exc:
                raise r.fail(fieldname, str(exc)) from None
            try:
                exact = sp.sympify(e).xreplace({symbols[k]: sp.Float(values[k]) for k in values}).evalf()
                v = float(exact)
            except (TypeError, ValueError, ZeroDivisionError, OverflowError):
                raise r.fail(fieldname, f"the formula {value!r} does not evaluate to a real number") from None
            r.check_finite(v, fieldname)
            zeros = {symbols[k]: sp.Integer(0) for k in values if values[k] == 0.0}
            _check_double(r, fieldname, value, exact, v, double_value(value, values), lambda: sp.expand(e.xreplace(zeros)) == 0)
            return e
        v = r.number(value, fieldname)
        return sp.nsimplify(v, rational=True) if v != int(v) else sp.Integer(int(v))

    # ---- zero pattern
    zero: frozenset[str] = frozenset()
    if "zero_pattern" in data:
        zp = r.table(data["zero_pattern"], "zero_pattern", _ZERO_KEYS, {"parameters"})
        names = r.array(zp["parameters"], "zero_pattern.parameters")
        for k, nm in enumerate(names):
            if not isinstance(nm, str):
                raise r.fail(f"zero_pattern.parameters[{k}]", "expected a parameter name such as 'J1xy'")
            if nm in names[:k]:
                raise r.fail(f"zero_pattern.parameters[{k}]", f"{nm!r} is listed twice; list each parameter once")
        zero = frozenset(names)

    # ---- joints and links
    joints_raw = r.array(data["joints"], "joints")
    links_raw = r.array(data["links"], "links")
    n = len(joints_raw)
    if not 1 <= n <= MAX_JOINTS:
        raise r.fail("joints", f"expected between 1 and {MAX_JOINTS} joints, got {n}")
    if len(links_raw) != n:
        raise r.fail("links", f"expected one link per joint ({n} links), got {len(links_raw)}")

    auto_names: set[str] = set()

    def auto(value: Any, fieldname: str, symname: str) -> sp.Expr:
        """A link field: a formula, or a number that becomes the symbol ``symname``."""
        if isinstance(value, str):
            return expr(value, fieldname)
        v = r.number(value, fieldname)
        if symname in zero:
            if v != 0.0:
                raise r.fail(fieldname, f"{symname} is in [zero_pattern] but its value is {v!r}; set it to 0")
            auto_names.add(symname)
            return sp.Integer(0)
        if symname in symbols:
            raise r.fail(
                fieldname,
                f"the automatic symbol {symname!r} is also declared under [parameters]; "
                f"write the field as the formula \"{symname}\" to use the declared value",
            )
        auto_names.add(symname)
        symbols[symname] = sp.Symbol(symname, real=True)
        values[symname] = v
        return symbols[symname]

    joints: list[JointSpec] = []
    seen_joint_names: set[str] = set()
    for i, jr in enumerate(joints_raw):
        f = f"joints[{i}]"
        jr = r.table(jr, f, _JOINT_KEYS, {"name", "type", "a", "d", "alpha"})
        jname = jr["name"]
        problem = identifier_problem(jname)
        if problem:
            raise r.fail(f"{f}.name", problem)
        if jname in seen_joint_names:
            raise r.fail(f"{f}.name", f"joint names must be unique; {jname!r} is used twice")
        seen_joint_names.add(jname)
        kind = jr["type"]
        if kind not in ("revolute", "prismatic"):
            raise r.fail(f"{f}.type", f"expected 'revolute' or 'prismatic', got {kind!r}")
        fric = auto(jr.get("friction", 0.0), f"{f}.friction", f"V{i + 1}")
        if isinstance(fric, sp.Symbol) or fric.is_number:
            if values.get(str(fric), 0.0) < 0:
                raise r.fail(f"{f}.friction", "viscous friction must be >= 0")
        joints.append(
            JointSpec(
                name=jname,
                kind=kind,
                a=expr(jr["a"], f"{f}.a"),
                d=expr(jr["d"], f"{f}.d"),
                alpha=expr(jr["alpha"], f"{f}.alpha"),
                theta=expr(jr.get("theta", 0.0), f"{f}.theta"),
                friction=fric,
            )
        )

    links: list[LinkSpec] = []
    seen_link_names: set[str] = set()
    for i, lr in enumerate(links_raw):
        f = f"links[{i}]"
        lr = r.table(lr, f, _LINK_KEYS, {"name", "mass", "com", "inertia"})
        lname = lr["name"]
        problem = identifier_problem(lname)
        if problem:
            raise r.fail(f"{f}.name", problem)
        if lname in seen_link_names or lname in seen_joint_names:
            raise r.fail(f"{f}.name", f"link names must be unique and differ from joint names; {lname!r} is taken")
        seen_link_names.add(lname)
        k = i + 1
        mass = auto(lr["mass"], f"{f}.mass", f"m{k}")
        com_raw = r.array(lr["com"], f"{f}.com", 3)
        com = tuple(auto(c, f"{f}.com[{a}]", f"s{k}{_AXES[a]}") for a, c in enumerate(com_raw))
        inertia_raw = r.array(lr["inertia"], f"{f}.inertia", 3)
        for row_i, row in enumerate(inertia_raw):
            r.array(row, f"{f}.inertia[{row_i}]", 3)
        inertia: dict[str, sp.Expr] = {}
        for comp in INERTIA_COMPONENTS:
            a_, b_ = _INERTIA_INDEX[comp]
            upper, lower = inertia_raw[a_][b_], inertia_raw[b_][a_]
            if upper != lower:
                raise r.fail(
                    f"{f}.inertia[{b_}][{a_}]",
                    f"the inertia tensor must be symmetric: entry [{b_}][{a_}] = {lower!r} "
                    f"differs from [{a_}][{b_}] = {upper!r}",
                )
            inertia[comp] = auto(upper, f"{f}.inertia[{a_}][{b_}]", f"J{k}{comp}")
        links.append(LinkSpec(name=lname, mass=mass, com=com, inertia=inertia))  # type: ignore[arg-type]

    unknown_zero = sorted(zero - auto_names - set(params))
    if unknown_zero:
        raise r.fail(
            "zero_pattern.parameters",
            f"{unknown_zero[0]!r} names no parameter; use names such as 'J1xy', 's2y', 'm3', 'V4'",
        )

    # ---- physical checks on numbers
    sub = {symbols[k]: sp.Float(v) for k, v in values.items()}
    for i, link in enumerate(links):
        f = f"links[{i}]"
        m = float(link.mass.xreplace(sub).evalf())
        if m < 0:
            raise r.fail(f"{f}.mass", f"mass must be >= 0 kg, got {m!r}")
        J = np.array(link.inertia_matrix().xreplace(sub).evalf(), dtype=float)
        scale = max(1.0e-300, float(np.abs(J).max()))
        eig = np.linalg.eigvalsh(J)
        if eig.min() < -1e-12 * scale:
            raise r.fail(
                f"{f}.inertia",
                f"the inertia tensor must be positive semi-definite; its eigenvalues are {eig.tolist()}",
            )
        p = np.sort(eig)
        if p[0] + p[1] < p[2] * (1 - 1e-9) - 1e-12 * scale:
            raise r.fail(
                f"{f}.inertia",
                f"the principal moments {p.tolist()} break the triangle inequality I1 + I2 >= I3; "
                "no rigid body has this inertia",
            )
        if m == 0 and np.abs(J).max() > 0:
            raise r.fail(f"{f}.inertia", "a massless link must have zero inertia")
    if all(float(l.mass.xreplace(sub).evalf()) == 0 for l in links):
        raise r.fail("links", "at least one link must have mass")

    gravity_raw = r.array(robot["gravity"], "robot.gravity", 3)
    gravity = tuple(expr(g, f"robot.gravity[{a}]") for a, g in enumerate(gravity_raw))
    op_raw = r.array(robot["op"], "robot.op", 2 * n)
    op = np.array([float(sp.sympify(expr(v, f"robot.op[{k}]")).xreplace(sub).evalf()) for k, v in enumerate(op_raw)])
    act_raw = r.array(robot["actuated"], "robot.actuated")
    if not act_raw:
        raise r.fail("robot.actuated", "expected at least one actuated joint (1-based indices)")
    actuated: list[int] = []
    for k, a in enumerate(act_raw):
        if isinstance(a, bool) or not isinstance(a, int) or not 1 <= a <= n:
            raise r.fail(f"robot.actuated[{k}]", f"expected a joint index from 1 to {n}, got {a!r}")
        if a - 1 in actuated:
            raise r.fail(f"robot.actuated[{k}]", f"joint {a} is listed twice")
        actuated.append(a - 1)
    mes_raw = r.array(robot.get("measurements", [f"q{k + 1}" for k in range(n)]), "robot.measurements")
    measurements: list[int] = []
    for k, mname in enumerate(mes_raw):
        valid = [f"q{j + 1}" for j in range(n)]
        if mname not in valid:
            raise r.fail(f"robot.measurements[{k}]", f"expected one of {', '.join(valid)}, got {mname!r}")
        if valid.index(mname) in measurements:
            raise r.fail(f"robot.measurements[{k}]", f"{mname} is listed twice; list each measured coordinate once")
        measurements.append(valid.index(mname))

    paper: dict[str, str] = {}
    if "paper" in data:
        pt = r.table(data["paper"], "paper", _PAPER_KEYS, set())
        for key, val in pt.items():
            if not isinstance(val, str):
                raise r.fail(f"paper.{key}", "expected a file name relative to this description")
            paper[key] = val

    return RobotDescription(
        name=name,
        path=path,
        joints=tuple(joints),
        links=tuple(links),
        gravity=gravity,  # type: ignore[arg-type]
        values=values,
        symbols=symbols,
        op=op,
        actuated=tuple(actuated),
        measurements=tuple(measurements),
        zero_pattern=zero,
        notes=notes,
        paper=paper,
        digest=_canonical_digest(data),
    )
