"""Ctrl-C stops an overlapped ``xval compare`` cleanly, whenever it comes.

The default run overlaps its work (:attr:`xval.harness.compare.CompareOptions.overlap`):
engine workers, a plot worker, one MCAP worker per scenario and a static-check
worker.  A SIGINT is sent to the command at several moments, from the very
start (its modules still importing) to the middle of the run, either to the
command alone (``kill -INT``) or to its whole process group (Ctrl-C at a
terminal, which every worker receives too).  Each time the command must exit
130 with "interrupted" and no traceback, within a bound; leave no process of
its group alive; and leave the previous run folder byte for byte as it was,
with no temporary folder or file beside or inside it.  A SIGTERM (a CI job's
timeout) is held to the same, with exit 143 and "terminated".
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The command as ``python -m xval.harness.cli`` runs it, after a "ready" line once Python
#: itself is up (a SIGINT before that is the interpreter's, not xval's, to handle).
#: A process started in the background by a shell inherits SIGINT ignored; the
#: command's own handler is restored first.
DRIVER = r"""
import os, runpy, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as from a terminal, even when pytest was started with it ignored
signal.signal(signal.SIGTERM, signal.SIG_DFL)
import xval, xval.harness
os.write(1, b"ready\n")
sys.argv = ["xval", *sys.argv[1:]]
runpy.run_module("xval.harness.cli", run_name="__main__", alter_sys=True)
"""

#: Long enough that every delay below lands inside the run, short enough for a test.
ARGS = ["--duration", "6", "--quiet"]

#: A run must stop this long after the SIGINT, s (it takes well under 2 s on an idle machine).
STOP_S = 30.0


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _session_alive(sid: int) -> list[str]:
    """The live (not zombie) processes of session ``sid``, as ``pid command``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:120]
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[3]) == sid and fields[0] != "Z":
            out.append(f"{entry.name} {cmd}")
    return out


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory):
    """A complete short run folder (the one an interrupted run must leave untouched)."""
    from xval.harness.compare import CompareOptions, run_compare

    out = tmp_path_factory.mktemp("previous") / "run"
    run_compare(CompareOptions(out=out, scenarios=("passive",), duration=0.5, static_states=10))
    assert (out / "report.json").is_file() and (out / "passive.mcap").is_file()
    return out


def test_the_default_run_is_the_overlapped_one():
    from xval.harness.compare import CompareOptions

    assert CompareOptions().overlap is True


@pytest.mark.parametrize("to_group", [False, True], ids=["to-command", "to-group"])
@pytest.mark.parametrize("delay", [0.1, 0.3, 0.6, 1.2, 2.0, 3.0])
def test_sigint_leaves_the_previous_run_and_no_process(previous_run, tmp_path, delay, to_group):
    _stop_and_check(previous_run, tmp_path, delay, to_group, signal.SIGINT, 130, "interrupted")


@pytest.mark.parametrize("to_group", [False, True], ids=["to-command", "to-group"])
@pytest.mark.parametrize("delay", [0.1, 0.6, 2.0])
def test_sigterm_stops_it_as_ctrl_c_does_with_exit_143(previous_run, tmp_path, delay, to_group):
    # a CI job's timeout, or kill: the same cleanup, the status a shell reports for SIGTERM
    _stop_and_check(previous_run, tmp_path, delay, to_group, signal.SIGTERM, 143, "terminated")


def _stop_and_check(previous_run, tmp_path, delay: float, to_group: bool, sig: int, code: int, word: str) -> None:
    out = tmp_path / "run"
    shutil.copytree(previous_run, out)
    before = _snapshot(out)
    cmd = [sys.executable, "-c", DRIVER, "compare", "--out", str(out), *ARGS]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)  # its own process group, as a terminal gives a command
    try:
        assert proc.stdout is not None and proc.stdout.readline() == b"ready\n"
        time.sleep(delay)
        assert proc.poll() is None, "the run ended before the signal: lengthen ARGS' --duration"
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"still running {STOP_S:g} s after the signal; alive: {_session_alive(proc.pid)}")
        alive = _session_alive(proc.pid)  # right as the command has exited
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever it left, so that a failure leaves nothing running
        except ProcessLookupError:
            pass
    text = err.decode(errors="replace")
    assert proc.returncode == code, (proc.returncode, text[-3000:])
    assert word in text and "Traceback" not in text, text[-3000:]
    assert alive == [], alive
    assert _snapshot(out) == before  # the previous files, complete; nothing partial
    leftovers = [p.name for p in out.parent.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert leftovers == [] and not [p for p in out.rglob("*") if ".tmp-" in p.name]
