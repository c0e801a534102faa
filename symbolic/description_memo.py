"""Checked description TOMLs remembered in the cache, so that a warm command does not parse them again.

Reading and checking the default robot's TOML takes 86 ms in a fresh process
(the checks' modules imported, every formula parsed and evaluated); its
pickle loads in 1 ms.  A description depends only on the TOML text, the path
named in it and in its errors, and xval's code that reads it, so it is stored
under a hash of the text, the path, the symbolic package's source
(:func:`xval.symbolic.cache.source_digest`) and the versions of xval, sympy
and Python, in ``<cache>/descriptions/``.  A file that is missing, damaged or
of another kind is parsed again and rewritten; an unwritable cache only
costs the parse.  A TOML that fails its checks is never stored.
"""

from __future__ import annotations

import hashlib
import pickle
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from xval.symbolic.cache import DESCRIPTIONS, cache_root, source_digest, store_file

if TYPE_CHECKING:
    from xval.symbolic.description import RobotDescription

__all__ = ["remembered_description"]


def _key(text: str, path: str) -> str:
    import sympy

    from xval.symbolic import __version__

    h = hashlib.sha256()
    for part in (__version__, source_digest(), sympy.__version__, sys.implementation.cache_tag, path, text):
        h.update(part.encode("utf-8", "surrogatepass") + b"\0")
    return h.hexdigest()


def _read(path: Path, key: str) -> RobotDescription | None:
    from xval.symbolic.description import RobotDescription

    try:
        got_key, desc = pickle.loads(path.read_bytes())
    except Exception:  # missing, truncated, garbage or from other code: parsed again
        return None
    if got_key != key or not isinstance(desc, RobotDescription):
        return None
    return desc


def _write(path: Path, key: str, desc: RobotDescription) -> None:
    try:
        data = pickle.dumps((key, desc), protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError):  # a description that cannot be pickled: parsed each time
        return
    store_file(path, data)  # a read-only or full cache: parsed again next time


def remembered_description(text: str, path: str, parse: Callable[[], RobotDescription]) -> RobotDescription:
    """The stored description of the TOML ``text`` read from ``path``, or ``parse()``'s, stored."""
    key = _key(text, path)
    file = cache_root() / DESCRIPTIONS / f"{key}.pickle"
    desc = _read(file, key)
    if desc is None:
        desc = parse()  # a DescriptionError leaves nothing behind
        _write(file, key, desc)
    return desc
