"""Helpers for the engine tests: skip-or-fail on a missing engine, capture C-level output."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from xval.harness.engines import _adapter_class
from xval.symbolic.description import RobotDescription, load_description
from xval.harness.errors import EngineUnavailable
REPO = Path(__file__).resolve().parents[1]
DESCRIPTION = REPO / "symbolic" / "robots" / "scara_pendulum.toml"


def require_engine(name: str) -> None:
    """Skip the test when engine ``name`` cannot be imported; fail instead when ``CI=true``."""
    try:
        _adapter_class(name)
    except EngineUnavailable as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"engine {name} is required on CI: {exc}")
        pytest.skip(str(exc))


def pendulum() -> RobotDescription:
    """The committed SCARA-pendulum description."""
    return load_description(DESCRIPTION)


from xval.harness.engines.output_capture import Captured, capture_fds  # noqa: E402,F401  (re-exported for the tests)


def urdf_with_friction(desc: RobotDescription, path: Path) -> Path:
    """Export ``desc`` to the URDF ``path``, with each joint's viscous friction as ``<dynamics damping>``.

    The exporter writes damping 0 whatever the description says (see the
    friction issue); the engine tests that check viscous terms need it in.
    """
    import xml.etree.ElementTree as ET

    import numpy as np

    from xval.harness.export import write_urdf

    path.write_text(write_urdf(desc))
    V = desc.friction_values()
    if np.any(V != 0.0):
        names = [j.name for j in desc.joints]
        tree = ET.parse(path)
        for joint in tree.getroot().iter("joint"):
            joint.find("dynamics").set("damping", repr(float(V[names.index(joint.get("name"))])))
        tree.write(path)
    return path
