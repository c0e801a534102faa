"""JUnit XML for CI systems: the typed test cases of a command and their writer.

A command's results become :class:`Suite` objects holding :class:`Case`
objects (built in :mod:`xval.harness.junit_cases`); :func:`write_junit` writes
them as one ``<testsuites>`` document that validates against the Apache Ant
JUnit schema (windyroad ``JUnit.xsd``), the strictest of the widely used
JUnit schemas, so every CI consumer (GitHub, GitLab, Jenkins) reads it:

* ``<testsuites>`` carries no attributes; each ``<testsuite>`` carries
  ``name``, ``package``, ``id``, ``timestamp`` (UTC, no zone), ``hostname``,
  the counts and ``time`` and holds ``<properties>``, its test cases,
  ``<system-out>`` and ``<system-err>``;
* a failing case holds ``<failure message="lock-step gap 3.1e-07 rad >
  1e-08 rad" type="...">``; a skipped one ``<skipped message="...">``; the
  figure of a passing case is listed in its suite's ``<system-out>`` (the
  schema allows no output inside a test case).

The file is written atomically (:mod:`xval.harness.atomic`).  :func:`check_junit_path`
is called before a command starts: a path that cannot be written, or an
existing file that is not a JUnit report written by xval, is refused with
exit 2 and nothing is run.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
import socket
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from xval.harness.atomic import write_bytes
from xval.harness.errors import UsageError
Outcome = Literal["passed", "failure", "skipped"]
#: The ``<property>`` that marks a JUnit file as written by xval (xval overwrites only such a file).
GENERATOR = "generator"
#: Characters XML 1.0 cannot hold (engine output may carry terminal escapes).
_NOT_XML = re.compile("[^\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


@dataclass(frozen=True)
class Case:
    """One test case: one check of one engine in one scenario (or model, or fit).

    Attributes
    ----------
    classname : str
        ``xval.<command>.<scenario or group>.<engine>``.
    name : str
        The check, e.g. ``"lock-step gap"``.
    outcome : {"passed", "failure", "skipped"}
    message : str
        The figure and its tolerance (``"lock-step gap 3.1e-07 rad > 1e-08 rad"``),
        or why the case was skipped.
    kind : str
        ``type`` of a failure: ``tolerance``, ``regression``, ``engine-failed``, ...
    detail : str
        Longer text of a failure (every regressed figure, say).
    time_s : float
        Wall time of what the case measured, s (0 when not measured separately).
    """

    classname: str
    name: str
    outcome: Outcome
    message: str
    kind: str = "tolerance"
    detail: str = ""
    time_s: float = 0.0


@dataclass
class Suite:
    """One ``<testsuite>``: the cases of one command and scenario (or group)."""

    name: str
    cases: list[Case] = field(default_factory=list)

    def count(self, outcome: Outcome) -> int:
        """Number of cases with ``outcome``."""
        return sum(c.outcome == outcome for c in self.cases)


def _text(s: str) -> str:
    return _NOT_XML.sub("\ufffd", s)


def judged(classname: str, name: str, label: str, value: float | None, tol: float, unit: str = "", *, time_s: float = 0.0) -> Case:
    """A case that passes when ``value <= tol`` (a missing or non-finite value fails).

    The message reads ``"<label> <value> <unit> <= <tol> <unit>"`` (or ``>``).
    """
    u = f" {unit}" if unit else ""
    if value is None or not math.isfinite(value):
        return Case(classname, name, "failure", f"{label} not a finite number ({value}); tolerance {tol:g}{u}", time_s=time_s)
    ok = value <= tol
    return Case(classname, name, "passed" if ok else "failure", f"{label} {value:.3g}{u} {'<=' if ok else '>'} {tol:g}{u}", time_s=time_s)


def to_xml(suites: list[Suite], command: str, version: str) -> bytes:
    """The JUnit XML document of ``suites`` (UTF-8, with declaration)."""
    root = ET.Element("testsuites")
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%S")
    host = socket.gethostname() or "localhost"
    for i, s in enumerate(suites):
        el = ET.SubElement(root, "testsuite", {
            "name": s.name, "package": f"xval.{command}", "id": str(i), "timestamp": stamp, "hostname": host,
            "tests": str(len(s.cases)), "failures": str(s.count("failure")), "errors": "0", "skipped": str(s.count("skipped")),
            "time": f"{sum(c.time_s for c in s.cases):.3f}",
        })
        props = ET.SubElement(el, "properties")
        ET.SubElement(props, "property", {"name": GENERATOR, "value": f"xval {version}"})
        ET.SubElement(props, "property", {"name": "command", "value": f"xval {command}"})
        for c in s.cases:
            tc = ET.SubElement(el, "testcase", {"name": _text(c.name), "classname": _text(c.classname), "time": f"{max(c.time_s, 0.0):.3f}"})
            if c.outcome == "failure":
                ET.SubElement(tc, "failure", {"message": _text(c.message), "type": c.kind}).text = _text(c.detail or c.message)
            elif c.outcome == "skipped":
                ET.SubElement(tc, "skipped", {"message": _text(c.message)})
        ET.SubElement(el, "system-out").text = "\n".join(_text(f"{c.classname} {c.name}: {c.message}") for c in s.cases if c.outcome == "passed")
        ET.SubElement(el, "system-err").text = ""
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def written_by_xval(path: Path) -> bool:
    """True when ``path`` is a JUnit file that xval wrote (its suites carry xval's generator property)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return False
    suites = root.findall("testsuite") if root.tag == "testsuites" else []
    return bool(suites) and all(
        any(p.get("name") == GENERATOR and (p.get("value") or "").startswith("xval ") for p in s.iterfind("properties/property")) for s in suites
    )


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def check_junit_path(path: Path, out: Path | None = None) -> Path:
    """Refuse, before any work, a ``--junit`` path xval may not write (UsageError, exit 2).

    Refused: a folder; an existing file that is not a JUnit report written by
    xval (it is never overwritten); a file inside the run folder ``out``
    (which holds only the files of the run); a path whose nearest existing
    folder cannot be written.  Missing parent folders are created when the
    file is written.
    """
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"--junit {path}: is a folder; give a file name such as {path / 'junit.xml'}")
    if out is not None and _inside(path, Path(out)):
        raise UsageError(f"--junit {path}: lies inside the run folder {out}, which holds only the run's own files; write it next to it, e.g. {Path(out).parent / 'junit.xml'}")
    if path.exists():
        if not written_by_xval(path):
            raise UsageError(f"--junit {path}: exists and is not a JUnit report written by xval; xval does not overwrite it: give another path or remove the file")
        if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK):
            raise UsageError(f"--junit {path}: cannot be replaced (no write permission); give a writable path")
        return path
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise UsageError(f"--junit {path}: {folder} is a file, not a folder; give a path in a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"--junit {path}: the folder {folder} cannot be written; give a writable path")
    return path


def write_junit(path: Path, suites: list[Suite], command: str) -> Path:
    """Write ``suites`` as JUnit XML to ``path`` atomically (parent folders created)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("xval")
    except PackageNotFoundError:
        v = "unknown"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_bytes(path, to_xml(suites, command, v))
