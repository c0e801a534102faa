"""MCAP logs of one scenario, for Foxglove and for exact re-reading: reading back and summaries.

One file holds every simulator of one scenario, each on its own topics:

``/<sim>/joint_states``       ``foxglove.JointStates``: q (rad), qd (rad/s), effort = applied u (N m)
``/<sim>/joint_states_fine``  the same at every engine step (``engine_steps=True``, no effort)
``/<sim>/tf``                 ``foxglove.FrameTransforms``: each link frame relative to its parent
``/<sim>/scene``              ``foxglove.SceneUpdate``: link primitives, sent once, frame-locked
``/<sim>/controller``         ``xval.Controller``: u and ``x - op``
``/<sim>/energy``             ``xval.Energy``: H, supplied work W, residual ΔH − W, engine T and U
``/<sim>/error``              ``xval.Error``: q and qd minus the reference at the same instant

``<sim>`` is a simulator (``reference`` or an engine) or ``lockstep-<engine>``, the lock-step
twin that engine was compared with.  Frames: ``world`` (the base frame of the D-H chain) →
``<sim>/<link 1>`` → … → ``<sim>/<link n>`` (names from the description's links).  Log time is
the simulation time in integer nanoseconds, ``round(t * 1e9)``.  Floats are written with
``repr`` precision, so :func:`read_trajectories` reproduces every number bit for bit;
non-finite numbers never appear in the JSON: they are omitted from Foxglove messages (where
the field is optional; a whole transform is dropped otherwise) and written as ``null`` in the
``xval.*`` messages.  Every ``joint_states`` message also carries the exact control instant as
an extra field ``t`` (s), because the nanosecond log time is not float-exact.

The roles live in their own modules: the schemas in :mod:`xval.harness.mcap_schema`, the JSON
encoding in :mod:`xval.harness.mcap_json`, the TF tree, scene and colours in
:mod:`xval.harness.mcap_scene`, the messages per topic in :mod:`xval.harness.mcap_messages` and the
writer in :mod:`xval.harness.mcap_write` (re-exported here).  This module reads files back.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema

from xval.harness.mcap_schema import OWN_SCHEMAS
from xval.harness.mcap_validity import looks_like_mcap, record_problems, summary_crc_problem
from xval.harness.mcap_write import COMPRESSION, RUN_METADATA, RUNS_METADATA, write_scenario_mcap

__all__ = [
    "COMPRESSION",
    "OWN_SCHEMAS",
    "RUNS_METADATA",
    "RUN_METADATA",
    "format_summary",
    "read_trajectories",
    "summarize",
    "write_scenario_mcap",
]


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
        ``compression``, ``size_bytes``, ``is_mcap`` (False when the file has the MCAP magic
        bytes at neither end: not a log at all) and ``valid`` with the list ``problems`` (empty
        when valid): the summary, statistics and chunk indexes are present, every chunk, the
        data section and the summary section have CRCs that match, every copy of a schema or
        channel record agrees, every ``jsonschema`` schema is a JSON object, every message is
        readable, the counts agree with the statistics and the log times never decrease in
        file order.
    """
    path = Path(path)
    problems: list[str] = []
    try:
        is_mcap = looks_like_mcap(path)
    except OSError as exc:
        is_mcap = False
        problems.append(f"cannot read the file: {exc.strerror or exc}")
    schemas: list[Schema] = []
    channels: list[Channel] = []
    footer: Footer | None = None
    topics: dict[str, dict[str, Any]] = {}
    meta: dict[str, list[str]] = {}
    atts: list[dict[str, Any]] = []
    counts: Counter[int] = Counter()
    n_msgs, n_chunks, last = 0, 0, -1
    start = end = None
    compression: set[str] = set()
    summary = None
    try:
        if not is_mcap:
            raise ValueError("not an MCAP file: the MCAP magic bytes are at neither end")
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
                        if isinstance(r, Schema):
                            schemas.append(r)
                        elif isinstance(r, Channel):
                            channels.append(r)
                        elif isinstance(r, Message):
                            n_msgs += 1
                            counts[r.channel_id] += 1
                            if r.log_time < last:
                                problems.append(f"log time decreases at message {n_msgs}: {r.log_time} < {last}")
                            last = r.log_time
                            start = r.log_time if start is None else min(start, r.log_time)
                            end = r.log_time if end is None else max(end, r.log_time)
                elif isinstance(rec, Message):
                    problems.append("message outside a chunk")
                elif isinstance(rec, Schema):
                    schemas.append(rec)
                elif isinstance(rec, Channel):
                    channels.append(rec)
                elif isinstance(rec, Footer):
                    footer = rec
                elif isinstance(rec, DataEnd):
                    pass
        if footer is None:
            problems.append("no footer")
        else:
            crc_problem = summary_crc_problem(path, footer)
            if crc_problem:
                problems.append(crc_problem)
        problems += record_problems(schemas, channels)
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
        "is_mcap": is_mcap,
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
