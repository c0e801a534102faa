"""Malformed paper-relation files: a DescriptionError naming the file and the field, never a traceback.

Each case copies the paper's description next to a relations file of its own
and runs ``paper_check`` (and, for the first cases, ``xval derive``).  The
cached derived expressions are read back by the safe formula parser: the
paper check works with ``eval`` removed from the builtins.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from xval.harness.cli import main
from xval.symbolic.errors import DescriptionError
from xval.symbolic.model import ROBOTS
from xval.symbolic.paper_check import paper_check

PAPER = ROBOTS / "scara_pendulum_paper.toml"
RELATIONS = "hoshino_furuta_table3.toml"  # the name the description's [paper] table gives
GOOD = '[[relations]]\nname = "J\'zz3"\nbase = "ZZR3"\nprinted = "rho*l^3/3"\n'


def _setup(tmp_path: Path, relations: bytes | str | None) -> tuple[Path, Path]:
    desc = tmp_path / PAPER.name
    shutil.copy(PAPER, desc)
    rel = tmp_path / RELATIONS
    if relations is not None:
        rel.write_bytes(relations.encode() if isinstance(relations, str) else relations)
    return desc, rel


#: id -> (file content, the field the error must name)
CASES: dict[str, tuple[bytes | str | None, str]] = {
    "missing printed": ('[[relations]]\nname = "J\'zz3"\nbase = "ZZR3"\n', "relations[0].printed"),
    "printed is a number": ('[[relations]]\nname = "J\'zz3"\nbase = "ZZR3"\nprinted = 3\n', "relations[0].printed"),
    "printed is a list": ('[[relations]]\nname = "x"\nbase = "ZZR3"\nprinted = ["rho"]\n', "relations[0].printed"),
    "printed is empty": ('[[relations]]\nname = "x"\nbase = "ZZR3"\nprinted = ""\n', "relations[0].printed"),
    "printed names an unknown symbol": ('[[relations]]\nname = "x"\nbase = "ZZR3"\nprinted = "rho*zz"\n', "relations[0].printed"),
    "printed is code": ('[[relations]]\nname = "x"\nbase = "ZZR3"\nprinted = "__import__(\'os\')"\n', "relations[0].printed"),
    "relations is a string": ('relations = "ZZR3 = rho*l^3/3"\n', "relations"),
    "relations is a table": ('[relations]\nname = "x"\n', "relations"),
    "relations is empty": ("relations = []\n", "relations"),
    "relations missing": ('source = "a paper"\n', "relations"),
    "relation is a number": ("relations = [1, 2]\n", "relations[0]"),
    "second relation broken": (GOOD + '[[relations]]\nname = "y"\nprinted = "rho"\n', "relations[1].base"),
    "missing name": ('[[relations]]\nbase = "ZZR3"\nprinted = "rho"\n', "relations[0].name"),
    "name is a number": ('[[relations]]\nname = 7\nbase = "ZZR3"\nprinted = "rho"\n', "relations[0].name"),
    "base is a table": ('[[relations]]\nname = "x"\nprinted = "rho"\n[relations.base]\nk = 1\n', "relations[0].base"),
    "unknown key in a relation": ('[[relations]]\nname = "x"\nbase = "ZZR3"\nprinted = "rho"\nprintd = "rho"\n', "relations[0].printd"),
    "unknown top-level key": (GOOD + "\n[extra]\nk = 1\n", "extra"),
    "source is a number": ("source = 1\n" + GOOD, "source"),
    "duplicate names": (GOOD + GOOD, "relations[1].name"),
    "not UTF-8": (b'[[relations]]\nname = "J\xe9zz"\nbase = "ZZR3"\nprinted = "rho"\n', "(file)"),
    "binary": (bytes(range(256)), "(file)"),
    "not TOML": ("[[relations]\nname = \n", "(file)"),
    "empty file": ("", "relations"),
}


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_malformed_relations_name_file_and_field(tmp_path, case):
    content, field = CASES[case]
    desc, rel = _setup(tmp_path, content)
    with pytest.raises(DescriptionError) as exc:
        paper_check(desc)
    assert exc.value.file == str(rel), exc.value
    assert exc.value.field == field, exc.value
    assert str(rel) in str(exc.value) and field in str(exc.value)


def test_missing_relations_file_names_the_description_field(tmp_path):
    desc, rel = _setup(tmp_path, None)
    with pytest.raises(DescriptionError) as exc:
        paper_check(desc)
    assert exc.value.file == str(desc) and exc.value.field == "paper.relations", exc.value
    assert RELATIONS in str(exc.value)


def test_relations_path_that_is_a_folder(tmp_path):
    desc, rel = _setup(tmp_path, None)
    rel.mkdir()
    with pytest.raises(DescriptionError) as exc:
        paper_check(desc)
    assert exc.value.field == "paper.relations" and exc.value.file == str(desc), exc.value


@pytest.mark.parametrize("case", ["missing printed", "printed is a number", "relations is a string", "not UTF-8"])
def test_derive_exits_2_with_one_line(tmp_path, capsys, case):
    desc, rel = _setup(tmp_path, CASES[case][0])
    with pytest.raises(SystemExit) as exc:
        main(["derive", str(desc)])
    out, err = capsys.readouterr()
    assert exc.value.code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("xval: error:") and str(rel) in lines[0], err
    assert "Traceback" not in out + err


def test_a_good_relations_file_is_checked(tmp_path):
    desc, _ = _setup(tmp_path, GOOD + '[[relations]]\nname = "wrong"\nbase = "ZZR3"\nprinted = "rho*l^3/4"\n')
    rows = paper_check(desc)
    assert [(r["name"], r["agrees"]) for r in rows] == [("J'zz3", True), ("wrong", False)]
    assert rows[1]["difference"] == "derived - printed = l**3*rho/12"


def test_paper_check_needs_no_eval(tmp_path, monkeypatch):
    """The derived expressions come from the cache as text: they are parsed, never evaluated."""
    import xval.symbolic.paper_check as module

    desc, _ = _setup(tmp_path, (ROBOTS / RELATIONS).read_bytes())

    def no_eval(*a, **k):
        raise AssertionError("eval was called")

    # the module's own globals shadow the builtins for every call made from it (not scipy's namedtuple)
    monkeypatch.setattr(module, "eval", no_eval, raising=False)
    monkeypatch.setattr(module, "exec", no_eval, raising=False)
    rows = paper_check(desc)
    assert len(rows) == 8
    assert {r["name"] for r in rows if not r["agrees"]} == {"J'zz2"}  # the paper's misprint, as before


def test_paper_check_calls_no_eval_in_its_source():
    import xval.symbolic.paper_check as module

    tree = ast.parse(Path(module.__file__).read_text())
    calls = [n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]
    assert not {"eval", "exec", "compile"} & set(calls)
