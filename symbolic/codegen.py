"""Export of the symbolic model to CasADi functions and compiled C.

The sympy expressions are rebuilt as CasADi ``SX`` graphs (sharing every
repeated sub-expression), wrapped in :class:`casadi.Function` objects, and
written to C by CasADi's code generator.  A small C wrapper adds one flat
entry point per function that loops over a batch of states, so that Python
calls it through ``ctypes`` for a few microseconds a call (a CasADi
``Function`` call from Python costs about 75 us).

Geometry and gravity (the D-H constants and ``G``) are fixed at their
numeric values; the base parameters ``a`` stay an input, so one compiled
model serves identification and Monte-Carlo studies.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import sympy as sp

from symbolic.description import RobotDescription
from symbolic.dynamics import SymbolicModel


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


class SympyToCasadi:
    """Translate sympy expressions into CasADi SX, sharing sub-expressions."""

    def __init__(self, env: dict[sp.Symbol, ca.SX]) -> None:
        self.env = env
        self.memo: dict[sp.Basic, ca.SX] = {}

    def __call__(self, e: sp.Basic) -> ca.SX:
        hit = self.memo.get(e)
        if hit is not None:
            return hit
        out = self._build(e)
        self.memo[e] = out
        return out

    def _build(self, e: sp.Basic) -> ca.SX:
        if e.is_Symbol:
            if e not in self.env:
                raise KeyError(f"symbol {e} has no value in the generated code")
            return self.env[e]
        if e.is_Number or e is sp.pi or e.is_NumberSymbol:
            return ca.SX(float(e))
        if e.is_Add:
            args = [self(a) for a in e.args]
            acc = args[0]
            for a in args[1:]:
                acc = acc + a
            return acc
        if e.is_Mul:
            args = [self(a) for a in e.args]
            acc = args[0]
            for a in args[1:]:
                acc = acc * a
            return acc
        if e.is_Pow:
            base, ex = e.args
            b = self(base)
            if ex.is_Integer:
                k = int(ex)
                if k == 2:
                    return b * b
                if k == -1:
                    return 1 / b
                return ca.constpow(b, k)
            if ex == sp.Rational(1, 2):
                return ca.sqrt(b)
            return ca.power(b, self(ex))
        if isinstance(e, sp.sin):
            return ca.sin(self(e.args[0]))
        if isinstance(e, sp.cos):
            return ca.cos(self(e.args[0]))
        if isinstance(e, sp.tan):
            return ca.tan(self(e.args[0]))
        raise TypeError(f"cannot export {type(e).__name__} ({e}) to CasADi")

    def matrix(self, m: sp.Matrix) -> ca.SX:
        """A sympy matrix as a dense SX matrix."""
        rows, cols = m.shape
        out = ca.SX.zeros(rows, cols)
        for i in range(rows):
            for j in range(cols):
                out[i, j] = self(m[i, j])
        return out


def build_functions(desc: RobotDescription, model: SymbolicModel) -> tuple[list[ca.Function], list[FunctionSpec]]:
    """CasADi functions of the model with numeric geometry and symbolic ``a``."""
    n = desc.n
    nb = len(model.a)
    na = len(desc.actuated)
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    qdd = ca.SX.sym("qdd", n)
    tau = ca.SX.sym("tau", n)
    a = ca.SX.sym("a", nb)
    x = ca.SX.sym("x", 2 * n)
    env: dict[sp.Symbol, ca.SX] = {}
    for i in range(n):
        env[model.jv.q[i]] = q[i]
        env[model.jv.qd[i]] = qd[i]
        env[model.jv.qdd[i]] = qdd[i]
    for k, s in enumerate(model.a):
        env[s] = a[k]
    for name, sym in desc.symbols.items():
        if sym not in env:
            env[sym] = ca.SX(desc.values[name])
    tr = SympyToCasadi(env)
    M = tr.matrix(model.M)
    F = tr.matrix(model.F)
    G = tr.matrix(model.G)
    T = tr(model.T)
    U = tr(model.U)
    phi_d = tr.matrix(model.phi_d)
    phi_e = tr.matrix(model.phi_e)
    # eq. (6): symbolic expansion of x' = [qd; M^-1 (tau - F)] about (op, tau_op
    # = F(op)), where the dM/dq term vanishes; CasADi differentiates F on the
    # expression graph and M(op) is solved symbolically in the generated code
    xs = ca.vertcat(q, qd)
    op = ca.DM(desc.op)
    dF_op = ca.substitute(ca.jacobian(F, xs), xs, op)
    M_op = ca.substitute(M, xs, op) if M.numel() else M
    S = ca.DM.zeros(n, na)
    for c, j in enumerate(desc.actuated):
        S[j, c] = 1.0
    lower = ca.solve(M_op, ca.horzcat(-dF_op, S))
    A = ca.vertcat(ca.horzcat(ca.DM.zeros(n, n), ca.DM.eye(n)), lower[:, : 2 * n])
    B = ca.vertcat(ca.DM.zeros(n, na), lower[:, 2 * n :])
    qdd_fd = ca.solve(M, tau - F)
    # Coriolis matrix by Christoffel symbols of the first kind
    dM = [ca.jacobian(M[:, j], q) for j in range(n)]  # dM[j][i, k] = dM_ij / dq_k
    C = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(n):
            acc = 0
            for k in range(n):
                acc = acc + 0.5 * (dM[j][i, k] + dM[k][i, j] - dM[k][j, i]) * qd[k]
            C[i, j] = acc
    x_q, x_qd = x[:n], x[n:]
    fd_x = ca.substitute(qdd_fd, ca.vertcat(q, qd), ca.vertcat(x_q, x_qd))
    xdot = ca.vertcat(x_qd, fd_x)

    # every output dense: the flat wrappers and CompiledModel read outputs as
    # dense column-major blocks, and structural zeros would shift entries
    M, F, G, C, A, B = (ca.densify(v) for v in (M, F, G, C, A, B))
    phi_d, phi_e, qdd_fd, xdot = (ca.densify(v) for v in (phi_d, phi_e, qdd_fd, xdot))
    opts = {"cse": True}
    fns = [
        (ca.Function("fd", [q, qd, tau, a], [qdd_fd], opts), [("q", n, True), ("qd", n, True), ("tau", n, True), ("a", nb, False)], (n, 1)),
        (ca.Function("xdot", [x, tau, a], [xdot], opts), [("x", 2 * n, True), ("tau", n, True), ("a", nb, False)], (2 * n, 1)),
        (ca.Function("M", [q, a], [M], opts), [("q", n, True), ("a", nb, False)], (n, n)),
        (ca.Function("F", [q, qd, a], [F], opts), [("q", n, True), ("qd", n, True), ("a", nb, False)], (n, 1)),
        (ca.Function("G", [q, a], [G], opts), [("q", n, True), ("a", nb, False)], (n, 1)),
        (ca.Function("C", [q, qd, a], [C], opts), [("q", n, True), ("qd", n, True), ("a", nb, False)], (n, n)),
        (ca.Function("energy", [q, qd, a], [ca.vertcat(T, U, T + U)], opts), [("q", n, True), ("qd", n, True), ("a", nb, False)], (3, 1)),
        (ca.Function("phi_d", [q, qd, qdd], [phi_d], opts), [("q", n, True), ("qd", n, True), ("qdd", n, True)], (n, nb)),
        (ca.Function("phi_e", [q, qd], [phi_e], opts), [("q", n, True), ("qd", n, True)], (nb, 1)),
        (ca.Function("A", [a], [A], opts), [("a", nb, False)], (2 * n, 2 * n)),
        (ca.Function("B", [a], [B], opts), [("a", nb, False)], (2 * n, na)),
    ]
    return [f for f, _, _ in fns], [FunctionSpec(f.name(), tuple(i), o) for f, i, o in fns]


def _wrapper_source(functions: list[ca.Function], specs: list[FunctionSpec]) -> str:
    """C entry points ``xval_<name>(count, in..., out)`` that loop over a batch."""
    lines = ["", "/* xval flat entry points: one call evaluates `count` points. */"]
    for f, spec in zip(functions, specs):
        params = ["long count"] + [f"const casadi_real* {nm}" for nm, _, _ in spec.inputs] + ["casadi_real* out"]
        rows, cols = spec.output
        lines.append(f"CASADI_SYMBOL_EXPORT int xval_{spec.name}({', '.join(params)}) {{")
        lines.append(f"  const casadi_real* arg[{max(1, f.sz_arg())}];")
        lines.append(f"  casadi_real* res[{max(1, f.sz_res())}];")
        lines.append(f"  casadi_int iw[{max(1, f.sz_iw())}];")
        lines.append(f"  casadi_real w[{max(1, f.sz_w())}];")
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


def generate_c(functions: list[ca.Function], specs: list[FunctionSpec], folder: Path) -> Path:
    """Write ``model.c`` (CasADi's code plus the flat wrappers) into ``folder``."""
    cg = ca.CodeGenerator("model.c", {"with_header": False, "casadi_real": "double", "casadi_int": "long long int"})
    for f in functions:
        cg.add(f)
    old = os.getcwd()
    os.chdir(folder)
    try:
        cg.generate()
    finally:
        os.chdir(old)
    path = folder / "model.c"
    with open(path, "a") as fh:
        fh.write(_wrapper_source(functions, specs))
    return path


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``), or None."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return cand
    return None


def compile_shared(source: Path, compiler: str) -> Path:
    """Compile ``source`` into a shared library next to it.

    Raises
    ------
    RuntimeError
        With the compiler's message if compilation fails.
    """
    out = source.with_suffix(".so")
    with tempfile.TemporaryDirectory() as tmp:
        tmp_out = Path(tmp) / out.name
        cmd = [compiler, "-O1", "-fPIC", "-shared", "-o", str(tmp_out), str(source), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
        shutil.move(str(tmp_out), out)
    return out
