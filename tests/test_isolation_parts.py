"""A worker job that streams partial results (``send_part`` / ``IsolatedJob.next_part``), and what its failures become."""

from __future__ import annotations

import os
import signal
import time

import pytest

from xval.harness.isolation import EngineFailed, heartbeat, send_part, start_isolated
from xval.symbolic.errors import DescriptionError


def _parts(n: int, then: str = "return") -> int:
    for i in range(n):
        heartbeat()
        send_part(("part", i, [i] * (i + 1)))
        heartbeat()
    if then == "raise":
        raise DescriptionError("robot.toml", "links[0].mass", "a positive number")
    if then == "crash":
        os.kill(os.getpid(), signal.SIGKILL)
    if then == "hang":
        time.sleep(60)
    return n


def test_parts_arrive_in_order_and_the_job_returns():
    job = start_isolated(_parts, 5)
    got = [job.next_part() for _ in range(5)]
    assert got == [("part", i, [i] * (i + 1)) for i in range(5)]
    assert job.result() == 5


def test_result_first_keeps_the_parts_for_next_part():
    job = start_isolated(_parts, 3)
    assert job.result() == 3
    assert [job.next_part()[1] for _ in range(3)] == [0, 1, 2]
    with pytest.raises(RuntimeError, match="without sending another part"):
        job.next_part()


def test_a_job_that_ends_without_another_part_says_so():
    job = start_isolated(_parts, 1)
    assert job.next_part()[1] == 0
    with pytest.raises(RuntimeError, match="without sending another part"):
        job.next_part()


def test_an_exception_after_some_parts_is_raised_again_with_its_type():
    job = start_isolated(_parts, 2, "raise")
    assert [job.next_part()[1] for _ in range(2)] == [0, 1]
    with pytest.raises(DescriptionError, match="links\\[0\\].mass"):
        job.next_part()


def test_a_crash_after_some_parts_is_the_jobs_failure():
    job = start_isolated(_parts, 2, "crash")
    assert [job.next_part()[1] for _ in range(2)] == [0, 1]
    with pytest.raises(EngineFailed, match="SIGKILL"):
        job.next_part()


def test_a_silent_worker_is_hung_and_stopped():
    job = start_isolated(_parts, 1, "hang", stall_s=1.0)
    assert job.next_part()[1] == 0
    t = time.monotonic()
    with pytest.raises(EngineFailed, match="hung: no progress for 1 s"):
        job.next_part()
    assert time.monotonic() - t < 10
    assert not job._proc.is_alive()


def test_send_part_outside_a_worker_is_refused():
    with pytest.raises(RuntimeError, match="outside a worker"):
        send_part(1)
