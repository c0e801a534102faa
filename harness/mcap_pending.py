"""One scenario's MCAP file prepared in a forked worker while ``xval compare`` goes on.

The worker builds the log and writes every message into memory while the
other scenarios still run; the records that need the finished run come last
(:meth:`PendingMcap.submit`).  The file holds the records
:func:`xval.harness.mcap_write.write_scenario_mcap` writes; the worker also
writes what is made from the same runs alone: the file's Foxglove layout and,
when asked, the scenario's run files (:func:`xval.harness.run_files.write_run_files`).
"""

from __future__ import annotations

import gc
import io
import multiprocessing as mp
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from xval.harness.atomic import atomic_open
from xval.harness.isolation import heartbeat
from xval.harness.mcap_write import _finish, _index, _start, scenario_log, write_scenario_mcap
from xval.harness.results import RunResult
from xval.harness.run_files import write_run_files

__all__ = ["PendingMcap"]

#: A waiting worker's heartbeat interval, s: far below isolation.STALL_S, and sparse enough that
#: the beats of hours of waiting fit in the pipe the parent drains only at the end.
_WAIT_BEAT_S = 10.0


class PendingMcap:
    """One scenario's MCAP file, prepared in a forked worker while the caller goes on.

    The worker (:func:`xval.harness.isolation.start_isolated`) inherits the runs,
    builds the scenario's log and writes every message into memory at once; the
    records that need the finished run (the ``xval.run`` metadata, the
    attachments) and the file's name are sent by :meth:`submit`, and
    :meth:`result` waits for the file.  The file holds the same records, in the
    same order, as :func:`write_scenario_mcap` with the same arguments writes.
    With isolation off (``XVAL_IN_PROCESS=1``, inside a worker) everything runs in
    :meth:`result`, in this process, and so it does when the worker dies.

    Parameters
    ----------
    scenario, runs, desc, reference, engine_steps, twins
        As for :func:`write_scenario_mcap`.
    attach : bool
        Whether :meth:`submit` will be given attachments (the summary's
        attachment index is written only then).
    """

    def __init__(self, scenario: str, runs: list[RunResult], desc: Any, *, reference: str = "reference",
                 engine_steps: bool = False, twins: Mapping[str, str] | None = None, attach: bool = True) -> None:
        from xval.harness.isolation import isolation_enabled, start_isolated

        self._args = (scenario, runs, desc, reference, engine_steps, twins, attach)
        self._job: Any = None
        self._sent: tuple[Path, dict[str, Any], dict[str, bytes], bool, Path | None] | None = None
        if isolation_enabled():
            ctx = mp.get_context("fork")
            reader, self._writer = ctx.Pipe(duplex=False)
            # the worker sends heartbeats while it waits for submit(): a worker silent for
            # isolation.STALL_S is hung, and result() then writes the file here
            self._job = start_isolated(_worker, reader, self._writer, *self._args)
            reader.close()

    def submit(self, path: str | os.PathLike[str], *, metadata: dict[str, Any] | None = None,
               attachments: dict[str, bytes] | None = None, layout: bool = False, run_folder: Path | None = None) -> None:
        """Send the file name, the ``xval.run`` metadata and the attachments (see :func:`write_scenario_mcap`).

        ``run_folder``: also write the runs' files there (:func:`xval.harness.run_files.write_run_files`).
        """
        attachments = dict(attachments or {})
        if bool(attachments) != self._args[-1]:
            raise ValueError(f"attachments {sorted(attachments)} given, but the log was started with attach={self._args[-1]}")
        self._sent = (Path(path), dict(metadata or {}), attachments, layout, run_folder)
        if self._job is not None:
            try:
                self._writer.send((str(path), self._sent[1], attachments, layout, run_folder))
            except OSError:  # the worker has already ended: result() says why
                pass
            self._writer.close()

    def result(self) -> Path:
        """Wait for the file (written atomically) and return its path; the worker's exception is raised here."""
        if self._sent is None:
            raise RuntimeError("PendingMcap.result() before submit()")
        final, metadata, attachments, layout, run_folder = self._sent
        if self._job is not None:
            from xval.harness.isolation import EngineFailed

            try:
                self._job.result()
            except EngineFailed:  # the worker died (a native crash): written here, as without it
                self._job = None
        if self._job is None:
            scenario, runs, desc, reference, engine_steps, twins, _ = self._args
            write_scenario_mcap(final, scenario, runs, desc, reference=reference, metadata=metadata, attachments=attachments,
                                engine_steps=engine_steps, twins=twins, layout=layout)
            if run_folder is not None:
                write_run_files(run_folder, runs, desc)
        return final

    def cancel(self) -> None:
        """Stop the worker if it still runs (the file is not written)."""
        if self._job is not None:
            self._job.cancel()
            self._writer.close()


def _worker(reader: Any, writer: Any, scenario: str, runs: list[RunResult], desc: Any, reference: str, engine_steps: bool,
            twins: Mapping[str, str] | None, attach: bool) -> str:
    """The worker side of :class:`PendingMcap`: the messages first, then, once sent, the rest and the file."""
    writer.close()  # the parent's end: EOF here when the parent is gone
    gc.disable()  # see scenario_log; this process ends after the file
    log = scenario_log(scenario, runs, desc, reference=reference, engine_steps=engine_steps, twins=twins)
    buf = io.BytesIO()
    w = _start(buf, scenario, log.channels, log.messages, _index(log, attach))
    while not reader.poll(_WAIT_BEAT_S):  # idle until submit(), saying so (the parent drains the beats at the end)
        heartbeat()
    path, metadata, attachments, layout, run_folder = reader.recv()
    _finish(w, log.messages, metadata, log.header, attachments)
    with atomic_open(path, "wb") as f:
        f.write(buf.getbuffer())
    if layout:
        from xval.harness.foxglove_layout import layout_of_log, write_layout

        write_layout(path, layout_of_log(log.channels, log.header, log.messages))
    if run_folder is not None:
        write_run_files(run_folder, runs, desc)
    return path
