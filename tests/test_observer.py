"""The CasADi observer (10) against the independent numpy reference, on random gains."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.design_parameters import DesignParameters
from toolbox.gains import GainSchedule
from toolbox.observer import observer_drift_reference, observer_function
from toolbox.verification import sample_points
from toolbox.vertices import scheduling_corners, scheduling_variables


@pytest.mark.parametrize(("model", "mode"), [("agv_points", "scheduled"), ("agv_simplex", "pdc")])
def test_casadi_observer_matches_the_numpy_reference(model, mode, request):
    fm = request.getfixturevalue(model)
    params = DesignParameters(gain_scheduling=mode)
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, params.scheduling_bounds)
    n_gain = corners.shape[0] if mode == "scheduled" else fm.n_rules
    N, m, p = 12, 2, 3
    rng = np.random.default_rng(3)
    sched = GainSchedule(
        mode, rng.standard_normal((n_gain, m, N)), rng.standard_normal((n_gain, m, N)),
        100 * rng.standard_normal((n_gain, N, p)), fm, variables, corners,
    )  # fmt: skip
    xs = sample_points(fm, params.scheduling_bounds, 2000, rng)
    Xh = np.hstack([xs, rng.standard_normal((2000, N - 6))])
    U, Y = rng.standard_normal((2000, m)), 10 * rng.standard_normal((2000, p))
    ref = observer_drift_reference(fm, params.leaky_faults, sched, Xh, U, Y)
    fn = observer_function(fm, params.leaky_faults, sched)
    got = np.asarray(fn(Xh.T, U.T, Y.T)).T
    assert np.max(np.abs(got - ref) / (1 + np.abs(ref))) < 1e-12
