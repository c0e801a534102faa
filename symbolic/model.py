"""The compiled model: numeric functions of the derived equations of motion.

:func:`load_model` returns a :class:`CompiledModel` for a description file.
It looks the description up in the cache by content hash first; on a hit it
loads the compiled library and its metadata without importing sympy or
CasADi (a warm load takes milliseconds).  On a miss it derives the model,
generates and compiles C, and stores the result (see :mod:`symbolic.cache`).

All functions take and return float64 numpy arrays.  ``q`` in rad (m),
``qd`` in rad/s, torques in N m; energies in J; base parameters ``a`` in SI.
"""

from __future__ import annotations

import ctypes
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from symbolic import __version__
from symbolic.cache import CacheEntry, cache_root, description_key, lookup, store

ROBOTS = Path(__file__).resolve().parent / "robots"
DEFAULT_ROBOT = ROBOTS / "scara_pendulum.toml"
CODEGEN_VERSION = "1"


@dataclass
class CompiledModel:
    """Numeric model of one robot, evaluated through generated code.

    Attributes
    ----------
    name : str
        Robot name.
    n : int
        Degrees of freedom.
    base_names : list of str
        Base parameter names (Khalil's notation).
    a : numpy.ndarray
        Base parameter values used by default, shape (n_base,).
    actuated : tuple of int
        0-based actuated joints.
    op : numpy.ndarray
        Operating point ``[q, qd]``, shape (2n,).
    key : str
        Cache key (content hash of the description and the xval version).
    backend : str
        ``"c"`` (compiled, called by ctypes) or ``"casadi"`` (CasADi's evaluator).
    meta : dict
        Everything else the derivation recorded (expressions, timings, checks).
    """

    name: str
    n: int
    base_names: list[str]
    a: np.ndarray
    actuated: tuple[int, ...]
    op: np.ndarray
    key: str
    backend: str
    meta: dict[str, Any]
    folder: Path
    _specs: dict[str, dict[str, Any]] = field(repr=False, default_factory=dict)
    _lib: Any = field(repr=False, default=None)
    _casadi: dict[str, Any] = field(repr=False, default_factory=dict)
    _fast: dict[str, Any] = field(repr=False, default_factory=dict)

    # ------------------------------------------------------------ low level
    def _call1(self, name: str, *inputs: np.ndarray) -> np.ndarray:
        """One point through preallocated buffers: the hot path (a few microseconds).

        Inputs are copied into buffers whose addresses are computed once; the
        result is a fresh array (rows, cols).  Not re-entrant across threads.
        """
        fast = self._fast.get(name)
        if fast is None:
            if self.backend != "c":
                return self._call(name, 1, *inputs)[0]
            spec = self._specs[name]
            rows, cols = spec["output"]
            bufs = [np.zeros(size) for _, size, _ in spec["inputs"]]
            out = np.zeros((cols, rows))
            fast = (getattr(self._lib, "xval_" + name), bufs, [b.ctypes.data for b in bufs], out, out.ctypes.data)
            self._fast[name] = fast
        fn, bufs, addrs, out, out_addr = fast
        for b, x in zip(bufs, inputs):
            b[:] = x
        if fn(1, *addrs, out_addr) != 0:
            raise FloatingPointError(f"evaluation of {name} failed")
        return out.T.copy()

    def _vec1(self, name: str, *inputs: np.ndarray) -> np.ndarray:
        """:meth:`_call1` for a column-vector output, returned as shape (rows,)."""
        fast = self._fast.get(name)
        if fast is None:
            return self._call1(name, *inputs)[:, 0]
        fn, bufs, addrs, out, out_addr = fast
        for b, x in zip(bufs, inputs):
            b[:] = x
        if fn(1, *addrs, out_addr) != 0:
            raise FloatingPointError(f"evaluation of {name} failed")
        return out[0].copy()

    def _call(self, name: str, count: int, *inputs: np.ndarray) -> np.ndarray:
        spec = self._specs[name]
        rows, cols = spec["output"]
        if self.backend == "c":
            args = [np.ascontiguousarray(x, dtype=np.float64) for x in inputs]
            out = np.empty((count, cols, rows))
            fn = getattr(self._lib, "xval_" + name)
            if fn(count, *[x.ctypes.data for x in args], out.ctypes.data) != 0:
                raise FloatingPointError(f"evaluation of {name} failed")
            return out.transpose(0, 2, 1)
        f = self._casadi_fn(name)
        res = np.empty((count, rows, cols))
        for k in range(count):
            vals = []
            for (nm, size, batched), x in zip(spec["inputs"], inputs):
                vals.append(np.reshape(x, (-1, size))[k if batched else 0])
            res[k] = np.asarray(f(*vals)).reshape(rows, cols, order="F") if rows * cols else 0
        return res

    def _casadi_fn(self, name: str) -> Any:
        if name not in self._casadi:
            import casadi as ca

            self._casadi[name] = ca.Function.load(str(self.folder / f"{name}.casadi"))
        return self._casadi[name]

    def casadi_function(self, name: str) -> Any:
        """The CasADi ``Function`` ``name`` (for CVODES, maps or derivatives)."""
        return self._casadi_fn(name)

    def _params(self, a: np.ndarray | None) -> np.ndarray:
        return self.a if a is None else np.asarray(a, dtype=np.float64)

    # ------------------------------------------------------------ single points
    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations ``M^-1 (tau - F)``, shape (n,)."""
        return self._vec1("fd", q, qd, tau, self._params(a))

    def state_derivative(self, x: np.ndarray, tau: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``d/dt [q, qd]`` (eq. 4), shape (2n,)."""
        return self._vec1("xdot", x, tau, self._params(a))

    def mass_matrix(self, q: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``M(q)``, shape (n, n)."""
        return self._call1("M", q, self._params(a))

    def bias(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``F = C qd + V qd + G``, shape (n,)."""
        return self._vec1("F", q, qd, self._params(a))

    def gravity(self, q: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``G(q)``, shape (n,)."""
        return self._vec1("G", q, self._params(a))

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``C(q, qd)`` from the Christoffel symbols of M, shape (n, n)."""
        return self._call1("C", q, qd, self._params(a))

    def energy(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None) -> tuple[float, float]:
        """Kinetic and potential energy ``(T, U)``, J."""
        e = self._vec1("energy", q, qd, self._params(a))
        return float(e[0]), float(e[1]) + self.potential_offset

    def hamiltonian(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None) -> float:
        """``H = T + U``, J."""
        return float(self._vec1("energy", q, qd, self._params(a))[2]) + self.potential_offset

    def phi_d(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Dynamic regressor, ``phi_d @ a = M qdd + F``; shape (n, n_base)."""
        return self._call1("phi_d", q, qd, qdd)

    def phi_e(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Energy regressor, ``phi_e @ a = H - potential_offset``; shape (n_base,)."""
        return self._vec1("phi_e", q, qd)

    # ------------------------------------------------------------ batches
    def energies(self, Q: np.ndarray, QD: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``[T, U, H]`` at many states, shape (K, 3)."""
        e = self._call("energy", len(Q), Q, QD, self._params(a))[:, :, 0]
        e[:, 1:] += self.potential_offset
        return e

    def mass_matrices(self, Q: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``M`` at many configurations, shape (K, n, n)."""
        return self._call("M", len(Q), Q, self._params(a))

    def biases(self, Q: np.ndarray, QD: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
        """``F`` at many states, shape (K, n)."""
        return self._call("F", len(Q), Q, QD, self._params(a))[:, :, 0]

    def phi_d_many(self, Q: np.ndarray, QD: np.ndarray, QDD: np.ndarray) -> np.ndarray:
        """Dynamic regressor at many states, shape (K, n, n_base)."""
        return self._call("phi_d", len(Q), Q, QD, QDD)

    def phi_e_many(self, Q: np.ndarray, QD: np.ndarray) -> np.ndarray:
        """Energy regressor at many states, shape (K, n_base)."""
        return self._call("phi_e", len(Q), Q, QD)[:, :, 0]

    # ------------------------------------------------------------ linearization
    def linearization(self, a: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(A, B)`` at the operating point (eq. 6); B has actuated columns."""
        p = self._params(a)
        return self._call("A", 1, p)[0], self._call("B", 1, p)[0]

    @property
    def potential_offset(self) -> float:
        """Constant added to U so that it is absolute (the grouping drops it), J.

        Computed for the nominal parameters of the description.
        """
        return float(self.meta.get("potential_offset_J", 0.0))

    @property
    def n_base(self) -> int:
        """Number of base parameters."""
        return len(self.base_names)

    def with_parameters(self, a: np.ndarray) -> "CompiledModel":
        """The same compiled code with other base-parameter values."""
        out = CompiledModel(**{k: getattr(self, k) for k in self.__dataclass_fields__ if k != "_fast"})
        out.a = np.asarray(a, dtype=np.float64).copy()
        return out


def _open(entry: CacheEntry, cache_hit: bool, timings: dict[str, float]) -> CompiledModel:
    meta = json.loads((entry.folder / "model.json").read_text())
    specs = {s["name"]: s for s in meta["functions"]}
    lib = None
    backend = meta["backend"]
    if backend == "c":
        t0 = time.perf_counter()
        lib = ctypes.CDLL(str(entry.folder / "model.so"))
        for s in meta["functions"]:
            fn = getattr(lib, "xval_" + s["name"])
            fn.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * (len(s["inputs"]) + 1)
            fn.restype = ctypes.c_int
        timings["load_library"] = time.perf_counter() - t0
    meta["cache_hit"] = cache_hit
    meta.setdefault("timings_s", {}).update(timings)
    return CompiledModel(
        name=meta["name"],
        n=meta["n"],
        base_names=[p["name"] for p in meta["base_parameters"]],
        a=np.array([p["value"] for p in meta["base_parameters"]]),
        actuated=tuple(meta["actuated"]),
        op=np.array(meta["op"]),
        key=entry.key,
        backend=backend,
        meta=meta,
        folder=entry.folder,
        _specs=specs,
        _lib=lib,
    )


_SOURCE_DIGEST: list[str] = []


def _source_digest() -> str:
    """SHA-256 of the symbolic package's own source: a changed derivation never reuses an old entry."""
    if not _SOURCE_DIGEST:
        import hashlib

        h = hashlib.sha256()
        for f in sorted(Path(__file__).resolve().parent.glob("*.py")):
            h.update(f.name.encode() + b"\0" + f.read_bytes())
        _SOURCE_DIGEST.append(h.hexdigest()[:16])
    return _SOURCE_DIGEST[0]


def load_model(path: str | Path = DEFAULT_ROBOT, *, rebuild: bool = False, compiler: str | None | bool = True) -> CompiledModel:
    """Load (or derive, compile and cache) the model of a description.

    Parameters
    ----------
    path : str or Path
        The robot description (TOML).
    rebuild : bool
        Ignore the cache and derive again.
    compiler : str, None or bool
        ``True`` finds the system compiler; a string names one; ``False`` or
        ``None`` uses CasADi's own evaluator.

    Raises
    ------
    DescriptionError
        If the description is invalid (only checked on a cache miss; a hit
        means the same bytes were checked before).
    """
    t0 = time.perf_counter()
    path = Path(path)
    key = description_key(path, extra=f"{__version__}:{CODEGEN_VERSION}:{_source_digest()}:{'c' if compiler else 'casadi'}")
    timings = {"hash": time.perf_counter() - t0}
    if not rebuild:
        entry = lookup(key)
        if entry is not None:
            model = _open(entry, True, timings)
            model.meta["timings_s"]["warm_load"] = time.perf_counter() - t0
            return model
    from symbolic.build import build_entry

    entry = store(key, lambda folder: build_entry(path, folder, compiler=compiler), replace=rebuild)
    model = _open(entry, False, timings)
    model.meta["timings_s"]["total"] = time.perf_counter() - t0
    return model


__all__ = ["CompiledModel", "DEFAULT_ROBOT", "ROBOTS", "load_model", "cache_root"]
