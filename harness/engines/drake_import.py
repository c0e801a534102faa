"""Drake's file import: a URDF parsed into a ``MultibodyPlant``, strict parsing and its fallback, the base weld, rotors.

Strict parsing is on (default: warn and load a substitute for an invalid
inertia).  A file whose only strict-parsing errors are tags Drake ignores
(:data:`_IGNORABLE`) is loaded again without it, and those tags are returned
so the engine records why.  :func:`import_settings` lists what the import sets
that differs from Drake's defaults.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from xval.harness.engines.base import Setting
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import DescriptionError

#: Strict-parsing errors that are no reason to refuse a file: a tag Drake does not read
#: (``<safety_controller>``, ``<calibration>``, ...) and a transmission's mechanical reduction
#: (xval applies generalized forces, never through actuators): neither changes M or the bias.
#: A joint's ``<dynamics friction>`` (Coulomb): MultibodyPlant cannot represent it (it warns and ignores it); the adapter
#: reports it per joint as "cannot represent" (harness.engines.ledger), so it is no reason to refuse the file either.
_IGNORABLE = (
    "is currently unsupported and will be ignored",
    "does not currently support non-default mechanical reductions",
    "does not currently support non-zero joint friction",
)


def _only_ignored_tags(reason: str) -> list[str]:
    """The ignorable messages of a strict-parsing failure (shortened), or [] when any other error is among them."""
    parts = [p.strip() for p in reason.split("error:")[1:]]
    if not parts or not all(any(k in p for k in _IGNORABLE) for p in parts):
        return []
    return [p.split(" found as")[0].split(" with a value")[0] for p in parts]


_DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
_DEFAULT_TIME_STEP = 0.001  # MultibodyPlantConfig().time_step, s

#: Rotor inertia and gear ratio per joint name, ``(Ia kg m^2, N)``: one ``JointActuator`` each (reflected inertia N^2 Ia).
Rotors = dict[str, tuple[float, float]]


def load_plant(
    path: str, time_step: float, gravity: np.ndarray, base_link: str, free: bool = False, rotors: Rotors | None = None
) -> tuple[MultibodyPlant, list[str]]:
    """:func:`_load_plant`, strict; again without strict parsing when the only errors are tags Drake ignores.

    Returns the plant and those ignored tags (empty when strict parsing passed).
    """
    try:
        return _load_plant(path, time_step, gravity, base_link, free, strict=True, rotors=rotors), []
    except DescriptionError as exc:
        ignored = _only_ignored_tags(exc.expected) if "Drake cannot load it" in exc.expected else []
        if not ignored:
            raise
    return _load_plant(path, time_step, gravity, base_link, free, strict=False, rotors=rotors), sorted(set(ignored))


def unlimit_joints(plant: MultibodyPlant) -> list[str]:
    """Remove every joint's position limits (before ``Finalize``); the names of the joints that had finite ones.

    Joint limits are read and reported, never part of xval's dynamics.  A
    discrete plant enforces them (SAP and TAMSI add limit constraints at
    ``Finalize``); a continuous plant ignores them, so only a discrete plant is
    given infinite ones.
    """
    from pydrake.multibody.tree import JointIndex

    had = []
    for k in range(plant.num_joints()):
        j = plant.get_joint(JointIndex(k))
        n = j.num_positions()
        if n == 0 or j.type_name() not in ("revolute", "prismatic"):
            continue
        lo, hi = j.position_lower_limits(), j.position_upper_limits()
        if np.all(np.isinf(lo)) and np.all(np.isinf(hi)):
            continue
        had.append(j.name())
        j.set_position_limits(np.full(n, -np.inf), np.full(n, np.inf))
    return had


def _load_plant(
    path: str, time_step: float, gravity: np.ndarray, base_link: str, free: bool = False, strict: bool = True, rotors: Rotors | None = None
) -> MultibodyPlant:
    """Parse the URDF into a finalized plant with ``base_link`` welded to the world (``free``: left floating).

    A root body left unwelded gets Drake's default floating joint at
    ``Finalize()``: a ``QuaternionFloatingJoint`` named after the body.
    """
    plant = MultibodyPlant(time_step)
    parser = Parser(plant)
    # Without strict parsing Drake only warns about an inertia it finds invalid
    # and loads a substitute of its own (mass 2 kg read back as 1.9999999999999991
    # with another inertia): a model Drake would alter is refused instead.
    # (Loaded without it only when the file's sole errors are ignored tags; the read-back still checks every inertia.)
    if strict:
        parser.SetStrictParsing()
    try:
        parser.AddModels(path)
        base = plant.GetBodyByName(base_link) if plant.HasBodyNamed(base_link) else None
        if base is None:
            raise DescriptionError(path, f"link {base_link}", f"a root link named {base_link!r} (the description's base link)")
        # a URDF link named "world" is Drake's world body itself (its fixed joints already weld to it)
        if not free and base.index() != plant.world_body().index():
            plant.WeldFrames(plant.world_frame(), base.body_frame())
        plant.mutable_gravity_field().set_gravity_vector(gravity)
        if time_step > 0.0:
            unlimit_joints(plant)
        for name, (Ia, N) in (rotors or {}).items():
            # Drake's own term: a JointActuator's rotor inertia and gear ratio add N^2 Ia to M's diagonal
            # (and to the kinetic energy); the torque still enters as an applied generalized force
            act = plant.AddJointActuator(f"{name}_rotor", plant.GetJointByName(name))
            act.set_default_rotor_inertia(Ia)
            act.set_default_gear_ratio(N)
        plant.Finalize()
    except DescriptionError:
        raise
    except RuntimeError as exc:  # Drake's parser and Finalize() report through RuntimeError
        reason = " ".join(str(exc).split())
        raise DescriptionError(path, "(file)", f"Drake cannot load it: {reason}") from None
    return plant


def import_settings(desc: RobotDescription, time_step: float, gravity: np.ndarray, ignored_tags: list[str]) -> dict[str, Setting]:
    """The settings of :func:`load_plant` that differ from Drake's defaults, for ``desc`` on a plant of ``time_step`` s.

    ``time_step`` 0 is a continuous plant; ``ignored_tags`` are what
    :func:`load_plant` returned (strict parsing then off).
    """
    discrete = time_step > 0.0
    s: dict[str, Setting] = {
        "Parser.SetStrictParsing": {
            "value": True,
            "default": False,
            "why": "by default Drake warns about an invalid inertia and loads a substitute; such a model is refused instead",
        },
    }
    if ignored_tags:
        s["Parser.SetStrictParsing"] = {
            "value": False,
            "default": False,
            "why": "strict parsing refused only what Drake ignores and the dynamics do not use (" + "; ".join(ignored_tags) + "); the read-back checks every inertia",
        }
    if not desc.floating:
        s["WeldFrames(world, base)"] = {
            "value": True,
            "default": False,
            "why": "an unwelded root link is a free (quaternion floating) body: the arm would fall",
        }
    s["time_step"] = {
        "value": time_step,
        "default": _DEFAULT_TIME_STEP,
        "why": "the discrete plant steps at the engine step" if discrete else "a continuous plant, advanced by the Simulator's integrator",
    }
    if tuple(gravity) != _DEFAULT_GRAVITY:
        s["gravity"] = {"value": gravity.tolist(), "default": list(_DEFAULT_GRAVITY), "why": "from the description"}
    limited = [j.name for j in desc.joints if any(b is not None for b in j.limits)]
    if discrete and limited:
        # unlimit_joints: a discrete plant enforces position limits (a continuous one ignores them)
        s["joint_position_limits"] = {
            "value": "(-inf, inf) on " + ", ".join(limited),
            "default": "the URDF's <limit lower upper>, enforced by the discrete plant's limit constraints",
            "why": "joint limits are read and reported, not part of xval's dynamics",
        }
    return s
