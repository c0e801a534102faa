"""Export of the model to CasADi functions and the C sources of a cache entry.

The equations of motion arrive as CasADi ``SX`` graphs
(:mod:`xval.symbolic.sx_dynamics`); here they become :class:`casadi.Function`
objects (forward and inverse dynamics, M, F, G, the Coriolis matrix, the
regressors and energies), and CasADi's code generator
writes them to C.  The sources are split into translation units by how hot
a function is (see :data:`HOT`), plus a kernel table with flat batch entry
points (for ``ctypes``) and the CPython entry points of
:mod:`xval.symbolic.extension`; :mod:`xval.symbolic.compiler` compiles and links them.

Geometry and gravity (the D-H constants and ``G``) are fixed at their
numeric values; the base parameters ``a`` stay an input, so one compiled
model serves identification and Monte-Carlo studies.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca

from xval.symbolic.description import RobotDescription
from xval.symbolic.sx_dynamics import SXModel

if TYPE_CHECKING:
    from xval.symbolic.vector_kernel import VectorPlan


@dataclass(frozen=True)
class FunctionSpec:
    """Signature of one exported function.

    Attributes
    ----------
    name : str
        Function name (``M``, ``F``, ``fd`` ...).
    inputs : tuple of (name, size, batched)
        Input vectors; unbatched inputs (the parameters ``a``) are shared by
        every point of a batch.
    output : (rows, cols)
        Output shape; stored column-major.
    """

    name: str
    inputs: tuple[tuple[str, int, bool], ...]
    output: tuple[int, int]

    @property
    def label(self) -> str:
        """The public method that evaluates it (named in error messages)."""
        return LABELS.get(self.name, self.name)


def build_functions(desc: RobotDescription, sx: SXModel) -> tuple[list[ca.Function], list[FunctionSpec]]:
    """CasADi functions of the model with numeric geometry and symbolic ``a``.

    Parameters
    ----------
    desc : RobotDescription
        The robot (operating point and actuated joints).
    sx : SXModel
        Its equations of motion as SX graphs (:func:`xval.symbolic.sx_dynamics.build_sx_model`).
    """
    n = desc.n
    nb = sx.a.numel()
    q, qd, qdd, a = sx.q, sx.qd, sx.qdd, sx.a
    tau = ca.SX.sym("tau", n)
    x = ca.SX.sym("x", 2 * n)
    M, F, G = ca.densify(sx.M), ca.densify(sx.F), ca.densify(sx.G)
    # M is symmetric positive definite: a symbolic LDL^T (CasADi's ``ldl``) takes
    # about 30 % fewer operations than ``solve``'s symbolic QR and is more accurate
    # (relative error 4e-14 against 7e-12 for numpy's LU on a 12-joint chain)
    D, LT, perm = ca.ldl(M)
    qdd_fd = ca.ldl_solve(tau - F, D, LT, perm)
    # Coriolis matrix of the Christoffel symbols of M: since the symbols are
    # symmetric in their last two indices, C = (1/2) d(C qd)/dqd, one Jacobian of
    # the Newton-Euler velocity torques (8 900 instructions on the 12-joint chain,
    # against 37 300 for the n^3 partial derivatives of M)
    C = 0.5 * ca.jacobian(sx.h, qd)
    x_q, x_qd = x[:n], x[n:]
    fd_x = ca.substitute(qdd_fd, ca.vertcat(q, qd), ca.vertcat(x_q, x_qd))
    xdot = ca.vertcat(x_qd, fd_x)

    # every output dense: the entry points read outputs as dense column-major
    # blocks, and structural zeros would shift entries
    C, tau_id = (ca.densify(v) for v in (C, sx.tau))
    phi_d, phi_e, qdd_fd, xdot = (ca.densify(v) for v in (sx.phi_d, sx.phi_e, qdd_fd, xdot))
    energy = ca.densify(ca.vertcat(sx.T, sx.U, sx.T + sx.U))
    opts = {"cse": True}
    qi, qdi, qddi, ai = ("q", n, True), ("qd", n, True), ("qdd", n, True), ("a", nb, False)
    fns = [
        (ca.Function("fd", [q, qd, tau, a], [qdd_fd], opts), [qi, qdi, ("tau", n, True), ai], (n, 1)),
        (ca.Function("xdot", [x, tau, a], [xdot], opts), [("x", 2 * n, True), ("tau", n, True), ai], (2 * n, 1)),
        (ca.Function("id", [q, qd, qdd, a], [tau_id], opts), [qi, qdi, qddi, ai], (n, 1)),
        (ca.Function("M", [q, a], [M], opts), [qi, ai], (n, n)),
        (ca.Function("F", [q, qd, a], [F], opts), [qi, qdi, ai], (n, 1)),
        (ca.Function("G", [q, a], [G], opts), [qi, ai], (n, 1)),
        (ca.Function("C", [q, qd, a], [C], opts), [qi, qdi, ai], (n, n)),
        (ca.Function("energy", [q, qd, a], [energy], opts), [qi, qdi, ai], (3, 1)),
        (ca.Function("phi_d", [q, qd, qdd], [phi_d], opts), [qi, qdi, qddi], (n, nb)),
        (ca.Function("phi_e", [q, qd], [phi_e], opts), [qi, qdi], (nb, 1)),
    ]
    return [f for f, _, _ in fns], [FunctionSpec(f.name(), tuple(i), o) for f, i, o in fns]


def linearization_function(F: ca.Function, M: ca.Function, op: "list[float]", actuated: "tuple[int, ...]") -> ca.Function:
    """``lin(a) -> (A, B)``: the continuous linearization (eq. 6) at the operating point ``op``.

    Expansion of ``x' = [qd; M^-1 (tau - F)]`` about ``(op, tau_op = F(op))``,
    where the ``dM/dq`` term vanishes: ``A = [0 I; -M^-1 dF/dx]``,
    ``B = [0; M^-1 S]`` with ``S`` the actuated columns.  CasADi differentiates
    ``F`` on its graph; ``M(op)`` is factored by a symbolic LDL^T (``ldl``).

    Built on first use from the cache entry's own serialized ``F`` and ``M``
    (:meth:`xval.symbolic.model.CompiledModel.linearization`), never compiled:
    A and B are evaluated once per parameter vector, and their graphs are the
    largest of a model (162 000 and 74 000 instructions on Talos, 38 DOF with
    its floating base, against 20 000 for M), and their C compilation took
    most of a cold build.

    Parameters
    ----------
    F, M : casadi.Function
        ``F(q, qd, a)`` (bias forces, N m) and ``M(q, a)`` of the entry.
    op : sequence of float
        Operating point ``[q, qd]``, shape (2n,).
    actuated : tuple of int
        0-based actuated joints (B's columns, in this order).
    """
    n = M.size1_out(0)
    na = len(actuated)
    nb = F.size1_in(2)
    q, qd, a = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("a", nb)
    xs = ca.vertcat(q, qd)
    opv = ca.DM(list(op))
    dF_op = ca.substitute(ca.jacobian(F(q, qd, a), xs), xs, opv)
    M_op = ca.substitute(M(q, a), xs, opv) if n else ca.SX(0, 0)
    S = ca.DM.zeros(n, na)
    for c, j in enumerate(actuated):
        S[j, c] = 1.0
    D_op, LT_op, p_op = ca.ldl(M_op)
    lower = ca.ldl_solve(ca.horzcat(-dF_op, S), D_op, LT_op, p_op)
    A = ca.densify(ca.vertcat(ca.horzcat(ca.DM.zeros(n, n), ca.DM.eye(n)), lower[:, : 2 * n]))
    B = ca.densify(ca.vertcat(ca.DM.zeros(n, na), lower[:, 2 * n :]))
    return ca.Function("lin", [a], [A, B], {"cse": True})


#: Public method named in error messages, per function.
LABELS = {
    "fd": "forward_dynamics", "xdot": "state_derivative", "id": "inverse_dynamics", "M": "mass_matrix",
    "F": "bias", "G": "gravity", "C": "coriolis_matrix", "energy": "energy", "phi_d": "phi_d",
    "phi_e": "phi_e",
}
#: Functions evaluated per state in loops (simulation, identification, checks): compiled
#: with optimization.  The Coriolis matrix is called rarely and compiled without it (see
#: :mod:`xval.symbolic.compiler` for the figures).  A and B of eq. 6 are not compiled at
#: all: see :func:`linearization_function`.
HOT = ("fd", "id", "M", "F", "G", "energy", "phi_d", "phi_e")
COLD = ("C",)
#: ``xdot = [qd; fd(q, qd, tau)]`` is evaluated by calling the compiled ``fd`` (the
#: same graph, substituted): compiling it again would double the largest function.
DERIVED = {"xdot": "fd"}
#: Hot functions are spread over this many translation units so that they compile
#: in parallel; fixed (not the core count) so that the generated files do not depend
#: on the machine.
HOT_UNITS = 2
#: Compiled on first use, in a second library (:func:`xval.symbolic.build.build_deferred`),
#: when together they exceed :data:`DEFER_ABOVE` instructions: a static check needs only
#: M, F and the energies.  On Talos (38 DOF) forward dynamics alone took half of the
#: compilation (42 000 instructions, 11 s of CPU at -Og; M: 20 000, 2.1 s).
DEFERRED = ("fd", "xdot", "C", "phi_d")
DEFER_ABOVE = 30_000
#: Optimization of the hot units: ``-Og`` runs CasADi's straight-line code as fast as
#: ``-O1`` and compiles in half its time on large functions (see :mod:`xval.symbolic.compiler`).
HOT_LEVEL = "-Og"
#: What including ``Python.h`` and numpy's headers costs a unit to compile, as bytes of generated C
#: compiled in the same time (measured on the SCARA pendulum's units; orders the compilations only).
PYTHON_HEADERS_BYTES = 16_000
COLD_LEVEL = "-O0"
#: Optimization of the vector kernels (:mod:`xval.symbolic.vector_kernel`).
VECTOR_LEVEL = "-Og"


@dataclass(frozen=True)
class Unit:
    """One C translation unit of a cache entry.

    Attributes
    ----------
    path : Path
        The source file.
    level : str
        Optimization flag (:data:`HOT_LEVEL`, :data:`COLD_LEVEL` or ``-O1`` for the entry points).
    python : bool
        True for the CPython entry points (needs ``Python.h`` and numpy's headers).
    flags : tuple of str
        Further compiler flags (the vector kernels' instruction set).
    optional : bool
        The library is linked without it if it does not compile (the vector kernels).
    libs : tuple of str
        Libraries it needs at link time (``-lmvec``).
    """

    path: Path
    level: str
    python: bool = False
    flags: tuple[str, ...] = ()
    optional: bool = False
    libs: tuple[str, ...] = ()


def _casadi_unit(functions: list[ca.Function], prefix: str) -> str:
    """CasADi's C for ``functions``; internal symbols prefixed, nothing exported from the library."""
    cg = ca.CodeGenerator(
        f"{prefix}.c",
        {"with_header": False, "with_export": False, "prefix": prefix, "casadi_real": "double", "casadi_int": "long long int"},
    )
    for f in functions:
        cg.add(f)
    return cg.dump()


def _bins(functions: list[ca.Function], k: int) -> list[list[ca.Function]]:
    """``functions`` in at most ``k`` groups of similar instruction counts (largest first)."""
    groups: list[list[ca.Function]] = [[] for _ in range(k)]
    load = [0] * k
    for f in sorted(functions, key=lambda f: (-f.n_instructions(), f.name())):
        i = load.index(min(load))
        groups[i].append(f)
        load[i] += f.n_instructions()
    return [sorted(g, key=lambda f: f.name()) for g in groups if g]


_KERNEL = "int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);"


def _wrapper_source(functions: list[ca.Function], specs: list[FunctionSpec], identity: str = "") -> str:
    """Kernel table and flat batch entry points ``xval_<name>(count, in..., out)`` (for ctypes).

    Every kernel has CasADi's signature and writes its output column-major;
    ``xval_kernel_<name>`` points at it (the CPython entry points use only
    these prefixed names).
    """
    by_name = {f.name(): f for f in functions}
    lines = [
        "/* xval kernels and flat entry points (generated by symbolic/codegen.py). */",
        "#include <string.h>",
        "typedef double casadi_real;",
        "typedef long long int casadi_int;",
        "typedef int (*xval_kernel)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);",
        '#define XVAL_EXPORT __attribute__((visibility("default")))',
        # the description's digest: the ctypes loader checks the library is this model's
        'XVAL_EXPORT const char* xval_identity(void) { return "' + "".join(ch for ch in identity if ch.isalnum()) + '"; }',
    ]
    for name in sorted(n for n in by_name if n not in DERIVED):
        lines.append(_KERNEL.format(name=name))
    for name, base in DERIVED.items():
        if name not in by_name:
            continue
        f, b = by_name[name], by_name[base]
        n = b.numel_out()  # fd's output: n accelerations
        # xdot(x, tau, a) = [qd; fd(q, qd, tau, a)] with x = [q, qd]
        lines += [
            f"static int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{",
            "  const casadi_real* a2[4];",
            "  casadi_real* r2[1];",
            f"  a2[0] = arg[0]; a2[1] = arg[0] + {n}; a2[2] = arg[1]; a2[3] = arg[2];",
            f"  r2[0] = res[0] + {n};",
            f"  memcpy(res[0], arg[0] + {n}, {n} * sizeof(casadi_real));",
            f"  return {base}(a2, r2, iw, w, mem);",
            "}",
        ]
        if f.numel_out() != 2 * n:
            raise ValueError(f"{name} must return [qd; {base}], {2 * n} values, not {f.numel_out()}")
    for f, spec in zip(functions, specs):
        lines.append(f"const xval_kernel xval_kernel_{spec.name} = {spec.name};")
    for f, spec in zip(functions, specs):
        sz = _work(f, by_name)
        params = ["long count"] + [f"const casadi_real* {nm}" for nm, _, _ in spec.inputs] + ["casadi_real* out"]
        rows, cols = spec.output
        lines.append(f"XVAL_EXPORT int xval_{spec.name}({', '.join(params)}) {{")
        lines.append(f"  const casadi_real* arg[{max(1, sz[0])}];")
        lines.append(f"  casadi_real* res[{max(1, sz[1])}];")
        lines.append(f"  casadi_int iw[{max(1, sz[2])}];")
        lines.append(f"  casadi_real w[{max(1, sz[3])}];")
        lines.append("  long k;")
        lines.append("  for (k = 0; k < count; ++k) {")
        for idx, (nm, size, batched) in enumerate(spec.inputs):
            lines.append(f"    arg[{idx}] = {nm} + {'k * ' + str(size) if batched else '0'};")
        lines.append(f"    res[0] = out + k * {rows * cols};")
        lines.append(f"    if ({spec.name}(arg, res, iw, w, 0)) return 1;")
        lines.append("  }")
        lines.append("  return 0;")
        lines.append("}")
    return "\n".join(lines) + "\n"


def _work(f: ca.Function, by_name: dict[str, ca.Function]) -> tuple[int, int, int, int]:
    """Work sizes ``(arg, res, iw, w)`` of the kernel of ``f`` (a derived kernel: of what it calls)."""
    g = by_name[DERIVED.get(f.name(), f.name())]
    return max(f.sz_arg(), g.sz_arg()), max(f.sz_res(), g.sz_res()), g.sz_iw(), g.sz_w()


def deferred_names(functions: list[ca.Function]) -> tuple[str, ...]:
    """The functions of :data:`DEFERRED` to compile on first use: all of them past :data:`DEFER_ABOVE`, else none."""
    names = tuple(f.name() for f in functions if f.name() in DEFERRED)
    size = sum(f.n_instructions() for f in functions if f.name() in names and f.name() not in DERIVED)
    return names if size > DEFER_ABOVE else ()


def work_sizes(functions: list[ca.Function]) -> dict[str, tuple[int, int, int, int]]:
    """Work sizes ``(arg, res, iw, w)`` of every kernel, by function name."""
    by_name = {f.name(): f for f in functions}
    return {f.name(): _work(f, by_name) for f in functions}


def generate_c(functions: list[ca.Function], specs: list[FunctionSpec], folder: Path, identity: str = "", part: str = "",
               vplan: "VectorPlan | None" = None) -> list[Unit]:
    """Write the C sources of a cache entry into ``folder`` and say how to compile each.

    ``hot_<k>.c`` and ``cold.c`` hold CasADi's code (``CodeGenerator.dump()``,
    a string Python writes: the working directory is never changed and a full
    disk raises ``OSError``), ``model.c`` the kernel table and the flat batch
    entry points, ``entry.c`` the CPython entry points
    (:mod:`xval.symbolic.extension`), which carry ``identity`` (the description's
    digest) as the module's ``IDENTITY``, checked when the module is loaded,
    and ``part`` in its module name (:func:`xval.symbolic.extension.module_name`).
    With ``vplan``, ``vector.c`` holds the vector kernels of its functions
    and ``scalar.c`` their one-state kernels with ``sincos``
    (:mod:`xval.symbolic.vector_kernel`), optional units: the entry points
    fall back to CasADi's kernels if they do not compile.

    Raises
    ------
    OSError
        If ``folder`` cannot be written.
    """
    from xval.symbolic.extension import extension_source

    folder = Path(folder)
    by_name = {f.name(): f for f in functions}
    units: list[tuple[str, str, str, bool]] = []
    hot = [by_name[n] for n in HOT if n in by_name]
    cold = [by_name[n] for n in COLD if n in by_name]
    for k, group in enumerate(_bins(hot, HOT_UNITS)):
        units.append((f"hot_{k}.c", _casadi_unit(group, f"xvh{k}"), HOT_LEVEL, False))
    if cold:
        units.append(("cold.c", _casadi_unit(cold, "xvc"), COLD_LEVEL, False))
    units.append(("model.c", _wrapper_source(functions, specs, identity), "-O1", False))
    units.append(("entry.c", extension_source(specs, work_sizes(functions), identity, part, vplan), "-O1", True))
    out = []
    for name, text, level, python in units:
        path = folder / name
        with open(path, "w") as fh:
            fh.write(text)
        out.append(Unit(path, level, python))
    if vplan is not None and vplan.functions:
        from xval.symbolic.vector_kernel import ISAS, scalar_unit, vector_unit

        batched = {s.name: tuple(i[2] for i in s.inputs) for s in specs}
        for name, text in (("vector.c", vector_unit(functions, batched, vplan)), ("scalar.c", scalar_unit(functions, batched, vplan))):
            with open(folder / name, "w") as fh:
                fh.write(text)
        out.append(Unit(folder / "vector.c", VECTOR_LEVEL, False, ISAS[vplan.isa][1], True, ("-lmvec",) if vplan.fast else ()))
        out.append(Unit(folder / "scalar.c", VECTOR_LEVEL, False, (), True))
    # the costliest first, so that the compilers running at once finish closer together: a unit
    # costs about its size, and one with the CPython entry points also Python's and numpy's
    # headers (SCARA pendulum: entry.c, 19 kB, 0.34 s at -O1; hot_1.c, 20 kB, 0.19 s at -Og)
    return sorted(out, key=lambda u: -(u.path.stat().st_size + (PYTHON_HEADERS_BYTES if u.python else 0)))


def save_function(f: ca.Function, folder: Path) -> Path:
    """Write ``<name>.casadi``: ``f.serialize()`` as text, read back by ``Function.deserialize``.

    Python writes the file, so a full or read-only disk raises ``OSError``
    (``Function.save`` leaves an empty or truncated file and says nothing).
    """
    path = Path(folder) / f"{f.name()}.casadi"
    with open(path, "w") as fh:
        fh.write(f.serialize())
    return path
