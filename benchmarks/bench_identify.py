"""Cost of identification: trajectory optimisation plus identification in every engine.

Prints the machine (platform, CPU, cores) and library versions, then the wall
time of :func:`xval.harness.identify.identify` on all available engines (both
models; one run with the noise study, as ``xval identify`` does by default),
median of 3 after one warm-up run that loads the compiled model and imports
the engines.  No excitation cache is passed, so the IPOPT trajectory
optimisation is included each time.  Goal: <= 30 s.

Run: ``python benchmarks/bench_identify.py [--robot FILE] [--runs 3] [--noise 1e-5,1e-4,1e-3]``
(the robot's bundle must give a control period).
Set ``XVAL_CACHE_DIR`` to keep the compiled model out of ``~/.cache``.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from xval.harness.engines import available_engines  # noqa: E402
from xval.harness.identify import identify  # noqa: E402
from xval.symbolic.model import DEFAULT_ROBOT, load_model  # noqa: E402

GOAL_S = 30.0


def _versions() -> str:
    out = []
    for pkg in ("numpy", "scipy", "casadi", "mujoco", "dartpy", "pybullet", "pin", "drake"):
        try:
            out.append(f"{pkg} {importlib.metadata.version(pkg)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{pkg} -")
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", type=Path, default=DEFAULT_ROBOT)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--noise", default="1e-5,1e-4,1e-3")
    args = ap.parse_args()
    noise = tuple(float(v) for v in args.noise.split(",") if v.strip() and float(v) > 0)
    cpu = platform.processor() or platform.machine()
    print(f"machine: {platform.platform()}, {cpu}, {os.cpu_count()} cores; python {platform.python_version()}")
    print(f"versions: {_versions()}")
    load_model(args.robot)
    engines = available_engines()
    print(f"robot: {args.robot.name}; engines: {', '.join(engines)}")
    identify(args.robot, engines, "both", noise)          # warm-up
    walls, parts = [], []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        res = identify(args.robot, engines, "both", noise)
        walls.append(time.perf_counter() - t0)
        parts.append(res["timings_s"])
    med = statistics.median(walls)
    opt = statistics.median(p["trajectory_optimisation"] for p in parts)
    print(f"trajectory optimisation: {opt:.2f} s (median of {args.runs})")
    for e in engines:
        r = statistics.median(p[f"run_{e}"] for p in parts)
        i = statistics.median(p[f"identify_{e}"] for p in parts)
        print(f"{e:9s} run {r:.2f} s, identification (both models, negative control, noise study) {i:.2f} s")
    print(f"total: {med:.2f} s (median of {args.runs}: {', '.join(f'{w:.2f}' for w in walls)}); goal <= {GOAL_S:g} s: {'met' if med <= GOAL_S else 'MISSED'}")


if __name__ == "__main__":
    main()
