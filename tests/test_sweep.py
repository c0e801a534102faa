"""``xval sweep``: the grid from the registry, fitted orders in their bands, failure isolation, Dask = local pool, CLI usage errors.

Small grids only (passive scenario shortened to 0.5-1 s): the whole file runs
in about a minute on two cores.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import shutil
import tomllib
from dataclasses import asdict, replace

import pytest
from engine_helpers import require_engine
from hypothesis import given
from hypothesis import strategies as st

from xval.harness.engines.registry import ENGINE_NAMES, ENGINES, IntegratorSpec, engine_spec
from xval.harness.sweep import (
    Cell,
    SweepOptions,
    cells,
    fit_order,
    order_band,
    run_cell,
    run_sweep,
)
from xval.harness.sweep_grid import SWEEP_SUBSTEPS, nominal_orders

VOLATILE = {"wall_s", "wall_per_sim_s", "cell_wall_s", "pid", "traceback"}
#: The bands the sweep accepted before the bands were derived from the registry
#: (first-order schemes and RK4, kept exactly), and the second order's nominal
#: +-0.5, the width the first-order band has on its upper side.
BANDS_BY_ORDER = {1: (0.7, 1.5), 2: (1.5, 2.5), 4: (3.0, 5.0)}


def _passive(**kw) -> dict:
    return dict(scenarios=("passive",), duration=0.5, write=False, **kw)


# --------------------------------------------------------------------------- order fit and bands


def test_fit_order_known_slopes():
    h = [1e-3, 2e-3, 4e-3, 8e-3]
    assert fit_order(h, [3 * x**4 for x in h])["order"] == pytest.approx(4.0, abs=1e-9)
    # points under factor x floor are left out of the fit
    f = fit_order(h + [1e-4], [x for x in h] + [1e-15], floor=1e-15, factor=100)
    assert f["points"] == 4 and f["order"] == pytest.approx(1.0, abs=1e-9)
    assert fit_order([1e-3], [1e-3])["order"] is None


@pytest.mark.parametrize("order", sorted(BANDS_BY_ORDER))
def test_band_of_each_nominal_order(order):
    assert order_band(order) == pytest.approx(BANDS_BY_ORDER[order])


@given(st.integers(min_value=1, max_value=12))
def test_band_holds_the_nominal_order_and_catches_half_of_it(order):
    """The band holds the nominal order with room (>= 0.8 wide) and excludes half of it (a lost order is caught)."""
    lo, hi = order_band(order)
    assert order / 2 < lo < order < hi and hi - lo >= 0.8


# --------------------------------------------------------------------------- the grid


def test_grid_is_every_fixed_step_integrator_of_every_registered_engine():
    g = cells(ENGINE_NAMES, (1, 2), ("passive",))
    groups = {c.group for c in g}
    expected = {f"{e.name}-{i.name}" for e in ENGINES for i in e.integrators if i.order is not None}
    assert groups == expected
    assert {engine_spec(c.engine).integrator(c.integrator).order for c in g} <= set(BANDS_BY_ORDER)
    errctl = {f"{e.name}-{i.name}" for e in ENGINES for i in e.integrators if i.order is None}
    assert not groups & errctl  # an error-controlled integrator has no step to sweep
    assert len(g) == 2 * len(expected)


def test_a_new_engine_spec_gets_its_cells():
    template = ENGINES[0]
    fake = replace(template, name="fake", integrators=(IntegratorSpec("adaptive", None, None), IntegratorSpec("leapfrog", "semi-implicit-euler", 2), IntegratorSpec("euler", "semi-implicit-euler", 1)))
    registry = (*ENGINES, fake)
    g = cells(("fake",), (1, 4), ("passive", "lq"), registry=registry)
    assert [c.key for c in g] == ["fake-leapfrog/passive/1", "fake-leapfrog/passive/4", "fake-euler/passive/1", "fake-euler/passive/4",
                                  "fake-leapfrog/lq/1", "fake-leapfrog/lq/4", "fake-euler/lq/1", "fake-euler/lq/4"]
    assert nominal_orders(registry)["fake-leapfrog"] == 2 and "fake-adaptive" not in nominal_orders(registry)
    # --integrators filters by name, engine by engine
    assert [c.key for c in cells(("fake",), (2,), ("passive",), integrators=("leapfrog",), registry=registry)] == ["fake-leapfrog/passive/2"]
    with pytest.raises(KeyError, match="fake"):
        cells(("fake",), (2,), ("passive",))  # not in the real registry


def test_default_grid_stops_where_the_registry_says_and_a_given_grid_runs_as_given():
    slow = replace(ENGINES[0], name="slow", integrators=(IntegratorSpec("heavy", "semi-implicit-euler", 1, sweep_max_substeps=8), IntegratorSpec("light", "semi-implicit-euler", 1)))
    registry = (slow,)
    by = {}
    for c in cells(("slow",), None, ("passive",), registry=registry):
        by.setdefault(c.integrator, []).append(c.substeps)
    assert by == {"heavy": [n for n in SWEEP_SUBSTEPS if n <= 8], "light": list(SWEEP_SUBSTEPS)}
    assert {c.substeps for c in cells(("slow",), (32, 64), ("passive",), registry=registry)} == {32, 64}


# --------------------------------------------------------------------------- fitted orders of every engine


def test_every_engine_fits_its_nominal_order(pendulum_model):
    """All registered engines, passive 0.5 s, 2..16 steps a period: each fitted order within the band of its nominal order."""
    for name in ENGINE_NAMES:
        require_engine(name)
    rep = run_sweep(SweepOptions(jobs=2, substeps=(2, 4, 8, 16), **_passive()))
    assert rep["failed_cells"] == [] and rep["diverged_cells"] == []
    assert rep["orders_fit"]["metric"] == "energy_drift_J"
    expected = {f"{e.name}-{i.name}": i.order for e in ENGINES for i in e.integrators if i.order is not None}
    assert set(rep["orders"]) == set(expected)
    for g, o in rep["orders"].items():
        lo, hi = BANDS_BY_ORDER[expected[g]]
        assert o["points"] >= 2 and lo <= o["order"] <= hi, (g, o)
        assert o["ok"]
    assert rep["ok"]
    for c in rep["cells"]:
        assert c["lockstep_gap_rad"] < 1e-8, c


# --------------------------------------------------------------------------- failures


@pytest.mark.mujoco
def test_failing_cell_recorded_others_finish(pendulum_model, tmp_path):
    require_engine("mujoco")
    bad = asdict(Cell("nosuch-engine", "euler", 2, "passive", duration=1.0))
    opts = SweepOptions(jobs=2, engines=("mujoco",), integrators=("euler",), substeps=(2, 4), extra_cells=[bad], out=tmp_path, **{**_passive(), "write": True})
    rep = run_sweep(opts)
    by = {c["key"]: c for c in rep["cells"]}
    assert by["nosuch-engine-euler/passive/2"]["status"] == "failed"
    assert "nosuch-engine" in by["nosuch-engine-euler/passive/2"]["error"]
    assert rep["failed_cells"] == ["nosuch-engine-euler/passive/2"]
    assert all(c["status"] == "ok" for k, c in by.items() if not k.startswith("nosuch"))
    for name in ("sweep.json", "sweep.csv", "sweep.md", "sweep.html", "error_vs_h.png", "pareto.png"):
        assert (tmp_path / name).is_file()
    # a cell dict that cannot even be built (unknown scenario) is recorded, not raised
    r = run_cell(dict(asdict(Cell("mujoco", "euler", 2, "no-such-scenario")), reference={"t": [], "x": [], "H": []}))
    assert r["status"] == "failed" and "no-such-scenario" in r["error"]


def _segfault(self, *a, **k):
    faulthandler.disable()  # pytest's fault handler would print the engine process's stack
    ctypes.string_at(0)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_crashing_engine_fails_only_its_cells(pendulum_model, monkeypatch, jobs):
    """A segfault in an engine's step is that cell's failure, in the pool and in xval's own process (jobs 1)."""
    crashing, other = ENGINE_NAMES[1], ENGINE_NAMES[0]
    require_engine(crashing)
    require_engine(other)
    monkeypatch.setattr(engine_spec(crashing).adapter_class(), "step", _segfault)
    rep = run_sweep(SweepOptions(jobs=jobs, engines=(other, crashing), integrators=(engine_spec(crashing).integrators[0].name,), substeps=(1, 2), lockstep=False, **_passive()))
    by = {c["key"]: c for c in rep["cells"]}
    assert len(by) == 4
    for c in by.values():
        if c["engine"] == crashing:
            assert c["status"] == "failed" and "SIGSEGV" in c["error"], c
        else:
            assert c["status"] == "ok", c
    assert sorted(rep["failed_cells"]) == sorted(k for k in by if k.startswith(crashing))


# --------------------------------------------------------------------------- the per-process context


def test_the_robot_context_is_per_file_version_and_cleared_by_a_sweep(pendulum_model, tmp_path):
    from xval.harness import sweep_worker
    from xval.symbolic.model import ROBOTS

    robot = tmp_path / "robot.toml"
    shutil.copy(ROBOTS / "scara_pendulum.toml", robot)
    first = sweep_worker.robot_context(robot)
    assert sweep_worker.robot_context(robot) is first
    st_ = robot.stat()
    os.utime(robot, ns=(st_.st_atime_ns, st_.st_mtime_ns + 10**9))  # the file changed: never the stale entry
    assert sweep_worker.robot_context(robot) is not first
    require_engine(ENGINE_NAMES[0])
    run_sweep(SweepOptions(robot=robot, jobs=1, engines=(ENGINE_NAMES[0],), substeps=(2,), lockstep=False, **_passive()))
    assert sweep_worker._load.cache_info().currsize == 0


# --------------------------------------------------------------------------- Monte Carlo samples


def test_monte_carlo_samples_keep_the_bundle_and_perturb_only_inertia(tmp_path):
    """Before: the hand-written TOML writer raised TypeError on the bundle's [scenarios.NAME] tables."""
    from xval.harness.bundle import load_bundle
    from xval.harness.monte_carlo import make_samples
    from xval.symbolic.model import ROBOTS

    src = ROBOTS / "scara_pendulum.toml"
    paths = make_samples(src, 0.05, 2, tmp_path, seed=3)
    nominal = tomllib.loads(src.read_text())
    again = make_samples(src, 0.05, 2, tmp_path / "again", seed=3)
    for p, q in zip(paths, again):
        assert p.read_text() == q.read_text()  # the seed fixes the draw
        b = load_bundle(p)
        assert set(b.scenarios) == set(nominal["scenarios"])
        d = tomllib.loads(p.read_text())
        assert d["joints"] == nominal["joints"] and d["robot"] == nominal["robot"]
        masses = [lk["mass"] for lk in d["links"]]
        assert masses != [lk["mass"] for lk in nominal["links"]]
        assert all(isinstance(m, str) or abs(m / m0 - 1) <= 0.05 for m, m0 in zip(masses, [lk["mass"] for lk in nominal["links"]]) if m0)


# --------------------------------------------------------------------------- Dask


@pytest.mark.mujoco
def test_dask_equals_local_pool(pendulum_model):
    require_engine("mujoco")
    try:
        from dask import distributed
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail("dask[distributed] is missing on CI: pip install -e '.[test]'")
        pytest.skip("dask[distributed] is not installed (pip install 'dask[distributed]')")
    opts = dict(engines=("mujoco",), integrators=("euler", "rk4"), substeps=(2, 4), **_passive())
    local = run_sweep(SweepOptions(jobs=2, **opts))
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        remote = run_sweep(SweepOptions(scheduler=cluster.scheduler_address, **opts))
    assert len(local["cells"]) == len(remote["cells"]) == 4
    for a, b in zip(local["cells"], remote["cells"]):
        assert {k: v for k, v in a.items() if k not in VOLATILE} == {k: v for k, v in b.items() if k not in VOLATILE}
    assert local["orders"] == remote["orders"]


# --------------------------------------------------------------------------- CLI


@pytest.mark.parametrize("bad", ["0,2", "a,b", "2,2", ""])
def test_cli_bad_substeps_exit_2(bad, tmp_path):
    from xval.harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--substeps", bad, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2


@pytest.mark.parametrize("args", [["--integrators", "no-such"], ["--engines", "no-such"], ["--scenario", "no-such"]])
def test_cli_unknown_name_exit_2(args, tmp_path, capsys):
    from xval.harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["sweep", *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "no-such" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_refuses_an_empty_grid(tmp_path, capsys):
    """Engines that have none of the named integrators are left out; when that leaves nothing, exit 2 before any work."""
    from xval.harness.cli import main

    one = ENGINES[0]
    other = next(i.name for e in ENGINES for i in e.integrators if i.order is not None and i.name not in one.integrator_names)
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--engines", one.name, "--integrators", other, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "no cell to run" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_refuses_an_error_controlled_integrator(tmp_path):
    """An integrator with no fixed step cannot be swept: naming it is a usage error."""
    errctl = next(i.name for e in ENGINES for i in e.integrators if i.order is None and not any(j.name == i.name and j.order for f in ENGINES for j in f.integrators))
    from xval.harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--integrators", errctl, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
