"""The baseline: deterministic SOS tracking design fed with the raw sampled measurement."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import pendulum_like

from toolbox.augmented.reference import extended_reference
from toolbox.augmented.vertices import augmented_rules, corner_states
from toolbox.errors import ToolboxError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.models.agv import agv_design_parameters
from toolbox.models.agv_lane_change import double_lane_change
from toolbox.simulation.baseline import OutputFeedbackLoop, design_baseline, measured_indices
from toolbox.simulation.loop import StochasticPlant
from toolbox.simulation.metrics import lateral_offset
from toolbox.simulation.scenario import reference_input
from toolbox.simulation.sde import simulate_sde


@pytest.fixture(scope="module")
def agv_baseline(agv_system):
    fm = polynomial_fuzzy_model(agv_system, mode="operating-points")
    params = agv_design_parameters(gain_scheduling="scheduled")
    return fm, params, design_baseline(fm, params, log=lambda *_: None)


def test_baseline_gains_stabilise_every_vertex_model(agv_baseline):
    """The deterministic design (32) with the performance block: every rule at every
    scheduling corner is Hurwitz with its own corner gain."""
    fm, params, base = agv_baseline
    assert base.step1.worst_vertex_eigenvalue < 0
    sched = base.schedule
    rules = augmented_rules(
        fm, params.leaky_faults, corner_states(fm, sched.variables, sched.corners)
    )
    n = fm.system.n_states
    for i in range(fm.n_rules):
        for c in range(sched.corners.shape[0]):
            A = rules.A[i, c, :n, :n] + rules.B[i, c, :n] @ sched.K1[c]
            assert np.linalg.eigvals(A).real.max() < 0


def test_measured_state_is_the_raw_output(agv_system):
    assert measured_indices(agv_system).tolist() == [0, 1, 2]
    with pytest.raises(ToolboxError, match="selects states"):
        measured_indices(pendulum_like())  # y = p + 0.1p³: not a selection of states


def test_noise_free_baseline_tracks_the_lane_change_without_faults(agv_baseline):
    fm, params, base = agv_baseline
    sc = double_lane_change(horizon=15.0)
    zero = lambda t: np.zeros(1)  # noqa: E731
    mats = params.matrices(6, 6, 2, 0, 0)
    ref = extended_reference(mats["A_r"], mats["B_r"], np.zeros((0, 0)), np.zeros((0, 0)))
    plant = StochasticPlant(fm.system, zero, zero)
    loop = OutputFeedbackLoop(
        plant, base, ref, reference_input(sc.desired, mats["A_r"], mats["B_r"])
    )
    xd0 = sc.desired(0.0)[0]
    res = simulate_sde(loop.drift, None, None, np.concatenate([xd0, xd0]), sc.dt, sc.n_steps,
                       extra_sources=loop.sources, record_every=10)  # fmt: skip
    assert not res.events
    lat = lateral_offset(res.x[0, :, :6], res.x[0, :, 6:])
    assert np.abs(lat).max() < 0.5, np.abs(lat).max()
    assert abs(lat[-1]) < 0.05


def test_compiled_baseline_fields_equal_the_numpy_route(agv_baseline):
    import shutil

    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    fm, params, base = agv_baseline
    sc = double_lane_change(horizon=1.0)
    mats = params.matrices(6, 6, 2, 0, 0)
    ref = extended_reference(mats["A_r"], mats["B_r"], np.zeros((0, 0)), np.zeros((0, 0)))
    r = reference_input(sc.desired, mats["A_r"], mats["B_r"])
    loops = [
        OutputFeedbackLoop(
            StochasticPlant(fm.system, sc.f_a, sc.f_s, sc.v_std, sc.n_std), base, ref, r, compiled=c
        )
        for c in (True, False)
    ]
    assert loops[0].compiled and not loops[1].compiled
    rng = np.random.default_rng(2)
    xd0 = sc.desired(0.0)[0]
    Z = np.concatenate([xd0, xd0]) + 0.1 * rng.standard_normal((5, 12))
    assert loops[0].sources == {"v": 3, "n": 2}  # the noise-free v₁..₃ and n₃ are not drawn
    xi = {"v": rng.standard_normal((5, 3)), "n": rng.standard_normal((5, 2))}
    fast, plain = (lp.drift(0.7, Z, xi) for lp in loops)
    np.testing.assert_allclose(fast, plain, rtol=1e-12, atol=1e-10)
    for name in ("diffusion", "jump"):
        np.testing.assert_allclose(getattr(loops[0], name)(0.7, Z), getattr(loops[1], name)(0.7, Z))
