"""Benchmarks of the closed-loop runs and of `xval compare`.

Prints, with the machine and versions:

* the wall time of each simulator for the paper's `lq` run (5 s, 596
  control periods), median of N runs, beside MuJoCo's, with the ratio;
  goal for the reference: <= 0.3 s;
* `xval compare` with defaults, cold (empty cache) and warm, median of N
  fresh processes; goals <= 10 s cold and <= 3 s warm;
* the MCAP share: `xval compare` with and without `--no-mcap` (goal <= 20 %);
* `xval compare` per robot (the pendulum, the planar 2R, the R-P-R chain,
  the PUMA 560, the 7-DOF arm; each its own or the default scenarios),
  warm, fresh process, median of N, beside MuJoCo's share of it (MuJoCo's
  run time over the whole command's).

* the import floor (a fresh process that imports the command line and
  exits), warm `xval compare` on the default robot with every engine, the
  ratio of the two, and the breakdown of the run (``report.json``'s
  ``timings_s``), median of N fresh processes; beside it the same run with
  the plots and MCAP logs made one after the other in the process
  (``CompareOptions.overlap = False``); goal warm <= 3 s.  The overlapped
  figure is the ``xval compare`` command itself.  CPU is user +
  system time of the process and its workers: it does not depend on how
  busy the machine is, the wall time does.

Run: python benchmarks/bench_compare.py [--runs N] [--only-warm]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from machine import machine_lines  # noqa: E402


def simulators(runs: int) -> dict[str, float]:
    """Median wall time of each simulator's lq run (s)."""
    from xval.harness.bundle import load_bundle
    from xval.harness.controller import design_for
    from xval.harness.engines.registry import ENGINES
    from xval.harness.lockstep import run_lockstep
    from xval.harness.simulate import RunConfig, run_engine
    from xval.harness.reference_runs import run_cvodes, run_reference
    from xval.symbolic.model import DEFAULT_ROBOT, load_model

    model = load_model(DEFAULT_ROBOT)
    bundle = load_bundle(DEFAULT_ROBOT)
    desc = bundle.description
    ctrl = design_for(model, bundle.controller)
    lq = bundle.scenario("lq")
    cfg = RunConfig(dt=ctrl.dt, substeps=8)
    jobs = {
        "reference (dopri5, rtol 1e-12)": lambda: run_reference(model, ctrl, lq, cfg),
        "cvodes cross-check (adams, rtol 1e-13)": lambda: run_cvodes(model, ctrl, lq, cfg),
    }
    for e in ENGINES:  # every engine with each of its integrators
        for i in e.integrators:
            c = RunConfig(dt=ctrl.dt, substeps=8, integrators={e.name: i.name})
            jobs[f"{e.name} ({i.name})"] = lambda e=e, c=c: run_engine(e.name, desc, model, ctrl, lq, c)
    jobs["lockstep (semi-implicit euler)"] = lambda: run_lockstep(model, ctrl, lq, cfg, "semi-implicit-euler", name="lockstep-x")
    jobs["lockstep (rk4)"] = lambda: run_lockstep(model, ctrl, lq, cfg, "rk4", name="lockstep-y")
    out = {}
    for name, job in jobs.items():
        walls = [job().wall_s for _ in range(runs)]
        out[name] = statistics.median(walls)
    return out


#: A fresh process running ``run_compare`` without the overlap (argv: out folder), ending as
#: the command does (harness/cli.py: no cyclic collection at exit).
SERIAL_DRIVER = """
import gc, sys
from pathlib import Path
import xval.harness.cli  # the same imports as `xval compare`
from xval.harness.compare import CompareOptions, run_compare
run_compare(CompareOptions(out=Path(sys.argv[1]), overlap=False))
gc.freeze()
"""


def _timed(cmd: list[str], env: dict[str, str], ok: tuple[int, ...] = (0,)) -> tuple[float, float]:
    """(wall, CPU of the process and its waited-for workers) of one fresh process, s.

    ``ok``: the exit codes that count as a run (the driver exits 1 only on an exception,
    whose time must not pass for a compare's).
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode not in ok:
        raise RuntimeError(proc.stderr[-2000:])
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def compile_bytecode() -> str:
    """Compile xval's modules to bytecode, as pip does when it installs a package; returns what was done, for the output.

    "Warm" includes Python's own cache: an editable install writes it at the first import
    unless ``PYTHONDONTWRITEBYTECODE`` is set (it is in some sandboxes), and then every
    fresh process compiles all of xval's modules again (about 0.1 s of each command).
    """
    import compileall

    ok = all(compileall.compile_dir(ROOT / d, quiet=1) for d in ("harness", "symbolic"))
    env = " (PYTHONDONTWRITEBYTECODE is set here: without this every process would compile them)" if os.environ.get("PYTHONDONTWRITEBYTECODE") else ""
    return f"xval's modules compiled to bytecode first, as pip install does{env}" + ("" if ok else "; compileall reported errors")


def warm_compare(tmp: Path, runs: int) -> dict[str, dict[str, float]]:
    """Import floor and warm default `xval compare`, overlapped and serial: median wall, CPU and timings_s (s)."""
    import json

    cache = tmp / "cache-warm"
    env = dict(os.environ, XVAL_CACHE_DIR=str(cache))
    compare_process(cache, tmp / "warm", [])  # fills the cache
    samples: dict[str, list[dict[str, float]]] = {"import floor": [], "compare (overlap)": [], "compare (serial)": []}
    for _ in range(runs):  # interleaved, so that a busy spell of the machine hits all three alike
        w, c = _timed([sys.executable, "-c", "import xval.harness.cli"], env)
        samples["import floor"].append({"wall": w, "cpu": c})
        command = [sys.executable, "-m", "xval.harness.cli", "compare", "--out", str(tmp / "warm"), "--quiet"]
        for label, cmd in (("compare (overlap)", command), ("compare (serial)", [sys.executable, "-c", SERIAL_DRIVER, str(tmp / "warm")])):
            w, c = _timed(cmd, env)
            timings = json.loads((tmp / "warm" / "report.json").read_text())["timings_s"]
            samples[label].append({"wall": w, "cpu": c, **{f"  {k}": float(v) for k, v in timings.items()}})
    return {label: {k: statistics.median(r[k] for r in rows) for k in rows[0]} for label, rows in samples.items()}


def print_warm(tmp: Path, runs: int) -> None:
    """Print :func:`warm_compare`."""
    note = compile_bytecode()
    res = warm_compare(tmp, runs)
    floor = res["import floor"]["wall"]
    print(f"\nwarm xval compare, default robot, every engine, fresh process, median of {runs} (s); {note}:")
    for label, row in res.items():
        ratio = "" if label == "import floor" else f"   {row['wall'] / floor:5.2f} x the import floor"
        goal = "" if label != "compare (overlap)" else f"   goal <= 3 s: {'met' if row['wall'] <= 3 else 'NOT met'}"
        print(f"  {label:<18} wall {row['wall']:6.2f}   CPU {row['cpu']:6.2f}{ratio}{goal}")
        for k, v in row.items():
            if k.startswith("  "):
                print(f"    {k.strip():<14} {v:6.3f}")
        if "  total" in row:  # imports before the run's clock starts, the page, publishing the folder
            print(f"    {'wall - total':<14} {row['wall'] - row['  total']:6.3f}")


def compare_process(cache: Path, out: Path, extra: list[str]) -> float:
    """Wall time of one `xval compare` in a fresh process (s)."""
    env = dict(os.environ, XVAL_CACHE_DIR=str(cache))
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "xval.harness.cli", "compare", "--out", str(out), *extra], env=env, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if proc.returncode not in (0, 1):
        raise RuntimeError(proc.stderr[-2000:])
    return wall


#: Robots of the per-robot timing, in order of size.
ROBOTS = ("scara_pendulum", "planar_2r", "rpr_tilted", "industrial_6r", "arm7")


def per_robot(tmp: Path, runs: int) -> dict[str, tuple[float, float, int]]:
    """Per robot: (median warm wall of `xval compare`, s; MuJoCo's median share of it; n joints)."""
    import json

    out = {}
    for name in ROBOTS:
        robot = str(ROOT / "symbolic" / "robots" / f"{name}.toml")
        cache = tmp / f"cache-{name}"
        compare_process(cache, tmp / f"run-{name}", [robot])  # cold: derive and generate the models
        walls, shares = [], []
        for _ in range(runs):
            w = compare_process(cache, tmp / f"run-{name}", [robot])
            rep = json.loads((tmp / f"run-{name}" / "report.json").read_text())
            walls.append(w)
            shares.append(float(rep["engines"]["mujoco"]["wall_s"]) / w)
        out[name] = (statistics.median(walls), statistics.median(shares), int(rep["robot"]["n"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--only-warm", action="store_true", help="only the import floor and warm compare")
    args = ap.parse_args()
    for line in machine_lines():
        print(line)
    with tempfile.TemporaryDirectory() as tmp:
        print_warm(Path(tmp), max(3, args.runs))
    if args.only_warm:
        return
    print(f"\nlq run, 5 s simulated, median of {args.runs} (s, and ratio to mujoco euler):")
    sims = simulators(args.runs)
    peer = sims["mujoco (euler)"]
    for name, wall in sims.items():
        print(f"  {name:<34} {wall:8.4f} s   x{wall / peer:6.2f}")
    print(f"  reference goal <= 0.3 s: {'met' if sims['reference (dopri5, rtol 1e-12)'] <= 0.3 else 'NOT met'}")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = max(3, args.runs // 2)
        cold, warm, nomcap = [], [], []
        for k in range(runs):
            cache = tmp / f"cache-{k}"
            cold.append(compare_process(cache, tmp / "run", []))
            warm.append(compare_process(cache, tmp / "run", []))
            nomcap.append(compare_process(cache, tmp / "run", ["--no-mcap"]))
        c, w, nm = statistics.median(cold), statistics.median(warm), statistics.median(nomcap)
        print(f"\nxval compare (defaults), fresh process, median of {runs}:")
        print(f"  cold (empty cache)  {c:6.2f} s   goal <= 10 s: {'met' if c <= 10 else 'NOT met'}")
        print(f"  warm                {w:6.2f} s   goal <= 3 s: {'met' if w <= 3 else 'NOT met'}")
        print(f"  warm, --no-mcap     {nm:6.2f} s   MCAP adds {100 * (w - nm) / nm:5.1f} %   goal <= 20 %: {'met' if w - nm <= 0.2 * nm else 'NOT met'}")

        print(f"\nxval compare per robot (its scenarios, every simulator), warm, fresh process, median of {runs}:")
        for name, (wall, share, n) in per_robot(tmp, runs).items():
            print(f"  {name:<16} n = {n:2d}  {wall:6.2f} s   MuJoCo's runs {100 * share:5.1f} % of it")


if __name__ == "__main__":
    main()
