"""A safe parser for the arithmetic expressions a robot description may hold.

Descriptions let a field be a number or a short formula over declared
parameters, e.g. ``"rho*l**3/12"``.  The text is parsed with :mod:`ast` and
rebuilt as a sympy expression node by node; nothing is ever ``eval``-ed, so a
hostile string cannot run code.

Every formula is bounded before sympy sees it (:func:`check_formula`): its
characters, its size, its nesting, its exponents, its polynomial degree, the
number of monomials it can expand to and the size of its exact constants.
A formula within these bounds is built, expanded and evaluated in well under
a second; one outside them is refused with a message that names the limit.
"""

from __future__ import annotations

import ast
import keyword
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction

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
    """A formula could not be parsed or is out of bounds; the message says why."""


# --------------------------------------------------------------------------- bounds
# Real robot formulas are small: the largest in the standard inertia tables is the
# axial moment of a tube from its density, rho*pi*(ro**4 - ri**4)*l/2 (highest
# power 4, degree 6, 2 monomials).  Each limit below is at least twice what such a
# formula needs, and small enough that sympy builds, expands and evaluates the
# worst accepted formula in milliseconds.

#: Characters in one formula.
MAX_CHARS = 500
#: Expression nodes (numbers, names, operators, calls) in one formula.
MAX_NODES = 256
#: Nesting depth of the expression tree (a sum of k terms is k deep).
MAX_DEPTH = 100
#: Largest |n| in ``x**n``; ``n`` must be a whole-number literal.  Rigid-body
#: formulas need at most 4 (``r**4``).
MAX_EXPONENT = 8
#: Total polynomial degree in the parameters (a product adds degrees, a power
#: multiplies them).  With parameters in [1e-12, 1e6] a monomial of degree 16
#: stays within [1e-192, 1e96], so no double underflows or overflows.
MAX_DEGREE = 16
#: Upper bound on the monomials of the fully expanded formula (a sum adds, a
#: product multiplies, a power raises); ``(a + b)**8`` has at most 256.
MAX_TERMS = 256
#: Upper bound on the bits of an exact rational constant; 4096 bits is about
#: 1e1233, far beyond any double, and still microseconds of integer arithmetic.
MAX_BITS = 4096


@dataclass(frozen=True)
class FormulaSize:
    """Upper bounds on what a formula costs, computed from its syntax tree alone.

    Attributes
    ----------
    degree : int
        Total polynomial degree in the parameters.
    terms : int
        Monomials after full expansion (an upper bound).
    bits : int
        Bits of the largest exact numerator or denominator (an upper bound).
    """

    degree: int
    terms: int
    bits: int


_ARITH = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)


def _first_bad_character(text: str) -> str | None:
    for i, ch in enumerate(text):
        if not " " <= ch <= "~":
            kind = "a control character" if ord(ch) < 128 else "not ASCII"
            return (
                f"the formula holds {ch!r} (U+{ord(ch):04X}) at position {i}, which is {kind}; "
                "write formulas in plain ASCII letters, digits, spaces and + - * / ^ ( )"
            )
    return None


def _exponent(node: ast.expr, source: str) -> int:
    """The whole-number literal ``n`` of ``x**n``, or raise ExpressionProblem."""
    sign, inner = 1, node
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        sign, inner = (-1 if isinstance(node.op, ast.USub) else 1), node.operand
    refuse = ExpressionProblem(
        f"exponents must be whole numbers written as literals from -{MAX_EXPONENT} to {MAX_EXPONENT} "
        "(write sqrt(x) for a square root, x*x*... or a parameter for anything else)"
    )
    if not isinstance(inner, ast.Constant) or isinstance(inner.value, bool) or not isinstance(inner.value, (int, float)):
        raise refuse
    if isinstance(inner.value, float):
        # the literal as written, not as rounded to a double: 16.0000000000000001 is not 16
        if not math.isfinite(inner.value) or abs(inner.value) > 1e6:
            raise refuse  # before Decimal: 1e999999999 would overflow its context
        segment = ast.get_source_segment(source, inner)
        try:
            exact = Decimal(segment)  # type: ignore[arg-type]
            whole = exact == exact.to_integral_value()
        except (TypeError, ArithmeticError):  # no segment, or a decimal signal (InvalidOperation...)
            whole = False
        if not whole:
            raise ExpressionProblem(
                f"the exponent {segment} is not a whole number and would be rounded; exponents must be whole "
                f"numbers from -{MAX_EXPONENT} to {MAX_EXPONENT} (write sqrt(x) for a square root)"
            )
        if abs(exact) > MAX_EXPONENT:
            raise refuse
        return sign * int(exact)
    if abs(inner.value) > MAX_EXPONENT:
        raise refuse
    return sign * inner.value


def _literal_bits(value: int | float) -> int:
    q = Fraction(repr(value)) if isinstance(value, float) else Fraction(value)
    return max(1, abs(q.numerator).bit_length(), q.denominator.bit_length())


def _measure(node: ast.expr, source: str, names: frozenset[str]) -> FormulaSize:
    """Check one node's kind and bound its cost; children first, no sympy involved."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        if isinstance(node.value, float) and not math.isfinite(node.value):
            raise ExpressionProblem("numbers must be finite")
        size = FormulaSize(0, 1, _literal_bits(node.value))
    elif isinstance(node, ast.Name):
        if node.id in names:
            size = FormulaSize(1, 1, 0)
        elif node.id in CONSTANTS:
            size = FormulaSize(0, 1, 2)
        else:
            raise ExpressionProblem(
                f"unknown name {node.id!r}; declare it under [parameters] or use one of: "
                + ", ".join(sorted(names) + sorted(CONSTANTS))
            )
    elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
        n = abs(_exponent(node.right, source))
        base = _measure(node.left, source, names)
        size = FormulaSize(base.degree * n, base.terms**n, base.bits * n) if n else FormulaSize(0, 1, 1)
    elif isinstance(node, ast.BinOp) and isinstance(node.op, _ARITH):
        a, b = _measure(node.left, source, names), _measure(node.right, source, names)
        if isinstance(node.op, (ast.Add, ast.Sub)):
            size = FormulaSize(max(a.degree, b.degree), a.terms + b.terms, a.bits + b.bits + 1)
        else:  # a quotient costs like a product: derive may bring it over one denominator
            size = FormulaSize(a.degree + b.degree, a.terms * b.terms, a.bits + b.bits)
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        size = _measure(node.operand, source, names)
    elif (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id in FUNCTIONS
        and len(node.args) == 1
        and not node.keywords
    ):
        size = _measure(node.args[0], source, names)
    else:
        raise ExpressionProblem(
            "the formula uses something a formula may not hold; allowed are numbers, parameters, "
            "+ - * / **, parentheses, pi and " + ", ".join(FUNCTIONS)
        )
    if size.degree > MAX_DEGREE:
        raise ExpressionProblem(
            f"the formula has polynomial degree {size.degree} or more in the parameters; at most {MAX_DEGREE} is allowed"
        )
    if size.terms > MAX_TERMS:
        raise ExpressionProblem(
            f"the formula can expand to {size.terms} monomials or more; at most {MAX_TERMS} are allowed"
        )
    if size.bits > MAX_BITS:
        raise ExpressionProblem(
            f"the formula holds an exact number of about {size.bits} bits; at most {MAX_BITS} "
            "(about 1e1233) are allowed"
        )
    return size


def check_formula(text: object, names: frozenset[str] | set[str] | Mapping[str, object]) -> ast.Expression:
    """Parse a formula and bound it, without building anything.

    Parameters
    ----------
    text : object
        The formula as read from the file.
    names : set of str or Mapping
        The declared parameter names (the keys, for a mapping).

    Returns
    -------
    ast.Expression
        The syntax tree, known to be within every bound of this module.

    Raises
    ------
    ExpressionProblem
        With a message that says which bound is broken and what is allowed.
    """
    if not isinstance(text, str):
        raise ExpressionProblem(f"a formula must be text, got {type(text).__name__}")
    if len(text) > MAX_CHARS:
        raise ExpressionProblem(f"a formula may hold at most {MAX_CHARS} characters")
    bad = _first_bad_character(text)
    if bad:  # before ast: Python would NFKC-normalize a full-width 'ａ２' into 'a2'
        raise ExpressionProblem(bad)
    source = text.replace("^", "**")
    try:
        tree = ast.parse(source, mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        raise ExpressionProblem(f"{text!r} is not a number or a formula over the declared parameters") from None
    count = 0
    stack: list[tuple[ast.AST, int]] = [(tree.body, 1)]
    while stack:  # iterative, so a deep tree cannot exhaust the Python stack here
        node, depth = stack.pop()
        if isinstance(node, (ast.expr_context, ast.operator, ast.unaryop)):
            continue
        count += 1
        if count > MAX_NODES:
            raise ExpressionProblem(f"the formula holds more than {MAX_NODES} numbers, names and operators")
        if depth > MAX_DEPTH:
            raise ExpressionProblem(f"the formula is nested more than {MAX_DEPTH} levels deep")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    _measure(tree.body, source, frozenset(names))
    return tree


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
        the given parameter names; exponents are whole-number literals.
    symbols : Mapping[str, sympy.Symbol]
        The declared parameters.

    Raises
    ------
    ExpressionProblem
        With a message that says what is wrong and what is allowed.
    """
    tree = check_formula(text, symbols)
    source = text.replace("^", "**")

    def build(node: ast.expr) -> sp.Expr:
        if isinstance(node, ast.Constant):
            v = node.value
            return sp.nsimplify(v, rational=True) if isinstance(v, float) else sp.Integer(v)
        if isinstance(node, ast.Name):
            return symbols[node.id] if node.id in symbols else CONSTANTS[node.id]
        if isinstance(node, ast.BinOp):
            left = build(node.left)
            if isinstance(node.op, ast.Pow):
                return left ** sp.Integer(_exponent(node.right, source))
            right = build(node.right)
            if isinstance(node.op, ast.Div) and right == 0:
                raise ExpressionProblem("division by zero")
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.UnaryOp):
            inner = build(node.operand)
            return -inner if isinstance(node.op, ast.USub) else inner
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)  # check_formula allowed nothing else
        return FUNCTIONS[node.func.id](build(node.args[0]))  # type: ignore[operator]

    return sp.sympify(build(tree.body))


def double_value(text: str, values: Mapping[str, float]) -> float:
    """Evaluate a checked formula as written, in IEEE double precision.

    This is how a formula would fare in plain floating point; it shows an
    intermediate result that underflows to 0 or overflows to inf even when the
    exact value (sympy's) is an ordinary number.

    Parameters
    ----------
    text : str
        A formula that :func:`check_formula` accepts.
    values : Mapping[str, float]
        The value of every parameter it names (SI).

    Returns
    -------
    float
        The value; ``inf`` or ``nan`` where double arithmetic overflows or fails.
    """
    source = text.replace("^", "**")
    tree = check_formula(text, values)
    funcs = {"sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan}

    def ev(node: ast.expr) -> float:
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.Name):
            return float(values[node.id]) if node.id in values else math.pi
        if isinstance(node, ast.BinOp):
            a = ev(node.left)
            if isinstance(node.op, ast.Pow):
                return a ** _exponent(node.right, source)
            b = ev(node.right)
            return float(_BINOPS[type(node.op)](a, b))
        if isinstance(node, ast.UnaryOp):
            return -ev(node.operand) if isinstance(node.op, ast.USub) else ev(node.operand)
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        return funcs[node.func.id](ev(node.args[0]))

    try:
        return ev(tree.body)
    except OverflowError:
        return math.inf
    except (ZeroDivisionError, ValueError):
        return math.nan
