"""Physics-engine adapters (MuJoCo, DART, Bullet) behind one :class:`Engine` protocol.

Importing this package never imports an engine: :func:`open_engine` imports
the adapter on demand and turns a failed import into
:class:`~symbolic.errors.EngineUnavailable` carrying the install command.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from harness.engines.base import BodyInertial, Engine, Setting
from harness.engines.output_capture import quiet_known_notices
from symbolic.description import RobotDescription
from symbolic.errors import EngineUnavailable

ENGINES: tuple[str, ...] = ("mujoco", "dart", "bullet")

#: engine name -> (Python module of the engine, adapter module, adapter class, install command)
_ADAPTERS: dict[str, tuple[str, str, str, str]] = {
    "mujoco": ("mujoco", "harness.engines.mujoco", "MujocoEngine", "pip install mujoco"),
    "dart": ("dartpy", "harness.engines.dart", "DartEngine", "pip install dartpy"),
    "bullet": ("pybullet", "harness.engines.bullet", "BulletEngine", "pip install pybullet"),
}

__all__ = ["ENGINES", "BodyInertial", "Engine", "Setting", "available_engines", "default_model_path", "open_engine"]


def _adapter_class(name: str) -> type:
    if name not in _ADAPTERS:
        raise ValueError(f"unknown engine {name!r}; expected one of {', '.join(ENGINES)}")
    lib, module, cls, install = _ADAPTERS[name]
    try:
        with quiet_known_notices():
            importlib.import_module(lib)
    except Exception as exc:  # ImportError, or a broken binary raising OSError etc.
        raise EngineUnavailable(name, f"import {lib} failed: {type(exc).__name__}: {exc}", install) from exc
    return getattr(importlib.import_module(module), cls)


def open_engine(
    name: str,
    desc: RobotDescription,
    *,
    timestep: float,
    integrator: str | None = None,
    model_path: str | Path | None = None,
) -> Engine:
    """Load a description's model in one engine.

    Parameters
    ----------
    name : str
        One of :data:`ENGINES`.
    desc : RobotDescription
        The robot; joints are matched to the model file by name.
    timestep : float
        Engine step, s.
    integrator : str, optional
        Engine-specific integrator name; None for the adapter's default.
    model_path : str or Path, optional
        The MJCF (MuJoCo) or URDF (DART, Bullet) file; default the committed
        ``mjcf/<robot>/<robot>.xml`` or ``urdf/<robot>/<robot>.urdf``.

    Raises
    ------
    EngineUnavailable
        When the engine cannot be imported.
    DescriptionError
        When the model file lacks a description joint or has an unknown joint type.
    """
    cls = _adapter_class(name)
    return cls(desc, timestep=timestep, integrator=integrator, model_path=model_path)  # type: ignore[no-any-return]


def available_engines() -> tuple[str, ...]:
    """The engines of :data:`ENGINES` whose Python module imports on this machine."""
    out = []
    for name in ENGINES:
        try:
            _adapter_class(name)
        except EngineUnavailable:
            continue
        out.append(name)
    return tuple(out)


def default_model_path(engine: str, desc: RobotDescription) -> Path:
    """The committed model file an engine loads for a description."""
    from harness.export import model_paths

    mjcf, urdf = model_paths(desc.name)
    return mjcf if engine == "mujoco" else urdf
