"""Time writing one scenario's MCAP log: 600 control instants × 8 simulators.

Run ``python benchmarks/bench_mcap.py`` from the repository root (``--compare`` also times
lz4 and uncompressed chunks).  Prints the machine and versions with the figures.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from xval.harness import mcap_log, mcap_write  # noqa: E402
from xval.harness.results import RunResult, Trajectory  # noqa: E402
from xval.symbolic.description import load_description  # noqa: E402

SIMULATORS = ("reference", "mujoco", "dart", "bullet", "lockstep-mujoco", "lockstep-dart", "lockstep-bullet", "mujoco-rk4")
DESCRIPTION = Path(__file__).resolve().parents[1] / "symbolic" / "robots" / "scara_pendulum.toml"


def synthetic_runs(desc, n_instants: int = 600, n_sims: int = 8, dt: float = 0.01) -> list[RunResult]:
    """Sine trajectories about the operating point (rad, rad/s, N m, J), engine energy on all."""
    t = np.arange(n_instants) * dt
    w = np.array([1.0, 2.0, 3.0, 5.0])
    runs = []
    for i in range(n_sims):
        ph = 1e-3 * i
        q = desc.op[:4] + 0.2 * np.sin(np.outer(t, w) + ph)
        qd = 0.2 * w * np.cos(np.outer(t, w) + ph)
        u = np.zeros_like(q)
        u[:, :2] = np.column_stack([np.sin(3 * t), np.cos(2 * t)])
        T, U = 0.5 * (qd**2).sum(1), np.cos(q[:, 3])
        name = SIMULATORS[i] if i < len(SIMULATORS) else f"sim{i}"
        tr = Trajectory(t=t, x=np.hstack([q, qd]), u=u, H=T + U,
                        engine_energy=None if name == "reference" else np.column_stack([T, U]))
        runs.append(RunResult(name, "bench", "ok", trajectory=tr))
    return runs


def bench_mcap(n_instants: int = 600, n_sims: int = 8, repeats: int = 5, compression=None) -> dict:
    """Median wall and CPU time of :func:`xval.harness.mcap_log.write_scenario_mcap`, s, and the file size, bytes."""
    desc = load_description(DESCRIPTION)
    runs = synthetic_runs(desc, n_instants, n_sims)
    saved = mcap_write.COMPRESSION
    if compression is not None:
        mcap_write.COMPRESSION = compression
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "bench.mcap"
            mcap_log.write_scenario_mcap(path, "bench", runs, desc, metadata={}, attachments={})  # warm-up
            times, cpu = [], []
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                mcap_log.write_scenario_mcap(path, "bench", runs, desc, metadata={"k": 1},
                                             attachments={"report.json": b"{}"})
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            s = mcap_log.summarize(path)
    finally:
        mcap_write.COMPRESSION = saved
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "cpu_median_s": statistics.median(cpu),
        "size_bytes": s["size_bytes"],
        "messages": s["message_count"],
        "compression": "/".join(s["compression"]),
        "valid": s["valid"],
    }


def _ver(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--instants", type=int, default=600)
    ap.add_argument("--sims", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--compare", action="store_true", help="also time lz4 and uncompressed chunks")
    a = ap.parse_args(argv)
    print(f"machine: {platform.platform()} {platform.machine()}, {os.cpu_count()} CPUs, {platform.processor() or '-'}")
    print(f"python {platform.python_version()}, mcap {_ver('mcap')}, zstandard {_ver('zstandard')}, "
          f"lz4 {_ver('lz4')}, numpy {np.__version__}")
    choices = [None]
    if a.compare:
        from mcap.writer import CompressionType

        choices = [None, CompressionType.LZ4, CompressionType.NONE]
    for c in choices:
        r = bench_mcap(a.instants, a.sims, a.repeats, c)
        print(
            f"{a.instants} instants x {a.sims} simulators, {r['messages']} messages, {r['compression']}: "
            f"median {r['median_s'] * 1e3:.0f} ms (min {r['min_s'] * 1e3:.0f}, max {r['max_s'] * 1e3:.0f}) "
            f"over {a.repeats} runs, CPU {r['cpu_median_s'] * 1e3:.0f} ms, {r['size_bytes'] / 1e6:.2f} MB, "
            f"{r['median_s'] / r['messages'] * 1e6:.1f} us/message, valid={r['valid']}"
        )


if __name__ == "__main__":
    main()
