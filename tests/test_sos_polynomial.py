"""AffinePoly arithmetic against direct numeric evaluation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from toolbox.errors import BilinearError, NonPolynomialError, SOSError, UnknownIndeterminateError
from toolbox.fuzzy.atoms import affine_poly_from_sx
from toolbox.sos import AffinePoly, SOSProgram

RNG = np.random.default_rng(11)


def _eval(p: AffinePoly, pts: np.ndarray, d=None) -> np.ndarray:
    return p.numeric(d)(pts)


def _random_numeric(shape, nvars=2, degree=2):
    prog = SOSProgram([f"x{i}" for i in range(nvars)])
    out = AffinePoly.zeros(shape, nvars)
    for m in prog.monomials(degree):
        out = out + AffinePoly(nvars, shape, {m: RNG.standard_normal((shape[0] * shape[1], 1))})
    return out


def test_sum_product_transpose_kron_against_numpy():
    A, B = _random_numeric((2, 3)), _random_numeric((3, 2))
    pts = RNG.uniform(-1, 1, (50, 2))
    a, b = _eval(A, pts), _eval(B, pts)
    np.testing.assert_allclose(_eval(A @ B, pts), a @ b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_eval(A.T, pts), np.transpose(a, (0, 2, 1)))
    np.testing.assert_allclose(_eval(A + B.T, pts), a + np.transpose(b, (0, 2, 1)))
    np.testing.assert_allclose(
        _eval(A.kron_eye(2), pts), np.stack([np.kron(np.eye(2), m) for m in a])
    )
    np.testing.assert_allclose(
        _eval(A.kron_eye(3, left=False), pts), np.stack([np.kron(m, np.eye(3)) for m in a])
    )
    s = _random_numeric((1, 1))
    np.testing.assert_allclose(_eval(s * A, pts), _eval(s, pts) * a, rtol=1e-12, atol=1e-12)
    blk = AffinePoly.block([[A, None], [None, B]])
    np.testing.assert_allclose(_eval(blk, pts)[:, :2, :3], a)
    np.testing.assert_allclose(_eval(blk, pts)[:, 2:, 3:], b)
    np.testing.assert_allclose(_eval(A[1, 2], pts)[:, 0, 0], a[:, 1, 2])


def test_decision_products_and_values():
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    P = prog.new_symmetric(2, "P")
    N = prog.new_poly(degree=1, shape=(1, 2), name="N")
    C = _random_numeric((2, 2))
    expr = C @ P + P @ C.T + (x * y) * P
    d = RNG.standard_normal(prog.n_dec)
    pts = RNG.uniform(-1, 1, (40, 2))
    Pv = P.numeric(d).coeffs.sum(axis=0)
    c = _eval(C, pts)
    expect = c @ Pv + Pv @ np.transpose(c, (0, 2, 1)) + (pts[:, 0] * pts[:, 1])[:, None, None] * Pv
    np.testing.assert_allclose(_eval(expr, pts, d), expect, rtol=1e-12, atol=1e-12)
    assert np.allclose(Pv, Pv.T)
    with pytest.raises(BilinearError):
        _ = P @ P
    with pytest.raises(BilinearError):
        _ = N[0, 0] * P


def test_substitution():
    p = _random_numeric((1, 1), degree=3)
    q = _random_numeric((1, 1), degree=1)
    pts = RNG.uniform(-1, 1, (30, 2))
    sub = p.subs({0: q, 1: 0.5})
    qv = _eval(q, pts)[:, 0, 0]
    expect = _eval(p, np.column_stack([qv, np.full(30, 0.5)]))
    np.testing.assert_allclose(_eval(sub, pts), expect, rtol=1e-11, atol=1e-12)


def test_from_sx_is_exact_and_rejects_bad_input():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    expr = ca.vertcat(ca.horzcat(3 * x**2 * y - 0.25, (x - y) ** 3), ca.horzcat(1.5, x * y / 4))
    p = affine_poly_from_sx(expr, [x, y])
    pts = RNG.uniform(-2, 2, (100, 2))
    fn = ca.Function("f", [x, y], [expr])
    for k in range(5):
        np.testing.assert_allclose(
            p.numeric()(pts[k]), np.asarray(fn(*pts[k])), rtol=1e-14, atol=1e-14
        )
    with pytest.raises(NonPolynomialError, match="sin"):
        affine_poly_from_sx(ca.sin(x) * y, [x, y])
    with pytest.raises(NonPolynomialError, match="1/x"):
        affine_poly_from_sx(y / x, [x, y])
    with pytest.raises(UnknownIndeterminateError, match="'z'"):
        affine_poly_from_sx(x * ca.SX.sym("z"), [x, y])


def test_shape_and_name_errors():
    prog = SOSProgram(["x"])
    with pytest.raises(SOSError, match="cannot add shapes"):
        _ = AffinePoly.identity(2, 1) + AffinePoly.identity(3, 1)
    with pytest.raises(SOSError, match="unknown indeterminate"):
        prog.var("z")
    with pytest.raises(SOSError, match="square"):
        prog.add_matrix_sos(AffinePoly.zeros((2, 3), 1))
