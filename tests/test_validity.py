"""The set of validity of a certificate: the largest level set of V in the region × box."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_pendulum
from tests_paths import AGV_DESIGN

from toolbox.errors import ToolboxError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.synthesis.conditions import lyapunov_matrix
from toolbox.synthesis.design import design
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.validity import RegionValidity, region_validity


@pytest.fixture(scope="module")
def pendulum_design():
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise",
                              verification_samples=500, observer_disk=(20.0, 20.0))  # fmt: skip
    return design(fm, params, log=lambda *_: None)


def _P(d):
    return lyapunov_matrix(d.step2.lyapunov(d.step1.P2))


def test_the_level_set_touches_its_binding_bound_and_no_other(pendulum_design):
    d = pendulum_design
    P, t = _P(d), d.step1.P2.shape[0]
    v = region_validity(P, d.system, d.scheduling_box, t, d.rho)
    assert v.level > 0 and v.binding
    Pinv = np.linalg.inv(P)
    lam, vec = np.linalg.eigh(P)
    rng = np.random.default_rng(0)
    U = rng.standard_normal((20000, P.shape[0]))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    boundary = np.sqrt(2 * v.level) * (U @ (vec / np.sqrt(lam)).T)  # ½x̃ᵀP̄x̃ = γ*
    assert np.allclose(0.5 * np.einsum("si,ij,sj->s", boundary, P, boundary), v.level)
    for name, (lo, hi) in d.system.region.bounds.items():
        j = t + d.system.state_index(name)
        c = np.zeros(P.shape[0])
        c[j] = 1.0
        reach = np.sqrt(2 * v.level * c @ Pinv @ c)  # the ellipsoid's extent along x_j
        assert reach <= min(-lo, hi) * (1 + 1e-12)
        assert np.abs(boundary[:, j]).max() <= reach * (1 + 1e-9)
        assert v.semi_axes[name] == pytest.approx(reach)
    # γ* is the largest level: the set touches the binding bound, at this point of its boundary
    label, rest = v.binding.split(": ")
    name = rest.split()[0]
    lo, hi = d.system.region.bounds.get(name, d.scheduling_box.get(name))
    c = np.zeros(P.shape[0])
    c[t + d.system.state_index(name)] = 1.0
    if label == "x̂":
        c[2 * t + d.system.state_index(name)] = -1.0
    touch = np.sqrt(2 * v.level / (c @ Pinv @ c)) * (Pinv @ c)
    assert 0.5 * touch @ P @ touch == pytest.approx(v.level)
    assert c @ touch == pytest.approx(min(-lo, hi))


def test_the_design_records_its_validity(pendulum_design):
    rec = pendulum_design.diagnostics["validity"]
    assert rec["level"] > 0 and rec["disturbance_energy"] == pytest.approx(
        rec["level"] / pendulum_design.rho
    )
    # the typed view the worst-case test reads: the set computed again from P̄, field by field
    d = pendulum_design
    v = region_validity(_P(d), d.system, d.scheduling_box, d.step1.P2.shape[0], d.rho)
    assert d.validity == v and RegionValidity.from_dict(v.to_dict(), v.rho) == v


def test_a_region_that_excludes_the_origin_has_no_level_set(agv_system):
    from toolbox.synthesis.record import Design

    d = Design.load(AGV_DESIGN, agv_system)
    v = region_validity(_P(d), d.system, d.scheduling_box, d.step1.P2.shape[0], d.rho)
    assert v.level == 0 and "Vx ∈ [10, 20]" in v.binding and "deviation" in v.binding
    assert v.exit_probability(0.0, 0.0) == 1.0


def test_exit_probability_is_villes_bound():
    v = RegionValidity(10.0, "x: p ≤ 1", {"p": 1.0}, 0.5, 20.0)
    assert v.exit_probability(1.0, 0.2) == pytest.approx((1.0 + 20.0 * 0.2) / 10.0)
    assert v.exit_probability(20.0, 0.0) == 1.0


def test_an_indefinite_lyapunov_matrix_is_refused(pendulum_design):
    d = pendulum_design
    P = -_P(d)
    with pytest.raises(ToolboxError, match="not positive definite"):
        region_validity(P, d.system, d.scheduling_box, d.step1.P2.shape[0], d.rho)


def test_a_bounded_command_limits_the_level_set_with_room_for_the_feedforward(pendulum_design):
    """|M x̃| ≤ b − a on Ω(γ*): γ* = (b − a)²/(2 MP̄⁻¹Mᵀ) when the command binds, a = b/2 with a
    feedforward of r (its admitted |r_i| = a / max |K₃|), a = 0 without one."""
    from toolbox.synthesis.validity import InputBound

    d = pendulum_design
    P, t = _P(d), d.step1.P2.shape[0]
    free = region_validity(P, d.system, d.scheduling_box, t, d.rho)
    M = np.zeros((1, P.shape[0]))
    M[0, t] = 1.0  # the command follows the first plant state
    Pinv = np.linalg.inv(P)
    reach_free = np.sqrt(2 * free.level * M[0] @ Pinv @ M[0])
    b = 0.25 * reach_free  # tight enough to bind
    K3 = np.array([[0.0, 4.0]])
    for k3, room in ((None, b), (K3, b / 2)):
        v = region_validity(P, d.system, d.scheduling_box, t, d.rho,
                            inputs=[InputBound("u", M, k3, -b, 3 * b)])  # fmt: skip
        assert v.binding == f"u: u within [{-b:g}, {3 * b:g}]"
        assert v.level == pytest.approx(room**2 / (2 * M[0] @ Pinv @ M[0]))
        rec = v.inputs["u"]
        assert rec["max_feedback_in_set"] == pytest.approx(room)
        assert rec["reference_reserve"] == pytest.approx(b - room)
    assert rec["reference_bound"] == [float("inf"), pytest.approx(b / 2 / 4.0)]
    wide = region_validity(
        P,
        d.system,
        d.scheduling_box,
        t,
        d.rho,
        inputs=[InputBound("u", M, None, -10 * reach_free, 10 * reach_free)],
    )
    assert wide.level == pytest.approx(free.level) and wide.binding == free.binding
    outside = region_validity(P, d.system, d.scheduling_box, t, d.rho,
                              inputs=[InputBound("u", M, None, 0.1, 1.0)])  # fmt: skip
    assert outside.level == 0 and "u = 0 is outside the range" in outside.binding
