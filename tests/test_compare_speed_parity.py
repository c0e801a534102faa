"""`xval compare` overlapped (plots and MCAP logs in worker processes) writes what the serial path writes.

Not timed: these tests only check that :attr:`CompareOptions.overlap` changes
no number and no byte of the run folder (timings and the MCAP attachment's
creation time aside), and that the workers' failures surface as the serial
path's would.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from engine_helpers import require_engine
from xval.harness.compare import CompareOptions, run_compare
from xval.harness.engines.registry import ENGINE_NAMES
from xval.harness.isolation import isolation_enabled
from xval.harness.mcap_pending import PendingMcap
from xval.harness.mcap_write import write_scenario_mcap
from xval.harness.report import render
from xval.harness.report_codec import encode
from xval.harness.report_schema import Report
from xval.harness.results import RunResult, Trajectory
from xval.symbolic.description import load_description
from xval.symbolic.model import DEFAULT_ROBOT

SHORT = dict(duration=0.3, static_states=10)


@pytest.fixture(scope="module")
def serial_and_overlapped(tmp_path_factory):
    for name in ENGINE_NAMES:
        require_engine(name)
    assert isolation_enabled(), "the overlapped path needs fork (XVAL_IN_PROCESS unset)"
    base = tmp_path_factory.mktemp("parity")
    run_compare(CompareOptions(out=base / "serial", overlap=False, **SHORT))
    run_compare(CompareOptions(out=base / "overlap", overlap=True, **SHORT))
    return base / "serial", base / "overlap"


def _comparable(folder: Path) -> dict:
    report = Report.from_json((folder / "report.json").read_text(encoding="utf-8"))
    return encode(report, keep_volatile=False, as_text=False)


def _mcap_records(path: Path) -> dict:
    """Everything an MCAP file holds, the attachment's creation time and the report's volatile fields left out."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = sorted((c.id, c.topic, c.message_encoding, c.schema_id, tuple(sorted(c.metadata.items()))) for c in summary.channels.values())
        schemas = sorted((s.id, s.name, s.encoding, s.data) for s in summary.schemas.values())
        messages = [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, ch, m in reader.iter_messages(log_time_order=False)]
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        for name, record in metadata:
            if name == "xval.simulators":  # each run's wall time is a timing
                record["runs"] = [{k: v for k, v in r.items() if k != "wall_s"} for r in json.loads(record["runs"])]
        attachments = []
        for a in reader.iter_attachments():
            data = a.data
            if a.name == "report.json":
                data = json.dumps(encode(Report.from_json(a.data.decode()), keep_volatile=False, as_text=False), sort_keys=True).encode()
            attachments.append((a.name, a.media_type, a.log_time, data))
        header = reader.get_header()
    return {"header": (header.profile, header.library), "channels": channels, "schemas": schemas, "messages": messages,
            "metadata": metadata, "attachments": attachments}


def test_overlapped_report_json_has_the_serial_numbers(serial_and_overlapped):
    serial, overlap = serial_and_overlapped
    a, b = _comparable(serial), _comparable(overlap)
    assert a["engines"].keys() == set(("reference", *ENGINE_NAMES))
    assert a == b


def test_overlapped_run_folder_has_the_same_files(serial_and_overlapped):
    serial, overlap = serial_and_overlapped
    names = lambda d: sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file() and p.name != ".xval-run.json")
    assert names(serial) == names(overlap)
    assert any(n.startswith("plots/") for n in names(serial)) and any(n.endswith(".mcap") for n in names(serial))
    for rel in names(serial):  # trajectories, CSV and plots: byte for byte
        if rel.startswith("plots/") or rel.endswith((".csv", ".npz", ".sim-log", "ctrl.json", ".foxglove-layout.json")):
            assert (serial / rel).read_bytes() == (overlap / rel).read_bytes(), rel


def test_overlapped_mcap_logs_hold_the_serial_records(serial_and_overlapped):
    serial, overlap = serial_and_overlapped
    for scen in ("lq", "passive"):
        a, b = _mcap_records(serial / f"{scen}.mcap"), _mcap_records(overlap / f"{scen}.mcap")
        assert len(a["messages"]) > 100 and [n for n, _ in a["metadata"]] == ["xval.run", "xval.simulators"]
        assert a == b, scen


def test_overlapped_pages_equal_pages_drawn_from_the_folder(serial_and_overlapped, tmp_path):
    # the page drawn with the worker's figures is the one render() draws from the folder's own files
    _, overlap = serial_and_overlapped
    again = tmp_path / "again"
    shutil.copytree(overlap, again)
    render(again)
    for rel in ("report.md", "report.html"):
        assert (again / rel).read_bytes() == (overlap / rel).read_bytes(), rel
    assert sorted(p.name for p in (again / "plots").iterdir()) == sorted(p.name for p in (overlap / "plots").iterdir())


def _runs() -> tuple[list[RunResult], object]:
    desc = load_description(DEFAULT_ROBOT)
    n = desc.n
    t = np.linspace(0.0, 0.5, 51)
    rng = np.random.default_rng(3)
    out = []
    for sim in ("reference", "mujoco"):
        x = np.cumsum(rng.normal(scale=1e-2, size=(t.size, 2 * n)), axis=0)
        tr = Trajectory(t=t, x=x, u=rng.normal(size=(t.size, n)), H=rng.normal(size=t.size))
        out.append(RunResult(sim, "lq", "ok", trajectory=tr, info={"integrator": "euler"}))
    return out, desc


def test_pending_mcap_writes_the_bytes_write_scenario_mcap_writes(tmp_path):
    # without attachments nothing in the file depends on the clock: the two files are equal byte for byte
    runs, desc = _runs()
    serial = write_scenario_mcap(tmp_path / "a.mcap", "lq", runs, desc, metadata={"k": "v"}, attachments={})
    pending = PendingMcap("lq", runs, desc, attach=False)
    pending.submit(tmp_path / "b.mcap", metadata={"k": "v"}, attachments={})
    assert pending.result() == tmp_path / "b.mcap"
    assert serial.read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_a_killed_mcap_worker_costs_only_time(tmp_path):
    # the worker dies (a native crash) before the file is written: the same bytes and layout are written here
    import os
    import signal

    from xval.harness.foxglove_layout import layout_path

    runs, desc = _runs()
    serial = write_scenario_mcap(tmp_path / "a.mcap", "lq", runs, desc, metadata={"k": "v"}, attachments={}, layout=True)
    pending = PendingMcap("lq", runs, desc, attach=False)
    os.kill(pending._job._proc.pid, signal.SIGKILL)
    pending.submit(tmp_path / "b.mcap", metadata={"k": "v"}, attachments={}, layout=True)
    assert pending.result() == tmp_path / "b.mcap"
    assert serial.read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert layout_path(serial).read_bytes() == layout_path(tmp_path / "b.mcap").read_bytes()


def test_pending_mcap_raises_what_write_scenario_mcap_raises(tmp_path):
    runs, desc = _runs()
    twice = runs + [runs[1]]  # two runs on the same topics
    with pytest.raises(ValueError, match="two runs publish on"):
        write_scenario_mcap(tmp_path / "a.mcap", "lq", twice, desc, metadata={}, attachments={})
    pending = PendingMcap("lq", twice, desc, attach=False)
    pending.submit(tmp_path / "b.mcap", metadata={}, attachments={})
    with pytest.raises(ValueError, match="two runs publish on"):
        pending.result()
    assert not (tmp_path / "b.mcap").exists()


def test_pending_mcap_refuses_attachments_it_was_not_started_for(tmp_path):
    runs, desc = _runs()
    pending = PendingMcap("lq", runs, desc, attach=False)
    try:
        with pytest.raises(ValueError, match="attach=False"):
            pending.submit(tmp_path / "c.mcap", attachments={"a.json": b"{}"})
    finally:
        pending.cancel()


def test_pending_mcap_in_process_writes_the_same_bytes(tmp_path, monkeypatch):
    runs, desc = _runs()
    serial = write_scenario_mcap(tmp_path / "a.mcap", "lq", runs, desc, metadata={"k": "v"}, attachments={})
    monkeypatch.setenv("XVAL_IN_PROCESS", "1")
    pending = PendingMcap("lq", runs, desc, attach=False)
    pending.submit(tmp_path / "b.mcap", metadata={"k": "v"}, attachments={})
    assert pending.result().read_bytes() == serial.read_bytes()


def test_pending_mcap_whose_worker_dies_is_written_in_process(tmp_path):
    import os
    import signal

    runs, desc = _runs()
    serial = write_scenario_mcap(tmp_path / "a.mcap", "lq", runs, desc, metadata={"k": "v"}, attachments={})
    pending = PendingMcap("lq", runs, desc, attach=False)
    os.kill(pending._job._proc.pid, signal.SIGKILL)  # a native crash in the worker
    pending.submit(tmp_path / "b.mcap", metadata={"k": "v"}, attachments={})
    assert pending.result().read_bytes() == serial.read_bytes()


def test_static_check_whose_worker_dies_is_checked_engine_by_engine(serial_and_overlapped, tmp_path, monkeypatch):
    import os
    import signal

    from xval.harness import check, isolation

    real = check.run_check

    def crashing_in_a_worker(*args, **kwargs):
        if isolation._worker["conn"] is not None:  # the one static-check worker: a native crash
            os.kill(os.getpid(), signal.SIGSEGV)
        return real(*args, **kwargs)

    monkeypatch.setattr(check, "run_check", crashing_in_a_worker)
    serial, _ = serial_and_overlapped
    run_compare(CompareOptions(out=tmp_path / "run", overlap=True, render=False, mcap=False, **SHORT))
    got, want = _comparable(tmp_path / "run")["static_check"], _comparable(serial)["static_check"]
    assert set(want["engines"]) == set(ENGINE_NAMES) and all(e["ok"] for e in want["engines"].values())
    assert got == want


@pytest.mark.parametrize("chunk_size", [1024 * 1024, 3000, 1])
def test_bulk_messages_write_the_bytes_the_library_writes_one_by_one(tmp_path, monkeypatch, chunk_size):
    # the batched path against mcap's own Writer.add_message, message by message; small chunk
    # sizes close many chunks (1 byte: one message a chunk), with the channels interleaved in each
    import xval.harness.mcap_write as mw

    runs, desc = _runs()
    monkeypatch.setattr(mw, "CHUNK_SIZE", chunk_size)
    bulk = write_scenario_mcap(tmp_path / "bulk.mcap", "lq", runs, desc, metadata={"k": "v"}, attachments={}).read_bytes()
    called = []
    monkeypatch.setattr(mw, "_add_messages_bulk", lambda *a: called.append(1) and False)
    one_by_one = write_scenario_mcap(tmp_path / "one.mcap", "lq", runs, desc, metadata={"k": "v"}, attachments={}).read_bytes()
    assert called == [1]
    assert bulk == one_by_one
    with open(tmp_path / "bulk.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count > 100
    assert (summary.statistics.chunk_count == 1) == (chunk_size == 1024 * 1024)
