"""The energy balance with the work dissipated by joint friction (issue 16, item 2).

Known answers:

* a horizontal rotor (no gravity on its axis) with rotor inertia, viscous and Coulomb friction,
  spun up and let go, has the closed-form rate ``qd(t) = (qd0 + Fs/Fv) exp(-Fv t/J) - Fs/Fv``,
  so the dissipated work is ``J (qd0^2 - qd(t)^2) / 2`` exactly; :func:`dissipated_work` on the
  closed-form samples must give it;
* a pendulum with rotor inertia, viscous, Coulomb friction and an offset, run passive by the
  reference integrator (DOPRI5): its energy drops by the dissipated work, which the test
  integrates independently (its own ODE for ``J qdd = -m g c cos q - f(qd)`` with ``W_d`` as an
  extra state, by SciPy's DOP853), to 1e-6 relative; without the friction term the balance
  misses by the whole dissipated work (the test can fail).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from xval.harness.defaults import COULOMB_EPS
from xval.harness.metrics import energy_balance, energy_series
from xval.harness.metrics_dissipation import JointFriction, dissipated_work, interval_integrals
from xval.harness.results import Trajectory
from xval.harness.scenarios import Scenario
from xval.harness.simulate import RunConfig
from xval.harness.reference_runs import run_reference
from xval.symbolic.model import load_model

# One revolute joint about z, gravity along -y (in the joint's plane): a pendulum.
M, C, IZZ, IA, N = 1.2, 0.25, 0.004, 2.0e-5, 15.0
FV, FS, FO, G = 0.02, 0.05, 0.01, 9.81
J = IZZ + M * C**2 + N**2 * IA   # inertia about the joint axis, rotor reflected
PENDULUM = f"""schema = "xval.robot/1"
[robot]
name = "friction_pendulum"
gravity = [0.0, -{G}, 0.0]
op = [0.0, 0.0]
actuated = [1]
[parameters]
[[joints]]
name = "j1"
type = "revolute"
a = 0.0
d = 0.0
alpha = 0.0
rotor_inertia = {IA}
gear_ratio = {N}
viscous = {FV}
coulomb = {FS}
coulomb_offset = {FO}
[[links]]
name = "l1"
mass = {M}
com = [{C}, 0.0, 0.0]
inertia = [[0.001, 0.0, 0.0], [0.0, 0.003, 0.0], [0.0, 0.0, {IZZ}]]
"""


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    path = tmp_path_factory.mktemp("pend") / "friction_pendulum.toml"
    path.write_text(PENDULUM)
    return load_model(path)


def _grid(T: float, dt: float) -> np.ndarray:
    return np.arange(int(round(T / dt)) + 1) * dt


def test_friction_of_model_reads_the_base_parameters(pendulum):
    fr = JointFriction.of_model(pendulum)
    assert fr.viscous == pytest.approx([FV], rel=1e-15)
    assert fr.coulomb == pytest.approx([FS], rel=1e-15)
    assert fr.offset == pytest.approx([FO], rel=1e-15)


def test_dissipated_work_of_a_spinning_rotor_has_the_closed_form():
    qd0, T, dt = 3.0, 1.5, 0.01
    t = _grid(T, dt)
    a, b = FV / J, FS / FV
    qd = (qd0 + b) * np.exp(-a * t) - b
    assert qd[-1] > 0.5   # still turning: sign(qd) = +1 throughout
    q = (qd0 + b) / a * (1 - np.exp(-a * t)) - b * t
    fr = JointFriction(np.array([FV]), np.array([FS]), np.array([0.0]))
    Wd = dissipated_work(t, q[:, None], qd[:, None], fr)
    expected = J * (qd0**2 - qd**2) / 2   # all the kinetic energy lost went into friction
    assert np.cumsum(Wd)[-1] == pytest.approx(expected[-1], rel=1e-8)
    assert np.max(np.abs(np.cumsum(Wd) - expected[1:])) < 1e-8 * expected[-1]


def test_coulomb_integral_is_the_total_variation_across_a_reversal():
    # q = sin(w t) over one interval holding a turning point: int |qd| dt = 2 sin(w t*) - q0 - q1 (exact for the cubic)
    w, h = 2.0, 0.01
    t = np.array([math.pi / (2 * w) - 0.4 * h, math.pi / (2 * w) + 0.6 * h])
    q, qd = np.sin(w * t)[:, None], (w * np.cos(w * t))[:, None]
    I = interval_integrals(t, q, qd)
    tv = 2 * 1.0 - q[0, 0] - q[1, 0]
    # the cubic's peak is off by O(h^4 w^4 / 384), ~4e-10 here
    assert I[0, 1, 0] == pytest.approx(tv, abs=2e-9)
    assert I[0, 1, 0] > abs(q[1, 0] - q[0, 0]) * 2   # not the net displacement
    assert I[0, 2, 0] == pytest.approx(q[1, 0] - q[0, 0], rel=1e-15)


def _independent_passive(q0: float, T: float, t_eval: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pendulum with its friction integrated by the test's own ODE: (E(t), W_d(t)) at t_eval."""
    def f(t, y):
        q, qd, _ = y
        fric = FV * qd + FS * math.tanh(qd / COULOMB_EPS) + FO
        return [qd, (-M * G * C * math.cos(q) - fric) / J, qd * fric]

    sol = solve_ivp(f, (0.0, T), [q0, 0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=t_eval)
    q, qd, W = sol.y
    E = 0.5 * J * qd**2 + M * G * C * np.sin(q)   # U = m G y_com, y_com = c sin q
    return E, W


def _passive_run(model, q0: float, T: float, dt: float) -> Trajectory:
    sc = Scenario("passive", "released from rest", T, np.array([q0, 0.0]), "none", "conserve-energy")
    res = run_reference(model, None, sc, RunConfig(dt=dt))
    assert res.status == "ok", res.reason
    return res.trajectory


def test_passive_pendulum_energy_drops_by_the_dissipated_work(pendulum):
    q0, T, dt = 1.0, 2.0, 0.01
    traj = _passive_run(pendulum, q0, T, dt)
    E_ind, W_ind = _independent_passive(q0, T, traj.t)
    # the run itself agrees with the independent ODE (same model, same regularised law)
    assert np.max(np.abs(traj.H - traj.H[0] - (E_ind - E_ind[0]))) < 1e-8 * abs(E_ind[-1] - E_ind[0])
    drop = traj.H[0] - traj.H[-1]
    assert drop > 0.1 * abs(traj.H[0] - min(traj.H))   # friction took out a sizeable share
    s = energy_series(traj, JointFriction.of_model(pendulum, COULOMB_EPS))
    assert s.dissipated_total[-1] == pytest.approx(W_ind[-1], rel=1e-6)
    assert np.max(np.abs(s.dissipated_total - W_ind)) < 1e-6 * W_ind[-1]
    # E(t) + W_d(t) is constant: the drift is the integrator's error, not the friction's work
    assert np.max(np.abs(s.drift)) < 1e-6 * drop
    eb = energy_balance(traj, JointFriction.of_model(pendulum, COULOMB_EPS))
    assert eb["dissipated_total_J"] == pytest.approx(W_ind[-1], rel=1e-6)
    assert eb["drift_max_J"] > 0.5 * drop  # |H - H0| itself is not conserved...
    assert abs(eb["balance_residual_cumulative_J"]) < 1e-6 * drop


def test_without_the_friction_term_the_balance_misses_by_the_dissipated_work(pendulum):
    q0, T, dt = 1.0, 2.0, 0.01
    traj = _passive_run(pendulum, q0, T, dt)
    plain = energy_series(traj)
    with_fr = energy_series(traj, JointFriction.of_model(pendulum, COULOMB_EPS))
    assert np.all(plain.dissipated == 0)
    assert plain.drift[-1] == pytest.approx(-with_fr.dissipated_total[-1], rel=1e-6)
    assert abs(plain.drift[-1]) > 1e4 * np.max(np.abs(with_fr.drift))


def test_sign_law_and_regularised_law_differ_only_near_rest():
    # a run that never comes near qd = 0: the two laws dissipate the same to ~eps^2
    t = _grid(1.0, 0.01)
    qd = 2.0 + np.sin(3 * t)
    q = 2.0 * t - np.cos(3 * t) / 3
    exact = JointFriction(np.zeros(1), np.array([FS]), np.zeros(1))
    reg = JointFriction(np.zeros(1), np.array([FS]), np.zeros(1), COULOMB_EPS)
    a, b = dissipated_work(t, q[:, None], qd[:, None], exact), dissipated_work(t, q[:, None], qd[:, None], reg)
    assert np.sum(a) == pytest.approx(FS * (q[-1] - q[0]), rel=1e-12)
    assert np.max(np.abs(a - b)) < 1e-12
    # creeping at qd = eps: tanh(1) of the exact law's work
    qd_c = np.full_like(t, COULOMB_EPS)
    q_c = COULOMB_EPS * t
    c = dissipated_work(t, q_c[:, None], qd_c[:, None], reg)
    assert np.sum(c) == pytest.approx(FS * COULOMB_EPS * math.tanh(1.0) * t[-1], rel=1e-9)


# --------------------------------------------------------------------------- W_d integrated beside the reference


def _independent_interval_work(traj: Trajectory, dt: float) -> np.ndarray:
    """Per interval, from each reference sample: the test's own ODE (DOP853, 1e-13) with W_d as a state, J."""
    def f(t, y):
        q, qd, _ = y
        fric = FV * qd + FS * math.tanh(qd / COULOMB_EPS) + FO
        return [qd, (-M * G * C * math.cos(q) - fric) / J, qd * fric]

    return np.array([solve_ivp(f, (0.0, dt), [*traj.x[k], 0.0], method="DOP853", rtol=1e-13, atol=1e-16).y[2, -1]
                     for k in range(len(traj.t) - 1)])


@pytest.fixture(scope="module")
def passive_pendulum(pendulum):
    from xval.harness.reference_dissipation import reference_dissipation
    from xval.harness.reference_runs import REF_ATOL, REF_RTOL

    dt = 0.01
    traj = _passive_run(pendulum, 1.0, 2.0, dt)
    return traj, dt, reference_dissipation(pendulum, traj, dt, rtol=REF_RTOL, atol=REF_ATOL)


def test_integrated_dissipated_work_matches_an_independent_ode_on_every_interval(passive_pendulum):
    from xval.harness.metrics_dissipation import coulomb_reversals

    traj, dt, d = passive_pendulum
    W_ind = _independent_interval_work(traj, dt)
    fr = JointFriction(np.array([FV]), np.array([FS]), np.array([FO]), COULOMB_EPS)
    rev = coulomb_reversals(traj.qd, fr)
    assert rev.sum() >= 2 and W_ind.max() > 0.01            # it swings: qd changes sign, friction takes out work
    assert d.work[0] == 0.0 and d.work.shape == traj.t.shape
    # measured 1e-15 J; the samples' cubic misses by 9.5e-8 J across a reversal (5e-10 J elsewhere)
    assert np.max(np.abs(d.work[1:] - W_ind)) < 1e-12
    assert np.max(np.abs(dissipated_work(traj.t, traj.q, traj.qd, fr) - W_ind)[rev]) > 1e-9
    # the same right-hand side as the reference: each re-integrated interval ends on the next sample (measured 2.8e-13)
    assert d.state_gap < 1e-10


def test_a_different_coulomb_law_shows_as_a_state_gap(pendulum, passive_pendulum):
    """Integrated with the exact sign law instead of the reference's tanh, the intervals miss the samples (2.2e-5)."""
    from xval.harness.reference_dissipation import reference_dissipation
    from xval.harness.reference_runs import REF_ATOL, REF_RTOL

    traj, dt, _ = passive_pendulum
    d = reference_dissipation(pendulum, traj, dt, rtol=REF_RTOL, atol=REF_ATOL, friction=JointFriction.of_model(pendulum))
    assert d.state_gap > 1e-7


def test_with_the_integrated_work_every_interval_closes_reversals_included(passive_pendulum):
    import dataclasses

    traj, dt, d = passive_pendulum
    fr = JointFriction(np.array([FV]), np.array([FS]), np.array([FO]), COULOMB_EPS)
    on_samples = energy_series(traj if traj.dissipated is None else dataclasses.replace(traj, dissipated=None), fr)
    integrated = energy_series(dataclasses.replace(traj, dissipated=d.work), fr)
    assert np.max(np.abs(integrated.residual)) < 1e-12           # measured 6e-14 J (H ~ 2.5 J)
    assert np.max(np.abs(on_samples.residual)) > 1e-8            # 9.5e-8 J at a reversal
    # passive: everything lost went into friction, a known answer from H alone
    assert integrated.dissipated_total[-1] == pytest.approx(traj.H[0] - traj.H[-1], rel=1e-11)
    # friction=None still means no dissipation, whatever the trajectory carries
    assert not np.any(energy_series(dataclasses.replace(traj, dissipated=d.work)).dissipated)


def test_a_model_without_friction_integrates_nothing(tmp_path):
    from xval.harness.reference_dissipation import reference_dissipation, reference_rhs, reference_friction
    from xval.harness.reference_runs import REF_ATOL, REF_RTOL

    text = PENDULUM.replace(f"viscous = {FV}", "viscous = 0.0").replace(f"coulomb = {FS}\n", "coulomb = 0.0\n")
    text = text.replace(f"coulomb_offset = {FO}", "coulomb_offset = 0.0").replace('"friction_pendulum"', '"bare_pendulum"')
    path = tmp_path / "bare_pendulum.toml"
    path.write_text(text)
    model = load_model(path)
    assert not reference_friction(model).any
    assert reference_rhs(model, reference_friction(model)) == model.state_derivative
    traj = _passive_run(model, 1.0, 0.2, 0.01)
    assert reference_dissipation(model, traj, 0.01, rtol=REF_RTOL, atol=REF_ATOL) is None
    assert traj.dissipated is None


def test_a_non_finite_sample_spoils_only_its_intervals(pendulum, passive_pendulum):
    import dataclasses

    from xval.harness.reference_dissipation import reference_dissipation
    from xval.harness.reference_runs import REF_ATOL, REF_RTOL

    traj, dt, d = passive_pendulum
    x = traj.x.copy()
    x[50] = np.nan
    w = reference_dissipation(pendulum, dataclasses.replace(traj, x=x), dt, rtol=REF_RTOL, atol=REF_ATOL).work
    bad = np.isnan(w)
    assert list(np.nonzero(bad)[0]) == [50, 51]
    assert np.array_equal(w[~bad], d.work[~bad])   # every interval restarts from its own sample


def test_an_interrupt_in_the_right_hand_side_is_raised_not_swallowed(pendulum, passive_pendulum):
    from xval.harness.reference_dissipation import reference_dissipation
    from xval.harness.reference_runs import REF_ATOL, REF_RTOL

    class Interrupted:
        n = pendulum.n
        calls = 0

        def state_derivative(self, x, tau):
            self.calls += 1
            if self.calls > 100:
                raise KeyboardInterrupt
            return pendulum.state_derivative(x, tau)

    traj, dt, _ = passive_pendulum
    model = Interrupted()
    with pytest.raises(KeyboardInterrupt):
        reference_dissipation(model, traj, dt, rtol=REF_RTOL, atol=REF_ATOL, friction=JointFriction.of_model(pendulum, COULOMB_EPS))
    assert model.calls <= 101   # stopped at once, not called on until DOPRI5's step budget is spent


@pytest.mark.parametrize("kinds", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1)])
def test_friction_power_is_the_rate_times_the_friction_force(kinds):
    rng = np.random.default_rng(3)
    fv, fs, fo = (k * rng.uniform(0.01, 0.1, 3) for k in kinds)
    for eps in (None, COULOMB_EPS):
        power = JointFriction(fv, fs, fo, eps).power_fn()
        for qd in (rng.normal(size=3), np.array([2e-4, -5e-4, 0.0])):
            law = np.sign(qd) if eps is None else np.tanh(qd / eps)
            assert power(qd) == pytest.approx(float(np.sum(qd * (fv * qd + fs * law + fo))), rel=1e-14, abs=1e-18)


def test_a_reference_run_out_of_time_skips_the_dissipated_work(pendulum):
    # W_d is integrated after the run, over its samples: after a timeout it would double the spent budget
    from xval.harness.simulate import timed_out

    sc = Scenario("passive", "released from rest", 200.0, np.array([1.0, 0.0]), "none", "conserve-energy")
    cut = run_reference(pendulum, None, sc, RunConfig(dt=0.01, timeout_s=0.05))
    assert timed_out(cut.status, cut.reason), (cut.status, cut.reason)
    assert 1 < len(cut.trajectory.t) < 20001 and cut.trajectory.dissipated is None
    whole = run_reference(pendulum, None, sc.with_duration(0.2), RunConfig(dt=0.01))
    assert not timed_out(whole.status, whole.reason) and whole.trajectory.dissipated is not None
    assert not timed_out("failed", "ValueError: timeout of something else")
