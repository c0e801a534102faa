"""``xval sweep``: fitted orders, failure isolation, Dask = local pool, CLI usage errors.

Small grids only (MuJoCo, passive scenario shortened to 1 s): the whole file
runs in well under a minute on two cores.
"""

from __future__ import annotations

import os

from dataclasses import asdict

import pytest

from engine_helpers import require_engine
from harness.sweep import Cell, SweepOptions, cells, fit_order, run_cell, run_sweep

#: Declared tolerances on the fitted orders of this small grid.
EULER_ORDER = (0.9, 1.1)
RK4_ORDER = (3.5, 4.5)
SMALL = dict(engines=("mujoco",), integrators=("euler", "rk4"), substeps=(1, 2, 4, 8), scenarios=("passive",), duration=1.0, write=False)
VOLATILE = {"wall_s", "wall_per_sim_s", "cell_wall_s", "pid", "traceback"}


def test_fit_order_known_slopes():
    h = [1e-3, 2e-3, 4e-3, 8e-3]
    assert fit_order(h, [3 * x**4 for x in h])["order"] == pytest.approx(4.0, abs=1e-9)
    # points under factor x floor are left out of the fit
    f = fit_order(h + [1e-4], [x for x in h] + [1e-15], floor=1e-15, factor=100)
    assert f["points"] == 4 and f["order"] == pytest.approx(1.0, abs=1e-9)
    assert fit_order([1e-3], [1e-3])["order"] is None


def test_cells_grid_order():
    g = cells(("mujoco", "dart"), (1, 2), ("passive",), integrators=("rk4",))
    assert [c.key for c in g] == ["mujoco-rk4/passive/1", "mujoco-rk4/passive/2", "dart-euler/passive/1", "dart-euler/passive/2"]


@pytest.mark.mujoco
def test_orders_euler_and_rk4(pendulum_model):
    require_engine("mujoco")
    rep = run_sweep(SweepOptions(jobs=1, **SMALL))
    assert rep["failed_cells"] == []
    o = rep["orders"]
    assert EULER_ORDER[0] <= o["mujoco-euler"]["order"] <= EULER_ORDER[1], o["mujoco-euler"]
    assert RK4_ORDER[0] <= o["mujoco-rk4"]["order"] <= RK4_ORDER[1], o["mujoco-rk4"]
    assert o["mujoco-rk4"]["points"] >= 3
    assert rep["ok"]
    for c in rep["cells"]:
        assert c["lockstep_gap_rad"] < 1e-8, c


@pytest.mark.mujoco
def test_failing_cell_recorded_others_finish(pendulum_model, tmp_path):
    require_engine("mujoco")
    bad = asdict(Cell("nosuch-engine", "euler", 2, "passive", duration=1.0))
    rep = run_sweep(SweepOptions(jobs=2, extra_cells=[bad], out=tmp_path, **{**SMALL, "write": True, "substeps": (2, 4)}))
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


@pytest.mark.mujoco
def test_dask_equals_local_pool(pendulum_model):
    require_engine("mujoco")
    try:
        import dask.distributed as distributed
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail("dask[distributed] is missing on CI: pip install -e '.[test]'")
        pytest.skip("dask[distributed] is not installed (pip install 'dask[distributed]')")
    opts = dict(SMALL, substeps=(2, 4))
    local = run_sweep(SweepOptions(jobs=2, **opts))
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        remote = run_sweep(SweepOptions(scheduler=cluster.scheduler_address, **opts))
    assert len(local["cells"]) == len(remote["cells"]) == 4
    for a, b in zip(local["cells"], remote["cells"]):
        assert {k: v for k, v in a.items() if k not in VOLATILE} == {k: v for k, v in b.items() if k not in VOLATILE}
    assert local["orders"] == remote["orders"]


@pytest.mark.parametrize("bad", ["0,2", "a,b", "2,2", ""])
def test_cli_bad_substeps_exit_2(bad, tmp_path):
    from harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--substeps", bad, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
