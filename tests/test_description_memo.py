"""Description TOMLs remembered in the cache: the description parsed, bit for bit, and parsed again when the file is bad."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from xval.symbolic import description as D
from xval.symbolic.cache import DESCRIPTIONS
from xval.symbolic.errors import DescriptionError

#: The committed robot descriptions (the table file holds the paper's printed relations, not a robot).
ROBOTS = sorted(p for p in (Path(__file__).resolve().parents[1] / "symbolic" / "robots").glob("*.toml") if p.stem != "hoshino_furuta_table3")


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    """A private, empty cache, and no description kept in this process."""
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    D._parsed.cache_clear()
    yield tmp_path / "cache" / DESCRIPTIONS
    D._parsed.cache_clear()


def _fresh(path: Path):
    return D._parse_toml_text(path.read_text(), str(path))


def _canon(obj):
    """A comparable form of a description: dataclass fields, sympy expressions by ``srepr``, arrays as lists."""
    import dataclasses

    import numpy as np
    import sympy as sp

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__name__, tuple((f.name, _canon(getattr(obj, f.name))) for f in dataclasses.fields(obj)))
    if isinstance(obj, (sp.Basic, sp.MatrixBase)):
        return ("sympy", sp.srepr(obj))
    if isinstance(obj, np.ndarray):
        return ("array", obj.dtype.str, obj.shape, obj.tolist())
    if isinstance(obj, dict):
        return ("dict", tuple((_canon(k), _canon(v)) for k, v in obj.items()))
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, tuple(_canon(v) for v in obj))
    if isinstance(obj, (set, frozenset)):
        return ("set", tuple(sorted(repr(_canon(v)) for v in obj)))
    return obj


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda p: p.stem)
def test_the_remembered_description_is_the_parsed_one(cache, robot):
    first = D.load_description(robot)
    assert len(list(cache.glob("*.pickle"))) == 1
    D._parsed.cache_clear()
    again = D.load_description(robot)  # read from the file
    want = _canon(_fresh(robot))
    assert _canon(first) == want
    assert _canon(again) == want
    assert again.n == first.n and again.values == first.values and again.name == first.name


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "other key", "other object"])
def test_a_bad_file_is_parsed_again(cache, damage):
    robot = ROBOTS[0]
    want = _canon(D.load_description(robot))
    (file,) = cache.glob("*.pickle")
    good = file.read_bytes()
    file.write_bytes({"garbage": os.urandom(len(good)), "truncated": good[: len(good) // 2], "empty": b"",
                      "other key": pickle.dumps(("0" * 64, pickle.loads(good)[1])),
                      "other object": pickle.dumps((pickle.loads(good)[0], {"not": "a description"}))}[damage])
    D._parsed.cache_clear()
    assert _canon(D.load_description(robot)) == want
    assert pickle.loads(file.read_bytes())[0] == pickle.loads(good)[0]  # rewritten whole
    D._parsed.cache_clear()
    assert _canon(D.load_description(robot)) == want


def test_another_text_or_path_is_another_entry(cache, tmp_path):
    robot = ROBOTS[0]
    D.load_description(robot)
    moved = tmp_path / "moved.toml"
    moved.write_text(robot.read_text())
    D.load_description(moved)  # the path is in the description and in its errors
    changed = tmp_path / "changed.toml"
    changed.write_text(robot.read_text() + "\n# a comment\n")
    D.load_description(changed)
    assert len(list(cache.glob("*.pickle"))) == 3


def test_a_description_that_fails_its_checks_is_not_stored(cache, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(ROBOTS[0].read_text().replace("[[links]]", "[[linkz]]", 1))
    with pytest.raises(DescriptionError):
        D.load_description(bad)
    assert list(cache.glob("*.pickle")) == []


def test_an_unwritable_cache_only_costs_the_parse(cache):
    cache.parent.mkdir(parents=True)
    cache.write_text("not a folder")
    robot = ROBOTS[0]
    assert _canon(D.load_description(robot)) == _canon(_fresh(robot))
    assert cache.read_text() == "not a folder"


def test_a_warm_process_does_not_parse(cache):
    robot = ROBOTS[0]
    D.load_description(robot)
    code = (
        "import sys\n"
        "from xval.symbolic.description import load_description\n"
        f"d = load_description({str(robot)!r})\n"
        "assert d.n > 0\n"
        "assert 'xval.symbolic.description_reader' not in sys.modules, 'parsed again'\n"
        "print('ok')\n"
    )
    env = dict(os.environ, XVAL_CACHE_DIR=str(cache.parent))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"
