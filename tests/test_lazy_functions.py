"""What a cold build leaves out until it is used: the linearization (A, B) and trimesh."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from xval.symbolic.model import load_model
from xval.symbolic.read_options import ReadOptions, read_options, set_read_options

MODELS = Path(__file__).resolve().parent / "data" / "models"


@pytest.fixture()
def two_r(private_two_r):
    """A private cache and the 2R description (conftest)."""
    return private_two_r


def _numeric_jacobians(model, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the compiled state derivative at the operating point (x and actuated tau)."""
    n, x0 = model.n, model.op.copy()
    tau0 = model.bias(x0[:n], x0[n:])  # the holding torque: qdd = 0 at op
    A = np.zeros((2 * n, 2 * n))
    for k in range(2 * n):
        e = np.zeros(2 * n)
        e[k] = h
        A[:, k] = (model.state_derivative(x0 + e, tau0) - model.state_derivative(x0 - e, tau0)) / (2 * h)
    B = np.zeros((2 * n, len(model.actuated)))
    for c, j in enumerate(model.actuated):
        e = np.zeros(n)
        e[j] = h
        B[:, c] = (model.state_derivative(x0, tau0 + e) - model.state_derivative(x0, tau0 - e)) / (2 * h)
    return A, B


def test_linearization_is_not_compiled_and_is_built_on_first_use(two_r):
    model = load_model(two_r)
    assert model.backend == "c"
    names = {f["name"] for f in model.meta["functions"]}
    assert not names & {"A", "B"}  # neither generated, nor compiled, nor serialized
    assert not list(model.folder.glob("A.*")) and not list(model.folder.glob("B.*"))
    assert "linearization_build" not in model.meta["timings_s"]
    A, B = model.linearization()
    assert model.meta["timings_s"]["linearization_build"] > 0
    assert A.shape == (4, 4) and B.shape == (4, 2)
    An, Bn = _numeric_jacobians(model)
    np.testing.assert_allclose(A, An, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(B, Bn, rtol=1e-6, atol=1e-6)
    # the structure of eq. (6): dq'/dq = 0, dq'/dqd = I, dq'/dtau = 0
    np.testing.assert_array_equal(A[:2, :2], 0.0)
    np.testing.assert_array_equal(A[:2, 2:], np.eye(2))
    np.testing.assert_array_equal(B[:2], 0.0)


def test_linearization_follows_the_parameters_and_the_warm_load(two_r):
    cold = load_model(two_r)
    warm = load_model(two_r)
    assert warm.meta["cache_hit"] is True
    for got, want in zip(warm.linearization(), cold.linearization()):
        np.testing.assert_array_equal(got, want)
    # not a uniform scaling: that leaves M^-1 dF/dx as it is
    heavier = cold.with_parameters(cold.a * np.linspace(1.2, 1.8, cold.n_base))
    A1, _ = heavier.linearization()
    An, _ = _numeric_jacobians(heavier)
    np.testing.assert_allclose(A1, An, rtol=1e-6, atol=1e-6)
    assert not np.allclose(A1, cold.linearization()[0])
    with pytest.raises(ValueError, match="linearization: a must have shape"):
        cold.linearization(np.ones(cold.n_base + 1))


def test_linearization_without_a_compiler_is_the_same(two_r):
    compiled = load_model(two_r)
    fallback = load_model(two_r, compiler=False)
    assert fallback.backend == "casadi"
    for got, want in zip(fallback.linearization(), compiled.linearization()):
        np.testing.assert_array_equal(got, want)


def test_reading_a_urdf_does_not_import_trimesh():
    code = (
        "import sys\n"
        "from xval.symbolic.urdf_reader import read_urdf\n"
        f"src = read_urdf({str(MODELS / 'arm3.urdf')!r})\n"
        "assert len(src.joints) >= 3, src.joints\n"
        "assert 'trimesh' not in sys.modules, sorted(m for m in sys.modules if 'trimesh' in m)\n"
        "import trimesh, yourdfpy.urdf\n"
        "assert isinstance(trimesh.Trimesh, type) and hasattr(trimesh.Trimesh, 'vertices')\n"
        "assert yourdfpy.urdf.trimesh.Scene is trimesh.Scene  # yourdfpy reaches the real package when it needs it\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_the_read_options_are_part_of_the_key(tmp_path, monkeypatch):
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    saved = read_options()
    try:
        set_read_options(ReadOptions(floating_base=False))
        fixed = load_model(MODELS / "arm3.urdf")
        set_read_options(ReadOptions(floating_base=True))
        free = load_model(MODELS / "arm3.urdf")
    finally:
        set_read_options(saved)
    assert free.key != fixed.key
    assert free.meta["cache_hit"] is False
    assert free.n == fixed.n + 6


def test_deferred_functions_compile_on_first_use_with_the_same_numbers(tmp_path, monkeypatch):
    import xval.symbolic.codegen as codegen

    robot = Path(__file__).resolve().parents[1] / "symbolic" / "robots" / "arm7.toml"
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "whole"))
    whole = load_model(robot)
    assert whole.meta["deferred"] == []  # a 7-DOF arm compiles everything at once
    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "split"))
    monkeypatch.setattr(codegen, "DEFER_ABOVE", 0)
    split = load_model(robot)
    assert set(split.meta["deferred"]) == {"fd", "xdot", "C", "phi_d"}
    assert "deferred_build" not in split.meta["timings_s"]
    rng = np.random.default_rng(5)
    q, qd, qdd = rng.normal(size=(3, whole.n))
    np.testing.assert_array_equal(split.mass_matrix(q), whole.mass_matrix(q))
    assert "deferred_build" not in split.meta["timings_s"]  # M is in the first library
    np.testing.assert_array_equal(split.forward_dynamics(q, qd, qdd), whole.forward_dynamics(q, qd, qdd))
    assert split.meta["deferred_backend"] == "c" and split.meta["deferred_cache_hit"] is False
    x = np.concatenate([q, qd])
    np.testing.assert_array_equal(split.state_derivative(x, qdd), whole.state_derivative(x, qdd))
    np.testing.assert_array_equal(split.coriolis_matrix(q, qd), whole.coriolis_matrix(q, qd))
    np.testing.assert_array_equal(split.phi_d(q, qd, qdd), whole.phi_d(q, qd, qdd))
    again = load_model(robot)  # a warm load finds the second library in the cache
    np.testing.assert_array_equal(again.forward_dynamics(q, qd, qdd), whole.forward_dynamics(q, qd, qdd))
    assert again.meta["deferred_cache_hit"] is True
