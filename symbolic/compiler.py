"""Compilation of a cache entry's C sources into ``model-<hash>.so``.

Every translation unit (:class:`xval.symbolic.codegen.Unit`) is compiled to an
object file in parallel (at most one compiler per core), then all are linked
into one shared library.  If the CPython entry points cannot be compiled (no
``Python.h`` or numpy headers), the library is linked without them and is
called through ``ctypes`` instead; the reason is returned.

Flags, and why (measured by ``benchmarks/bench_symbolic.py`` on the 12-joint
chain of ``benchmarks/chains.py``: CasADi 3.8 code, gcc 12, a shared 2-core
machine; the PUMA 560 for run time):

* one file holding every compiled function takes 1.4 s at ``-O0``, 4.2 s at
  ``-O1``, 7.8 s at ``-O2`` and 8.3 s at ``-O3``; the code runs as fast at
  ``-O1`` as at ``-O2`` or ``-O3`` (PUMA forward dynamics 0.22, 0.23, 0.23 us:
  straight-line arithmetic leaves those levels nothing to do) and 3x slower at
  ``-O0`` (0.69 us).
* ``-Og`` for the hot functions (:data:`xval.symbolic.codegen.HOT_LEVEL`): on
  large functions gcc's ``-O1`` spends most of its time in register allocation
  (``-ftime-report`` on the 42 000-instruction forward dynamics of Talos, 38 DOF:
  19.5 s of CPU, 10.4 s of it "LRA hard reg assignment"); ``-Og`` compiles it in
  8.1 s, and its code runs as fast (7-DOF arm forward dynamics 0.42 us against
  0.45 us at ``-O1`` and 1.41 us at ``-O0``; Solo12, 18 DOF: 2.0 us against
  3.0 and 7.3 us), with the same numbers (no level changes IEEE rounding here).
  ``-O0`` for the Coriolis matrix (called rarely).  A and B (eq. 6) are not
  compiled at all (CasADi, built on first use): at 162 000 and 74 000
  instructions on Talos they took 6 + 11 s at ``-O0`` (68 + 18 s at ``-O1``).
* Past :data:`xval.symbolic.codegen.DEFER_ABOVE` instructions, forward
  dynamics, the Coriolis matrix and the dynamic regressor go to a second
  library compiled on first use (a static check needs only M, F and the
  energies); Talos compiles 11 s of CPU (forward dynamics) less cold.
* Splitting alone does not shorten compilation (per-function files at ``-O1``:
  4.3 s summed, against 4.2 s for one file: each file pays the compiler's
  start-up); it lets the units compile in parallel, one level each.  As
  built (two hot units, one cold, the kernel table and the CPython entry
  points, two at a time) the units compile in parallel on two cores.
* ``-ffp-contract=off``: no fused multiply-add contraction, so that the
  compiled code rounds exactly like CasADi's own evaluator (the fallback).
* the vector kernels (:mod:`xval.symbolic.vector_kernel`, ``vector.c``) are
  compiled for their instruction set (``-mavx2``), called only where the CPU
  has it, and linked with ``-lmvec`` when the fast trigonometry is in; if
  they do not compile the library is linked without them (weak symbols: the
  scalar loop).
* ``-fvisibility=hidden``: only the flat entry points and the module's
  ``PyInit`` are exported; CasADi's function names (``M``, ``F``, ``fd``)
  can never clash with another library's.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sysconfig
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # not at run time: symbolic.codegen imports casadi, and find_compiler runs on warm loads
    from xval.symbolic.codegen import Unit

COMMON_FLAGS = ("-fPIC", "-fvisibility=hidden", "-ffp-contract=off")


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``), or None."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return cand
    return None


def python_includes() -> list[str]:
    """``-I`` flags for ``Python.h`` and numpy's headers."""
    import numpy as np

    return ["-I" + sysconfig.get_paths()["include"], "-I" + np.get_include()]


def _command(cc: str, unit: "Unit", obj: Path) -> list[str]:
    extra = python_includes() if unit.python else []
    return [cc, unit.level, *COMMON_FLAGS, *unit.flags, *extra, "-c", "-o", str(obj), str(unit.path)]


def cpu_flags() -> set[str]:
    """The instruction-set flags of this CPU (``/proc/cpuinfo``; empty where it cannot be read)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def has_libmvec(cc: str) -> bool:
    """Whether ``cc`` links glibc's vector math library (``-lmvec``): it knows where ``libmvec.so`` is."""
    try:
        proc = subprocess.run([cc, "-print-file-name=libmvec.so"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    found = proc.stdout.strip()
    return proc.returncode == 0 and os.path.isabs(found) and os.path.exists(found)


def compile_units(units: list["Unit"], cc: str, jobs: int | None = None) -> tuple[Path, str, dict[str, float], dict[str, str]]:
    """Compile ``units`` and link ``model.so`` next to them.

    Returns
    -------
    library : Path
        ``model.so``.
    python_problem : str
        Why the CPython entry points are missing (``""`` if they are in).
    seconds : dict
        Wall time per unit and for the link, s.
    left_out : dict
        Optional units (the vector kernels) that did not compile and are not
        in the library: file name -> the compiler's first error.

    Raises
    ------
    RuntimeError
        With the compiler's message if a unit other than the CPython entry
        points fails, or the link fails.
    """
    folder = units[0].path.parent.resolve()
    jobs = max(1, jobs or os.cpu_count() or 1)
    seconds: dict[str, float] = {}
    objs: dict["Unit", Path] = {}
    failed: dict["Unit", str] = {}
    logs: list[Path] = []
    pending = list(units)
    running: list[tuple["Unit", subprocess.Popen, float, list[str]]] = []
    # absolute paths and cwd= for the compiler's scratch files: the process's cwd is never changed
    while pending or running:
        while pending and len(running) < jobs:
            u = pending.pop(0)
            obj = folder / f".{u.path.stem}.o"
            cmd = _command(cc, u, obj)
            log = folder / f".{u.path.stem}.log"  # a file, not a pipe: a long message never blocks the compiler
            try:
                with open(log, "w") as fh:
                    proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=folder)
            except OSError as exc:  # the compiler cannot be started: a compilation failure, not a cache one
                _reap(running)
                _cleanup([log])
                raise RuntimeError(f"{cc} cannot be run: {exc.strerror or exc}") from None
            objs[u] = obj
            logs.append(log)
            running.append((u, proc, time.perf_counter(), cmd))
        done = next((r for r in running if r[1].poll() is not None), None)
        if done is None:
            time.sleep(0.002)
            continue
        running.remove(done)
        u, proc, t0, cmd = done
        seconds[u.path.name] = time.perf_counter() - t0
        if proc.returncode != 0:
            err = (folder / f".{u.path.stem}.log").read_text(errors="replace")
            failed[u] = f"{' '.join(cmd)} failed:\n{err[-2000:]}"
    _cleanup(logs)
    hard = [msg for u, msg in failed.items() if not (u.python or u.optional)]
    if hard:
        _cleanup(objs.values())
        raise RuntimeError(hard[0])
    python_problem = next((_first_error(msg) for u, msg in failed.items() if u.python), "")
    # left out of the library: the entry points fall back to the scalar loop
    left_out = {u.path.name: _first_error(msg) for u, msg in failed.items() if u.optional}
    partial = folder / ".model.so.partial"  # renamed into place only when complete
    linked = [u for u in units if u not in failed]
    libs = [lib for u in linked for lib in u.libs]
    link = [cc, "-shared", "-o", str(partial), *(str(objs[u]) for u in linked), *dict.fromkeys(libs), "-lm"]
    t0 = time.perf_counter()
    proc = subprocess.run(link, capture_output=True, text=True, cwd=folder)
    seconds["link"] = time.perf_counter() - t0
    _cleanup(objs.values())
    if proc.returncode != 0:
        partial.unlink(missing_ok=True)
        raise RuntimeError(f"{' '.join(link)} failed:\n{proc.stderr[-2000:]}")
    # The library's name carries its content hash: CPython keeps an extension
    # module loaded from a path for the life of the process and hands it back
    # for the same path, so a path must never hold two different libraries (a
    # rebuilt or replaced cache entry would otherwise be served the old one).
    out = folder / f"model-{hashlib.sha256(partial.read_bytes()).hexdigest()[:16]}.so"
    os.replace(partial, out)
    return out, python_problem, seconds, left_out


def _first_error(message: str) -> str:
    """The compiler's first ``error`` line of ``message`` (else its last line)."""
    lines = [ln.strip() for ln in message.splitlines() if ln.strip()]
    return next((ln for ln in lines if "error" in ln), lines[-1] if lines else "")


def _reap(running: list) -> None:
    for _, proc, _, _ in running:
        proc.kill()
        proc.wait()


def _cleanup(paths) -> None:
    for p in paths:
        Path(p).unlink(missing_ok=True)
