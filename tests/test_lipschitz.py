"""Lipschitz bounds: rigorous, tight on functions with known constants."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from toolbox.fuzzy.lipschitz import lipschitz_bound, lipschitz_constants

X = ca.SX.sym("x", 2)
NAMES = ["x1", "x2"]
REGION = {"x1": (-2.0, 3.0), "x2": (-1.0, 1.0)}
LO, HI = np.array([-2.0, -1.0]), np.array([3.0, 1.0])


@pytest.mark.parametrize(
    "expr,known",
    [
        (ca.vertcat(0.3 * X[0], -0.7 * X[1]), 0.7),  # linear: largest singular value
        (ca.vertcat(2 * ca.sin(X[0]), 0), 2.0),  # |2cos| peaks at x1 = 0 in the region
        (ca.vertcat(X[0] ** 2, 0), 6.0),  # |2 x1| ≤ 6 on [-2, 3]
        (ca.vertcat(ca.tanh(3 * X[1]), 0), 3.0),
    ],
)
def test_known_constants(expr, known):
    b = lipschitz_bound(expr, X, REGION, NAMES, LO, HI)
    assert b.upper >= known  # rigorous
    assert b.upper <= known * (1 + 5e-3)  # and tight
    assert b.sampled <= b.upper


def test_unbounded_dependence_is_reported():
    x1, x2 = X[0], X[1]
    b = lipschitz_bound(ca.vertcat(x1 * x2, 0), X, {"x1": (0.0, 1.0)}, NAMES, LO, HI)
    assert b.upper == np.inf and b.unbounded_states == ("x2",)


def test_agv_l_poi(agv_system):
    lips = lipschitz_constants(agv_system)
    assert lips["o"].upper == pytest.approx(0.1, rel=1e-9)
    assert lips["h"].upper == pytest.approx(0.01, rel=1e-9)
    assert lips["f"].upper == np.inf and set(lips["f"].unbounded_states) == {"Vy", "Vtheta"}
