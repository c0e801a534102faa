"""Faults injected one at a time into short comparisons.

Each run: ``duration=0.5``, ``static_states=0``, MCAP on, a tmp output folder.
An engine that raises, returns NaN or overruns its budget is recorded
("failed" / "diverged" / "failed: timeout") while the others finish; a full
disk and SIGINT leave complete files or none, never a truncated file under
its final name, never a ``.tmp`` folder, and the previous run intact.
(Two processes deriving the same fresh description at once: see
tests/test_cache.py::test_two_processes_derive_the_same_fresh_description.)
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from xval.harness.cli import main

pytest.importorskip("mujoco")
pytest.importorskip("pybullet")

ROOT = Path(__file__).resolve().parents[1]
BASE_ARGS = ["--duration", "0.5", "--static-states", "0", "--scenario", "passive"]


def _compare(capsys, out: Path, *extra: str, engines: str = "reference,mujoco,bullet"):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--out", str(out), "--engines", engines, *BASE_ARGS, *extra])
    o, e = capsys.readouterr()
    assert "Traceback" not in o + e, e
    return exc.value.code, o, e


def _assert_clean(folder: Path) -> None:
    """No temporary or trash folder/file next to or inside the run folder; every report.json parses."""
    parent = folder.parent
    leftovers = [p.name for p in parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert not leftovers, leftovers
    if folder.exists():
        inner = [str(p) for p in folder.rglob("*") if ".tmp-" in p.name]
        assert not inner, inner
        for rep in folder.rglob("report.json"):
            json.loads(rep.read_text())


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """Derive the model once so every run below spends its time simulating."""
    from xval.symbolic.model import DEFAULT_ROBOT, load_model

    load_model(DEFAULT_ROBOT)


def test_engine_raising_partway(warm, tmp_path, capsys, monkeypatch):
    from xval.harness.engines.bullet import BulletEngine

    real = BulletEngine.step
    calls = [0]

    def flaky(self, n=1):
        calls[0] += 1
        if calls[0] > 20:
            raise RuntimeError("injected fault: bullet step 21")
        return real(self, n)

    monkeypatch.setattr(BulletEngine, "step", flaky)
    out = tmp_path / "run"
    code, o, e = _compare(capsys, out)
    assert code == 1
    rep = json.loads((out / "report.json").read_text())
    b = rep["engines"]["bullet"]
    assert b["status"] == "failed" and "injected fault: bullet step 21" in b["reason"]
    assert not b["verdict"]["agrees"]
    assert rep["engines"]["mujoco"]["status"] == "ok" and rep["engines"]["reference"]["status"] == "ok"
    assert (out / "passive.mcap").stat().st_size > 0
    _assert_clean(out)


def test_engine_returning_nan(warm, tmp_path, capsys, monkeypatch):
    from xval.harness.engines.mujoco import MujocoEngine

    real = MujocoEngine.state
    calls = [0]

    def poisoned(self):
        q, qd = real(self)
        calls[0] += 1
        if calls[0] > 30:
            qd = qd.copy()
            qd[1] = np.nan
        return q, qd

    monkeypatch.setattr(MujocoEngine, "state", poisoned)
    out = tmp_path / "run"
    code, o, e = _compare(capsys, out)
    assert code == 1
    rep = json.loads((out / "report.json").read_text())
    m = rep["engines"]["mujoco"]
    assert m["status"] == "diverged", m["status"]
    assert rep["engines"]["mujoco"]["scenarios"]["passive"]["diverged_at_s"] is not None
    assert rep["engines"]["bullet"]["status"] == "ok"
    _assert_clean(out)


def test_tiny_timeout(warm, tmp_path, capsys):
    out = tmp_path / "run"
    code, o, e = _compare(capsys, out, "--timeout", "1e-9", engines="reference,mujoco")
    assert code == 1
    rep = json.loads((out / "report.json").read_text())
    for name in ("reference", "mujoco"):
        ent = rep["engines"][name]
        assert ent["status"] == "failed" and ent["reason"].startswith("timeout"), ent
        assert ent["verdict"]["summary"].startswith("failed: timeout")
    _assert_clean(out)


def _enospc_for(monkeypatch, match):
    """os.replace raises ENOSPC when the destination's name satisfies ``match``."""
    real = os.replace
    hits = []

    def replace(src, dst, *a, **k):
        if match(Path(src), Path(dst)):
            hits.append((str(src), str(dst)))
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    return hits


@pytest.fixture(scope="module")
def previous_run(warm, tmp_path_factory):
    """A complete run folder, copied afresh for each disk-full case."""
    src = tmp_path_factory.mktemp("prev") / "run"
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--out", str(src), "--engines", "reference,mujoco", *BASE_ARGS])
    assert exc.value.code == 0
    return src


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("which", ["report.json", "any-file", "publish"])
def test_disk_full(previous_run, tmp_path, capsys, monkeypatch, which):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(previous_run, out)
    before = _snapshot(out)
    if which == "publish":  # the swap of the complete run with the previous one (harness/run_folder.py)
        import xval.harness.run_folder

        hits = []

        def exchange(tmp, dst):
            hits.append((str(tmp), str(dst)))
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

        monkeypatch.setattr(xval.harness.run_folder, "_exchange", exchange)
    else:
        match = {
            "report.json": lambda s, d: d.name == "report.json",
            "any-file": lambda s, d: True,
        }[which]
        hits = _enospc_for(monkeypatch, match)
    code, o, e = _compare(capsys, out, engines="reference,mujoco")
    monkeypatch.undo()
    assert hits, "the fault was never triggered"
    assert code != 0
    line = [s for s in e.splitlines() if s.startswith("xval: error:")]
    assert len(line) == 1 and "No space left on device" in line[0] and str(out) in line[0], e
    assert _snapshot(out) == before, "the previous run folder changed"
    _assert_clean(out)


def test_disk_full_without_a_previous_run(warm, tmp_path, capsys, monkeypatch):
    out = tmp_path / "fresh"
    _enospc_for(monkeypatch, lambda s, d: d.suffix == ".mcap" or d.name == "report.json")
    code, o, e = _compare(capsys, out, engines="reference,mujoco")
    monkeypatch.undo()
    assert code != 0 and "No space left on device" in e
    assert not out.exists()
    _assert_clean(out)


#: Runs ``xval compare`` after arranging for the command to be sent SIGINT at a
#: chosen point (a real signal, delivered by the kernel): deterministic phases.
#: Inside an engine worker the signal goes to the command (the worker's parent),
#: as a Ctrl-C at the terminal reaches it; workers leave interruption to it.
DRIVER = r"""
import os, signal, sys
from xval.harness import isolation
phase, n = sys.argv[1], int(sys.argv[2])
calls = [0]

def hit():
    calls[0] += 1
    if calls[0] == n:
        os.kill(os.getppid() if isolation._worker["conn"] is not None else os.getpid(), signal.SIGINT)

def wrap(owner, name):
    real = getattr(owner, name)
    def wrapper(*a, **k):
        hit()
        return real(*a, **k)
    setattr(owner, name, wrapper)

if phase == "engine":
    from xval.harness.engines.mujoco import MujocoEngine
    wrap(MujocoEngine, "step")
elif phase == "reference":
    from xval.symbolic.model import CompiledModel
    wrap(CompiledModel, "state_derivative")
elif phase == "writing":
    import xval.harness.compare
    wrap(xval.harness.compare, "write_text")
elif phase == "mcap":  # the first log written here, or waited for from its worker (an overlapped run)
    import xval.harness.mcap_log, xval.harness.mcap_pending
    wrap(xval.harness.mcap_log, "write_scenario_mcap")
    wrap(xval.harness.mcap_pending.PendingMcap, "result")
from xval.harness.cli import main
main(sys.argv[3:])
"""


def _interrupted_run(out: Path, argv_phase: list[str], timeout: float = 40.0):
    cmd = [sys.executable, "-c", DRIVER, *argv_phase, "compare", "--out", str(out), "--engines", "reference,mujoco", "--scenario", "passive", "--duration", "2", "--static-states", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        o, e = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        o, e = proc.communicate()
        pytest.fail(f"the interrupted run did not stop within {timeout:g} s (SIGINT swallowed)")
    return proc.returncode, e


@pytest.mark.parametrize("phase,n", [
    ("engine", 200),
    ("writing", 1),
    ("mcap", 1),
    ("reference", 3000),
])
def test_sigint_at_a_chosen_point(previous_run, tmp_path, phase, n):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(previous_run, out)
    before = _snapshot(out)
    code, e = _interrupted_run(out, [phase, str(n)], timeout=10.0 if phase == "reference" else 40.0)  # a whole run takes ~2 s
    assert code == 130, (code, e)
    assert "Traceback" not in e and "interrupted" in e, e
    assert _snapshot(out) == before  # complete previous files, nothing partial
    _assert_clean(out)


def test_sigint_without_a_previous_run(warm, tmp_path):
    out = tmp_path / "fresh"
    code, e = _interrupted_run(out, ["writing", "1"])
    assert code == 130, e
    assert not out.exists()  # no files rather than partial ones
    _assert_clean(out)


def test_sigint_from_outside_after_2s(previous_run, tmp_path):
    """A plain Ctrl-C from another process, ~2 s in (whatever phase that is)."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(previous_run, out)
    before = _snapshot(out)
    cmd = [sys.executable, "-m", "xval.harness.cli", "compare", "--out", str(out), "--engines", "mujoco,bullet", "--duration", "20", "--static-states", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        o, e = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (proc.returncode, e)
    assert "Traceback" not in e
    assert _snapshot(out) == before
    _assert_clean(out)
