"""MuJoCo's warnings, routed to the engine whose call raised them.

MuJoCo's warnings ("Nan, Inf or huge value in QACC ...") go through a user
warning handler installed when this module is imported (the adapter,
:mod:`xval.harness.engines.mujoco`, imports it): each is kept by the engine
whose call raised it (inside its :class:`Collecting` context) and listed in
its ``info()["warnings"]`` (so in the run's report), instead of being printed
and appended to ``MUJOCO_LOG.TXT`` in the current directory.  A warning
outside any engine's call goes to the adapter's logger.
"""

from __future__ import annotations

import logging
import threading

import mujoco

#: Warnings one engine keeps (MuJoCo warns once per kind until a reset, so a run holds a few).
MAX_WARNINGS = 100

# the adapter's logger, as before this module was split from it: a user's logging
# configuration for xval.harness.engines.mujoco still governs these messages
_LOG = logging.getLogger("xval.harness.engines.mujoco")
_SINK = threading.local()  # .current: the list of the engine whose MuJoCo call is running


def _on_warning(msg: str) -> None:
    """MuJoCo's user warning handler: the message to the running engine, else to the logger."""
    sink = getattr(_SINK, "current", None)
    if sink is None:
        _LOG.warning("MuJoCo: %s", msg)
    elif len(sink) < MAX_WARNINGS:
        sink.append(str(msg))


# Without a handler MuJoCo prints each warning and appends it to MUJOCO_LOG.TXT
# in the current directory (mju_writeLog); with one it does neither.
mujoco.set_mju_user_warning(_on_warning)


class Collecting:
    """Context: MuJoCo warnings raised inside go to ``sink`` (this thread only)."""

    __slots__ = ("sink", "prev")

    def __init__(self, sink: list[str]) -> None:
        self.sink = sink

    def __enter__(self) -> None:
        self.prev = getattr(_SINK, "current", None)
        _SINK.current = self.sink

    def __exit__(self, *exc: object) -> None:
        _SINK.current = self.prev
