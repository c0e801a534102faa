"""The report of ``xval compare`` as dataclasses: what ``report.json`` holds.

Every field that holds a figure declares its role once, in its metadata:

* a :class:`Metric` -- compared with a baseline, in its declared direction
  (``lower`` or ``higher`` is better, or ``equal``: must not change);
* :func:`volatile` -- timing and environment: left out of determinism and
  baseline comparisons;
* :func:`info` -- a descriptive number (a count, a duration, a setting):
  recorded, never compared.

:meth:`Report.to_json` writes schema :data:`SCHEMA_VERSION`;
:meth:`Report.from_json` reads it and the schema-1 reports of earlier xval
versions (such as a committed baseline).  The JSON codec is in
:mod:`xval.harness.report_codec`.

The run's setup (robot, controller, configuration, tolerances) is in
:mod:`xval.harness.report_setup`; its classes are importable from here too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from xval.harness.engines.ledger import EngineLedger
from xval.harness.report_codec import decode, encode, parse_json
from xval.harness.report_fields import STATUS_RANK, Metric, higher, info, lower, volatile
from xval.harness.report_setup import BaseParameter, Config, Controller, ReferenceConfig, Robot, ScenarioConfig, Tolerances

__all__ = [
    "SCHEMA_VERSION",
    "BaseParameter",
    "BodyReadBack",
    "Config",
    "Controller",
    "EnergyBalance",
    "Environment",
    "Metric",
    "ModelEnergy",
    "PaperRelation",
    "ReferenceConfig",
    "Report",
    "Robot",
    "ScenarioConfig",
    "ScenarioMetrics",
    "Setting",
    "SimulatorEntry",
    "StaticCheck",
    "StaticEngine",
    "Tolerances",
    "TrajectoryErrors",
    "Verdict",
    "static_check_from_dict",
]

SCHEMA_VERSION = 2


# --------------------------------------------------------------------------- per-scenario metrics


@dataclass
class TrajectoryErrors:
    """Errors against the reference on the common control instants (rad, rad/s)."""

    max_abs_error_rad: float | None = lower()
    max_abs_error_rad_s: float | None = lower()
    q_max: list[float | None] = lower(factory=list)
    q_rms: list[float | None] = lower(factory=list)
    qd_max: list[float | None] = lower(factory=list)
    qd_rms: list[float | None] = lower(factory=list)
    final_q: list[float | None] = lower(factory=list)
    final_qd: list[float | None] = lower(factory=list)
    #: first instant the |q error| exceeds the tolerance, s; None: never (a later one is better)
    first_exceed_s: float | None = higher()
    tolerance_rad: float | None = info(None)
    compared_until_s: float | None = info(None)


@dataclass
class EnergyBalance:
    """The energy balance ΔH − W + W_d over the control intervals, J.

    ``W_d`` is the work the joint friction dissipated (:mod:`xval.harness.metrics_dissipation`,
    with the Coulomb law the run integrated); 0 without friction.  With Coulomb friction
    ``balance_residual_max_J`` is taken over the intervals without a Coulomb reversal, and the
    intervals with one (where the samples' interpolant misses the kink of ``q``) are reported
    apart: ``coulomb_reversal_residual_max_J`` over ``coulomb_reversal_intervals`` of them (none
    when ``W_d`` was integrated beside the run, as the reference's is).  Reports written before these fields decode them as None.
    """

    balance_residual_max_J: float | None = lower()
    balance_residual_cumulative_J: float | None = info(None)
    drift_max_J: float | None = lower()
    work_total_J: float | None = info(None)
    H0_J: float | None = info(None)
    n_intervals: int | None = info(None)
    dissipated_total_J: float | None = info(None)
    coulomb_reversal_residual_max_J: float | None = info(None)
    coulomb_reversal_intervals: int | None = info(None)


@dataclass
class ModelEnergy:
    """The engine's own T + U against the symbolic H on the same states, J."""

    engine_energy: bool = info(False)
    max_abs_J: float | None = lower()
    max_rel: float | None = lower()


@dataclass
class ScenarioMetrics:
    """One simulator in one scenario."""

    status: str = higher("ok", rank=STATUS_RANK)
    reason: str = ""
    diverged_at_s: float | None = info(None)
    wall_s: float | None = volatile(None)
    steps: int | None = info(None)
    trajectory: TrajectoryErrors | None = None
    control_effort_difference: float | None = info(None)
    control_effort: float | None = info(None)
    energy: EnergyBalance | None = None
    model_energy: ModelEnergy | None = None
    lockstep_gap_rad: float | None = lower()
    lockstep_scheme: str | None = None
    lockstep_twin: str | None = None
    final_error_from_op_rad: float | None = lower()
    duration_s: float | None = info(None)
    #: reference only: against a tenfold tighter tolerance, and against CVODES
    convergence_rad: float | None = lower()
    cvodes_gap_rad: float | None = lower()
    cvodes_wall_s: float | None = volatile(None)
    #: a "stabilize" scenario judged on its full length: did it reach the operating point; None: not judged
    stabilized: bool | None = higher()
    #: computed-torque scenarios: largest |q - q_d| over the control instants, rad or m
    tracking_error_rad: float | None = lower()
    #: a "track" scenario judged on its full length: within track_error_rad; None: not judged
    tracked: bool | None = higher()


@dataclass
class Setting:
    """One engine setting that differs from the engine's default, and why."""

    value: Any = None
    default: Any = None
    why: str = ""


@dataclass
class Verdict:
    """Does a simulator agree, and a one-line summary saying within what."""

    agrees: bool = higher(False)
    summary: str = ""


@dataclass
class SimulatorEntry:
    """One simulator (xval's reference or an engine) over all scenarios."""

    status: str = higher("ok", rank=STATUS_RANK)
    reason: str = ""
    settings: dict[str, Setting] = field(default_factory=dict)
    #: the engine's ledger (harness.engines.ledger): its drive terms, hidden defaults, what it cannot represent
    ledger: EngineLedger | None = None
    integrator: str | None = None
    timestep_s: float | None = info(None)
    version: str | None = None
    #: where the engine's model file came from: the robot's committed model, generated into the cache, or given
    model_source: str | None = None
    model_path: str | None = volatile(None)
    wall_s: float = volatile(0.0)
    scenarios: dict[str, ScenarioMetrics] = field(default_factory=dict)
    verdict: Verdict = field(default_factory=Verdict)

    def worst(self, figure: Callable[[ScenarioMetrics], float | None]) -> float | None:
        """The largest non-missing ``figure(scenario metrics)`` over the scenarios, or None."""
        vals = [v for v in (figure(m) for m in self.scenarios.values()) if v is not None and v == v]
        return max(vals) if vals else None

    @property
    def max_abs_error_rad(self) -> float | None:
        """Worst |q − q_ref| over the scenarios, rad."""
        return self.worst(lambda m: m.trajectory.max_abs_error_rad if m.trajectory else None)

    @property
    def balance_residual_max_J(self) -> float | None:
        """Worst |ΔH − W| over the scenarios, J."""
        return self.worst(lambda m: m.energy.balance_residual_max_J if m.energy else None)

    @property
    def model_energy_max_abs_J(self) -> float | None:
        """Worst |T + U − H| over the scenarios, J."""
        return self.worst(lambda m: m.model_energy.max_abs_J if m.model_energy else None)

    @property
    def lockstep_gap_rad(self) -> float | None:
        """Worst lock-step gap over the scenarios, rad."""
        return self.worst(lambda m: m.lockstep_gap_rad)


# --------------------------------------------------------------------------- static and paper checks


@dataclass
class BodyReadBack:
    """One link's inertial data read back from the engine: relative differences."""

    body: str
    mass: float | None = lower()
    com: float | None = lower()
    inertia: float | None = lower()
    expected: dict[str, Any] = field(default_factory=dict)
    got: dict[str, Any] = field(default_factory=dict)


@dataclass
class StaticEngine:
    """The static check of one engine (see :mod:`xval.harness.check`)."""

    engine: str
    available: bool = info(True)
    ok: bool | None = higher()
    verdict: str = ""
    errors: dict[str, float | None] = lower(factory=dict)
    worst_state: dict[str, int] = info(factory=dict)
    n_energy_states: int = info(0)
    bodies: list[BodyReadBack] = field(default_factory=list)
    off_terms: list[str] = field(default_factory=list)
    off_bodies: list[dict[str, Any]] = field(default_factory=list)
    model_path: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    load_output: str = ""
    time_s: float = volatile(0.0)
    reason: str = ""
    install: str = ""
    summary: str = ""
    max_error: float | None = lower()


@dataclass
class StaticCheck:
    """M, C qd, G, T, U of each engine against the symbolic model on random states."""

    description: str = ""
    robot: str = ""
    n_states: int = info(0)
    seed: int = info(0)
    tol: float = info(0.0)
    engines: dict[str, StaticEngine] = field(default_factory=dict)
    ok: bool = higher(False)
    ci: bool = info(False)
    symbolic_backend: str = ""
    notes: list[str] = field(default_factory=list)
    time_s: float = volatile(0.0)


@dataclass
class PaperRelation:
    """One base-parameter relation printed in the paper against the derived one."""

    name: str
    base: str = ""
    printed: str = ""
    derived: str | None = None
    agrees: bool = higher(False)
    difference: str = ""


# --------------------------------------------------------------------------- the report


@dataclass
class Environment:
    """Where and when the report was written."""

    host: str = ""
    platform: str = ""
    time_unix: float = info(0.0)


@dataclass(kw_only=True)
class Report:
    """Everything ``xval compare`` found, as written to ``report.json``."""

    schema_version: int = info(SCHEMA_VERSION)
    xval_version: str
    robot: Robot
    controller: Controller | None
    config: Config
    tolerances: Tolerances = field(default_factory=Tolerances)
    engines: dict[str, SimulatorEntry] = field(default_factory=dict)
    static_check: StaticCheck | None = None
    paper_check: list[PaperRelation] = field(default_factory=list)
    agrees: bool = higher(False)
    versions: dict[str, str] = field(default_factory=dict)
    environment: Environment = volatile(factory=Environment)
    timings_s: dict[str, float] = volatile(factory=dict)

    @property
    def simulators(self) -> list[str]:
        """Simulator names in run order (those of the configuration first)."""
        order = [s for s in self.config.simulators if s in self.engines]
        return order + [s for s in self.engines if s not in order]

    @property
    def scenario_names(self) -> list[str]:
        """Scenario names in run order."""
        names = list(self.config.scenarios)
        extra = sorted({s for e in self.engines.values() for s in e.scenarios if s not in names})
        return names + extra

    def to_json(self) -> str:
        """``report.json`` text (schema :data:`SCHEMA_VERSION`; non-finite floats as null)."""
        return encode(self)

    def comparable(self) -> dict[str, Any]:
        """The report as plain data without its volatile fields (equal for two identical runs)."""
        return encode(self, keep_volatile=False, as_text=False)

    @classmethod
    def from_json(cls, text: str, source: str = "report.json") -> "Report":
        """Read a report of schema 1 or 2; DescriptionError naming ``source`` and the field otherwise."""
        from xval.harness.report_upgrade import upgrade

        data = upgrade(parse_json(text, source), source, SCHEMA_VERSION)
        return decode(cls, data, source)  # type: ignore[no-any-return]


def static_check_from_dict(data: dict[str, Any], source: str = "static check") -> StaticCheck:
    """The typed static check from :meth:`xval.harness.check_result.CheckResult.to_dict`."""
    return decode(StaticCheck, data, source)  # type: ignore[no-any-return]
