"""Every command on robots other than the SCARA pendulum, with every engine.

Three robots beside the pendulum: the planar 2R known answer (gravity in the
plane of motion), the PUMA 560 (industrial_6r) and an R-P-R chain with a
prismatic joint under tilted gravity.  None has a committed MJCF/URDF, a
[controller] or [scenarios]: their engine models are generated on demand and
they run the default hold / passive / track scenarios with Bryson's weights.

Every engine must be installed here (CI runs them all: a missing engine is a
failure, never a skip).  Runs are short (``--duration 0.5``) and the static
check small (20 states).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from xval.harness.cli import main
from xval.harness.engines.registry import ENGINE_NAMES
from xval.symbolic.model import ROBOTS

NAMES = ("planar_2r", "industrial_6r", "rpr_tilted")
LOCKSTEP_GAP_RAD = 1e-8


def _run(capsys, argv) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return int(exc.value.code or 0), out, err


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """``xval compare`` of each robot, run once per module: name -> (exit code, run folder, stdout)."""
    done: dict[str, tuple[int, Path, str]] = {}

    def get(name: str, capsys) -> tuple[int, Path, str]:
        if name not in done:
            out = tmp_path_factory.mktemp(f"cmp-{name}") / "run"
            code, stdout, err = _run(capsys, ["compare", ROBOTS / f"{name}.toml", "--duration", "0.5", "--static-states", "20", "--out", out])
            assert "Traceback" not in err, err
            done[name] = (code, out, stdout)
        return done[name]

    return get


@pytest.mark.parametrize("name", NAMES)
def test_derive(capsys, name):
    code, out, _ = _run(capsys, ["derive", ROBOTS / f"{name}.toml", "--json"])
    assert code == 0
    d = json.loads(out)
    assert d["robot"] == name and d["n_base"] > 0
    assert d["regressor_rank"] == d["n_base_inertial"]
    assert d["base_model_reproduction"]["max_rel_error"] < 1e-10


@pytest.mark.parametrize("name", NAMES)
def test_check_every_engine_with_its_generated_models(capsys, name):
    code, out, err = _run(capsys, ["check", ROBOTS / f"{name}.toml", "--states", "20", "--json"])
    assert code == 0, out[-2000:] + err
    d = json.loads(out)
    assert set(d["engines"]) == set(ENGINE_NAMES)
    for e, r in d["engines"].items():
        assert r["available"], (e, r)  # every engine runs here: a missing one is a failure
        assert r["ok"], (e, r["verdict"])
        assert "generated" in r["info"]["model_source"], r["info"]["model_source"]
    lin = d["linearization"]
    for e, r in lin["engines"].items():
        assert r["ok"], (e, r["A_rel_to_step"], r["B_rel"])


@pytest.mark.parametrize("name", NAMES)
def test_compare_every_engine_on_the_default_scenarios(capsys, compared, name):
    from xval.harness.report_schema import Report

    code, out, stdout = compared(name, capsys)
    assert code == 0, stdout
    assert "generated from the description into the cache" in stdout
    rep = Report.from_json((out / "report.json").read_text())
    assert rep.agrees
    assert set(rep.config.scenarios) == {"hold", "passive", "track"}
    assert set(rep.engines) == {"reference", *ENGINE_NAMES}
    for sim, e in rep.engines.items():
        assert e.status == "ok", (sim, e.reason)
        for scen, m in e.scenarios.items():
            if m.lockstep_gap_rad is not None:
                assert m.lockstep_gap_rad <= LOCKSTEP_GAP_RAD, (sim, scen, m.lockstep_gap_rad)
        assert e.scenarios["track"].tracking_error_rad < 0.01
    assert rep.controller is not None and "Bryson" in rep.controller.weights_from
    assert len(rep.controller.u_op) == rep.robot.n


@pytest.mark.parametrize("name", NAMES)
def test_report_and_log_of_the_run(capsys, compared, name):
    code, out, _ = compared(name, capsys)
    assert code == 0
    code, stdout, err = _run(capsys, ["report", out])
    assert code == 0, err
    assert (out / "report.html").is_file()
    for scen in ("hold", "passive", "track"):
        code, stdout, err = _run(capsys, ["log", "summary", out / f"{scen}.mcap"])
        assert code == 0, stdout + err


def test_sweep_on_the_puma(capsys, tmp_path):
    out = tmp_path / "sweep"
    code, stdout, err = _run(capsys, ["sweep", ROBOTS / "industrial_6r.toml", "--engines", "mujoco,dart", "--integrators", "euler",
                                      "--substeps", "2,4,8", "--scenario", "hold", "--duration", "0.3", "--jobs", "1", "--out", out])
    assert code == 0, stdout + err
    d = json.loads((out / "sweep.json").read_text())
    assert not d["failed_cells"] and not d["diverged_cells"]


def test_underactuated_pendulum_with_the_default_bundle(capsys, tmp_path):
    """The SCARA pendulum's description without its [controller] and [scenarios]: Bryson's LQ still balances it."""
    from xval.harness.report_schema import Report

    text = (ROBOTS / "scara_pendulum.toml").read_text()
    text = text[: text.index("[paper]")]  # the model only: no paper relations, controller or scenarios
    path = tmp_path / "pendulum_defaults.toml"
    path.write_text(text)
    out = tmp_path / "run"
    code, stdout, err = _run(capsys, ["compare", path, "--static-states", "0", "--no-mcap", "--out", out])
    assert code == 0, stdout + err
    rep = Report.from_json((out / "report.json").read_text())
    assert set(rep.config.scenarios) == {"hold", "passive"}  # joints 3 and 4 unactuated: no track
    for sim, e in rep.engines.items():
        assert e.scenarios["hold"].stabilized is True, (sim, e.scenarios["hold"].final_error_from_op_rad)


def test_one_prismatic_joint_under_sideways_gravity(capsys, tmp_path):
    path = tmp_path / "slider.toml"
    path.write_text(
        'schema = "xval.robot/1"\n[robot]\nname = "slider"\ngravity = [-9.81, 0.0, 0.0]\nop = [0.1, 0.0]\nactuated = [1]\n[parameters]\n'
        '[[joints]]\nname = "s"\ntype = "prismatic"\na = 0.0\nd = 0.0\nalpha = "pi/2"\nfriction = 0.0\n'
        '[[links]]\nname = "carriage"\nmass = 2.0\ncom = [0.0, 0.05, 0.0]\ninertia = [[0.01, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]]\n'
    )
    out = tmp_path / "run"
    code, stdout, err = _run(capsys, ["compare", path, "--duration", "0.5", "--static-states", "20", "--out", out])
    assert code == 0, stdout + err
    code, stdout, err = _run(capsys, ["check", path, "--states", "20"])
    assert code == 0, stdout + err


def test_rotor_about_the_gravity_axis_with_a_full_inertia(capsys, tmp_path):
    """One joint turning about gravity: C qd and G vanish identically, and the inertia has large products.

    Failed before: the static check divided roundoff by an exact zero (C qd "inf" in MuJoCo and Bullet),
    and Bullet's own diagonalization of a full URDF inertia stopped at ~5e-10 relative (the exporter now
    writes the principal axes).
    """
    path = tmp_path / "rotor.toml"
    path.write_text(
        'schema = "xval.robot/1"\n[robot]\nname = "rotor"\ngravity = [0.0, 0.0, -9.81]\nop = [0.0, 0.0]\nactuated = [1]\n[parameters]\n'
        '[[joints]]\nname = "j1"\ntype = "revolute"\na = 0.0\nd = 0.0\nalpha = 0.0\nfriction = 0.0\n'
        '[[links]]\nname = "b1"\nmass = 0.94\ncom = [0.107, -0.140, 0.069]\n'
        "inertia = [[0.0174, 0.00106, -0.00026], [0.00106, 0.0263, -0.00746], [-0.00026, -0.00746, 0.0260]]\n"
    )
    code, stdout, err = _run(capsys, ["check", path, "--states", "20", "--json"])
    assert code == 0, stdout[-3000:] + err
    d = json.loads(stdout)
    for e in ENGINE_NAMES:
        assert d["engines"][e]["ok"], (e, d["engines"][e]["verdict"])
