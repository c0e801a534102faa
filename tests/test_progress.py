"""Progress on a terminal only: a pseudo-terminal sees it, a pipe and ``--quiet`` never do."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from xval.harness.progress import Progress, wanted
from xval.harness.sweep_pools import map_local

ROOT = Path(__file__).resolve().parent.parent
#: What a progress line writes: carriage return and erase-line.
MARK = "\r\x1b[2K"


def _run_xval(args: list[str], stderr_tty: bool) -> tuple[int, str]:
    """Run ``python -m xval.harness.cli ARGS`` with stderr on a pseudo-terminal or a pipe; return (exit code, stderr text)."""
    cmd = [sys.executable, "-c", "from xval.harness.cli import main; main()", *args]
    if not stderr_tty:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=300, check=False)
        return p.returncode, p.stderr.decode()
    master, slave = pty.openpty()
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # the slave side closed
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=slave, timeout=300, check=False)
    finally:
        os.close(slave)
        reader.join(timeout=10)
        os.close(master)
    return p.returncode, b"".join(chunks).decode(errors="replace")


def test_wanted_on_a_pseudo_terminal_and_not_on_a_pipe_or_quiet():
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "w", closefd=False) as tty:
            assert wanted(stream=tty)
            assert not wanted(quiet=True, stream=tty)
    finally:
        os.close(slave)
        os.close(master)
    r, w = os.pipe()
    try:
        with os.fdopen(w, "w", closefd=False) as pipe:
            assert not wanted(stream=pipe)
    finally:
        os.close(r)
        os.close(w)


@given(st.lists(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=20), max_size=8))
def test_progress_counts_each_step_and_clears_its_line(msgs):
    buf = io.StringIO()
    with Progress("sweep", total=len(msgs) or None, stream=buf) as p:
        for m in msgs:
            p(m)
    text = buf.getvalue()
    assert text.count(f"{MARK}xval sweep") == len(msgs)
    for k, m in enumerate(msgs, 1):
        assert f"[{k}/{len(msgs)}] {m}" in text
    assert text.endswith(MARK) if msgs else text == ""


def test_disabled_progress_writes_nothing():
    buf = io.StringIO()
    with Progress("identify", total=3, enabled=False, stream=buf) as p:
        p("a")
        p("b")
    assert buf.getvalue() == ""


def _double(job: dict) -> dict:
    return {"key": job["k"], "v": 2 * job["k"]}


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_map_local_reports_each_finished_job(n_jobs):
    seen: list[tuple[int, str]] = []
    out = map_local(_double, [{"k": k} for k in range(5)], n_jobs, on_done=lambda k, r: seen.append((k, r["key"])))
    assert [r["v"] for r in out] == [0, 2, 4, 6, 8]
    assert [k for k, _ in seen] == [1, 2, 3, 4, 5]
    assert sorted(key for _, key in seen) == [0, 1, 2, 3, 4]


def test_cli_progress_on_a_terminal_only(pendulum_model):
    """derive (cache warm) on a pseudo-terminal shows progress; piped or with --quiet it shows none."""
    code, err = _run_xval(["derive"], stderr_tty=True)
    assert code == 0, err
    assert MARK + "xval derive" in err and "paper check" in err
    code, err = _run_xval(["derive"], stderr_tty=False)
    assert code == 0, err
    assert "\r" not in err and "\x1b" not in err and "xval derive" not in err
    code, err = _run_xval(["derive", "--quiet"], stderr_tty=True)
    assert code == 0, err
    assert "\r" not in err and "\x1b" not in err and "xval derive" not in err


def test_sweep_reports_its_reference_runs_and_each_cell(pendulum_model):
    from xval.harness.sweep import SweepOptions, run_sweep

    msgs: list[str] = []
    rep = run_sweep(SweepOptions(jobs=1, engines=("mujoco",), integrators=("euler",), substeps=(2, 4), scenarios=("passive",), duration=0.3, lockstep=False, write=False, out=None, progress=msgs.append))
    n = rep["grid"]["cells"]
    assert "reference run: passive" in msgs
    assert [m.split(":")[0] for m in msgs if m.startswith("cell ")] == [f"cell {k}/{n}" for k in range(1, n + 1)]


def test_identify_reports_each_stage_and_engine(pendulum_model):
    from xval.harness.identify import identify

    msgs: list[str] = []
    identify(engines=("mujoco",), model="dynamic", noise=(), duration=1.0, max_iter=2, progress=msgs.append)
    assert any("excitation trajectory" in m for m in msgs)
    assert "mujoco: running the excitation" in msgs and any(m.startswith("mujoco: identifying") for m in msgs)
