"""How a compiled model's functions are called: one contract, three ways.

An *evaluator* has one callable per function of the model (``fd``, ``M``,
``F``, ``id`` ...), each taking the function's inputs and an optional ``out``
and following the contract of :mod:`xval.symbolic.extension`: one state (every
state input 1-D) or ``K`` states (every state input ``(K, size)``), a
row-major result of shape ``(rows,)``, ``(rows, cols)``, ``(K, rows)`` or
``(K, rows, cols)``, written into ``out`` if given, ``ValueError`` naming the
method and the argument for a wrong shape.

* ``"cpython"``: the entry's compiled extension module (the fast path);
* ``"ctypes"``: the library's flat batch entry points, when the extension
  could not be compiled or loaded;
* ``"casadi"``: CasADi's own evaluator on the serialized functions (no C
  compiler).

The last two check and convert in Python with the same rules.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import importlib.util
from collections.abc import Callable
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import numpy as np

MODULE = "xval_model"  # symbolic.extension.MODULE (not imported: it would import casadi via codegen)


def load_extension(path: Path, name: str = MODULE) -> ModuleType:
    """Import the extension module ``xval_model`` from ``path`` (without entering it in ``sys.modules``).

    Raises
    ------
    ImportError
        If it cannot be loaded (for instance, built against another numpy).
    """
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
    if spec is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def _label(spec: dict[str, Any]) -> str:
    return spec.get("label", spec["name"])


def _as_input(spec: dict[str, Any], i: int, x: Any) -> np.ndarray:
    name = spec["inputs"][i][0]
    try:
        arr = np.asarray(x)
        if not np.can_cast(arr.dtype, np.float64, "safe"):
            raise TypeError(f"cannot cast {arr.dtype} to float64 safely")
        return np.ascontiguousarray(arr, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{_label(spec)}: {name} must be an array of real numbers ({exc})") from None


def _shape_error(spec: dict[str, Any], i: int, arr: np.ndarray, why: str = "") -> ValueError:
    name, size, batched = spec["inputs"][i]
    want = f"({size},) (one state) or (K, {size}) (K states)" if batched else f"({size},)"
    return ValueError(f"{_label(spec)}: {name} must have shape {want}{why}; got {tuple(arr.shape)}")


def check_call(spec: dict[str, Any], args: tuple) -> tuple[list[np.ndarray], int, tuple[int, ...], np.ndarray | None]:
    """Inputs as float64 arrays, the number of states (-1: one), the output shape and ``out``."""
    ins = spec["inputs"]
    if len(args) not in (len(ins), len(ins) + 1):
        raise TypeError(f"{_label(spec)}: expected {len(ins)} arrays and an optional out, got {len(args)} arguments")
    out = args[len(ins)] if len(args) > len(ins) else None
    arrays: list[np.ndarray] = []
    count, first = -1, -1
    for i, ((name, size, batched), x) in enumerate(zip(ins, args)):
        arr = _as_input(spec, i, x)
        if arr.ndim == 1 and arr.shape[0] == size:
            k = -1
        elif batched and arr.ndim == 2 and arr.shape[1] == size:
            k = arr.shape[0]
        else:
            raise _shape_error(spec, i, arr)
        if batched:
            if first < 0:
                first, count = i, k
            elif k != count:
                other = ins[first][0]
                why = f" like {other}, which holds one state" if count < 0 else f", ({count}, {size}) like {other}"
                raise _shape_error(spec, i, arr, why)
        arrays.append(arr)
    rows, cols = spec["output"]
    shape = ((count,) if count >= 0 else ()) + (rows,) + ((cols,) if cols != 1 else ())
    if out is not None:
        ok = isinstance(out, np.ndarray) and out.dtype == np.float64 and out.flags.c_contiguous and out.flags.writeable
        if not ok or out.shape != shape:
            got = f"a {out.dtype} array of shape {out.shape}" if isinstance(out, np.ndarray) else type(out).__name__
            raise ValueError(f"{_label(spec)}: out must be a writeable C-contiguous float64 array of shape {shape}; got {got}")
    return arrays, count, shape, out


def _finish(blocks: np.ndarray, shape: tuple[int, ...], out: np.ndarray | None) -> np.ndarray:
    """Column-major kernel blocks ``(K, cols, rows)`` into the row-major result."""
    rows_major = blocks.transpose(0, 2, 1).reshape(shape)
    if out is None:
        return np.ascontiguousarray(rows_major)
    out[...] = rows_major
    return out


def _caller(spec: dict[str, Any], kernel: Callable[[int, list[np.ndarray]], np.ndarray]) -> Callable[..., np.ndarray]:
    def call(*args: Any) -> np.ndarray:
        arrays, count, shape, out = check_call(spec, args)
        return _finish(kernel(1 if count < 0 else count, arrays), shape, out)

    call.__name__ = spec["name"]
    return call


def library_identity(library: Path) -> str | None:
    """The description digest a compiled library was built for (``xval_identity()``), or None if it has none."""
    try:
        fn = ctypes.CDLL(str(library)).xval_identity
    except (OSError, AttributeError):
        return None
    fn.restype = ctypes.c_char_p
    return fn().decode("ascii")


def ctypes_evaluator(library: Path, specs: dict[str, dict[str, Any]]) -> SimpleNamespace:
    """Callables over the flat entry points ``xval_<name>(count, in..., out)`` of ``library``."""
    lib = ctypes.CDLL(str(library))
    fns = {}
    for name, spec in specs.items():
        fn = getattr(lib, "xval_" + name)
        fn.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * (len(spec["inputs"]) + 1)
        fn.restype = ctypes.c_int
        rows, cols = spec["output"]

        def kernel(count: int, arrays: list[np.ndarray], fn=fn, rows=rows, cols=cols, name=name) -> np.ndarray:
            blocks = np.empty((count, cols, rows))
            if count and fn(count, *[a.ctypes.data for a in arrays], blocks.ctypes.data) != 0:
                raise FloatingPointError(f"evaluation of {name} failed")
            return blocks

        fns[name] = _caller(spec, kernel)
    return SimpleNamespace(**fns)


def casadi_evaluator(function: Callable[[str], Any], specs: dict[str, dict[str, Any]]) -> SimpleNamespace:
    """Callables over CasADi's evaluator; ``function(name)`` gives the deserialized ``casadi.Function``."""
    fns = {}
    for name, spec in specs.items():
        rows, cols = spec["output"]

        def kernel(count: int, arrays: list[np.ndarray], name=name, spec=spec, rows=rows, cols=cols) -> np.ndarray:
            f = function(name)
            blocks = np.empty((count, cols, rows))
            for k in range(count):
                vals = [np.reshape(a, (-1, size))[k if batched else 0] for (_, size, batched), a in zip(spec["inputs"], arrays)]
                blocks[k] = np.asarray(f(*vals), dtype=float).reshape((rows, cols), order="F").T if rows * cols else 0
            return blocks

        fns[name] = _caller(spec, kernel)
    return SimpleNamespace(**fns)


class WithDeferred:
    """An evaluator whose functions ``names`` come from a second library, loaded on first use.

    ``core`` gives every other function; ``load()`` returns an evaluator of
    ``names`` (built, compiled and cached the first time: see
    :meth:`xval.symbolic.model.CompiledModel._deferred`).  After the first use
    the deferred callables are plain attributes, as fast to reach as the others.
    """

    def __init__(self, core: Any, compiled: list[str], names: tuple[str, ...], load: Callable[[], Any]) -> None:
        for name in compiled:
            setattr(self, name, getattr(core, name))
            if hasattr(core, name + "_fast"):  # a batch with libmvec's sin/cos (symbolic/vector_kernel.py)
                setattr(self, name + "_fast", getattr(core, name + "_fast"))
        self._names = names
        self._load = load

    def __getattr__(self, name: str) -> Any:
        if name in self.__dict__.get("_names", ()):
            ev = self._load()
            for n in self._names:
                setattr(self, n, getattr(ev, n))
            return getattr(ev, name)
        raise AttributeError(name)


def answers_probe(ev: Any, probe: dict[str, Any], specs: dict[str, dict[str, Any]]) -> bool:
    """Whether ``ev`` gives the values CasADi computed at build time for every probed function (1e-12 relative)."""
    for name, p in probe.items():
        try:
            got = np.asarray(getattr(ev, name)(*[np.asarray(x, dtype=float) for x in p["inputs"]]), dtype=float)
        except (ValueError, TypeError, AttributeError):
            return False
        rows, cols = specs[name]["output"]
        got = got.reshape(rows, cols).ravel(order="F")  # the probe is column-major, as CasADi gives it
        want = np.asarray(p["output"], dtype=float)
        if got.shape != want.shape or not np.all(np.abs(got - want) <= 1e-12 * max(1.0, float(np.abs(want).max(initial=0.0)))):
            return False
    return True


def deferred_evaluator(folder: Path, info: dict[str, Any], specs: dict[str, dict[str, Any]], identity: str) -> tuple[Any | None, str]:
    """The evaluator of a deferred library (``deferred.json`` in ``folder``), or None and why it cannot be used."""
    library = folder / info["library"]
    if info.get("entry_points") == "cpython":
        try:
            ev = load_extension(library, info["module"])
        except ImportError as exc:
            ev, why = None, f"the extension module did not load: {exc}"
        else:
            if getattr(ev, "IDENTITY", None) == identity and answers_probe(ev, info["probe"], specs):
                return ev, ""
            return None, f"the compiled library {library} answers for another model"
    try:
        ev = ctypes_evaluator(library, {n: specs[n] for n in info["functions"]})
    except (OSError, AttributeError) as exc:  # not a loadable library (damaged after its manifest was written)
        return None, f"the compiled library {library} did not load: {exc}"
    if library_identity(library) == identity and answers_probe(ev, info["probe"], specs):
        return ev, ""
    return None, f"the compiled library {library} answers for another model"
