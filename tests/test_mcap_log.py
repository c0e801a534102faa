"""MCAP scenario logs: container validity, official Foxglove schemas, exact read-back, atomicity."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from harness import mcap_log
from harness.results import RunResult, Trajectory
from symbolic.description import load_description
from symbolic.kinematics import forward_kinematics

REPO = Path(__file__).resolve().parents[1]
FOXGLOVE = Path(__file__).resolve().parent / "data" / "foxglove"
DESCRIPTION = REPO / "symbolic" / "robots" / "scara_pendulum.toml"
K = 100  # control intervals
DT = 0.01  # s
METADATA = {
    "description_sha256": "ab" * 32,
    "controller": {"kind": "lq", "Q": [1.0, 2.0], "R": 0.1},
    "engines": {"mujoco": {"timestep": 0.001, "integrator": "RK4"}},
    "versions": {"python": sys.version.split()[0], "mujoco": "3.x"},
}
REPORT = json.dumps({"scenario": "lq", "ok": True}).encode()


@pytest.fixture(scope="module")
def desc():
    return load_description(DESCRIPTION)


def _trajectory(desc, t: np.ndarray, phase: float, *, energy: bool = False, fine: bool = False) -> Trajectory:
    """A sine wave on every joint about the operating point (rad, rad/s, N m, J)."""
    w = np.array([1.0, 2.0, 3.0, 5.0])
    q = desc.op[:4] + 0.2 * np.sin(np.outer(t, w) + phase)
    qd = 0.2 * w * np.cos(np.outer(t, w) + phase)
    u = np.zeros((t.size, 4))
    u[:, :2] = np.column_stack([np.sin(3 * t), np.cos(2 * t)])
    # values whose text form is easy to get wrong
    q[1, 3], qd[2, 0], u[3, 3], qd[4, 1] = -0.0, 5e-324, 0.1 + 0.2, 1e150
    H = 0.5 * (qd**2).sum(1) + np.cos(q[:, 3])
    tr = Trajectory(t=t, x=np.hstack([q, qd]), u=u, H=H)
    if energy:
        tr.engine_energy = np.column_stack([0.5 * (qd**2).sum(1), np.cos(q[:, 3])])
    if fine:
        tf = np.arange(10 * (t.size - 1) + 1) * (DT / 10)
        tr.fine_t = tf
        tr.fine_x = np.column_stack([np.sin(np.outer(tf, w)), np.cos(np.outer(tf, w))])
    return tr


@pytest.fixture(scope="module")
def runs(desc) -> list[RunResult]:
    t = np.arange(K + 1) * DT
    partial = _trajectory(desc, t[:61], 0.02)
    return [
        RunResult("reference", "lq", "ok", trajectory=_trajectory(desc, t, 0.0), info={"name": "reference"}),
        RunResult("mujoco", "lq", "ok", trajectory=_trajectory(desc, t, 0.01, energy=True, fine=True),
                  info={"name": "mujoco", "version": "3.x", "timestep": 0.001}),
        RunResult("dart", "lq", "diverged", reason="|q| > 1e3", trajectory=partial, diverged_at=0.6),
        RunResult("lockstep-mujoco", "lq", "ok", trajectory=_trajectory(desc, np.arange(K + 1) * 0.02, 0.03)),
        RunResult("bullet", "lq", "unavailable", reason="pybullet is not installed"),
    ]


@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory, runs, desc) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "lq.mcap"
    out = mcap_log.write_scenario_mcap(
        path, "lq", runs, desc, metadata=METADATA, attachments={"report.json": REPORT}, engine_steps=True
    )
    assert out == path
    return path


def _messages(path: Path) -> list[tuple]:
    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages(log_time_order=False))


def _pymcap_cli() -> str | None:
    exe = Path(sys.executable).with_name("pymcap-cli")
    return str(exe) if exe.exists() else shutil.which("pymcap-cli")


def _doctor(path: Path) -> tuple[int, list[dict]]:
    exe = _pymcap_cli()
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("pymcap-cli is required on CI")
        pytest.skip("pymcap-cli is not installed")
    proc = subprocess.run(
        [exe, "doctor", "--format", "jsonl", "--strict-message-order", str(path)],
        capture_output=True, text=True, timeout=120,
    )
    lines = [json.loads(s) for s in proc.stdout.splitlines() if s.startswith("{")]
    return proc.returncode, lines


# --------------------------------------------------------------------------- (a) doctor


def test_doctor_reports_no_errors(mcap_file):
    rc, lines = _doctor(mcap_file)
    bad = [x for x in lines if x.get("type") == "finding" and x.get("severity") in ("error", "warning")]
    summary = [x for x in lines if x.get("type") == "summary"]
    assert rc == 0 and not bad, bad[:5]
    assert summary and summary[0]["errors"] == 0 and summary[0]["warnings"] == 0
    assert summary[0]["messages"] == len(_messages(mcap_file))


@pytest.mark.parametrize("case", ["no attachments", "no trajectories"])
def test_doctor_passes_sparse_files(tmp_path, runs, desc, case):
    chosen = runs[:1] if case == "no attachments" else runs[-1:]
    path = mcap_log.write_scenario_mcap(tmp_path / "s.mcap", "lq", chosen, desc, metadata={"k": 1}, attachments={})
    rc, lines = _doctor(path)
    bad = [x for x in lines if x.get("type") == "finding" and x.get("severity") in ("error", "warning")]
    assert rc == 0 and not bad, bad
    s = mcap_log.summarize(path)
    assert s["valid"], s["problems"]
    assert (s["message_count"] == 0) == (case == "no trajectories")


def test_doctor_and_summary_catch_a_corrupted_file(mcap_file, tmp_path):
    data = bytearray(mcap_file.read_bytes())
    data[len(data) // 3] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rc, lines = _doctor(bad)
    assert rc != 0 or any(x.get("severity") == "error" for x in lines)
    assert not mcap_log.summarize(bad)["valid"]


# --------------------------------------------------------------------------- (b) schemas


def test_foxglove_messages_validate_against_official_schemas(mcap_file):
    seen: dict[str, int] = {}
    validators: dict[str, jsonschema.protocols.Validator] = {}
    for schema, channel, message in _messages(mcap_file):
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        text = message.data.decode()
        assert "NaN" not in text and "Infinity" not in text
        doc = json.loads(text)
        if schema.name not in validators:
            if schema.name.startswith("foxglove."):
                official = (FOXGLOVE / (schema.name.split(".", 1)[1] + ".json")).read_bytes()
                assert schema.data == official, f"{schema.name}: registered schema differs from the official file"
            body = json.loads(schema.data)  # self-contained: no $ref/$defs to resolve
            cls = jsonschema.validators.validator_for(body)
            cls.check_schema(body)
            validators[schema.name] = cls(body)
        validators[schema.name].validate(doc)
        seen[schema.name] = seen.get(schema.name, 0) + 1
    assert {"foxglove.JointStates", "foxglove.FrameTransforms", "foxglove.SceneUpdate",
            "xval.Controller", "xval.Energy", "xval.Error"} <= set(seen)


def test_messages_are_compact_canonical_json(mcap_file):
    """Template-built and dict-built messages alike are exactly ``json.dumps`` of their content."""
    for _, channel, message in _messages(mcap_file):
        doc = json.loads(message.data)
        assert message.data == json.dumps(doc, separators=(",", ":"), allow_nan=False).encode(), channel.topic


def test_package_schemas_match_test_copies():
    pkg = REPO / "harness" / "mcap_schemas"
    for name in ("JointStates.json", "FrameTransforms.json", "SceneUpdate.json"):
        assert (pkg / name).read_bytes() == (FOXGLOVE / name).read_bytes()
    for folder in (pkg, FOXGLOVE):
        notice = (folder / "LICENSE-NOTICE.txt").read_text()
        assert "MIT License" in notice and "foxglove/foxglove-sdk" in notice


# --------------------------------------------------------------------------- (c) read-back


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def test_read_back_is_bit_exact(mcap_file, runs):
    got = mcap_log.read_trajectories(mcap_file)
    expected = {r.simulator: r.trajectory for r in runs if r.trajectory is not None}
    assert set(got) == set(expected)
    for sim, tr in expected.items():
        t, q, qd, effort = got[sim]
        for a, b in ((t, tr.t), (q, tr.q), (qd, tr.qd), (effort, tr.u)):
            assert np.array_equal(a, b)
            assert _bits(a) == _bits(b), f"{sim}: not bit-exact (sign of zero, subnormal, ...)"


def test_fine_samples_and_scene_once(mcap_file, runs):
    msgs = _messages(mcap_file)
    fine = [json.loads(m.data) for _, c, m in msgs if c.topic == "/mujoco/joint_states_fine"]
    mj = next(r for r in runs if r.simulator == "mujoco").trajectory
    assert len(fine) == mj.fine_t.size
    assert np.array_equal([m["t"] for m in fine], mj.fine_t)
    assert np.array_equal([[j["position"] for j in m["joints"]] for m in fine], mj.fine_x[:, :4])
    scenes = [(c.topic, m.log_time, json.loads(m.data)) for _, c, m in msgs if c.topic.endswith("/scene")]
    assert sorted(s[0] for s in scenes) == ["/dart/scene", "/lockstep-mujoco/scene", "/mujoco/scene", "/reference/scene"]
    for topic, log_time, scene in scenes:
        assert log_time == 0
        sim = topic.split("/")[1]
        assert scene["entities"] and all(e["frame_locked"] for e in scene["entities"])
        assert all(e["frame_id"].startswith(sim + "/") for e in scene["entities"])
    colours = {s[0]: json.dumps(s[2]["entities"][0]["cubes"][0]["color"]) for s in scenes}
    assert len(set(colours.values())) == len(colours)


def test_tf_chain_reproduces_forward_kinematics(mcap_file, runs, desc):
    tr = next(r for r in runs if r.simulator == "mujoco").trajectory
    tfs = [json.loads(m.data) for _, c, m in _messages(mcap_file) if c.topic == "/mujoco/tf"]
    assert len(tfs) == tr.t.size
    for k in (0, 37, K):
        fk = forward_kinematics(desc, tr.q[k])
        poses = {"world": (np.eye(3), np.zeros(3))}
        for x in tfs[k]["transforms"]:
            Rp, pp = poses[x["parent_frame_id"]]
            r, p = x["rotation"], x["translation"]
            qx, qy, qz, qw = r["x"], r["y"], r["z"], r["w"]
            R = np.array([
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ])
            poses[x["child_frame_id"]] = (Rp @ R, pp + Rp @ np.array([p["x"], p["y"], p["z"]]))
        for i, link in enumerate(desc.links):
            R, p = poses[f"mujoco/{link.name}"]
            assert np.allclose(R, fk[i][0], atol=1e-12) and np.allclose(p, fk[i][1], atol=1e-12)


def test_energy_controller_and_error_values(mcap_file, runs, desc):
    by_topic: dict[str, list] = {}
    for _, c, m in _messages(mcap_file):
        by_topic.setdefault(c.topic, []).append(json.loads(m.data))
    ref = runs[0].trajectory
    mj = runs[1].trajectory
    en = by_topic["/mujoco/energy"]
    W = [e["W"] for e in en]
    assert W[0] == 0.0 and en[0]["residual"] == 0.0
    k = 10
    assert W[k] == pytest.approx(float(mj.u[k - 1] @ (mj.q[k] - mj.q[k - 1])), rel=1e-14, abs=0)
    assert en[k]["T"] == mj.engine_energy[k, 0] and en[k]["T_plus_U"] == mj.engine_energy[k].sum()
    assert all(e["T"] is None for e in by_topic["/reference/energy"])
    ct = by_topic["/mujoco/controller"][k]
    assert ct["u"] == mj.u[k].tolist() and ct["dx"] == (mj.x[k] - desc.op).tolist()
    err = by_topic["/mujoco/error"]
    assert len(err) == K + 1 and err[k]["q"] == (mj.q[k] - ref.q[k]).tolist()
    assert len(by_topic["/dart/error"]) == 61  # partial run: the instants it reached
    assert "/reference/error" not in by_topic and "/lockstep-mujoco/error" not in by_topic
    # lockstep-mujoco runs on a 0.02 s grid: it is not compared (no interpolation)
    assert not any(c.startswith("/bullet/") for c in by_topic)


# --------------------------------------------------------------------------- (d) order


def test_log_times_non_decreasing_and_exact(mcap_file, runs):
    msgs = _messages(mcap_file)
    times = [m.log_time for _, _, m in msgs]
    assert times == sorted(times)
    js = [(json.loads(m.data), m.log_time, m.publish_time) for _, c, m in msgs if c.topic == "/reference/joint_states"]
    for doc, log_time, pub in js:
        assert log_time == pub == round(doc["t"] * 1e9)
        assert doc["timestamp"] == {"sec": log_time // 10**9, "nsec": log_time % 10**9}


# --------------------------------------------------------------------------- (e) metadata


def test_metadata_and_attachment(mcap_file):
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = list(reader.iter_attachments())
    run = meta[mcap_log.RUN_METADATA]
    assert set(run) == set(METADATA)
    assert {k: v if isinstance(METADATA[k], str) else json.loads(v) for k, v in run.items()} == METADATA
    sims = json.loads(meta[mcap_log.RUNS_METADATA]["runs"])
    bullet = next(r for r in sims if r["simulator"] == "bullet")
    assert bullet["status"] == "unavailable" and not bullet["has_trajectory"] and bullet["topics"] == []
    assert next(r for r in sims if r["simulator"] == "dart")["diverged_at"] == 0.6
    assert [(a.name, a.media_type, a.data) for a in atts] == [("report.json", "application/json", REPORT)]


# --------------------------------------------------------------------------- (f) atomicity


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, runs, desc, exc):
    calls = {"n": 0}
    original = Writer.add_message

    def flaky(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 300:
            raise exc("injected")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "add_message", flaky)
    with pytest.raises(exc, match="injected"):
        mcap_log.write_scenario_mcap(tmp_path / "lq.mcap", "lq", runs, desc, metadata=METADATA, attachments={})
    assert calls["n"] > 300
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_previous_file(tmp_path, monkeypatch, runs, desc):
    path = mcap_log.write_scenario_mcap(tmp_path / "lq.mcap", "lq", runs[:1], desc, metadata={}, attachments={})
    before = path.read_bytes()
    monkeypatch.setattr(Writer, "finish", lambda self: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        mcap_log.write_scenario_mcap(path, "lq", runs, desc, metadata={}, attachments={})
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["lq.mcap"]


# --------------------------------------------------------------------------- (g) summary


def test_summarize_counts(mcap_file, runs):
    s = mcap_log.summarize(mcap_file)
    assert s["valid"], s["problems"]
    counts: dict[str, int] = {}
    for _, c, _m in _messages(mcap_file):
        counts[c.topic] = counts.get(c.topic, 0) + 1
    assert {t: v["count"] for t, v in s["topics"].items()} == counts
    assert s["message_count"] == sum(counts.values())
    n = K + 1
    assert counts["/reference/joint_states"] == counts["/mujoco/tf"] == counts["/mujoco/energy"] == n
    assert counts["/dart/controller"] == 61 and counts["/mujoco/scene"] == 1
    assert counts["/mujoco/joint_states_fine"] == 10 * K + 1
    assert s["start_ns"] == 0 and s["end_ns"] == round(K * 0.02 * 1e9)
    assert s["topics"]["/mujoco/tf"]["schema"] == "foxglove.FrameTransforms"
    assert "xval.Energy" in s["schemas"] and s["compression"] == ["zstd"]
    assert s["attachments"][0]["name"] == "report.json"
    assert "valid" in mcap_log.format_summary(s)


# --------------------------------------------------------------------------- non-finite


def test_non_finite_values_become_null_or_absent(tmp_path, desc):
    t = np.arange(11) * DT
    tr = _trajectory(desc, t, 0.0, energy=True)
    tr.x[5, 2] = np.nan
    tr.x[6, 5] = np.inf
    tr.H[7] = -np.inf
    tr.engine_energy[8, 1] = np.nan
    run = RunResult("mujoco", "lq", "diverged", trajectory=tr)
    path = mcap_log.write_scenario_mcap(tmp_path / "nan.mcap", "lq", [run], desc, metadata={}, attachments={})
    official = {n: json.loads((FOXGLOVE / f"{n}.json").read_text()) for n in ("JointStates", "FrameTransforms")}
    for schema, channel, message in _messages(path):
        text = message.data.decode()
        assert "NaN" not in text and "Infinity" not in text
        name = schema.name.split(".", 1)[1]
        if name in official:
            jsonschema.validate(json.loads(text), official[name])
    _, q, qd, _ = mcap_log.read_trajectories(path)["mujoco"]
    assert math.isnan(q[5, 2]) and math.isnan(qd[6, 1])
    assert mcap_log.summarize(path)["valid"]
