"""Additive noise: h(0), o(0) ≠ 0. The certificate bounds (15) with a noise floor c₀."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from test_operating_point import designed_at_level
from test_synthesis import _random_case, _reduced_form

import toolbox
from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import ModelError
from toolbox.model.system import StochasticSystem
from toolbox.synthesis.conditions import (
    NoiseFloor,
    dissipation_matrix,
    generator_value,
    lyapunov_matrix,
)


def _with_floor(rng, w, cross=(True, True)):
    N, t = w.N, w.n_tracked
    s, j = np.zeros(2 * t + N), np.zeros(2 * t + N)
    plant_rows = rng.uniform(-0.5, 0.5, 2)  # two plant states carry the additive noise
    for v, k in ((s, plant_rows[0]), (j, plant_rows[1])):
        v[t], v[2 * t] = k, k  # the plant row of x̄ and of e = x̄ − x̂
    return replace(w, floor=NoiseFloor(s, j, *cross))


def test_gamma_with_the_floor_bounds_the_generator_by_c0_and_the_paper_form_does_not():
    """Young's inequality on the cross terms: LV + |z|² − ρ|ṽ|² ≤ [x̃; ṽ]ᵀW[x̃; ṽ] + c₀ with
    H̃ᵀP̄H̃ and ÕᵀP̄Õ doubled in Γ. Without the doubling the linear cross terms break the bound,
    and at x̃ = 0, ṽ = 0 the generator is positive: (20) with no floor cannot hold."""
    rng = np.random.default_rng(3)
    plant, gains, lyap, w = _random_case(rng)
    wf = _with_floor(rng, w)
    P, rho = lyapunov_matrix(lyap), 1.7
    c0 = wf.floor.value(P, wf.jump_intensity)
    W = _reduced_form(dissipation_matrix(plant, gains, lyap, wf, rho), wf)
    W0 = _reduced_form(dissipation_matrix(plant, gains, lyap, w, rho), w)  # H̃, Õ counted once
    exact0 = (
        0.5 * wf.floor.diffusion @ P @ wf.floor.diffusion
        + 0.5 * wf.jump_intensity * wf.floor.jump @ P @ wf.floor.jump
    )
    excess = []
    for _ in range(200):
        xt = rng.standard_normal(W.shape[0] - w.n_disturbance)
        vt = rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        direct = generator_value(plant, gains, lyap, wf, rho, xt, vt)
        assert direct <= z @ W @ z + c0 + 1e-9 * (1 + abs(direct))
        excess.append(direct - (z @ W0 @ z + exact0))
    assert max(excess) > 0  # the cross terms need the doubling
    zero = np.zeros(W.shape[0] - w.n_disturbance)
    origin = generator_value(plant, gains, lyap, wf, rho, zero, np.zeros(w.n_disturbance))
    assert origin == pytest.approx(exact0, rel=1e-12) and 0 < origin <= c0


def test_without_a_multiplicative_term_nothing_is_doubled_and_the_floor_is_exact():
    """Additive noise alone (H̃ = Õ = 0): no cross term, so Γ is the paper's and c₀ is the
    generator's exact constant ½sᵀP̄s + (λ/2)jᵀP̄j."""
    rng = np.random.default_rng(4)
    plant, gains, lyap, w = _random_case(rng)
    plant = {**plant, "H": 0 * plant["H"], "O": 0 * plant["O"]}
    wf = _with_floor(rng, w, cross=(False, False))
    P, rho = lyapunov_matrix(lyap), 2.0
    np.testing.assert_array_equal(dissipation_matrix(plant, gains, lyap, wf, rho),
                                  dissipation_matrix(plant, gains, lyap, w, rho))  # fmt: skip
    W = _reduced_form(dissipation_matrix(plant, gains, lyap, wf, rho), wf)
    c0 = wf.floor.value(P, wf.jump_intensity)
    for _ in range(20):
        xt = rng.standard_normal(W.shape[0] - w.n_disturbance)
        vt = rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        assert generator_value(plant, gains, lyap, wf, rho, xt, vt) == pytest.approx(
            z @ W @ z + c0, rel=1e-10, abs=1e-9
        )


def tank(level_noise: float = 0.01) -> StochasticSystem:
    """ḣ = q − ½√h, q̇ = −2q + u: noise on the level and jumps of the flow that do not vanish
    at the operating point (additive noise after the shift)."""
    h, q = ca.SX.sym("h"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return StochasticSystem(
        name="tank_additive", states=ca.vertcat(h, q), inputs=u, actuator_fault=fa,
        sensor_fault=fs, drift=ca.vertcat(q - 0.5 * ca.sqrt(h), -2.0 * q + u + fa),
        diffusion=ca.vertcat(level_noise, 0.02 * q), jump=ca.vertcat(0, 0.05 * q),
        output=h + fs, jump_intensity=0.2, region={"h": (1.0, 7.0)}, nominal={"h": 4.0},
    )  # fmt: skip


def test_the_operating_point_balances_the_mean_jump_and_keeps_the_floor():
    plant = tank()
    op = toolbox.find_operating_point(plant, y={0: 4.0}, guess={"q": 1.0})
    # the mean drift vanishes: −2q* + u* + λ·0.05q* = 0 with q* = 1
    np.testing.assert_allclose(op.u, [2.0 - 0.2 * 0.05], atol=1e-12)
    dev = toolbox.deviation_model(plant, op)
    np.testing.assert_allclose(dev.diffusion_floor, [0.01, 0.02], atol=1e-15)
    np.testing.assert_allclose(dev.jump_floor, [0.0, 0.05], atol=1e-15)
    assert dev.has_noise_floor and not tank(0.0).has_noise_floor  # q = 0 at the physical origin
    fm = toolbox.fuzzy_model(dev)  # of f + λo(0), h − h(0), o − o(0)
    ex = fm.exactness()
    assert max(ex[k]["max_relative_error"] for k in ("drift", "diffusion", "jump")) < 1e-12


def test_an_origin_that_is_not_a_mean_equilibrium_is_refused():
    """Jumps o(0) ≠ 0 push the mean: with f(0) = 0 the origin is no equilibrium of the mean."""
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    plant = StochasticSystem(name="kick", states=x, inputs=u, drift=-x + u, diffusion=0.0,
                             jump=0.3, output=x, jump_intensity=0.5,
                             region={"x": (-1.0, 1.0)})  # fmt: skip
    with pytest.raises(ModelError, match=r"not an equilibrium of the mean: f\(0\) \+ λo\(0\)"):
        toolbox.fuzzy_model(plant)


@pytest.fixture(scope="module")
def floor_design():
    return designed_at_level(tank())


def test_the_design_records_c0_of_its_own_certificate_and_the_set_counts_it(floor_design):
    d = floor_design
    floor = d.diagnostics["noise_floor"]
    assert d.check.holds and floor["cross_diffusion"] and floor["cross_jump"]
    P = lyapunov_matrix(d.step2.lyapunov(d.step1.P2))
    rules = augmented_rules(d.fuzzy, d.parameters.leaky_faults, np.zeros((1, 2)))
    w = d.certificate_weights(rules)
    assert floor["c0"] == pytest.approx(w.floor.value(P, w.jump_intensity), rel=1e-12)
    assert floor["c0"] > 0
    v = d.diagnostics["validity"]
    assert v["noise_floor"] == floor["c0"] and v["floor_horizon"] == pytest.approx(
        v["level"] / floor["c0"]
    )


def test_the_loop_with_only_its_additive_noise_stays_below_the_floor(floor_design):
    """ṽ → 0: the certificate says E∫₀ᵀ|z|² ≤ c₀T from x̃₀ = 0. The simulated loop (the true
    plant with its additive Wiener and compensated Poisson noise) meets it, and it is not
    vacuous: the noise shows."""
    from toolbox.simulation.worst_case import worst_case_test

    d, T = floor_design, 20.0
    res = worst_case_test(d, horizon=T, dt=2e-3, paths=8, seed=5, energy=1e-12)
    z2 = res.ratio * res.energy  # E∫|z|²
    c0T = res.floor_allowance * res.energy
    assert res.stopped == 0 and res.holds
    assert 0.05 * c0T < z2 < c0T, (z2, c0T)


def test_the_worst_case_injection_holds_with_the_floor_allowance(floor_design):
    from toolbox.simulation.worst_case import worst_case_test

    res = worst_case_test(floor_design, horizon=5.0, dt=2e-3, paths=4, seed=1)
    assert res.holds and res.floor_allowance > 0
    assert res.ratio <= floor_design.rho + res.floor_allowance
    assert res.ratio > 0.3 * res.frozen_norm  # the injected input shows (DC: a slow rise)


def test_the_report_states_what_rho_bounds_and_how_long_the_floor_takes(floor_design):
    from toolbox.app.report import design_report

    text = design_report(floor_design)
    floor = next(line for line in text.splitlines() if line.startswith("| noise floor"))
    c0 = floor_design.diagnostics["noise_floor"]["c0"]
    assert f"c₀ = {c0:.4g}" in floor and "ρE∫₀ᵀ|ṽ|² + c₀T" in floor, floor
    validity = next(line for line in text.splitlines() if line.startswith("| set of validity"))
    horizon = floor_design.diagnostics["validity"]["floor_horizon"]
    assert f"the noise floor alone uses it in {horizon:.4g} s" in validity, validity
    assert f"c₀ = {c0:.4g} per s" in floor


def test_what_is_and_is_not_a_floor():
    """A noise singular at the origin (0.01·Vy/Vx, the origin outside the region) is no floor:
    the factorisation decides, as before floors existed. Round-off of the terms that cancel
    (0.1(q + 0.7) − 0.07 = −1.4·10⁻¹⁷) is no floor either. A small real floor on a state of a
    plant whose other state is large (1e-4 K/√s beside 2·10⁵ Pa) is kept by the shift."""
    vx, vy, u = ca.SX.sym("Vx"), ca.SX.sym("Vy"), ca.SX.sym("u")
    singular = StochasticSystem(name="s", states=ca.vertcat(vx, vy), inputs=u,
                                drift=ca.vertcat(-vx + 15 + u, -vy), diffusion=ca.vertcat(0, 0.01 * vy / vx),
                                jump=ca.vertcat(0, 0), output=vx, jump_intensity=0.0,
                                region={"Vx": (10.0, 20.0)}, nominal={"Vx": 15.0})  # fmt: skip
    assert not singular.has_noise_floor
    assert singular.mean_terms()["h"] is singular.h
    q = ca.SX.sym("q")
    roundoff = StochasticSystem(name="r", states=q, inputs=u, drift=-q + u,
                                diffusion=0.1 * (q + 0.7) - 0.07, jump=0, output=q,
                                jump_intensity=0.0, region={"q": (-1.0, 1.0)})  # fmt: skip
    assert float(ca.Function("h", [q], [roundoff.h])(0.0)) != 0.0  # the round-off is there
    assert not roundoff.has_noise_floor
    P, T = ca.SX.sym("P"), ca.SX.sym("T")
    vessel = StochasticSystem(name="v", states=ca.vertcat(P, T), inputs=u,
                              drift=ca.vertcat(-(P - 2e5) + 1e3 * (T - 300), -(T - 300) + u),
                              diffusion=ca.vertcat(0, 1e-4), jump=ca.vertcat(0, 0),
                              output=ca.vertcat(P, T), jump_intensity=0.0,
                              region={"T": (250.0, 350.0)}, nominal={"P": 2e5, "T": 300.0})  # fmt: skip
    op = toolbox.find_operating_point(vessel, x={"P": 2e5, "T": 300.0})
    dev = toolbox.deviation_model(vessel, op)
    np.testing.assert_allclose(dev.diffusion_floor, [0.0, 1e-4], rtol=1e-12)


def test_a_mean_equilibrium_found_to_round_off_is_accepted_with_its_floor():
    """Additive noise h(0) = 0.001 on a stage whose operating point least squares found at
    v* = −1.7·10⁻¹⁸: f(0) ≈ 2·10⁻¹⁷ is round-off of the row over the region (size of order
    1), not a missing equilibrium; the constants of the shifted row fold away, so the terms
    that cancel at 0 alone are of the size of the round-off itself."""
    x, v, u = ca.SX.sym("x"), ca.SX.sym("v"), ca.SX.sym("u")
    plant = StochasticSystem(
        name="noisy_stage", states=ca.vertcat(x, v), inputs=u,
        drift=ca.vertcat(v, u - 200.0 * x - 2.0 * v - 0.5 * ca.tanh(v / 0.05)),
        diffusion=ca.vertcat(0, 0.05 * v + 0.001), jump=ca.vertcat(0, 0), output=ca.vertcat(x, v),
        jump_intensity=0.0, region={"v": (-0.3, 0.3)}, nominal={"x": 0.02},
    )  # fmt: skip
    op = toolbox.OperatingPoint(np.array([0.02, -1.74297104e-18]), np.array([4.0]),
                                np.array([0.02, -1.74297104e-18]), ("x", "v"), ("u",))  # fmt: skip
    dev = toolbox.deviation_model(plant, op)
    assert dev.has_noise_floor and dev.diffusion_floor[1] == pytest.approx(0.001)
    fm = toolbox.fuzzy_model(dev)
    assert max(max(r["per_component"]) for r in fm.exactness().values()) < 1e-14
