"""The continuous linearization ``(A, B)`` of a cache entry, remembered in the cache.

Building it in a process costs more than anything else a warm run does with
its model: importing the code generator, reading the entry's serialized
``F`` and ``M`` and differentiating ``F`` on CasADi's graph took 0.26 s of a
warm ``xval compare`` on the default robot, every time.  ``(A, B)`` depend
only on the entry (its key: the description, with its operating point, the
read options, xval's and CasADi's versions), the operating point, the
actuated joints and the parameter vector, so they are stored under a hash of
those in ``<cache>/linearizations/`` and read back bit for bit.  A missing,
unreadable or mismatched file is rebuilt (and rewritten); a read-only cache
only costs the build.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from xval.symbolic.cache import LINEARIZATIONS, cache_root, store_file

__all__ = ["LINEARIZATION_VERSION", "remembered_linearization"]

#: Part of every file's key: raise it when :func:`xval.symbolic.codegen.linearization_function` changes its numbers.
LINEARIZATION_VERSION = "1"


def _path(entry_key: str, op: Sequence[float], actuated: Sequence[int], a: np.ndarray) -> tuple[Path, str]:
    h = hashlib.sha256()
    for part in (LINEARIZATION_VERSION, entry_key, repr(tuple(int(j) for j in actuated))):
        h.update(part.encode() + b"\0")
    for arr in (np.asarray(op, dtype=np.float64), a):
        h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes() + b"\0")
    key = h.hexdigest()
    return cache_root() / LINEARIZATIONS / f"{key}.npz", key


def _read(path: Path, key: str, n2: int, na: int) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as f:
            if str(f["key"]) != key:
                return None
            A, B = np.array(f["A"], dtype=np.float64), np.array(f["B"], dtype=np.float64)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # missing, truncated or not an npz: rebuilt
        return None
    if A.shape != (n2, n2) or B.shape != (n2, na) or not (np.isfinite(A).all() and np.isfinite(B).all()):
        return None
    return A, B


def _write(path: Path, key: str, A: np.ndarray, B: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, key=np.array(key), A=A, B=B)
    store_file(path, buf.getvalue())  # a read-only or full cache: the next process builds it again


def remembered_linearization(entry_key: str, op: Sequence[float], actuated: Sequence[int], a: np.ndarray,
                             build: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(A, B, from_cache)``: the stored linearization of this entry at ``a``, or ``build(a)`` stored.

    Parameters
    ----------
    entry_key : str
        The cache entry's key.
    op : sequence of float
        Operating point ``[q, qd]``, shape (2n,).
    actuated : sequence of int
        0-based actuated joints (B's columns).
    a : numpy.ndarray
        Base-parameter values, shape (n_base,).
    build : callable
        ``a -> (A, B)`` with shapes (2n, 2n) and (2n, n_actuated).
    """
    path, key = _path(entry_key, op, actuated, a)
    n2, na = len(op), len(actuated)
    got = _read(path, key, n2, na)
    if got is not None:
        return got[0], got[1], True
    A, B = build(a)
    A = np.asarray(A, dtype=np.float64).reshape(n2, n2)
    B = np.asarray(B, dtype=np.float64).reshape(n2, na)
    _write(path, key, A, B)
    return A, B, False
