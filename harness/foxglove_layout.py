"""The Foxglove layout written next to every MCAP log, so that the log opens ready to look at.

``<run>/<scenario>.mcap`` gets ``<run>/<scenario>.foxglove-layout.json``, made from
that file's own channels (so it names exactly the simulators the log holds).  Import
it in Foxglove with *Layouts → Import from file*; it has

* a **3D** panel: display frame ``world``, every ``/<sim>/scene`` topic on (each
  simulator's arm is moved by its ``/<sim>/tf`` tree), frame axes hidden;
* a **Tab** panel with three tabs of **Plot** panels:
  *Joint angles* (the paper's Figure 4: one plot per joint, ``joints[j].position`` of
  every simulator), *Energy* (``residual`` = ΔH − W + W_d and ``drift``, J) and *Error*
  (``q_norm`` and ``qd_norm`` against the reference).

The file is in the form the Foxglove app exports and imports: ``configById`` (panel id
``<type>!<id>`` → panel config), ``layout`` (a binary split tree of panel ids),
``globalVariables``, ``userNodes`` and ``playbackConfig``.  The panel configs are
built with the official SDK's typed layout classes (:mod:`foxglove.layouts`), whose
fields are the app's panel settings; the panel title is the app's
``foxglovePanelTitle`` key.  Series colours are the simulators' colours of
:func:`xval.harness.mcap_scene.simulator_colour` (a lock-step twin dashed, in a lighter tint).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from collections.abc import Callable
from typing import Any

import foxglove.layouts as fl
import numpy as np
from mcap.reader import make_reader

from xval.harness.atomic import write_text
from xval.harness.mcap_scene import TWIN_PREFIX, simulator_colour, simulator_label

__all__ = ["LAYOUT_SUFFIX", "layout_for", "layout_from_mcap", "layout_of_log", "layout_path", "write_layout"]

#: Suffix of the layout file that replaces ``.mcap`` in the log's name.
LAYOUT_SUFFIX = ".foxglove-layout.json"
#: Metadata record holding the log's scenario, reference, joint and frame names.
_HEADER_RECORD = "xval.simulators"


def layout_path(mcap: str | os.PathLike[str]) -> Path:
    """``<folder>/<stem>.foxglove-layout.json`` next to ``<folder>/<stem>.mcap``."""
    p = Path(mcap)
    return p.with_name(p.stem + LAYOUT_SUFFIX)


def _hex(sim: str, reference: str) -> str:
    c = simulator_colour(sim, reference)
    return "#" + "".join(f"{round(255 * c[k]):02x}" for k in ("r", "g", "b"))


def _cfg(model: Any, title: str) -> dict[str, Any]:
    """A typed SDK config as the app's JSON object, with the panel title."""
    return {**json.loads(model.to_json()), "foxglovePanelTitle": title}


def _plot(title: str, series: list[tuple[str, str]], reference: str) -> dict[str, Any]:
    """Plot panel config: one series ``(simulator, message path)`` each, against log time."""
    paths = [
        fl.PlotSeries(
            value=path, label=simulator_label(sim, reference), color=_hex(sim, reference), enabled=True,
            timestamp_method="receiveTime",  # log time = simulation time
            line_style="dashed" if sim.startswith(TWIN_PREFIX) else "solid",
        )
        for sim, path in series
    ]
    return _cfg(fl.PlotConfig(paths=paths, show_legend=True, legend_display="top", show_x_axis_labels=True,
                              show_y_axis_labels=True, is_synced=True), title)


def _three_d(scenes: list[str], reach_m: float) -> dict[str, Any]:
    """3D panel config: display frame ``world``, every scene topic on, frame axes hidden."""
    d = max(1.0, 3.0 * reach_m)  # m: the whole arm in view
    camera = fl.ThreeDeeCameraState(
        distance=d, perspective=True, phi=60.0, theta_offset=45.0, target=(0.0, 0.0, 0.0),
        target_offset=(0.0, 0.0, 0.0), target_orientation=(0.0, 0.0, 0.0, 1.0), fovy=45.0, near=0.01, far=1000.0,
    )
    cfg = fl.ThreeDeeConfig(
        follow_tf="world", follow_mode="follow-pose", camera_state=camera,
        scene=fl.BaseRendererSceneSettings(transforms=fl.BaseRendererTransforms(visible=False, show_label=False)),
        topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in scenes},
    )
    return _cfg(cfg, "Every simulator (frame world)")


def _column(ids: list[str]) -> Any:
    """A split tree stacking ``ids`` top to bottom in equal heights."""
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": _column(ids[1:]), "direction": "column", "splitPercentage": 100.0 / len(ids)}


def layout_for(
    topics: dict[str, str], joints: list[str], reference: str = "reference", *, reach_m: float = 1.0,
) -> dict[str, Any]:
    """The layout of a log with channels ``topics`` ({topic: schema name}).

    Parameters
    ----------
    topics : dict
        Every channel of the log, ``/<sim>/<name>`` → schema name, in simulator order.
    joints : list of str
        Joint names in ``joint_states`` order (``q1`` … ``qn``).
    reference : str
        The reference simulator (grey; the error topics are against it).
    reach_m : float
        Length of the arm at zero displacement, m (sets the camera distance).

    Returns
    -------
    dict
        The layout as the Foxglove app imports it.
    """
    sims: dict[str, set[str]] = {}
    for topic in topics:
        parts = topic.split("/")
        if len(parts) == 3 and parts[0] == "":
            sims.setdefault(parts[1], set()).add(parts[2])

    def series(name: str, field: str) -> list[tuple[str, str]]:
        return [(s, f"/{s}/{name}.{field}") for s, names in sims.items() if name in names]

    config: dict[str, Any] = {"3D!xval": _three_d([f"/{s}/scene" for s, n in sims.items() if "scene" in n], reach_m)}
    tabs = []
    groups = [
        ("Joint angles", [(f"{q} (rad)", series("joint_states", f"joints[{j}].position")) for j, q in enumerate(joints)]),
        ("Energy", [("Energy residual ΔH − W + W_d (J)", series("energy", "residual")),
                    ("Energy drift H − H₀ − ΣW + ΣW_d (J)", series("energy", "drift"))]),
        ("Error", [(f"|q − q_ref| (rad) against {reference}", series("error", "q_norm")),
                   (f"|qd − qd_ref| (rad/s) against {reference}", series("error", "qd_norm"))]),
    ]
    for g, (tab, plots) in enumerate(groups):
        ids = []
        for i, (title, ser) in enumerate(plots):
            if ser:
                pid = f"Plot!xval{g}p{i}"
                config[pid] = _plot(title, ser, reference)
                ids.append(pid)
        if ids:
            tabs.append({"title": tab, "layout": _column(ids)})
    root: Any = "3D!xval"
    if tabs:
        config["Tab!xval"] = {"activeTabIdx": 0, "tabs": tabs, "foxglovePanelTitle": "Plots"}
        root = {"first": "3D!xval", "second": "Tab!xval", "direction": "row", "splitPercentage": 45.0}
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0}, "layout": root}


def _reach(tf_json: bytes) -> float:
    """Sum of the link offsets of one ``foxglove.FrameTransforms`` message, m."""
    tr = json.loads(tf_json)["transforms"]
    return float(sum(np.linalg.norm([t["translation"][k] for k in "xyz"]) for t in tr))


def layout_from_mcap(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The layout of the xval MCAP log at ``path``, from its channels and its ``xval.simulators`` record."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = summary.channels if summary is not None else {}
        schemas = summary.schemas if summary is not None else {}
        topics = {ch.topic: (schemas[ch.schema_id].name if ch.schema_id in schemas else "") for ch in
                  sorted(channels.values(), key=lambda c: c.id)}
        header: dict[str, str] = {}
        for m in reader.iter_metadata():
            if m.name == _HEADER_RECORD:
                header = dict(m.metadata)

        def first_message(topic: str) -> bytes | None:
            for _s, _c, msg in reader.iter_messages(topics=[topic]):
                return bytes(msg.data)
            return None

        return _layout(topics, header, first_message)


def layout_of_log(channels: list[tuple[str, str]], header: dict[str, str], messages: list[tuple[int, str, bytes]]) -> dict[str, Any]:
    """The layout :func:`layout_from_mcap` reads from the file a log is written to, from the log itself.

    Parameters
    ----------
    channels : list of (topic, schema name)
        In the file's channel order (:class:`xval.harness.mcap_write.ScenarioLog`).
    header : dict of str to str
        The ``xval.simulators`` record.
    messages : list of (log time ns, topic, JSON bytes)
        Sorted by log time, as the file holds them.
    """
    def first_message(topic: str) -> bytes | None:
        return next((data for _ns, t, data in messages if t == topic), None)

    return _layout(dict(channels), header, first_message)


def _layout(topics: dict[str, str], header: dict[str, str], first_message: Callable[[str], bytes | None]) -> dict[str, Any]:
    """The layout of a log's topics (by topic: schema name) and ``xval.simulators`` record; ``first_message(topic)`` reads its data."""
    reference = header.get("reference", "reference")
    joints = json.loads(header.get("joints", "[]"))
    tf = [t for t in topics if t.endswith("/tf")]
    reach = 1.0
    if tf:
        data = first_message(f"/{reference}/tf" if f"/{reference}/tf" in topics else tf[0])
        if data is not None:
            reach = _reach(data)
    return layout_for(topics, joints, reference, reach_m=reach)


def write_layout(mcap: str | os.PathLike[str], layout: dict[str, Any] | None = None) -> Path:
    """Write the layout of the log ``mcap`` next to it, atomically; returns its path.

    ``layout``: the log's layout when the caller has it (:func:`layout_of_log`), else it is read from the file.
    """
    layout = layout_from_mcap(mcap) if layout is None else layout
    return write_text(layout_path(mcap), json.dumps(layout, indent=1, ensure_ascii=False) + "\n")
