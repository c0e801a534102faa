"""Run folders: the one place where xval creates, replaces and removes an output folder.

Every command that writes a folder (``compare``, ``sweep``, ``identify``,
``report``) goes through :func:`claim` (the CLI, before any work) and
:func:`publishing` or :func:`updating` (when the files are written).

Rules
-----
* xval replaces or removes only a folder it wrote itself: one that carries a
  valid ``.xval-run.json`` and holds only the files it lists, unchanged
  (:mod:`xval.harness.run_manifest`).  Anything else that is not empty is refused
  with exit 2, before any work, and nothing in it is touched.
* ``/``, the home folder, the current folder and its parents, and the xval
  project folder and its parents are refused before any work.
* Crash-safe publishing.  The run is written into a private sibling
  ``.OUT.tmp-PID`` that is marked "building" from its first file on; its
  complete manifest is written last.  Then, on Linux, ``renameat2(2)`` with
  ``RENAME_EXCHANGE`` swaps it with ``OUT`` in one atomic system call (or
  ``RENAME_NOREPLACE`` moves it into place when there is no ``OUT``), and the
  previous run, now under the temporary name, is renamed ``.OUT.old-PID`` and
  its listed files removed.  Whatever system call a SIGKILL falls between,
  ``OUT`` holds a complete run, the old or the new.
  Why an exchange rather than swapping a symlink ``OUT`` to versioned sibling
  folders: ``OUT`` stays a plain folder, as it always was and as copying
  tools and file shares expect, no versioned siblings pile up, and it is one
  system call.  Where ``renameat2`` or the flag is not available (not Linux,
  a file system that refuses it) publishing falls back to two renames,
  ``OUT -> .OUT.old-PID`` then ``.OUT.tmp-PID -> OUT``; a kill between them
  leaves no ``OUT`` for a moment, and the next xval run on ``OUT`` puts the
  old run back before anything else.
* Leftovers of killed runs (``.OUT.tmp-PID``, ``.OUT.old-PID``) are recovered
  or removed by the next run on ``OUT``, only when they carry xval's
  manifest or "building" marker and their process (on this host) is gone.
  A folder with such a name but without the marker is never touched, with
  one exception that loses nothing: an empty one (killed right after its
  ``mkdir``, or right before the final ``rmdir`` of a removal), or one that
  holds only the marker's own half-written temporary file.
* One writer at a time: ``fcntl.flock`` on the sibling ``.OUT.lock``, held
  from :func:`claim` to the end of the command; a second writer is told
  which process holds it.  The lock file is removed on release.
"""

from __future__ import annotations

import ctypes
import errno
import os
import platform
import re
import shutil
import sys
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

from xval.harness.folder_lock import RunFolderBusy, acquire, release_lock
from xval.harness.run_manifest import MANIFEST, Manifest, Ownership, build_manifest, inspect_folder, remove_listed, write_manifest
from xval.harness.errors import UsageError
__all__ = ["RunFolderBusy", "RunFolderRefused", "claim", "release", "recover", "publishing", "updating", "is_xval_run", "normalize"]


class RunFolderRefused(UsageError):
    """The output folder may not be written or replaced by xval (exit 2)."""


# --------------------------------------------------------------------------- the guard

def _project_root() -> Path | None:
    root = Path(__file__).resolve().parent.parent
    return root if (root / "pyproject.toml").is_file() else None


def _forbidden(path: Path) -> str | None:
    """Why ``path`` may never be an output folder (None: it may)."""
    real = path.resolve()
    if real == Path(real.anchor) or path == Path(path.anchor):
        return "the root folder"
    try:
        if real == Path.home().resolve():
            return "your home folder"
    except (RuntimeError, KeyError):
        pass
    cwd = Path.cwd().resolve()
    if real == cwd:
        return "the current folder"
    if real in cwd.parents:
        return "a parent of the current folder"
    root = _project_root()
    if root is not None and (real == root or real in root.parents):
        return "the xval project folder" if real == root else "a parent of the xval project folder"
    return None


def normalize(out: str | Path) -> Path:
    """``out`` as an absolute path (symbolic links in the parents resolved, not the last name); refuse forbidden folders."""
    raw = Path(out)
    absolute = Path(os.path.abspath(raw))
    why = _forbidden(absolute)
    if why is not None or not absolute.name:
        raise RunFolderRefused(f"--out {out} is {why or 'not a folder name'}; xval replaces its output folder as a whole, "
                               "so give a new or empty folder of its own (e.g. --out reports/run1)")
    return Path(os.path.realpath(absolute.parent)) / absolute.name


def is_xval_run(folder: str | Path) -> bool:
    """True when ``folder`` is a complete, unchanged xval run that :func:`updating` may rewrite."""
    absolute = Path(os.path.abspath(folder))
    return _forbidden(absolute) is None and inspect_folder(absolute).status == "xval"


def _require_replaceable(out: Path, shown: str | Path) -> Ownership:
    own = inspect_folder(out)
    if own.status in ("missing", "empty", "xval"):
        return own
    if own.status == "file":
        raise RunFolderRefused(f"--out {shown} is a file; give a folder")
    raise RunFolderRefused(f"--out {shown} cannot be used: {own.reason}; xval never replaces a folder it did not write, "
                           "so choose an empty or new folder with --out")


def claim(out: str | Path) -> Path:
    """Check, before any work, that xval may write ``out``, and hold its lock until :func:`release`.

    Refuses (exit 2, one line) a forbidden folder, a parent that cannot be
    written, a folder another xval process is writing, and a non-empty folder
    that xval did not write.  Leftovers of killed runs are recovered first.
    """
    path = normalize(out)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        acquire(path, out)
    except OSError as exc:
        raise RunFolderRefused(f"output folder {out} cannot be written ({exc.strerror or exc}); choose another with --out") from None
    try:
        recover(path)
        _require_replaceable(path, out)
    except BaseException:
        release_lock(path)
        raise
    return Path(out)


def release(out: str | Path) -> None:
    """Give back the lock taken by :func:`claim`."""
    try:
        release_lock(normalize(out))
    except RunFolderRefused:
        pass


# --------------------------------------------------------------------------- renames

_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2
_AT_FDCWD = -100


def _renameat2_function():
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2_function()
_UNSUPPORTED = {errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP}


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False when the call or the flag is not supported here."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in _UNSUPPORTED:
        return False
    raise OSError(err, os.strerror(err), str(src), None, str(dst))


def _exchange(tmp: Path, out: Path) -> bool:
    """Swap the folders ``tmp`` and ``out`` atomically; False when not supported (use two renames)."""
    return _renameat2(tmp, out, _RENAME_EXCHANGE)


def _move_new(src: Path, dst: Path) -> None:
    """Move ``src`` to the free name ``dst`` (never replacing something that appeared there)."""
    if not _renameat2(src, dst, _RENAME_NOREPLACE):
        os.rename(src, dst)


# --------------------------------------------------------------------------- leftovers

def _alive(pid: int) -> bool:
    if pid <= 0:
        return True  # unknown: leave it alone
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _half_made(folder: Path, pid: int) -> bool:
    """A leftover killed before its marker was in place or after it was removed: empty, or holding only the marker being written."""
    try:
        names = os.listdir(folder)
    except OSError:
        return False
    marker_tmp = f".{MANIFEST}.tmp-{pid}"
    return names == [] or (names == [marker_tmp] and (folder / marker_tmp).is_file() and not (folder / marker_tmp).is_symlink())


def _discard(folder: Path) -> bool:
    """Remove a run folder of xval's (listed files only) or a "building" one; True when it is gone."""
    own = inspect_folder(folder, verify_content=False)
    if own.status == "building":
        shutil.rmtree(folder)  # created empty by xval and marked from its first file on
        return True
    if own.status == "xval":
        return remove_listed(folder, own)
    if own.status == "empty":
        os.rmdir(folder)
        return True
    return False


def recover(out: Path) -> list[str]:
    """Put back or remove the leftovers of killed runs next to ``out``; call under the lock.

    A complete previous run (``.OUT.old-PID``) is put back when ``OUT`` is
    missing; every other leftover of a dead xval process is removed.  Returns
    what was done, one phrase per leftover.
    """
    pattern = re.compile(re.escape(f".{out.name}.") + r"(tmp|old)-(\d+)")
    found: list[tuple[str, Path, Ownership]] = []
    done: list[str] = []
    try:
        entries = list(os.scandir(out.parent))
    except OSError:
        return []
    for entry in entries:
        m = pattern.fullmatch(entry.name)
        if not m or not entry.is_dir(follow_symlinks=False) or _alive(int(m[2])):
            continue
        path = Path(entry.path)
        try:
            if _half_made(path, int(m[2])):
                for name in os.listdir(path):
                    os.unlink(path / name)
                os.rmdir(path)
                done.append(f"removed {path.name}")
                continue
            own = inspect_folder(path, verify_content=False)
        except OSError:
            continue  # cannot be read or removed here: left for a run that can
        man = own.manifest
        if man is None or own.status not in ("xval", "building"):
            continue  # not marked by xval: never touched
        if own.status == "building" and (man.pid != int(m[2]) or (man.host and man.host != _host())):
            continue  # a marker of another process or host: not provably dead
        found.append((m[1], path, own))
    if not os.path.lexists(out):
        olds = [f for f in found if f[0] == "old" and f[2].status == "xval"]
        if olds:
            _, path, _ = max(olds, key=lambda f: f[2].manifest.written_unix)
            try:
                _move_new(path, out)
                done.append(f"restored {out.name} from {path.name}")
            except OSError:
                pass
            found = [f for f in found if f[1] != path]
    for _, path, _ in found:
        try:
            if _discard(path):
                done.append(f"removed {path.name}")
        except OSError:
            pass
    return done


def _host() -> str:
    return platform.node()


# --------------------------------------------------------------------------- publishing

def _make_tmp(out: Path, kind: str) -> Path:
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    if os.path.lexists(tmp) and not _discard(tmp):  # an earlier attempt of this very process
        raise RunFolderRefused(f"{tmp} is in the way and is not an xval run folder; move it away")
    os.mkdir(tmp)
    try:
        write_manifest(tmp, Manifest(kind=kind, state="building", pid=os.getpid()))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp


def _swap_in(tmp: Path, out: Path, shown: str | Path, published: list[bool]) -> Path | None:
    """Put the complete run ``tmp`` under ``out``; return where the previous run now is (None: there was none).

    ``published[0]`` becomes True the moment ``out`` holds the new run (from
    then on ``tmp`` is never the new run, so the caller must not remove it
    blindly).  Raises before anything changed, except in the two-rename
    fallback, where a failure of the second rename puts the previous run back.
    """
    own = _require_replaceable(out, shown)  # again, right before the swap: the run took a while
    if own.status == "missing":
        _move_new(tmp, out)
        published[0] = True
        return None
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    if os.path.lexists(old) and not _discard(old):
        raise RunFolderRefused(f"{old} is in the way and is not an xval run folder; move it away")
    if _exchange(tmp, out):
        published[0] = True
        try:
            os.rename(tmp, old)  # the previous run, now under the temporary name
        except OSError:
            return tmp  # out already holds the new run; remove the previous one where it is
        return old
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    published[0] = True
    return old


@contextmanager
def _transaction(out: str | Path, kind: str, *, keep: bool) -> Iterator[Path]:
    path = normalize(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    acquire(path, out)
    try:
        recover(path)
        own = _require_replaceable(path, out)
        tmp = _make_tmp(path, kind)
        published = [False]
        try:
            updated_by: list[str] = []
            if keep and own.status == "xval" and own.manifest is not None:
                for rel in own.manifest.files:
                    src, dst = path / rel, tmp / rel
                    if src.is_file():
                        dst.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copy2(src, dst)
                updated_by = list(own.manifest.updated_by) + ([kind] if kind not in (own.manifest.kind, *own.manifest.updated_by) else [])
                kind = own.manifest.kind
            yield tmp
            write_manifest(tmp, build_manifest(tmp, kind, updated_by))
            previous = _swap_in(tmp, path, out, published)
            if previous is not None:
                try:
                    _discard(previous)
                except OSError:
                    pass  # the next run's recovery removes it
        except BaseException:
            if not published[0]:
                shutil.rmtree(tmp, ignore_errors=True)  # our own unfinished folder
            raise
    finally:
        release_lock(path)


def publishing(out: str | Path, kind: str) -> AbstractContextManager[Path]:
    """Write a new run: ``with publishing(out, "compare") as tmp:`` write every file into ``tmp``.

    On a normal exit the complete run replaces ``out`` (see the module
    rules); on an exception nothing is published and ``out`` is unchanged.
    """
    return _transaction(out, kind, keep=False)


def updating(out: str | Path, kind: str) -> AbstractContextManager[Path]:
    """Add files to a run: ``tmp`` starts as a copy of ``out``'s listed files (empty when ``out`` is new).

    The result is published like a new run, so the manifest of ``out`` is
    always the one of the complete folder, before or after the update.
    """
    return _transaction(out, kind, keep=True)
