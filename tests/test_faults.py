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

from harness.cli import main

pytest.importorskip("mujoco")
pytest.importorskip("pybullet")

ROOT = Path(__file__).resolve().parents[1]
BASE_ARGS = ["--duration", "0.5", "--static-states", "0", "--scenario", "passive"]
FAULTS_SURVIVED: list[str] = []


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
    from symbolic.model import DEFAULT_ROBOT, load_model

    load_model(DEFAULT_ROBOT)


def test_engine_raising_partway(warm, tmp_path, capsys, monkeypatch):
    from harness.engines.bullet import BulletEngine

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
    FAULTS_SURVIVED.append("engine raises partway")


def test_engine_returning_nan(warm, tmp_path, capsys, monkeypatch):
    from harness.engines.mujoco import MujocoEngine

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
    FAULTS_SURVIVED.append("engine returns NaN")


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
    FAULTS_SURVIVED.append("timeout")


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
    match = {
        "report.json": lambda s, d: d.name == "report.json",
        "any-file": lambda s, d: True,
        "publish": lambda s, d: ".tmp-" in s.name and d.name == "run",  # the final rename of the folder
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
    FAULTS_SURVIVED.append(f"disk full ({which})")


def test_disk_full_without_a_previous_run(warm, tmp_path, capsys, monkeypatch):
    out = tmp_path / "fresh"
    _enospc_for(monkeypatch, lambda s, d: d.suffix == ".mcap" or d.name == "report.json")
    code, o, e = _compare(capsys, out, engines="reference,mujoco")
    monkeypatch.undo()
    assert code != 0 and "No space left on device" in e
    assert not out.exists()
    _assert_clean(out)
    FAULTS_SURVIVED.append("disk full (no previous run)")


@pytest.mark.parametrize("delay", [2.0, 3.0, 4.5])  # s after start: imports, reference, CVODES or an engine
def test_sigint_mid_run(previous_run, tmp_path, delay):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(previous_run, out)
    before = _snapshot(out)
    env = dict(os.environ)
    cmd = [sys.executable, "-m", "harness.cli", "compare", "--out", str(out), "--engines", "reference,mujoco,bullet", "--duration", "20", "--static-states", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(delay)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        o, e = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (proc.returncode, e)
    assert "Traceback" not in e, e
    assert "interrupted" in e
    assert _snapshot(out) == before  # the previous run is untouched: complete files, never partial
    _assert_clean(out)
    FAULTS_SURVIVED.append("SIGINT")


def test_zz_faults_survived():
    print(f"faults survived: {len(FAULTS_SURVIVED)}: {FAULTS_SURVIVED}")
    assert len(FAULTS_SURVIVED) >= 8
