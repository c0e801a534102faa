"""How a report field declares its role: a metric with a direction, volatile, or descriptive.

Used in :mod:`xval.harness.report_schema` and :mod:`xval.harness.report_setup` as field defaults, e.g.
``lockstep_gap_rad: float | None = lower()``; read by :mod:`xval.harness.baseline`
(metrics) and :mod:`xval.harness.report_codec` (volatile fields).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field
from typing import Any, Callable, Literal

Direction = Literal["lower", "higher", "equal"]

#: Status values from worst to best for a ``higher`` status metric (unlisted: worst).
STATUS_RANK: tuple[str, ...] = ("ok",)


@dataclass(frozen=True)
class Metric:
    """How a baseline compares a figure.

    Attributes
    ----------
    direction : {"lower", "higher", "equal"}
        ``lower``: a larger new value (beyond the baseline tolerance) regresses;
        ``higher``: a smaller one does (``True`` > ``False``); ``equal``: any change does.
    rank : tuple of str
        For a categorical ``higher`` figure: its values from worse to better; a
        value not listed ranks below all listed ones.
    """

    direction: Direction
    rank: tuple[str, ...] = ()


def _field(meta: dict[str, Any], default: Any = MISSING, factory: Callable[[], Any] | Any = MISSING) -> Any:
    if factory is not MISSING:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def lower(default: Any = None, factory: Any = MISSING) -> Any:
    """A figure where lower is better (errors, gaps, residuals, drifts)."""
    return _field({"metric": Metric("lower")}, default, factory)


def higher(default: Any = None, rank: tuple[str, ...] = ()) -> Any:
    """A figure where higher is better (agreement flags, a later first exceedance)."""
    return _field({"metric": Metric("higher", rank)}, default)


def must_equal(default: Any = MISSING) -> Any:
    """A figure that must not change (the model's structure)."""
    return _field({"metric": Metric("equal")}, default)


def volatile(default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A timing or environment field: never compared."""
    return _field({"volatile": True}, default, factory)


def info(default: Any = MISSING, factory: Any = MISSING) -> Any:
    """A descriptive number: recorded, never compared."""
    return _field({"info": True}, default, factory)
