"""The model cache cannot serve another description's model, and a cache folder that cannot be
written gives one line naming it and the fix (exit 2), never a traceback.

Also: a build never changes the process's working directory (two builds in
threads do not interfere).
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import shutil
import subprocess
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from two_r import two_r_toml

from xval.harness.cli import main
from xval.symbolic.cache import KEY_FILE, MANIFEST, SIDE_STORES, cache_root
from xval.symbolic.errors import CacheUnwritable
from xval.symbolic.model import DEFAULT_ROBOT, load_model

TWO_R = two_r_toml("integrity_2r")
FIX = "XVAL_CACHE_DIR"


def _two_r(tmp_path: Path, mass: str = "1.2") -> Path:
    path = tmp_path / f"two_r_{mass}.toml"
    path.write_text(TWO_R.replace("mass = 1.2", f"mass = {mass}"))
    return path


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(list(argv))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _zzr1(model) -> float:
    return dict(zip(model.base_names, model.a))["ZZR1"]


# --------------------------------------------------------------------------- another description's entry


def test_an_entry_of_another_description_under_this_key_is_rebuilt(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    two_r = load_model(_two_r(tmp_path))
    pend = load_model(DEFAULT_ROBOT)
    assert abs(_zzr1(two_r) - _zzr1(pend)) > 1e-3  # they differ, so a swap shows
    # a complete, self-consistent entry of the 2R arm, copied under the pendulum's key
    shutil.rmtree(pend.folder)
    shutil.copytree(two_r.folder, pend.folder)
    code, out, err = _run(capsys, "derive", str(DEFAULT_ROBOT), "--json")
    assert code == 0, err
    res = json.loads(out)
    zzr1 = {p["name"]: p["value"] for p in res["base_parameters"]}["ZZR1"]
    assert zzr1 == pytest.approx(_zzr1(pend), rel=1e-12)
    assert res["robot"] == pend.name and res["timings_s"]["cache"] == "miss"
    # and the rebuilt entry is the pendulum's, served warm from now on
    again = load_model(DEFAULT_ROBOT)
    assert again.meta["cache_hit"] is True and again.name == pend.name and again.n == pend.n


def test_a_swapped_entry_is_a_miss_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    a = load_model(_two_r(tmp_path, "1.2"))
    b = load_model(_two_r(tmp_path, "1.3"))
    shutil.rmtree(b.folder)
    shutil.copytree(a.folder, b.folder)
    rebuilt = load_model(_two_r(tmp_path, "1.3"))
    assert rebuilt.meta["cache_hit"] is False
    reason = rebuilt.meta["cache_miss_reason"]
    assert "another" in reason and a.key[:12] in reason, reason
    assert dict(zip(rebuilt.base_names, rebuilt.a)) == pytest.approx(dict(zip(b.base_names, b.a)), rel=1e-12)


@pytest.mark.parametrize("edit", ["manifest key", "key.json", "manifest key and key.json"])
def test_an_entry_edited_to_claim_this_key_is_not_trusted(tmp_path, monkeypatch, edit):
    """Only an entry whose recorded key material is this request's, hashes to the key and matches the manifest is served."""
    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    a = load_model(_two_r(tmp_path, "1.2"))
    b = load_model(_two_r(tmp_path, "1.3"))
    b_manifest = json.loads((b.folder / MANIFEST).read_text())
    b_material = (b.folder / KEY_FILE).read_text()
    shutil.rmtree(b.folder)
    shutil.copytree(a.folder, b.folder)
    if "manifest key" in edit:
        forged = json.loads((b.folder / MANIFEST).read_text())
        forged["key"] = b_manifest["key"]
        (b.folder / MANIFEST).write_text(json.dumps(forged))
    if "key.json" in edit:
        (b.folder / KEY_FILE).write_text(b_material)
    rebuilt = load_model(_two_r(tmp_path, "1.3"))
    assert rebuilt.meta["cache_hit"] is False, edit
    assert rebuilt.meta["cache_miss_reason"], edit
    assert dict(zip(rebuilt.base_names, rebuilt.a)) == pytest.approx(dict(zip(b.base_names, b.a)), rel=1e-12)


def test_the_manifest_records_the_full_key_material(tmp_path, monkeypatch):
    import hashlib

    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    path = _two_r(tmp_path)
    m = load_model(path)
    manifest = json.loads((m.folder / MANIFEST).read_text())
    material = json.loads((m.folder / KEY_FILE).read_text())
    assert manifest["key"] == m.key == m.folder.name
    assert KEY_FILE in manifest["files"]  # the material is covered by the manifest's hashes
    assert material["description_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert {"xval_version", "source_digest", "backend"} <= set(material)
    canonical = json.dumps(material, sort_keys=True, separators=(",", ":")).encode()
    assert hashlib.sha256(canonical).hexdigest() == m.key


# --------------------------------------------------------------------------- cache folders that cannot be written


def _assert_one_line(code: int, err: str, folder: Path) -> None:
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("xval: error:"), err
    assert str(folder) in lines[0] and FIX in lines[0], err
    assert "Traceback" not in err


def test_a_file_in_the_way_of_the_cache_folder(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "cache"
    blocker.write_text("my notes\n")
    monkeypatch.setenv(FIX, str(blocker))
    code, out, err = _run(capsys, "derive", str(_two_r(tmp_path)))
    _assert_one_line(code, err, blocker)
    assert blocker.read_text() == "my notes\n"  # the user's file is untouched


def test_a_file_in_the_way_of_a_parent_folder(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("keep me\n")
    monkeypatch.setenv(FIX, str(blocker / "xval"))
    code, out, err = _run(capsys, "derive", str(_two_r(tmp_path)))
    _assert_one_line(code, err, blocker / "xval")
    assert blocker.read_text() == "keep me\n"


def _failing_under(root: Path, err: int, modes: str = "wax"):
    """Wrap ``open`` so that opening a file under ``root`` for writing raises ``err``."""
    real = builtins.open

    def fake(file, mode="r", *a, **k):
        if isinstance(file, (str, os.PathLike)) and any(c in mode for c in modes):
            p = os.path.abspath(os.fspath(file))
            if p.startswith(str(root) + os.sep):
                raise OSError(err, os.strerror(err), p)
        return real(file, mode, *a, **k)

    return fake


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS, errno.EACCES], ids=["disk-full", "read-only", "no-permission"])
def test_writes_refused_in_the_cache_folder(tmp_path, monkeypatch, capsys, err):
    root = tmp_path / "cache"
    monkeypatch.setenv(FIX, str(root))
    fake = _failing_under(root, err)
    monkeypatch.setattr(builtins, "open", fake)
    monkeypatch.setattr(io, "open", fake)
    code, out, err_text = _run(capsys, "derive", str(_two_r(tmp_path)))
    monkeypatch.undo()
    _assert_one_line(code, err_text, root)
    assert os.strerror(err) in err_text
    assert [p.name for p in root.iterdir() if p.name.startswith(".")] == []  # no half-built entry left


def test_a_read_only_cache_folder_by_mkdir(tmp_path, monkeypatch, capsys):
    """The folder cannot even be created (EROFS from mkdir)."""
    root = tmp_path / "ro" / "cache"
    monkeypatch.setenv(FIX, str(root))
    real = os.mkdir

    def mkdir(path, *a, **k):
        if os.path.abspath(os.fspath(path)).startswith(str(tmp_path / "ro")):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fspath(path))
        return real(path, *a, **k)

    monkeypatch.setattr(os, "mkdir", mkdir)
    code, out, err = _run(capsys, "derive", str(_two_r(tmp_path)))
    monkeypatch.undo()
    _assert_one_line(code, err, root)
    assert "Read-only file system" in err


@contextmanager
def _tmpfs(where: Path, options: str):
    """A real tmpfs at ``where`` (needs root and mount rights; skips otherwise)."""
    where.mkdir()
    try:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs: {exc}")
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=20)


def test_a_real_full_disk(tmp_path, monkeypatch, capsys):
    with _tmpfs(tmp_path / "small", "size=16k") as small:
        root = small / "cache"
        monkeypatch.setenv(FIX, str(root))
        code, out, err = _run(capsys, "derive", str(_two_r(tmp_path)))
        _assert_one_line(code, err, root)
        assert "No space left on device" in err
        # the half-built entry was removed; what was remembered before it (the parsed TOML) is whole
        assert [p.name for p in root.iterdir() if p.name not in SIDE_STORES] == []
        assert [p.name for p in root.rglob(".*")] == []


def test_a_real_read_only_mount(tmp_path, monkeypatch, capsys):
    with _tmpfs(tmp_path / "ro", "size=1m,ro") as ro:
        root = ro / "cache"
        monkeypatch.setenv(FIX, str(root))
        code, out, err = _run(capsys, "derive", str(_two_r(tmp_path)))
        _assert_one_line(code, err, root)
        assert "Read-only file system" in err


def test_cache_unwritable_is_a_usage_error_with_exit_2(tmp_path):
    exc = CacheUnwritable(tmp_path, OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)))
    assert exc.exit_code == 2 and str(tmp_path) in str(exc) and FIX in str(exc)


# --------------------------------------------------------------------------- working directory


def test_a_build_never_changes_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    before = os.getcwd()

    def no_chdir(path):
        raise AssertionError(f"os.chdir({path!r}) during a build")

    monkeypatch.setattr(os, "chdir", no_chdir)
    m = load_model(_two_r(tmp_path), rebuild=True)
    assert m.meta["cache_hit"] is False and m.backend == "c", m.meta.get("fallback_reason")
    assert os.getcwd() == before


def test_two_builds_in_threads_do_not_interfere(tmp_path, monkeypatch):
    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    before = os.getcwd()
    paths = [_two_r(tmp_path, m) for m in ("1.4", "1.5")]
    results: dict[int, object] = {}

    def build(i: int) -> None:
        try:
            results[i] = load_model(paths[i])
        except BaseException as exc:  # reported below
            results[i] = exc

    threads = [threading.Thread(target=build, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert os.getcwd() == before
    for i in range(2):
        m = results[i]
        assert not isinstance(m, BaseException), m
        assert m.backend == "c" and m.meta["description"] == str(paths[i])
    assert results[0].key != results[1].key
    assert cache_root() == tmp_path / "cache"
    assert sorted(p.name for p in cache_root().iterdir() if not p.name.startswith(".") and p.name not in SIDE_STORES) == sorted(r.key for r in results.values())



def test_a_library_of_another_model_is_never_called(tmp_path, monkeypatch):
    """An entry whose compiled library belongs to another description is answered by CasADi, never by that library.

    The m = 1.3 entry's library is overwritten with the m = 1.2 arm's (the
    manifest is bypassed by opening the entry directly, as a stale or swapped
    file would be).  The module carries its description's digest; the mismatch
    is refused and the entry's own serialized functions give m = 1.3's numbers.
    """
    from xval.symbolic.cache import CacheEntry
    from xval.symbolic.model import _open

    monkeypatch.setenv(FIX, str(tmp_path / "cache"))
    light, heavy = _two_r(tmp_path, "1.2"), _two_r(tmp_path, "1.3")
    a = load_model(light)
    truth = load_model(heavy, compiler=False)
    b = load_model(heavy)
    q = np.array([0.3, -0.7])
    assert np.abs(a.mass_matrix(q) - truth.mass_matrix(q)).max() > 1e-3  # the two differ, so a mix-up shows
    copy = tmp_path / "swapped"
    shutil.copytree(b.folder, copy)
    shutil.copyfile(a.folder / a.meta["library"], copy / b.meta["library"])
    opened = _open(CacheEntry(b.key, copy), True, {})
    assert opened.backend == "casadi" and "another model" in opened.meta["fallback_reason"]
    np.testing.assert_allclose(opened.mass_matrix(q), truth.mass_matrix(q), rtol=1e-13, atol=0)
