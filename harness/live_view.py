"""Live view: the MCAP log's topics streamed to Foxglove over its WebSocket protocol.

The server is the official ``foxglove-sdk`` (:func:`foxglove.start_server`), bound to
127.0.0.1 unless told otherwise.  The SDK 0.30 server accepts the WebSocket
subprotocols ``foxglove.sdk.v1`` and ``foxglove.sdk.v1.1`` and refuses the older name
``foxglove.websocket.v1`` (HTTP 400).  It sends the
same topics, schemas and message bytes as the scenario's MCAP file
(:func:`xval.harness.mcap_write.scenario_log`), each at its log time (the simulation time,
from 0 s), and broadcasts that time (``Capability.Time``) so that Foxglove's clock
is the simulation clock.

* ``xval compare --live``: the simulators return whole trajectories, so each scenario
  is streamed as soon as all its simulators are done, in a background thread, paced
  at real time (1 s of simulation per second) while the next scenario runs.
* ``xval view RUN``: replays a run folder's MCAP files, scenario after scenario.

Scenarios share topic names (``/mujoco/joint_states`` in ``lq`` and ``passive``), so
before the second and later scenarios the previous channels are closed and the
session is cleared (:meth:`foxglove.websocket.WebSocketServer.clear_session`): the
viewer resets and the clock starts again at 0.  The scene (sent once, at t = 0) is
sent again to every client that subscribes to a scene topic later.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import foxglove
from foxglove.websocket import Capability

from xval.harness.results import RunResult
from xval.harness.errors import UsageError
__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LiveCompare", "LivePortInUse", "LiveServer", "Stream", "check_speed", "open_live",
           "run_streams", "stream_of_log"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: Messages buffered per client.  The SDK's default (1024) drops the oldest messages of a
#: client that reads slower than a replay as fast as possible sends; one scenario of the
#: default run is ~10^4 messages.
BACKLOG = 1 << 16
#: Time given to a client that has just subscribed to one topic to subscribe to the others, s.
SETTLE_S = 0.3
#: Time given to the last frames to reach the viewers before the server stops, s (the SDK
#: has no flush: a process that exits right after sending loses what is still queued).
DRAIN_S = 1.0


class LivePortInUse(UsageError):
    """The live view's port is taken by another program."""


@dataclass(frozen=True)
class Stream:
    """One scenario to send.

    Attributes
    ----------
    scenario : str
        Its name.
    channels : list of (topic, schema name, schema bytes)
        Every channel, in the MCAP file's order (schema encoding ``jsonschema``, messages ``json``).
    messages : list of (log time ns, topic, JSON bytes)
        In log-time order.
    """

    scenario: str
    channels: list[tuple[str, str, bytes]]
    messages: list[tuple[int, str, bytes]]

    @property
    def duration_s(self) -> float:
        """Simulated time covered, s."""
        return self.messages[-1][0] / 1e9 if self.messages else 0.0


def stream_of_log(scenario: str, runs: list[RunResult], desc: Any, *, engine_steps: bool = False) -> Stream:
    """The stream of one scenario's runs: the channels and messages its MCAP file gets."""
    from xval.harness.mcap_schema import schema_bytes
    from xval.harness.mcap_write import scenario_log

    log = scenario_log(scenario, runs, desc, engine_steps=engine_steps)
    return Stream(scenario, [(t, s, schema_bytes(s)) for t, s in log.channels], log.messages)


def _mcap_stream(path: Path) -> Stream:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = summary.schemas if summary is not None else {}
        chans = sorted(summary.channels.values(), key=lambda c: c.id) if summary is not None else []
        channels = [(c.topic, schemas[c.schema_id].name, schemas[c.schema_id].data) for c in chans if c.schema_id in schemas]
        messages = [(m.log_time, c.topic, m.data) for _s, c, m in reader.iter_messages(log_time_order=True)]
    return Stream(path.stem, channels, messages)


def run_streams(run: str | Path) -> Iterator[Stream]:
    """The streams of a run folder's MCAP logs, in the report's scenario order.

    Raises
    ------
    UsageError
        ``run`` is not a run folder of ``xval compare`` with MCAP logs (one line, exit 2).
    """
    import json

    from xval.harness.mcap_validity import looks_like_mcap

    run = Path(run)
    hint = "give a run folder written by `xval compare`, e.g. reports/latest"
    if not run.is_dir():
        raise UsageError(f"{run} is not a run folder ({'a file' if run.exists() else 'it does not exist'}); {hint}")
    if not (run / "report.json").is_file():
        raise UsageError(f"{run} is not a run folder: it holds no report.json; {hint}")
    logs = {p.stem: p for p in sorted(run.glob("*.mcap")) if p.is_file() and looks_like_mcap(p)}
    if not logs:
        raise UsageError(f"{run} holds no MCAP logs (was it written with --no-mcap?); run `xval compare` without --no-mcap")
    try:
        order = list(json.loads((run / "report.json").read_text())["config"]["scenarios"])
    except (OSError, ValueError, KeyError, TypeError):
        order = []
    names = [s for s in order if s in logs] + [s for s in logs if s not in order]
    for name in names:
        yield _mcap_stream(logs[name])


class LiveServer:
    """A Foxglove WebSocket server of its own (own SDK context), streaming :class:`Stream` objects.

    Parameters
    ----------
    host : str
        Address to bind; 127.0.0.1 (this machine only) by default.
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).

    Raises
    ------
    LivePortInUse
        The port is taken (one line, exit 2).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> None:
        self.host = host
        self._ctx = foxglove.Context()
        self._subscribed = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._resend: set[str] = set()  # scene topics a client subscribed to
        self._channels: dict[str, foxglove.Channel] = {}
        self._scenes: dict[str, bytes] = {}
        self._sessions = 0
        try:
            self._server = foxglove.start_server(
                name="xval", host=host, port=port, context=self._ctx, server_listener=self,
                capabilities=[Capability.Time],  # the clock follows the simulation time
                message_backlog_size=BACKLOG,
            )
        except RuntimeError as exc:
            if "in use" in str(exc).lower() or "bind" in str(exc).lower():
                raise LivePortInUse(f"port {port} on {host} is in use by another program; choose another port "
                                    f"(--live-port N for compare, --port N for view)") from None
            raise

    # ---------------------------------------------------------------- foxglove.websocket.ServerListener
    def on_subscribe(self, client: Any, channel: Any) -> None:
        """A client subscribed: start a waiting replay; a scene topic gets its scene again."""
        with self._lock:
            if channel.topic in self._scenes:
                self._resend.add(channel.topic)
        self._subscribed.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """A client unsubscribed: nothing to do."""

    # ---------------------------------------------------------------- API
    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return self._server.port

    @property
    def url(self) -> str:
        """``ws://host:port``: what Foxglove's *Open connection → Foxglove WebSocket* takes."""
        return f"ws://{self.host}:{self.port}"

    def wait_for_subscriber(self, timeout: float | None = None) -> bool:
        """Block until a client has subscribed to a topic (or ``timeout`` s); True if one did."""
        return self._subscribed.wait(timeout)

    def send(self, stream: Stream, speed: float | None = 1.0, *, wait_s: float = 0.0) -> None:
        """Advertise ``stream``'s channels and send its messages at their log times.

        Parameters
        ----------
        stream : Stream
            One scenario.
        speed : float or None
            Simulated seconds per wall-clock second (1.0: real time); None or 0 sends as
            fast as possible.
        wait_s : float
            Wait up to this long (s; ``math.inf``: until one does) for a client to
            subscribe to the new channels, then :data:`SETTLE_S` more for its other
            subscriptions, before the first message.

        Returns early when the server is stopped.
        """
        self._advertise(stream)
        if wait_s > 0:
            end = time.monotonic() + wait_s
            while not self._stop.is_set() and not self._subscribed.wait(min(0.25, max(0.0, end - time.monotonic()))):
                if time.monotonic() >= end:
                    break
            if self._subscribed.is_set() and self._stop.wait(SETTLE_S):
                return
        start, last = time.monotonic(), -1
        for ns, topic, data in stream.messages:
            if speed:
                delay = start + ns / 1e9 / speed - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
            elif self._stop.is_set():
                return
            if topic.endswith("/scene"):
                with self._lock:
                    self._scenes[topic] = data
            self._resend_scenes(ns)
            self._channels[topic].log(data, log_time=ns)
            if ns != last:
                self._server.broadcast_time(ns)
                last = ns
        self._resend_scenes(last)

    def _advertise(self, stream: Stream) -> None:
        """Close the previous scenario's channels (clearing the session) and open ``stream``'s."""
        if self._sessions:
            for ch in self._channels.values():
                ch.close()
            self._server.clear_session(f"xval-{stream.scenario}-{self._sessions}")
        self._sessions += 1
        with self._lock:
            self._subscribed.clear()
            self._scenes, self._resend = {}, set()
            self._channels = {
                t: foxglove.Channel(t, schema=foxglove.Schema(name=s, encoding="jsonschema", data=data),
                                    message_encoding="json", context=self._ctx, metadata={"scenario": stream.scenario})
                for t, s, data in stream.channels
            }

    def _resend_scenes(self, ns: int) -> None:
        with self._lock:
            topics, self._resend = self._resend, set()
            data = {t: self._scenes[t] for t in topics}
        for t, d in data.items():
            self._channels[t].log(d, log_time=max(ns, 0))

    def drain(self) -> None:
        """Give the frames already sent :data:`DRAIN_S` to reach the viewers (returns early when stopped)."""
        self._stop.wait(DRAIN_S)

    def stop(self) -> None:
        """Stop sending and stop the server (idempotent)."""
        self._stop.set()
        self._server.stop()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class LiveCompare:
    """The ``xval compare --live`` hook: each finished scenario is streamed in a background thread.

    Call it with ``(scenario, runs, desc)`` (:attr:`xval.harness.compare.CompareOptions.on_scenario`);
    :meth:`close` waits until everything queued has been sent.  Before each scenario it
    waits up to ``wait_s`` for a viewer to subscribe (none connected: that long per scenario).
    """

    def __init__(self, server: LiveServer, *, speed: float | None = 1.0, engine_steps: bool = False, wait_s: float = 1.0) -> None:
        self.server, self.speed, self.engine_steps, self.wait_s = server, speed, engine_steps, wait_s
        self.error: str | None = None
        self._queue: queue.Queue[tuple[str, list[RunResult], Any] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="xval-live", daemon=True)
        self._thread.start()

    def __call__(self, scenario: str, runs: list[RunResult], desc: Any) -> None:
        """Queue one finished scenario."""
        self._queue.put((scenario, list(runs), desc))

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            if self.error is not None:
                continue
            try:
                self.server.send(stream_of_log(*item, engine_steps=self.engine_steps), self.speed, wait_s=self.wait_s)
            except Exception as exc:  # noqa: BLE001 - the live view never stops the comparison
                self.error = f"{type(exc).__name__}: {exc}"

    def finish(self) -> None:
        """Wait until every queued scenario is sent, stop the server, and warn on stderr if streaming failed."""
        import sys

        error = self.close()
        self.server.drain()
        self.server.stop()
        if error:
            print(f"xval: warning: the live view stopped: {error}", file=sys.stderr)

    def close(self, timeout: float | None = None) -> str | None:
        """Wait (at most ``timeout`` s) for the queued scenarios to be sent; the error, if any."""
        self._queue.put(None)
        self._thread.join(timeout)
        if self._thread.is_alive():
            self.server.stop()
            self._thread.join(5.0)
        return self.error


def open_live(port: int, *, engine_steps: bool = False, host: str = DEFAULT_HOST) -> LiveCompare:
    """Start the ``xval compare --live`` server and say on stderr where Foxglove connects."""
    import sys

    live = LiveCompare(LiveServer(host, port), engine_steps=engine_steps)
    print(f"live view: {live.server.url} (Foxglove: Open connection → Foxglove WebSocket); "
          "each scenario is sent, in real time, once its simulators are done", file=sys.stderr)
    return live


def check_speed(speed: float) -> float | None:
    """``--speed`` as :meth:`LiveServer.send` takes it (None: as fast as possible); UsageError if invalid."""
    if not (math.isfinite(speed) and speed >= 0):
        raise UsageError(f"--speed must be a finite number >= 0 (0: as fast as possible), got {speed}")
    return speed or None
