"""Formulas in descriptions are bounded: nothing accepted can hang or blow up.

Issue 12, item 6: nested powers written in ~50 characters made ``derive`` run
for minutes and eat gigabytes; an underflowing formula was accepted as 0; a
non-integral exponent was silently rounded; full-width letters were read as
ASCII.  Each attack below must be refused with a DescriptionError naming the
field, well within a second, and everything accepted must evaluate finite and
expand within the advertised bounds.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xval.symbolic.description import load_description, parse_description
from xval.symbolic.errors import DescriptionError
from xval.symbolic.expressions import MAX_DEGREE, MAX_TERMS

ROOT = Path(__file__).resolve().parents[1]
#: Generous: a guard against hangs, not a speed test.
BOUND_S = 2.0

BASE = """\
schema = "xval.robot/1"

[robot]
name = "two_link"
gravity = [0.0, 0.0, "-G"]
op = [0.0, 0.0, 0.0, 0.0]
actuated = [1, 2]

[parameters]
G = 9.81
a2 = 0.4
z = 0.0

[[joints]]
name = "j1"
type = "revolute"
a = 0.0
d = 0.0
alpha = 0.0

[[joints]]
name = "j2"
type = "revolute"
a = FORMULA
d = 0.0
alpha = "pi/2"

[[links]]
name = "l1"
mass = 2.0
com = [0.1, 0.0, 0.0]
inertia = [[0.01, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]]

[[links]]
name = "l2"
mass = 1.0
com = [0.2, 0.0, 0.0]
inertia = [[0.005, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]]
"""
FIELD = "joints[1].a"


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string (JSON escapes, raw non-ASCII, DEL escaped)."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def with_formula(formula: str) -> str:
    """The two-link description with ``formula`` as joint 2's D-H length ``a`` (m)."""
    return BASE.replace("FORMULA", toml_string(formula))


def refused_quickly(text: str, path: str = "f.toml") -> DescriptionError:
    t0 = time.perf_counter()
    with pytest.raises(DescriptionError) as info:
        parse_description(text, path)
    assert time.perf_counter() - t0 < BOUND_S
    return info.value


# --------------------------------------------------------------------------- the issue's attacks

#: The exact strings of issue 12 item 6, one level fewer, and relatives that
#: passed the old per-exponent check but hung ``derive`` (the ``/((a2+G+0.001)...``
#: one kept a harmless value of 0.39 m and ran past 120 s).
ATTACKS = [
    "((a2**16)**16)**16",
    "(a2**16)**16",
    "((2**99)**99)**99",
    "(2**99)**99",
    "2**99**99",
    "(a2+1)**(9**9)",
    "a2**a2**a2**a2",
    "a2**a2**a2",
    "((a2+G)**16)**16/((a2+G+0.001)**16)**16*a2",
    "((a2+G)**8)**8/((a2+G+0.001)**8)**8*a2",
    "((((10**8)**8)**8)**8)**8",
    "(a2+G+z+1)**8*(a2+G+z+1)**8",
    "a2**16.0000001",
    "a2**1e999999999",
    "a2**8.0000000000000000001",
    "ａ２",
    "ｐｉ/2",
]


@pytest.mark.parametrize("formula", ATTACKS)
def test_issue_attack_is_refused_fast(tmp_path: Path, formula: str):
    path = tmp_path / "robot.toml"
    path.write_text(with_formula(formula), encoding="utf-8")
    t0 = time.perf_counter()
    with pytest.raises(DescriptionError) as info:
        load_description(path)
    assert time.perf_counter() - t0 < 1.0
    assert info.value.field == FIELD, str(info.value)
    assert info.value.file == str(path)


@pytest.mark.parametrize("formula", ["((a2**16)**16)**16", "((a2+G)**8)**8/((a2+G+0.001)**8)**8*a2"])
def test_cli_derive_refuses_without_hanging(tmp_path: Path, formula: str):
    path = tmp_path / "robot.toml"
    path.write_text(with_formula(formula), encoding="utf-8")
    env = dict(os.environ, XVAL_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run(
        [sys.executable, "-c", "from xval.harness.cli import main; main()", "derive", str(path)],
        cwd=tmp_path, env=env | {"PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert FIELD in lines[0] and str(path) in lines[0]


# --------------------------------------------------------------------------- exponents

@given(n=st.integers(-8, 8), digits=st.text("0123456789", min_size=1, max_size=20).filter(lambda d: d.strip("0")))
@settings(max_examples=60, deadline=None)
def test_non_integral_exponent_is_refused_not_rounded(n: int, digits: str):
    literal = f"{n}.{digits}"
    err = refused_quickly(with_formula(f"a2**{literal}"))
    assert err.field == FIELD
    assert literal.lstrip("-") in err.expected and "whole" in err.expected


@given(n=st.integers(-8, 8), zeros=st.integers(0, 20))
@settings(max_examples=40, deadline=None)
def test_whole_exponent_is_kept_exactly(n: int, zeros: int):
    literal = f"{n}.{'0' * zeros}" if zeros else str(n)
    desc = parse_description(with_formula(f"a2**{literal}"), "f.toml")
    a2 = desc.symbols["a2"]
    assert sp.simplify(desc.joints[1].a - a2 ** sp.Integer(n)) == 0
    assert desc.joints[1].a.is_Pow or n in (0, 1)
    assert desc.dh_values(1)["a"] == pytest.approx(0.4**n, rel=1e-14)


def test_fractional_powers_are_written_with_sqrt():
    err = refused_quickly(with_formula("a2**0.5"))
    assert "sqrt" in err.expected
    desc = parse_description(with_formula("sqrt(a2)"), "f.toml")
    assert desc.joints[1].a == sp.sqrt(desc.symbols["a2"])  # exact, not a rounded float power
    assert desc.dh_values(1)["a"] == pytest.approx(math.sqrt(0.4), rel=1e-15)


# --------------------------------------------------------------------------- zero, inf and NaN in doubles

@pytest.mark.parametrize(
    "formula",
    [
        "(a2*1e-100)**8*1e-100",  # exact value 6.6e-904: underflows to 0 in doubles
        "a2*1e-200*1e-200*1e300*1e100",  # exact value 0.4, but 0 when evaluated as written
        "a2 - 0.4",  # not identically zero; cancels to 0
        "0*(1e300*1e300)",  # inf * 0 is NaN in doubles
    ],
)
def test_value_lost_in_double_precision_is_refused(formula: str):
    err = refused_quickly(with_formula(formula))
    assert err.field == FIELD
    assert "double precision" in err.expected


@pytest.mark.parametrize("formula", ["z", "a2*z", "sin(z)", "a2 - a2", "sin(pi)", "z*(a2 + 1)**8"])
def test_true_zero_is_accepted(formula: str):
    desc = parse_description(with_formula(formula), "f.toml")
    assert desc.dh_values(1)["a"] == 0.0


# --------------------------------------------------------------------------- characters

@given(
    ch=st.characters(min_codepoint=0x80, blacklist_categories=("Cs",)),
    where=st.integers(0, 4),
)
@settings(max_examples=60, deadline=None)
def test_non_ascii_character_is_refused_and_named(ch: str, where: int):
    base = "a2*G/9"
    err = refused_quickly(with_formula(base[:where] + ch + base[where:]))
    assert err.field == FIELD
    assert f"U+{ord(ch):04X}" in err.expected and "ASCII" in err.expected


def test_full_width_names_are_not_normalized():
    # Python's parser NFKC-normalizes identifiers: 'ａ２' would silently become 'a2'
    err = refused_quickly(with_formula("ａ２"))
    assert "U+FF41" in err.expected


# --------------------------------------------------------------------------- hostile formulas in general

_LEAVES = st.one_of(
    st.sampled_from(["a2", "G", "z", "pi", "1", "2", "9", "99", "0.5", "1e-300", "1e300", "10**8", "a2**16"]),
    st.integers(0, 10**40).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
)
_EXPONENTS = st.one_of(
    st.integers(-99, 99).map(str),
    st.sampled_from(["16", "9**9", "a2", "G", "0.5", "16.0000001", "2.0", "(1/2)", "(-1)", "8", "-8", "1e999999999", "8.0000000000000000001", "0x8"]),
    st.floats(-1e3, 1e3).map(repr),
)


def _tower(parts: list[str]) -> str:
    return "**".join(parts)


def _extend(inner: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    return st.one_of(
        st.tuples(inner, _EXPONENTS).map(lambda t: f"({t[0]})**{t[1]}"),
        st.tuples(inner, inner).map(lambda t: f"({t[0]})**({t[1]})"),
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/"]), inner).map(lambda t: f"({t[0]}){t[1]}({t[2]})"),
        inner.map(lambda s: f"-({s})"),
        st.tuples(st.sampled_from(["sqrt", "sin", "cos", "tan"]), inner).map(lambda t: f"{t[0]}({t[1]})"),
        st.lists(inner, min_size=2, max_size=80).map("+".join),
        st.lists(inner, min_size=2, max_size=8).map(_tower),
        st.tuples(inner, st.integers(1, 12), st.sampled_from(["2", "8", "9", "16", "99"])).map(
            lambda t: "(" * t[1] + t[0] + "".join(f")**{t[2]}" for _ in range(t[1]))
        ),
    )


HOSTILE = st.recursive(_LEAVES, _extend, max_leaves=30)


@given(formula=HOSTILE)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
def test_hostile_formula_is_refused_or_bounded(formula: str):
    t0 = time.perf_counter()
    try:
        desc = parse_description(with_formula(formula), "f.toml")
    except DescriptionError as err:
        assert time.perf_counter() - t0 < BOUND_S, formula
        assert err.field == FIELD, (formula, str(err))
        return
    value = desc.dh_values(1)["a"]
    expr = desc.joints[1].a
    expanded = sp.expand(expr)
    assert time.perf_counter() - t0 < BOUND_S, formula
    assert math.isfinite(value), formula
    assert len(sp.Add.make_args(expanded)) <= MAX_TERMS, formula
    syms = [desc.symbols[k] for k in ("a2", "G", "z")]
    if expanded.is_polynomial(*syms):
        assert sp.Poly(expanded, *syms).total_degree() <= MAX_DEGREE, formula


def test_realistic_formulas_are_accepted():
    """The bounds leave room for what rigid-body formulas actually need."""
    for formula in [
        "G*a2*pi*(a2**4 - (a2/2)**4)*a2/2",  # a tube's axial moment from its density: degree 6
        "2/5*G*(a2**5 - (a2/2)**5)/(a2**3 - (a2/2)**3)",  # a hollow sphere
        "G*a2*(3*a2^2 + a2^2)/12 + G*(a2/2 + 0.1)**2",  # a rod about an offset axis
        "+".join(["a2"] * 90) + "/90",  # a long sum
    ]:
        desc = parse_description(with_formula(formula), "f.toml")
        assert math.isfinite(desc.dh_values(1)["a"]) and desc.dh_values(1)["a"] > 0


def test_committed_robots_keep_their_formula_values():
    """The formulas of the committed robots read as the papers print them."""
    paper = load_description(ROOT / "symbolic" / "robots" / "scara_pendulum_paper.toml")
    rho, l = paper.values["rho"], paper.values["l"]  # kg/m, m: a rod, List 3
    assert paper.link_mass(3) == pytest.approx(rho * l, rel=1e-15)
    assert paper.link_com(3)[0] == pytest.approx(l / 2, rel=1e-15)
    assert paper.link_inertia(3)[1, 1] == pytest.approx(rho * l**3 / 12, rel=1e-15)
    assert paper.dh_values(2)["alpha"] == pytest.approx(math.pi / 2, rel=1e-15)
    assert paper.op[1] == pytest.approx(math.pi / 2, rel=1e-15)
    puma = load_description(ROOT / "symbolic" / "robots" / "industrial_6r.toml")
    assert puma.dh_values(1)["alpha"] == pytest.approx(-math.pi / 2, rel=1e-15)
