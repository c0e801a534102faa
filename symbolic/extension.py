"""C source of a model's CPython entry points (one extension module per cache entry).

Each compiled function ``name`` becomes a ``METH_FASTCALL`` function of the
module ``xval_model``: ``name(in_1, ..., in_k[, out])``.  It takes float64
arrays (anything else numpy converts safely is converted first), evaluates the
CasADi kernel once (every state input of shape ``(size,)``) or once per state
(every state input of shape ``(K, size)``; the parameters ``a`` stay 1-D), and
writes the result row-major into ``out`` or into a new array, which it returns:

* one state: ``(rows,)`` for a vector output, ``(rows, cols)`` for a matrix;
* ``K`` states: ``(K, rows)`` or ``(K, rows, cols)``.

A wrong shape raises ``ValueError`` naming the public method and the argument;
an input numpy cannot convert to float64 safely raises ``TypeError``.  CasADi's
kernels write a private scratch block first, and xval's own
(:mod:`xval.symbolic.vector_kernel`) write their outputs after reading every
input, so ``out`` may alias an input.  Batches of more than
:data:`GIL_FREE_ABOVE` states release the GIL.

Where the library has them and the CPU has their instruction set (checked
when the module loads: ``VECTOR_ISA``, ``VECTOR_FUNCTIONS``), batches go
through the vector kernels, a block of lanes at a time (the tail's empty
lanes repeat its last state), with the bits of one-state calls; with libmvec
each such function has a second method ``<name>_fast`` (vector ``sin``/``cos``).
One-state calls of M, F and id go through one-state kernels with ``sincos``
(the same bits).  A one-state call without ``out`` returns the array of the
previous one-state call of that function when nothing references it any more
(a new array cost about as much as a small kernel); nobody can observe it.

Measured against a ``ctypes`` call with preallocated buffers (the previous
entry point), the call costs about a tenth: parsing ``PyObject*const*`` arguments
and reading numpy's array struct directly takes tens of nanoseconds, where
``ctypes`` converts every argument through Python objects.

This module writes what differs between models (sizes, names, one spec and
method per function); the C they share, from argument parsing to the module's
init, is :mod:`xval.symbolic.extension_runtime`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from xval.symbolic.codegen import FunctionSpec
from xval.symbolic.extension_runtime import HEAD, TAIL

if TYPE_CHECKING:
    from xval.symbolic.vector_kernel import VectorPlan

#: Batches larger than this release the GIL while they are evaluated.
GIL_FREE_ABOVE = 64
MODULE = "xval_model"


def module_name(identity: str, part: str = "") -> str:
    """The extension module's name for a model: ``xval_model_``, ``part`` and the first 16 hex digits of its digest.

    ``part`` names a second library of the same model (``"deferred"``: the
    functions compiled on first use), so that its module never shares a name
    with the first.
    """
    tag = "".join(ch for ch in identity if ch.isalnum())[:16] or "anonymous"
    return f"{MODULE}_{part + '_' if part else ''}{tag}"


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def extension_source(specs: list[FunctionSpec], work: dict[str, tuple[int, int, int, int]], identity: str = "", part: str = "",
                     vplan: "VectorPlan | None" = None) -> str:
    """The C source of the extension module for ``specs``.

    Parameters
    ----------
    specs : list of FunctionSpec
        The compiled functions (at most four inputs each).
    work : dict
        Work sizes ``(arg, res, iw, w)`` of each kernel (:func:`xval.symbolic.codegen.work_sizes`).
    identity : str
        What the loader checks the module against (the description's digest):
        a library loaded in place of another is refused, never used.
    vplan : VectorPlan, optional
        The vector kernels (:mod:`xval.symbolic.vector_kernel`): batches of
        their functions go through them where the CPU has their instruction
        set (``VECTOR_ISA``, ``VECTOR_FUNCTIONS`` of the module say so), and
        with libmvec each gets a second method ``<name>_fast``.
    """
    from xval.symbolic.vector_kernel import SCALAR_FUNCTIONS

    vector = set(vplan.functions) if vplan is not None else set()
    scalar = vector & set(SCALAR_FUNCTIONS)
    lanes = vplan.lanes if vector else 1
    sizes = [work[s.name] for s in specs]
    head = [
        f"#define XVAL_MAX_W_ARG {max(4, *(w[0] for w in sizes))}",
        f"#define XVAL_MAX_W_RES {max(1, *(w[1] for w in sizes))}",
        f"#define XVAL_MAX_IW {max(1, *(w[2] for w in sizes))}",
        f"#define XVAL_MAX_W {max(1, *(w[3] for w in sizes))}",
        f"#define XVAL_MAX_OUT {max(1, *(s.output[0] * s.output[1] for s in specs))}",
        f"#define XVAL_GIL_FREE_ABOVE {GIL_FREE_ABOVE}",
        f"#define XVAL_LANES {lanes}",
        f"#define XVAL_MAX_VOUT {max(1, *(s.output[0] * s.output[1] for s in specs if s.name in vector), 1)}",
        f"#define XVAL_VECTOR_ISA {_c_string(vplan.isa if vector else '')}",
        f"#define XVAL_IDENTITY {_c_string(identity)}",
        # one module name per model: CPython keys loaded single-phase extension
        # modules by name (and path); two models must never share one
        f"#define XVAL_MODULE_NAME {_c_string(module_name(identity, part))}",
        f"#define XVAL_INIT PyInit_{module_name(identity, part)}",
    ]
    body = []
    methods = []
    for s in specs:
        if len(s.inputs) > 4:
            raise ValueError(f"{s.name} has {len(s.inputs)} inputs; the entry points take at most 4")
        pad = lambda xs, fill: list(xs) + [fill] * (4 - len(xs))  # noqa: E731
        body.append(f"extern const xval_kernel xval_kernel_{s.name};")
        body.append(f"static PyArrayObject* spare_{s.name} = NULL;")
        if s.name in vector:  # hidden and weak: NULL if vector.c did not compile, never another library's
            for kind in ("vk", "sk") if s.name in scalar else ("vk",):
                body.append(f'void xval_{kind}_{s.name}(const double* const*, double* const*, int) __attribute__((weak, visibility("hidden")));')
        body.append(
            f"static const xval_spec spec_{s.name} = {{{_c_string(s.label)}, {_c_string(s.name)}, &xval_kernel_{s.name}, "
            f"{len(s.inputs)}, {{{', '.join(str(v) for v in pad([i[1] for i in s.inputs], 0))}}}, "
            f"{{{', '.join(str(int(v)) for v in pad([i[2] for i in s.inputs], False))}}}, "
            f"{{{', '.join(pad([_c_string(i[0]) for i in s.inputs], 'NULL'))}}}, {s.output[0]}, {s.output[1]}, "
            f"{f'xval_vk_{s.name}' if s.name in vector else 'NULL'}, {f'xval_sk_{s.name}' if s.name in scalar else 'NULL'}, &spare_{s.name}}};"
        )
        ins = ", ".join(i[0] for i in s.inputs)
        variants = [("", 0, "")] + ([("_fast", 1, "; batches with libmvec's sin/cos")] if s.name in vector and vplan.fast else [])
        for suffix, fast, note in variants:
            body.append(
                f"static PyObject* py_{s.name}{suffix}(PyObject* self, PyObject* const* args, Py_ssize_t nargs) "
                f"{{ return xval_eval(&spec_{s.name}, args, nargs, {fast}); }}"
            )
            methods.append(
                f'  {{"{s.name}{suffix}", (PyCFunction)(void (*)(void))py_{s.name}{suffix}, METH_FASTCALL, '
                f"{_c_string(f'{s.name}{suffix}({ins}[, out]): {s.label}, output {s.output[0]} x {s.output[1]}{note}')}}},"
            )
    listed = [f"&spec_{s.name}" for s in specs if s.name in vector]
    body += [
        "static PyObject* xval_vector_functions(void) {",
        "  /* the functions whose batches go through a vector kernel on this CPU */",
        f"  const xval_spec* all[] = {{{', '.join(listed + ['NULL'])}}};",
        "  PyObject* names = PyList_New(0);",
        "  PyObject* out;",
        "  int i;",
        "  if (names == NULL) return NULL;",
        "  for (i = 0; all[i] != NULL; ++i) {",
        "    PyObject* name;",
        "    if (all[i]->vk == NULL || !xval_vec_ok) continue;",
        "    name = PyUnicode_FromString(all[i]->name);",
        "    if (name == NULL || PyList_Append(names, name) < 0) { Py_XDECREF(name); Py_DECREF(names); return NULL; }",
        "    Py_DECREF(name);",
        "  }",
        "  out = PyList_AsTuple(names);",
        "  Py_DECREF(names);",
        "  return out;",
        "}",
    ]
    table = ["static PyMethodDef xval_methods[] = {", *methods, "  {NULL, NULL, 0, NULL}", "};"]
    return "\n".join([*head, HEAD, *body, "", *table, TAIL])
