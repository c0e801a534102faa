"""The sweep's grid: its cells, built from the engine registry.

A *cell* is one engine running one of its integrators at one step size on
one scenario.  Every engine of the registry takes part with each integrator
that has a fixed step (a nominal ``order``); an error-controlled integrator
(``order`` None) has no step to sweep and is left out.  Nothing here names an
engine: the registry says what exists.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from xval.harness.engines.registry import ENGINES, EngineSpec, IntegratorSpec

#: Engine steps per control period swept by default (engine step h = dt / substeps).
SWEEP_SUBSTEPS: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64)


@dataclass(frozen=True)
class Cell:
    """One grid point of the sweep.

    Attributes
    ----------
    engine, integrator : str
        Registry names.
    substeps : int
        Engine steps per control period (h = dt / substeps).
    scenario : str
        A scenario of the robot's bundle.
    robot : str
        The robot's description file ("" for the default robot).
    duration : float or None
        Simulated time, s (None: the scenario's own).
    lockstep : bool
        Also run the symbolic twin with the engine's scheme.
    timeout_s : float or None
        Wall-time budget of the engine run, s.
    """

    engine: str
    integrator: str
    substeps: int
    scenario: str
    robot: str = ""
    duration: float | None = None
    lockstep: bool = True
    timeout_s: float | None = None

    @property
    def group(self) -> str:
        """``<engine>-<integrator>``: the cells one order is fitted on."""
        return f"{self.engine}-{self.integrator}"

    @property
    def key(self) -> str:
        """``<engine>-<integrator>/<scenario>/<substeps>``."""
        return f"{self.group}/{self.scenario}/{self.substeps}"

    @classmethod
    def from_job(cls, job: dict) -> Cell:
        """The cell of a job dict (its other keys, e.g. ``reference``, are ignored)."""
        return cls(**{k: job[k] for k in cls.__dataclass_fields__ if k in job})


def swept_integrators(spec: EngineSpec, names: Sequence[str] | None = None) -> tuple[IntegratorSpec, ...]:
    """An engine's integrators that have a fixed step, in registry order, restricted to ``names`` if given."""
    return tuple(i for i in spec.integrators if i.order is not None and (names is None or i.name in names))


def swept_integrator_names(registry: Sequence[EngineSpec] = ENGINES) -> tuple[str, ...]:
    """Every integrator name a sweep can run (each once, registry order)."""
    out: dict[str, None] = {}
    for spec in registry:
        out.update((i.name, None) for i in swept_integrators(spec))
    return tuple(out)


def nominal_orders(registry: Sequence[EngineSpec] = ENGINES) -> dict[str, int]:
    """``{"<engine>-<integrator>": nominal order}`` of every swept integrator."""
    return {f"{spec.name}-{i.name}": int(i.order) for spec in registry for i in swept_integrators(spec) if i.order is not None}


def default_substeps(integrator: IntegratorSpec) -> tuple[int, ...]:
    """The default grid's steps per period for one integrator: :data:`SWEEP_SUBSTEPS` up to its ``sweep_max_substeps``."""
    cap = integrator.sweep_max_substeps
    return tuple(n for n in SWEEP_SUBSTEPS if cap is None or n <= cap)


def cells(
    engines: Sequence[str],
    substeps: Sequence[int] | None,
    scenarios: Sequence[str],
    *,
    integrators: Sequence[str] | None = None,
    robot: str = "",
    duration: float | None = None,
    lockstep: bool = True,
    timeout_s: float | None = None,
    registry: Sequence[EngineSpec] = ENGINES,
) -> list[Cell]:
    """The grid in a fixed order: scenario, engine, integrator, substeps.

    Parameters
    ----------
    engines : sequence of str
        Engine names, each in ``registry`` (KeyError otherwise).
    substeps : sequence of int or None
        Engine steps per control period; None: the default grid,
        :func:`default_substeps` of each integrator.
    scenarios : sequence of str
        Scenario names of the robot's bundle.
    integrators : sequence of str, optional
        Keep only the integrators of these names (an engine with none of
        them gets no cells); default every fixed-step integrator.
    registry : sequence of EngineSpec
        Where the engines are looked up (the registry; a test may add one).
    """
    by_name = {spec.name: spec for spec in registry}
    out = []
    for s in scenarios:
        for e in engines:
            if e not in by_name:
                raise KeyError(f"unknown engine {e!r}; expected one of {', '.join(by_name)}")
            for i in swept_integrators(by_name[e], integrators):
                for n in default_substeps(i) if substeps is None else substeps:
                    out.append(Cell(e, i.name, int(n), s, str(robot), duration, lockstep, timeout_s))
    return out
