"""A corrupted deferred library (the second cache entry, compiled on first use) is rebuilt or left to CasADi.

A model past ``codegen.DEFER_ABOVE`` instructions compiles fd, xdot, C and
phi_d on first use into a second verified cache entry.  Here the threshold is
0, so the 2R arm of tests/two_r.py defers them.  The entries are built in a
child process: the library is then opened for the first time by this one
after it was damaged (a library already loaded in a process would be served
again from memory, whatever the file now holds).

* damaged with the entry's manifest as it was (truncated, garbage): the
  cache sees the mismatch, removes the entry and compiles it again;
* replaced with the manifest made to agree (a file swapped with its hashes):
  the loader must refuse the library itself (garbage, or another model's),
  and CasADi evaluates the functions, said in
  ``meta["deferred_backend"] == "casadi"`` and ``meta["deferred_problem"]``.
  (A *truncated* library with agreeing hashes is not tried: opening it in
  the process is a SIGBUS, which no loader can catch; the manifest's hashes,
  checked before every load, are the defence.)

In every case the numbers are CasADi's own (the same description loaded
with ``compiler=False``).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from two_r import two_r_toml

import xval.symbolic.codegen as codegen
from xval.symbolic.cache import MANIFEST
from xval.symbolic.model import load_model

TOML = two_r_toml("deferred_2r")
#: CasADi against a compiled library: the loaders' own probe tolerance; CasADi against CasADi: one ulp-ish.
RTOL_C = 1e-12
RTOL_CASADI = 1e-13

_BUILD = """
import sys
import numpy as np
import xval.symbolic.codegen as codegen
codegen.DEFER_ABOVE = 0
from xval.symbolic.model import load_model
m = load_model(sys.argv[1])
assert m.backend == "c" and m.meta["deferred"], m.meta.get("fallback_reason")
m.forward_dynamics(np.zeros(m.n), np.zeros(m.n), np.zeros(m.n))
assert m.meta["deferred_backend"] == "c", m.meta["deferred_problem"]
"""


def _description(tmp_path: Path, mass: str = "1.2") -> Path:
    path = tmp_path / f"deferred_2r_{mass}.toml"
    path.write_text(TOML.replace("mass = 1.2", f"mass = {mass}"))
    return path


def _build_in_child(path: Path, cache: Path) -> None:
    env = {**os.environ, "XVAL_CACHE_DIR": str(cache)}
    proc = subprocess.run([sys.executable, "-c", _BUILD, str(path)], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr


def _deferred_folders(cache: Path) -> dict[str, Path]:
    """Each deferred entry of the cache by the key of the model entry it belongs to (its key material's ``entry``)."""
    out = {}
    for info in cache.glob("*/deferred.json"):
        key = json.loads((info.parent / "key.json").read_text())
        out[key["entry"]] = info.parent
    return out


def _rehash(folder: Path) -> None:
    """Make the manifest agree with the files as they now are (what a swapped entry would carry)."""
    manifest = json.loads((folder / MANIFEST).read_text())
    manifest["files"] = {n: hashlib.sha256((folder / n).read_bytes()).hexdigest() for n in manifest["files"]}
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1))


def _states() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    return rng.uniform(-np.pi, np.pi, 2), rng.standard_normal(2), rng.standard_normal(2)


def _assert_deferred_match(model, truth, rtol: float) -> None:  # noqa: ANN001
    """fd, xdot, C and phi_d of ``model`` against CasADi's own evaluation (``truth``)."""
    q, qd, tau = _states()
    fd = model.forward_dynamics(q, qd, tau)
    assert np.abs(fd).max() > 1.0  # a state where the terms are not small, so a wrong library shows
    np.testing.assert_allclose(fd, truth.forward_dynamics(q, qd, tau), rtol=rtol, atol=0)
    x = np.concatenate([q, qd])
    np.testing.assert_allclose(model.state_derivative(x, tau), truth.state_derivative(x, tau), rtol=rtol, atol=0)
    np.testing.assert_allclose(model.coriolis_matrix(q, qd), truth.coriolis_matrix(q, qd), rtol=rtol, atol=1e-15)
    np.testing.assert_allclose(model.phi_d(q, qd, tau), truth.phi_d(q, qd, tau), rtol=rtol, atol=1e-15)


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("XVAL_CACHE_DIR", str(folder))
    monkeypatch.setattr(codegen, "DEFER_ABOVE", 0)
    return folder


def _truth(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # noqa: ANN202
    """CasADi's own evaluation of ``path`` (a cache of its own: no compiled library at all)."""
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "casadi"))
    truth = load_model(path, compiler=False)
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    assert truth.backend == "casadi" and not truth.meta["deferred"]
    return truth


def _garbage(library: Path) -> None:
    library.write_bytes(np.random.default_rng(3).integers(0, 256, library.stat().st_size, dtype=np.uint8).tobytes())


def _truncate(library: Path) -> None:
    data = library.read_bytes()
    library.write_bytes(data[: len(data) // 3])


@pytest.mark.parametrize("damage", [_truncate, _garbage], ids=["truncated", "garbage"])
def test_a_damaged_deferred_library_is_compiled_again(cache, tmp_path, monkeypatch, damage):
    path = _description(tmp_path)
    _build_in_child(path, cache)
    model = load_model(path)
    assert model.meta["cache_hit"] is True and model.meta["deferred"]
    (folder,) = _deferred_folders(cache).values()
    info = json.loads((folder / "deferred.json").read_text())
    damage(folder / info["library"])
    truth = _truth(path, tmp_path, monkeypatch)
    _assert_deferred_match(model, truth, RTOL_C)
    assert model.meta["deferred_cache_hit"] is False  # the damaged entry was a miss
    assert model.meta["deferred_backend"] == "c" and model.meta["deferred_problem"] == ""
    rebuilt = folder / info["library"]
    assert rebuilt.stat().st_size > 0 and json.loads((folder / MANIFEST).read_text())["files"][info["library"]] == hashlib.sha256(rebuilt.read_bytes()).hexdigest()


def test_a_garbage_deferred_library_its_manifest_agreeing_falls_back_to_casadi(cache, tmp_path, monkeypatch):
    path = _description(tmp_path)
    _build_in_child(path, cache)
    model = load_model(path)
    (folder,) = _deferred_folders(cache).values()
    info = json.loads((folder / "deferred.json").read_text())
    _garbage(folder / info["library"])
    _rehash(folder)
    truth = _truth(path, tmp_path, monkeypatch)
    _assert_deferred_match(model, truth, RTOL_CASADI)
    assert model.meta["deferred_cache_hit"] is True  # the cache could not tell: the loader did
    assert model.meta["deferred_backend"] == "casadi"
    assert info["library"] in model.meta["deferred_problem"]


def test_a_deferred_library_of_another_model_falls_back_to_casadi(cache, tmp_path, monkeypatch):
    light, heavy = _description(tmp_path, "1.2"), _description(tmp_path, "1.3")
    _build_in_child(light, cache)
    _build_in_child(heavy, cache)
    a, b = load_model(light), load_model(heavy)
    folders = _deferred_folders(cache)
    assert set(folders) == {a.key, b.key}
    info_a = json.loads((folders[a.key] / "deferred.json").read_text())
    info_b = json.loads((folders[b.key] / "deferred.json").read_text())
    # the m = 1.3 arm's deferred library replaced by the m = 1.2 arm's (a complete, working library), hashes agreeing
    (folders[b.key] / info_b["library"]).write_bytes((folders[a.key] / info_a["library"]).read_bytes())
    _rehash(folders[b.key])
    truth = _truth(heavy, tmp_path, monkeypatch)
    light_truth = _truth(light, tmp_path, monkeypatch)
    q, qd, tau = _states()
    assert np.abs(truth.forward_dynamics(q, qd, tau) - light_truth.forward_dynamics(q, qd, tau)).max() > 1e-3  # a mix-up shows
    _assert_deferred_match(b, truth, RTOL_CASADI)
    assert b.meta["deferred_cache_hit"] is True
    assert b.meta["deferred_backend"] == "casadi"
    assert "another model" in b.meta["deferred_problem"] and info_b["library"] in b.meta["deferred_problem"]


def test_a_garbage_main_library_its_manifest_agreeing_falls_back_to_casadi(cache, tmp_path, monkeypatch):
    """The model's own library (not the deferred one) replaced by garbage with agreeing hashes: CasADi, said why."""
    path = _description(tmp_path)
    _build_in_child(path, cache)
    (folder,) = (p.parent for p in cache.glob("*/model.json"))
    meta = json.loads((folder / "model.json").read_text())
    _garbage(folder / meta["library"])
    _rehash(folder)
    truth = _truth(path, tmp_path, monkeypatch)
    model = load_model(path)
    assert model.meta["cache_hit"] is True  # the cache could not tell: the loader did
    assert model.backend == "casadi" and meta["library"] in model.meta["fallback_reason"]
    q, qd, _ = _states()
    np.testing.assert_allclose(model.mass_matrix(q), truth.mass_matrix(q), rtol=RTOL_CASADI, atol=1e-15)
    np.testing.assert_allclose(model.bias(q, qd), truth.bias(q, qd), rtol=RTOL_CASADI, atol=1e-15)
