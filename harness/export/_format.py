"""Number and path formatting shared by the exporters (deterministic text)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from xval.symbolic.description import RobotDescription

#: The repository root (the folder holding ``harness/``).
REPO_ROOT = Path(__file__).resolve().parents[2]


def num(x: float) -> str:
    """``repr`` of a float, with ``-0.0`` written as ``0.0`` (round-trips exactly)."""
    return repr(float(x) + 0.0)


def nums(xs: Iterable[float]) -> str:
    """Space-separated :func:`num` of each value."""
    return " ".join(num(x) for x in xs)


def source_name(desc: RobotDescription) -> str:
    """The description's path relative to the repository root, else its file name.

    Independent of the working directory, so regenerating gives identical bytes.
    """
    p = Path(desc.path).resolve()
    try:
        return p.relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return p.name
