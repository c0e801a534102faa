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
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from xval.harness import mcap_log
from xval.harness.results import RunResult, Trajectory
from xval.symbolic.description import load_description
from xval.symbolic.kinematics import forward_kinematics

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


# --------------------------------------------------------------------------- (h) lock-step names


def _engine_run(desc, name: str, integrator: str, phase: float) -> RunResult:
    t = np.arange(K + 1) * DT
    return RunResult(name, "lq", "ok", trajectory=_trajectory(desc, t, phase, energy=True),
                     info={"name": name, "integrator": integrator})


def _twin(desc, scheme: str, phase: float) -> RunResult:
    """A lock-step twin as the compare loop names it: after its scheme, not its engine."""
    t = np.arange(K + 1) * DT
    return RunResult(f"lockstep-{scheme}", "lq", "ok", trajectory=_trajectory(desc, t, phase),
                     info={"name": f"lockstep-{scheme}", "integrator": scheme})


def _topics(path: Path) -> set[str]:
    with open(path, "rb") as f:
        return {c.topic for c in make_reader(f).get_summary().channels.values()}


def _expected_topics(sims: list[str], reference: str | None = "reference") -> set[str]:
    """Every topic of simulators ``sims``; ``/<sim>/error`` for all but the reference (none without one)."""
    leaves = ("joint_states", "tf", "scene", "controller", "energy")
    out = {f"/{s}/{leaf}" for s in sims for leaf in leaves}
    return out | {f"/{s}/error" for s in sims if reference is not None and s != reference}


def test_shared_twin_is_written_under_each_engine(tmp_path, desc):
    shared = _twin(desc, "semi-implicit-euler", 0.04)
    runs = [
        RunResult("reference", "lq", "ok", trajectory=_trajectory(desc, np.arange(K + 1) * DT, 0.0)),
        _engine_run(desc, "mujoco", "euler", 0.01),
        _engine_run(desc, "dart", "euler", 0.02),
        RunResult("bullet", "lq", "unavailable", reason="pybullet is not installed"),
        shared,
    ]
    path = mcap_log.write_scenario_mcap(
        tmp_path / "lq.mcap", "lq", runs, desc, metadata={}, attachments={},
        twins={"mujoco": shared.simulator, "dart": shared.simulator},
    )
    assert _topics(path) == _expected_topics(["reference", "mujoco", "dart", "lockstep-mujoco", "lockstep-dart"])
    got = mcap_log.read_trajectories(path)
    for sim in ("lockstep-mujoco", "lockstep-dart"):
        assert _bits(got[sim][1]) == _bits(shared.trajectory.q) and _bits(got[sim][0]) == _bits(shared.trajectory.t)
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    frames = {x["child_frame_id"].split("/")[0] for _, c, m in _messages(path)
              if c.topic.endswith("/tf") for x in json.loads(m.data)["transforms"]}
    assert frames == {"reference", "mujoco", "dart", "lockstep-mujoco", "lockstep-dart"}
    records = {r["simulator"]: r for r in json.loads(meta[mcap_log.RUNS_METADATA]["runs"])}
    assert records["lockstep-dart"]["twin_of"] == "dart" and records["lockstep-dart"]["run"] == shared.simulator
    assert shared.simulator not in records


def test_twin_is_found_from_the_engine_runs(tmp_path, desc):
    """Without an explicit map, each engine's twin is the one running its integrator's scheme."""
    runs = [
        _engine_run(desc, "mujoco", "rk4", 0.01),
        _twin(desc, "semi-implicit-euler", 0.04),  # nobody's: stays under its own name
        _twin(desc, "rk4", 0.05),
    ]
    path = mcap_log.write_scenario_mcap(tmp_path / "lq.mcap", "lq", runs, desc, metadata={}, attachments={})
    assert _topics(path) == _expected_topics(["mujoco", "lockstep-semi-implicit-euler", "lockstep-mujoco"], reference=None)
    got = mcap_log.read_trajectories(path)
    assert _bits(got["lockstep-mujoco"][1]) == _bits(runs[2].trajectory.q)


# --------------------------------------------------------------------------- (i) energy from metrics


def _energy_messages(path: Path, sim: str) -> list[dict]:
    return [json.loads(m.data) for _, c, m in _messages(path) if c.topic == f"/{sim}/energy"]


def _as_json(a: np.ndarray) -> list:
    return [float(v) if math.isfinite(v) else None for v in a]


def test_energy_topic_is_the_metrics_balance(mcap_file, runs):
    from xval.harness.metrics import energy_balance, residual_series

    tr = next(r for r in runs if r.simulator == "mujoco").trajectory
    en = _energy_messages(mcap_file, "mujoco")
    r, W = residual_series(tr)
    assert [e["residual"] for e in en[1:]] == _as_json(r)  # bit for bit: one computation
    assert [e["W"] for e in en[1:]] == _as_json(W)
    assert en[0]["residual"] == en[0]["W"] == 0.0
    balance = energy_balance(tr)
    assert max(abs(e["residual"]) for e in en) == balance["balance_residual_max_J"]
    assert en[-1]["W_total"] == pytest.approx(balance["work_total_J"], rel=1e-12, abs=1e-15)


@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 1.0, 1e3]), k=st.integers(1, 40))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_energy_residual_equals_metrics_residual(tmp_path, desc, seed, scale, k):
    """Every sample of ``/<sim>/energy`` is metrics.py's number, bit for bit, on random trajectories."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, (k + 1, 4))
    u = scale * rng.standard_normal((k + 1, 4))
    H = scale * rng.standard_normal(k + 1)
    t = np.arange(k + 1) * DT
    tr = Trajectory(t=t, x=np.hstack([q, np.zeros_like(q)]), u=u, H=H)
    path = mcap_log.write_scenario_mcap(tmp_path / "h.mcap", "lq", [RunResult("sim", "lq", "ok", trajectory=tr)],
                                        desc, metadata={}, attachments={})
    from xval.harness.metrics import residual_series

    en = _energy_messages(path, "sim")
    r, W = residual_series(tr)
    assert [e["residual"] for e in en[1:]] == _as_json(r)  # bit for bit: one computation
    assert [e["W"] for e in en[1:]] == _as_json(W)
    from xval.harness.metrics import energy_series

    s = energy_series(tr)
    assert [e["residual"] for e in en] == _as_json(s.residual)
    assert [e["drift"] for e in en] == _as_json(s.drift) and [e["W_total"] for e in en] == _as_json(s.work_total)


# --------------------------------------------------------------------------- (j) scene and colours


def _scene_of(path: Path, sim: str) -> dict:
    return next(json.loads(m.data) for _, c, m in _messages(path) if c.topic == f"/{sim}/scene")


def test_scene_does_not_depend_on_parameter_names(tmp_path):
    """The drawing comes from frames and inertia: renaming a parameter changes nothing."""
    import re

    from xval.symbolic.description import parse_description

    text = DESCRIPTION.read_text()
    renamed = re.sub(r"\bl\b", "rod_length", re.sub(r"\br\b", "rod_radius", text))
    assert renamed != text
    scenes = []
    for i, src in enumerate((text, renamed)):
        d = parse_description(src)
        t = np.arange(3) * DT
        tr = Trajectory(t=t, x=np.tile(d.op, (3, 1)), u=np.zeros((3, 4)), H=np.zeros(3))
        p = mcap_log.write_scenario_mcap(tmp_path / f"{i}.mcap", "lq", [RunResult("reference", "lq", "ok", trajectory=tr)],
                                         d, metadata={}, attachments={})
        scenes.append(_scene_of(p, "reference"))
    assert scenes[0] == scenes[1]


@given(
    dims=st.tuples(*[st.floats(0.01, 1.0)] * 3),
    mass=st.floats(0.1, 20.0),
    com=st.tuples(*[st.floats(-0.5, 0.5).map(lambda v: round(v, 6))] * 3),  # within the description's range
)
@settings(max_examples=30, deadline=None)
def test_a_uniform_box_is_drawn_as_itself(dims, mass, com):
    """A link with a solid box's inertia is drawn as that box, centred at its centre of mass."""
    from xval.harness.mcap_scene import scene_update
    from xval.symbolic.description import parse_description

    a, b, c = dims
    I = [mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12]
    text = f"""schema = "xval.robot/1"
[robot]
name = "box"
gravity = [0.0, 0.0, -9.81]
op = [0.0, 0.0]
actuated = [1]
[parameters]
[[joints]]
name = "j1"
type = "revolute"
a = 0.0
d = 0.0
alpha = 0.0
[[links]]
name = "body"
mass = {mass!r}
com = [{com[0]!r}, {com[1]!r}, {com[2]!r}]
inertia = [[{I[0]!r}, 0.0, 0.0], [0.0, {I[1]!r}, 0.0], [0.0, 0.0, {I[2]!r}]]
"""
    d = parse_description(text)
    scene = scene_update(d, "sim", ["sim/body"], 0, {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0})
    cubes = [cube for e in scene["entities"] for cube in e["cubes"]]
    assert len(cubes) == 1
    cube = cubes[0]
    p, o, s = cube["pose"]["position"], cube["pose"]["orientation"], cube["size"]
    assert [p["x"], p["y"], p["z"]] == pytest.approx(list(com), abs=1e-12)
    # the box's edges, rotated by its orientation, are the link axes scaled by a, b, c (in some order)
    x, y, z, w = o["x"], o["y"], o["z"], o["w"]
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    edges = np.abs(R * np.array([s["x"], s["y"], s["z"]]))  # column j: edge j in link axes
    assert np.allclose(np.sort(edges.sum(1)), np.sort(edges.max(1)), atol=1e-6 * max(dims))  # axis-aligned
    assert edges.max(1) == pytest.approx(list(dims), rel=1e-6, abs=1e-9)


def test_colours_come_from_the_engine_registry(mcap_file):
    from xval.harness.engines.registry import engine_spec

    def rgb(sim: str) -> tuple[float, float, float]:
        col = _scene_of(mcap_file, sim)["entities"][0]["cubes"][0]["color"]
        return col["r"], col["g"], col["b"]

    hexa = engine_spec("mujoco").colour.lstrip("#")
    assert rgb("mujoco") == pytest.approx([int(hexa[i:i + 2], 16) / 255 for i in (0, 2, 4)])
    light, base = rgb("lockstep-mujoco"), rgb("mujoco")
    assert all(lc >= bc for lc, bc in zip(light, base)) and light != base  # a lighter tint
    r, g, b = rgb("reference")
    assert r == g == b  # grey
