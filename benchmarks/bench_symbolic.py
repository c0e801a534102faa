"""Benchmark of the symbolic core: derivation, compilation, cache, evaluation.

Run from the repository root::

    python benchmarks/bench_symbolic.py [--runs 5] [--runs-large N] [--chains 2,4,6,8,10,12]
                                        [--skip-6r] [--skip-flags] [--timeout 1200]

Every cold figure is measured in a fresh subprocess with its own empty
``XVAL_CACHE_DIR`` (the median of ``--runs`` processes; interpreter start-up
and imports are excluded unless a row says otherwise).  A cold
``load_model`` is the whole product path: base parameters, Newton–Euler on
CasADi SX, the CasADi functions, C generation and compilation.  The chains
of 2-12 joints (``benchmarks/chains.py``) give the fitted growth exponent;
the flag study compiles the 12-joint chain's C one file at -O0..-O3, split
per function, and as the product builds it (units in parallel).  Per-call
and batch figures beside Pinocchio are in ``benchmarks/bench_calls.py``.  The evaluation figures
(one forward-dynamics call from Python through the compiled code, and one
``mj_forward`` of MuJoCo on the committed MJCF of the same robot) are medians of
``--runs`` timing loops in one process.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PENDULUM = ROOT / "symbolic" / "robots" / "scara_pendulum.toml"
INDUSTRIAL = ROOT / "symbolic" / "robots" / "industrial_6r.toml"
ARM7 = ROOT / "symbolic" / "robots" / "arm7.toml"
MJCF = ROOT / "mjcf" / "scara_pendulum" / "scara_pendulum.xml"

# --------------------------------------------------------------------------- child tasks

CHILD = textwrap.dedent(
    r"""
    import json, sys, time
    t_start = time.perf_counter()
    task, path = sys.argv[1], sys.argv[2]
    out = {}
    if task == "derive":
        from xval.symbolic.description import load_description
        from xval.symbolic.base_parameters import derive_base_parameters
        from xval.symbolic.sx_dynamics import build_sx_model
        from xval.symbolic.codegen import build_functions
        out["imports"] = time.perf_counter() - t_start
        t0 = time.perf_counter()
        desc = load_description(path)
        t1 = time.perf_counter()
        base = derive_base_parameters(desc)
        t2 = time.perf_counter()
        out.update(description=t1 - t0, base_parameters=t2 - t1, n_base=len(base.parameters),
                   n_base_inertial=base.n_inertial, rank=base.rank, rank_general=base.rank_general)
        print("PARTIAL " + json.dumps(out), flush=True)
        # the equations of motion as CasADi SX graphs, then the functions,
        # where C is differentiated on the graph (A and B of eq. 6 are built on first use, not here)
        sx = build_sx_model(desc, base)
        t3 = time.perf_counter()
        out["eom"] = t3 - t2
        print("PARTIAL " + json.dumps(out), flush=True)
        fns, _ = build_functions(desc, sx)
        t4 = time.perf_counter()
        out.update(total=t4 - t0, linearization=t4 - t3, instructions=sum(f.n_instructions() for f in fns))
    elif task == "flags":
        # compile time of one model's C by flag and by splitting (serial, one compiler at a time)
        import os, subprocess, casadi as ca
        from xval.symbolic.description import load_description
        from xval.symbolic.base_parameters import derive_base_parameters
        from xval.symbolic.sx_dynamics import build_sx_model
        from xval.symbolic.codegen import build_functions, generate_c
        from xval.symbolic.compiler import COMMON_FLAGS, compile_units, find_compiler
        folder = sys.argv[3]
        desc = load_description(path)
        fns, specs = build_functions(desc, build_sx_model(desc, derive_base_parameters(desc)))
        cc = find_compiler()
        opts = {"with_header": False, "with_export": False, "casadi_real": "double", "casadi_int": "long long int"}
        compiled = [f for f in fns if f.name() != "xdot"]
        cg = ca.CodeGenerator("all.c", {**opts, "prefix": "all"})
        for f in compiled:
            cg.add(f)
        open(os.path.join(folder, "all.c"), "w").write(cg.dump())
        for f in compiled:
            g = ca.CodeGenerator(f.name() + ".c", {**opts, "prefix": "p" + f.name()})
            g.add(f)
            open(os.path.join(folder, "f_" + f.name() + ".c"), "w").write(g.dump())
        def cc_time(src, level):
            t = time.perf_counter()
            subprocess.run([cc, level, *COMMON_FLAGS, "-c", "-o", src + level + ".o", src], check=True, cwd=folder)
            return time.perf_counter() - t
        for level in ("-O0", "-Og", "-O1", "-O2", "-O3"):
            out["one file " + level] = cc_time(os.path.join(folder, "all.c"), level)
        per = {f.name(): cc_time(os.path.join(folder, "f_" + f.name() + ".c"), "-O1") for f in compiled}
        out["per-function files -O1, sum"] = sum(per.values())
        out["per function -O1"] = per
        units = generate_c(fns, specs, folder)
        t = time.perf_counter()
        _, problem, secs, _ = compile_units(units, cc)
        out["as built (units in parallel, hot -Og, cold -O0)"] = time.perf_counter() - t
        out["as built, units"] = secs
    elif task == "compile":
        from xval.symbolic.model import load_model
        out["imports"] = time.perf_counter() - t_start
        t0 = time.perf_counter()
        import xval.symbolic.build  # sympy, casadi: imported by a cold load_model, timed apart
        out["late_imports"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        m = load_model(path)
        out["load_model_cold"] = time.perf_counter() - t0
        assert m.meta["cache_hit"] is False and m.backend == "c"
        ts = m.meta["timings_s"]
        for k in ("derivation", "base_parameters", "equations_of_motion", "casadi_functions", "c_generation", "c_compilation"):
            out[k] = ts.get(k, float("nan"))
        t0 = time.perf_counter()
        m2 = load_model(path)
        out["warm_same_process"] = time.perf_counter() - t0
        assert m2.meta["cache_hit"] is True
    elif task == "warm":
        from xval.symbolic.model import load_model
        out["imports"] = time.perf_counter() - t_start
        t0 = time.perf_counter()
        m = load_model(path)
        out["warm_new_process"] = time.perf_counter() - t0
        assert m.meta["cache_hit"] is True
        out["sympy_imported"] = "sympy" in sys.modules
        out["casadi_imported"] = "casadi" in sys.modules
    out["process"] = time.perf_counter() - t_start
    print("RESULT " + json.dumps(out))
    """
)


def run_child(task: str, path: Path, cache: Path, timeout: float = 3600.0, extra: tuple[str, ...] = ()) -> dict:
    env = dict(os.environ)
    env["XVAL_CACHE_DIR"] = str(cache)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", CHILD, task, str(path), *extra], env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        text = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        partial = [l for l in text.splitlines() if l.startswith("PARTIAL ")]
        res = json.loads(partial[-1][len("PARTIAL "):]) if partial else {}
        res["timeout"] = timeout
        return res
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{task} {path} failed:\n{proc.stderr[-3000:]}")
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")][-1]
    res = json.loads(line[len("RESULT "):])
    res["wall_with_interpreter"] = wall
    return res


# --------------------------------------------------------------------------- generated chains


from chains import chain_toml  # noqa: E402  (benchmarks/chains.py)


# --------------------------------------------------------------------------- evaluation


def time_per_call(fn, target_s: float = 0.25) -> float:
    fn()
    k = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(k):
            fn()
        dt = time.perf_counter() - t0
        if dt > target_s:
            return dt / k
        k *= 4


def evaluation(runs: int, cache: Path) -> dict:
    os.environ["XVAL_CACHE_DIR"] = str(cache)
    sys.path.insert(0, str(ROOT))
    import numpy as np

    from xval.symbolic.model import load_model

    m = load_model(PENDULUM)
    q = np.array([0.1, 1.4, 1.6, 0.05])
    qd = np.array([0.2, -0.1, 0.3, 0.1])
    tau = np.array([0.01, -0.02, 0.0, 0.0])
    out = {"xval_fd": [time_per_call(lambda: m.forward_dynamics(q, qd, tau)) for _ in range(runs)]}
    Q = np.tile(q, (10000, 1))
    out["xval_batch_mass_matrices_per_state"] = [time_per_call(lambda: m.mass_matrices(Q)) / 10000 for _ in range(runs)]
    try:
        import mujoco
    except ImportError:
        return out
    mm = mujoco.MjModel.from_xml_path(str(MJCF))
    md = mujoco.MjData(mm)
    md.qpos[:] = q[: mm.nq] if mm.nq == 4 else md.qpos
    md.qvel[:] = qd[: mm.nv] if mm.nv == 4 else md.qvel
    out["mujoco_mj_forward"] = [time_per_call(lambda: mujoco.mj_forward(mm, md)) for _ in range(runs)]
    out["mujoco_nq"] = mm.nq
    return out


# --------------------------------------------------------------------------- report


def machine() -> list[str]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    vers = {"python": platform.python_version()}
    for mod in ("sympy", "casadi", "numpy", "mujoco"):
        try:
            vers[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - report what is missing
            vers[mod] = "not installed"
    return [
        f"platform : {platform.platform()}",
        f"cpu      : {cpu}",
        f"cores    : {os.cpu_count()} (logical)",
        "versions : " + ", ".join(f"{k} {v}" for k, v in vers.items()),
    ]


def fmt(seconds: float) -> str:
    if seconds != seconds:
        return "n/a"
    if seconds >= 1.0:
        return f"{seconds:8.2f} s "
    if seconds >= 1e-3:
        return f"{seconds * 1e3:8.2f} ms"
    return f"{seconds * 1e6:8.2f} us"


class Table:
    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str, str, str]] = []

    def add(self, label: str, values: list[float], note: str = "") -> None:
        vals = [v for v in values if v == v]
        if not vals:
            self.rows.append((label, "n/a", "", "", note))
            return
        self.rows.append((label, fmt(statistics.median(vals)), fmt(min(vals)), fmt(max(vals)), f"n={len(vals)} {note}".strip()))

    def text(self) -> str:
        w = max(len(r[0]) for r in self.rows)
        head = f"{'':{w}}  {'median':>11}  {'min':>11}  {'max':>11}"
        lines = [head, "-" * len(head)]
        lines += [f"{r[0]:{w}}  {r[1]:>11}  {r[2]:>11}  {r[3]:>11}  {r[4]}" for r in self.rows]
        return "\n".join(lines)


def cold_series(task: str, path: Path, runs: int, tmp: Path, label: str, timeout: float) -> list[dict]:
    """``runs`` fresh processes on empty caches; stop early after a timeout."""
    out = []
    for k in range(runs):
        cache = tmp / f"{label}-{task}-{k}"
        res = run_child(task, path, cache, timeout=timeout)
        out.append(res)
        shown = res.get("total", res.get("load_model_cold", float("nan")))
        print(f"  {label} {task} run {k + 1}/{runs}: " + (f"timeout after {timeout:.0f} s" if "timeout" in res else f"{shown:.2f} s"), file=sys.stderr, flush=True)
        if "timeout" in res:
            break
    return out


def col(rs: list[dict], key: str) -> list[float]:
    return [r.get(key, float("nan")) for r in rs]


def add_derivation(t: "Table", label: str, d: list[dict], timeout: float, extra: str = "") -> None:
    if any("timeout" in r for r in d):
        t.rows.append((label, f"> {timeout:.0f} s", "", "", f"timeout; {extra}".strip("; ")))
    else:
        t.add(label, col(d, "total"), extra)
    t.add("  of which base parameters", col(d, "base_parameters"))
    t.add("  of which EoM (Newton-Euler on CasADi SX)", col(d, "eom"))
    if not any("timeout" in r for r in d):
        t.add("  of which CasADi functions incl. C (graph derivatives)", col(d, "linearization"))


def growth_exponent(ns: list[int], seconds: list[float]) -> float:
    """Least-squares slope of log(seconds) against log(n)."""
    import numpy as np

    ok = [(n, t) for n, t in zip(ns, seconds) if t == t and t > 0]
    if len(ok) < 2:
        return float("nan")
    x, y = np.log([n for n, _ in ok]), np.log([t for _, t in ok])
    return float(np.polyfit(x, y, 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--chains", default="2,4,6,8,10,12")
    ap.add_argument("--skip-6r", action="store_true")
    ap.add_argument("--skip-flags", action="store_true", help="skip the compile-flag study on the 12-joint chain")
    ap.add_argument("--timeout", type=float, default=1200.0, help="per cold process, s")
    ap.add_argument("--runs-large", type=int, default=None, help="runs for the PUMA 560, the 7-joint arm and chains of 6+ joints (default --runs)")
    args = ap.parse_args()
    runs = max(1, args.runs)
    runs_large = max(1, args.runs_large if args.runs_large is not None else runs)
    print("\n".join(machine()))
    print()
    t = Table()
    notes: list[str] = []
    to = args.timeout
    with tempfile.TemporaryDirectory(prefix="xval-bench-") as tmp_s:
        tmp = Path(tmp_s)
        # ---- the pendulum
        d = cold_series("derive", PENDULUM, runs, tmp, "pendulum", to)
        add_derivation(t, "pendulum: cold derivation (base + EoM + functions)", d, to)
        c = cold_series("compile", PENDULUM, runs, tmp, "pendulum", to)
        t.add("pendulum: cold load_model (derive + C gen + compile)", col(c, "load_model_cold"), "goal <= 1 s")
        t.add("  of which C generation", col(c, "c_generation"))
        t.add("  of which C compilation", col(c, "c_compilation"))
        t.add("  cold, incl. imports of sympy and casadi", [r["load_model_cold"] + r["late_imports"] for r in c])
        t.add("pendulum: warm load_model, same process", col(c, "warm_same_process"))
        w = [run_child("warm", PENDULUM, tmp / f"pendulum-compile-{k}") for k in range(runs)]
        t.add("pendulum: warm load_model, new process", col(w, "warm_new_process"))
        t.add("  new process incl. imports of symbolic.model", col(w, "process"))
        t.add("  new process incl. interpreter start", col(w, "wall_with_interpreter"))
        if any(r["sympy_imported"] or r["casadi_imported"] for r in w):
            notes.append("warm load imported sympy or casadi")
        # ---- evaluation vs MuJoCo
        ev = evaluation(runs, tmp / "pendulum-compile-0")
        t.add("pendulum: forward_dynamics, one call from Python (C)", ev["xval_fd"])
        t.add("pendulum: mass matrix per state, batch of 10000 (C)", ev["xval_batch_mass_matrices_per_state"])
        if "mujoco_mj_forward" in ev:
            t.add("pendulum: MuJoCo mj_forward, one call", ev["mujoco_mj_forward"], f"(nq={ev['mujoco_nq']})")
            ratio = statistics.median(ev["xval_fd"]) / statistics.median(ev["mujoco_mj_forward"])
            notes.append(f"one forward-dynamics call: xval / MuJoCo mj_forward time ratio = {ratio:.2f} (Pinocchio: benchmarks/bench_calls.py)")
        # ---- the 7-joint arm and the industrial arm
        c7 = cold_series("compile", ARM7, runs_large, tmp, "arm7", to)
        t.add("7-joint arm: cold load_model (derive + C gen + compile)", col(c7, "load_model_cold"), "goal <= 3 s")
        t.add("  of which derivation", col(c7, "derivation"))
        t.add("  of which C compilation", col(c7, "c_compilation"))
        if not args.skip_6r:
            c6 = cold_series("compile", INDUSTRIAL, runs_large, tmp, "6r", to)
            t.add("PUMA 560 (6R): cold load_model (derive + C gen + compile)", col(c6, "load_model_cold"))
            t.add("  of which derivation", col(c6, "derivation"))
            t.add("  of which C compilation", col(c6, "c_compilation"))
        # ---- generated chains: the growth of the cold build
        ns, cold, deriv = [], [], []
        for n in [int(x) for x in args.chains.split(",") if x.strip()]:
            path = tmp / f"chain{n}.toml"
            path.write_text(chain_toml(n))
            cn = cold_series("compile", path, runs if n < 6 else runs_large, tmp, f"chain{n}", to)
            t.add(f"chain of {n} joints: cold load_model", col(cn, "load_model_cold"), "goal <= 10 s" if n == 12 else "")
            t.add("  of which derivation", col(cn, "derivation"))
            t.add("  of which C compilation", col(cn, "c_compilation"))
            ns.append(n)
            cold.append(statistics.median(col(cn, "load_model_cold")))
            deriv.append(statistics.median(col(cn, "derivation")))
        if len(ns) >= 2:
            notes.append(f"growth over chains of {ns[0]}-{ns[-1]} joints (least-squares slope of log t on log n): "
                         f"cold load_model ~ n^{growth_exponent(ns, cold):.2f}, derivation ~ n^{growth_exponent(ns, deriv):.2f}")
        flags = None
        if not args.skip_flags:
            folder = tmp / "flags"
            folder.mkdir()
            path = tmp / "chain12.toml"
            path.write_text(chain_toml(12))
            flags = run_child("flags", path, tmp / "flags-cache", timeout=to, extra=(str(folder),))
    print(t.text())
    for n in notes:
        print("note: " + n)
    if flags:
        print("\ncompile time of the 12-joint chain's C (one compiler at a time unless said):")
        for k, v in flags.items():
            if isinstance(v, dict):
                print(f"  {k}: " + ", ".join(f"{name} {sec:.2f} s" for name, sec in v.items()))
            elif k not in ("imports", "process", "wall_with_interpreter"):
                print(f"  {k}: {v:.2f} s")


if __name__ == "__main__":
    main()
