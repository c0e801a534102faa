"""Live view over Foxglove's WebSocket protocol: ``xval compare --live`` and ``xval view RUN``.

The client is a real WebSocket client (``websockets``) speaking the protocol the SDK's
server offers: the ``foxglove.sdk.v1`` subprotocol (the SDK 0.30 server refuses the
older name ``foxglove.websocket.v1`` with HTTP 400), JSON ``serverInfo`` /
``advertise`` from the server, JSON ``subscribe`` from the client, then binary
message frames: opcode 1, subscription id (uint32 LE), log time (uint64 LE, ns),
payload.  Every wait is bounded and every server is stopped.
"""

from __future__ import annotations

import asyncio
import json
import queue
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import websockets
from mcap.reader import make_reader

from xval.harness import mcap_log
from xval.harness.cli import main
from xval.harness.live_view import LiveCompare, LiveServer, Stream, run_streams
from xval.harness.results import RunResult, Trajectory
from xval.symbolic.description import load_description

REPO = Path(__file__).resolve().parents[1]
DESCRIPTION = REPO / "symbolic" / "robots" / "scara_pendulum.toml"
SUBPROTOCOL = "foxglove.sdk.v1"
TIMEOUT = 60.0  # s: the bound on every wait


# --------------------------------------------------------------------------- a Foxglove WebSocket client


async def _collect(url: str, done, timeout: float) -> list[dict]:
    """Subscribe to every advertised channel; return the received messages once ``done(messages)``."""
    got: list[dict] = []
    end = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=timeout) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels: dict[int, dict] = {}
        subs: dict[int, int] = {}
        while not done(got) and time.monotonic() < end:
            try:  # short waits, so that done() is asked again while nothing arrives
                frame = await asyncio.wait_for(ws.recv(), max(0.0, min(0.25, end - time.monotonic())))
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = []
                    for ch in op["channels"]:
                        channels[ch["id"]] = ch
                        subs[len(subs) + 1] = ch["id"]
                        new.append({"id": len(subs), "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame[0] == 1:  # message data
                sub, ns = struct.unpack_from("<IQ", frame, 1)
                ch = channels[subs[sub]]
                got.append({"topic": ch["topic"], "schema": ch["schemaName"], "encoding": ch["encoding"],
                            "scenario": ch.get("metadata", {}).get("scenario"), "ns": ns, "data": bytes(frame[13:])})
    return got


def _client(url: str, done, timeout: float = TIMEOUT) -> tuple[threading.Thread, list]:
    """Run :func:`_collect` in a thread; its result lands in the returned list."""
    box: list = []

    def run() -> None:
        try:
            box.append(asyncio.run(_collect(url, done, timeout)))
        except Exception as exc:  # noqa: BLE001 - re-raised by _result in the test's thread
            box.append(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, box


def _result(th: threading.Thread, box: list) -> list[dict]:
    th.join(TIMEOUT + 5)
    assert box, "the client did not finish"
    if isinstance(box[0], Exception):
        raise box[0]
    return box[0]


# --------------------------------------------------------------------------- logs to stream


def _trajectory(desc, t: np.ndarray, phase: float) -> Trajectory:
    w = np.array([1.0, 2.0, 3.0, 5.0])
    q = desc.op[:4] + 0.2 * np.sin(np.outer(t, w) + phase)
    qd = 0.2 * w * np.cos(np.outer(t, w) + phase)
    u = np.column_stack([np.sin(3 * t), np.cos(2 * t), 0 * t, 0 * t])
    return Trajectory(t=t, x=np.hstack([q, qd]), u=u, H=0.5 * (qd**2).sum(1))


@pytest.fixture(scope="module")
def desc():
    return load_description(DESCRIPTION)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory, desc) -> Path:
    """A run folder as compare leaves it: report.json (scenario order passive, lq) and one MCAP per scenario."""
    run = tmp_path_factory.mktemp("run")
    for name, phase, k in (("lq", 0.0, 61), ("passive", 0.5, 41)):
        t = np.arange(k) * 0.01
        runs = [RunResult("reference", name, "ok", trajectory=_trajectory(desc, t, phase)),
                RunResult("mujoco", name, "ok", trajectory=_trajectory(desc, t, phase + 0.01))]
        mcap_log.write_scenario_mcap(run / f"{name}.mcap", name, runs, desc)
    (run / "report.json").write_text(json.dumps({"config": {"scenarios": {"passive": {}, "lq": {}}}}))
    return run


def _log(path: Path) -> dict[tuple[str, int], list[bytes]]:
    """{(topic, log time ns): [payloads]} of an MCAP file."""
    out: dict[tuple[str, int], list[bytes]] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            out.setdefault((ch.topic, m.log_time), []).append(m.data)
    return out


def _schemas(path: Path) -> dict[str, str]:
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}


def _check_against_log(received: list[dict], log: Path) -> None:
    """Every received message is, byte for byte, a message of ``log`` on its topic at its log time."""
    messages, schemas = _log(log), _schemas(log)
    for r in received:
        assert r["data"] in messages.get((r["topic"], r["ns"]), []), (r["topic"], r["ns"])
        assert r["schema"] == schemas[r["topic"]] and r["encoding"] == "json"
        json.loads(r["data"])  # the payload is the JSON message


def _first_decoded(received: list[dict], topic: str) -> dict:
    return json.loads(next(r["data"] for r in received if r["topic"] == topic))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------- xval view


def test_view_replays_every_scenario_of_a_run_as_its_logs_have_it(run_folder):
    total = {name: sum(map(len, _log(run_folder / f"{name}.mcap").values())) for name in ("lq", "passive")}
    proc = subprocess.Popen([sys.executable, "-m", "xval.harness.cli", "view", str(run_folder), "--port", "0", "--speed", "0", "--once"],
                            cwd=REPO, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stderr], daemon=True).start()
        url = None
        end = time.monotonic() + TIMEOUT
        while url is None and time.monotonic() < end:
            try:
                m = re.search(r"ws://127\.0\.0\.1:\d+", lines.get(timeout=max(0.01, end - time.monotonic())))
            except queue.Empty:
                break
            url = m[0] if m else None
        assert url, "xval view did not say where it serves"

        def done(got):
            return all(sum(r["scenario"] == s for r in got) >= n for s, n in total.items())

        received = _result(*_client(url, done))
        assert proc.wait(TIMEOUT) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    for name in ("lq", "passive"):
        mine = [r for r in received if r["scenario"] == name]
        assert len(mine) >= total[name], (name, len(mine), total, {s: sum(r["scenario"] == s for r in received) for s in total})
        _check_against_log(mine, run_folder / f"{name}.mcap")
        topics = {r["topic"] for r in mine}
        assert {"/reference/joint_states", "/mujoco/joint_states", "/mujoco/tf", "/mujoco/scene"} <= topics
        assert topics == set(_schemas(run_folder / f"{name}.mcap"))
    # the report's order: passive first
    assert received[0]["scenario"] == "passive"
    js = _first_decoded([r for r in received if r["scenario"] == "lq"], "/mujoco/joint_states")
    assert [j["name"] for j in js["joints"]] == ["q1", "q2", "q3", "q4"]


def test_a_late_viewer_still_gets_the_scene(run_folder):
    (stream,) = [s for s in run_streams(run_folder) if s.scenario == "lq"]
    with LiveServer(port=0) as server:
        sender = threading.Thread(target=server.send, args=(stream, 1.0), daemon=True)
        sender.start()  # real time, nobody watching yet
        time.sleep(0.2)  # the scene (t = 0) has gone out
        received = _result(*_client(server.url, lambda got: any(r["topic"] == "/mujoco/scene" for r in got), 10.0))
        sender.join(TIMEOUT)
    scenes = [r for r in received if r["topic"] == "/mujoco/scene"]
    assert scenes, "the scene was not sent again to a viewer that subscribed late"
    assert scenes[0]["data"] in _log(run_folder / "lq.mcap")[("/mujoco/scene", 0)]


def test_streams_are_paced_at_the_requested_speed(run_folder):
    (stream,) = [s for s in run_streams(run_folder) if s.scenario == "passive"]
    assert stream.duration_s == pytest.approx(0.4)
    with LiveServer(port=0) as server:
        t = time.monotonic()
        server.send(stream, 1.0)
        real_time = time.monotonic() - t
        t = time.monotonic()
        server.send(stream, None)
        fast = time.monotonic() - t
    assert real_time >= 0.4 and fast < real_time / 2


# --------------------------------------------------------------------------- xval compare --live


def test_compare_live_streams_each_scenario_as_its_log_has_it(tmp_path):
    from xval.harness.compare import CompareOptions, run_compare

    out = tmp_path / "run"
    with LiveServer(port=0) as server:
        live = LiveCompare(server, speed=None, wait_s=TIMEOUT)  # each scenario waits for the client below
        stop_at = [float("inf")]  # set once everything is sent
        th, box = _client(server.url, lambda got: time.monotonic() > stop_at[0])
        run_compare(CompareOptions(out=out, simulators=("reference", "mujoco"), scenarios=("lq", "passive"), duration=0.2,
                                   static_states=0, render=False, on_scenario=live))
        assert live.close(TIMEOUT) is None
        stop_at[0] = time.monotonic() + 1.0  # the last frames are in flight
        received = _result(th, box)
    for name in ("lq", "passive"):
        mine = [r for r in received if r["scenario"] == name]
        log = out / f"{name}.mcap"
        _check_against_log(mine, log)
        assert {r["topic"] for r in mine} == set(_schemas(log))
        assert len(mine) >= sum(map(len, _log(log).values()))
        tf = _first_decoded(mine, "/mujoco/tf")
        assert tf["transforms"][0]["parent_frame_id"] == "world"


# --------------------------------------------------------------------------- bad input


def _cli(args: list[str], capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        main(args)
    return e.value.code, capsys.readouterr().err


def test_the_server_binds_localhost_by_default():
    with LiveServer(port=0) as server:
        assert server.url == f"ws://127.0.0.1:{server.port}"
        listening = [line.split() for line in Path("/proc/net/tcp").read_text().splitlines()[1:]]
        mine = [f[1] for f in listening if f[3] == "0A" and int(f[1].split(":")[1], 16) == server.port]
        assert mine == [f"0100007F:{server.port:04X}"]  # 127.0.0.1, listening


def test_a_port_in_use_exits_2_with_one_line(tmp_path, run_folder, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, err = _cli(["compare", "--engines", "reference", "--duration", "0.1", "--static-states", "0",
                          "--out", str(tmp_path / "run"), "--live", "--live-port", str(port)], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and str(port) in err, err
        assert not (tmp_path / "run").exists()  # refused before any work
        code, err = _cli(["view", str(run_folder), "--port", str(port)], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and str(port) in err, err


@pytest.mark.parametrize("what", ["missing", "file", "no report", "no logs"])
def test_view_refuses_what_is_not_a_run(tmp_path, capsys, what):
    target = tmp_path / "x"
    if what == "file":
        target.write_text("hello")
    elif what != "missing":
        target.mkdir()
        if what == "no logs":
            (target / "report.json").write_text("{}")
    code, err = _cli(["view", str(target), "--port", str(_free_port())], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and str(target) in err, err


def test_live_options_are_checked(tmp_path, run_folder, capsys):
    code, err = _cli(["compare", "--live-port", "9000", "--out", str(tmp_path / "run")], capsys)
    assert code == 2 and "--live" in err and len(err.strip().splitlines()) == 1
    code, err = _cli(["view", str(run_folder), "--speed", "-1"], capsys)
    assert code == 2 and "--speed" in err and len(err.strip().splitlines()) == 1


def test_a_run_streams_its_logs_in_the_reports_order(run_folder):
    streams = list(run_streams(run_folder))
    assert [s.scenario for s in streams] == ["passive", "lq"]
    for s in streams:
        assert isinstance(s, Stream)
        assert {t: name for t, name, _ in s.channels} == _schemas(run_folder / f"{s.scenario}.mcap")
        assert len(s.messages) == sum(map(len, _log(run_folder / f"{s.scenario}.mcap").values()))
        assert all(a[0] <= b[0] for a, b in zip(s.messages, s.messages[1:]))
