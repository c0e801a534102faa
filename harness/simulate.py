"""Closed-loop and passive runs of every simulator on one time grid.

Every simulator is driven the same way: at each control instant
``t_k = k dt`` the controller reads the simulator's own state, its command
is held constant until ``t_{k+1}`` (zero-order hold, the seed's
``Ode45HybridAuto``), and the simulator advances by ``dt``.  Only the
advance differs:

* ``reference`` — the symbolic model integrated by Dormand–Prince 5(4) with
  error control (scipy's ``ode('dopri5')``, Hairer's DOPRI5), restarted at
  every control instant because the input jumps there, and ``cvodes`` — the
  same model through CasADi's CVODES (cross-check only): both in
  :mod:`xval.harness.reference_runs`;
* ``mujoco``, ``dart``, ``bullet`` — the engine stepping ``substeps`` times at
  ``dt / substeps`` with its own integrator;
* ``lockstep-<engine>`` — the symbolic model advanced with that engine's own
  scheme at the engine's step, which separates model error from
  integration error (:mod:`xval.harness.lockstep`, built on
  :func:`closed_loop` here).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from xval.harness.controller import LQController
from xval.harness.defaults import DEFAULT_SUBSTEPS
from xval.harness.isolation import EngineFailed, IsolatedJob, heartbeat, isolation_enabled, preload_engine, start_isolated
from xval.harness.results import RunResult, Trajectory
from xval.harness.scenarios import Scenario
from xval.symbolic.errors import XvalError
from xval.harness.errors import EngineUnavailable
from xval.symbolic.model import CompiledModel

#: A state beyond these bounds counts as diverged (rad, rad/s).
Q_BOUND = 1.0e3
QD_BOUND = 1.0e4
#: Engine steps taken in one call between two checks of the ``--timeout``
#: budget (and two heartbeats), so that a huge ``--substeps`` cannot outrun it.
STEP_CHUNK = 1000


class BudgetExceeded(Exception):
    """Raised inside an ``advance`` when the run's wall-time budget is spent mid-interval."""


def deadline_after(timeout_s: float | None) -> float | None:
    """The ``time.perf_counter()`` at which a run that starts now has spent ``timeout_s``."""
    return None if timeout_s is None else time.perf_counter() + timeout_s


@dataclass(frozen=True)
class RunConfig:
    """How to run a simulator.

    Attributes
    ----------
    dt : float
        Control period, s.
    substeps : int
        Engine steps per control period (engine step = dt / substeps).
    integrators : mapping of str to str
        Integrator by engine name (registry names); an engine not named runs
        its default.
    timeout_s : float or None
        Wall-clock budget per run.
    engine_steps : bool
        Also record the state at every engine step.
    """

    dt: float
    substeps: int = DEFAULT_SUBSTEPS
    integrators: Mapping[str, str] = field(default_factory=dict)
    timeout_s: float | None = None
    engine_steps: bool = False


def command_fn(controller: LQController | None, scenario: Scenario, model: CompiledModel) -> Callable[[float, np.ndarray], np.ndarray]:
    """The scenario's law as ``command(t, x)``: zero torque, the LQ law, or computed torque (time-dependent)."""
    if scenario.controller == "computed-torque":
        from xval.harness.computed_torque import computed_torque

        if scenario.trajectory is None:
            raise ValueError(f"scenario {scenario.name}: computed torque needs a trajectory")
        return computed_torque(model, scenario.trajectory)
    if scenario.controller == "none" or controller is None:
        zero = np.zeros(model.n)
        return lambda t, x: zero.copy()
    return lambda t, x: controller.command(x)


def timeout_reason(timeout_s: float | None) -> str:
    """The reason of a ``failed`` run that ran out of its wall-time budget (see :func:`timed_out`)."""
    return f"timeout: exceeded {timeout_s:g} s of wall time"


def timed_out(status: str, reason: str) -> bool:
    """Whether a run ended because its budget ran out (:func:`closed_loop`'s ``failed`` with :func:`timeout_reason`)."""
    return status == "failed" and reason.startswith("timeout:")


def closed_loop(
    scenario: Scenario,
    x0: np.ndarray,
    dt: float,
    command: Callable[[float, np.ndarray], np.ndarray],
    advance: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
    timeout_s: float | None,
) -> tuple[Trajectory, str, str, float | None, float]:
    """Run the zero-order-hold loop; returns (trajectory, status, reason, diverged_at, wall)."""
    K = int(round(scenario.duration / dt))
    n = x0.size // 2
    t = np.arange(K + 1) * dt
    X = np.full((K + 1, 2 * n), np.nan)
    U = np.zeros((K + 1, n))
    X[0] = x0
    status, reason, diverged_at = "ok", "", None
    start = time.perf_counter()
    x = x0.copy()
    k_done = K
    for k in range(K):
        u = command(float(t[k]), x)
        U[k] = u
        try:
            x = np.asarray(advance(t[k], x, u), dtype=float)
        except XvalError:
            raise
        except BudgetExceeded:  # the budget ran out inside one control interval
            status, reason, diverged_at = "failed", timeout_reason(timeout_s), float(t[k])
            k_done = k
            break
        except Exception as exc:  # an engine raising mid-run: keep what we have
            status, reason, diverged_at = "failed", f"{type(exc).__name__}: {exc}", float(t[k])
            k_done = k
            break
        if not np.all(np.isfinite(x)):
            status, reason, diverged_at = "diverged", "state became NaN or inf", float(t[k + 1])
            k_done = k
            break
        if np.abs(x[:n]).max() > Q_BOUND or np.abs(x[n:]).max() > QD_BOUND:
            status, reason, diverged_at = "diverged", f"state beyond |q| <= {Q_BOUND:g} rad, |qd| <= {QD_BOUND:g} rad/s", float(t[k + 1])
            X[k + 1] = x
            k_done = k + 1
            break
        X[k + 1] = x
        heartbeat()
        if timeout_s is not None and time.perf_counter() - start > timeout_s:
            status, reason, diverged_at = "failed", timeout_reason(timeout_s), float(t[k + 1])
            k_done = k + 1
            break
    wall = time.perf_counter() - start
    if k_done < K:
        t, X, U = t[: k_done + 1], X[: k_done + 1], U[: k_done + 1]
    if len(U) > 1:
        U[-1] = U[-2]
    traj = Trajectory(t=t, x=X, u=U, H=np.zeros(len(t)))
    return traj, status, reason, diverged_at, wall


def finish_trajectory(model: CompiledModel, traj: Trajectory) -> Trajectory:
    """Fill ``traj.H`` with the model's total energy (J) at every finite state (NaN elsewhere); returns ``traj``."""
    n = model.n
    good = np.all(np.isfinite(traj.x), axis=1)
    H = np.full(len(traj.t), np.nan)
    if good.any():
        H[good] = model.energies(traj.x[good, :n], traj.x[good, n:])[:, 2]
    traj.H = H
    return traj


# --------------------------------------------------------------------------- reference


# --------------------------------------------------------------------------- engines


def run_engine(
    engine_name: str,
    desc,
    model: CompiledModel,
    controller: LQController | None,
    scenario: Scenario,
    cfg: RunConfig,
    *,
    model_path: str | None = None,
    isolate: bool = True,
) -> RunResult:
    """One physics engine through its adapter, stepping ``substeps`` per control period.

    With ``isolate`` (the default) the engine is loaded and run in a forked
    worker (:mod:`xval.harness.isolation`): a crash, an abort or a hang in its
    native code, or a run past ``cfg.timeout_s`` (killed within
    ``GRACE_S`` of it), comes back as a ``failed`` run with its reason and
    no trajectory.  ``isolate=False`` runs it in this process.
    """
    return start_engine(engine_name, desc, model, controller, scenario, cfg, model_path=model_path, isolate=isolate).result()


class PendingRun:
    """An engine run started by :func:`start_engine`; :meth:`result` waits for its :class:`RunResult`."""

    def __init__(self, engine_name: str, scenario: str, job: IsolatedJob | None, inline: Callable[[], RunResult] | None) -> None:
        self.engine_name, self.scenario, self._job, self._inline = engine_name, scenario, job, inline

    def cancel(self) -> None:
        """Stop the worker if it is still running."""
        if self._job is not None:
            self._job.cancel()

    def result(self) -> RunResult:
        """The run (a worker's crash, abort, hang or timeout is a ``failed`` run with its reason)."""
        if self._inline is not None:
            return self._inline()
        assert self._job is not None
        try:
            return self._job.result()  # type: ignore[no-any-return]
        except EngineFailed as exc:
            return RunResult(self.engine_name, self.scenario, "failed", exc.reason, wall_s=exc.failure.wall_s)


def start_engine(
    engine_name: str,
    desc,
    model: CompiledModel,
    controller: LQController | None,
    scenario: Scenario,
    cfg: RunConfig,
    *,
    model_path: str | None = None,
    isolate: bool = True,
) -> PendingRun:
    """Start :func:`run_engine` in its worker and return at once, so that several engines run side by side.

    The results do not depend on how many run at once or in which order they
    are collected; only wall times do.
    """
    if not (isolate and isolation_enabled()):
        return PendingRun(engine_name, scenario.name, None, lambda: _engine_run(engine_name, desc, model, controller, scenario, cfg, model_path))
    preload_engine(engine_name)  # imported once here, inherited by every worker
    job = start_isolated(_engine_run, engine_name, desc, model, controller, scenario, cfg, model_path, timeout_s=cfg.timeout_s)
    return PendingRun(engine_name, scenario.name, job, None)


def _engine_run(
    engine_name: str,
    desc,
    model: CompiledModel,
    controller: LQController | None,
    scenario: Scenario,
    cfg: RunConfig,
    model_path: str | None,
) -> RunResult:
    """:func:`run_engine` in this process."""
    from xval.harness.engines import open_engine

    h = cfg.dt / cfg.substeps
    try:
        engine = open_engine(engine_name, desc, timestep=h, integrator=cfg.integrators.get(engine_name), model_path=model_path)
    except EngineUnavailable as exc:
        return RunResult(engine_name, scenario.name, "unavailable", str(exc))
    except XvalError:
        raise
    except Exception as exc:  # the engine cannot load the model: that engine's failure
        return RunResult(engine_name, scenario.name, "failed", f"raised {type(exc).__name__} while loading the model: {exc}")
    n = model.n
    command = command_fn(controller, scenario, model)
    x0 = scenario.x0(model.op)
    engine.reset(x0[:n], x0[n:])
    fine_t: list[float] = []
    fine_x: list[np.ndarray] = []
    deadline: list[float | None] = [None]

    def check_budget() -> None:
        heartbeat()
        if deadline[0] is not None and time.perf_counter() > deadline[0]:
            raise BudgetExceeded

    def advance(t0: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        engine.apply(u)
        if cfg.engine_steps:
            for s in range(cfg.substeps):
                engine.step(1)
                q, qd = engine.state()
                fine_t.append(t0 + (s + 1) * h)
                fine_x.append(np.concatenate([q, qd]))
                if (s + 1) % STEP_CHUNK == 0 and s + 1 < cfg.substeps:
                    check_budget()
            return fine_x[-1]
        # in chunks: every adapter's step(n) is n single steps, so this is
        # the same run, with the budget checked in between
        left = cfg.substeps
        while left > STEP_CHUNK:
            engine.step(STEP_CHUNK)
            left -= STEP_CHUNK
            check_budget()
        engine.step(left)
        q, qd = engine.state()
        return np.concatenate([q, qd])

    try:
        deadline[0] = deadline_after(cfg.timeout_s)
        traj, status, reason, t_div, wall = closed_loop(scenario, x0, cfg.dt, command, advance, cfg.timeout_s)
        info = engine.info()
        if status == "ok" or np.isfinite(traj.x).all():
            E = np.array([engine.energy(x[:n], x[n:]) for x in traj.x])
            traj.engine_energy = E
    finally:
        engine.close()
    if cfg.engine_steps and fine_t:
        traj.fine_t = np.array(fine_t)
        traj.fine_x = np.array(fine_x)
    return RunResult(engine_name, scenario.name, status, reason, finish_trajectory(model, traj), wall, (len(traj.t) - 1) * cfg.substeps, info, t_div)


def max_gap(a: RunResult, b: RunResult) -> float:
    """Largest state difference between two runs on their common instants (rad, rad/s)."""
    if a.trajectory is None or b.trajectory is None:
        return math.nan
    k = min(len(a.trajectory.t), len(b.trajectory.t))
    d = np.abs(a.trajectory.x[:k] - b.trajectory.x[:k])
    return float(np.nanmax(d)) if d.size else math.nan
