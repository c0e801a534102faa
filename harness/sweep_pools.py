"""Where sweep jobs run: in this process, a local process pool, or a Dask cluster.

Every pool maps one top-level function over a list of picklable job dicts
and returns the results in the jobs' order.  A job whose worker is lost (a
crash the job itself did not catch, an out-of-memory kill) is recorded by
:func:`crashed` with the reason; the other jobs finish.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from xval.harness.sweep_grid import Cell

Job = dict[str, Any]


def crashed(job: Job, exc: BaseException) -> Job:
    """The result recorded for a job whose worker was lost."""
    base = {k: job.get(k) for k in ("engine", "integrator", "substeps", "scenario", "index", "path") if k in job}
    if "engine" in job:
        base["key"] = Cell.from_job(job).key
    base.update(status="failed", ok=False, error=f"worker lost: {type(exc).__name__}: {exc}")
    return base


def _no_report(done: int, result: Job) -> None:
    """The default ``on_done``: report nothing."""


def map_local(fn: Callable[[Job], Job], jobs: list[Job], n_jobs: int, *, preload: Iterable[str] = (), on_done: Callable[[int, Job], None] = _no_report) -> list[Job]:
    """``fn`` over ``jobs`` in ``n_jobs`` forked worker processes (``n_jobs <= 1``: in this process).

    ``preload`` names engines imported here before the workers fork, so that
    each inherits them instead of importing them again (about a second each).
    The longest jobs (most ``substeps``) start first, which keeps every worker
    busy to the end.  ``on_done(k, result)`` is called in this process as the
    k-th job (1-based, in completion order) finishes.
    """
    if n_jobs <= 1:
        out = []
        for j in jobs:
            out.append(fn(j))
            on_done(len(out), out[-1])
        return out
    import multiprocessing as mp

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    if ctx is not None:
        from xval.harness.isolation import preload_engine

        for name in preload:
            preload_engine(name)
    results: list[Job | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx) as pool:
        order = sorted(range(len(jobs)), key=lambda i: -int(jobs[i].get("substeps") or 0))
        futs = {pool.submit(fn, jobs[i]): i for i in order}
        for f in as_completed(futs):
            i = futs[f]
            try:
                results[i] = f.result()
            except Exception as exc:  # a worker died (segfault, OOM): record, keep the rest
                results[i] = crashed(jobs[i], exc)
            on_done(sum(r is not None for r in results), results[i])  # type: ignore[arg-type]
    return results  # type: ignore[return-value]


def map_dask(fn: Callable[[Job], Job], jobs: list[Job], address: str, on_done: Callable[[int, Job], None] = _no_report) -> list[Job]:
    """``fn`` over ``jobs`` on the Dask cluster at ``address`` (``client.map``)."""
    from dask.distributed import Client

    with Client(address, timeout="20s") as client:
        futs = client.map(fn, jobs, pure=False)
        out = []
        for j, f in zip(jobs, futs):
            try:
                out.append(f.result())
            except Exception as exc:
                out.append(crashed(j, exc))
            on_done(len(out), out[-1])
        return out


def map_jobs(fn: Callable[[Job], Job], jobs: list[Job], *, n_jobs: int | None, scheduler: str | None, preload: Iterable[str] = (), on_done: Callable[[int, Job], None] = _no_report) -> list[Job]:
    """On the Dask ``scheduler`` if one is given, else the local pool with ``n_jobs`` (default the CPU count)."""
    if scheduler:
        return map_dask(fn, jobs, scheduler, on_done)
    return map_local(fn, jobs, n_jobs or os.cpu_count() or 1, preload=preload, on_done=on_done)


def executor_label(n_jobs: int | None, scheduler: str | None) -> str:
    """How the jobs ran, for the report."""
    return f"dask {scheduler}" if scheduler else f"local process pool, {n_jobs or os.cpu_count()} jobs"
