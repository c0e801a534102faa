"""SigintLatch.deferred holds a Ctrl-C to the end of its block, and workers forked inside never see one.

Real signals (``os.kill`` of this process), no mocks: a SIGINT inside the
block raises KeyboardInterrupt once, right after it; none outside the block is
lost; a process forked inside starts with SIGINT blocked, so a Ctrl-C at the
terminal leaves it to the parent to stop.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from xval.harness.interrupts import SigintLatch


def _blocked_in(pid: int) -> bool:
    """Whether SIGINT is blocked in process ``pid`` (its /proc status ``SigBlk`` mask)."""
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("SigBlk:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    raise AssertionError("no SigBlk line")


def test_a_sigint_inside_the_block_is_raised_after_it():
    steps = []
    with SigintLatch() as latch, pytest.raises(KeyboardInterrupt):
        with latch.deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the signal has arrived: held, not raised
            steps.append("block finished")
        steps.append("after the block")  # not reached: raised as the block ends
    assert steps == ["block finished"]
    assert latch.fired
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_sigint_outside_the_block_is_raised_at_once():
    with SigintLatch() as latch:
        with latch.deferred():
            pass
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # interrupted long before this ends
    assert latch.fired


def test_nested_blocks_raise_once_at_the_outer_end():
    seen = []
    with SigintLatch() as latch, pytest.raises(KeyboardInterrupt):
        with latch.deferred():
            with latch.deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
            seen.append("inner ended without raising")
    assert seen == ["inner ended without raising"]


def test_a_process_forked_inside_has_sigint_blocked_and_the_parent_not():
    with SigintLatch() as latch:
        with latch.deferred():
            pid = os.fork()
            if pid == 0:  # the child: wait to be inspected, then leave without Python's cleanup
                time.sleep(2.0)
                os._exit(0)
        assert not _blocked_in(os.getpid())
        try:
            assert _blocked_in(pid)
            os.kill(pid, signal.SIGINT)  # ignored while blocked: the child is still there
            time.sleep(0.1)
            assert os.waitpid(pid, os.WNOHANG) == (0, 0)
        finally:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
