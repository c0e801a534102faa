"""One engine's static check in a worker process: loaded, queried at the check's states, judged.

:func:`check_engine` runs :func:`check_engine_here` in a worker
(:mod:`xval.harness.isolation`): an engine that crashes, aborts or hangs in its
native code is this engine's ``failed`` entry, and the other engines are
still checked.  An engine that cannot be imported is ``unavailable`` with its
install command; one that cannot load xval's own model file fails alone, with
its reason.  The figures and the verdict: :mod:`xval.harness.check_verdict`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from xval.harness.check_result import EngineCheck
from xval.harness.check_verdict import body_checks, term_figures, verdict
from xval.harness.engines import open_engine
from xval.harness.engines.output_capture import capture_fds
from xval.harness.errors import EngineUnavailable
from xval.harness.isolation import EngineFailed, heartbeat, preload_engine, run_isolated
from xval.symbolic.description import RobotDescription
from xval.symbolic.errors import CacheError, CacheUnwritable, XvalError

_QUERY_TIMESTEP = 1.0e-3  # s; the static queries do not depend on it


def check_engine(
    name: str,
    desc: RobotDescription,
    model_path: Path | None,
    Q: np.ndarray,
    QD: np.ndarray,
    ref: dict[str, np.ndarray],
    tol: float,
    n_energy: int,
) -> EngineCheck:
    """One engine's check in a worker process; a crash, abort or hang there is this engine's ``failed`` entry."""
    t0 = time.perf_counter()
    preload_engine(name)  # imported once here, inherited by the worker
    try:
        return run_isolated(check_engine_here, name, desc, model_path, Q, QD, ref, tol, n_energy)
    except EngineFailed as exc:
        return EngineCheck(
            engine=name,
            available=True,
            ok=False,
            verdict=f"failed: {exc.reason}",
            reason=exc.reason,
            failed=True,
            model_path=str(model_path) if model_path is not None else "",
            time_s=time.perf_counter() - t0,
        )


def check_engine_here(
    name: str,
    desc: RobotDescription,
    model_path: Path | None,
    Q: np.ndarray,
    QD: np.ndarray,
    ref: dict[str, np.ndarray],
    tol: float,
    n_energy: int,
) -> EngineCheck:
    """:func:`check_engine` in this process."""
    t0 = time.perf_counter()
    try:
        with capture_fds() as printed:
            try:
                eng = open_engine(name, desc, timestep=_QUERY_TIMESTEP, model_path=model_path)
            except (EngineUnavailable, CacheError, CacheUnwritable):
                raise
            except Exception as exc:  # e.g. pybullet.error "Cannot load URDF file.", a Drake parser refusal
                if isinstance(exc, XvalError) and model_path is not None:
                    raise  # the file the user named (--urdf/--mjcf) does not fit ROBOT (a joint it lacks, ...): bad input, exit 2
                # xval's reader accepted the robot and the model file is xval's (its export, or its copy of
                # ROBOT's own file), so an engine that cannot load it fails on its own, with its reason
                # (MuJoCo refusing an inertia at exactly A + B = C, Drake a mimic on a 0-DOF joint, ...).
                where = str(model_path) if model_path is not None else f"{name} default model"
                text = str(exc).strip()
                reason = f"{name} cannot load {where}: {type(exc).__name__}: {text.splitlines()[0] if text else ''}"
                return EngineCheck(engine=name, available=True, ok=False, verdict=f"failed: {reason}", reason=reason,
                                   failed=True, model_path=where, time_s=time.perf_counter() - t0)
    except EngineUnavailable as exc:
        return EngineCheck(
            engine=name,
            available=False,
            ok=None,
            verdict=f"unavailable: {exc.reason}",
            reason=exc.reason,
            install=exc.install,
            time_s=time.perf_counter() - t0,
        )
    try:
        K, n = Q.shape
        M = np.empty((K, n, n))
        F = np.empty((K, n))
        G = np.empty((K, n))
        E = np.empty((n_energy, 2))
        zero = np.zeros(n)
        for k in range(K):
            q = Q[k]
            M[k] = eng.mass_matrix(q)
            F[k] = eng.bias(q, QD[k])
            G[k] = eng.bias(q, zero)
            if k < n_energy:
                E[k] = eng.energy(q, QD[k])
            heartbeat()
        inertials = eng.body_inertials()
        info = eng.info()
    finally:
        eng.close()

    errors, worst = term_figures(M, F, G, E, ref)
    bodies, off_bodies = body_checks(desc, inertials, tol)
    ok, off_terms, verdict_text = verdict(name, errors, off_bodies, tol)
    return EngineCheck(
        engine=name,
        available=True,
        ok=ok,
        verdict=verdict_text,
        errors=errors,
        worst_state=worst,
        n_energy_states=n_energy,
        bodies=bodies,
        off_terms=off_terms,
        off_bodies=off_bodies,
        model_path=str(info.get("model_path", model_path or "")),
        info=info,
        load_output=printed.text,
        time_s=time.perf_counter() - t0,
    )
