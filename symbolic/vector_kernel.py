"""C source of a function evaluated on ``W`` states at once (one state per SIMD lane).

The kernel is written from the CasADi function's own instruction list
(``instruction_id``, ``instruction_input``, ``instruction_output``,
``instruction_constant``): the same operations in the same order on the same
work variables as CasADi's scalar C, each variable a vector of ``W`` doubles
(GCC/Clang vector extensions), so that with ``-ffp-contract=off`` and no
``-ffast-math`` every lane rounds exactly as the scalar kernel does on its
state.  A function holding an operation the emitter does not know gets no
vector kernel (its batches stay a loop of the scalar kernel), never a wrong one.

Trigonometry, per kernel call (``fast`` argument):

* exact (``fast = 0``): every lane through the C library's scalar ``sin`` and
  ``cos``, and ``sincos`` where both are taken of one value (glibc's
  ``sincos`` gives the bits of ``sin`` and ``cos``: checked on 4 x 10^6
  arguments up to 1e308 by ``tests/test_batch_kernels.py``); the lanes are
  bit-identical to one-state calls;
* fast (``fast = 1``, only when the library was built with libmvec): glibc's
  vector ``sin``/``cos`` (``_ZGVdN4v_sin``...), within :data:`FAST_ULP` ulp of
  the scalar ones per call.

With one lane (:func:`scalar_unit`) the same emitter writes one-state
kernels ``xval_sk_<name>`` that take ``sincos`` for the pairs.

A kernel ``xval_vk_<name>(L, O, fast)`` reads input ``i`` of lane ``l`` from
the pointer ``L[i * W + l]`` (an unbatched input, the parameters ``a``: lane
0's, broadcast) and writes lane ``l``'s output, row-major, to ``O[l]``, after
it has read every input (so ``O`` may alias an input).  Every output entry
must be written by the function (dense outputs, as :mod:`xval.symbolic.codegen`
makes them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

#: Instruction set -> (lanes, compiler flags, libmvec's name prefix for it).
ISAS = {"avx2": (4, ("-mavx2",), "_ZGVdN4v_"), "avx512f": (8, ("-mavx512f",), "_ZGVeN8v_")}
#: The default instruction set of :func:`plan` (the build picks the CPU's widest: symbolic/build.py).
ISA = "avx2"
LANES, ISA_FLAGS, MVEC_PREFIX = ISAS[ISA]
#: Largest difference of libmvec's ``sin``/``cos`` (AVX2 and AVX-512) from glibc's scalar ones, ulp
#: (measured on 10^6 arguments in [-pi, pi] and 10^6 in [-1e3, 1e3], glibc 2.36: 3.0 for both;
#: ``tests/test_batch_kernels.py`` measures it again).
FAST_ULP = 3
#: Vector kernels are built only for these functions ...
VECTOR_FUNCTIONS = ("fd", "M", "F", "id", "energy")
#: ... and only up to this many instructions each (cold-build budget; larger: the scalar loop).
MAX_INSTRUCTIONS = 4000
#: One-state kernels with sincos (:func:`scalar_unit`) for these: the one-state calls that cost
#: most beside Pinocchio (10-20 % less a call on the PUMA 560 and the 7-joint arm); forward dynamics
#: (the largest function) and the energies keep CasADi's, which spares their compile time.
SCALAR_FUNCTIONS = ("M", "F", "id")

_BINARY = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
# the scalar C CasADi prints for each unary operation (casadi_sq(x) is x*x)
_UNARY = {ca.OP_NEG: "(-{x})", ca.OP_SQ: "({x}*{x})", ca.OP_TWICE: "(XV_SPLAT(2.)*{x})", ca.OP_INV: "(XV_SPLAT(1.)/{x})",
          ca.OP_SQRT: "XV_SQRT({x})"}
_TRIG = {ca.OP_SIN: "sin", ca.OP_COS: "cos"}


@dataclass(frozen=True)
class VectorPlan:
    """Which functions of a library get a vector kernel, and why the others do not.

    Attributes
    ----------
    isa : str
        Instruction set the kernels are compiled for (checked at run time).
    lanes : int
        States per kernel call.
    fast : bool
        Whether the fast trigonometry (libmvec) is compiled in.
    functions : tuple of str
        Functions with a vector kernel.
    skipped : dict
        Function name -> why it has none.
    """

    isa: str
    lanes: int
    fast: bool
    functions: tuple[str, ...]
    skipped: dict[str, str] = field(default_factory=dict)

    def as_meta(self) -> dict:
        """The plan as JSON-ready metadata (``meta["vector_kernels"]``)."""
        return {"isa": self.isa, "lanes": self.lanes, "fast": self.fast, "functions": list(self.functions),
                "skipped": dict(self.skipped), "max_instructions": MAX_INSTRUCTIONS, "fast_ulp": FAST_ULP if self.fast else None}


def _why_not(f: ca.Function) -> str:
    """Why ``f`` cannot have a vector kernel ("" if it can)."""
    if f.n_instructions() > MAX_INSTRUCTIONS:  # compile time: see MAX_INSTRUCTIONS
        return f"{f.n_instructions()} instructions > {MAX_INSTRUCTIONS}"
    if f.n_out() != 1:
        return f"{f.n_out()} outputs"
    if not f.sparsity_out(0).is_dense():
        return "a sparse output"
    written = sorted(f.instruction_output(k)[1] for k in range(f.n_instructions()) if f.instruction_id(k) == ca.OP_OUTPUT)
    if written != list(range(f.numel_out(0))):
        return "an output entry written other than once"
    known = set(_BINARY) | set(_UNARY) | set(_TRIG) | {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op not in known:
            names = {getattr(ca, a): a for a in dir(ca) if a.startswith("OP_")}
            return f"operation {names.get(op, op)} has no vector form"
    return ""


def plan(functions: list[ca.Function], fast: bool, enabled: bool = True, isa: str = ISA) -> VectorPlan:
    """The vector kernels to build for ``functions`` (``enabled=False``: none, recorded so)."""
    chosen, skipped = [], {}
    for f in functions:
        if f.name() not in VECTOR_FUNCTIONS:
            continue
        why = _why_not(f) if enabled else "vector kernels disabled"
        if why:
            skipped[f.name()] = why
        else:
            chosen.append(f.name())
    return VectorPlan(isa, ISAS[isa][0], fast, tuple(sorted(chosen)), skipped)


def _scalar_header() -> str:
    """One lane: plain doubles, the C library's trigonometry (``sincos`` for pairs)."""
    return "\n".join([
        "/* Scalar kernels with sincos (generated by symbolic/vector_kernel.py). */",
        "#define _GNU_SOURCE",
        "#include <math.h>",
        "typedef double xv;",
        "#define XV_SPLAT(s) (s)",
        "#define XV_SQRT(x) sqrt(x)",
        "#define XV_LOAD(L, i, j) (L[i][j])",
        "#define xv_sin(x, fast) sin(x)",
        "#define xv_cos(x, fast) cos(x)",
        "#define XV_SINCOS(x, s, c) do { double s_, c_; sincos((x), &s_, &c_); (s) = s_; (c) = c_; } while (0)",
        "#define XV_STORE(O, k, w) (O[0][k] = (w))",
        "",
    ])


def _header(lanes: int, fast: bool, prefix: str = MVEC_PREFIX) -> str:
    """Types and helpers of a unit of ``lanes``-lane kernels (libmvec's ``prefix`` functions if ``fast``)."""
    if lanes == 1:
        return _scalar_header()
    lane = lambda expr: "{" + ", ".join(expr.format(l=l) for l in range(lanes)) + "}"  # noqa: E731
    return "\n".join([
        "/* Vector kernels: W states per call, one per lane (generated by symbolic/vector_kernel.py). */",
        "#define _GNU_SOURCE",
        "#include <math.h>",
        f"typedef double xv __attribute__((vector_size({8 * lanes})));",
        # W outputs of W lanes are transposed in registers (two-vector shuffles) and stored as each
        # lane's W consecutive entries: through memory, the lanes' scalar reloads of vector stores
        # stall (7-joint mass matrix: 45 ns a state of 70)
        f"typedef double xv_row __attribute__((vector_size({8 * lanes}), may_alias, aligned(8)));",
        "#ifdef __clang__",
        "#define XV_SHUF(a, b, ...) __builtin_shufflevector(a, b, __VA_ARGS__)",
        "#else",
        f"typedef long long xv_idx __attribute__((vector_size({8 * lanes})));",
        "#define XV_SHUF(a, b, ...) __builtin_shuffle(a, b, (xv_idx){__VA_ARGS__})",
        "#endif",
        "#define XV_ROW(O, k, w) (*(xv_row*)((O) + (k)) = (w))",
        # temporaries: a work variable whose address is taken stays in memory at -Og
        "#define XV_SINCOS(x, s, c) do { xv s_, c_; xv_sincos((x), &s_, &c_, fast); (s) = s_; (c) = c_; } while (0)",
        f"#define XV_SPLAT(s) ((xv){lane('(s)')})",
        # lane by lane (correctly rounded, as the scalar kernel's); no <immintrin.h>: parsing it took most of the unit's compile time
        "static inline xv XV_SQRT(xv x) {",
        "  xv r;",
        "  int l;",
        f"  for (l = 0; l < {lanes}; ++l) r[l] = sqrt(x[l]);",
        "  return r;",
        "}",
        f"#define XV_LOAD(L, i, j) ((xv){lane('L[(i) + {l}][j]')})",
        f"xv {prefix}sin(xv);" if fast else "",
        f"xv {prefix}cos(xv);" if fast else "",
        f"#define XV_FAST {int(fast)}",
        "static inline xv xv_sin(xv x, int fast) {",
        "  xv r;",
        "  int l;",
        f"  if (XV_FAST && fast) return {prefix}sin(x);" if fast else "  (void)fast;",
        f"  for (l = 0; l < {lanes}; ++l) r[l] = sin(x[l]);",
        "  return r;",
        "}",
        "static inline xv xv_cos(xv x, int fast) {",
        "  xv r;",
        "  int l;",
        f"  if (XV_FAST && fast) return {prefix}cos(x);" if fast else "  (void)fast;",
        f"  for (l = 0; l < {lanes}; ++l) r[l] = cos(x[l]);",
        "  return r;",
        "}",
        "static inline void xv_sincos(xv x, xv* s, xv* c, int fast) {",
        f"  double sv[{lanes}], cv[{lanes}];",
        "  int l;",
        f"  if (XV_FAST && fast) {{ *s = {prefix}sin(x); *c = {prefix}cos(x); return; }}" if fast else "  (void)fast;",
        f"  for (l = 0; l < {lanes}; ++l) sincos(x[l], &sv[l], &cv[l]);",
        f"  *s = (xv){lane('sv[{l}]')};",
        f"  *c = (xv){lane('cv[{l}]')};",
        "}",
        "",
    ])


def _constant(v: float) -> str:
    if v != v:
        return "NAN"
    if v in (float("inf"), float("-inf")):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return float.hex(v)  # exact: the value CasADi holds (its C prints 17 digits, which round-trip)


def kernel_source(f: ca.Function, batched: tuple[bool, ...], lanes: int = LANES, symbol: str = "xval_vk_") -> str:
    """The C definition of ``<symbol><name>`` for ``f`` (which :func:`plan` accepted)."""
    n = f.n_instructions()
    ops = [f.instruction_id(k) for k in range(n)]
    ins = [f.instruction_input(k) for k in range(n)]
    outs = [f.instruction_output(k) for k in range(n)]
    # sin and cos of one value (the same work variable, not written in between): one sincos
    version: dict[int, int] = {}
    seen: dict[tuple[int, int, int], int] = {}
    pair: dict[int, int] = {}  # first instruction -> second
    for k, op in enumerate(ops):
        if op in _TRIG:
            key = (ins[k][0], version.get(ins[k][0], -1), op)
            other = (ins[k][0], version.get(ins[k][0], -1), ca.OP_COS if op == ca.OP_SIN else ca.OP_SIN)
            if other in seen and seen[other] not in pair and seen[other] not in pair.values():
                pair[seen[other]] = k
            seen.setdefault(key, k)
        if op != ca.OP_OUTPUT:
            version[outs[k][0]] = k
    second = {v: k for k, v in pair.items()}
    width = 1 + max((outs[k][0] for k in range(n) if ops[k] != ca.OP_OUTPUT), default=0)
    body = [f"void {symbol}{f.name()}(const double* const* L, double* const* O, int fast) {{"]
    body += [f"  xv {', '.join(f'w{i}' for i in range(j, min(j + 12, width)))};" for j in range(0, width, 12)]
    if pair:
        body.append(f"  xv {', '.join(f't{k}' for k in pair)};")
    # CasADi's output entries are column-major; the lanes' rows are written row-major
    rows, cols = f.size1_out(0), f.size2_out(0)
    written = sorted(outs[k][1] for k in range(n) if ops[k] == ca.OP_OUTPUT)
    body += [f"  xv {', '.join(f'o{i}' for i in written[j:j + 12])};" for j in range(0, len(written), 12)]
    for k, op in enumerate(ops):
        if op == ca.OP_OUTPUT:  # kept until every input is read: the output may alias an input
            body.append(f"  o{outs[k][1]} = w{ins[k][0]};")
            continue
        w = f"w{outs[k][0]}"
        if op == ca.OP_INPUT:
            i, j = ins[k]
            load = f"XV_LOAD(L, {i * lanes}, {j})" if batched[i] else f"XV_SPLAT(L[{i * lanes}][{j}])"
            body.append(f"  {w} = {load};")
        elif op == ca.OP_CONST:
            body.append(f"  {w} = XV_SPLAT({_constant(f.instruction_constant(k))});")
        elif op in _BINARY:
            body.append(f"  {w} = (w{ins[k][0]} {_BINARY[op]} w{ins[k][1]});")
        elif op in _UNARY:
            body.append(f"  {w} = {_UNARY[op].format(x=f'w{ins[k][0]}')};")
        elif k in pair:
            s, c = (w, f"t{k}") if op == ca.OP_SIN else (f"t{k}", w)
            body.append(f"  XV_SINCOS(w{ins[k][0]}, {s}, {c});")
        elif k in second:
            body.append(f"  {w} = t{second[k]};")
        else:
            body.append(f"  {w} = xv_{_TRIG[op]}(w{ins[k][0]}, fast);")
    # row-major position j holds CasADi's column-major entry (j % cols) * rows + j // cols
    order = [f"o{(j % cols) * rows + j // cols}" for j in range(rows * cols)]
    body += [f"  XV_STORE(O, {j}, {o});" for j, o in enumerate(order)] if lanes == 1 else _rows_of_lanes(order, lanes)
    body.append("}")
    return "\n".join(body)


def _transpose(rows: list[str], lanes: int) -> list[str]:
    """C statements turning ``lanes`` vectors ``r<i>`` (entry i of every lane) into ``r<l>`` = lane l's entries.

    Butterfly stages of distance 1, 2, 4 ...: rows i and i + d exchange the
    halves of each 2d-block.
    """
    code = [f"    xv r{i} = {v};" for i, v in enumerate(rows)]
    d = 1
    while d < lanes:
        for i in range(lanes):
            if i & d:
                continue
            lo = ", ".join(str(j if not j & d else lanes + j - d) for j in range(lanes))
            hi = ", ".join(str(j + d if not j & d else lanes + j) for j in range(lanes))
            code.append(f"    {{ xv a_ = XV_SHUF(r{i}, r{i + d}, {lo}), b_ = XV_SHUF(r{i}, r{i + d}, {hi}); r{i} = a_; r{i + d} = b_; }}")
        d *= 2
    return code


def _rows_of_lanes(order: list[str], lanes: int) -> list[str]:
    """Store output ``j`` (the vector ``order[j]``) of lane ``l`` at ``O[l][j]``, ``lanes`` entries at a time.

    The last block overlaps the one before it (same values written twice);
    outputs shorter than a block are padded and stored entry by entry.
    """
    per, code = len(order), []
    starts = list(range(0, per - lanes + 1, lanes))
    if per >= lanes and per % lanes:
        starts.append(per - lanes)
    for k in starts:
        code.append("  {")
        code += _transpose(order[k:k + lanes], lanes)
        code += [f"    XV_ROW(O[{l}], {k}, r{l});" for l in range(lanes)]
        code.append("  }")
    if per < lanes:
        code.append("  {")
        code += _transpose(order + ["XV_SPLAT(0.)"] * (lanes - per), lanes)
        code += [f"    O[{l}][{j}] = r{l}[{j}];" for l in range(lanes) for j in range(per)]
        code.append("  }")
    return code


def vector_unit(functions: list[ca.Function], batched: dict[str, tuple[bool, ...]], vplan: VectorPlan) -> str:
    """The C translation unit of the vector kernels of ``vplan`` (compile with its flags in :data:`ISAS`)."""
    by_name = {f.name(): f for f in functions}
    lanes, _, prefix = ISAS[vplan.isa]
    parts = [_header(lanes, vplan.fast, prefix)]
    parts += [kernel_source(by_name[name], batched[name], vplan.lanes) for name in vplan.functions]
    return "\n".join(parts) + "\n"


def scalar_unit(functions: list[ca.Function], batched: dict[str, tuple[bool, ...]], vplan: VectorPlan) -> str:
    """The C translation unit of one-state kernels ``xval_sk_<name>`` of the functions of ``vplan``.

    One lane: CasADi's scalar kernel with ``sincos`` for each pair of ``sin``
    and ``cos`` of one value (the same bits, one library call instead of two);
    no instruction-set flags.  The one-state calls of the entry points use them.
    """
    by_name = {f.name(): f for f in functions}
    parts = [_scalar_header()]
    parts += [kernel_source(by_name[name], batched[name], 1, "xval_sk_") for name in vplan.functions if name in SCALAR_FUNCTIONS]
    return "\n".join(parts) + "\n"
