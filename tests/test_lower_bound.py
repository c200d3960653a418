"""The frozen-point lower bound of ρ: the H∞ norm it rests on, and a bound that can fail."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import small_pendulum

import toolbox.synthesis.vertex_lmis as vertex_lmis_module
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.synthesis.design import design
from toolbox.synthesis.lower_bound import hinf_norm
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import resolve_design
from toolbox.synthesis.step2 import solve_step2


def test_hinf_norm_of_a_resonance_and_of_random_systems_against_a_sweep():
    z, w0 = 0.1, 3.0
    A = np.array([[0.0, 1.0], [-(w0**2), -2 * z * w0]])
    g, w = hinf_norm(A, np.array([[0.0], [w0**2]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    assert g == pytest.approx(1 / (2 * z * np.sqrt(1 - z * z)), rel=1e-5)
    assert w == pytest.approx(w0 * np.sqrt(1 - 2 * z * z), rel=1e-3)
    rng = np.random.default_rng(0)
    for _ in range(3):
        n = 6
        A = rng.standard_normal((n, n))
        A -= (np.linalg.eigvals(A).real.max() + 0.3) * np.eye(n)
        B, C, D = (
            rng.standard_normal((n, 3)),
            rng.standard_normal((2, n)),
            0.1 * rng.standard_normal((2, 3)),
        )
        sweep = max(np.linalg.svd(C @ np.linalg.solve(1j * f * np.eye(n) - A, B) + D, compute_uv=False)[0]
                    for f in np.linspace(0.0, 40.0, 8001))  # fmt: skip
        g, _ = hinf_norm(A, B, C, D)
        assert sweep <= g <= sweep * (1 + 1e-3)
    assert hinf_norm(np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))[0] == float("inf")
    # zero DC gain and real poles: s/((s+1)(s+2)) peaks at ω = √2 with 1/3
    g, w = hinf_norm(
        np.diag([-1.0, -2.0]), np.ones((2, 1)), np.array([[-1.0, 2.0]]), np.zeros((1, 1))
    )
    assert g == pytest.approx(1 / 3, rel=1e-5) and w == pytest.approx(np.sqrt(2), rel=1e-2)
    assert hinf_norm(-np.eye(1), np.ones((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))[0] <= 1e-12


@pytest.fixture(scope="module")
def pendulum():
    fm = polynomial_fuzzy_model(small_pendulum())
    # the plant's units: the tests below solve Step II again on the design's own data
    params = DesignParameters(Q_T=[2.0, 1.0], observer_disk=(20.0, 20.0), verification_samples=2000,
                              scaling="none")  # fmt: skip
    d = design(fm, params, log=lambda *_: None)
    return fm, d.parameters, d  # the parameters as design() resolved them (the leak)


def test_every_design_records_its_bound_and_rho_dominates_it(pendulum):
    _fm, _params, d = pendulum
    lb = d.diagnostics["lower_bound"]
    assert 0 < lb["value"] <= d.rho and lb["ratio"] == pytest.approx(d.rho / lb["value"])
    assert lb["evaluated"] >= 9 and len(lb["point"]) == 2


def test_a_certificate_forced_below_the_bound_is_infeasible(pendulum):
    """Step II again with this design's gains fixed: at ρ = 0.9 × bound it must be infeasible
    (Clarabel's Farkas certificate checked), at the design's own ρ feasible."""
    fm, params, d = pendulum
    setup = resolve_design(fm, params)
    bound = d.diagnostics["lower_bound"]["value"]
    structure = (
        "full" if d.step2.Pte is not None else params.lyapunov_structure
    )  # the certificate's
    common = dict(gain_scheduling=params.gain_scheduling, margin=params.margin,
                  feedforward=params.feedforward_mode, fixed_L=d.step2.L,
                  lyapunov_structure=structure)  # fmt: skip
    below = solve_step2(setup.rules, d.step1, setup.weights, d.step2.c, 0.9 * bound,
                        backend="clarabel", **common)  # fmt: skip
    assert not below.feasible and below.summary["status"] == "infeasible"
    assert below.summary["infeasibility_certificate"]["holds"]
    at = solve_step2(setup.rules, d.step1, setup.weights, d.step2.c, 1.01 * d.rho, backend="dsdp",
                     **common)  # fmt: skip
    assert at.feasible


def test_the_bound_catches_a_broken_gamma(pendulum, monkeypatch):
    """A Γ with the disturbance matrix D̃ scaled by 0.2 (a wrong D̃) certifies a ρ below the
    true loop's bound, which no valid certificate can: the bound exposes it."""
    fm, params, d = pendulum
    real = vertex_lmis_module.dissipation_matrix

    def broken(plant, gains, lyap, w, rho, *rest):
        return real(plant, gains, lyap, replace(w, D1=0.2 * w.D1, D2=0.2 * w.D2), rho, *rest)

    monkeypatch.setattr(vertex_lmis_module, "dissipation_matrix", broken)
    setup = resolve_design(fm, params)
    wrong = solve_step2(setup.rules, d.step1, setup.weights, d.step2.c, None,
                        params.gain_scheduling, params.margin, "dsdp",
                        feedforward=params.feedforward_mode, fixed_L=d.step2.L,
                        lyapunov_structure=params.lyapunov_structure)  # fmt: skip
    assert wrong.feasible
    assert wrong.rho < d.diagnostics["lower_bound"]["value"], (
        wrong.rho,
        d.diagnostics["lower_bound"],
    )


def _scalar_weights(qT: float, qE: float, D1, D2):
    from toolbox.synthesis.conditions import Weights, performance_weight

    return Weights(Q=performance_weight(np.array([[qT]]), np.array([[qE]]), 1), R=np.eye(1),
                   Ar=-np.eye(1), Br=np.eye(1), D1=np.atleast_2d(D1), D2=np.atleast_2d(D2),
                   jump_intensity=0.0)  # fmt: skip


@pytest.mark.parametrize(("pole", "floor"), [(0.0, 5.0), (-1.0, 2.5)])
def test_the_structural_floor_of_a_noisy_sensor(pole, floor):
    """ẋ = ax + v, y = x + n, z² = q_T x² + q_E e² (q_T + q_E = 5). n = −x hides x, so
    |z|²/|ṽ|² = 5|x|²/(|v|² + |x|²), largest as ω → 0: 5 for the integrator (a constant offset
    that integrates), 5/2 for a = −1. A noise-free sensor sees every disturbance: no floor."""
    from toolbox.synthesis.floor import frozen_floor

    plant = {"A": np.array([[pole]]), "C": np.eye(1), "O": np.zeros((1, 1))}
    value, omega = frozen_floor(plant, _scalar_weights(2.0, 3.0, [1.0, 0.0], [0.0, 1.0]))
    assert value == pytest.approx(floor, rel=1e-6) and omega < 1e-3
    assert frozen_floor(plant, _scalar_weights(2.0, 3.0, [1.0], [0.0]))[0] == 0.0


def test_every_design_records_a_floor_below_its_bound(pendulum):
    """No design does better than the floor, the designed loop included: floor ≤ bound ≤ ρ."""
    _fm, _params, d = pendulum
    lb = d.diagnostics["lower_bound"]
    assert 0 < lb["floor"]["value"] <= lb["value"] <= d.rho, lb
    assert (
        lb["floor"]["evaluated"] == 3 + 1
    )  # the grid of the region (θ alone) and the bound's point
