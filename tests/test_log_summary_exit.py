"""``xval log summary FILE``: exit 0 for a valid log, 1 for a damaged one, 2 for a file that is not MCAP.

Every damaged copy is made from one small log written by xval itself; a
single flipped bit anywhere in it (data, chunk, schema, summary, footer) must
make the summary say INVALID and the command exit 1.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xval.harness import mcap_log
from xval.harness.cli import main
from xval.harness.results import RunResult, Trajectory
from xval.symbolic.description import load_description
from xval.symbolic.model import DEFAULT_ROBOT

MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def log_file(tmp_path_factory) -> Path:
    """A small, valid xval log: one reference run of 11 control instants."""
    desc = load_description(DEFAULT_ROBOT)
    t = np.arange(11) * 0.01
    q = np.tile(desc.op[: desc.n], (11, 1)) + 0.01 * np.sin(t)[:, None]
    tr = Trajectory(t=t, x=np.hstack([q, np.zeros_like(q)]), u=np.zeros((11, desc.n)), H=np.zeros(11))
    path = tmp_path_factory.mktemp("log") / "lq.mcap"
    mcap_log.write_scenario_mcap(path, "lq", [RunResult("reference", "lq", "ok", trajectory=tr, info={})], desc, metadata={"k": 1}, attachments={"report.json": b"{}"})
    return path


@pytest.fixture
def log_bytes(log_file) -> bytes:
    """The valid log's bytes (read afresh: tests never share a mutable copy)."""
    return log_file.read_bytes()


def _summary(capsys, path: Path) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(["log", "summary", str(path)])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _flipped(data: bytes, offset: int, bit: int = 0) -> bytes:
    b = bytearray(data)
    b[offset] ^= 1 << bit
    return bytes(b)


def _schema_offsets(data: bytes) -> list[int]:
    """Offsets of bytes inside the summary's schema records (their JSON text is stored uncompressed)."""
    offsets = []
    for name in (b"foxglove.JointStates", b"xval.Energy"):
        start = data.rfind(b'"title": "' + name)
        assert start > 0, name
        offsets += [start + 3, data.find(b'"description"', start) + 20, data.find(b"}", start)]
    return offsets


def test_a_valid_log_exits_0(log_bytes, tmp_path, capsys):
    path = tmp_path / "ok.mcap"
    path.write_bytes(log_bytes)
    code, out, err = _summary(capsys, path)
    assert code == 0, out + err
    assert out.rstrip().endswith("valid") and "INVALID" not in out


@pytest.mark.parametrize("keep", [8, 100, 0.5, -30, -1])
def test_a_truncated_log_exits_1(log_bytes, tmp_path, capsys, keep):
    n = int(len(log_bytes) * keep) if isinstance(keep, float) else (keep if keep > 0 else len(log_bytes) + keep)
    path = tmp_path / "cut.mcap"
    path.write_bytes(log_bytes[:n])
    code, out, err = _summary(capsys, path)
    assert code == 1, out + err
    assert "INVALID" in out and "Traceback" not in out + err


def test_a_flipped_byte_in_the_data_exits_1(log_bytes, tmp_path, capsys):
    path = tmp_path / "flip.mcap"
    path.write_bytes(_flipped(log_bytes, len(log_bytes) // 10))
    code, out, err = _summary(capsys, path)
    assert code == 1, out + err
    assert "INVALID" in out


@pytest.mark.parametrize("which", range(6))
def test_a_flipped_byte_in_a_schema_exits_1(log_bytes, tmp_path, capsys, which):
    offset = _schema_offsets(log_bytes)[which]
    path = tmp_path / "schema.mcap"
    path.write_bytes(_flipped(log_bytes, offset))
    assert not mcap_log.summarize(path)["valid"]
    code, out, err = _summary(capsys, path)
    assert code == 1, out + err
    assert "INVALID" in out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7))
def test_any_single_bit_flip_makes_the_log_invalid(log_file, tmp_path, where, bit):
    log_bytes = log_file.read_bytes()
    path = tmp_path / "any.mcap"
    path.write_bytes(_flipped(log_bytes, int(where * len(log_bytes)), bit))
    s = mcap_log.summarize(path)
    assert not s["valid"], (int(where * len(log_bytes)), bit)
    assert s["problems"]


@pytest.mark.parametrize(
    "content",
    [b"", b"this is a text file, not a log\n", b"\x89PNG\r\n\x1a\n" + bytes(200), b"{\"json\": true}", MAGIC[:5]],
    ids=["empty", "text", "png", "json", "five-bytes-of-magic"],
)
def test_a_file_that_is_not_mcap_exits_2_with_one_line(tmp_path, capsys, content):
    path = tmp_path / "notes.mcap"
    path.write_bytes(content)
    code, out, err = _summary(capsys, path)
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("xval: error:"), err
    assert str(path) in lines[0] and "not an MCAP file" in lines[0]
    assert "Traceback" not in out + err


def test_a_log_whose_head_is_damaged_is_invalid_not_foreign(log_bytes, tmp_path, capsys):
    """A flipped bit in the leading magic leaves the trailing magic: a damaged log, exit 1."""
    path = tmp_path / "head.mcap"
    path.write_bytes(_flipped(log_bytes, 2))
    code, out, err = _summary(capsys, path)
    assert code == 1, out + err
