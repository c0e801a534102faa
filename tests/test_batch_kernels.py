"""The vector kernels of batches: the bits of one-state calls (exact), a measured bound (fast), the fallbacks.

References, none taken from the code under test:

* exact batches against a loop of one-state calls of the same model (the
  scalar CasADi kernel), compared with ``np.array_equal``;
* glibc's ``sincos`` against its ``sin`` and ``cos`` (which the exact kernels
  rely on), and libmvec's vector ``sin``/``cos`` against the scalar ones in ulp,
  each measured by a C program compiled here;
* fast batches against exact ones, within the bound measured on 2 x 10^4
  states per robot (M, F, id, energies: 1.2e-14 normwise relative at most,
  bound 1e-13; forward dynamics amplifies by the condition number of M, up to
  6e9 on the floating base near its Euler singularity: 6.1e-17 cond(M) at
  most, bound 1e-15 cond(M));
* a library built without vector kernels, and one whose vector unit does not
  compile, give the same bits through the scalar loop.
"""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xval.symbolic import vector_kernel
from xval.symbolic.codegen import FunctionSpec, generate_c
from xval.symbolic.compiler import compile_units, find_compiler
from xval.symbolic.evaluators import load_extension
from xval.symbolic.extension import module_name
from xval.symbolic.model import ROBOTS, load_model
from xval.symbolic.read_options import ReadOptions, read_options, set_read_options

MODELS = Path(__file__).resolve().parent / "data" / "models"
ROBOT_FILES = {"pendulum": ROBOTS / "scara_pendulum.toml", "puma": ROBOTS / "industrial_6r.toml", "arm7": ROBOTS / "arm7.toml",
               "tree": MODELS / "tree_branch.urdf", "floating": MODELS / "floating_3link.urdf"}
QUANTITIES = ("fd", "M", "F", "id", "energy")
_MODELS: dict[str, object] = {}


def model(name: str):
    """The compiled model of ``name`` (the floating 3-link read with a floating base), derived once per process."""
    if name not in _MODELS:
        before = read_options()
        set_read_options(ReadOptions(floating_base=name == "floating"))
        try:
            _MODELS[name] = load_model(ROBOT_FILES[name])
        finally:
            set_read_options(before)
    return _MODELS[name]


def batch(m, name: str, X: tuple[np.ndarray, ...], fast: bool = False, out: np.ndarray | None = None) -> np.ndarray:
    """``name`` at the states ``X`` through the model's batch method."""
    Q, QD, Z = X
    if name == "fd":
        return m.forward_dynamics_many(Q, QD, Z, out=out, fast=fast)
    if name == "M":
        return m.mass_matrices(Q, out=out, fast=fast)
    if name == "F":
        return m.biases(Q, QD, out=out, fast=fast)
    if name == "id":
        return m.inverse_dynamics_many(Q, QD, Z, out=out, fast=fast)
    return m.energies(Q, QD, fast=fast)


def single(m, name: str, X: tuple[np.ndarray, ...]) -> np.ndarray:
    """``name`` state by state through the one-state methods."""
    rows = []
    for q, qd, z in zip(*X):
        if name == "fd":
            rows.append(m.forward_dynamics(q, qd, z))
        elif name == "M":
            rows.append(m.mass_matrix(q))
        elif name == "F":
            rows.append(m.bias(q, qd))
        elif name == "id":
            rows.append(m.inverse_dynamics(q, qd, z))
        else:
            T, U = m.energy(q, qd)
            rows.append(np.array([T, U, m.hamiltonian(q, qd)]))
    return np.array(rows)


def draw(n: int, k: int, seed: int, scale: float = np.pi) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-scale, scale, (k, n)), rng.uniform(-5, 5, (k, n)), rng.uniform(-5, 5, (k, n))


@pytest.mark.parametrize("name", list(ROBOT_FILES))
def test_the_batches_go_through_vector_kernels(name):
    vk = model(name).meta["vector_kernels"]
    assert set(QUANTITIES) <= set(vk["functions"]), vk["skipped"]
    assert vk["used"] == vk["isa"] and set(vk["used_functions"]) == set(vk["functions"])
    assert vk["lanes"] == vector_kernel.ISAS[vk["isa"]][0] and vk["fast"]


@pytest.mark.parametrize("name", list(ROBOT_FILES))
@pytest.mark.parametrize("k", [1, 3, 5, 17, 64])
def test_exact_batches_are_one_state_calls_bit_for_bit(name, k):
    m = model(name)
    X = draw(m.n, k, seed=k)
    for q in QUANTITIES:
        assert np.array_equal(batch(m, q, X), single(m, q, X)), q


@pytest.mark.parametrize("name", ["pendulum", "arm7"])
def test_exact_batches_with_large_angles_and_out_aliasing_an_input(name):
    m = model(name)
    X = draw(m.n, 13, seed=2, scale=1e3)
    for q in ("fd", "F", "id"):
        want = single(m, q, X)
        Q, QD, Z = (x.copy() for x in X)
        got = batch(m, q, (Q, QD, Z), out=QD)  # the result overwrites the rates as they are read
        assert got is QD and np.array_equal(got, want), q
    out = np.empty((13, m.n, m.n))
    assert batch(m, "M", X, out=out) is out and np.array_equal(out, single(m, "M", X))


@settings(max_examples=30, derandomize=True, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 40), scale=st.sampled_from([1.0, np.pi, 1e3]))
def test_hypothesis_exact_batches_are_one_state_calls(seed, k, scale):
    for name in ("pendulum", "puma"):
        m = model(name)
        X = draw(m.n, k, seed, scale)
        for q in QUANTITIES:
            assert np.array_equal(batch(m, q, X), single(m, q, X)), (name, q)


@pytest.mark.parametrize("name", list(ROBOT_FILES))
def test_fast_batches_are_within_the_measured_bound_of_exact(name):
    m = model(name)
    for seed, scale in ((1, np.pi), (2, 1e3)):
        X = draw(m.n, 2000, seed, scale)
        for q in QUANTITIES:
            exact = batch(m, q, X).reshape(2000, -1)
            fast = batch(m, q, X, fast=True).reshape(2000, -1)
            rel = np.abs(fast - exact).max(axis=1) / np.abs(exact).max(axis=1)
            bound = 1e-15 * np.linalg.cond(m.mass_matrices(X[0])) if q == "fd" else 1e-13
            assert np.all(rel <= bound), (q, float(np.max(rel / bound)))
            assert not np.array_equal(fast, exact), q  # libmvec's trigonometry is really the one used


def _c_program(tmp_path: Path, source: str, *libs: str) -> str:
    cc = find_compiler()
    assert cc, "no C compiler"
    (tmp_path / "p.c").write_text(source)
    subprocess.run([cc, "-O1", "-fno-builtin", "-ffp-contract=off", "-o", str(tmp_path / "p"), str(tmp_path / "p.c"), *libs, "-lm"],
                   check=True, capture_output=True)
    return subprocess.run([str(tmp_path / "p")], check=True, capture_output=True, text=True).stdout


_RANDOM = r"""
#define _GNU_SOURCE
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
static uint64_t s = 88172645463325252ull;
static uint64_t next(void) { s ^= s << 13; s ^= s >> 7; s ^= s << 17; return s; }
static double uniform(double a) { return ((double)(next() >> 11) / 9007199254740992.0 * 2 - 1) * a; }
"""


def test_sincos_gives_the_bits_of_sin_and_cos(tmp_path):
    out = _c_program(tmp_path, _RANDOM + r"""
int main(void) {
  long i, bad = 0, n = 0;
  double (*vs)(double) = sin, (*vc)(double) = cos; /* through pointers: never fused into sincos */
  for (i = 0; i < 1200000; ++i) {
    double x, a, c, a2, c2;
    uint64_t b;
    switch (i % 4) {
      case 0: x = uniform(3.5); break;
      case 1: x = uniform(1e3); break;
      case 2: x = uniform(1e9); break;
      default: b = next(); memcpy(&x, &b, 8); if (!isfinite(x)) continue; /* any finite double, to 1e308 */
    }
    sincos(x, &a, &c); a2 = vs(x); c2 = vc(x); ++n;
    bad += memcmp(&a, &a2, 8) != 0 || memcmp(&c, &c2, 8) != 0;
  }
  printf("%ld %ld\n", bad, n);
  return 0;
}
""")
    bad, n = map(int, out.split())
    assert n > 10**6 and bad == 0


def test_libmvec_is_within_fast_ulp_of_the_c_library(tmp_path):
    isa = model("pendulum").meta["vector_kernels"]["isa"]  # the instruction set this machine's models are built for
    worst, differ = _mvec_program(tmp_path, isa).split()
    assert 0 < float(worst) <= vector_kernel.FAST_ULP and int(differ) > 10**5


def _mvec_program(tmp_path: Path, isa: str) -> str:
    lanes, flags, prefix = vector_kernel.ISAS[isa]
    source = _RANDOM + f"""
typedef double xv __attribute__((vector_size({8 * lanes})));
xv {prefix}sin(xv);
xv {prefix}cos(xv);
static double ulp(double got, double want) {{
  return got == want ? 0 : fabs(got - want) / (nextafter(fabs(want), INFINITY) - fabs(want));
}}
int main(void) {{
  double worst = 0;
  long i, l, differ = 0;
  for (i = 0; i < 2000000; i += {lanes}) {{
    xv x, a, c;
    for (l = 0; l < {lanes}; ++l) x[l] = uniform(i < 1000000 ? 3.141592653589793 : 1e3);
    a = {prefix}sin(x); c = {prefix}cos(x);
    for (l = 0; l < {lanes}; ++l) {{
      double e = fmax(ulp(a[l], sin(x[l])), ulp(c[l], cos(x[l])));
      differ += e > 0;
      worst = fmax(worst, e);
    }}
  }}
  printf("%g %ld\\n", worst, differ);
  return 0;
}}
"""
    cc = find_compiler()
    assert cc, "no C compiler"
    (tmp_path / "m.c").write_text(source)
    subprocess.run([cc, "-O1", "-fno-builtin", "-ffp-contract=off", *flags, "-o", str(tmp_path / "m"), str(tmp_path / "m.c"), "-lmvec", "-lm"],
                   check=True, capture_output=True)
    return subprocess.run([str(tmp_path / "m")], check=True, capture_output=True, text=True).stdout


def _library(m, tmp_path: Path, vplan, break_vector: bool = False):
    """The model's M, F, fd and id compiled into a library of their own (``vplan``), loaded."""
    names = ("F", "M", "fd", "id")
    fns = [m.casadi_function(n) for n in names]
    specs = [FunctionSpec(n, tuple(tuple(i) for i in m._specs[n]["inputs"]), tuple(m._specs[n]["output"])) for n in names]
    identity = f"test{tmp_path.name}"
    units = generate_c(fns, specs, tmp_path, identity=identity, vplan=vplan)
    if break_vector:  # the vector unit does not compile (an instruction set the compiler does not know)
        units = [dataclasses.replace(u, flags=("-mthis-isa-does-not-exist",)) if u.optional else u for u in units]
    library, problem, _, left_out = compile_units(units, find_compiler())
    assert problem == ""
    return load_extension(library, module_name(identity)), left_out


@pytest.mark.parametrize("broken", [False, True], ids=["disabled", "not-compiled"])
def test_a_library_without_vector_kernels_gives_the_same_bits_through_the_scalar_loop(tmp_path, broken):
    m = model("arm7")
    fns = [m.casadi_function(n) for n in ("F", "M", "fd", "id")]
    vplan = vector_kernel.plan(fns, fast=True, enabled=broken, isa=m.meta["vector_kernels"]["isa"])
    ev, left_out = _library(m, tmp_path, vplan, break_vector=broken)
    assert ev.VECTOR_FUNCTIONS == ()
    if broken:
        assert "vector.c" in left_out and "this-isa-does-not-exist" in left_out["vector.c"]
        assert set(vplan.functions) == {"F", "M", "fd", "id"}
    else:
        assert vplan.functions == () and set(vplan.skipped) == {"F", "M", "fd", "id"} and not left_out
        assert not hasattr(ev, "M_fast")
    Q, QD, Z = draw(m.n, 9, seed=3)
    assert np.array_equal(ev.M(Q, m.a), m.mass_matrices(Q))
    assert np.array_equal(ev.F(Q, QD, m.a), m.biases(Q, QD))
    assert np.array_equal(ev.fd(Q, QD, Z, m.a), m.forward_dynamics_many(Q, QD, Z))
    assert np.array_equal(ev.id(Q, QD, Z, m.a), m.inverse_dynamics_many(Q, QD, Z))
    if broken:  # M_fast exists (the plan had libmvec) but runs the scalar loop: the exact bits
        assert np.array_equal(ev.M_fast(Q, m.a), m.mass_matrices(Q))


def test_an_operation_without_a_vector_form_leaves_the_function_to_the_scalar_loop():
    import casadi as ca

    x = ca.SX.sym("x", 2)
    f = ca.Function("F", [x], [ca.vertcat(ca.sin(x[0]) * x[1], ca.exp(x[1]))])
    g = ca.Function("M", [x], [ca.sqrt(x[0]) + 2 * x[1]])
    vplan = vector_kernel.plan([f, g], fast=False)
    assert vplan.functions == ("M",) and "OP_EXP" in vplan.skipped["F"]


def test_one_state_results_are_never_shared_with_a_live_array():
    import weakref

    m = model("arm7")
    q1, q2 = draw(m.n, 2, seed=4)[0]
    want1, want2 = (m.casadi_function("M")(q, m.a).full() for q in (q1, q2))
    r1 = m.mass_matrix(q1)
    r2 = m.mass_matrix(q2)
    assert r1 is not r2 and np.allclose(r1, want1, rtol=1e-13, atol=0) and np.allclose(r2, want2, rtol=1e-13, atol=0)
    row = m.mass_matrix(q1)[0]  # a view: its base stays referenced
    m.mass_matrix(q2)
    assert np.array_equal(row, r1[0])
    r = m.mass_matrix(q1)
    ref = weakref.ref(r)
    del r
    assert np.array_equal(m.mass_matrix(q2), r2) and (ref() is None or np.array_equal(ref(), r1))
    r = m.mass_matrix(q1)
    r.shape = (m.n * m.n,)  # reshaped in place, then dropped: the next result still has the method's shape
    del r
    again = m.mass_matrix(q2)
    assert again.shape == (m.n, m.n) and np.array_equal(again, r2)
    held = [m.bias(q1, q2) for _ in range(3)]
    assert len({id(h) for h in held}) == 3 and all(np.array_equal(h, held[0]) for h in held)


@pytest.mark.parametrize("name", list(ROBOT_FILES))
def test_xvals_own_kernels_give_the_bits_of_casadis_c(name):
    # CasADi's generated C, compiled into the same library, through its flat entry points (ctypes)
    from xval.symbolic.evaluators import ctypes_evaluator

    m = model(name)
    names = ("fd", "M", "F", "id", "energy")
    casadi_c = ctypes_evaluator(m.folder / m.meta["library"], {n: m._specs[n] for n in names})
    Q, QD, Z = draw(m.n, 21, seed=6, scale=50.0)
    a = m.a
    for n, args in (("fd", (Q, QD, Z)), ("M", (Q,)), ("F", (Q, QD)), ("id", (Q, QD, Z)), ("energy", (Q, QD))):
        want = getattr(casadi_c, n)(*args, a)
        assert np.array_equal(getattr(m._ev, n)(*args, a), want), n  # the vector kernels (exact)
        assert np.array_equal(np.array([getattr(m._ev, n)(*(x[k] for x in args), a) for k in range(21)]), want), n  # one state
