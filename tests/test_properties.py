"""Structural properties of the derived models, checked with hypothesis.

Three robots: the SCARA + spherical pendulum, and two chains with random but
physically valid inertial data (random masses, centres of mass, and inertia
tensors built from principal moments that satisfy the triangle inequality and
a random rotation): an RRR arm with a tilted gravity vector and an RPR arm
with a prismatic joint.  Each robot is derived once (a cold derivation costs
seconds); further random physical parameters are then tried through
``with_parameters``, with the base-parameter values recomputed from the
derived base-parameter expressions.

Properties:

* M symmetric positive definite; Mdot - 2 C skew-symmetric;
* phi_d a = M qdd + F;  phi_e a = H (absolute for the nominal parameters,
  up to a constant otherwise), H from the link motions alone;
* A, B = central differences of the compiled state derivative at op;
* compiled functions = the sympy expressions (lambdify);
* compiled model = numeric recursive Newton-Euler in standard parameters;
* CasADi's evaluator = the compiled C.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xval.symbolic.base_parameters import derive_base_parameters
from xval.symbolic.description import load_description
from xval.symbolic.dynamics import derive_model
from xval.symbolic.kinematics import numeric_chain, numeric_motions
from xval.symbolic.model import ROBOTS, load_model
from xval.symbolic.rnea import NumericChain
from xval.symbolic.standard_parameters import standard_parameter_names, standard_parameters

SETTINGS = settings(
    max_examples=40,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
CASES = ["pendulum", "rrr", "rpr"]


# --------------------------------------------------------------------------- random physical data


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_inertia(rng: np.random.Generator, full: bool = True) -> np.ndarray:
    """Inertia about the COM: principal moments obeying I1 + I2 >= I3, rotated."""
    p1, p2 = rng.uniform(0.004, 0.05, 2)
    p3 = rng.uniform(abs(p1 - p2) + 1e-4, p1 + p2 - 1e-4)
    D = np.diag([p1, p2, p3])
    if not full:
        return D
    R = random_rotation(rng)
    J = R @ D @ R.T
    return (J + J.T) / 2


def _num(x: float) -> str:
    return repr(float(x))


def chain_toml(name: str, joints: list[dict], rng: np.random.Generator, gravity: list[float], op: list[float], actuated: list[int]) -> str:
    lines = [
        'schema = "xval.robot/1"',
        "[robot]",
        f'name = "{name}"',
        f"gravity = [{', '.join(map(_num, gravity))}]",
        f"op = [{', '.join(map(_num, op))}]",
        f"actuated = {actuated}",
        "[parameters]",
    ]
    for k, j in enumerate(joints):
        lines += [
            "[[joints]]",
            f'name = "j{k + 1}"',
            f'type = "{j["type"]}"',
            f"a = {_num(j['a'])}",
            f"d = {_num(j['d'])}",
            f'alpha = "{j["alpha"]}"',
            f"theta = {_num(j.get('theta', 0.0))}",
            f"friction = {_num(rng.uniform(0.01, 0.2))}",
        ]
    for k in range(len(joints)):
        J = random_inertia(rng)
        rows = ", ".join("[" + ", ".join(_num(J[i, c]) for c in range(3)) + "]" for i in range(3))
        lines += [
            "[[links]]",
            f'name = "b{k + 1}"',
            f"mass = {_num(rng.uniform(0.5, 4.0))}",
            f"com = [{', '.join(_num(c) for c in rng.uniform(-0.15, 0.15, 3))}]",
            f"inertia = [{rows}]",
        ]
    return "\n".join(lines) + "\n"


RRR = dict(
    joints=[
        dict(type="revolute", a=0.0, d=0.1, alpha="0"),
        dict(type="revolute", a=0.05, d=0.02, alpha="pi/2", theta=0.3),
        dict(type="revolute", a=0.35, d=-0.04, alpha="-pi/2"),
    ],
    gravity=[0.8, -1.5, -9.6],
    op=[0.2, -0.5, 1.0, 0.3, -0.2, 0.5],
    actuated=[1, 2, 3],
)
RPR = dict(
    joints=[
        dict(type="revolute", a=0.0, d=0.2, alpha="0"),
        dict(type="prismatic", a=0.1, d=0.3, alpha="-pi/2", theta=0.4),
        dict(type="revolute", a=0.05, d=0.1, alpha="pi/2"),
    ],
    gravity=[0.0, 0.0, -9.81],
    op=[0.1, 0.05, -0.4, 0.0, 0.0, 0.0],
    actuated=[1, 3],
)


# --------------------------------------------------------------------------- one robot under test


@dataclass
class Case:
    name: str
    path: Path
    desc: object
    model: object
    symbols: list[sp.Symbol]
    base_fn: Callable
    std_fn: Callable
    fric_fn: Callable
    link_fn: list[Callable]
    physical: list[str]  # names the sampler draws

    def values(self, seed: int | None) -> dict[str, float]:
        """Nominal values, or (seed) random physically valid ones for the non-geometric symbols."""
        vals = dict(self.desc.values)
        if seed is None:
            return vals
        rng = np.random.default_rng(seed)
        names = set(self.physical)
        for k in range(1, self.desc.n + 1):
            if f"m{k}" in names:
                vals[f"m{k}"] = rng.uniform(0.3, 4.0)
            for ax in "xyz":
                if f"s{k}{ax}" in names:
                    vals[f"s{k}{ax}"] = rng.uniform(-0.2, 0.2)
            comps = [c for c in ("xx", "xy", "xz", "yy", "yz", "zz") if f"J{k}{c}" in names]
            if comps:
                J = random_inertia(rng, full=len(comps) == 6)
                idx = {"xx": (0, 0), "xy": (0, 1), "xz": (0, 2), "yy": (1, 1), "yz": (1, 2), "zz": (2, 2)}
                for c in comps:
                    vals[f"J{k}{c}"] = J[idx[c]]
            if f"V{k}" in names:
                vals[f"V{k}"] = rng.uniform(0.0, 0.3)
        # the pendulum's formula parameters
        for nm, lo, hi in (("l1", -0.2, 0.3), ("l2", -0.2, 0.3), ("l", 0.2, 1.0), ("r", 0.002, 0.02), ("rho", 0.05, 1.0)):
            if nm in names:
                vals[nm] = rng.uniform(lo, hi)
        return vals

    def vec(self, vals: dict[str, float]) -> list[float]:
        return [vals[str(s)] for s in self.symbols]

    def base_values(self, vals) -> np.ndarray:
        return np.asarray(self.base_fn(*self.vec(vals)), dtype=float).ravel()

    def model_for(self, vals):
        return self.model.with_parameters(self.base_values(vals))

    def rnea(self, vals, q, qd, qdd) -> np.ndarray:
        p_std = np.asarray(self.std_fn(*self.vec(vals)), dtype=float).ravel()
        V = np.asarray(self.fric_fn(*self.vec(vals)), dtype=float).ravel()
        desc = replace(self.desc, values=vals)
        return NumericChain(desc).inverse_dynamics(q, qd, qdd, p_std) + V * qd

    def hamiltonian(self, vals, q, qd) -> float:
        """T + U of the links from their numeric motions, standard physical parameters."""
        g = self.desc.gravity_values()
        H = 0.0
        for k, (R, p, w, v) in enumerate(numeric_motions(numeric_chain(self.desc), q, qd)):
            m, s, Jc = self.link_fn[k](*self.vec(vals))
            m = float(m)
            s = np.asarray(s, dtype=float).ravel()
            Jc = np.asarray(Jc, dtype=float)
            J_O = Jc + m * ((s @ s) * np.eye(3) - np.outer(s, s))
            H += 0.5 * m * v @ v + m * v @ np.cross(w, s) + 0.5 * w @ J_O @ w
            H -= m * g @ (p + R @ s)
        return H


def _geometry_symbols(desc) -> set[str]:
    out: set[str] = set()
    for j in desc.joints:
        for e in (j.a, j.d, j.alpha, j.theta):
            out |= {str(s) for s in sp.sympify(e).free_symbols}
    for e in desc.gravity:
        out |= {str(s) for s in sp.sympify(e).free_symbols}
    return out


@functools.lru_cache(maxsize=None)
def case(name: str, tmp: str) -> Case:
    if name == "pendulum":
        path = ROBOTS / "scara_pendulum.toml"
    else:
        spec = {"rrr": RRR, "rpr": RPR}[name]
        path = Path(tmp) / f"{name}.toml"
        path.write_text(chain_toml(name, spec["joints"], np.random.default_rng(len(name) + 17), spec["gravity"], spec["op"], spec["actuated"]))
    desc = load_description(path)
    model = load_model(path)
    symbols = [desc.symbols[k] for k in desc.values]
    base_exprs = [sp.sympify(p["srepr"]) for p in model.meta["base_parameters"]]
    std = standard_parameters(desc)
    std_exprs = [std[k] for k in standard_parameter_names(desc.n)]
    fric = [j.friction for j in desc.joints]
    links = [
        (l.mass, sp.Matrix(l.com), l.inertia_matrix()) for l in desc.links
    ]
    geometry = _geometry_symbols(desc)
    return Case(
        name=name,
        path=path,
        desc=desc,
        model=model,
        symbols=symbols,
        base_fn=sp.lambdify(symbols, base_exprs, "numpy"),
        std_fn=sp.lambdify(symbols, std_exprs, "numpy"),
        fric_fn=sp.lambdify(symbols, fric, "numpy"),
        link_fn=[sp.lambdify(symbols, list(t), "numpy") for t in links],
        physical=[k for k in desc.values if k not in geometry],
    )


@pytest.fixture(scope="module")
def get_case(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("random_chains"))
    return lambda name: case(name, tmp)


def draw_state(data, n: int, scale: float = 2.0):
    fl = st.floats(-np.pi, np.pi, allow_nan=False, allow_infinity=False)
    vel = st.floats(-scale, scale, allow_nan=False, allow_infinity=False)
    q = np.array(data.draw(st.lists(fl, min_size=n, max_size=n), label="q"))
    qd = np.array(data.draw(st.lists(vel, min_size=n, max_size=n), label="qd"))
    qdd = np.array(data.draw(st.lists(vel, min_size=n, max_size=n), label="qdd"))
    return q, qd, qdd


def draw_params(data, c: Case):
    seed = data.draw(st.one_of(st.none(), st.integers(0, 2**31 - 1)), label="parameter seed")
    return c.values(seed)


def rel(x, y) -> float:
    x, y = np.asarray(x), np.asarray(y)
    return float(np.abs(x - y).max() / max(np.abs(y).max(), 1e-300))


# --------------------------------------------------------------------------- properties


@pytest.mark.parametrize("name", CASES)
def test_nominal_base_values_match_expressions(get_case, name):
    c = get_case(name)
    np.testing.assert_allclose(c.base_values(c.desc.values), c.model.a, rtol=1e-13, atol=1e-15)
    assert c.model.meta["base_model_reproduction"]["max_rel_error"] < 1e-10


@pytest.mark.parametrize("name", CASES)
@SETTINGS
@given(data=st.data())
def test_mass_matrix_symmetric_positive_definite(get_case, name, data):
    c = get_case(name)
    m = c.model_for(draw_params(data, c))
    q, _, _ = draw_state(data, c.desc.n)
    M = m.mass_matrix(q)
    np.testing.assert_allclose(M, M.T, rtol=1e-14, atol=1e-16)
    assert np.linalg.eigvalsh(M).min() > 0
    np.linalg.cholesky(M)


@pytest.mark.parametrize("name", CASES)
@SETTINGS
@given(data=st.data())
def test_mdot_minus_2c_is_skew(get_case, name, data):
    c = get_case(name)
    vals = draw_params(data, c)
    m = c.model_for(vals)
    q, qd, _ = draw_state(data, c.desc.n)
    h = 1e-6
    Mdot = (m.mass_matrix(q + h * qd) - m.mass_matrix(q - h * qd)) / (2 * h)
    S = Mdot - 2 * m.coriolis_matrix(q, qd)
    scale = np.abs(m.mass_matrix(q)).max() * (1 + np.abs(qd).max())
    np.testing.assert_allclose(S + S.T, 0, atol=1e-7 * scale)
    # and C qd + V qd + G is the bias
    V = np.asarray(c.fric_fn(*c.vec(vals)), dtype=float).ravel()
    np.testing.assert_allclose(m.coriolis_matrix(q, qd) @ qd + V * qd + m.gravity(q), m.bias(q, qd), rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("name", CASES)
@SETTINGS
@given(data=st.data())
def test_regressors(get_case, name, data):
    c = get_case(name)
    vals = draw_params(data, c)
    m = c.model_for(vals)
    q, qd, qdd = draw_state(data, c.desc.n)
    tau = m.mass_matrix(q) @ qdd + m.bias(q, qd)
    assert rel(m.phi_d(q, qd, qdd) @ m.a, tau) < 1e-12
    # forward dynamics inverts it
    np.testing.assert_allclose(m.forward_dynamics(q, qd, tau), qdd, rtol=1e-8, atol=1e-8)
    # energy: phi_e a = H - potential_offset; H from the link motions alone
    T, U = m.energy(q, qd)
    assert m.phi_e(q, qd) @ m.a + m.potential_offset == pytest.approx(T + U, rel=1e-12, abs=1e-12)
    H_true = c.hamiltonian(vals, q, qd)
    H_true0 = c.hamiltonian(vals, np.zeros_like(q), np.zeros_like(q))
    H = m.phi_e(q, qd) @ m.a
    H0 = m.phi_e(np.zeros_like(q), np.zeros_like(q)) @ m.a
    scale = max(abs(H_true), abs(H_true0), 1e-3)
    assert (H - H0) == pytest.approx(H_true - H_true0, abs=1e-11 * scale)
    if vals == c.desc.values:  # the offset is for the nominal parameters: absolute energy
        assert m.hamiltonian(q, qd) == pytest.approx(H_true, abs=1e-11 * scale)
        assert T == pytest.approx(H_true - c.hamiltonian(vals, q, np.zeros_like(q)), abs=1e-11 * scale)


@pytest.mark.parametrize("name", CASES)
@SETTINGS
@given(data=st.data())
def test_compiled_equals_newton_euler(get_case, name, data):
    c = get_case(name)
    vals = draw_params(data, c)
    m = c.model_for(vals)
    q, qd, qdd = draw_state(data, c.desc.n)
    tau = m.mass_matrix(q) @ qdd + m.bias(q, qd)
    assert rel(tau, c.rnea(vals, q, qd, qdd)) < 1e-12


@pytest.mark.parametrize("name", CASES)
@settings(SETTINGS, max_examples=8)
@given(data=st.data())
def test_linearization_equals_central_differences(get_case, name, data):
    c = get_case(name)
    m = c.model_for(draw_params(data, c))
    A, B = m.linearization(m.a)
    n = c.desc.n
    op = m.op
    tau_op = m.bias(op[:n], op[n:])
    S = np.zeros((n, len(m.actuated)))
    for col, j in enumerate(m.actuated):
        S[j, col] = 1.0
    h = 1e-6
    f = m.state_derivative
    A_fd = np.column_stack([(f(op + h * e, tau_op) - f(op - h * e, tau_op)) / (2 * h) for e in np.eye(2 * n)])
    B_fd = np.column_stack([(f(op, tau_op + h * s) - f(op, tau_op - h * s)) / (2 * h) for s in S.T])
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(A).max()))
    np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(B).max()))
    # at op with tau_op the accelerations vanish
    np.testing.assert_allclose(f(op, tau_op)[n:], 0, atol=1e-9)


_SYMPY: dict[str, dict] = {}


def _sympy_functions(c: Case):
    if c.name in _SYMPY:
        return _SYMPY[c.name]
    desc = c.desc
    base = derive_base_parameters(desc, check_states=20)
    sm = derive_model(desc, base, linearize=False)
    assert [str(s) for s in sm.a] == c.model.base_names
    # the friction base parameters V1.. are the same sympy symbols as the
    # description's friction values: keep them as parameters
    sub = {k: v for k, v in desc.substitution().items() if k not in set(sm.a)}
    args = list(sm.jv.q) + list(sm.jv.qd) + list(sm.jv.qdd) + list(sm.a)
    fns = {}
    for key in ("M", "F", "G", "phi_d", "phi_e"):
        fns[key] = sp.lambdify(args, getattr(sm, key).xreplace(sub), "numpy")
    _SYMPY[c.name] = fns
    return fns


@pytest.mark.parametrize("name", CASES)
@settings(SETTINGS, max_examples=15)
@given(data=st.data())
def test_compiled_equals_sympy(get_case, name, data):
    c = get_case(name)
    fns = _sympy_functions(c)
    m = c.model_for(draw_params(data, c))
    q, qd, qdd = draw_state(data, c.desc.n)
    args = [*q, *qd, *qdd, *m.a]
    ev = lambda k: np.asarray(fns[k](*args), dtype=float)  # noqa: E731
    assert rel(m.mass_matrix(q), ev("M")) < 1e-13
    assert rel(m.bias(q, qd), ev("F").ravel()) < 1e-12
    assert rel(m.gravity(q), ev("G").ravel()) < 1e-12 or np.abs(ev("G")).max() < 1e-14
    assert rel(m.phi_d(q, qd, qdd), ev("phi_d")) < 1e-12
    assert rel(m.phi_e(q, qd), ev("phi_e").ravel()) < 1e-12


@pytest.fixture(scope="module")
def casadi_pendulum(get_case):
    return get_case("pendulum"), load_model(ROBOTS / "scara_pendulum.toml", compiler=False)


@settings(SETTINGS, max_examples=15)
@given(data=st.data())
def test_casadi_backend_equals_c(casadi_pendulum, data):
    c, slow = casadi_pendulum
    fast = c.model
    assert fast.backend == "c" and slow.backend == "casadi"
    assert slow.base_names == fast.base_names
    np.testing.assert_array_equal(slow.a, fast.a)
    q, qd, qdd = draw_state(data, 4)
    tau = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=4, max_size=4), label="tau"))
    for f in ("mass_matrix", "gravity"):
        np.testing.assert_allclose(getattr(slow, f)(q), getattr(fast, f)(q), rtol=1e-13, atol=1e-15)
    for f in ("bias", "coriolis_matrix", "phi_e"):
        np.testing.assert_allclose(getattr(slow, f)(q, qd), getattr(fast, f)(q, qd), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(slow.energy(q, qd), fast.energy(q, qd), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(slow.phi_d(q, qd, qdd), fast.phi_d(q, qd, qdd), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(slow.forward_dynamics(q, qd, tau), fast.forward_dynamics(q, qd, tau), rtol=1e-10, atol=1e-12)
    x = np.concatenate([q, qd])
    np.testing.assert_allclose(slow.state_derivative(x, tau), fast.state_derivative(x, tau), rtol=1e-10, atol=1e-12)
    for A_s, A_f in zip(slow.linearization(), fast.linearization()):
        np.testing.assert_allclose(A_s, A_f, rtol=1e-13, atol=1e-15)
    Q, QD = np.vstack([q, -q]), np.vstack([qd, 2 * qd])
    np.testing.assert_allclose(slow.energies(Q, QD), fast.energies(Q, QD), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("name", CASES)
def test_recorded_tau_op_holds_the_operating_point(get_case, name):
    c = get_case(name)
    m = c.model
    n = c.desc.n
    tau_op = m.bias(m.op[:n], m.op[n:])
    np.testing.assert_allclose(m.meta["tau_op"], tau_op, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m.forward_dynamics(m.op[:n], m.op[n:], tau_op), 0, atol=1e-9)
