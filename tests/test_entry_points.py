"""The compiled entry points: same numbers as CasADi's evaluator, batches, ``out=``, shapes, stale fallbacks.

Three robots: the SCARA pendulum, the PUMA 560 and the 7-joint arm.  The
reference is CasADi's own evaluator on the serialized functions of a
``compiler=False`` build of the same description (a different cache entry,
derived separately).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xval.symbolic.evaluators import casadi_evaluator, ctypes_evaluator
from xval.symbolic.model import ROBOTS, load_model

SETTINGS = settings(max_examples=25, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
ROBOT_FILES = {"pendulum": "scara_pendulum.toml", "puma": "industrial_6r.toml", "arm7": "arm7.toml"}
_MODELS: dict[tuple[str, bool], object] = {}


def model(name: str, compiled: bool = True):
    """The model of ``name``, compiled or on CasADi's evaluator (derived once per process)."""
    key = (name, compiled)
    if key not in _MODELS:
        _MODELS[key] = load_model(ROBOTS / ROBOT_FILES[name], compiler=True if compiled else False)
    return _MODELS[key]


def states(n: int, k: int | None = None):
    """A hypothesis strategy of ``(q, qd, x3)`` with angles in [-pi, pi] and rates in [-5, 5]."""
    shape = (3, n) if k is None else (3, k, n)
    return st.integers(0, 2**32 - 1).map(lambda seed: _draw(np.random.default_rng(seed), shape))


def _draw(rng, shape):
    q = rng.uniform(-np.pi, np.pi, shape[1:])
    return q, rng.uniform(-5, 5, shape[1:]), rng.uniform(-5, 5, shape[1:])


def rel(x, y) -> float:
    x, y = np.asarray(x), np.asarray(y)
    return float(np.abs(x - y).max() / max(np.abs(y).max(), 1e-300))


@pytest.mark.parametrize("name", list(ROBOT_FILES))
def test_the_compiled_model_uses_the_cpython_entry_points(name):
    m = model(name)
    assert m.backend == "c" and m.meta["entry_points"] == "cpython", m.meta.get("entry_point_problem")
    assert model(name, compiled=False).backend == "casadi"


@pytest.mark.parametrize("name", list(ROBOT_FILES))
@SETTINGS
@given(data=st.data())
def test_fast_path_equals_the_casadi_evaluator(name, data):
    fast, slow = model(name), model(name, compiled=False)
    q, qd, x3 = data.draw(states(fast.n))
    assert rel(fast.forward_dynamics(q, qd, x3), slow.forward_dynamics(q, qd, x3)) <= 1e-15
    assert rel(fast.mass_matrix(q), slow.mass_matrix(q)) <= 1e-15
    assert rel(fast.bias(q, qd), slow.bias(q, qd)) <= 1e-15
    assert rel(fast.inverse_dynamics(q, qd, x3), slow.inverse_dynamics(q, qd, x3)) <= 1e-15
    x = np.concatenate([q, qd])
    assert rel(fast.state_derivative(x, x3), slow.state_derivative(x, x3)) <= 1e-15


@pytest.mark.parametrize("name", list(ROBOT_FILES))
@settings(SETTINGS, max_examples=5)
@given(data=st.data())
def test_a_batch_equals_single_calls(name, data):
    m = model(name)
    Q, QD, X3 = data.draw(states(m.n, k=40))
    single = {
        "fd": np.array([m.forward_dynamics(*s) for s in zip(Q, QD, X3)]),
        "M": np.array([m.mass_matrix(s) for s in Q]),
        "F": np.array([m.bias(*s) for s in zip(Q, QD)]),
        "id": np.array([m.inverse_dynamics(*s) for s in zip(Q, QD, X3)]),
    }
    np.testing.assert_array_equal(m.forward_dynamics_many(Q, QD, X3), single["fd"])
    np.testing.assert_array_equal(m.mass_matrices(Q), single["M"])
    np.testing.assert_array_equal(m.biases(Q, QD), single["F"])
    np.testing.assert_array_equal(m.inverse_dynamics_many(Q, QD, X3), single["id"])
    # and the fallback's batch path gives its own single results too
    slow = model(name, compiled=False)
    np.testing.assert_array_equal(slow.mass_matrices(Q[:3]), np.array([slow.mass_matrix(s) for s in Q[:3]]))


def test_inverse_dynamics_is_m_qdd_plus_f_and_inverts_forward_dynamics():
    m = model("arm7")
    rng = np.random.default_rng(4)
    q, qd, qdd = rng.uniform(-2, 2, (3, m.n))
    tau = m.inverse_dynamics(q, qd, qdd)
    assert rel(tau, m.mass_matrix(q) @ qdd + m.bias(q, qd)) < 1e-13
    assert rel(m.forward_dynamics(q, qd, tau), qdd) < 1e-10
    assert rel(tau, m.phi_d(q, qd, qdd) @ m.a) < 1e-13


@pytest.mark.parametrize("compiled", [True, False], ids=["cpython", "casadi"])
def test_out_arrays_are_written_and_returned(compiled):
    m = model("pendulum", compiled)
    n, rng = m.n, np.random.default_rng(5)
    q, qd, tau = rng.normal(size=(3, n))
    Q, QD, TAU = rng.normal(size=(3, 7, n))
    cases = [
        (lambda o: m.forward_dynamics(q, qd, tau, out=o), (n,)),
        (lambda o: m.mass_matrix(q, out=o), (n, n)),
        (lambda o: m.bias(q, qd, out=o), (n,)),
        (lambda o: m.inverse_dynamics(q, qd, tau, out=o), (n,)),
        (lambda o: m.coriolis_matrix(q, qd, out=o), (n, n)),
        (lambda o: m.phi_d(q, qd, tau, out=o), (n, m.n_base)),
        (lambda o: m.forward_dynamics_many(Q, QD, TAU, out=o), (7, n)),
        (lambda o: m.mass_matrices(Q, out=o), (7, n, n)),
        (lambda o: m.biases(Q, QD, out=o), (7, n)),
        (lambda o: m.inverse_dynamics_many(Q, QD, TAU, out=o), (7, n)),
    ]
    for call, shape in cases:
        out = np.full(shape, np.nan)
        got = call(out)
        assert got is out
        np.testing.assert_array_equal(out, call(None))
        assert not np.isnan(out).any()


def test_out_may_alias_an_input():
    m = model("pendulum")
    q = np.array([0.1, 1.4, 1.6, 0.05])
    expected = m.forward_dynamics(q, q, q)
    x = q.copy()
    assert m.forward_dynamics(x, x, x, out=x) is x
    np.testing.assert_array_equal(x, expected)


@pytest.mark.parametrize("way", ["cpython", "ctypes", "casadi"])
def test_bad_shapes_raise_value_error_naming_the_argument(way):
    m = model("pendulum")
    ev = {"cpython": m._ev, "ctypes": ctypes_evaluator(m.folder / m.meta["library"], m._specs),
          "casadi": casadi_evaluator(m._casadi_fn, m._specs)}[way]
    q = np.zeros(4)
    with pytest.raises(ValueError, match=r"^forward_dynamics: q must have shape \(4,\) \(one state\) or \(K, 4\).*got \(3,\)"):
        ev.fd(q[:3], q, q, m.a)
    with pytest.raises(ValueError, match=r"^mass_matrix: a must have shape \(\d+,\); got \(2,\)"):
        ev.M(q, m.a[:2])
    with pytest.raises(ValueError, match=r"^bias: qd must have shape .* like q, which holds one state; got \(2, 4\)"):
        ev.F(q, np.zeros((2, 4)), m.a)
    with pytest.raises(ValueError, match=r"^inverse_dynamics: qdd must have shape .*\(3, 4\) like q; got \(2, 4\)"):
        ev.id(np.zeros((3, 4)), np.zeros((3, 4)), np.zeros((2, 4)), m.a)
    with pytest.raises(ValueError, match=r"^mass_matrix: out must be a writeable C-contiguous float64 array of shape \(4, 4\)"):
        ev.M(q, m.a, np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"^mass_matrix: out must be .* \(4, 4\); got .*float32"):
        ev.M(q, m.a, np.zeros((4, 4), dtype=np.float32))
    with pytest.raises(TypeError, match=r"^forward_dynamics: tau must be an array of real numbers"):
        ev.fd(q, q, ["a", "b", "c", "d"], m.a)
    # lists and integer arrays are converted; the public method names the argument the same way
    np.testing.assert_array_equal(ev.M([0, 0, 0, 0], m.a), m.mass_matrix(q))
    with pytest.raises(ValueError, match=r"^forward_dynamics: qd must have shape"):
        m.forward_dynamics(q, q[:2], q)


def test_the_ctypes_entry_points_give_the_same_numbers():
    m = model("puma")
    ev = ctypes_evaluator(m.folder / m.meta["library"], m._specs)
    rng = np.random.default_rng(6)
    Q, QD, T = rng.uniform(-3, 3, (3, 20, m.n))
    np.testing.assert_array_equal(ev.fd(Q, QD, T, m.a), m.forward_dynamics_many(Q, QD, T))
    np.testing.assert_array_equal(ev.M(Q[0], m.a), m.mass_matrix(Q[0]))
    np.testing.assert_array_equal(ev.C(Q[1], QD[1], m.a), m.coriolis_matrix(Q[1], QD[1]))


def _robot(tmp_path):
    path = tmp_path / "two_r.toml"
    text = (ROBOTS / "scara_pendulum.toml").read_text()
    path.write_text(text.replace('name = "scara_pendulum"', 'name = "stale_fallback"'))
    return path


def test_a_model_cached_without_a_compiler_is_rebuilt_once_one_appears(tmp_path, monkeypatch):
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    path = _robot(tmp_path)
    empty = tmp_path / "no-compiler-here"
    empty.mkdir()
    with monkeypatch.context() as mp:  # hide every compiler: no $CC, nothing on PATH
        mp.delenv("CC", raising=False)
        mp.setenv("PATH", str(empty))
        before = load_model(path)
    assert before.backend == "casadi" and before.meta["built_without_compiler"] is True
    assert before.meta["fallback_reason"] == "no C compiler found"
    after = load_model(path)  # the compiler is visible again
    assert after.key == before.key
    assert after.meta["cache_hit"] is False, "the CasADi-evaluator entry was reused although a compiler is available"
    assert "compiler" in after.meta["cache_miss_reason"]
    assert after.backend == "c" and after.meta["entry_points"] == "cpython" and not after.meta["built_without_compiler"]
    q = np.array([0.1, 1.4, 1.6, 0.05])
    assert rel(after.forward_dynamics(q, q, q), before.forward_dynamics(q, q, q)) <= 1e-15
    again = load_model(path)
    assert again.meta["cache_hit"] is True and again.backend == "c"


def test_an_explicit_casadi_request_is_not_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    path = _robot(tmp_path)
    load_model(path, compiler=False)
    m = load_model(path, compiler=False)
    assert m.meta["cache_hit"] is True and m.backend == "casadi" and m.meta["built_without_compiler"] is False


def test_without_python_headers_the_library_is_called_through_ctypes(tmp_path, monkeypatch):
    import xval.symbolic.compiler

    ref = model("pendulum")  # before the patches: the shared model must not be built without headers
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(xval.symbolic.compiler, "python_includes", lambda: ["-I" + os.fspath(tmp_path / "none")])
    m = load_model(_robot(tmp_path))
    assert m.backend == "c" and m.meta["entry_points"] == "ctypes"
    assert "Python.h" in m.meta["entry_point_problem"]
    q = np.array([0.1, 1.4, 1.6, 0.05])
    np.testing.assert_array_equal(m.forward_dynamics(q, q, q), ref.forward_dynamics(q, q, q))
    with pytest.raises(ValueError, match=r"^mass_matrix: q must have shape"):
        m.mass_matrix(q[:2])

