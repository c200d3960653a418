"""Expansion of SX expressions into polynomial × atom terms."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from toolbox.errors import FuzzyModelError
from toolbox.fuzzy.atoms import AtomTable, expand, poly_to_sx


def _table():
    x = ca.SX.sym("x", 3)
    return AtomTable(x, ["a", "b", "c"]), x


def _cases(x):
    a, b, c = x[0], x[1], x[2]
    return [
        a * b + 3 * c**3 - 2.5,
        (a - b) ** 2 * ca.sin(c) / (1280 * a),
        ca.exp(-a) * b / (1 + b**2) - ca.cos(a) * ca.cos(a),
        (a + 2 * b) * (c - a) / (a * b),
        ca.sqrt(1 + a**2) * ca.tanh(b) + a ** (-2),
        -(a * 2) + ca.sin(0.5) * b,
    ]


@pytest.mark.parametrize("k", range(6))
def test_expansion_reproduces_expression(k):
    table, x = _table()
    expr = _cases(x)[k]
    poly = expand(expr, table)
    rebuilt = poly_to_sx(poly, table)
    # expanding (a - b)^2 cancels; rounding is bounded by eps × Σ|term|, so test against that
    magnitude = sum(ca.fabs(poly_to_sx({key: c}, table)) for key, c in poly.items())
    fn = ca.Function("f", [x], [expr, rebuilt, magnitude])
    rng = np.random.default_rng(k)
    pts = rng.uniform(0.3, 2.0, size=(3, 500))
    ref, got, mag = (np.asarray(v).ravel() for v in fn(pts))
    assert np.all(np.abs(got - ref) <= 1e-13 * mag + 1e-300)


def test_polynomial_part_has_no_atoms():
    table, x = _table()
    poly = expand(x[0] * x[1] + 3 * x[2] ** 3, table)
    assert all(not atoms for (_m, atoms) in poly)
    assert poly[((0, 0, 3), ())] == 3.0


def test_inverse_monomials_share_one_atom():
    table, x = _table()
    expand(60000 * x[1] / (1280 * x[0]) + 3 / x[0] - x[2] / (x[0] ** 2), table)
    keys = [a.key for a in table.atoms]
    assert keys == ["1/a"]


def test_divided_atom_has_removable_singularity():
    table, x = _table()
    i = table.function_atom(ca.sin(x[2]))
    d = table.divided_atom(i, 2)
    fn = ca.Function("q", [x], [table.atoms[d].expr])
    for v in (0.0, 1e-9, -5e-4, 0.3, -1.2):
        expect = 1.0 if v == 0 else np.sin(v) / v
        assert float(fn([0, 0, v])) == pytest.approx(expect, rel=1e-15, abs=1e-16)


def test_non_state_symbol_rejected():
    table, x = _table()
    with pytest.raises(FuzzyModelError, match="not a state"):
        expand(x[0] * ca.SX.sym("k"), table)
