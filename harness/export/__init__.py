"""Exporters from a robot description to engine model files (MJCF, URDF).

``python -m xval.harness.export DESCRIPTION.toml`` writes
``mjcf/<name>/<name>.xml`` and ``urdf/<name>/<name>.urdf``.
"""

from __future__ import annotations

from pathlib import Path

from xval.harness.export._format import REPO_ROOT
from xval.harness.export.mjcf import write_mjcf
from xval.harness.export.urdf import write_urdf

__all__ = ["REPO_ROOT", "model_paths", "write_mjcf", "write_urdf"]


def model_paths(name: str, root: Path = REPO_ROOT) -> tuple[Path, Path]:
    """The MJCF and URDF paths of robot ``name`` under ``root`` (default the repository)."""
    return root / "mjcf" / name / f"{name}.xml", root / "urdf" / name / f"{name}.urdf"
