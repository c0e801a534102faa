"""The manifest that marks a run folder as xval's own: ``.xval-run.json``.

Every folder xval publishes (``xval compare``, ``sweep``, ``identify``)
holds this file.  It lists every file xval wrote into the folder, by path
relative to the folder (POSIX separators), size in bytes and SHA-256.

Ownership rule (:func:`inspect_folder`): a folder is xval's when its manifest
is valid and complete, and the folder holds the listed files and nothing else
(no other file, no symbolic link, no changed content).  A file the manifest
does not list — a note a user dropped into a run — or a listed file whose
bytes changed makes the folder *foreign*: xval refuses to replace it (exit 2)
and touches nothing.  Refusing, rather than keeping the extra file, keeps one
rule: xval only ever deletes what it can prove it wrote.  A listed file that
is missing is allowed (deleting fewer files loses nothing).

While a run is being built in its private temporary folder the manifest has
state ``"building"`` and lists nothing: it marks a folder xval created empty,
so the leftover of a killed run can be removed as a whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from xval.harness import __version__
from xval.harness.atomic import write_text

MANIFEST = ".xval-run.json"
FORMAT = 1
STATES = ("building", "complete")


class ManifestError(ValueError):
    """A manifest that cannot be trusted (malformed JSON, a path leaving the folder...)."""


@dataclass(frozen=True)
class FileEntry:
    """One file xval wrote: size (bytes) and SHA-256 (hex)."""

    size: int
    sha256: str


@dataclass
class Manifest:
    """The content of ``.xval-run.json``."""

    kind: str
    state: str
    pid: int
    files: dict[str, FileEntry] = field(default_factory=dict)
    updated_by: list[str] = field(default_factory=list)
    xval_version: str = __version__
    host: str = field(default_factory=platform.node)
    written_unix: float = field(default_factory=time.time)

    def to_json(self) -> str:
        """The manifest as JSON text (sorted file list)."""
        doc = {
            "tool": "xval",
            "format": FORMAT,
            "kind": self.kind,
            "state": self.state,
            "pid": self.pid,
            "host": self.host,
            "xval_version": self.xval_version,
            "written_unix": self.written_unix,
            "updated_by": list(self.updated_by),
            "files": {k: {"bytes": v.size, "sha256": v.sha256} for k, v in sorted(self.files.items())},
        }
        return json.dumps(doc, indent=1) + "\n"


def _safe_relpath(key: object) -> str:
    if not isinstance(key, str) or not key or "\\" in key or "\x00" in key:
        raise ManifestError(f"file name {key!r} is not a relative path")
    p = PurePosixPath(key)
    if p.is_absolute() or any(part in ("", ".", "..") for part in key.split("/")) or key == MANIFEST:
        raise ManifestError(f"file name {key!r} leaves the folder or names the manifest")
    return key


def parse_manifest(text: str) -> Manifest:
    """Parse and validate the text of a manifest; raise :class:`ManifestError`."""
    try:
        doc = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("tool") != "xval" or doc.get("format") != FORMAT:
        raise ManifestError(f"not an xval manifest of format {FORMAT}")
    state, kind, pid, files = doc.get("state"), doc.get("kind"), doc.get("pid"), doc.get("files")
    if state not in STATES or not isinstance(kind, str) or not isinstance(pid, int) or isinstance(pid, bool) or not isinstance(files, dict):
        raise ManifestError("state, kind, pid or files missing or of the wrong type")
    entries: dict[str, FileEntry] = {}
    for key, val in files.items():
        rel = _safe_relpath(key)
        if not isinstance(val, dict):
            raise ManifestError(f"entry of {rel} is not an object")
        size, digest = val.get("bytes"), val.get("sha256")
        if not isinstance(size, int) or isinstance(size, bool) or size < 0 or not isinstance(digest, str) or len(digest) != 64 \
                or any(c not in "0123456789abcdef" for c in digest):
            raise ManifestError(f"entry of {rel} needs bytes >= 0 and a hex sha256")
        entries[rel] = FileEntry(size, digest)
    updated = doc.get("updated_by", [])
    return Manifest(kind=kind, state=state, pid=pid, files=entries,
                    updated_by=[str(u) for u in updated] if isinstance(updated, list) else [],
                    xval_version=str(doc.get("xval_version", "")), host=str(doc.get("host", "")),
                    written_unix=float(doc.get("written_unix", 0.0)) if isinstance(doc.get("written_unix"), (int, float)) else 0.0)


def read_manifest(folder: Path) -> Manifest | None:
    """The folder's manifest, or None when it has none; :class:`ManifestError` when it is not valid."""
    path = Path(folder) / MANIFEST
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    if not stat.S_ISREG(st.st_mode) or st.st_size > 16 * 1024 * 1024:
        raise ManifestError("not a regular file of reasonable size")
    return parse_manifest(path.read_bytes().decode("utf-8", errors="strict"))


def sha256_of(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class Tree:
    """What a folder holds, without following symbolic links (paths relative, POSIX)."""

    files: list[str] = field(default_factory=list)
    dirs: list[str] = field(default_factory=list)
    other: list[str] = field(default_factory=list)  # symbolic links, sockets, devices


def scan(folder: Path) -> Tree:
    """List every entry under ``folder`` (never following a symbolic link)."""
    tree = Tree()
    stack = [("", Path(folder))]
    while stack:
        prefix, here = stack.pop()
        with os.scandir(here) as it:
            for entry in it:
                rel = f"{prefix}{entry.name}"
                if entry.is_symlink():
                    tree.other.append(rel)
                elif entry.is_dir(follow_symlinks=False):
                    tree.dirs.append(rel)
                    stack.append((rel + "/", Path(entry.path)))
                elif entry.is_file(follow_symlinks=False):
                    tree.files.append(rel)
                else:
                    tree.other.append(rel)
    return tree


def build_manifest(folder: Path, kind: str, updated_by: list[str] | None = None) -> Manifest:
    """The complete manifest of a folder xval has just filled (every file in it is xval's)."""
    tree = scan(folder)
    if tree.other:
        raise ManifestError(f"{tree.other[0]} is not a regular file")
    files = {rel: FileEntry(os.lstat(Path(folder) / rel).st_size, sha256_of(Path(folder) / rel)) for rel in tree.files if rel != MANIFEST}
    return Manifest(kind=kind, state="complete", pid=os.getpid(), files=files, updated_by=list(updated_by or []))


def write_manifest(folder: Path, manifest: Manifest) -> Path:
    """Write the manifest atomically (the previous one or the new one, never half)."""
    return write_text(Path(folder) / MANIFEST, manifest.to_json())


@dataclass
class Ownership:
    """Who a folder belongs to.

    ``status`` is ``"missing"``, ``"empty"``, ``"xval"`` (complete manifest, only
    listed files, unchanged), ``"building"`` (an unfinished run's temporary
    folder), ``"foreign"`` or ``"file"`` (not a folder); ``reason`` says why a
    folder is foreign.
    """

    status: str
    reason: str = ""
    manifest: Manifest | None = None
    tree: Tree | None = None


def inspect_folder(folder: Path, *, verify_content: bool = True) -> Ownership:
    """Decide whether xval may replace or remove ``folder`` (see the module rule)."""
    folder = Path(folder)
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        return Ownership("missing")
    if stat.S_ISLNK(st.st_mode):
        return Ownership("foreign", "it is a symbolic link, not a folder xval wrote")
    if not stat.S_ISDIR(st.st_mode):
        return Ownership("file", "it is a file, not a folder")
    tree = scan(folder)
    if not tree.files and not tree.dirs and not tree.other:
        return Ownership("empty", tree=tree)
    try:
        man = read_manifest(folder)
    except (ManifestError, UnicodeDecodeError, OSError) as exc:
        return Ownership("foreign", f"its {MANIFEST} is not valid ({exc})", tree=tree)
    if man is None:
        example = sorted(tree.files + tree.other + tree.dirs)[0]
        return Ownership("foreign", f"it is not empty and holds no {MANIFEST}, so xval did not write it (e.g. {example})", tree=tree)
    if man.state == "building":
        return Ownership("building", "it is an unfinished xval run", man, tree)
    if tree.other:
        return Ownership("foreign", f"{tree.other[0]} is a link or special file xval did not write", man, tree)
    extra = sorted(set(tree.files) - set(man.files) - {MANIFEST})
    if extra:
        return Ownership("foreign", f"{extra[0]} is not a file xval wrote (not listed in {MANIFEST})", man, tree)
    if verify_content:
        for rel in sorted(set(tree.files) & set(man.files)):
            entry, p = man.files[rel], folder / rel
            if os.lstat(p).st_size != entry.size or sha256_of(p) != entry.sha256:
                return Ownership("foreign", f"{rel} changed since xval wrote it", man, tree)
    return Ownership("xval", "", man, tree)


def remove_listed(folder: Path, own: Ownership) -> bool:
    """Remove an xval folder: its listed files, then the folders they emptied, the manifest, the folder.

    ``own`` must come from :func:`inspect_folder` with status ``"xval"``.
    Returns True when the folder is gone (False: something else appeared in
    it meanwhile and was left alone, with the manifest).
    """
    assert own.status == "xval" and own.manifest is not None and own.tree is not None
    folder = Path(folder)
    for rel in own.manifest.files:
        try:
            os.unlink(folder / rel)
        except FileNotFoundError:
            pass
    for rel in sorted(own.tree.dirs, key=lambda d: -d.count("/")):
        try:
            os.rmdir(folder / rel)
        except OSError:
            pass
    leftover = scan(folder)
    if set(leftover.files) - {MANIFEST} or leftover.other or leftover.dirs:
        return False
    try:
        os.unlink(folder / MANIFEST)
    except FileNotFoundError:
        pass
    try:
        os.rmdir(folder)
    except OSError:
        return False
    return True
