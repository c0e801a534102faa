"""Content-addressed cache of derived and compiled models.

An entry is a folder named by its key: the SHA-256 of its *key material*,
the canonical JSON of the description's SHA-256, the xval version, the digest
of the derivation's source and the code-generation settings.  The entry
records that material in ``key.json``, and on every load it must be exactly
the material of the request and hash to the folder's name, so an entry
copied or renamed under another key is a miss (with the reason), never a hit.

An entry is built in a private temporary folder and renamed into place in one
step, so readers never see a partial entry, and two processes deriving the
same model at once both end with a complete one.  Its ``manifest.json``
(written last) lists the SHA-256 of every file, ``key.json`` included; an
entry whose files do not match is treated as missing, removed and rebuilt.

Location: ``$XVAL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/xval``, else
``~/.cache/xval``.  A folder that cannot be written raises
:class:`xval.symbolic.errors.CacheUnwritable`.
"""

from __future__ import annotations

import errno
import functools
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from xval.symbolic.errors import CacheUnwritable

#: The folders beside the entries that hold what is remembered between runs, by module:
#: ``(A, B)`` of an entry (symbolic.linearization_memo) and checked description TOMLs (symbolic.description_memo).
LINEARIZATIONS = "linearizations"
DESCRIPTIONS = "descriptions"
SIDE_STORES = (LINEARIZATIONS, DESCRIPTIONS)
MANIFEST = "manifest.json"
KEY_FILE = "key.json"


@dataclass(frozen=True)
class CacheEntry:
    """A complete, verified cache entry."""

    key: str
    folder: Path


def cache_root() -> Path:
    """The cache folder (not created)."""
    env = os.environ.get("XVAL_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "xval"
    return Path.home() / ".cache" / "xval"


def key_material(path: Path, **settings: str) -> dict[str, str]:
    """What a key is made of: the description's SHA-256 and ``settings`` (versions, digests, backend).

    A missing description hashes its path instead (the build then reports it).
    """
    path = Path(path)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        digest = "unreadable:" + hashlib.sha256(str(path).encode()).hexdigest()
    return {"description_sha256": digest, **{k: str(v) for k, v in settings.items()}}


def store_file(path: Path, data: bytes) -> bool:
    """Write ``data`` to ``path`` in a side store, whole or not at all; False when the cache cannot be written (nothing is left)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, partial = tempfile.mkstemp(prefix=".partial-", suffix=path.suffix, dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(partial, path)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    except OSError:  # a read-only or full cache
        return False
    return True


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 of the symbolic package's own source: a changed derivation never reuses an old entry (read once per process)."""
    h = hashlib.sha256()
    for f in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def key_of(material: dict[str, str]) -> str:
    """The key of ``material``: SHA-256 of its canonical JSON."""
    return hashlib.sha256(json.dumps(material, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def entry_problem(folder: Path, material: dict[str, str] | None = None) -> str | None:
    """Why ``folder`` is not a complete entry (for ``material``, if given), or None if it is.

    Checks that every file listed in the manifest matches its hash, that the
    manifest's key is the folder's name, and, with ``material``, that the
    recorded key material is this request's and hashes to the key.
    """
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        files = manifest["files"]
        if not files:
            return "the manifest lists no files"
        for name, digest in files.items():
            if _sha256(folder / name) != digest:
                return f"{name} does not match the manifest"
        recorded = manifest.get("key")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return f"unreadable entry ({type(exc).__name__})"
    if recorded != folder.name:
        return f"the entry was built for another request: its manifest records key {str(recorded)[:12]}"
    if material is None:
        return None
    if KEY_FILE not in files:
        return "the entry records no key material"
    try:
        stored = json.loads((folder / KEY_FILE).read_text())
    except (OSError, ValueError) as exc:
        return f"unreadable key material ({type(exc).__name__})"
    if not isinstance(stored, dict) or key_of(stored) != folder.name:
        return "the recorded key material does not hash to the entry's key"
    if stored != material:
        differs = sorted(k for k in set(stored) | set(material) if stored.get(k) != material.get(k))
        return f"the entry was built for another request ({', '.join(differs)} differ)"
    return None


def verify(folder: Path, material: dict[str, str] | None = None) -> bool:
    """True if ``folder`` is a complete entry (for ``material``, if given); see :func:`entry_problem`."""
    return entry_problem(folder, material) is None


def lookup(key: str, material: dict[str, str] | None = None) -> tuple[CacheEntry | None, str]:
    """The verified entry for ``key`` and ``""``, or None and the reason for the miss.

    A corrupt entry, or one that another request's material built, is removed.
    """
    folder = cache_root() / key
    if not folder.exists():
        return None, "no entry"
    problem = entry_problem(folder, material)
    if problem is None:
        return CacheEntry(key, folder), ""
    _remove(folder)
    return None, problem


def _remove(folder: Path) -> None:
    """Move a bad entry aside and delete it (a rename first, so readers never see half of it)."""
    trash = folder.with_name(f".trash-{folder.name}-{os.getpid()}")
    try:
        os.replace(folder, trash)
    except OSError:
        return
    if trash.is_dir():
        shutil.rmtree(trash, ignore_errors=True)
    else:
        trash.unlink(missing_ok=True)


def store(key: str, build: Callable[[Path], Any], *, material: dict[str, str] | None = None, replace: bool = False) -> CacheEntry:
    """Build an entry with ``build(folder)`` and publish it atomically.

    ``build`` writes its files into an empty private folder; ``key.json``
    (the key material) and the manifest are added here.  If another process
    published the same key first, its entry is used and this one discarded,
    unless ``replace`` (a forced rebuild).

    Raises
    ------
    CacheUnwritable
        If the cache folder cannot be created or written.
    """
    root = cache_root()
    blocker = next((p for p in (root, *root.parents) if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise CacheUnwritable(root, NotADirectoryError(errno.ENOTDIR, f"{blocker} is a file, in the way of the folder"))
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".build-{key[:16]}-", dir=root))
    except OSError as exc:
        raise CacheUnwritable(root, exc) from None
    try:
        build(tmp)
        if material is not None:
            (tmp / KEY_FILE).write_text(json.dumps(material, indent=1, sort_keys=True))
        files = {p.name: _sha256(p) for p in sorted(tmp.iterdir()) if p.is_file()}
        (tmp / MANIFEST).write_text(json.dumps({"key": key, "files": files}, indent=1))
        final = root / key
        if final.exists() and (replace or not verify(final, material)):
            _remove(final)
        try:
            os.rename(tmp, final)
        except OSError:
            if not verify(final, material):
                raise
    except OSError as exc:
        raise CacheUnwritable(root, exc) from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return CacheEntry(key, root / key)
