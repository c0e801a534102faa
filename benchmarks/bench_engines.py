"""Engine step cost through the adapters, and the cost of the static check.

Prints the machine (platform, CPU, cores) and library versions, then

* us per step for each engine through its adapter, Python loop included
  (``apply`` + ``step(1)``), median of 5 runs of 5000 steps, with the ratio to
  MuJoCo;
* the wall time of ``run_check`` on 1000 states with every available engine,
  median of 3 (after one warm-up run that imports the engines and loads the
  compiled model).

Run: ``python benchmarks/bench_engines.py [--steps 5000] [--runs 5]``.
Set ``XVAL_CACHE_DIR`` to keep the compiled model out of ``~/.cache``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from xval.harness.check import run_check  # noqa: E402
from xval.harness.engines.output_capture import capture_fds  # noqa: E402
from machine import machine_lines  # noqa: E402
from xval.harness.engines import open_engine  # noqa: E402
from xval.harness.engines.registry import ENGINES as REGISTRY  # noqa: E402
from xval.symbolic.description import load_description  # noqa: E402
from xval.harness.errors import EngineUnavailable  # noqa: E402
from xval.symbolic.model import DEFAULT_ROBOT  # noqa: E402

TIMESTEP = 0.0084 / 8  # s: the paper's 8.4 ms control period in 8 engine steps


def step_cost(name: str, integrator: str, steps: int, runs: int) -> float | None:
    """Median us per ``apply`` + ``step(1)`` over ``runs`` runs of ``steps`` steps, or None if unavailable."""
    desc = load_description(DEFAULT_ROBOT)
    try:
        with capture_fds():
            eng = open_engine(name, desc, timestep=TIMESTEP, integrator=integrator)
    except EngineUnavailable as exc:
        print(f"  {name}: unavailable ({exc.install})")
        return None
    n = desc.n
    q0 = desc.op[:n] + np.array([0.0, 0.0, 0.05, -0.03])  # near upright: the rod falls over during the run
    tau = np.zeros(n)
    times = []
    try:
        for _ in range(runs):
            eng.reset(q0, np.zeros(n))
            t0 = time.perf_counter()
            for _k in range(steps):
                eng.apply(tau)
                eng.step(1)
            times.append(time.perf_counter() - t0)
        q, qd = eng.state()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            print(f"  {name}: non-finite state after {steps} steps")
    finally:
        eng.close()
    return statistics.median(times) / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--check-runs", type=int, default=3)
    ap.add_argument("--check-states", type=int, default=1000)
    args = ap.parse_args(argv)

    for line in machine_lines():
        print(line)
    print(f"\nstep cost through the adapter (apply + step(1), Python loop included), h = {TIMESTEP * 1e3:.3f} ms, "
          f"median of {args.runs} x {args.steps} steps:")
    # every engine with each of its integrators, interleaved in one run
    costs = {(e.name, i.name): step_cost(e.name, i.name, args.steps, args.runs) for e in REGISTRY for i in e.integrators}
    ref = costs.get(("mujoco", "euler"))
    print(f"  {'engine':10} {'integrator':20} {'us/step':>9} {'x mujoco euler':>15}")
    for (name, integ), c in costs.items():
        if c is None:
            continue
        ratio = f"{c / ref:15.2f}" if ref else f"{'-':>15}"
        print(f"  {name:10} {integ:20} {c:9.2f} {ratio}")

    engines = tuple(dict.fromkeys(e for (e, _), c in costs.items() if c is not None))
    print(f"\nrun_check: {args.check_states} states, engines {', '.join(engines)}, median of {args.check_runs} (after a warm-up):")
    run_check(DEFAULT_ROBOT, engines=engines, n_states=args.check_states)  # warm-up: imports, compiled model
    walls, per_engine = [], {e: [] for e in engines}
    for _ in range(args.check_runs):
        t0 = time.perf_counter()
        res = run_check(DEFAULT_ROBOT, engines=engines, n_states=args.check_states)
        walls.append(time.perf_counter() - t0)
        for e in engines:
            per_engine[e].append(res.engines[e].time_s)
    print(f"  total {statistics.median(walls):.3f} s (" + ", ".join(f"{e} {statistics.median(v):.3f} s" for e, v in per_engine.items()) + ")")
    print(f"  check {'passed' if res.ok else 'FAILED'}; largest figure per engine: "
          + ", ".join(f"{e} {res.engines[e].max_error:.1e}" for e in engines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
