"""A safe parser for the arithmetic expressions a robot description may hold.

Descriptions let a field be a number or a short formula over declared
parameters, e.g. ``"rho*l**3/12"``.  The text is parsed with :mod:`ast` and
rebuilt as a sympy expression node by node; nothing is ever ``eval``-ed, so a
hostile string cannot run code.
"""

from __future__ import annotations

import ast
import keyword
import math
import re
from collections.abc import Mapping

import sympy as sp

#: Functions a formula may call, by name.
FUNCTIONS: dict[str, object] = {
    "sqrt": sp.sqrt,
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
}
#: Constants a formula may name.
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}

#: Names that a parameter may not take: they clash with the generated code,
#: the joint variables or the formula language.
_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while casadi_real casadi_int main NULL".split()
)
_RESERVED_PREFIX = re.compile(r"^(q|qd|qdd|tau|x|u|dx)\d*$")


def identifier_problem(name: object) -> str | None:
    """Say why ``name`` cannot be a symbol name, or return None if it can.

    Parameters
    ----------
    name : object
        The candidate name, as read from the file.
    """
    if not isinstance(name, str):
        return f"a name must be text, got {type(name).__name__}"
    if not _IDENT.fullmatch(name):  # fullmatch: "$" alone lets a trailing newline through
        return (
            "a name must start with a letter and hold at most 32 letters, digits or underscores, "
            f"got {name!r}"
        )
    if keyword.iskeyword(name) or name in _C_KEYWORDS:
        return f"{name!r} is a Python or C keyword; choose another name"
    if name in FUNCTIONS or name in CONSTANTS or name in {"E", "I", "S", "N", "O", "Q"}:
        return f"{name!r} is reserved by the formula language; choose another name"
    if _RESERVED_PREFIX.match(name):
        return f"{name!r} is reserved for joint variables and signals; choose another name"
    return None


class ExpressionProblem(ValueError):
    """A formula could not be parsed; the message says why."""


_BINOPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


def parse_formula(text: str, symbols: Mapping[str, sp.Symbol]) -> sp.Expr:
    """Parse a formula over ``symbols`` into a sympy expression.

    Parameters
    ----------
    text : str
        Arithmetic with ``+ - * / **`` (``^`` is accepted for ``**``),
        parentheses, numbers, ``pi``, the functions in :data:`FUNCTIONS` and
        the given parameter names.
    symbols : Mapping[str, sympy.Symbol]
        The declared parameters.

    Raises
    ------
    ExpressionProblem
        With a message that says what is wrong and what is allowed.
    """
    if len(text) > 500:
        raise ExpressionProblem("a formula may hold at most 500 characters")
    try:
        tree = ast.parse(text.replace("^", "**"), mode="eval")
    except SyntaxError:
        raise ExpressionProblem(f"{text!r} is not a number or a formula over the declared parameters") from None
    depth = [0]

    def build(node: ast.AST) -> sp.Expr:
        depth[0] += 1
        if depth[0] > 200:
            raise ExpressionProblem("the formula is nested too deeply")
        if isinstance(node, ast.Expression):
            return build(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            if not math.isfinite(float(node.value)):
                raise ExpressionProblem("numbers must be finite")
            return sp.nsimplify(node.value, rational=True) if isinstance(node.value, float) else sp.Integer(node.value)
        if isinstance(node, ast.Name):
            if node.id in symbols:
                return symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            raise ExpressionProblem(
                f"unknown name {node.id!r}; declare it under [parameters] or use one of: "
                + ", ".join(sorted(symbols) + sorted(CONSTANTS))
            )
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = build(node.left), build(node.right)
            if isinstance(node.op, ast.Pow) and not (right.is_number and right.is_extended_real and abs(float(right)) <= 16):
                raise ExpressionProblem("exponents must be numbers of magnitude at most 16")
            if isinstance(node.op, ast.Pow) and left.is_Rational and max(abs(left.p), abs(left.q)).bit_length() * abs(float(right)) > 4096:
                # exact rational powers cost time and memory like their size: ((10**16)**16)**16... never ends
                raise ExpressionProblem("the formula gives a number too large to represent")
            if isinstance(node.op, ast.Div) and right == 0:
                raise ExpressionProblem("division by zero")
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            inner = build(node.operand)
            return -inner if isinstance(node.op, ast.USub) else inner
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in FUNCTIONS
            and len(node.args) == 1
            and not node.keywords
        ):
            return FUNCTIONS[node.func.id](build(node.args[0]))  # type: ignore[operator]
        raise ExpressionProblem(
            f"{text!r} uses something a formula may not hold; allowed are numbers, parameters, "
            "+ - * / **, parentheses, pi and " + ", ".join(FUNCTIONS)
        )

    return sp.sympify(build(tree))
