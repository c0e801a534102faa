"""The Drake adapter against the symbolic model: static terms, lock-step twins, RK3 against the reference, orders.

Robots: the committed SCARA pendulum (its committed URDF), and URDFs exported
into ``tmp_path`` for an RPR arm written here (a prismatic joint, viscous
friction on every joint, products of inertia, gravity off the z axis) and the
PUMA 560 (``industrial_6r``, slow: its derivation takes ~10 s).

The adapter is instantiated directly (``DrakeEngine``), not through the registry.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from engine_helpers import urdf_with_friction
from hypothesis import given, settings
from hypothesis import strategies as st

try:
    import pydrake  # noqa: F401
except ImportError as exc:  # pragma: no cover - depends on the machine
    if os.environ.get("CI") == "true":
        raise
    pytest.skip(f"drake is not installed ({exc}); pip install drake", allow_module_level=True)

from xval.harness.check_reference import states
from xval.harness.engines.base import Engine
from xval.harness.engines.drake import DrakeEngine
from xval.harness.engines.drake_integrators import FIXED_STEP, INTEGRATORS, RK3_ACCURACY
from xval.harness.bundle import load_bundle
from xval.harness.scenarios import Scenario
from xval.harness.lockstep import run_lockstep
from xval.harness.simulate import RunConfig
from xval.harness.reference_runs import run_reference
from xval.harness.convergence import ENERGY_ROUNDOFF_REL, fit_order
from xval.symbolic.description import RobotDescription, load_description
from xval.symbolic.errors import DescriptionError
from xval.harness.errors import UsageError
from xval.symbolic.model import ROBOTS, CompiledModel, load_model

pytestmark = pytest.mark.drake

REPO = Path(__file__).resolve().parents[1]
PENDULUM_URDF = REPO / "urdf" / "scara_pendulum" / "scara_pendulum.urdf"
RTOL_STATIC = 1e-12
N_STATES = 1000
GAP_RAD = 1e-8
DT = 0.0084  # s, the paper's control period
SUBSTEPS = 8

# Revolute, prismatic, revolute; viscous friction on every joint, inertias with
# products, centres of mass off every axis, gravity with an x component.
RPR = """
schema = "xval.robot/1"

[robot]
name = "rpr_arm"
gravity = ["G/2", 0.0, "-G"]
op = [0.2, 0.05, -0.4, 0.0, 0.0, 0.0]
actuated = [1, 2, 3]

[parameters]
G = 9.81

[[joints]]
name = "shoulder"
type = "revolute"
a = 0.0
d = 0.1
alpha = 0.0
friction = 0.03

[[joints]]
name = "slide"
type = "prismatic"
a = 0.25
d = 0.0
alpha = "-pi/2"
friction = 0.4

[[joints]]
name = "wrist"
type = "revolute"
a = 0.0
d = 0.05
alpha = "pi/2"
friction = 0.01

[[links]]
name = "upper"
mass = 2.5
com = [0.1, 0.02, -0.03]
inertia = [[0.03, 0.002, -0.001], [0.002, 0.04, 0.0025], [-0.001, 0.0025, 0.05]]

[[links]]
name = "carriage"
mass = 1.2
com = [-0.02, 0.01, 0.06]
inertia = [[0.008, -0.0005, 0.001], [-0.0005, 0.006, 0.0007], [0.001, 0.0007, 0.009]]

[[links]]
name = "hand"
mass = 0.6
com = [0.03, -0.015, 0.02]
inertia = [[0.002, 0.0001, -0.0002], [0.0001, 0.0025, 0.0003], [-0.0002, 0.0003, 0.003]]
"""


@dataclass(frozen=True)
class Robot:
    """A description, its compiled symbolic model and the URDF the adapter loads."""

    desc: RobotDescription
    model: CompiledModel
    urdf: Path


def _robot(name: str, folder: Path) -> Robot:
    if name == "scara_pendulum":
        path = ROBOTS / "scara_pendulum.toml"
        return Robot(load_description(path), load_model(path), PENDULUM_URDF)
    if name == "rpr_arm":
        path = folder / "rpr_arm.toml"
        path.write_text(RPR)
    else:
        path = ROBOTS / f"{name}.toml"
    desc = load_description(path)
    return Robot(desc, load_model(path), urdf_with_friction(desc, folder / f"{name}.urdf"))


ROBOT_PARAMS = ["scara_pendulum", "rpr_arm", pytest.param("industrial_6r", marks=pytest.mark.slow)]


@pytest.fixture(scope="module")
def robots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Robot]:
    """Robots built on first use (the 6R derivation takes seconds)."""
    folder = tmp_path_factory.mktemp("drake-robots")

    class Lazy(dict):
        def __missing__(self, key: str) -> Robot:
            self[key] = _robot(key, folder)
            return self[key]

    return Lazy()


def _open(robot: Robot, integrator: str | None = None, timestep: float = DT / SUBSTEPS) -> DrakeEngine:
    return DrakeEngine(robot.desc, timestep=timestep, integrator=integrator, model_path=robot.urdf)


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - ref).max() / max(float(np.abs(ref).max()), 1e-300))


# --------------------------------------------------------------------------- static terms


@pytest.mark.parametrize("name", ROBOT_PARAMS)
def test_static_terms_match_the_symbolic_model(robots: dict[str, Robot], name: str) -> None:
    """M, bias, G = -tau_g, T and U at 1000 seeded random states, <= 1e-12 relative."""
    r = robots[name]
    Q, QD = states(r.desc.n, N_STATES, seed=17)
    M_ref, F_ref = r.model.mass_matrices(Q), r.model.biases(Q, QD)
    G_ref, E_ref = r.model.biases(Q, np.zeros_like(QD)), r.model.energies(Q, QD)
    eng = _open(r)
    worst = dict.fromkeys(("M", "bias", "G", "T", "U"), 0.0)
    try:
        for k in range(N_STATES):
            worst["M"] = max(worst["M"], _rel(eng.mass_matrix(Q[k]), M_ref[k]))
            worst["bias"] = max(worst["bias"], _rel(eng.bias(Q[k], QD[k]), F_ref[k]))
            worst["G"] = max(worst["G"], _rel(eng.bias(Q[k], np.zeros(r.desc.n)), G_ref[k]))
            T, U = eng.energy(Q[k], QD[k])
            scale = abs(E_ref[k, 0]) + abs(E_ref[k, 1])  # T + U itself can pass through zero
            worst["T"] = max(worst["T"], abs(T - E_ref[k, 0]) / scale)
            worst["U"] = max(worst["U"], abs(U - E_ref[k, 1]) / scale)
    finally:
        eng.close()
    assert max(worst.values()) <= RTOL_STATIC, worst


@pytest.mark.parametrize("name", ["scara_pendulum", "rpr_arm"])
def test_forward_acceleration_is_the_symbolic_forward_dynamics(robots: dict[str, Robot], name: str) -> None:
    """Drake's generalized-acceleration output port equals M^-1 (tau - F) of the compiled model."""
    r = robots[name]
    rng = np.random.default_rng(3)
    eng = _open(r)
    try:
        worst = 0.0
        for _ in range(200):
            q, qd, tau = rng.uniform(-np.pi, np.pi, r.desc.n), rng.normal(size=r.desc.n), rng.normal(size=r.desc.n)
            worst = max(worst, _rel(eng.forward_acceleration(q, qd, tau), r.model.forward_dynamics(q, qd, tau)))
    finally:
        eng.close()
    assert worst < 1e-10


def test_body_inertials_are_the_description(robots: dict[str, Robot]) -> None:
    r = robots["rpr_arm"]
    eng = _open(r)
    try:
        got = eng.body_inertials()
    finally:
        eng.close()
    assert list(got) == [link.name for link in r.desc.links]
    for i, link in enumerate(r.desc.links):
        assert got[link.name]["mass"] == pytest.approx(r.desc.link_mass(i), rel=1e-14)
        np.testing.assert_allclose(got[link.name]["com"], r.desc.link_com(i), rtol=0, atol=1e-15)
        np.testing.assert_allclose(got[link.name]["inertia"], r.desc.link_inertia(i), rtol=0, atol=1e-14)


# --------------------------------------------------------------------------- lock-step twins

#: Drake integrator -> the lock-step scheme that reproduces it step for step.
TWINS = {
    "rk2": "rk2",
    "semi-explicit-euler": "semi-implicit-euler",
    "implicit-euler": "implicit-euler-half-steps",
    "discrete": "semi-implicit-euler",
}


class _Hold:
    """A 'controller' that commands one fixed generalized force."""

    def __init__(self, tau: np.ndarray) -> None:
        self.tau = np.asarray(tau, float)

    def command(self, x: np.ndarray) -> np.ndarray:
        return self.tau.copy()


def _drive(eng: Engine, x0: np.ndarray, tau: np.ndarray, periods: int, substeps: int) -> np.ndarray:
    """States at every control instant, force held, ``substeps`` engine steps per period; (periods + 1, 2n)."""
    n = eng.n
    eng.apply(tau)
    eng.reset(x0[:n], x0[n:])
    out = [x0.copy()]
    for _ in range(periods):
        eng.step(substeps)
        q, qd = eng.state()
        out.append(np.concatenate([q, qd]))
    return np.array(out)


def _offset_scenario(n: int, held: bool, duration: float = 1.0) -> Scenario:
    off = np.zeros(2 * n)
    off[:n] = np.linspace(0.15, -0.25, n)
    off[n:] = np.linspace(-0.3, 0.2, n)
    return Scenario("offset", "from an offset", duration, off, "lq" if held else "none")


def _lockstep_gap(r: Robot, integrator: str, scheme: str, tau: np.ndarray) -> float:
    held = bool(np.any(tau != 0.0))
    scen = _offset_scenario(r.desc.n, held)
    cfg = RunConfig(dt=DT, substeps=SUBSTEPS)
    twin = run_lockstep(r.model, _Hold(tau) if held else None, scen, cfg, scheme, name=f"lockstep-drake-{integrator}")
    assert twin.status == "ok", twin.reason
    eng = _open(r, integrator)
    try:
        X = _drive(eng, scen.x0(r.model.op), tau, len(twin.trajectory.t) - 1, SUBSTEPS)
    finally:
        eng.close()
    n = r.desc.n
    assert np.ptp(X[:, :n], axis=0).max() > 0.05  # the arm moves: the comparison is not of two resting states
    return float(np.abs(X[:, :n] - twin.trajectory.x[:, :n]).max())


@pytest.mark.parametrize("torque", ["zero", "fixed"])
@pytest.mark.parametrize("integrator", sorted(TWINS))
def test_lockstep_twin_reproduces_each_fixed_step_integrator(robots: dict[str, Robot], integrator: str, torque: str) -> None:
    """1 s from an offset, 8 steps per period: |q_drake - q_twin| <= 1e-8 rad at every control instant."""
    r = robots["scara_pendulum"]
    tau = np.zeros(r.desc.n) if torque == "zero" else np.array([0.3, -0.15, 0.02, -0.01])
    assert _lockstep_gap(r, integrator, TWINS[integrator], tau) <= GAP_RAD


@pytest.mark.parametrize("integrator", ["rk2", "semi-explicit-euler", "implicit-euler"])
def test_lockstep_twins_with_friction_and_a_prismatic_joint(robots: dict[str, Robot], integrator: str) -> None:
    r = robots["rpr_arm"]
    assert _lockstep_gap(r, integrator, TWINS[integrator], np.array([0.5, -2.0, 0.1])) <= GAP_RAD


def test_discrete_plant_with_joint_damping_is_not_semi_implicit_euler(robots: dict[str, Robot]) -> None:
    """SAP treats joint damping implicitly: the semi-implicit twin holds only without damping (documented limit)."""
    r = robots["rpr_arm"]
    assert _lockstep_gap(r, "discrete", "semi-implicit-euler", np.array([0.5, -2.0, 0.1])) > 1e-4


def test_drake_implicit_euler_is_not_one_backward_euler_step(robots: dict[str, Robot]) -> None:
    """Drake propagates two half steps: one backward-Euler step of h per step is far off (the twin choice matters)."""
    r = robots["scara_pendulum"]
    assert _lockstep_gap(r, "implicit-euler", "implicit-euler", np.zeros(r.desc.n)) > 1e-4


def test_rk3_against_the_reference_within_its_accuracy(robots: dict[str, Robot]) -> None:
    """Error-controlled RK3 (no twin) stays within 100 x its target accuracy of DOPRI5 at 1e-12; accuracy recorded."""
    r = robots["scara_pendulum"]
    scen = load_bundle(ROBOTS / "scara_pendulum.toml").scenario("passive")
    ref = run_reference(r.model, None, scen, RunConfig(dt=DT))
    eng = _open(r, "rk3", timestep=DT)
    try:
        X = _drive(eng, scen.x0(r.model.op), np.zeros(r.desc.n), len(ref.trajectory.t) - 1, 1)
        info = eng.info()
    finally:
        eng.close()
    assert info["integrator"] == "rk3"
    assert info["settings"]["accuracy"]["value"] == RK3_ACCURACY
    err = float(np.abs(X[:, :4] - ref.trajectory.x[:, :4]).max())
    assert err <= 100 * RK3_ACCURACY, err
    assert np.ptp(ref.trajectory.x[:, 2]) > 1.0  # the pendulum falls: the run is not trivially at rest


# --------------------------------------------------------------------------- convergence orders

#: Accepted band of the fitted order per Drake integrator, set by hand from each
#: scheme's nominal order: first order (0.7, 1.5), as the sweep has always used
#: for semi-implicit Euler, and second order (1.5, 2.5) for Heun's RK2.
BANDS = {
    "semi-explicit-euler": (0.7, 1.5),
    "implicit-euler": (0.7, 1.5),
    "discrete": (0.7, 1.5),
    "rk2": (1.5, 2.5),
}


@pytest.mark.parametrize("integrator", sorted(BANDS))
def test_fitted_order_of_each_fixed_step_integrator(robots: dict[str, Robot], integrator: str) -> None:
    """Passive energy drift against h over 1..16 steps per period, fitted as the sweep does."""
    r = robots["scara_pendulum"]
    scen = load_bundle(ROBOTS / "scara_pendulum.toml").scenario("passive")
    ref = run_reference(r.model, None, scen, RunConfig(dt=DT))
    H = ref.trajectory.H
    floor = max(float(np.abs(H - H[0]).max()), ENERGY_ROUNDOFF_REL * max(abs(float(H[0])), 1.0))
    periods = len(ref.trajectory.t) - 1
    hs, drift = [], []
    for sub in (1, 2, 4, 8, 16):
        eng = _open(r, integrator, timestep=DT / sub)
        try:
            X = _drive(eng, scen.x0(r.model.op), np.zeros(4), periods, sub)
        finally:
            eng.close()
        E = r.model.energies(X[:, :4], X[:, 4:])[:, 2]
        hs.append(DT / sub)
        drift.append(float(np.abs(E - E[0]).max()))
    fit = fit_order(hs, drift, floor)
    lo, hi = BANDS[integrator]
    assert fit["points"] >= 4, fit
    assert lo <= fit["order"] <= hi, fit


# --------------------------------------------------------------------------- behaviour of the adapter


def test_queries_do_not_disturb_the_simulation(robots: dict[str, Robot]) -> None:
    r = robots["scara_pendulum"]
    x0 = _offset_scenario(4, False).x0(r.model.op)
    tau = np.array([0.1, 0.0, 0.0, 0.0])
    plain = _open(r, "rk2")
    poked = _open(r, "rk2")
    try:
        a = _drive(plain, x0, tau, 10, SUBSTEPS)
        poked.apply(tau)
        poked.reset(x0[:4], x0[4:])
        rng = np.random.default_rng(0)
        b = [x0]
        for _ in range(10):
            q, qd = rng.normal(size=4), rng.normal(size=4)
            poked.mass_matrix(q), poked.bias(q, qd), poked.energy(q, qd), poked.forward_acceleration(q, qd, -tau)
            poked.step(SUBSTEPS)
            b.append(np.concatenate(poked.state()))
    finally:
        plain.close()
        poked.close()
    np.testing.assert_array_equal(a, np.array(b))


@pytest.mark.parametrize("integrator", ["rk2", "discrete"])
def test_acceleration_is_that_of_the_last_steps_start(robots: dict[str, Robot], integrator: str) -> None:
    r = robots["scara_pendulum"]
    eng = _open(r, integrator)
    tau = np.array([0.2, -0.1, 0.0, 0.0])
    try:
        assert eng.acceleration() is None
        eng.apply(tau)
        eng.reset(r.model.op[:4] + 0.1, np.full(4, 0.2))
        eng.step(3)
        q0, qd0 = eng.state()
        eng.step(1)
        got = eng.acceleration()
    finally:
        eng.close()
    assert _rel(got, r.model.forward_dynamics(q0, qd0, tau)) < 1e-9


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=8, max_size=8))
def test_reset_then_state_round_trips(x: list[float]) -> None:
    desc = load_description(ROBOTS / "scara_pendulum.toml")
    eng = DrakeEngine(desc, timestep=1e-3, model_path=PENDULUM_URDF)
    try:
        eng.reset(np.array(x[:4]), np.array(x[4:]))
        q, qd = eng.state()
    finally:
        eng.close()
    np.testing.assert_array_equal(np.concatenate([q, qd]), np.array(x))


@pytest.mark.parametrize("integrator", sorted(INTEGRATORS))
def test_info_lists_every_non_default_setting_with_a_why(robots: dict[str, Robot], integrator: str) -> None:
    r = robots["scara_pendulum"]
    eng = _open(r, integrator)
    try:
        info = eng.info()
    finally:
        eng.close()
    assert info["name"] == "drake" and info["integrator"] == integrator
    assert info["version"].startswith("1.")
    assert info["timestep"] == DT / SUBSTEPS and info["model_path"] == str(r.urdf)
    s = info["settings"]
    for key, v in s.items():
        assert set(v) == {"value", "default", "why"} and v["why"], key
        assert v["value"] != v["default"], key
    assert s["time_step"]["value"] == (DT / SUBSTEPS if integrator == "discrete" else 0.0)
    assert ("fixed_step_mode" in s) == (integrator in FIXED_STEP)
    assert ("integration_scheme" in s) == (integrator not in ("rk3", "discrete"))


def test_unknown_integrator_is_a_usage_error(robots: dict[str, Robot]) -> None:
    with pytest.raises(UsageError, match="rk4"):
        _open(robots["scara_pendulum"], "rk4")


@pytest.mark.parametrize(
    "edit,reason",
    [
        # an inertia breaking the triangle inequality: Drake's own words
        (lambda s: s.replace('izz="0.02"', 'izz="0.5"', 1), "triangle inequality"),
        (lambda s: s.replace('<mass value="2.0"/>', '<mass value="-2.0"/>', 1), "mass > 0"),
        (lambda s: s[: len(s) // 2], "Failed to parse XML"),
    ],
    ids=["inertia", "mass", "xml"],
)
def test_a_model_drake_refuses_is_a_description_error_naming_the_file(tmp_path: Path, edit, reason: str) -> None:
    bad = tmp_path / "refused.urdf"
    bad.write_text(edit(PENDULUM_URDF.read_text()))
    desc = load_description(ROBOTS / "scara_pendulum.toml")
    with pytest.raises(DescriptionError) as err:
        DrakeEngine(desc, timestep=1e-3, model_path=bad)
    assert err.value.file == str(bad)
    assert "Drake cannot load it" in str(err.value) and reason in str(err.value)
    assert "\n" not in str(err.value)  # one line


def test_a_missing_description_joint_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "renamed.urdf"
    bad.write_text(PENDULUM_URDF.read_text().replace('name="theta2"', 'name="elbow"'))
    desc = load_description(ROBOTS / "scara_pendulum.toml")
    with pytest.raises(DescriptionError, match="joint theta2"):
        DrakeEngine(desc, timestep=1e-3, model_path=bad)
