"""Content-addressed cache of derived and compiled models.

An entry is a folder named by the SHA-256 of the description's bytes, the
xval version and the code-generation settings.  It is built in a private
temporary folder and renamed into place in one step, so readers never see a
partial entry, and two processes deriving the same model at once both end
with a complete one.  Its ``manifest.json`` (written last) lists the SHA-256
of every file; an entry whose files do not match is treated as missing,
removed and rebuilt.

Location: ``$XVAL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/xval``, else
``~/.cache/xval``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

MANIFEST = "manifest.json"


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


def description_key(path: Path, extra: str) -> str:
    """SHA-256 of the description's bytes and ``extra`` (versions, backend)."""
    h = hashlib.sha256()
    h.update(Path(path).read_bytes() if Path(path).exists() else str(path).encode())
    h.update(b"\0" + extra.encode())
    return h.hexdigest()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def verify(folder: Path) -> bool:
    """True if ``folder`` holds a manifest and every file matches its hash."""
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        files = manifest["files"]
        if not files:
            return False
        return all(_sha256(folder / name) == digest for name, digest in files.items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


def lookup(key: str) -> CacheEntry | None:
    """The verified entry for ``key``, or None (a corrupt entry is removed)."""
    folder = cache_root() / key
    if not folder.exists():
        return None
    if verify(folder):
        return CacheEntry(key, folder)
    _remove(folder)
    return None


def _remove(folder: Path) -> None:
    """Move a bad entry aside and delete it (a rename first, so readers never see half of it)."""
    trash = folder.with_name(f".trash-{folder.name}-{os.getpid()}")
    try:
        os.replace(folder, trash)
    except OSError:
        return
    shutil.rmtree(trash, ignore_errors=True)


def store(key: str, build: Callable[[Path], None], *, replace: bool = False) -> CacheEntry:
    """Build an entry with ``build(folder)`` and publish it atomically.

    ``build`` writes its files into an empty private folder; the manifest is
    added here.  If another process published the same key first, its entry
    is used and this one discarded, unless ``replace`` (a forced rebuild).
    """
    root = cache_root()
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".build-{key[:16]}-", dir=root))
    try:
        build(tmp)
        files = {p.name: _sha256(p) for p in sorted(tmp.iterdir()) if p.is_file()}
        (tmp / MANIFEST).write_text(json.dumps({"key": key, "files": files}, indent=1))
        final = root / key
        if final.exists() and (replace or not verify(final)):
            _remove(final)
        try:
            os.rename(tmp, final)
        except OSError:
            if not verify(final):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return CacheEntry(key, root / key)
