"""Helpers for the engine tests: skip-or-fail on a missing engine, capture C-level output."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from harness.engines import _adapter_class
from symbolic.description import RobotDescription, load_description
from symbolic.errors import EngineUnavailable

REPO = Path(__file__).resolve().parents[1]
DESCRIPTION = REPO / "symbolic" / "robots" / "scara_pendulum.toml"


def require_engine(name: str) -> None:
    """Skip the test when engine ``name`` cannot be imported; fail instead when ``CI=true``."""
    try:
        _adapter_class(name)
    except EngineUnavailable as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"engine {name} is required on CI: {exc}")
        pytest.skip(str(exc))


def pendulum() -> RobotDescription:
    """The committed SCARA-pendulum description."""
    return load_description(DESCRIPTION)


@dataclass
class Captured:
    """Text written to file descriptors 1 and 2 while capturing."""

    text: str = ""


@contextlib.contextmanager
def capture_fds() -> Iterator[Captured]:
    """Redirect OS-level stdout and stderr (C and C++ prints included) to a temp file."""
    out = Captured()
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield out
        finally:
            libc.fflush(None)
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            out.text = tmp.read().decode("utf-8", "replace")
