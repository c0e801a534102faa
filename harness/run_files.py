"""Per-simulator run files: CSV, NPZ and the seed's ``sim-log`` text table.

For every simulator of a scenario, in ``<run>/<scenario>/``:

* ``<sim>.csv`` — header ``t,q1..qn,qd1..qdn,u1..un`` (s, rad, rad/s, N m);
* ``<sim>.npz`` — ``t, x, u, H`` and, where present, ``engine_energy``,
  ``fine_t``, ``fine_x``;
* ``<sim>.sim-log`` — the seed's table ``t, x1..x2n, u(actuated)``, space
  separated, as List 6 prints ``[[TH][XH][UH]]``.

Numbers are written with 17 significant digits (repr-exact); every file is
written atomically.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from xval.harness.atomic import atomic_open, write_text
from xval.harness.results import RunResult, Trajectory


def _table(M: np.ndarray, sep: str) -> str:
    buf = io.StringIO()
    np.savetxt(buf, M, fmt="%.17g", delimiter=sep)
    return buf.getvalue()


def write_run_files(folder: Path, runs: list[RunResult], desc) -> list[Path]:
    """Write the CSV, NPZ and sim-log files of every run that has a trajectory."""
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for run in runs:
        traj = run.trajectory
        if traj is None:
            continue
        n = traj.n
        header = ",".join(["t"] + [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)] + [f"u{i + 1}" for i in range(n)])
        data = np.column_stack([traj.t, traj.x, traj.u])
        written.append(write_text(folder / f"{run.simulator}.csv", header + "\n" + _table(data, ",")))
        act = list(desc.actuated)
        log = np.column_stack([traj.t, traj.x, traj.u[:, act]])
        cols = " ".join(["t"] + [f"x{i + 1}" for i in range(2 * n)] + [f"u{i + 1}" for i in range(len(act))])
        written.append(write_text(folder / f"{run.simulator}.sim-log", f"# {cols}\n" + _table(log, " ")))
        arrays = {"t": traj.t, "x": traj.x, "u": traj.u, "H": traj.H}
        for key in ("engine_energy", "fine_t", "fine_x", "dissipated"):
            val = getattr(traj, key)
            if val is not None:
                arrays[key] = val
        with atomic_open(folder / f"{run.simulator}.npz", "wb") as fh:
            np.savez(fh, **arrays)
        written.append(folder / f"{run.simulator}.npz")
    return written


def read_npz(path: Path) -> Trajectory:
    """Read a trajectory written by :func:`write_run_files`."""
    with np.load(path) as z:
        return Trajectory(
            t=z["t"],
            x=z["x"],
            u=z["u"],
            H=z["H"],
            engine_energy=z["engine_energy"] if "engine_energy" in z else None,
            fine_t=z["fine_t"] if "fine_t" in z else None,
            fine_x=z["fine_x"] if "fine_x" in z else None,
            dissipated=z["dissipated"] if "dissipated" in z else None,
        )
