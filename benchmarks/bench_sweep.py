"""Benchmark of ``xval sweep``: the default grid with --jobs 1 and --jobs 2.

Grid: what ``xval sweep`` runs by default — every engine of the registry with
each of its fixed-step integrators x substeps 1..64 (a slow integrator up to
its ``sweep_max_substeps``) x the robot's scenarios (full durations, lock-step
twins on).  Prints the machine and versions, the median of 3 wall times per job count
(the whole ``run_sweep``: references in the parent plus the cells; no files
written), the parallel efficiency T1 / (2 T2) (goal >= 80 %) and whether the
sweep takes <= 60 s.

    python benchmarks/bench_sweep.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from importlib import metadata

from xval.harness.engines.registry import ENGINES
from xval.harness.sweep import SweepOptions, run_sweep

GRID: dict = {"write": False}


def _versions() -> str:
    out = [f"python {platform.python_version()}"]
    for d in (*(e.distribution for e in ENGINES), "casadi", "numpy", "scipy", "dask", "distributed"):
        try:
            out.append(f"{d} {metadata.version(d)}")
        except metadata.PackageNotFoundError:
            out.append(f"{d} -")
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {platform.machine()}, {os.cpu_count()} CPUs ({platform.processor() or 'unknown cpu'})")
    print(f"versions: {_versions()}")
    run_sweep(SweepOptions(jobs=1, substeps=(1,), duration=0.1, write=False))  # warm: model cache, imports, controller design
    res: dict[int, list[tuple[float, float]]] = {}
    n_cells = None
    for jobs in (1, 2):
        for _ in range(args.repeat):
            t = time.perf_counter()
            rep = run_sweep(SweepOptions(jobs=jobs, **GRID))
            total = time.perf_counter() - t
            res.setdefault(jobs, []).append((total, rep["timings_s"]["cells"]))
            n_cells = rep["grid"]["cells"]
            assert not rep["failed_cells"], rep["failed_cells"]
    med = {j: (statistics.median(v[0] for v in r), statistics.median(v[1] for v in r)) for j, r in res.items()}
    print(f"cells: {n_cells}")
    for j, (tot, cel) in med.items():
        print(f"--jobs {j}: median total {tot:.2f} s (cells phase {cel:.2f} s) over {args.repeat} runs: " + ", ".join(f"{v[0]:.2f}" for v in res[j]))
    eff = med[1][0] / (2 * med[2][0])
    eff_cells = med[1][1] / (2 * med[2][1])
    print(f"parallel efficiency T1/(2 T2): {eff * 100:.0f} % total, {eff_cells * 100:.0f} % cells phase (goal >= 80 %: {'met' if eff >= 0.8 else 'NOT met'})")
    print(f"sweep <= 60 s: jobs 1 {'yes' if med[1][0] <= 60 else 'NO'}, jobs 2 {'yes' if med[2][0] <= 60 else 'NO'}")


if __name__ == "__main__":
    main()
