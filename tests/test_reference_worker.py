"""The reference runs made in their worker are the runs made here, bit for bit, whatever happens to the worker."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from xval.harness.bundle import load_bundle
from xval.harness.controller import design_for
from xval.harness.reference_worker import ReferenceRuns, reference_with_checks
from xval.harness.simulate import RunConfig
from xval.symbolic.model import DEFAULT_ROBOT, load_model


@pytest.fixture(scope="module")
def setup(xval_cache_dir):
    model = load_model(DEFAULT_ROBOT)
    bundle = load_bundle(DEFAULT_ROBOT)
    ctrl = design_for(model, bundle.controller)
    scenarios = [bundle.scenario(s).with_duration(0.4) for s in bundle.scenarios]
    return model, ctrl, scenarios, RunConfig(dt=ctrl.dt)


def _same(a, b) -> None:
    (ra, xa), (rb, xb) = a, b
    assert (ra.simulator, ra.scenario, ra.status, ra.reason) == (rb.simulator, rb.scenario, rb.status, rb.reason)
    for k in ("t", "x", "u", "H"):
        np.testing.assert_array_equal(getattr(ra.trajectory, k), getattr(rb.trajectory, k))
    assert ra.n_steps == rb.n_steps
    if ra.trajectory.dissipated is not None or rb.trajectory.dissipated is not None:
        np.testing.assert_array_equal(ra.trajectory.dissipated, rb.trajectory.dissipated)
    assert (xa is None) == (xb is None)
    if xa is not None:
        assert set(xa) == {"convergence_rad", "cvodes_gap_rad", "cvodes_wall_s"}
        assert xa["convergence_rad"] == xb["convergence_rad"] and xa["cvodes_gap_rad"] == xb["cvodes_gap_rad"]


@pytest.mark.parametrize("checks", [True, False])
def test_the_worker_gives_the_runs_made_here(setup, checks):
    model, ctrl, scenarios, cfg = setup
    here = [reference_with_checks(model, ctrl, s, cfg, checks) for s in scenarios]
    refs = ReferenceRuns(model, ctrl, scenarios, cfg, checks)
    try:
        assert refs._job is not None  # really in a worker
        for s, want in zip(scenarios, here):
            got = refs.get(s)
            _same(got, want)
            assert (got[1] is None) == (not checks)
    finally:
        refs.cancel()


def test_without_a_worker_they_are_made_on_demand(setup):
    model, ctrl, scenarios, cfg = setup
    refs = ReferenceRuns(model, ctrl, scenarios, cfg, True, worker=False)
    assert refs._job is None
    for s in scenarios:
        _same(refs.get(s), reference_with_checks(model, ctrl, s, cfg, True))


@pytest.mark.parametrize("after", [0, 1])
def test_a_worker_that_dies_costs_only_time(setup, after):
    model, ctrl, scenarios, cfg = setup
    refs = ReferenceRuns(model, ctrl, scenarios, cfg, True)
    try:
        got = [refs.get(s) for s in scenarios[:after]]
        os.kill(refs._job._proc.pid, signal.SIGKILL)
        got += [refs.get(s) for s in scenarios[after:]]
        assert refs._job is None  # given up on, and stopped
        for s, g in zip(scenarios, got):
            _same(g, reference_with_checks(model, ctrl, s, cfg, True))
    finally:
        refs.cancel()


def test_the_scenarios_come_in_their_order(setup):
    model, ctrl, scenarios, cfg = setup
    assert len(scenarios) >= 2
    refs = ReferenceRuns(model, ctrl, scenarios, cfg, False)
    try:
        with pytest.raises(RuntimeError, match="in the order"):
            refs.get(scenarios[1])
    finally:
        refs.cancel()
