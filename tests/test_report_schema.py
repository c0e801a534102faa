"""The typed report: JSON round trip, schema-1 files, declared metric directions, the baseline rules, the page renderer."""

from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import typing
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from xval.harness import report_schema as rs
from xval.harness import report_setup
from xval.harness.baseline import compare_to_baseline, load_baseline
from xval.harness.page import to_html
from xval.harness.report_codec import hints
from xval.symbolic.errors import DescriptionError

#: A schema-1 report: the baseline committed before schema 2, kept as a fixture.
BASELINE = Path(__file__).resolve().parent / "data" / "baseline_schema1.json"


def _report(**engine_figures) -> rs.Report:
    """A small hand-made report: a reference and one engine ``e1`` in one scenario ``s``."""
    scen = rs.ScenarioMetrics(
        status="ok", wall_s=0.01, steps=100,
        trajectory=rs.TrajectoryErrors(max_abs_error_rad=1e-3, q_max=[1e-3, 5e-4], first_exceed_s=engine_figures.get("first_exceed_s", 0.4)),
        energy=rs.EnergyBalance(balance_residual_max_J=1e-4, drift_max_J=2e-3, n_intervals=100),
        model_energy=rs.ModelEnergy(engine_energy=True, max_abs_J=1e-15),
        lockstep_gap_rad=engine_figures.get("lockstep_gap_rad", 1e-14),
        final_error_from_op_rad=2e-7, duration_s=1.0, stabilized=True,
    )
    ref = rs.ScenarioMetrics(status="ok", energy=rs.EnergyBalance(balance_residual_max_J=1e-16), convergence_rad=1e-13, cvodes_gap_rad=1e-11)
    setting = rs.Setting(value=0.001, default=0.002, why="the scenario's step")
    return rs.Report(
        xval_version="0.0-test",
        robot=rs.Robot("arm", "robots/arm.toml", "ab" * 32, "cd" * 32, n=2, base_parameters=[rs.BaseParameter("P1", "m1*l1**2", 0.5)], n_base=1, n_base_inertial=1),
        controller=None,
        config=rs.Config(dt_s=0.01, substeps=8, engine_timestep_s=0.00125, scenarios={"s": rs.ScenarioConfig("a test", 1.0, [0.1, 0.0, 0.0, 0.0], "lq", "stabilize", 1.0)}, simulators=["reference", "e1"]),
        engines={
            "reference": rs.SimulatorEntry(scenarios={"s": ref}, verdict=rs.Verdict(True, "agrees")),
            "e1": rs.SimulatorEntry(settings={"timestep": setting}, integrator="euler", timestep_s=0.00125, wall_s=0.01, scenarios={"s": scen}, verdict=rs.Verdict(True, "agrees")),
        },
        paper_check=[rs.PaperRelation("r1", "P1", "m1*l1**2", "m1*l1**2", True, "")],
        agrees=True,
        versions={"python": "3"},
        environment=rs.Environment("host", "os", 1.0),
        timings_s={"total": 1.0},
    )


def test_round_trip_equals():
    r = _report()
    back = rs.Report.from_json(r.to_json())
    assert back == r
    assert json.loads(r.to_json())["schema_version"] == 2


def test_committed_schema_1_baseline_reads():
    raw = json.loads(BASELINE.read_text())
    assert raw["schema_version"] == 1  # the committed file is kept as it is
    b = load_baseline(BASELINE)
    assert set(b.engines) == set(raw["engines"])
    # per-scenario figures are read unchanged
    for sim, e in raw["engines"].items():
        for scen, m in e["scenarios"].items():
            assert b.engines[sim].scenarios[scen].lockstep_gap_rad == m.get("lockstep_gap_rad")
            assert b.engines[sim].scenarios[scen].energy.balance_residual_max_J == m["energy"]["balance_residual_max_J"]
    assert b.environment.host == raw["generated"]["host"]
    assert "mujoco_integrator" in raw["config"] and b.config.integrators == {}  # schema 1's one-engine field is dropped
    assert b.tolerances.stabilize_final_error_rad == raw["tolerances"]["lq_final_error_rad"]
    assert b.static_check is not None and set(b.static_check.engines) == set(raw["static_check"]["engines"])
    # the worst figure over scenarios equals the schema-1 aggregate it replaces
    for sim in ("mujoco", "dart", "bullet"):
        assert b.engines[sim].max_abs_error_rad == raw["engines"][sim]["trajectory"]["max_abs_error_rad"]
        assert b.engines[sim].lockstep_gap_rad == raw["engines"][sim]["lockstep_gap_rad"]
    assert compare_to_baseline(b, b) == []
    assert rs.Report.from_json(b.to_json()) == b


def test_bad_reports_name_the_field(tmp_path):
    with pytest.raises(DescriptionError, match="schema_version"):
        rs.Report.from_json(json.dumps({"engines": {}}), "x.json")
    with pytest.raises(DescriptionError, match="newer"):
        rs.Report.from_json(json.dumps({"schema_version": 99}), "x.json")
    bad = json.loads(_report().to_json())
    bad["engines"]["e1"]["scenarios"]["s"]["lockstep_gap_rad"] = "small"
    with pytest.raises(DescriptionError, match=r"engines\.e1\.scenarios\.s\.lockstep_gap_rad"):
        rs.Report.from_json(json.dumps(bad), "x.json")
    del bad["robot"]
    with pytest.raises(DescriptionError, match="robot"):
        rs.Report.from_json(json.dumps(bad), "x.json")


def _schema_classes() -> list[type]:
    return [c for _, c in inspect.getmembers(rs, inspect.isclass) if dataclasses.is_dataclass(c) and c.__module__ in (rs.__name__, report_setup.__name__) and c is not rs.Metric]


def _mentions_number(tp) -> bool:
    if tp in (int, float, bool):
        return True
    return any(_mentions_number(a) for a in typing.get_args(tp))


def test_every_figure_declares_its_role():
    """Each numeric field is a metric with a direction, volatile, or declared descriptive: none is left to a name."""
    undeclared = []
    for cls in _schema_classes():
        for f in dataclasses.fields(cls):
            if not _mentions_number(hints(cls)[f.name]):
                continue
            roles = [k for k in ("metric", "volatile", "info") if k in f.metadata]
            if len(roles) != 1:
                undeclared.append(f"{cls.__name__}.{f.name}")
            elif "metric" in f.metadata:
                assert f.metadata["metric"].direction in ("lower", "higher", "equal"), f"{cls.__name__}.{f.name}"
    assert undeclared == []
    # the timing fields are the volatile ones, each declared once
    volatile = sorted(f"{c.__name__}.{f.name}" for c in _schema_classes() for f in dataclasses.fields(c) if f.metadata.get("volatile"))
    assert volatile == sorted(["Report.environment", "Report.timings_s", "ScenarioMetrics.cvodes_wall_s", "ScenarioMetrics.wall_s",
                               "SimulatorEntry.model_path", "SimulatorEntry.wall_s", "StaticCheck.time_s", "StaticEngine.time_s"])


def test_higher_is_better_regression_is_caught():
    base = _report(first_exceed_s=0.4)
    # tolerance: relative 1, absolute 1e-10: a higher-is-better figure regresses below 0.4 / 2 - 1e-10 = 0.2
    worse = _report(first_exceed_s=0.1)
    regs = compare_to_baseline(worse, base)
    assert [r.path for r in regs] == ["engines.e1.scenarios.s.trajectory.first_exceed_s"]
    assert compare_to_baseline(_report(first_exceed_s=0.3), base) == []
    assert compare_to_baseline(_report(first_exceed_s=0.9), base) == []  # later is better
    flag = copy.deepcopy(base)
    flag.paper_check[0].agrees = False
    assert [r.path for r in compare_to_baseline(flag, base)] == ["paper_check[0].agrees"]
    assert compare_to_baseline(base, flag) == []  # false to true is an improvement


def test_lower_is_better_regression_is_caught():
    base = _report(lockstep_gap_rad=1e-14)
    # limit: 1e-14 * 2 + 1e-10 ~ 1.0002e-10
    assert [r.path for r in compare_to_baseline(_report(lockstep_gap_rad=1e-6), base)] == ["engines.e1.scenarios.s.lockstep_gap_rad"]
    assert compare_to_baseline(_report(lockstep_gap_rad=9e-11), base) == []
    worse = copy.deepcopy(base)
    worse.engines["e1"].scenarios["s"].trajectory.q_max[1] = 5e-3  # was 5e-4: 10x
    assert [r.path for r in compare_to_baseline(worse, base)] == ["engines.e1.scenarios.s.trajectory.q_max[1]"]


def test_must_equal_status_and_volatile():
    base = _report()
    changed = copy.deepcopy(base)
    changed.robot.n_base = 2
    assert [r.path for r in compare_to_baseline(changed, base)] == ["robot.n_base"]
    failed = copy.deepcopy(base)
    failed.engines["e1"].status = "failed"
    assert [r.path for r in compare_to_baseline(failed, base)] == ["engines.e1.status"]
    slow = copy.deepcopy(base)
    slow.engines["e1"].wall_s = 1e6
    slow.engines["e1"].scenarios["s"].wall_s = 1e6
    slow.timings_s = {"total": 1e6}
    slow.environment.host = "elsewhere"
    assert compare_to_baseline(slow, base) == []
    assert slow.comparable() == base.comparable()


finite = st.one_of(st.none(), st.floats(allow_nan=False, allow_infinity=False))


@settings(max_examples=50, deadline=None)
@given(st.builds(rs.EnergyBalance, balance_residual_max_J=finite, balance_residual_cumulative_J=finite, drift_max_J=finite, work_total_J=finite, H0_J=finite, n_intervals=st.one_of(st.none(), st.integers(0, 10**9))),
       st.lists(finite, max_size=6), st.one_of(st.none(), st.booleans()))
def test_round_trip_property(energy, q_max, stabilized):
    r = _report()
    m = r.engines["e1"].scenarios["s"]
    m.energy, m.trajectory.q_max, m.stabilized = energy, q_max, stabilized
    assert rs.Report.from_json(r.to_json()) == r


def test_renderer_uses_markdown_it():
    page = to_html("t", "| a | b |\n| --- | ---: |\n| `x<y` | 1.5e-04 |\n\n> quoted **note**\n\n* one\n* two\n")
    assert "<table>" in page and "<code>x&lt;y</code>" in page
    assert '<td style="text-align:right">1.5e-04</td>' in page
    assert "<blockquote>" in page and "<strong>note</strong>" in page and "<li>one</li>" in page
    assert '<div class="table-box">' in page  # wide tables scroll inside their own box
