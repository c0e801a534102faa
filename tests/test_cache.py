"""The content-addressed model cache: hits, corruption, concurrency, keys."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from two_r import two_r_toml

from xval.symbolic.cache import DESCRIPTIONS, LINEARIZATIONS, MANIFEST, SIDE_STORES, cache_root, verify
from xval.symbolic.model import load_model

ROBOT = two_r_toml("cache_2r")

STATES = np.random.default_rng(2).normal(size=(6, 4))


def fingerprint(model) -> np.ndarray:
    """Numbers that depend on every compiled function family."""
    out = []
    for s in STATES:
        q, qd = s[:2], s[2:]
        out += [model.mass_matrix(q).ravel(), model.bias(q, qd), model.coriolis_matrix(q, qd).ravel()]
        out += [model.phi_d(q, qd, qd).ravel(), model.phi_e(q, qd), model.forward_dynamics(q, qd, q)]
    out += [m.ravel() for m in model.linearization()]
    return np.concatenate(out)


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    """One private cache folder and one description for this module."""
    folder = tmp_path_factory.mktemp("cache-tests")
    mp = pytest.MonkeyPatch()
    mp.setenv("XVAL_CACHE_DIR", str(folder / "cache"))
    path = folder / "cache_2r.toml"
    path.write_text(ROBOT)
    yield path
    mp.undo()


@pytest.fixture(scope="module")
def reference(cache_env):
    """The cold load, then the warm one."""
    cold = load_model(cache_env)
    warm = load_model(cache_env)
    return cold, warm


def test_cold_then_warm(cache_env, reference):
    cold, warm = reference
    assert cold.meta["cache_hit"] is False
    assert warm.meta["cache_hit"] is True
    assert cold.key == warm.key
    assert cold.folder == warm.folder == cache_root() / cold.key
    assert verify(cold.folder)
    np.testing.assert_array_equal(fingerprint(cold), fingerprint(warm))
    assert warm.meta["timings_s"]["warm_load"] < 1.0
    # a forced rebuild derives again and gives the same numbers
    again = load_model(cache_env, rebuild=True)
    assert again.meta["cache_hit"] is False
    np.testing.assert_array_equal(fingerprint(again), fingerprint(cold))
    assert load_model(cache_env).meta["cache_hit"] is True


def _lib(folder):
    """The entry's compiled library (its name carries its content hash)."""
    (lib,) = folder.glob("model-*.so")
    return lib


def _replace(path: Path, data: bytes) -> None:
    """Write new bytes under ``path`` as a new file.

    Never truncate in place: this process may have model.so mapped, and
    shrinking a mapped file under it ends in SIGBUS.
    """
    tmp = path.with_name(path.name + ".corrupt")
    tmp.write_bytes(data)
    os.replace(tmp, path)


CORRUPTIONS = {
    "truncated model.so": lambda f: _replace(_lib(f), _lib(f).read_bytes()[:1000]),
    "flipped byte in model.so": lambda f: _replace(
        _lib(f), (lambda b: b[:4000] + bytes([b[4000] ^ 0xFF]) + b[4001:])(_lib(f).read_bytes())
    ),
    "garbage model.json": lambda f: _replace(f / "model.json", b"{ not json"),
    "edited model.json": lambda f: _replace(
        f / "model.json", (f / "model.json").read_text().replace('"n": 2', '"n": 3').encode()
    ),
    "deleted manifest.json": lambda f: (f / MANIFEST).unlink(),
    "garbage manifest.json": lambda f: _replace(f / MANIFEST, b"[1, 2"),
    "deleted model.json": lambda f: (f / "model.json").unlink(),
    "truncated M.casadi": lambda f: _replace(f / "M.casadi", (f / "M.casadi").read_bytes()[:10]),
}


@pytest.mark.parametrize("corrupt", list(CORRUPTIONS), ids=list(CORRUPTIONS))
def test_corrupt_entry_is_rebuilt(cache_env, reference, corrupt):
    cold, _ = reference
    expected = fingerprint(cold)
    model = load_model(cache_env)
    assert model.meta["cache_hit"] is True
    folder = model.folder
    CORRUPTIONS[corrupt](folder)
    assert not verify(folder)
    rebuilt = load_model(cache_env)
    assert rebuilt.meta["cache_hit"] is False
    assert rebuilt.key == cold.key and rebuilt.folder == folder
    assert verify(folder)
    np.testing.assert_array_equal(fingerprint(rebuilt), expected)
    # and a new process loads the rebuilt entry warm and gets the same numbers
    np.testing.assert_array_equal(_load_in_subprocess(cache_env)["fingerprint"], expected)
    leftovers = [p.name for p in cache_root().iterdir() if p.name.startswith((".build-", ".trash-"))]
    assert leftovers == []


_CHILD = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    from xval.symbolic.model import load_model
    from test_cache import fingerprint
    start = float(sys.argv[2])
    while time.time() < start:
        time.sleep(0.001)
    m = load_model(sys.argv[1])
    print(json.dumps({{"hit": m.meta["cache_hit"], "key": m.key, "fingerprint": fingerprint(m).tolist()}}))
    """
).format(tests=str(Path(__file__).resolve().parent))


def _spawn(path: Path, start: float, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), repr(start)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _load_in_subprocess(path: Path) -> dict:
    proc = _spawn(path, 0.0, _child_env())
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["hit"] is True
    return res


def test_two_processes_derive_the_same_fresh_description(tmp_path):
    path = tmp_path / "fresh.toml"
    path.write_text(ROBOT.replace("mass = 1.2", "mass = 1.3"))
    env = _child_env()
    env["XVAL_CACHE_DIR"] = str(tmp_path / "cache")
    start = time.time() + 2.0  # both start deriving at the same moment (after their imports)
    procs = [_spawn(path, start, env) for _ in range(2)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert not (results[0]["hit"] and results[1]["hit"])  # they started on an empty cache
    assert results[0]["key"] == results[1]["key"]
    assert results[0]["fingerprint"] == results[1]["fingerprint"]
    root = tmp_path / "cache"
    # besides the entries, the cache holds the remembered linearizations and descriptions
    # (symbolic.linearization_memo, symbolic.description_memo): only whole files
    side = {LINEARIZATIONS: ".npz", DESCRIPTIONS: ".pickle"}
    assert set(side) == set(SIDE_STORES)
    entries = [p for p in root.iterdir() if not p.name.startswith(".") and p.name not in side]
    assert [p.name for p in entries] == [results[0]["key"]]
    for folder, suffix in side.items():
        assert all(p.suffix == suffix and not p.name.startswith(".") for p in (root / folder).glob("*"))
    assert verify(entries[0])
    assert [p.name for p in root.iterdir() if p.name.startswith((".build-", ".trash-"))] == []
    # a third load is a hit
    env_hit = _child_env()
    env_hit["XVAL_CACHE_DIR"] = str(root)
    proc = _spawn(path, 0.0, env_hit)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["hit"] is True


def test_a_changed_number_changes_the_key(cache_env, reference, tmp_path):
    cold, _ = reference
    other = tmp_path / "cache_2r.toml"
    other.write_text(ROBOT.replace("mass = 2.5", "mass = 2.6"))
    changed = load_model(other)
    assert changed.meta["cache_hit"] is False
    assert changed.key != cold.key
    assert changed.folder != cold.folder
    assert not np.array_equal(changed.a, cold.a)
    # the same bytes under another name share the entry
    same = tmp_path / "renamed.toml"
    same.write_text(ROBOT)
    assert load_model(same).key == cold.key
