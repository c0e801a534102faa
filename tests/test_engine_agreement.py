"""MuJoCo, DART and Bullet agree on M(q), bias(q, qd) and T + U, and hold the description's inertials."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from engine_helpers import capture_fds, pendulum, require_engine
from xval.harness.engines import ENGINES, Engine, open_engine

pytestmark = [pytest.mark.mujoco, pytest.mark.dart, pytest.mark.bullet]
RTOL = 1e-10
N_STATES = 50


@pytest.fixture(scope="module")
def engines() -> Iterator[dict[str, Engine]]:
    for name in ENGINES:
        require_engine(name)
    desc = pendulum()
    with capture_fds():
        opened = {name: open_engine(name, desc, timestep=1e-3) for name in ENGINES}
    yield opened
    for e in opened.values():
        e.close()


def _states(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(20240613)
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n)) for _ in range(N_STATES)]


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - ref).max() / max(np.abs(ref).max(), 1e-300))


@pytest.mark.parametrize("other", ["dart", "bullet"])
def test_mass_matrix_bias_and_energy_agree(engines: dict[str, Engine], other: str) -> None:
    ref, e = engines["mujoco"], engines[other]
    worst = {"M": 0.0, "bias": 0.0, "H": 0.0}
    for q, qd in _states(ref.n):
        worst["M"] = max(worst["M"], _rel(e.mass_matrix(q), ref.mass_matrix(q)))
        worst["bias"] = max(worst["bias"], _rel(e.bias(q, qd), ref.bias(q, qd)))
        T, U = e.energy(q, qd)
        T0, U0 = ref.energy(q, qd)
        # Relative to the energy scale T + |U|: T + U itself can pass through zero.
        worst["H"] = max(worst["H"], abs((T + U) - (T0 + U0)) / (T0 + abs(U0)))
    assert max(worst.values()) < RTOL, f"{other} vs mujoco: {worst}"


def test_mass_matrix_is_symmetric_positive_definite(engines: dict[str, Engine]) -> None:
    for q, _ in _states(4)[:10]:
        for e in engines.values():
            M = e.mass_matrix(q)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15)
            assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("engine", ENGINES)
def test_body_inertials_match_description(engines: dict[str, Engine], engine: str) -> None:
    desc = pendulum()
    got = engines[engine].body_inertials()
    assert list(got) == [link.name for link in desc.links]
    for i, link in enumerate(desc.links):
        b = got[link.name]
        scale = max(float(np.abs(desc.link_inertia(i)).max()), 1e-300)
        assert b["mass"] == pytest.approx(desc.link_mass(i), rel=1e-14, abs=0.0), link.name
        np.testing.assert_allclose(b["com"], desc.link_com(i), rtol=0, atol=1e-15, err_msg=link.name)
        np.testing.assert_allclose(b["inertia"], desc.link_inertia(i), rtol=0, atol=1e-12 * scale, err_msg=link.name)


def test_potential_energy_is_m_g_z(engines: dict[str, Engine]) -> None:
    """U = -sum m g . p_com with zero at the world origin, in every engine (upright pendulum)."""
    desc = pendulum()
    q = desc.op[: desc.n]
    # Upright (List 2): links 1, 2 at their COM heights, the rod's COM l/2 above the joint.
    g = 9.81
    expected = g * (desc.link_mass(0) * 0.02 + desc.link_mass(1) * 0.01 + desc.link_mass(3) * 0.25)
    for e in engines.values():
        T, U = e.energy(q, np.zeros(desc.n))
        assert T == 0.0
        assert U == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("engine", [pytest.param("mujoco", marks=pytest.mark.mujoco), pytest.param("dart", marks=pytest.mark.dart)])
def test_forward_acceleration_matches_the_symbolic_model(engine, pendulum_model):
    """The engine's own forward dynamics equals M^-1 (tau - F) of the compiled model."""
    require_engine(engine)
    from xval.harness.engines import open_engine

    eng = open_engine(engine, pendulum(), timestep=0.001)
    rng = np.random.default_rng(5)
    try:
        worst = 0.0
        for _ in range(20):
            q, qd, tau = rng.uniform(-3, 3, 4), rng.normal(size=4), rng.normal(size=4) * 0.1
            a_e = eng.forward_acceleration(q, qd, tau)
            a_s = pendulum_model.forward_dynamics(q, qd, tau)
            worst = max(worst, float(np.abs(a_e - a_s).max() / np.abs(a_s).max()))
        assert worst < 1e-9
    finally:
        eng.close()
