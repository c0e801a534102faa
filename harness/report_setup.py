"""The report's record of how a run was set up: the robot and its model, the controller, the configuration, the tolerances.

Part of the schema of ``report.json`` (:mod:`xval.harness.report_schema`,
which re-exports every name here); fields declare their roles as there
(:mod:`xval.harness.report_fields`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from xval.harness.report_fields import info, must_equal


@dataclass
class BaseParameter:
    """One base parameter: its name, symbolic expression and value (SI)."""

    name: str
    expression: str
    value: float | None = info(None)


@dataclass
class Robot:
    """The robot description and the model derived from it."""

    name: str
    description: str
    description_hash: str
    model_key: str
    n: int = must_equal()
    base_parameters: list[BaseParameter] = field(default_factory=list)
    n_base: int = must_equal(0)
    n_base_inertial: int = must_equal(0)
    backend: str = ""


@dataclass
class Controller:
    """The discrete LQ controller (``ctrl.json``); matrices as nested lists, SI."""

    designed_with: str
    kind: str
    F: list[list[float]] = info(factory=list)
    dt: float = info(0.0)
    op: list[float] = info(factory=list)
    Q: list[float] = info(factory=list)
    R: list[float] = info(factory=list)
    actuated: list[int] = info(factory=list)
    model_key: str = ""
    closed_loop_poles: list[list[float]] = info(factory=list)
    max_pole_modulus: float | None = info(None)
    Phi: list[list[float]] = info(factory=list)
    Gamma: list[list[float]] = info(factory=list)
    P: list[list[float]] = info(factory=list)
    #: holding torque at the op, u = u_op + F (x - op); zero on unactuated joints (N m or N)
    u_op: list[float] = info(factory=list)
    #: where Q and R came from: the bundle, or Bryson's rule
    weights_from: str = ""


@dataclass
class ScenarioConfig:
    """One scenario as run.

    Attributes
    ----------
    duration_s : float
        Simulated time of this run, s (``--duration`` may override the file's).
    declared_duration_s : float or None
        The duration the scenario file declares, s; a scenario's expectation is
        judged only on a run of at least that length.
    expect : str
        What the scenario should show: ``"stabilize"`` (the closed loop reaches
        the operating point), ``"conserve-energy"`` (no input: H stays constant),
        ``"track"`` (computed torque follows its trajectory) or ``""`` (nothing judged).
    amplitude, frequency_hz : list of float
        A computed-torque scenario's trajectory ``q_op + a (1 - cos(2 pi f t))``
        (rad or m, Hz); empty otherwise.
    """

    description: str
    duration_s: float = info()
    x0_offset: list[float] = info(factory=list)
    controller: str = "none"
    expect: str = ""
    declared_duration_s: float | None = info(None)
    amplitude: list[float] = info(factory=list)
    frequency_hz: list[float] = info(factory=list)


@dataclass
class ReferenceConfig:
    """xval's reference integrator and its tolerances."""

    integrator: str
    rtol: float = info()
    atol: float = info()


@dataclass
class Config:
    """How the run was set up: control period, engine step, scenarios, simulators."""

    dt_s: float = info()
    substeps: int = info()
    engine_timestep_s: float = info()
    #: integrators asked for, by engine (an engine not named runs its default)
    integrators: dict[str, str] = field(default_factory=dict)
    scenarios: dict[str, ScenarioConfig] = field(default_factory=dict)
    simulators: list[str] = field(default_factory=list)
    reference: ReferenceConfig | None = None


@dataclass(frozen=True)
class Tolerances:
    """Declared tolerances of the verdict (SI).

    An engine agrees when its lock-step gap and its own energy are within
    these; trajectory errors against the reference are integration error, are
    reported, and are guarded by the baseline comparison.
    """

    lockstep_gap_rad: float = info(1e-8)
    engine_energy_J: float = info(1e-9)
    reference_convergence_rad: float = info(1e-9)
    reference_vs_cvodes_rad: float = info(1e-8)
    reference_balance_residual_J: float = info(1e-9)
    #: largest |x - op| at the end of a full-length "stabilize" scenario
    stabilize_final_error_rad: float = info(1e-3)
    trajectory_exceed_rad: float = info(1e-3)
    #: largest |q - q_d| over a full-length "track" scenario (computed torque), rad or m
    track_error_rad: float = info(1e-2)
