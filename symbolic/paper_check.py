"""The paper check: derived base parameters beside Table 3 and eq. (7) as printed.

The printed relations live in a data file (``robots/hoshino_furuta_table3.toml``)
and are never used to derive anything.  Each one is compared with the derived
expression of the named base parameter of the like-for-like description
(the paper's own inertia of the rod): ``expand(derived - printed) == 0``.

The relations file holds an optional ``source`` (text) and a non-empty list
of ``[[relations]]`` tables, each with the text fields ``name`` (unique),
``base`` and ``printed`` (a formula over the description's parameters), and
an optional ``finding``: one sentence saying what the derivation found about
the relation (why the printed form differs), shown beside the check.
Anything else is refused with a :class:`DescriptionError` naming the file and
the field.  The derived expressions are read back from the cache's text by the
safe formula parser; nothing is ever ``eval``-ed.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

from xval.symbolic.description import RobotDescription, load_description
from xval.symbolic.errors import DescriptionError
from xval.symbolic.expressions import ExpressionProblem, parse_formula

_TOP_KEYS = ("source", "relations")
_RELATION_KEYS = ("name", "base", "printed")
_OPTIONAL_KEYS = ("finding",)


@dataclass(frozen=True)
class Relation:
    """One printed relation: ``base`` (a derived base parameter) = ``printed``."""

    name: str
    base: str
    printed: sp.Expr
    finding: str = ""


def _referenced_file(desc_path: Path, key: str, name: str) -> Path:
    """The file a ``[paper]`` entry names, which must exist (else the description's field is wrong)."""
    path = desc_path.parent / name
    if not path.is_file():
        why = "is a folder" if path.is_dir() else "does not exist"
        raise DescriptionError(str(desc_path), f"paper.{key}", f"{path} {why}; give a file name relative to this description")
    return path


def load_relations(path: Path, desc: RobotDescription) -> list[Relation]:
    """Read and check a relations file against the parameters of ``desc``.

    Raises
    ------
    DescriptionError
        Naming ``path`` and the offending field.
    """
    fail = lambda field, expected: DescriptionError(str(path), field, expected)  # noqa: E731
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise fail("(file)", f"cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise fail("(file)", f"expected UTF-8 text; byte {raw[exc.start]:#04x} at offset {exc.start} is not") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise fail("(file)", f"expected TOML: {exc}") from None
    for key in data:
        if key not in _TOP_KEYS:
            raise fail(key, f"unknown key; a relations file holds {' and '.join(_TOP_KEYS)}")
    if "source" in data and not isinstance(data["source"], str):
        raise fail("source", f"expected text naming where the relations are printed, got {type(data['source']).__name__}")
    rels = data.get("relations")
    if not isinstance(rels, list) or not rels:
        got = "nothing" if rels is None else ("an empty list" if rels == [] else type(rels).__name__)
        raise fail("relations", f"expected one or more [[relations]] tables with name, base and printed; got {got}")
    out: list[Relation] = []
    seen: set[str] = set()
    for k, rel in enumerate(rels):
        where = f"relations[{k}]"
        if not isinstance(rel, dict):
            raise fail(where, f"expected a table with name, base and printed, got {type(rel).__name__}")
        for key in rel:
            if key not in _RELATION_KEYS + _OPTIONAL_KEYS:
                raise fail(f"{where}.{key}", f"unknown key; a relation holds {', '.join(_RELATION_KEYS)} and optionally {', '.join(_OPTIONAL_KEYS)}")
        for key in _RELATION_KEYS:
            if key not in rel:
                raise fail(f"{where}.{key}", "missing; every relation needs name, base and printed")
            if not isinstance(rel[key], str):
                raise fail(f"{where}.{key}", f"expected text, got {type(rel[key]).__name__}" + (" (write the formula in quotes)" if key == "printed" else ""))
        finding = rel.get("finding", "")
        if not isinstance(finding, str) or ("finding" in rel and not finding.strip()):
            got = "empty text" if isinstance(finding, str) else type(finding).__name__
            raise fail(f"{where}.finding", f"expected one sentence of text saying what the derivation found, got {got}; or leave the key out")
        if rel["name"] in seen:
            raise fail(f"{where}.name", f"{rel['name']!r} is used twice; give each relation its own name")
        seen.add(rel["name"])
        try:
            printed = parse_formula(rel["printed"], desc.symbols)
        except ExpressionProblem as exc:
            raise fail(f"{where}.printed", str(exc)) from None
        out.append(Relation(rel["name"], rel["base"], printed, " ".join(finding.split())))
    return out


def _derived_expressions(meta: dict, desc: RobotDescription) -> dict[str, sp.Expr]:
    """The derived base parameters by name, parsed from the cached text by the safe formula parser.

    An expression beyond the parser's bounds (made for hand-written formulas)
    is taken from a fresh symbolic grouping of ``desc`` instead.
    """
    try:
        return {p["name"]: parse_formula(p["expression"], desc.symbols) for p in meta["base_parameters"]}
    except ExpressionProblem:
        from xval.symbolic.base_parameters import derive_base_parameters

        return {p.name: p.expression for p in derive_base_parameters(desc).parameters}


def paper_check(desc_path: str | Path) -> list[dict]:
    """Relation-by-relation comparison for a description that declares ``[paper]``.

    Returns
    -------
    list of dict
        ``{name, base, printed, derived, agrees, difference, finding,
        like_for_like}`` per printed relation (``finding``: the relations
        file's sentence, or ""; ``like_for_like``: the file name of the
        description the relations were checked on); empty if the
        description declares no paper relations.
    """
    from xval.symbolic.model import load_model

    desc_path = Path(desc_path)
    desc = load_description(desc_path)
    if "relations" not in desc.paper:
        return []
    target = _referenced_file(desc_path, "like_for_like", desc.paper["like_for_like"]) if "like_for_like" in desc.paper else desc_path
    rel_path = _referenced_file(desc_path, "relations", desc.paper["relations"])
    tdesc = desc if target == desc_path else load_description(target)
    relations = load_relations(rel_path, tdesc)  # checked before any derivation
    derived = _derived_expressions(load_model(target).meta, tdesc)
    out: list[dict] = []
    for rel in relations:
        d = derived.get(rel.base)
        if d is None:
            out.append({"name": rel.name, "base": rel.base, "printed": str(rel.printed), "derived": None, "agrees": False, "difference": "no such derived base parameter",
                        "finding": rel.finding, "like_for_like": target.name})
            continue
        diff = sp.expand(d - rel.printed)
        out.append(
            {
                "name": rel.name,
                "base": rel.base,
                "printed": str(rel.printed),
                "derived": str(d),
                "agrees": diff == 0,
                "difference": "" if diff == 0 else f"derived - printed = {diff}",
                "finding": rel.finding,
                "like_for_like": target.name,
            }
        )
    return out


@dataclass(frozen=True)
class PaperNotes:
    """What a page says beside the paper check, read from the files without deriving anything.

    ``like_for_like``: the file name of the description the relations are
    checked on (None: the description itself); ``findings``: relation name ->
    the relations file's ``finding`` sentence.
    """

    like_for_like: str | None
    findings: dict[str, str]


def paper_notes(desc_path: str | Path) -> PaperNotes:
    """The like-for-like file and the findings of a description's ``[paper]`` relations (empty when it has none).

    Raises
    ------
    DescriptionError
        As :func:`paper_check` does, for a missing or malformed file.
    """
    desc_path = Path(desc_path)
    desc = load_description(desc_path)
    if "relations" not in desc.paper:
        return PaperNotes(None, {})
    lfl = desc.paper.get("like_for_like")
    target = _referenced_file(desc_path, "like_for_like", lfl) if lfl else desc_path
    tdesc = desc if target == desc_path else load_description(target)
    rels = load_relations(_referenced_file(desc_path, "relations", desc.paper["relations"]), tdesc)
    return PaperNotes(target.name if lfl else None, {r.name: r.finding for r in rels if r.finding})
