"""MCAP logs of one scenario, for Foxglove and for exact re-reading.

One file holds every simulator of one scenario, each on its own topics:

``/<sim>/joint_states``       ``foxglove.JointStates``: q (rad), qd (rad/s), effort = applied u (N m)
``/<sim>/joint_states_fine``  the same at every engine step (``engine_steps=True``, no effort)
``/<sim>/tf``                 ``foxglove.FrameTransforms``: each link frame relative to its parent
``/<sim>/scene``              ``foxglove.SceneUpdate``: link primitives, sent once, frame-locked
``/<sim>/controller``         ``xval.Controller``: u and ``x - op``
``/<sim>/energy``             ``xval.Energy``: H, supplied work W, residual ΔH − W, engine T and U
``/<sim>/error``              ``xval.Error``: q and qd minus the reference at the same instant

Frames: ``world`` (the base frame of the D-H chain) → ``<sim>/link1`` → ``<sim>/link2`` →
``<sim>/link3`` → ``<sim>/rod`` (names from the description's links).  Log time is the
simulation time in integer nanoseconds, ``round(t * 1e9)``.  Floats are written with
``repr`` precision (``json.dumps``), so :func:`read_trajectories` reproduces every number bit
for bit; non-finite numbers never appear in the JSON: they are omitted from Foxglove messages
(where the field is optional; a whole transform is dropped otherwise) and written as ``null``
in the ``xval.*`` messages.  Every ``joint_states`` message also carries the exact control
instant as an extra field ``t`` (s), because the nanosecond log time is not float-exact.

Speed: messages are plain dicts encoded by one compact C ``json`` encoder; for the three
high-volume topics (joint_states, tf, controller) the dict is encoded once per simulator into
a ``str.format`` template (floats by ``repr``, byte-identical to ``json.dumps``) when the run
is all finite.  Most of the remaining time is ``mcap.writer.Writer.add_message`` itself.

Chunks are zstd-compressed: ``zstandard`` is a hard dependency of the ``mcap`` package
(as is ``lz4``), so it costs nothing extra, and it shrinks the repetitive JSON several-fold at
a few tens of milliseconds per file.
"""

from __future__ import annotations

import gc
import json
import math
import mimetypes
import os
import re
import time
import zlib
from collections import Counter
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.records import Chunk, DataEnd, Footer, Message
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from harness.atomic import atomic_open
from harness.jsonable import to_jsonable
from harness.results import RunResult, Trajectory
from symbolic.kinematics import link_poses, numeric_chain

__all__ = [
    "COMPRESSION",
    "OWN_SCHEMAS",
    "PALETTE",
    "format_summary",
    "read_trajectories",
    "summarize",
    "write_scenario_mcap",
]

#: Chunk compression used by :func:`write_scenario_mcap` (see the module docstring).
COMPRESSION = CompressionType.ZSTD
PROFILE = ""  # no well-known profile applies to JSON-encoded Foxglove messages
RUN_METADATA = "xval.run"
RUNS_METADATA = "xval.simulators"

#: RGBA colours per simulator; ``lockstep-<engine>`` is the engine's colour mixed with white.
PALETTE: dict[str, tuple[float, float, float, float]] = {
    "reference": (0.6, 0.6, 0.6, 1.0),
    "mujoco": (1.0, 0.55, 0.0, 1.0),
    "dart": (0.12, 0.47, 0.85, 1.0),
    "bullet": (0.17, 0.65, 0.17, 1.0),
}
_FALLBACK = [(0.58, 0.40, 0.74, 1.0), (0.55, 0.34, 0.29, 1.0), (0.89, 0.47, 0.76, 1.0), (0.09, 0.75, 0.81, 1.0)]

_FOXGLOVE_FILES = {
    "foxglove.JointStates": "JointStates.json",
    "foxglove.FrameTransforms": "FrameTransforms.json",
    "foxglove.SceneUpdate": "SceneUpdate.json",
}

_NUM = {"type": ["number", "null"]}
_NUMS = {"type": "array", "items": _NUM}
_STAMP = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    "required": ["sec", "nsec"],
}
#: The file's own JSON schemas, registered with encoding ``jsonschema``.
OWN_SCHEMAS: dict[str, dict[str, Any]] = {
    "xval.Controller": {
        "title": "xval.Controller",
        "description": "Controller input and output at one control instant.",
        "type": "object",
        "properties": {
            "timestamp": _STAMP,
            "t": {"type": "number", "description": "Control instant, s (exact float)."},
            "u": {**_NUMS, "description": "Generalized force applied from t until the next instant, N m (N)."},
            "dx": {**_NUMS, "description": "State minus operating point, [q - q_op, qd - qd_op], rad and rad/s."},
        },
        "required": ["timestamp", "t", "u", "dx"],
    },
    "xval.Energy": {
        "title": "xval.Energy",
        "description": "Energy balance at one control instant, J.",
        "type": "object",
        "properties": {
            "timestamp": _STAMP,
            "t": {"type": "number", "description": "Control instant, s."},
            "H": {**_NUM, "description": "Symbolic T + U on this simulator's state, J."},
            "W": {**_NUM, "description": "Work supplied over the previous interval, u[k-1].(q[k] - q[k-1]), J; 0 at k = 0."},
            "dH": {**_NUM, "description": "H[k] - H[k-1], J; 0 at k = 0."},
            "residual": {**_NUM, "description": "dH - W, J."},
            "W_total": {**_NUM, "description": "Sum of W up to this instant, J."},
            "drift": {**_NUM, "description": "H - H[0] - W_total, J."},
            "T": {**_NUM, "description": "The engine's own kinetic energy, J, or null."},
            "U": {**_NUM, "description": "The engine's own potential energy, J, or null."},
            "T_plus_U": {**_NUM, "description": "T + U of the engine, J, or null."},
        },
        "required": ["timestamp", "t", "H", "W", "dH", "residual", "T", "U", "T_plus_U"],
    },
    "xval.Error": {
        "title": "xval.Error",
        "description": "Difference from the reference trajectory at the same control instant.",
        "type": "object",
        "properties": {
            "timestamp": _STAMP,
            "t": {"type": "number", "description": "Control instant, s."},
            "reference": {"type": "string", "description": "Name of the reference simulator."},
            "q": {**_NUMS, "description": "q - q_ref per joint, rad (m)."},
            "qd": {**_NUMS, "description": "qd - qd_ref per joint, rad/s (m/s)."},
            "q_norm": {**_NUM, "description": "Euclidean norm of the q error."},
            "qd_norm": {**_NUM, "description": "Euclidean norm of the qd error."},
        },
        "required": ["timestamp", "t", "reference", "q", "qd"],
    },
}


# --------------------------------------------------------------------------- helpers


def _schema_bytes(name: str) -> bytes:
    """The registered schema text: the official Foxglove file, or our own schema as JSON."""
    if name in _FOXGLOVE_FILES:
        return resources.files("harness").joinpath("mcap_schemas").joinpath(_FOXGLOVE_FILES[name]).read_bytes()
    return json.dumps(OWN_SCHEMAS[name], sort_keys=True).encode()


def _version() -> str:
    from harness import __version__

    return __version__


def _colour(sim: str) -> dict[str, float]:
    """Foxglove colour of a simulator (lockstep runs lighter)."""
    base, light = sim, False
    if sim.startswith("lockstep-"):
        base, light = sim[len("lockstep-") :], True
    rgba = PALETTE.get(base)
    if rgba is None:
        rgba = _FALLBACK[zlib.crc32(base.encode()) % len(_FALLBACK)]
    r, g, b, a = rgba
    if light:
        r, g, b = (0.5 * (c + 1.0) for c in (r, g, b))
    return {"r": r, "g": g, "b": b, "a": a}


def _ns(t: float) -> int:
    """Log time in integer nanoseconds from a simulation time in s."""
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"simulation time {t!r} s cannot be an MCAP log time (needs finite t >= 0)")
    return round(t * 1e9)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _rows(a: np.ndarray) -> list:
    """``a.tolist()`` with every non-finite entry replaced by ``None``."""
    lst = a.tolist()
    if a.size and not np.isfinite(a).all():
        if a.ndim == 1:
            return [v if math.isfinite(v) else None for v in lst]
        return [[v if math.isfinite(v) else None for v in row] for row in lst]
    return lst


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` of rotation matrices, shape (..., 3, 3) → (..., 4)."""
    R = np.asarray(R, float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack(
        [
            np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1], 1 + tr], -1),
            np.stack([1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 2, 1] - R[..., 1, 2]], -1),
            np.stack([R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1], R[..., 0, 2] - R[..., 2, 0]], -1),
            np.stack([R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22, R[..., 1, 0] - R[..., 0, 1]], -1),
        ],
        -2,
    )  # (..., 4 candidates, 4)
    pick = np.argmax(np.stack([tr, m00, m11, m22], -1), -1)
    q = np.take_along_axis(cand, pick[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)  # w >= 0


def _relative(Rs: np.ndarray, ps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each frame relative to its parent (frame i-1; world for i = 0): ``T_parent^-1 T_child``."""
    Rp = np.concatenate([np.broadcast_to(np.eye(3), Rs[:, :1].shape), Rs[:, :-1]], 1)
    pp = np.concatenate([np.zeros_like(ps[:, :1]), ps[:, :-1]], 1)
    RpT = np.swapaxes(Rp, -1, -2)
    return RpT @ Rs, np.einsum("knij,knj->kni", RpT, ps - pp)


def _primitives(desc: Any, i: int, colour: dict[str, float]) -> tuple[list, list, list]:
    """Cubes, cylinders and spheres drawing link ``i`` in its own frame (m)."""
    ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    x_axis = {"x": 0.0, "y": math.sqrt(0.5), "z": 0.0, "w": math.sqrt(0.5)}  # cylinder z → link x
    vals = getattr(desc, "values", {}) or {}
    n = len(desc.joints)
    link = desc.links[i]
    cubes, cylinders, spheres = [], [], []
    length = desc.value(desc.joints[i + 1].a) if i + 1 < n else 0.0
    if i == n - 1 and "l" in vals:  # the pendulum rod along the last frame's x axis
        length, radius = float(vals["l"]), float(vals.get("r", 0.005))
        cylinders.append(
            {
                "pose": {"position": {"x": length / 2, "y": 0.0, "z": 0.0}, "orientation": x_axis},
                "size": {"x": 2 * radius, "y": 2 * radius, "z": length},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": colour,
            }
        )
        spheres.append(
            {"pose": {"position": {"x": length, "y": 0.0, "z": 0.0}, "orientation": ident},
             "size": {"x": 6 * radius, "y": 6 * radius, "z": 6 * radius}, "color": colour}
        )
    elif length > 0:  # a link spanning to the next joint along x
        w = max(0.02, 0.12 * length)
        cubes.append(
            {"pose": {"position": {"x": length / 2, "y": 0.0, "z": 0.0}, "orientation": ident},
             "size": {"x": length, "y": w, "z": 0.6 * w}, "color": colour}
        )
        cylinders.append(  # joint i's axis is the frame's z axis
            {"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": ident},
             "size": {"x": 1.4 * w, "y": 1.4 * w, "z": 0.9 * w}, "bottom_scale": 1.0, "top_scale": 1.0, "color": colour}
        )
    elif not getattr(link, "is_massless", False):
        spheres.append(
            {"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": ident},
             "size": {"x": 0.03, "y": 0.03, "z": 0.03}, "color": colour}
        )
    return cubes, cylinders, spheres


def _scene(desc: Any, sim: str, frames: list[str], ns: int) -> dict[str, Any]:
    colour = _colour(sim)
    entities = []
    for i, frame in enumerate(frames):
        cubes, cylinders, spheres = _primitives(desc, i, colour)
        if not (cubes or cylinders or spheres):
            continue
        entities.append(
            {
                "timestamp": _stamp(ns),
                "frame_id": frame,
                "id": f"{sim}/{desc.links[i].name}",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True,
                "metadata": [{"key": "simulator", "value": sim}, {"key": "link", "value": desc.links[i].name}],
                "arrows": [],
                "cubes": cubes,
                "spheres": spheres,
                "cylinders": cylinders,
                "lines": [],
                "triangles": [],
                "texts": [],
                "models": [],
            }
        )
    return {"deletions": [], "entities": entities}


# --------------------------------------------------------------------------- writing

#: One reusable C-accelerated encoder: compact, repr-exact floats, refuses NaN/inf.
_ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":"), check_circular=False).encode


class _Slot(str):
    """Placeholder for field ``i`` of a :func:`_template`."""

    def __new__(cls, i: int) -> "_Slot":
        return super().__new__(cls, f"\x01{i}\x02")


def _template(obj: Any) -> str:
    """``str.format`` template of ``obj``'s compact JSON with each :class:`_Slot` as a field.

    Field 0 takes preformatted JSON text (``{0}``); the others take floats, written
    ``{i!r}``: ``repr`` is exactly what :mod:`json` writes for a finite float.
    """
    text = _ENCODE(obj).replace("{", "{{").replace("}", "}}")
    text = re.sub(r'"\\u0001(\d+)\\u0002"', lambda m: "{0}" if m[1] == "0" else "{%s!r}" % m[1], text)
    if "\\u0001" in text:
        raise AssertionError("unfilled template slot")
    return text


def _sim_messages(
    run: RunResult, desc: Any, chain: list, joint_names: list[str], ref: Trajectory | None, reference: str,
    engine_steps: bool,
) -> tuple[list[tuple[str, str]], list[tuple[int, str, bytes]]]:
    """Channels ``(topic, schema)`` and messages ``(log_time, topic, data)`` of one run."""
    sim, tr = run.simulator, run.trajectory
    assert tr is not None
    if not sim or "/" in sim or sim == "world":
        raise ValueError(f"simulator name {sim!r} cannot name MCAP topics and frames")
    dumps = _ENCODE
    t = np.asarray(tr.t, float)
    K1, n = t.shape[0], tr.n
    x = np.asarray(tr.x, float)[:K1]
    q, qd = x[:, :n], x[:, n:]
    u = np.asarray(tr.u, float)[:K1]
    H = np.asarray(tr.H, float)[:K1]
    ns = [_ns(v) for v in t.tolist()]
    stamps = [_stamp(v) for v in ns]
    stamp_text = [_ENCODE(st) for st in stamps]
    tl = t.tolist()
    msgs: list[tuple[int, str, bytes]] = []
    topic = f"/{sim}/"
    channels: list[tuple[str, str]] = []

    # joint_states ------------------------------------------------------------------------
    js = topic + "joint_states"
    channels.append((js, "foxglove.JointStates"))
    ql, qdl, ul = q.tolist(), qd.tolist(), u.tolist()
    all_finite = bool(np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(u).all() and np.isfinite(t).all())
    if all_finite:  # fast path: precomputed template, floats by repr (same bytes as json.dumps)
        tmpl = _template(
            {
                "timestamp": _Slot(0),
                "t": _Slot(1),
                "joints": [
                    {"name": joint_names[j], "position": _Slot(2 + 3 * j), "velocity": _Slot(3 + 3 * j),
                     "effort": _Slot(4 + 3 * j)}
                    for j in range(n)
                ],
            }
        ).format
        flat = np.column_stack([t, np.stack([q, qd, u], -1).reshape(K1, 3 * n)]).tolist()
        for k in range(K1):
            msgs.append((ns[k], js, tmpl(stamp_text[k], *flat[k]).encode()))
    for k in range(0 if all_finite else K1):  # general path: leave out non-finite fields
        joints = []
        for j in range(n):
            d = {"name": joint_names[j]}
            for key, v in (("position", ql[k][j]), ("velocity", qdl[k][j]), ("effort", ul[k][j])):
                if math.isfinite(v):
                    d[key] = v
            joints.append(d)
        msgs.append((ns[k], js, dumps({"timestamp": stamps[k], "t": tl[k], "joints": joints}).encode()))

    # fine joint states ---------------------------------------------------------------------
    if engine_steps and tr.fine_t is not None and tr.fine_x is not None:
        jf = topic + "joint_states_fine"
        channels.append((jf, "foxglove.JointStates"))
        ft = np.asarray(tr.fine_t, float)
        fx = np.asarray(tr.fine_x, float)[: ft.shape[0]]
        fl = fx.tolist()
        for k, tk in enumerate(ft.tolist()):
            nk = _ns(tk)
            joints = []
            for j in range(n):
                d = {"name": joint_names[j]}
                if math.isfinite(fl[k][j]):
                    d["position"] = fl[k][j]
                if math.isfinite(fl[k][n + j]):
                    d["velocity"] = fl[k][n + j]
                joints.append(d)
            msgs.append((nk, jf, dumps({"timestamp": _stamp(nk), "t": tk, "joints": joints}).encode()))

    # tf + scene ------------------------------------------------------------------------------
    frames = [f"{sim}/{link.name}" for link in desc.links]
    parents = ["world"] + frames[:-1]
    tf = topic + "tf"
    channels.append((tf, "foxglove.FrameTransforms"))
    with np.errstate(invalid="ignore"):
        Rw, pw = link_poses(chain, q)
        Rr, pr = _relative(Rw, pw)
        quat = _quat(Rr)
    ok = np.isfinite(quat).all(-1) & np.isfinite(pr).all(-1)
    if ok.all():  # fast path: one precomputed template per simulator, floats by repr
        tmpl = _template(
            {
                "transforms": [
                    {
                        "timestamp": _Slot(0),
                        "parent_frame_id": parents[i],
                        "child_frame_id": frames[i],
                        "translation": {"x": _Slot(7 * i + 1), "y": _Slot(7 * i + 2), "z": _Slot(7 * i + 3)},
                        "rotation": {"x": _Slot(7 * i + 4), "y": _Slot(7 * i + 5), "z": _Slot(7 * i + 6),
                                     "w": _Slot(7 * i + 7)},
                    }
                    for i in range(len(frames))
                ]
            }
        ).format
        flat = np.concatenate([pr, quat], -1).reshape(K1, -1).tolist()
        for k in range(K1):
            msgs.append((ns[k], tf, tmpl(stamp_text[k], *flat[k]).encode()))
    prl, ql4, okl = pr.tolist(), quat.tolist(), ok.tolist()
    for k in range(K1 if not ok.all() else 0):  # general path: drop non-finite transforms
        transforms = []
        for i in range(len(frames)):
            if not okl[k][i]:
                continue
            p, r = prl[k][i], ql4[k][i]
            transforms.append(
                {
                    "timestamp": stamps[k],
                    "parent_frame_id": parents[i],
                    "child_frame_id": frames[i],
                    "translation": {"x": p[0], "y": p[1], "z": p[2]},
                    "rotation": {"x": r[0], "y": r[1], "z": r[2], "w": r[3]},
                }
            )
        msgs.append((ns[k], tf, dumps({"transforms": transforms}).encode()))
    sc = topic + "scene"
    channels.append((sc, "foxglove.SceneUpdate"))
    msgs.append((ns[0], sc, dumps(_scene(desc, sim, frames, ns[0])).encode()))

    # controller ---------------------------------------------------------------------------------
    ct = topic + "controller"
    channels.append((ct, "xval.Controller"))
    op = np.asarray(desc.op, float)
    dx = x - op[: x.shape[1]]
    if all_finite and np.isfinite(dx).all():
        tmpl = _template(
            {"timestamp": _Slot(0), "t": _Slot(1), "u": [_Slot(2 + j) for j in range(n)],
             "dx": [_Slot(2 + n + j) for j in range(2 * n)]}
        ).format
        flat = np.column_stack([t, u, dx]).tolist()
        for k in range(K1):
            msgs.append((ns[k], ct, tmpl(stamp_text[k], *flat[k]).encode()))
    else:
        dxl, ulr = _rows(dx), _rows(u)
        for k in range(K1):
            msgs.append((ns[k], ct, dumps({"timestamp": stamps[k], "t": tl[k], "u": ulr[k], "dx": dxl[k]}).encode()))

    # energy -------------------------------------------------------------------------------------
    en = topic + "energy"
    channels.append((en, "xval.Energy"))
    W = np.zeros(K1)
    dH = np.zeros(K1)
    with np.errstate(invalid="ignore", over="ignore"):
        if K1 > 1:
            W[1:] = np.einsum("kj,kj->k", u[:-1], q[1:] - q[:-1])
            dH[1:] = H[1:] - H[:-1]
        res = dH - W
        Wtot = np.cumsum(W)
        drift = H - H[0] - Wtot
    if tr.engine_energy is not None:
        ee = np.asarray(tr.engine_energy, float)[:K1]
        Tl, Ul, TUl = _rows(ee[:, 0]), _rows(ee[:, 1]), _rows(ee[:, 0] + ee[:, 1])
    else:
        Tl = Ul = TUl = [None] * K1
    Hl, Wl, dHl, rl, Wtl, drl = (_rows(a) for a in (H, W, dH, res, Wtot, drift))
    for k in range(K1):
        msgs.append(
            (
                ns[k],
                en,
                dumps(
                    {"timestamp": stamps[k], "t": tl[k], "H": Hl[k], "W": Wl[k], "dH": dHl[k], "residual": rl[k],
                     "W_total": Wtl[k], "drift": drl[k], "T": Tl[k], "U": Ul[k], "T_plus_U": TUl[k]},
                ).encode(),
            )
        )

    # error against the reference -------------------------------------------------------------
    if ref is not None and sim != reference:
        rt = np.asarray(ref.t, float)
        m = min(K1, rt.shape[0], ref.x.shape[0])
        # Same control instants, index by index, over the common prefix (a partial run is
        # compared as far as it got); any other grid would need interpolation: skipped.
        same = np.arange(m) if m and np.array_equal(t[:m], rt[:m]) else np.arange(0)
        if same.size:
            er = topic + "error"
            channels.append((er, "xval.Error"))
            rx = np.asarray(ref.x, float)[same]
            with np.errstate(invalid="ignore", over="ignore"):
                e = x[same] - rx
                eq, eqd = e[:, :n], e[:, n:]
                nq, nqd = np.linalg.norm(eq, axis=1), np.linalg.norm(eqd, axis=1)
            eql, eqdl, nql, nqdl = _rows(eq), _rows(eqd), _rows(nq), _rows(nqd)
            for row, k in enumerate(same.tolist()):
                msgs.append(
                    (ns[k], er, dumps({"timestamp": stamps[k], "t": tl[k], "reference": reference, "q": eql[row],
                                       "qd": eqdl[row], "q_norm": nql[row], "qd_norm": nqdl[row]}).encode())
                )
    return channels, msgs


def _run_record(run: RunResult, topics: list[str]) -> dict[str, Any]:
    tr = run.trajectory
    return {
        "simulator": run.simulator,
        "status": run.status,
        "reason": run.reason,
        "has_trajectory": tr is not None,
        "samples": 0 if tr is None else int(np.asarray(tr.t).shape[0]),
        "wall_s": run.wall_s,
        "n_steps": run.n_steps,
        "diverged_at": run.diverged_at,
        "info": run.info,
        "topics": topics,
    }


def _json_text(v: Any) -> str:
    """A metadata value as a JSON string (non-finite floats become null)."""
    return json.dumps(to_jsonable(v), sort_keys=True, allow_nan=False, default=str)


def write_scenario_mcap(
    path: str | os.PathLike[str],
    scenario: str,
    runs: list[RunResult],
    desc: Any,
    *,
    reference: str = "reference",
    metadata: dict[str, Any] | None = None,
    attachments: dict[str, bytes] | None = None,
    engine_steps: bool = False,
) -> Path:
    """Write one scenario's runs of every simulator into one MCAP file, atomically.

    Parameters
    ----------
    path : path-like
        Final file name (``.mcap``).  Written to ``.<name>.tmp-<pid>`` in the same folder,
        fsynced and renamed; on any exception the temporary file is removed and the error
        re-raised, so the final name never holds a truncated file.
    scenario : str
        Scenario name.
    runs : list of RunResult
        One per simulator; runs without a trajectory get no topics but are listed in the
        ``xval.simulators`` metadata record; partial trajectories are logged as far as they go.
    desc : RobotDescription
        The robot (joint and link names, D-H chain, ``op``, link geometry).
    reference : str
        Simulator whose trajectory the ``/<sim>/error`` topics subtract.
    metadata : dict
        Run configuration; stored as metadata record ``xval.run``: a ``str`` value verbatim
        (callers pass ready-made JSON text), any other value as its JSON text.
    attachments : dict of str to bytes
        Files to attach (media type guessed from the name, e.g. ``application/json``).
    engine_steps : bool
        Also write ``/<sim>/joint_states_fine`` from ``fine_t``/``fine_x`` where present.

    Returns
    -------
    pathlib.Path
        The final path.
    """
    final = Path(path)
    metadata = dict(metadata or {})
    attachments = dict(attachments or {})
    chain = numeric_chain(desc)
    joint_names = [f"q{i + 1}" for i in range(len(desc.joints))]
    ref_run = next((r for r in runs if r.simulator == reference and r.trajectory is not None), None)
    ref = ref_run.trajectory if ref_run is not None else None

    # ~10^5 short-lived objects, no cycles: the cyclic GC would only rescan the caller's
    # (large, e.g. sympy) heap over and over.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        channels: list[tuple[str, str]] = []
        messages: list[tuple[int, str, bytes]] = []
        records = []
        for run in runs:
            if run.trajectory is None or np.asarray(run.trajectory.t).shape[0] == 0:
                records.append(_run_record(run, []))
                continue
            ch, ms = _sim_messages(run, desc, chain, joint_names, ref, reference, engine_steps)
            channels += ch
            messages += ms
            records.append(_run_record(run, [c for c, _ in ch]))
        # stable sort: same instant → simulators in run order, topics in the order above
        messages.sort(key=lambda m: m[0])

        # mcap-python writes a zero-length SummaryOffset for every enabled but empty summary
        # group, which `pymcap-cli doctor` reports as an error: enable only non-empty groups.
        index = IndexType.METADATA
        if messages:
            index |= IndexType.CHUNK | IndexType.MESSAGE
        if attachments:
            index |= IndexType.ATTACHMENT
        with atomic_open(final, "wb") as f:
            _write(f, scenario, reference, desc, channels, messages, records, joint_names, metadata, attachments, index)
    finally:
        if gc_was_enabled:
            gc.enable()
    return final


def _write(
    f: Any,
    scenario: str,
    reference: str,
    desc: Any,
    channels: list[tuple[str, str]],
    messages: list[tuple[int, str, bytes]],
    records: list[dict[str, Any]],
    joint_names: list[str],
    metadata: dict[str, Any],
    attachments: dict[str, bytes],
    index: IndexType,
) -> None:
    """Write the prepared channels, messages, metadata and attachments to the open file ``f``."""
    w = Writer(
        f, compression=COMPRESSION, index_types=index, repeat_channels=bool(channels),
        repeat_schemas=bool(channels), enable_data_crcs=True,
    )
    w.start(profile=PROFILE, library=f"xval-harness/{_version()}; {LIBRARY_IDENTIFIER}")
    schema_ids: dict[str, int] = {}
    channel_ids: dict[str, int] = {}
    for topic, schema in channels:
        if schema not in schema_ids:
            schema_ids[schema] = w.register_schema(name=schema, encoding="jsonschema", data=_schema_bytes(schema))
        if topic in channel_ids:
            raise ValueError(f"two runs publish on {topic}: simulator names must be unique")
        channel_ids[topic] = w.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_ids[schema],
            metadata={"simulator": topic.split("/")[1], "scenario": scenario},
        )
    seq: Counter[str] = Counter()
    add = w.add_message
    for ns, topic, data in messages:
        add(channel_id=channel_ids[topic], log_time=ns, data=data, publish_time=ns, sequence=seq[topic])
        seq[topic] += 1
    w.add_metadata(RUN_METADATA, {str(k): v if isinstance(v, str) else _json_text(v) for k, v in metadata.items()})
    w.add_metadata(
        RUNS_METADATA,
        {"scenario": scenario, "reference": reference, "format": "xval.mcap/1",
         "runs": _json_text(records), "joints": _json_text(joint_names),
         "frames": _json_text(["world"] + [link.name for link in desc.links])},
    )
    start = messages[0][0] if messages else 0
    now = time.time_ns()
    for name, data in attachments.items():
        media = mimetypes.guess_type(name)[0] or "application/octet-stream"
        w.add_attachment(create_time=now, log_time=start, name=name, media_type=media, data=bytes(data))
    w.finish()


# --------------------------------------------------------------------------- reading


def read_trajectories(path: str | os.PathLike[str]) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Trajectories reconstructed from the ``/<sim>/joint_states`` topics.

    Returns
    -------
    dict
        ``{sim: (t, q, qd, effort)}``: t (K+1,) s from the exact ``t`` field; q, qd, effort
        (K+1, n) in rad, rad/s, N m, in joint order q1..qn; a missing field reads as NaN.
    """
    rows: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            parts = channel.topic.split("/")
            if len(parts) != 3 or parts[2] != "joint_states":
                continue
            rows.setdefault(parts[1], []).append(json.loads(message.data))
    out = {}
    nan = math.nan
    for sim, msgs in rows.items():
        t = np.array([m["t"] for m in msgs], float)
        q = np.array([[j.get("position", nan) for j in m["joints"]] for m in msgs], float)
        qd = np.array([[j.get("velocity", nan) for j in m["joints"]] for m in msgs], float)
        e = np.array([[j.get("effort", nan) for j in m["joints"]] for m in msgs], float)
        out[sim] = (t, q, qd, e)
    return out


def summarize(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Topics, schemas, counts and time range of an MCAP file, plus a validity check.

    Returns
    -------
    dict
        ``topics`` {topic: {schema, message_encoding, count}}, ``schemas`` (names),
        ``message_count``, ``start_ns``/``end_ns`` and ``start_s``/``end_s`` (log time),
        ``metadata`` {name: keys}, ``attachments`` [{name, media_type, size}], ``chunks``,
        ``compression``, ``size_bytes`` and ``valid`` with the list ``problems`` (empty when
        valid): the summary, statistics and chunk indexes are present, every chunk has a CRC
        that matches, every message is readable, the counts agree with the statistics and
        the log times never decrease in file order.
    """
    path = Path(path)
    problems: list[str] = []
    topics: dict[str, dict[str, Any]] = {}
    meta: dict[str, list[str]] = {}
    atts: list[dict[str, Any]] = []
    counts: Counter[int] = Counter()
    n_msgs, n_chunks, last = 0, 0, -1
    start = end = None
    compression: set[str] = set()
    summary = None
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                problems.append("no summary section")
            else:
                if summary.statistics is None:
                    problems.append("no statistics record")
                if not summary.chunk_indexes and (summary.statistics is None or summary.statistics.message_count):
                    problems.append("no chunk indexes")
                for ch in summary.channels.values():
                    sch = summary.schemas.get(ch.schema_id)
                    topics[ch.topic] = {"schema": sch.name if sch else None, "message_encoding": ch.message_encoding, "count": 0}
            for m in reader.iter_metadata():
                meta[m.name] = sorted(m.metadata)
            for a in reader.iter_attachments():
                atts.append({"name": a.name, "media_type": a.media_type, "size": len(a.data)})
        # One linear pass over every record: chunk and data CRCs, message order.
        with open(path, "rb") as f:
            for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if isinstance(rec, Chunk):
                    n_chunks += 1
                    compression.add(rec.compression or "none")
                    if rec.uncompressed_crc == 0:
                        problems.append(f"chunk {n_chunks} has no CRC")
                    for r in breakup_chunk(rec, validate_crc=True):
                        if isinstance(r, Message):
                            n_msgs += 1
                            counts[r.channel_id] += 1
                            if r.log_time < last:
                                problems.append(f"log time decreases at message {n_msgs}: {r.log_time} < {last}")
                            last = r.log_time
                            start = r.log_time if start is None else min(start, r.log_time)
                            end = r.log_time if end is None else max(end, r.log_time)
                elif isinstance(rec, Message):
                    problems.append("message outside a chunk")
                elif isinstance(rec, Footer):
                    pass
                elif isinstance(rec, DataEnd):
                    pass
    except Exception as exc:  # a damaged file is a finding, not a crash
        problems.append(f"{type(exc).__name__}: {exc}")
    if summary is not None:
        for cid, ch in summary.channels.items():
            topics[ch.topic]["count"] = counts.get(cid, 0)
        st = summary.statistics
        if st is not None:
            if st.message_count != n_msgs:
                problems.append(f"statistics say {st.message_count} messages, file has {n_msgs}")
            for cid, c in st.channel_message_counts.items():
                if counts.get(cid, 0) != c:
                    problems.append(f"channel {cid}: statistics say {c} messages, file has {counts.get(cid, 0)}")
    return {
        "path": str(path),
        "size_bytes": path.stat().st_size if path.exists() else 0,
        "topics": dict(sorted(topics.items())),
        "schemas": sorted({v["schema"] for v in topics.values() if v["schema"]}),
        "message_count": n_msgs,
        "start_ns": start,
        "end_ns": end,
        "start_s": None if start is None else start / 1e9,
        "end_s": None if end is None else end / 1e9,
        "metadata": meta,
        "attachments": atts,
        "chunks": n_chunks,
        "compression": sorted(compression),
        "valid": not problems,
        "problems": problems,
    }


def format_summary(s: dict[str, Any]) -> str:
    """Plain-text rendering of :func:`summarize` for ``xval log summary FILE.mcap``."""
    lines = [
        f"{s['path']}  ({s['size_bytes']} bytes, {s['chunks']} chunks, {'/'.join(s['compression']) or '-'})",
        f"messages: {s['message_count']}  time: {s['start_s']} .. {s['end_s']} s",
    ]
    width = max((len(t) for t in s["topics"]), default=5)
    for topic, v in s["topics"].items():
        lines.append(f"  {topic:<{width}}  {v['count']:>7}  {v['schema']}")
    for name, keys in s["metadata"].items():
        lines.append(f"metadata {name}: {', '.join(keys)}")
    for a in s["attachments"]:
        lines.append(f"attachment {a['name']} ({a['media_type']}, {a['size']} bytes)")
    lines.append("valid" if s["valid"] else "INVALID:\n  " + "\n  ".join(s["problems"]))
    return "\n".join(lines)
