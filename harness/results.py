"""Plain data produced by a closed-loop or passive run.

All arrays are numpy float64.  States are ``x = [q, qd]`` with joint
positions in rad (m for prismatic joints) and velocities in rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Trajectory:
    """Samples of one simulator's run at the control instants.

    Attributes
    ----------
    t : numpy.ndarray, shape (K+1,)
        Control instants, s.
    x : numpy.ndarray, shape (K+1, 2n)
        State at each instant.
    u : numpy.ndarray, shape (K+1, n)
        Generalized force applied from ``t[k]`` to ``t[k+1]`` (N m); the last
        row repeats the last command.
    H : numpy.ndarray, shape (K+1,)
        Symbolic energy ``T + U`` evaluated on this simulator's states, J.
    engine_energy : numpy.ndarray or None, shape (K+1, 2)
        The engine's own kinetic and potential energy, J, where it has one.
    fine_t, fine_x : numpy.ndarray or None
        Optional samples at every engine step.
    dissipated : numpy.ndarray or None, shape (K+1,)
        Work the joint friction dissipated over the interval ending at ``t[k]`` (0 at k = 0), J,
        integrated beside the run's own integration
        (:func:`xval.harness.reference_dissipation.reference_dissipation`); None: the energy
        balance estimates it from the samples (:mod:`xval.harness.metrics_dissipation`).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    H: np.ndarray
    engine_energy: np.ndarray | None = None
    fine_t: np.ndarray | None = None
    fine_x: np.ndarray | None = None
    dissipated: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.x.shape[1] // 2

    @property
    def q(self) -> np.ndarray:
        """Joint positions, shape (K+1, n)."""
        return self.x[:, : self.n]

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities, shape (K+1, n)."""
        return self.x[:, self.n :]


@dataclass
class RunResult:
    """One simulator's run of one scenario.

    Attributes
    ----------
    simulator : str
        ``reference``, ``mujoco``, ``dart``, ``bullet`` or ``lockstep-<engine>``.
    scenario : str
        Scenario name, e.g. ``lq``.
    status : str
        ``ok``, ``diverged``, ``unavailable`` or ``failed``.
    reason : str
        Why the status is not ``ok`` (empty when it is).
    trajectory : Trajectory or None
        The samples; for a diverged run, up to the divergence.
    wall_s : float
        Wall-clock time of the run, s.
    n_steps : int
        Engine (or integrator) steps taken.
    info : dict
        The engine's ``info()``: name, version, integrator, time step, settings.
    diverged_at : float or None
        Time of divergence, s.
    """

    simulator: str
    scenario: str
    status: str
    reason: str = ""
    trajectory: Trajectory | None = None
    wall_s: float = 0.0
    n_steps: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    diverged_at: float | None = None
