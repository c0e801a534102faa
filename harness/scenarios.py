"""Scenarios: initial state, duration and control mode of a run (``scenarios.toml``)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from symbolic.errors import DescriptionError

SCENARIO_FILE = Path(__file__).resolve().parent / "scenarios.toml"
_KEYS = {"description", "duration", "x0_offset", "controller"}


@dataclass(frozen=True)
class Scenario:
    """One scenario.

    Attributes
    ----------
    name : str
        Scenario name (``lq``, ``passive`` ...).
    description : str
        What it is for.
    duration : float
        Simulated time, s.
    x0_offset : numpy.ndarray
        Initial state relative to the operating point, shape (2n,).
    controller : str
        ``"lq"`` or ``"none"``.
    """

    name: str
    description: str
    duration: float
    x0_offset: np.ndarray
    controller: str

    def x0(self, op: np.ndarray) -> np.ndarray:
        """Initial state ``op + x0_offset``."""
        if self.x0_offset.size != op.size:
            raise DescriptionError(
                str(SCENARIO_FILE), f"{self.name}.x0_offset", f"expected {op.size} entries for this robot, got {self.x0_offset.size}"
            )
        return op + self.x0_offset

    def with_duration(self, duration: float) -> "Scenario":
        """The same scenario with another duration."""
        return Scenario(self.name, self.description, float(duration), self.x0_offset, self.controller)


def load_scenarios(path: str | Path = SCENARIO_FILE) -> dict[str, Scenario]:
    """Read and check the scenario file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise DescriptionError(str(path), "(file)", f"expected a readable TOML scenario file: {exc}") from None
    out: dict[str, Scenario] = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise DescriptionError(str(path), name, "expected a table per scenario")
        unknown = set(table) - _KEYS
        if unknown:
            raise DescriptionError(str(path), f"{name}.{sorted(unknown)[0]}", f"unknown key; allowed: {', '.join(sorted(_KEYS))}")
        missing = _KEYS - set(table) - {"description"}
        if missing:
            raise DescriptionError(str(path), f"{name}.{sorted(missing)[0]}", "missing; this key is required")
        dur = table["duration"]
        if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not math.isfinite(dur) or dur <= 0:
            raise DescriptionError(str(path), f"{name}.duration", f"expected a positive number of seconds, got {dur!r}")
        off = table["x0_offset"]
        if not isinstance(off, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in off):
            raise DescriptionError(str(path), f"{name}.x0_offset", "expected an array of finite numbers [q..., qd...]")
        if table["controller"] not in ("lq", "none"):
            raise DescriptionError(str(path), f"{name}.controller", f"expected 'lq' or 'none', got {table['controller']!r}")
        out[name] = Scenario(name, str(table.get("description", "")), float(dur), np.array(off, float), table["controller"])
    return out
