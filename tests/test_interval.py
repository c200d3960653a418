"""Interval enclosures contain every sampled value and are tight on known cases."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from toolbox.errors import ModelError
from toolbox.model.interval import Interval, enclose, interval_function


def _fn(expr, x):
    return ca.Function("f", [x], [expr])


@pytest.mark.parametrize(
    "lo,hi,expect",
    [
        (0.0, math.pi, (0.0, 1.0)),
        (-math.pi / 4, math.pi / 4, (-math.sqrt(0.5), math.sqrt(0.5))),
        (2.0, 7.0, (-1.0, math.sin(2.0))),  # passes 3π/2 (minimum), max at the left end
    ],
)
def test_sine_ranges(lo, hi, expect):
    x = ca.SX.sym("x")
    iv = interval_function(_fn(ca.sin(x), x), np.array([[lo]]), np.array([[hi]]))
    assert iv.lo[0, 0] == pytest.approx(expect[0], abs=1e-15)
    assert iv.hi[0, 0] == pytest.approx(max(expect[1], math.sin(lo)), abs=1e-15)


def test_even_power_and_division():
    x = ca.SX.sym("x")
    iv = interval_function(_fn(ca.vertcat(x**2, 1 / x), x), np.array([[-2.0]]), np.array([[3.0]]))
    assert iv.lo[0, 0] <= 0.0 and iv.hi[0, 0] == pytest.approx(9.0)
    assert iv.lo[0, 1] == -np.inf and iv.hi[0, 1] == np.inf


@pytest.mark.parametrize("seed", range(5))
def test_enclosure_contains_samples(seed):
    x = ca.SX.sym("x", 2)
    exprs = ca.vertcat(
        ca.sin(x[0]) * x[1] ** 3 - ca.cos(x[0] * x[1]),
        ca.exp(-(x[0] ** 2)) / (2 + ca.sin(x[1])),
        ca.sqrt(1 + x[0] ** 2) * ca.tanh(x[1]) - ca.fabs(x[0]),
        ca.atan(x[0] - x[1]) * (x[0] + 1) ** 2,
    )
    fn = _fn(exprs, x)
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-3, 1, 2)
    hi = lo + rng.uniform(0.1, 3, 2)
    iv = enclose(fn, lo, hi, [0, 1], 16)
    pts = rng.uniform(lo, hi, size=(4000, 2))
    vals = np.asarray(fn(pts.T)).T
    assert np.all(vals >= iv.lo - 1e-15) and np.all(vals <= iv.hi + 1e-15)
    # subdivision keeps the enclosure close to the sampled range
    width = vals.max(axis=0) - vals.min(axis=0)
    assert np.all((iv.hi - iv.lo) <= width * 1.6 + 1e-9)


@pytest.mark.parametrize(
    ("name", "fn", "box"),
    [("expm1", ca.expm1, (-2.0, 1.5)), ("log1p", ca.log1p, (-0.5, 3.0)),
     ("atanh", ca.atanh, (-0.9, 0.7)), ("acosh", ca.acosh, (1.0, 4.0)),
     ("erfinv", ca.erfinv, (-0.9, 0.95)),
     ("atan2", lambda v: ca.atan2(v, 2.0 + v * v), (-1.0, 1.0)),
     ("hypot", lambda v: ca.hypot(v, 1.0 - v), (-1.0, 2.0))],
)  # fmt: skip
def test_the_smooth_functions_a_user_may_write_have_rigorous_enclosures(name, fn, box):
    """expm1 gave `NotImplementedError: ... operation 94`; every function here now encloses its
    range on random sub-boxes (checked against dense samples)."""
    from toolbox.model.interval import interval_function

    v = ca.SX.sym("v")
    f = ca.Function("f", [v], [fn(v)])
    rng = np.random.default_rng(7)
    a = rng.uniform(*box, 50)
    b = np.minimum(a + rng.uniform(0, 0.5, 50), box[1])
    enc = interval_function(f, a[:, None], b[:, None])
    for k in range(50):
        vals = np.asarray(f(np.linspace(a[k], b[k], 200)[None, :])).ravel()
        assert enc.lo[k, 0] <= vals.min() and vals.max() <= enc.hi[k, 0], (name, a[k], b[k])


def test_an_operation_without_an_interval_rule_is_a_model_error_naming_it():
    from toolbox.model.interval import _unary

    with pytest.raises(ModelError, match="no rule for the CasADi operation 'mtimes'"):
        _unary(ca.OP_MTIMES, Interval(np.zeros(1), np.ones(1)))
