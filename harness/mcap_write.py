"""Write one scenario's runs of every simulator into one MCAP file, atomically.

Each simulator is on its own topics ``/<sim>/...`` (see :mod:`xval.harness.mcap_messages`).
A lock-step twin is logged under its engine's name, ``/lockstep-<engine>/...``: a twin
shared by several engines (the same scheme at the same step) is written once under each
of them, so every engine has its own twin topics and frames.

Chunks are zstd-compressed: ``zstandard`` is a hard dependency of the ``mcap`` package
(as is ``lz4``), so it costs nothing extra, and it shrinks the repetitive JSON several-fold
at a few tens of milliseconds per file.  Most of the writing time is
``mcap.writer.Writer.add_message`` itself.
"""

from __future__ import annotations

import gc
import json
import mimetypes
import os
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from xval.harness.atomic import atomic_open
from xval.harness.jsonable import to_jsonable
from xval.harness.mcap_bulk import add_messages_bulk as _add_messages_bulk  # looked up at each call (tests replace it)
from xval.harness.mcap_messages import Message, simulator_messages
from xval.harness.mcap_scene import TWIN_PREFIX, link_shapes
from xval.harness.mcap_schema import schema_bytes
from xval.harness.results import RunResult
from xval.symbolic.kinematics import numeric_chain
__all__ = ["CHUNK_SIZE", "COMPRESSION", "PROFILE", "RUNS_METADATA", "RUN_METADATA", "LoggedRun", "ScenarioLog", "logged_runs",
           "scenario_log", "write_scenario_mcap"]

#: Chunk compression used by :func:`write_scenario_mcap` (see the module docstring).
COMPRESSION = CompressionType.ZSTD
#: Uncompressed bytes after which a chunk is closed (the ``mcap`` writer's default, 1 MiB).
CHUNK_SIZE = 1024 * 1024
#: The header's profile.  No well-known profile (``ros1``, ``ros2``) applies to JSON messages with
#: ``jsonschema`` schemas; the MCAP specification allows a custom one and asks for the ``x-`` prefix.
PROFILE = "x-xval"
RUN_METADATA = "xval.run"
RUNS_METADATA = "xval.simulators"


@dataclass(frozen=True)
class LoggedRun:
    """One run as it appears in the file: under ``name`` (a twin: ``lockstep-<engine>``)."""

    name: str
    run: RunResult
    twin_of: str | None = None


def _is_twin(run: RunResult) -> bool:
    return run.simulator.startswith(TWIN_PREFIX)


def _scheme(info: dict[str, Any]) -> str | None:
    """The lock-step scheme reproducing an engine run (its ``info()``), or None."""
    from xval.harness.lockstep import scheme_for  # the lookup the compare loop uses to pick the twin

    try:
        return scheme_for(info)
    except KeyError:
        return None


def _infer_twins(runs: list[RunResult]) -> dict[str, str]:
    """``{engine: twin simulator}`` from the runs alone.

    A twin already named ``lockstep-<engine>`` after a run belongs to that engine;
    otherwise an engine's twin is the first one whose recorded scheme
    (``info["integrator"]``) is the engine's integrator's scheme.
    """
    names = {r.simulator for r in runs}
    twins = [r for r in runs if _is_twin(r)]
    out: dict[str, str] = {}
    for r in runs:
        if _is_twin(r):
            continue
        own = TWIN_PREFIX + r.simulator
        if own in names:
            out[r.simulator] = own
            continue
        scheme = _scheme(r.info) if r.info else None
        match = next((tw for tw in twins if scheme is not None and tw.info.get("integrator") == scheme
                      and tw.simulator[len(TWIN_PREFIX):] not in names), None)
        if match is not None:
            out[r.simulator] = match.simulator
    return out


def logged_runs(runs: list[RunResult], twins: Mapping[str, str] | None = None) -> list[LoggedRun]:
    """The runs under the names they are logged with, in run order.

    Parameters
    ----------
    runs : list of RunResult
        Simulators and lock-step twins.
    twins : mapping, optional
        ``{engine: twin simulator}`` as the caller paired them; inferred from the
        runs when not given (see :func:`_infer_twins`).

    Returns
    -------
    list of LoggedRun
        Each engine run as itself; each twin once per engine it serves, as
        ``lockstep-<engine>`` (in the order of those engines); a twin no engine
        uses under its own name.
    """
    pairs = dict(_infer_twins(runs) if twins is None else twins)
    out: list[LoggedRun] = []
    for r in runs:
        if not _is_twin(r):
            out.append(LoggedRun(r.simulator, r))
            continue
        engines = [e for e, tw in pairs.items() if tw == r.simulator]
        if not engines:
            out.append(LoggedRun(r.simulator, r))
        out += [LoggedRun(TWIN_PREFIX + e, r, e) for e in engines]
    return out


def _run_record(lr: LoggedRun, topics: list[str]) -> dict[str, Any]:
    run, tr = lr.run, lr.run.trajectory
    return {
        "simulator": lr.name,
        "run": run.simulator,
        "twin_of": lr.twin_of,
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


def _version() -> str:
    from xval.harness import __version__

    return __version__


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
    twins: Mapping[str, str] | None = None,
    layout: bool = False,
) -> Path:
    """Write one scenario's runs of every simulator into one MCAP file, atomically.

    Parameters
    ----------
    path : path-like
        Final file name (``.mcap``).  Written to a temporary file in the same folder,
        fsynced and renamed; on any exception the temporary file is removed and the error
        re-raised, so the final name never holds a truncated file.
    scenario : str
        Scenario name.
    runs : list of RunResult
        One per simulator and lock-step twin; runs without a trajectory get no topics but
        are listed in the ``xval.simulators`` metadata record; partial trajectories are
        logged as far as they go.
    desc : RobotDescription
        The robot (joint and link names, D-H chain, ``op``, link inertia).
    reference : str
        Simulator whose trajectory the ``/<sim>/error`` topics subtract.
    metadata : dict
        Run configuration; stored as metadata record ``xval.run``: a ``str`` value verbatim
        (callers pass ready-made JSON text), any other value as its JSON text.
    attachments : dict of str to bytes
        Files to attach (media type guessed from the name, e.g. ``application/json``).
    engine_steps : bool
        Also write ``/<sim>/joint_states_fine`` from ``fine_t``/``fine_x`` where present.
    twins : mapping of str to str, optional
        ``{engine: twin simulator}``: which twin each engine was compared with; inferred
        from the runs when not given.  Each twin is logged as ``lockstep-<engine>``.
    layout : bool
        Also write the Foxglove layout ``<stem>.foxglove-layout.json`` next to the file
        (:mod:`xval.harness.foxglove_layout`), made from the written file's channels.

    Returns
    -------
    pathlib.Path
        The final path.
    """
    final = Path(path)
    metadata = dict(metadata or {})
    attachments = dict(attachments or {})
    log = scenario_log(scenario, runs, desc, reference=reference, engine_steps=engine_steps, twins=twins)
    # mcap-python writes a zero-length SummaryOffset for every enabled but empty summary
    # group, which `pymcap-cli doctor` reports as an error: enable only non-empty groups.
    index = _index(log, bool(attachments))
    gc_was_enabled = gc.isenabled()
    gc.disable()  # see scenario_log
    try:
        with atomic_open(final, "wb") as f:
            _write(f, scenario, log.channels, log.messages, metadata, log.header, attachments, index)
    finally:
        if gc_was_enabled:
            gc.enable()
    if layout:
        from xval.harness.foxglove_layout import layout_of_log, write_layout

        write_layout(final, layout_of_log(log.channels, log.header, log.messages))
    return final


@dataclass(frozen=True)
class ScenarioLog:
    """One scenario's log before it is written: what the MCAP file and the live view send.

    Attributes
    ----------
    channels : list of (topic, schema name)
        In simulator order, then topic order.
    messages : list of Message
        ``(log time ns, topic, JSON bytes)``, sorted by log time (stable).
    header : dict of str to str
        The ``xval.simulators`` metadata record: scenario, reference, format, runs, joints, frames.
    """

    channels: list[tuple[str, str]]
    messages: list[Message]
    header: dict[str, str]


def scenario_log(
    scenario: str, runs: list[RunResult], desc: Any, *, reference: str = "reference",
    engine_steps: bool = False, twins: Mapping[str, str] | None = None,
) -> ScenarioLog:
    """The channels, messages and header record of one scenario (see :func:`write_scenario_mcap`)."""
    chain = numeric_chain(desc)
    shapes = link_shapes(desc, chain)
    joint_names = [f"q{i + 1}" for i in range(len(desc.joints))]
    ref_run = next((r for r in runs if r.simulator == reference and r.trajectory is not None), None)
    ref = ref_run.trajectory if ref_run is not None else None

    # ~10^5 short-lived objects, no cycles: the cyclic GC would only rescan the caller's
    # (large, e.g. sympy) heap over and over.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        channels: list[tuple[str, str]] = []
        messages: list[Message] = []
        records = []
        for lr in logged_runs(runs, twins):
            tr = lr.run.trajectory
            if tr is None or np.asarray(tr.t).shape[0] == 0:
                records.append(_run_record(lr, []))
                continue
            ch, ms = simulator_messages(lr.name, tr, desc, chain, joint_names, shapes, ref, reference, engine_steps)
            channels += ch
            messages += ms
            records.append(_run_record(lr, [c for c, _ in ch]))
        # stable sort: same instant → simulators in run order, topics in their order
        messages.sort(key=lambda m: m[0])

        header = {"scenario": scenario, "reference": reference, "format": "xval.mcap/1",
                  "runs": _json_text(records), "joints": _json_text(joint_names),
                  "frames": _json_text(["world"] + [link.name for link in desc.links])}
        return ScenarioLog(channels, messages, header)
    finally:
        if gc_was_enabled:
            gc.enable()


def _write(
    f: Any,
    scenario: str,
    channels: list[tuple[str, str]],
    messages: list[Message],
    metadata: dict[str, Any],
    simulators: dict[str, str],
    attachments: dict[str, bytes],
    index: IndexType,
) -> None:
    """Write the prepared channels, messages, metadata records and attachments to the open file ``f``."""
    w = _start(f, scenario, channels, messages, index)
    _finish(w, messages, metadata, simulators, attachments)


def _start(f: Any, scenario: str, channels: list[tuple[str, str]], messages: list[Message], index: IndexType) -> Writer:
    """Open the MCAP writer on ``f`` and write the channels and messages (the records that depend on the runs only)."""
    w = Writer(
        f, chunk_size=CHUNK_SIZE, compression=COMPRESSION, index_types=index, repeat_channels=bool(channels),
        repeat_schemas=bool(channels), enable_data_crcs=True,
    )
    w.start(profile=PROFILE, library=f"xval-harness/{_version()}; {LIBRARY_IDENTIFIER}")
    schema_ids: dict[str, int] = {}
    channel_ids: dict[str, int] = {}
    for topic, schema in channels:
        if schema not in schema_ids:
            schema_ids[schema] = w.register_schema(name=schema, encoding="jsonschema", data=schema_bytes(schema))
        if topic in channel_ids:
            raise ValueError(f"two runs publish on {topic}: simulator names must be unique")
        channel_ids[topic] = w.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_ids[schema],
            metadata={"simulator": topic.split("/")[1], "scenario": scenario},
        )
    if not _add_messages_bulk(w, channel_ids, messages):
        seq: Counter[str] = Counter()
        add = w.add_message
        for ns, topic, data in messages:
            add(channel_id=channel_ids[topic], log_time=ns, data=data, publish_time=ns, sequence=seq[topic])
            seq[topic] += 1
    return w


def _finish(w: Writer, messages: list[Message], metadata: dict[str, Any], simulators: dict[str, str], attachments: dict[str, bytes]) -> None:
    """Write the metadata records and attachments after the messages, and the summary."""
    w.add_metadata(RUN_METADATA, {str(k): v if isinstance(v, str) else _json_text(v) for k, v in metadata.items()})
    w.add_metadata(RUNS_METADATA, simulators)
    start = messages[0][0] if messages else 0
    now = time.time_ns()
    for name, data in attachments.items():
        media = mimetypes.guess_type(name)[0] or "application/octet-stream"
        w.add_attachment(create_time=now, log_time=start, name=name, media_type=media, data=bytes(data))
    w.finish()


def _index(log: ScenarioLog, attach: bool) -> IndexType:
    """The summary groups to write: only non-empty ones (see :func:`write_scenario_mcap`)."""
    index = IndexType.METADATA
    if log.messages:
        index |= IndexType.CHUNK | IndexType.MESSAGE
    if attach:
        index |= IndexType.ATTACHMENT
    return index
