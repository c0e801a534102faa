"""The Foxglove layout next to every MCAP log, and the MCAP header's profile.

The structure checks follow the layout files the Foxglove app exports and imports
(``configById`` of ``<type>!<id>`` panels, a ``layout`` split tree of
``first``/``second``/``direction``/``splitPercentage``, Tab panels holding split
trees of their own); panel settings are checked against the official SDK's typed
layout classes (:mod:`foxglove.layouts`), and every message path is parsed with the
app's message-path grammar (topic ``/id/id…``, ids ``[a-zA-Z0-9_-]+``; then
``.name`` or ``.name[index]`` parts) and resolved in the written file.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import foxglove.layouts as fl
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from xval.harness import mcap_log
from xval.harness.foxglove_layout import LAYOUT_SUFFIX, layout_for, layout_path
from xval.harness.results import RunResult, Trajectory
from xval.symbolic.description import load_description

REPO = Path(__file__).resolve().parents[1]
DESCRIPTION = REPO / "symbolic" / "robots" / "scara_pendulum.toml"
PANEL_ID = re.compile(r"^(3D|Plot|Tab)![A-Za-z0-9]+$")
#: A message path as the app parses it: topic, then ``.name`` / ``.name[int]`` parts.
PATH = re.compile(r"^(?P<topic>(?:/[a-zA-Z0-9_-]+)+)(?P<rest>(?:\.[a-zA-Z0-9_-]+(?:\[-?\d+\])?)+)$")
PART = re.compile(r"\.(?P<name>[a-zA-Z0-9_-]+)(?:\[(?P<index>-?\d+)\])?")


@pytest.fixture(scope="module")
def desc():
    return load_description(DESCRIPTION)


def _trajectory(desc, t: np.ndarray, phase: float, *, energy: bool = False) -> Trajectory:
    w = np.array([1.0, 2.0, 3.0, 5.0])
    q = desc.op[:4] + 0.2 * np.sin(np.outer(t, w) + phase)
    qd = 0.2 * w * np.cos(np.outer(t, w) + phase)
    u = np.column_stack([np.sin(3 * t), np.cos(2 * t), 0 * t, 0 * t])
    tr = Trajectory(t=t, x=np.hstack([q, qd]), u=u, H=0.5 * (qd**2).sum(1) + np.cos(q[:, 3]))
    if energy:
        tr.engine_energy = np.column_stack([0.5 * (qd**2).sum(1), np.cos(q[:, 3])])
    return tr


def _runs(desc) -> list[RunResult]:
    t = np.arange(81) * 0.01
    return [
        RunResult("reference", "lq", "ok", trajectory=_trajectory(desc, t, 0.0)),
        RunResult("mujoco", "lq", "ok", trajectory=_trajectory(desc, t, 0.01, energy=True)),
        RunResult("dart", "lq", "diverged", reason="|q| > 1e3", trajectory=_trajectory(desc, t[:41], 0.02), diverged_at=0.4),
        RunResult("lockstep-mujoco", "lq", "ok", trajectory=_trajectory(desc, t, 0.03)),
        RunResult("bullet", "lq", "unavailable", reason="pybullet is not installed"),
    ]


@pytest.fixture(scope="module")
def logged(tmp_path_factory, desc) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("layout") / "lq.mcap"
    mcap_log.write_scenario_mcap(path, "lq", _runs(desc), desc, layout=True)
    return path, json.loads(layout_path(path).read_text())


def _channels(path: Path) -> dict[str, tuple[str, dict]]:
    """{topic: (schema name, JSON schema)} of the file."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic: (summary.schemas[c.schema_id].name, json.loads(summary.schemas[c.schema_id].data))
            for c in summary.channels.values()}


def _first_messages(path: Path) -> dict[str, dict]:
    out: dict[str, dict] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            out.setdefault(ch.topic, json.loads(m.data))
    return out


def _leaves(tree) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert set(tree) <= {"first", "second", "direction", "splitPercentage"}, tree
    assert tree["direction"] in ("row", "column")
    assert 0 < tree["splitPercentage"] < 100
    return _leaves(tree["first"]) + _leaves(tree["second"])


def _panels(layout: dict) -> list[str]:
    """Every panel id the layout shows, through the root tree and every Tab's trees."""
    out = []
    todo = _leaves(layout["layout"])
    while todo:
        pid = todo.pop(0)
        out.append(pid)
        if pid.startswith("Tab!"):
            for tab in layout["configById"][pid]["tabs"]:
                assert set(tab) == {"title", "layout"} and tab["title"]
                todo += _leaves(tab["layout"])
    return out


def _plot_paths(layout: dict) -> list[str]:
    return [p["value"] for pid, c in layout["configById"].items() if pid.startswith("Plot!") for p in c["paths"]]


def _sdk_keys(model) -> set[str]:
    return set(model._to_dict())


def test_the_layout_lies_next_to_its_log(logged):
    path, _ = logged
    assert layout_path(path) == path.with_name("lq" + LAYOUT_SUFFIX)
    assert layout_path(path).is_file()


def test_the_layout_has_the_structure_the_app_imports(logged):
    _, layout = logged
    assert set(layout) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    assert all(PANEL_ID.match(pid) for pid in layout["configById"]), list(layout["configById"])
    shown = _panels(layout)
    assert len(shown) == len(set(shown)), "a panel is shown twice"
    assert set(shown) == set(layout["configById"]), "every configured panel is shown, every shown one configured"
    for pid, cfg in layout["configById"].items():
        if pid.startswith("Tab!"):
            assert 0 <= cfg["activeTabIdx"] < len(cfg["tabs"])


def test_panel_settings_are_the_apps_own(logged):
    _, layout = logged
    title = {"foxglovePanelTitle"}
    plot, series, three_d = _sdk_keys(fl.PlotConfig()), _sdk_keys(fl.PlotSeries(value="")), _sdk_keys(fl.ThreeDeeConfig())
    for pid, cfg in layout["configById"].items():
        assert isinstance(cfg.get("foxglovePanelTitle"), str) and cfg["foxglovePanelTitle"]
        if pid.startswith("Plot!"):
            assert set(cfg) <= plot | title, set(cfg) - plot
            assert cfg["paths"]
            for p in cfg["paths"]:
                assert set(p) <= series, set(p) - series
                assert p["enabled"] is True and re.fullmatch(r"#[0-9a-f]{6}", p["color"])
        elif pid.startswith("3D!"):
            assert set(cfg) <= three_d | title, set(cfg) - three_d


def test_the_3d_panel_shows_every_simulators_scene_in_world(logged):
    path, layout = logged
    (cfg,) = [c for pid, c in layout["configById"].items() if pid.startswith("3D!")]
    assert cfg["followTf"] == "world"
    scenes = {t for t, (schema, _) in _channels(path).items() if schema == "foxglove.SceneUpdate"}
    assert scenes == {"/reference/scene", "/mujoco/scene", "/dart/scene", "/lockstep-mujoco/scene"}
    assert {t for t, s in cfg["topics"].items() if s.get("visible")} == scenes


def _resolve(path_text: str, channels: dict, first: dict) -> object:
    m = PATH.match(path_text)
    assert m, f"{path_text} does not parse as a message path"
    topic = m["topic"]
    assert topic in channels, f"{path_text}: no channel {topic}"
    schema, value = channels[topic][1], first[topic]
    for part in PART.finditer(m["rest"]):
        schema = schema["properties"][part["name"]]
        value = value[part["name"]]
        if part["index"] is not None:
            schema = schema["items"]
            value = value[int(part["index"])]
    return value


def test_every_message_path_resolves_to_a_number_in_the_log(logged):
    path, layout = logged
    channels, first = _channels(path), _first_messages(path)
    paths = _plot_paths(layout)
    assert paths
    for p in paths:
        v = _resolve(p, channels, first)
        assert isinstance(v, float) and not isinstance(v, bool), (p, v)


def test_joint_angle_plots_show_each_joint_of_every_simulator(logged):
    path, layout = logged
    first = _first_messages(path)
    sims = [t.split("/")[1] for t in _channels(path) if t.endswith("/joint_states")]
    assert sorted(sims) == ["dart", "lockstep-mujoco", "mujoco", "reference"]
    plots = {c["foxglovePanelTitle"]: {p["value"] for p in c["paths"]} for pid, c in layout["configById"].items()
             if pid.startswith("Plot!")}
    names = [j["name"] for j in first["/reference/joint_states"]["joints"]]
    for j, name in enumerate(names):
        (paths,) = [v for title, v in plots.items() if title.startswith(f"{name} ")]
        assert paths == {f"/{s}/joint_states.joints[{j}].position" for s in sims}


def test_energy_residual_and_error_plots_cover_every_simulator_with_the_topic(logged):
    path, layout = logged
    channels = _channels(path)
    paths = set(_plot_paths(layout))
    for t, (schema, _) in channels.items():
        if schema == "xval.Energy":
            assert f"{t}.residual" in paths
        if schema == "xval.Error":
            assert f"{t}.q_norm" in paths
    assert any(s == "xval.Error" for s, _ in channels.values())


def test_a_layout_names_only_the_simulators_in_its_log(tmp_path, desc):
    runs = [r for r in _runs(desc) if r.simulator in ("reference", "mujoco")]
    path = mcap_log.write_scenario_mcap(tmp_path / "passive.mcap", "passive", runs, desc, layout=True)
    text = layout_path(path).read_text()
    layout = json.loads(text)
    assert {p.split("/")[1] for p in _plot_paths(layout)} == {"reference", "mujoco"}
    assert "dart" not in text and "lockstep" not in text and "bullet" not in text


def test_the_mcap_header_names_a_custom_profile(logged):
    path, _ = logged
    with open(path, "rb") as f:
        header = make_reader(f).get_header()
    # the MCAP specification: a custom profile takes the "x-" prefix; none of the well-known ones applies
    assert header.profile.startswith("x-") and header.profile not in ("ros1", "ros2")
    assert header.profile == "x-xval"


_SIM = st.from_regex(r"[a-z][a-z0-9-]{0,8}", fullmatch=True).filter(lambda s: s != "world")
_KINDS = {"joint_states": "foxglove.JointStates", "tf": "foxglove.FrameTransforms", "scene": "foxglove.SceneUpdate",
          "energy": "xval.Energy", "error": "xval.Error", "controller": "xval.Controller"}


@settings(max_examples=60, deadline=None)
@given(sims=st.dictionaries(_SIM, st.sets(st.sampled_from(sorted(_KINDS))), min_size=1, max_size=6),
       n=st.integers(1, 7))
def test_any_log_gets_a_complete_layout_of_its_own_topics(sims, n):
    topics = {f"/{s}/{k}": _KINDS[k] for s, ks in sims.items() for k in sorted(ks)}
    layout = layout_for(topics, [f"q{j + 1}" for j in range(n)], next(iter(sims)), reach_m=0.7)
    shown = _panels(layout)
    assert set(shown) == set(layout["configById"]) and len(shown) == len(set(shown))
    for p in _plot_paths(layout):
        m = PATH.match(p)
        assert m and m["topic"] in topics, p
    (cfg,) = [c for pid, c in layout["configById"].items() if pid.startswith("3D!")]
    assert set(cfg["topics"]) == {t for t in topics if t.endswith("/scene")}
    joint_plots = [c for c in layout["configById"].values() if "joint_states" in json.dumps(c.get("paths", []))]
    assert len(joint_plots) == (n if any("joint_states" in ks for ks in sims.values()) else 0)


def test_compare_writes_a_layout_next_to_every_log(tmp_path):
    from xval.harness.compare import CompareOptions, run_compare

    out = tmp_path / "run"
    run_compare(CompareOptions(out=out, simulators=("reference",), scenarios=("lq", "passive"), duration=0.1,
                               static_states=0, render=False))
    logs = sorted(out.glob("*.mcap"))
    assert [p.stem for p in logs] == ["lq", "passive"]
    for log in logs:
        layout = json.loads(layout_path(log).read_text())
        channels, first = _channels(log), _first_messages(log)
        assert _plot_paths(layout)
        for p in _plot_paths(layout):
            _resolve(p, channels, first)


@pytest.mark.parametrize("kept", [("reference", "mujoco", "dart", "lockstep-mujoco", "bullet"), ("mujoco", "dart"), ("bullet",)])
def test_the_layout_from_the_log_is_the_one_read_back_from_its_file(tmp_path, desc, kept):
    """The writers make the layout from the log in memory; reading the written file gives the same one."""
    from xval.harness.foxglove_layout import layout_from_mcap, layout_of_log
    from xval.harness.mcap_write import scenario_log

    runs = [r for r in _runs(desc) if r.simulator in kept]
    path = mcap_log.write_scenario_mcap(tmp_path / "lq.mcap", "lq", runs, desc, layout=True)
    log = scenario_log("lq", runs, desc)
    from_file = layout_from_mcap(path)
    assert layout_of_log(log.channels, log.header, log.messages) == from_file
    assert json.loads(layout_path(path).read_text()) == from_file
    tf = [t for t, _ in log.channels if t.endswith("/tf")]
    if tf:  # the 3-D view is framed by the first tf message's reach: the log's own message is the one read
        first = "/reference/tf" if "/reference/tf" in tf else tf[0]
        k = next(i for i, m in enumerate(log.messages) if m[1] == first)
        msg = json.loads(log.messages[k][2])
        for tr in msg["transforms"]:
            tr["translation"] = {a: 3.0 * v for a, v in tr["translation"].items()}
        moved = list(log.messages)
        moved[k] = (moved[k][0], first, json.dumps(msg).encode())
        assert layout_of_log(log.channels, log.header, moved) != from_file
