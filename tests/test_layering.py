"""Generic code names no engine, robot, parameter or paper.

Facts about an engine live in its adapter and its registry entry
(``harness/engines/``); facts about a robot live in its bundle (the
description under ``symbolic/robots/`` and its model folders).  This test
reads every other module of ``harness/`` with :mod:`ast` and fails on:

* a string literal or identifier that is an engine name or an engine's
  Python module (from the registry);
* a string literal that is a robot's name or one of its parameter names
  (from the committed descriptions);
* the paper's authors, title words or table/list labels, anywhere outside
  comments and docstrings.

Comments and docstrings may cite the paper and name engines: they explain,
they do not decide.
"""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

from xval.harness.engines.registry import ENGINES

ROOT = Path(__file__).resolve().parent.parent
HARNESS = ROOT / "harness"
ROBOTS = ROOT / "symbolic" / "robots"
PAPER_WORDS = {"hoshino", "furuta", "matx", "table3"}
PAPER_PATTERNS = [re.compile(p, re.I) for p in (r"\blist\s*[0-9]\b", r"\btable\s*[0-9]\b", r"\beq\.?\s*\(?[0-9]\)?")]


def _generic_modules() -> list[Path]:
    return sorted(p for p in HARNESS.rglob("*.py") if "engines" not in p.relative_to(HARNESS).parts)


def _is_format_writer(path: Path) -> bool:
    """The exporters write a format (MJCF is MuJoCo's own): its tags may carry the engine's name."""
    return "export" in path.relative_to(HARNESS).parts


def _engine_words() -> set[str]:
    words = set()
    for e in ENGINES:
        words |= {e.name, e.module}
    return words


def _robot_literals() -> set[str]:
    """Names a robot's bundle defines: the robot and its parameters (two characters or more: 'l' is too common a word).

    Joint and link names are left out: they are ordinary words ("tool",
    "column") that generic code uses for other things.
    """
    names: set[str] = set()
    for f in ROBOTS.glob("*.toml"):
        data = tomllib.loads(f.read_text())
        robot = data.get("robot")
        if not isinstance(robot, dict):
            continue
        names.add(str(robot.get("name")))
        names |= {str(k) for k in data.get("parameters", {})}
    return {n for n in names if len(n) >= 2 and n != "None"}


def _docstring_nodes(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
                out.add(id(body[0].value))
    return out


def _offences(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    docs = _docstring_nodes(tree)
    engines = _engine_words()
    robot = _robot_literals()
    found: list[str] = []
    for node in ast.walk(tree):
        where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            s = node.value
            words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", s.lower()))
            if (s in engines or words & engines) and not _is_format_writer(path):
                found.append(f"{where}: engine name in {s!r}")
            if s in robot:
                found.append(f"{where}: robot name {s!r}")
            if words & PAPER_WORDS or any(p.search(s) for p in PAPER_PATTERNS):
                found.append(f"{where}: paper reference in {s!r}")
        elif isinstance(node, ast.Name) and node.id.lower() in engines:
            found.append(f"{where}: identifier {node.id}")
        elif isinstance(node, ast.Attribute) and node.attr.lower() in engines:
            found.append(f"{where}: attribute .{node.attr}")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            for m in mods:
                if m.split(".")[0] in engines:
                    found.append(f"{where}: imports {m}")
    return found


@pytest.mark.parametrize("path", _generic_modules(), ids=lambda p: str(p.relative_to(HARNESS)))
def test_generic_module_names_no_engine_robot_or_paper(path: Path) -> None:
    offences = _offences(path)
    assert not offences, "facts belong in the engine registry or the robot's bundle:\n" + "\n".join(offences)


def test_the_search_finds_what_it_looks_for(tmp_path: Path) -> None:
    """The checker itself: a module that names an engine, a robot parameter and the paper is caught on each."""
    e = ENGINES[0]
    bad = tmp_path / "bad.py"
    bad.write_text(f'"""Docstrings may cite {e.name} and Hoshino."""\nX = "{e.name}"\nY = "rho"\nZ = "see Table 3"\n')
    # not under harness/, so give it a path inside ROOT for the relative name
    target = HARNESS / "_layering_probe_tmp.py"
    target.write_text(bad.read_text())
    try:
        offences = _offences(target)
    finally:
        target.unlink()
    kinds = " ".join(offences)
    assert "engine name" in kinds and "paper reference" in kinds
    assert any("robot name 'rho'" in o for o in offences)
    assert not any(":1:" in o for o in offences), "docstrings are allowed to cite"
