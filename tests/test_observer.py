"""The CasADi builders of (8), (10), (14) against the independent numpy oracles, on random gains."""

from __future__ import annotations

import numpy as np
import pytest
from oracle import augmented_rules as augmented_rules_oracle
from oracle import control as control_oracle
from oracle import gain_weights, observer_drift
from oracle import observer_gain as observer_gain_oracle

from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.observer import observer_function
from toolbox.augmented.vertices import augmented_rules, scheduling_corners, scheduling_variables
from toolbox.errors import SchemaError
from toolbox.models.agv import agv_design_parameters
from toolbox.synthesis.verification import sample_points


@pytest.mark.parametrize(
    ("model", "mode", "startup"),
    [("agv_points", "scheduled", False), ("agv_simplex", "pdc", False),
     ("agv_points", "scheduled", True)],
)  # fmt: skip
def test_casadi_observer_matches_the_numpy_reference(model, mode, startup, request):
    fm = request.getfixturevalue(model)
    params = agv_design_parameters(gain_scheduling=mode)
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, params.scheduling_bounds)
    n_gain = corners.shape[0] if mode == "scheduled" else fm.n_rules
    N, m, p = 12, 2, 3
    rng = np.random.default_rng(3)
    extra = (100 * rng.standard_normal((n_gain, N, p)), (1.0, 3.0)) if startup else ()
    sched = GainSchedule(
        mode, rng.standard_normal((n_gain, m, N)), rng.standard_normal((n_gain, m, N)),
        100 * rng.standard_normal((n_gain, N, p)), fm, variables, corners, *extra,
    )  # fmt: skip
    xs = sample_points(fm, params.scheduling_bounds, 2000, rng)
    Xh = np.hstack([xs, rng.standard_normal((2000, N - 6))])
    U, Y = rng.standard_normal((2000, m)), 10 * rng.standard_normal((2000, p))
    T = rng.uniform(0.0, 4.0, 2000)  # before, inside and after the start-up window
    ref = observer_drift(fm, params.leaky_faults, sched, Xh, U, Y, T)
    fn = observer_function(fm, params.leaky_faults, sched)
    got = np.asarray(fn(Xh.T, U.T, Y.T, T[None, :])).T
    assert np.max(np.abs(got - ref) / (1 + np.abs(ref))) < 1e-12
    # (14) and its gains, numerically through the CasADi functions of the same builders
    Xr = Xh + rng.standard_normal(Xh.shape)
    close = {"rtol": 1e-12, "atol": 1e-12}
    np.testing.assert_allclose(sched.control(Xh, Xr), control_oracle(sched, Xh, Xr), **close)
    np.testing.assert_allclose(sched.weights(xs), gain_weights(sched, xs), **close)
    np.testing.assert_allclose(
        sched.observer_gain(xs, T), observer_gain_oracle(sched, xs, T), **close
    )
    running = sched.blended(xs)
    np.testing.assert_allclose(running["L"], observer_gain_oracle(sched, xs, 10.0), **close)
    # (8) at the same points
    rules, oracle = augmented_rules(fm, params.leaky_faults, xs), augmented_rules_oracle(
        fm, params.leaky_faults, xs)  # fmt: skip
    for key in ("A", "B", "C", "H", "O"):
        np.testing.assert_allclose(getattr(rules, key), oracle[key], **close)


def test_startup_gain_blends_from_the_startup_to_the_running_gains(agv_points):
    """L(t) = L_start before t₀, L after t₁, the quintic blend in between."""
    rng = np.random.default_rng(0)
    N, m, p = 12, 2, 3
    L, L0 = rng.standard_normal((2, 1, N, p))
    sched = GainSchedule("common", np.zeros((1, m, N)), np.zeros((1, m, N)), L, agv_points,
                         L_start=L0, startup=(2.0, 5.0))  # fmt: skip
    x = np.zeros((1, 6))
    np.testing.assert_array_equal(sched.observer_gain(x, 1.0)[0], L0[0])
    np.testing.assert_array_equal(sched.observer_gain(x, 5.0)[0], L[0])
    mid = sched.observer_gain(x, 3.5)[0]  # s = 1/2: σ = 1/2
    np.testing.assert_allclose(mid, 0.5 * (L[0] + L0[0]), rtol=0, atol=1e-15)
    plain = GainSchedule("common", np.zeros((1, m, N)), np.zeros((1, m, N)), L, agv_points)
    np.testing.assert_array_equal(plain.observer_gain(x, 0.0)[0], L[0])


def test_startup_gains_are_checked_for_consistency(agv_points):
    z = np.zeros((1, 2, 12))
    L = np.zeros((1, 12, 3))
    with pytest.raises(SchemaError, match="both or neither"):
        GainSchedule("common", z, z, L, agv_points, L_start=L)
    with pytest.raises(SchemaError, match="must match"):
        GainSchedule("common", z, z, L, agv_points, L_start=np.zeros((2, 12, 3)), startup=(0, 1))
    with pytest.raises(SchemaError, match="t₀ < t₁"):
        GainSchedule("common", z, z, L, agv_points, L_start=L, startup=(3.0, 1.0))


def test_fault_chains_and_corner_weights_against_the_oracle():
    """``A_a`` of (6) and the multilinear corner weights, as the toolbox builds them (batched),
    equal the oracle's, written from the formulas one sample and one corner at a time."""
    from oracle import corner_weights as corner_weights_oracle
    from oracle import fault_chain

    from toolbox.augmented.faults import smoothed_fault_matrix
    from toolbox.augmented.vertices import corner_weights, scheduling_corners

    rng = np.random.default_rng(8)
    for k, dim in ((0, 1), (2, 1), (3, 2)):
        alpha, h = rng.uniform(-1, 2, k + 1), rng.uniform(0.01, 1.0)
        np.testing.assert_allclose(smoothed_fault_matrix(alpha, h, dim), fault_chain(alpha, h, dim),
                                   rtol=1e-14, atol=0)  # fmt: skip
    corners = scheduling_corners(("a", "b", "c"), {"a": (-1.0, 2.0), "b": (0.5, 0.7),
                                                   "c": (-3.0, -1.0)})  # fmt: skip
    values = rng.uniform([-1.5, 0.4, -3.5], [2.5, 0.8, -0.5], size=(200, 3))  # some outside
    np.testing.assert_allclose(corner_weights(values, corners),
                               corner_weights_oracle(values, corners), rtol=1e-12, atol=1e-15)  # fmt: skip
