"""The linearization (A, B) remembered in the cache: the same bits, rebuilt when its file is bad."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from xval.symbolic.cache import LINEARIZATIONS
from xval.symbolic.model import load_model


@pytest.fixture()
def two_r(private_two_r):
    """A private cache and the 2R description (conftest)."""
    return private_two_r


def _built(model) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) built by CasADi in this process, bypassing the memo."""
    A, B = model._linearization_fn()(model.a)
    return np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)


def _files(tmp_path):
    return sorted((tmp_path / "cache" / LINEARIZATIONS).glob("*.npz"))


def test_second_model_reads_the_same_bits(two_r, tmp_path):
    first = load_model(two_r)
    A1, B1 = first.linearization()
    assert first.meta["linearization_cached"] is False
    assert len(_files(tmp_path)) == 1
    second = load_model(two_r)  # a new object: nothing kept in memory
    A2, B2 = second.linearization()
    assert second.meta["linearization_cached"] is True
    Ab, Bb = _built(second)
    np.testing.assert_array_equal(A2, Ab)
    np.testing.assert_array_equal(B2, Bb)
    np.testing.assert_array_equal(A1, A2)
    np.testing.assert_array_equal(B1, B2)


def test_other_parameters_are_another_file(two_r, tmp_path):
    model = load_model(two_r)
    A0, _ = model.linearization()
    heavier = model.with_parameters(model.a * np.linspace(1.2, 1.8, model.n_base))
    A1, _ = heavier.linearization()
    assert heavier.meta["linearization_cached"] is False
    assert len(_files(tmp_path)) == 2
    assert not np.allclose(A0, A1)
    np.testing.assert_array_equal(A1, np.asarray(heavier._linearization_fn()(heavier.a)[0]))


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "other key", "wrong shape", "nan"])
def test_a_bad_file_is_rebuilt(two_r, tmp_path, damage):
    A_ref, B_ref = load_model(two_r).linearization()
    (path,) = _files(tmp_path)
    good = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(os.urandom(len(good)))
    elif damage == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        A, B = A_ref.copy(), B_ref.copy()
        key = str(np.load(path)["key"])
        if damage == "other key":
            key = "0" * 64
        elif damage == "wrong shape":
            A = A[:-1]
        else:
            A[0, 0] = np.nan
        with open(path, "wb") as f:
            np.savez(f, key=np.array(key), A=A, B=B)
    model = load_model(two_r)
    A, B = model.linearization()
    assert model.meta["linearization_cached"] is False
    np.testing.assert_array_equal(A, A_ref)
    np.testing.assert_array_equal(B, B_ref)
    again = load_model(two_r)
    again.linearization()
    assert again.meta["linearization_cached"] is True  # rewritten whole


def test_an_unwritable_cache_only_costs_the_build(two_r, tmp_path):
    model = load_model(two_r)
    (tmp_path / "cache" / LINEARIZATIONS).write_text("not a folder")  # mkdir fails: nothing can be stored
    A, B = model.linearization()
    assert model.meta["linearization_cached"] is False
    Ab, Bb = _built(model)
    np.testing.assert_array_equal(A, Ab)
    np.testing.assert_array_equal(B, Bb)
    assert (tmp_path / "cache" / LINEARIZATIONS).read_text() == "not a folder"  # left as it was


def test_a_warm_process_does_not_build_the_graph(two_r, tmp_path):
    load_model(two_r).linearization()
    code = (
        "import sys\n"
        "from xval.symbolic.model import load_model\n"
        f"m = load_model({str(two_r)!r})\n"
        "A, B = m.linearization()\n"
        "assert m.meta['linearization_cached'] is True\n"
        "assert 'linearization_build' not in m.meta.get('timings_s', {})\n"
        "assert 'xval.symbolic.codegen' not in sys.modules\n"
        "print('ok')\n"
    )
    env = dict(os.environ, XVAL_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"
