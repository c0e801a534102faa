"""The paper check: derived base parameters beside Table 3 and eq. (7) as printed.

The printed relations live in a data file (``robots/hoshino_furuta_table3.toml``)
and are never used to derive anything.  Each one is compared with the derived
expression of the named base parameter of the like-for-like description
(the paper's own inertia of the rod): ``expand(derived - printed) == 0``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import sympy as sp

from symbolic.description import load_description
from symbolic.errors import DescriptionError
from symbolic.expressions import ExpressionProblem, parse_formula


def paper_check(desc_path: str | Path) -> list[dict]:
    """Relation-by-relation comparison for a description that declares ``[paper]``.

    Returns
    -------
    list of dict
        ``{name, base, printed, derived, agrees, difference}`` per printed
        relation; empty if the description declares no paper relations.
    """
    from symbolic.model import load_model

    desc_path = Path(desc_path)
    desc = load_description(desc_path)
    if "relations" not in desc.paper:
        return []
    target = desc_path.parent / desc.paper.get("like_for_like", desc_path.name)
    rel_path = desc_path.parent / desc.paper["relations"]
    tdesc = load_description(target)
    model = load_model(target)
    try:
        relations = tomllib.loads(rel_path.read_text())["relations"]
    except (OSError, tomllib.TOMLDecodeError, KeyError) as exc:
        raise DescriptionError(str(rel_path), "relations", f"expected a readable list of [[relations]]: {exc}") from None
    derived = {p["name"]: eval_srepr(p["srepr"]) for p in model.meta["base_parameters"]}
    syms = {str(s): s for s in tdesc.symbols.values()}
    out: list[dict] = []
    for k, rel in enumerate(relations):
        try:
            printed = parse_formula(rel["printed"], tdesc.symbols)
        except ExpressionProblem as exc:
            raise DescriptionError(str(rel_path), f"relations[{k}].printed", str(exc)) from None
        base = rel["base"]
        d = derived.get(base)
        if d is None:
            out.append({"name": rel["name"], "base": base, "printed": str(printed), "derived": None, "agrees": False, "difference": "no such derived base parameter"})
            continue
        d = d.xreplace({sp.Symbol(k2, real=True): v for k2, v in syms.items()})
        diff = sp.expand(d - printed)
        out.append(
            {
                "name": rel["name"],
                "base": base,
                "printed": str(printed),
                "derived": str(d),
                "agrees": diff == 0,
                "difference": "" if diff == 0 else f"derived - printed = {diff}",
            }
        )
    return out


def eval_srepr(text: str) -> sp.Expr:
    """Rebuild an expression from ``sympy.srepr`` output (written by xval itself)."""
    ns = {name: getattr(sp, name) for name in ("Symbol", "Integer", "Rational", "Float", "Add", "Mul", "Pow", "pi", "sin", "cos", "sqrt")}
    return eval(text, {"__builtins__": {}}, ns)  # noqa: S307 - the cache's own output, hash-verified
