"""Compact, repr-exact JSON for MCAP messages, and MCAP log times.

Messages are plain dicts encoded by one compact C ``json`` encoder.  For the
high-volume topics a message's dict is encoded once per simulator into a
``str.format`` template (:func:`template`), whose float fields are written by
``repr``: byte-identical to ``json.dumps`` for finite floats, several times faster.
Non-finite numbers never reach the JSON: :func:`rows` turns them into ``None``.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

__all__ = ["ENCODE", "Slot", "log_time_ns", "rows", "stamp", "template"]

#: One reusable C-accelerated encoder: compact, repr-exact floats, refuses NaN/inf.
ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":"), check_circular=False).encode


class Slot(str):
    """Placeholder for field ``i`` of a :func:`template`."""

    def __new__(cls, i: int) -> "Slot":
        return super().__new__(cls, f"\x01{i}\x02")


def template(obj: Any) -> str:
    """``str.format`` template of ``obj``'s compact JSON with each :class:`Slot` as a field.

    Field 0 takes preformatted JSON text (``{0}``); the others take floats, written
    ``{i!r}``: ``repr`` is exactly what :mod:`json` writes for a finite float.
    """
    text = ENCODE(obj).replace("{", "{{").replace("}", "}}")
    text = re.sub(r'"\\u0001(\d+)\\u0002"', lambda m: "{0}" if m[1] == "0" else "{%s!r}" % m[1], text)
    if "\\u0001" in text:
        raise AssertionError("unfilled template slot")
    return text


def log_time_ns(t: float) -> int:
    """MCAP log time, integer ns, of a simulation time ``t`` in s: ``round(t * 1e9)``."""
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"simulation time {t!r} s cannot be an MCAP log time (needs finite t >= 0)")
    return round(t * 1e9)


def stamp(ns: int) -> dict[str, int]:
    """Foxglove ``Timestamp`` of a log time in ns."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def rows(a: np.ndarray) -> list:
    """``a.tolist()`` (1-D or 2-D) with every non-finite entry replaced by ``None``."""
    lst = a.tolist()
    if a.size and not np.isfinite(a).all():
        if a.ndim == 1:
            return [v if math.isfinite(v) else None for v in lst]
        return [[v if math.isfinite(v) else None for v in row] for row in lst]
    return lst
