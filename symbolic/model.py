"""The compiled model: numeric functions of the derived equations of motion.

:func:`load_model` returns a :class:`CompiledModel` for a description file.
It looks the description up in the cache by content hash first; on a hit it
loads the compiled library and its metadata without importing sympy or
CasADi (a warm load takes milliseconds).  On a miss it derives the model,
generates and compiles C, and stores the result (see :mod:`xval.symbolic.cache`).

All functions take and return float64 numpy arrays.  ``q`` in rad (m),
``qd`` in rad/s, torques in N m; energies in J; base parameters ``a`` in SI.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from xval.symbolic import __version__
from xval.symbolic.batch_methods import BatchMethods
from xval.symbolic.cache import CacheEntry, cache_root, key_material, key_of, lookup, source_digest, store

ROBOTS = Path(__file__).resolve().parent / "robots"
DEFAULT_ROBOT = ROBOTS / "scara_pendulum.toml"
CODEGEN_VERSION = "8"  # 2: SX-native derivation, CPython entry points, inverse dynamics; 3: content-named library; 4: load-time fingerprint; 5: one module name per model; 6: library identity for ctypes; 7: A and B no longer compiled (built on first use); 8: vector kernels (vector.c)


@dataclass
class CompiledModel(BatchMethods):
    """Numeric model of one robot, evaluated through generated code.

    Every evaluation method takes an optional ``out``: a writeable
    C-contiguous float64 array of the result's shape, written and returned
    (no allocation).  A wrong input shape raises ``ValueError`` naming the
    method and the argument.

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
        Cache key: content hash of the description, the xval version, the
        derivation's source digest and the backend (see :mod:`xval.symbolic.cache`).
    backend : str
        ``"c"`` (compiled) or ``"casadi"`` (CasADi's evaluator, no C compiler).
    meta : dict
        Everything else the derivation recorded (expressions, timings, checks);
        ``meta["entry_points"]`` says how compiled code is called
        (``"cpython"``: the entry's extension module; ``"ctypes"``: its flat
        entry points, when the extension is unavailable, with the reason in
        ``meta["entry_point_problem"]``); ``meta["vector_kernels"]`` which
        batches go through SIMD kernels (the batch methods:
        :mod:`xval.symbolic.batch_methods`).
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
    _ev: Any = field(repr=False, default=None)
    _casadi: dict[str, Any] = field(repr=False, default_factory=dict)

    # ------------------------------------------------------------ low level
    def _casadi_fn(self, name: str) -> Any:
        if name not in self._casadi:
            import casadi as ca

            # written by symbolic.codegen.save_function as Function.serialize() text
            self._casadi[name] = ca.Function.deserialize((self.folder / f"{name}.casadi").read_text())
        return self._casadi[name]

    def casadi_function(self, name: str) -> Any:
        """The CasADi ``Function`` ``name`` (for CVODES, maps or derivatives)."""
        return self._casadi_fn(name)

    # ------------------------------------------------------------ single points
    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations ``M^-1 (tau - F)``, shape (n,)."""
        return self._ev.fd(q, qd, tau, self.a if a is None else a, out)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """Joint torques ``M qdd + F`` (Newton–Euler), shape (n,)."""
        return self._ev.id(q, qd, qdd, self.a if a is None else a, out)

    def state_derivative(self, x: np.ndarray, tau: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """``d/dt [q, qd]`` (eq. 4), shape (2n,)."""
        return self._ev.xdot(x, tau, self.a if a is None else a, out)

    def mass_matrix(self, q: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """``M(q)``, shape (n, n)."""
        return self._ev.M(q, self.a if a is None else a, out)

    def bias(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """``F = C qd + V qd + G``, shape (n,)."""
        return self._ev.F(q, qd, self.a if a is None else a, out)

    def gravity(self, q: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """``G(q)``, shape (n,)."""
        return self._ev.G(q, self.a if a is None else a, out)

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """``C(q, qd)`` from the Christoffel symbols of M, shape (n, n)."""
        return self._ev.C(q, qd, self.a if a is None else a, out)

    def energy(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None) -> tuple[float, float]:
        """Kinetic and potential energy ``(T, U)``, J."""
        e = self._ev.energy(q, qd, self.a if a is None else a)
        return float(e[0]), float(e[1]) + self.potential_offset

    def hamiltonian(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray | None = None) -> float:
        """``H = T + U``, J."""
        return float(self._ev.energy(q, qd, self.a if a is None else a)[2]) + self.potential_offset

    def phi_d(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Dynamic regressor, ``phi_d @ a = M qdd + F``; shape (n, n_base)."""
        return self._ev.phi_d(q, qd, qdd, out)

    def phi_e(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Energy regressor, ``phi_e @ a = H - potential_offset``; shape (n_base,)."""
        return self._ev.phi_e(q, qd, out)

    # ------------------------------------------------------------ linearization
    def linearization(self, a: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(A, B)`` at the operating point (eq. 6); B has actuated columns.

        Shapes (2n, 2n) and (2n, n_actuated) ((2n,) for one actuated joint).  Evaluated by CasADi from the
        entry's own ``F`` and ``M`` (:func:`xval.symbolic.codegen.linearization_function`),
        built on the first call in a process and kept; its build time is
        recorded as ``meta["timings_s"]["linearization_build"]``.  Nothing of
        it is compiled, so a cold build never pays for it.  The result is
        remembered in the cache (:mod:`xval.symbolic.linearization_memo`;
        ``meta["linearization_cached"]`` says whether this call read it).
        """
        from xval.symbolic.linearization_memo import remembered_linearization

        p = np.ascontiguousarray(self.a if a is None else a, dtype=np.float64)
        if p.shape != (self.n_base,):
            raise ValueError(f"linearization: a must have shape ({self.n_base},); got {p.shape}")
        A, B, self.meta["linearization_cached"] = remembered_linearization(self.key, self.meta["op"], self.actuated, p, lambda p: self._linearization_fn()(p))
        # as every entry point returns an (rows, 1) output: a vector (one actuated joint)
        return A, B.ravel() if B.shape[1] == 1 else B

    def _deferred(self) -> Any:
        """The evaluator of the functions compiled on first use (``meta["deferred"]``).

        A second cache entry, keyed by this entry's key and the functions'
        names, verified like every entry; built from this entry's serialized
        functions (:func:`xval.symbolic.build.build_deferred`).  If it cannot be
        compiled or its library answers wrongly, CasADi evaluates them (said in
        ``meta["deferred_backend"]`` and ``meta["deferred_problem"]``).
        """
        with _BUILD_LOCK:  # CasADi's SX graphs are not thread-safe
            if "deferred" in self._casadi:
                return self._casadi["deferred"]
            from xval.symbolic import evaluators

            t0 = time.perf_counter()
            names = tuple(self.meta["deferred"])
            import hashlib

            # keyed by what it compiles: this entry's serialized functions (verified with the entry)
            digest = hashlib.sha256(b"".join((self.folder / f"{n}.casadi").read_bytes() for n in names)).hexdigest()
            material = {"entry": self.key, "part": "deferred", "functions": ",".join(names), "functions_sha256": digest}
            key = key_of(material)
            entry, _ = lookup(key, material)
            self.meta["deferred_cache_hit"] = entry is not None
            ev, problem = None, ""
            try:
                if entry is None:
                    from xval.symbolic.build import build_deferred

                    entry = store(key, lambda folder: build_deferred(self.folder, names, folder, identity=self.meta["description_digest"],
                                                                     compiler=self.meta["compiler"]), material=material)
                info = json.loads((entry.folder / "deferred.json").read_text())
                ev, problem = evaluators.deferred_evaluator(entry.folder, info, self._specs, self.meta["description_digest"])
            except RuntimeError as exc:  # the compiler failed: CasADi evaluates them
                problem = f"compilation failed: {exc}"
            if ev is None:
                ev = evaluators.casadi_evaluator(self._casadi_fn, {n: self._specs[n] for n in names})
            self.meta["deferred_backend"] = "casadi" if problem else "c"
            self.meta["deferred_problem"] = problem
            self.meta.setdefault("timings_s", {})["deferred_build"] = time.perf_counter() - t0
            self._casadi["deferred"] = ev
            return ev

    def _linearization_fn(self) -> Any:
        with _LIN_LOCK:  # CasADi's SX graphs are not thread-safe
            if "lin" not in self._casadi:
                from xval.symbolic.codegen import linearization_function

                t0 = time.perf_counter()
                fn = linearization_function(self._casadi_fn("F"), self._casadi_fn("M"), self.meta["op"], self.actuated)
                self.meta.setdefault("timings_s", {})["linearization_build"] = time.perf_counter() - t0
                self._casadi["lin"] = fn
            return self._casadi["lin"]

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
        out = CompiledModel(**{k: getattr(self, k) for k in self.__dataclass_fields__})
        out.a = np.asarray(a, dtype=np.float64).copy()
        return out


def _evaluator(meta: dict[str, Any], folder: Path, specs: dict[str, dict[str, Any]], casadi_fn: Any) -> tuple[Any, float]:
    """The evaluator of an entry (see :mod:`xval.symbolic.evaluators`) and the time to load it, s."""
    from xval.symbolic import evaluators

    t0 = time.perf_counter()
    if meta["backend"] != "c":
        return evaluators.casadi_evaluator(casadi_fn, specs), 0.0
    if meta.get("entry_points") == "cpython":
        try:
            ev = evaluators.load_extension(folder / meta["library"], meta.get("module", evaluators.MODULE))
        except ImportError as exc:
            meta["entry_points"] = "ctypes"
            meta["entry_point_problem"] = f"the extension module did not load: {exc}"
        else:
            if getattr(ev, "IDENTITY", None) == meta["description_digest"] and _answers_as_built(ev, meta):
                # what this CPU runs: the vector kernels only where it has their instruction set
                meta.setdefault("vector_kernels", {}).update(used=getattr(ev, "VECTOR_ISA", ""), used_functions=list(getattr(ev, "VECTOR_FUNCTIONS", ())))
                return ev, time.perf_counter() - t0
            # the library answers for another description: never call it; CasADi's
            # evaluator of the entry's own serialized functions is slower but right
            meta["backend"], meta["entry_points"] = "casadi", ""
            meta["fallback_reason"] = f"the compiled library {folder / meta['library']} answers for another model (IDENTITY {getattr(ev, 'IDENTITY', None)!r})"
            return evaluators.casadi_evaluator(casadi_fn, specs), time.perf_counter() - t0
    try:
        ev = evaluators.ctypes_evaluator(folder / meta["library"], specs)
    except (OSError, AttributeError) as exc:  # not a loadable library (damaged after its manifest was written)
        meta["backend"], meta["entry_points"] = "casadi", ""
        meta["fallback_reason"] = f"the compiled library {folder / meta['library']} did not load: {exc}"
        return evaluators.casadi_evaluator(casadi_fn, specs), time.perf_counter() - t0
    if evaluators.library_identity(folder / meta["library"]) == meta["description_digest"] and _answers_as_built(ev, meta):
        return ev, time.perf_counter() - t0
    meta["backend"], meta["entry_points"] = "casadi", ""
    meta["fallback_reason"] = f"the compiled library {folder / meta['library']} answers for another model: it does not give the bias forces this entry was built with"
    return evaluators.casadi_evaluator(casadi_fn, specs), time.perf_counter() - t0


def _answers_as_built(ev: Any, meta: dict[str, Any]) -> bool:
    """Whether a loaded library gives the bias forces CasADi computed for this entry at build time (1e-12 relative)."""
    fp = meta.get("fingerprint")
    if not fp:
        return True  # an entry without one cannot be checked this way
    q = np.asarray(fp["q"], dtype=float)
    a = np.array([p["value"] for p in meta["base_parameters"]], dtype=float)
    try:
        got = np.asarray(ev.F(q, q[::-1].copy(), a), dtype=float).ravel()
    except (ValueError, TypeError):
        return False  # shapes of another model
    want = np.asarray(fp["F"], dtype=float)
    return got.shape == want.shape and bool(np.all(np.abs(got - want) <= 1e-12 * max(1.0, float(np.abs(want).max()))))


def _open(entry: CacheEntry, cache_hit: bool, timings: dict[str, float]) -> CompiledModel:
    meta = json.loads((entry.folder / "model.json").read_text())
    specs = {s["name"]: s for s in meta["functions"]}
    model = CompiledModel(
        name=meta["name"],
        n=meta["n"],
        base_names=[p["name"] for p in meta["base_parameters"]],
        a=np.array([p["value"] for p in meta["base_parameters"]]),
        actuated=tuple(meta["actuated"]),
        op=np.array(meta["op"]),
        key=entry.key,
        backend=meta["backend"],
        meta=meta,
        folder=entry.folder,
        _specs=specs,
    )
    deferred = tuple(meta.get("deferred", ()))
    compiled = {n: s for n, s in specs.items() if n not in deferred}
    model._ev, seconds = _evaluator(meta, entry.folder, compiled, model._casadi_fn)
    if meta["backend"] == "c" and deferred:
        from xval.symbolic.evaluators import WithDeferred

        model._ev = WithDeferred(model._ev, list(compiled), deferred, model._deferred)
    elif meta["backend"] != "c" and deferred:  # the library was refused: CasADi evaluates everything
        model._ev = _evaluator(meta, entry.folder, specs, model._casadi_fn)[0]
    model.backend = meta["backend"]  # the evaluator may have refused the library
    if meta["backend"] == "c":
        timings["load_library"] = seconds
    meta["cache_hit"] = cache_hit
    meta.setdefault("timings_s", {}).update(timings)
    return model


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
    CacheUnwritable
        If the model must be built and the cache folder cannot be written.
    """
    t0 = time.perf_counter()
    path = Path(path)
    from xval.symbolic.read_options import read_options

    opts = read_options()
    # how a URDF/MJCF is read (--floating-base, --mimic) changes the model: part of the key
    reading = {} if path.suffix.lower() == ".toml" else {"read_options": f"floating_base={opts.floating_base},mimic={opts.mimic}"}
    material = key_material(
        path,
        **reading,
        xval_version=__version__,
        codegen_version=CODEGEN_VERSION,
        source_digest=source_digest(),
        backend="c" if compiler else "casadi",
        # the compiled entry points are a CPython extension built against this numpy
        python=sys.implementation.cache_tag,
        numpy=np.__version__,
    )
    key = key_of(material)
    timings = {"hash": time.perf_counter() - t0}
    why = "rebuild requested"
    if not rebuild:
        entry, why = lookup(key, material)  # the entry's recorded material must be this request's
        if entry is not None:
            model = _open(entry, True, timings)
            if not (compiler is True and model.meta.get("built_without_compiler") and _compiler_now()):
                model.meta["timings_s"]["warm_load"] = time.perf_counter() - t0
                return model
            # cached on CasADi's evaluator because no compiler was found; there is one now
            why, rebuild = "built without a C compiler, and one is now available", True
    from xval.symbolic.build import build_entry

    with _BUILD_LOCK:  # CasADi's SX graphs are not thread-safe: one derivation at a time per process
        entry = store(key, lambda folder: build_entry(path, folder, compiler=compiler), material=material, replace=rebuild)
    model = _open(entry, False, timings)
    model.meta["cache_miss_reason"] = why
    model.meta["timings_s"]["total"] = time.perf_counter() - t0
    return model


#: Serializes the first build of a model's linearization within a process.
_LIN_LOCK = threading.Lock()
#: Serializes derivations within a process (processes deriving at once are safe: the cache publishes by rename).
_BUILD_LOCK = threading.Lock()


def _compiler_now() -> bool:
    from xval.symbolic.compiler import find_compiler

    return find_compiler() is not None


__all__ = ["CompiledModel", "DEFAULT_ROBOT", "ROBOTS", "load_model", "cache_root"]
