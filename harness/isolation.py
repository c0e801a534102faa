"""Engine jobs in a forked worker process: a native crash, abort or hang is that engine's failure, never xval's.

:func:`run_isolated` forks a worker (``multiprocessing`` with the ``fork``
context, so the worker inherits the compiled model and the imported engines
and nothing is re-imported or pickled on the way in), runs one job there
(load a model in an engine, then simulate or query it) and returns the job's
picklable result.  When the worker does not return, the job raises
:class:`EngineFailed` with the reason:

* ``crashed: SIGSEGV (signal 11) in the engine process`` (any fatal signal);
* ``aborted (SIGABRT) in the engine process``;
* ``exited with status 3 in the engine process, without a result``;
* ``hung: no progress for 120 s; the engine process was stopped`` (the job
  calls :func:`heartbeat` as it progresses; see :data:`STALL_S`);
* ``timeout: exceeded --timeout 2 s of wall time; the engine process was
  stopped`` (the parent kills the worker :data:`GRACE_S` after the budget,
  however long a single engine step is).

An exception the job raises is raised again in the caller, with its type and
attributes (a :class:`xval.symbolic.errors.DescriptionError` stays one), so the
callers keep the meaning they had in-process.  A ``KeyboardInterrupt`` in the
worker is raised in the caller; one in the caller kills the worker first.  Workers
forked by ``xval compare`` start with SIGINT blocked (:mod:`xval.harness.interrupts`):
there the parent alone takes a Ctrl-C and stops them.

``XVAL_IN_PROCESS=1`` runs every job in xval's own process instead (for a
debugger or a profiler); so does a job started from inside a worker.  Off
Linux/macOS (no ``fork``) jobs also run in-process.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import pickle
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from xval.symbolic.errors import XvalError

T = TypeVar("T")

#: Environment variable: ``1`` runs engine jobs in xval's own process.
IN_PROCESS_ENV = "XVAL_IN_PROCESS"
#: A worker that sends no heartbeat for this long is hung, s.  One control
#: interval of the default run takes about a millisecond; a heartbeat is sent
#: at least every 1000 engine steps (see harness.simulate).
STALL_S = 120.0
#: After its ``--timeout`` budget a worker gets this long to stop itself (its
#: own check returns the trajectory so far) before it is killed, s.
GRACE_S = 0.5
#: Heartbeats closer together than this are not sent, s.
_BEAT_EVERY_S = 0.2

_worker: dict[str, Any] = {"conn": None, "last": 0.0}


@dataclass(frozen=True)
class Failure:
    """Why an engine job did not return.

    Attributes
    ----------
    kind : str
        ``crashed``, ``aborted``, ``exited``, ``hung`` or ``timeout``.
    reason : str
        One line for the report, e.g. ``crashed: SIGSEGV (signal 11) in the engine process``.
    wall_s : float
        Wall time from the fork to the worker's end, s.
    """

    kind: str
    reason: str
    wall_s: float


class EngineFailed(XvalError):
    """An engine job crashed, aborted, exited, hung or overran its budget in its worker process.

    Callers record it as that engine's failure; if one ever reaches the
    command line it is a discrepancy (exit 1), not a crash of xval.
    """

    exit_code = 1

    def __init__(self, failure: Failure) -> None:
        self.failure = failure
        self.kind = failure.kind
        self.reason = failure.reason
        super().__init__(failure.reason)


def isolation_enabled() -> bool:
    """True when jobs run in a worker.

    That is: ``fork`` exists, ``XVAL_IN_PROCESS`` is not set, this is not
    already a worker, and this is not a daemonic process (a Dask worker, which
    may not have children; it is itself a separate process whose loss Dask
    reports as that task's failure).
    """
    if os.environ.get(IN_PROCESS_ENV, "").strip() not in ("", "0"):
        return False
    if _worker["conn"] is not None or mp.current_process().daemon:
        return False
    return "fork" in mp.get_all_start_methods()


def heartbeat() -> None:
    """Tell the parent that the job progresses (a no-op outside a worker; cheap, rate-limited)."""
    conn = _worker["conn"]
    if conn is None:
        return
    now = time.monotonic()
    if now - _worker["last"] >= _BEAT_EVERY_S:
        _worker["last"] = now
        conn.send(("beat",))


def send_part(obj: Any) -> None:
    """Send one partial result of the job to the parent (:meth:`IsolatedJob.next_part`); outside a worker, an error."""
    conn = _worker["conn"]
    if conn is None:
        raise RuntimeError("send_part() outside a worker: a job run in-process has no parent to send to")
    conn.send(("part", obj))
    _worker["last"] = time.monotonic()  # a part is progress: the next heartbeat can wait


def preload_engine(name: str) -> None:
    """Import an engine's adapter in this process, so that every worker inherits it (errors are left to the job)."""
    try:
        from xval.harness.engines import _adapter_class

        _adapter_class(name)
    except Exception:  # unavailable or unknown: the job reports it with its reason
        pass


def _flush() -> None:
    """Flush Python's stdout and stderr buffers (closed or replaced streams are skipped)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass


# ---------------------------------------------------------------------- worker side
def _pack_exception(exc: BaseException) -> tuple[Any, ...]:
    """The exception as (class, args, attributes, text), or by name when its class cannot be pickled."""
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=8))
    state = {k: v for k, v in vars(exc).items() if not k.startswith("__")}
    try:
        blob = pickle.dumps((type(exc), exc.args, state))
        pickle.loads(blob)
        return ("raised", blob, f"{type(exc).__name__}: {exc}", tb)
    except Exception:
        return ("raised", None, f"{type(exc).__name__}: {exc}", tb)


def _child(conn: Any, fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
    _worker["conn"] = conn
    _worker["last"] = 0.0
    # A Ctrl-C at the terminal reaches the whole process group: the worker
    # stops with KeyboardInterrupt and says so, the parent stops everything.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    # SIGTERM ends a worker as it would any process (the command's own handler, which
    # turns it into a Ctrl-C of the command, is not the worker's): an engine failure
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    code = 0
    try:
        try:
            msg: tuple[Any, ...] = ("ok", fn(*args, **kwargs))
        except KeyboardInterrupt:
            msg = ("interrupted",)
        except BaseException as exc:  # every other exception is the caller's to handle
            msg = _pack_exception(exc)
        try:
            conn.send(msg)
        except Exception as exc:  # the result cannot be pickled: say so rather than vanish
            conn.send(_pack_exception(TypeError(f"the engine job's result cannot be sent back: {type(exc).__name__}: {exc}")))
    except BaseException:
        code = 70
    finally:
        _flush()
        os._exit(code)  # no atexit handlers, no parent buffers flushed twice


# ---------------------------------------------------------------------- parent side
def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def _death(exitcode: int | None, wall: float) -> Failure:
    if exitcode is not None and exitcode < 0:
        num = -exitcode
        name = _signal_name(num)
        if num == signal.SIGABRT:
            return Failure("aborted", "aborted (SIGABRT) in the engine process", wall)
        return Failure("crashed", f"crashed: {name} (signal {num}) in the engine process", wall)
    return Failure("exited", f"exited with status {exitcode} in the engine process, without a result", wall)


def _reraise(msg: tuple[Any, ...]) -> None:
    _, blob, text, tb = msg
    exc: BaseException
    if blob is not None:
        cls, args, state = pickle.loads(blob)
        exc = cls.__new__(cls)
        exc.args = args
        try:
            vars(exc).update(state)
        except TypeError:
            pass
    else:
        exc = RuntimeError(text)
    exc.add_note("raised in the engine worker process:\n" + tb.rstrip())
    raise exc


def _kill(proc: Any) -> None:
    if proc.is_alive():
        proc.kill()
    proc.join()


def run_isolated(
    fn: Callable[..., T],
    *args: Any,
    timeout_s: float | None = None,
    stall_s: float | None = None,
    **kwargs: Any,
) -> T:
    """Run ``fn(*args, **kwargs)`` in a forked worker and return its result.

    Parameters
    ----------
    fn : callable
        The job; its result must be picklable.  Long jobs call :func:`heartbeat`.
    timeout_s : float, optional
        Wall-time budget, s: the worker is killed ``GRACE_S`` after it.
    stall_s : float, optional
        Longest silence between heartbeats, s (default :data:`STALL_S`).

    Raises
    ------
    EngineFailed
        When the worker crashed, aborted, exited, hung or overran the budget.
    KeyboardInterrupt
        When either process was interrupted (the worker is killed).
    Exception
        Whatever ``fn`` raised, raised again here.
    """
    return start_isolated(fn, *args, timeout_s=timeout_s, stall_s=stall_s, **kwargs).result()


class IsolatedJob:
    """An engine job running in its own forked worker; :meth:`result` waits for it.

    Several jobs may run at once (each in its own process); their results do
    not depend on the order in which they are collected.
    """

    def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any], timeout_s: float | None, stall_s: float | None) -> None:
        self._inline: tuple[Any, ...] | None = None
        if not isolation_enabled():
            self._fn, self._args, self._kwargs = fn, args, kwargs
            self._inline = ()
            return
        self.timeout_s = timeout_s
        self.stall = STALL_S if stall_s is None else float(stall_s)
        ctx = mp.get_context("fork")
        self._conn, child_conn = ctx.Pipe(duplex=False)
        _flush()  # else the worker would inherit, and could print again, what is still buffered
        self._proc = ctx.Process(target=_child, args=(child_conn, fn, args, kwargs), name="xval-engine")
        self.start = time.monotonic()
        self._last_beat = self.start
        self._parts: list[Any] = []  # sent with send_part, read by result() before next_part() asked
        self._final: tuple[Any, ...] | None = None  # the worker's last message, once read
        # Objects that exist now are left out of the worker's garbage collections,
        # so that it does not touch (and copy) every page it inherited.
        gc.freeze()
        try:
            self._proc.start()
        finally:
            gc.unfreeze()
        child_conn.close()  # the worker's end: EOF here when it dies

    def _next(self) -> tuple[Any, ...]:
        """The worker's next message other than a heartbeat, waiting within the job's clocks.

        Raises :class:`EngineFailed` when the worker dies (it is reaped),
        overruns its budget or hangs (it is killed).
        """
        proc, conn, start, stall, timeout_s = self._proc, self._conn, self.start, self.stall, self.timeout_s
        deadline = None if timeout_s is None else start + float(timeout_s) + GRACE_S
        while True:
            # first what the worker already sent (heartbeats queue up while
            # another job is being waited for), then the clocks
            while conn.poll(0):
                try:
                    got = conn.recv()
                except (EOFError, OSError):  # the worker died without a result
                    proc.join()
                    raise EngineFailed(_death(proc.exitcode, time.monotonic() - start)) from None
                if got[0] != "beat":
                    self._last_beat = time.monotonic()
                    return got  # type: ignore[no-any-return]
                self._last_beat = time.monotonic()
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                _kill(proc)
                raise EngineFailed(Failure("timeout", f"timeout: exceeded --timeout {timeout_s:g} s of wall time; the engine process was stopped", time.monotonic() - start))
            if now - self._last_beat >= stall:
                _kill(proc)
                raise EngineFailed(Failure("hung", f"hung: no progress for {stall:g} s; the engine process was stopped", time.monotonic() - start))
            wait = min(x for x in (0.25, (deadline or now + 1.0) - now, self._last_beat + stall - now))
            conn.poll(max(wait, 0.0))

    def next_part(self) -> Any:
        """Wait for the next object the worker sent with :func:`send_part`, in order.

        Raises what :meth:`result` raises when the job ends, fails or is
        interrupted before sending another part (the worker is not left
        running), and ``RuntimeError`` when it returned without one.
        """
        if self._parts:
            return self._parts.pop(0)
        if self._final is None:
            try:
                msg = self._next()
            except BaseException:  # KeyboardInterrupt included: never leave a worker behind
                _kill(self._proc)
                self._conn.close()
                raise
            if msg[0] == "part":
                return msg[1]
            self._final = msg
        self.result()  # raises the job's failure or exception
        raise RuntimeError("the job returned without sending another part")

    def result(self) -> Any:
        """Wait for the job and return its result (see :func:`run_isolated` for what it raises); parts not yet read are kept for :meth:`next_part`."""
        if self._inline is not None:
            return self._fn(*self._args, **self._kwargs)
        proc, conn = self._proc, self._conn
        msg = self._final
        try:
            while msg is None:
                got = self._next()
                if got[0] == "part":
                    self._parts.append(got[1])
                else:
                    msg = got
            self._final = msg
            proc.join()
        except BaseException:  # KeyboardInterrupt included: never leave a worker behind
            _kill(proc)
            raise
        finally:
            conn.close()
        if msg[0] == "ok":
            return msg[1]
        if msg[0] == "interrupted":
            raise KeyboardInterrupt
        _reraise(msg)
        raise AssertionError("unreachable")

    def cancel(self) -> None:
        """Stop the worker if it is still running (for a caller that gives up on the job)."""
        if self._inline is None:
            _kill(self._proc)
            self._conn.close()


def start_isolated(
    fn: Callable[..., T],
    *args: Any,
    timeout_s: float | None = None,
    stall_s: float | None = None,
    **kwargs: Any,
) -> IsolatedJob:
    """Fork a worker for ``fn(*args, **kwargs)`` and return at once; ``.result()`` waits (see :func:`run_isolated`).

    With isolation off (:func:`isolation_enabled`) the job runs when
    ``.result()`` is called, in this process.
    """
    return IsolatedJob(fn, args, kwargs, timeout_s, stall_s)
