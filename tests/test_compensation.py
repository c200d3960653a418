"""Matched fault compensation: the fault states leave the tracking block exactly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import small_pendulum

from toolbox.augmented.faults import FaultModelSpec, augment
from toolbox.augmented.vertices import AugmentedRules
from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.synthesis.compensation import compensated_gains, matched_input_map, matched_residual
from toolbox.synthesis.conditions import Weights, dissipation_matrix, performance_weight
from toolbox.synthesis.design import design
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import fault_mode_diagnostics


def _matched_case(rng, n=3, m=2, d=1, k=2, p=2, unmatched=0.0):
    """Augmented plant (8) with G = BΠ (+ ``unmatched`` · a direction outside range B)."""
    spec = FaultModelSpec(alpha=(0.8, 0.16, 0.04), beta=(0.7, 0.2, 0.1), h=0.1)
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
    Pi = rng.standard_normal((m, d))
    G = B @ Pi + unmatched * np.linalg.svd(B)[0][:, m:][:, :d]
    C, S = rng.standard_normal((p, n)), rng.standard_normal((p, 1))
    Ab, Bb, Cb = augment(A, B, G, C, S, spec.actuator_matrix(d), spec.sensor_matrix(1))
    N = Ab.shape[0]
    H = np.zeros((N, N))
    H[:n, :n] = np.diag(rng.uniform(0, 0.2, n))
    O = np.zeros((N, N))  # noqa: E741 - the paper's name
    O[:n, :n] = np.diag(rng.uniform(0, 0.2, n))
    return {"A": Ab, "B": Bb, "C": Cb, "H": H, "O": O}, Pi, n, N


def _spd(rng, k):
    X = rng.standard_normal((k, k))
    return X @ X.T + k * np.eye(k)


def _weights(rng, n, N, m, p):
    D1 = np.hstack([np.eye(N), np.zeros((N, p))])
    D2 = np.hstack([np.zeros((p, N)), np.eye(p)])
    return Weights(
        Q=performance_weight(np.diag(rng.uniform(0.5, 2, n)), 2 * np.eye(N), N, n_tracked=n),
        R=np.diag(rng.uniform(0.01, 1, m)),
        Ar=-np.diag(rng.uniform(0.5, 3, n)),
        Br=np.eye(n),
        D1=D1,
        D2=D2,
        jump_intensity=0.3,
    )


def _full_state_generator(plant, gains, lyap, w, Pi, rho, xr, xbar, e, v, r):
    """``LV + zᵀz − ρ|ṽ|²`` from the full loop with the fault states F inside x̄.

    Plant (8) with x̄ = [x, F_a, F_s], observer (10), reference (11) and the
    controller u = K̄₁(x̂ − x̄_r) + K₂x̄_r; V = ½(x_rᵀP₁x_r + c xᵀYx + eᵀP₃e) and
    the weighted input is the net actuation u + Π f_a.
    """
    n, N = xr.size, xbar.size
    A, B, C, H, O = (plant[k] for k in "ABCHO")  # noqa: E741
    K1, K2, L = gains["K1"], gains["K2"], gains["L"]
    pad = np.concatenate([xr, np.zeros(N - n)])
    u = K1 @ (xbar - e - pad) + K2 @ pad
    nv = w.D1.shape[1]
    dxr = w.Ar @ xr + w.Br @ r
    dxbar = A @ xbar + B @ u + w.D1 @ v
    de = (A - L @ C) @ e + (w.D1 - L @ w.D2) @ v
    P1, Y, P3, c = lyap["P1"], lyap["Y"], lyap["P3"], lyap["c"]

    def V(a, x, b):
        return 0.5 * (a @ P1 @ a + c * x[:n] @ Y @ x[:n] + b @ P3 @ b)

    grad = P1 @ xr @ dxr + c * (Y @ xbar[:n]) @ dxbar[:n] + (P3 @ e) @ de
    hx, ox = H @ xbar, O @ xbar  # e inherits the plant's noise and jumps
    ito = 0.5 * (c * hx[:n] @ Y @ hx[:n] + hx @ P3 @ hx)
    jump = w.jump_intensity * (V(xr, xbar + ox, e + ox) - V(xr, xbar, e))
    u_net = u + Pi @ xbar[n : n + Pi.shape[1]]
    track = xbar[:n] - xr
    Q_T = w.Q[:n, :n]
    z = track @ Q_T @ track + e @ w.Q[2 * n :, 2 * n :] @ e + u_net @ w.R @ u_net
    assert v.size == nv
    return grad + ito + jump + z - rho * (v @ v + r @ r)


def _reduced_form(G, w, m):
    a = 2 * w.n_tracked + w.N
    b = a + m
    keep = np.r_[0:a, b : G.shape[0]]
    return G[np.ix_(keep, keep)] - G[np.ix_(keep, range(a, b))] @ np.linalg.solve(
        G[a:b, a:b], G[np.ix_(range(a, b), keep)]
    )


@pytest.mark.parametrize("unmatched", [0.0, 0.5])
def test_matched_gamma_is_the_full_state_generator(unmatched):
    rng = np.random.default_rng(11)
    plant, Pi, n, N = _matched_case(rng, unmatched=unmatched)
    m, p = plant["B"].shape[1], plant["C"].shape[0]
    w = _weights(rng, n, N, m, p)
    gains = {
        "K1": compensated_gains(rng.standard_normal((m, n)), Pi, N),
        "K2": np.hstack([rng.standard_normal((m, n)), np.zeros((m, N - n))]),
        "L": rng.standard_normal((N, p)),
    }
    lyap = {"P1": _spd(rng, n), "P3": _spd(rng, N), "c": 2.5, "Y": np.linalg.inv(_spd(rng, n))}
    rho = 1.3
    W = _reduced_form(dissipation_matrix(plant, gains, lyap, w, rho), w, m)
    diffs = []
    for _ in range(20):
        xr, xbar, e = rng.standard_normal(n), rng.standard_normal(N), rng.standard_normal(N)
        v, r = rng.standard_normal(w.D1.shape[1]), rng.standard_normal(n)
        zt = np.concatenate([xr, xbar[:n], e, v, r])
        direct = _full_state_generator(plant, gains, lyap, w, Pi, rho, xr, xbar, e, v, r)
        diffs.append(abs(zt @ W @ zt - direct) / max(1.0, abs(direct)))
    residual = matched_residual(plant["A"], plant["B"], gains["K1"], n)
    if unmatched == 0.0:
        # the fault states F are random and nonzero, yet Γ on [x_r, x, e, ṽ] is exact
        assert max(diffs) < 1e-10 and residual < 1e-12
    else:
        # an unmatched fault couples F into x: Γ would silently miss it, the residual says so
        assert max(diffs) > 1e-3 and residual > 0.1


def _rules(plant) -> AugmentedRules:
    arrays = {k: plant[k][None, None] for k in "ABCHO"}
    return AugmentedRules(n=3, n_fa=3, n_fs=3, **arrays)


def test_matched_input_map_finds_pi_and_rejects_an_unmatched_fault():
    rng = np.random.default_rng(12)
    plant, Pi, _n, _N = _matched_case(rng)
    np.testing.assert_allclose(matched_input_map(_rules(plant), 1), Pi, atol=1e-12)
    bad, _Pi, _n, _N = _matched_case(rng, unmatched=0.3)
    with pytest.raises(SynthesisError, match=r"rule 0, corner 0.*fault_treatment = 'leak'"):
        matched_input_map(_rules(bad), 1)


def test_matched_treatment_allows_exact_fault_models():
    spec = DesignParameters(faults=FaultModelSpec(h=0.1)).faults
    with pytest.raises(SynthesisError, match="fault_treatment = 'matched'"):
        fault_mode_diagnostics(spec, (1.0, 1.0), "leak")
    info = fault_mode_diagnostics(spec, (1.0, 0.95), "matched")
    assert abs(info["actuator"]["slowest_mode_with_leak"]) < 1e-9
    assert info["sensor"]["slowest_mode_with_leak"] < -0.1
    with pytest.raises(SynthesisError, match="fault_treatment"):
        DesignParameters(fault_treatment="cancel")
    with pytest.raises(SynthesisError, match="fault_leak"):
        DesignParameters(fault_leak=(1.0, 0.9, 0.8))
    p = DesignParameters(fault_treatment="matched", fault_leak=(1.0, 0.95))
    assert DesignParameters.from_dict(p.to_dict()) == p
    assert p.leaky_faults.alpha == spec.alpha
    assert p.leaky_faults.beta == tuple(0.95 * b for b in spec.beta)


@pytest.fixture(scope="module")
def matched_design():
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(
        Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", scales=(3.0,),
        verification_samples=10_000, observer_disk=(20.0, 20.0),
        fault_treatment="matched", fault_leak=(1.0, 0.95),
    )  # fmt: skip
    return design(fm, params, log=lambda *_: None)


def test_matched_design_is_certified_with_an_exact_actuator_fault_model(matched_design):
    d = matched_design
    n, N = 2, 2 + 3 + 3
    assert d.step1.P2.shape == (n, n) and d.step2.P1.shape == (n, n)
    assert d.step2.P3.shape == (N, N)
    K1 = d.gains["K1"]
    assert K1.shape == (2, 1, N)
    np.testing.assert_allclose(K1[..., n], -1.0, atol=1e-12)  # u = … − f̂_a: the fault enters as u
    np.testing.assert_allclose(K1[..., n + 1 :], 0.0)
    assert d.check.holds and d.check.compensation_residual < 1e-12
    assert d.diagnostics["fault_treatment"] == "matched"
    # the observer keeps the integrating fault mode and still converges
    assert d.diagnostics["observer_poles"]["max_real"] < 0


def test_matched_design_rejects_undetectable_exact_fault_models():
    # Σα = Σβ = 1: a constant f_a (it shifts the equilibrium angle) and a constant angle
    # bias f_s cancel in y, so one output cannot separate two constant faults
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(
        Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", fault_treatment="matched",
        fault_leak=1.0, observer_disk=None,
    )  # fmt: skip
    with pytest.raises(SynthesisError, match=r"PBH.*λ = \S+ on \[p, fa\(t\).*not visible in y"):
        design(fm, params, log=lambda *_: None)


def test_matched_design_keeps_its_treatment_in_design_json(matched_design, tmp_path):
    from toolbox.synthesis.record import Design

    path = matched_design.save(tmp_path / "design.json")
    doc = Design.read(path)
    assert Design.load(path, matched_design.fuzzy).parameters == matched_design.parameters
    assert doc["parameters"]["fault_treatment"] == "matched"
    assert doc["parameters"]["fault_leak"] == [1.0, 0.95]
    assert doc["verification"]["compensation_residual"] < 1e-12
    again = DesignParameters.from_dict(doc["parameters"])
    assert replace(again) == matched_design.parameters


def test_a_plant_without_faults_designs():
    """No actuator and no sensor fault: Π has no columns, and the design runs to a verified
    certificate (matched_input_map raised a bare ValueError on the empty fault block)."""
    import casadi as ca

    from toolbox.model.system import StochasticSystem

    p, q, u = ca.SX.sym("p"), ca.SX.sym("q"), ca.SX.sym("u")
    plant = StochasticSystem(
        name="faultless-pendulum", states=ca.vertcat(p, q), inputs=u,
        drift=ca.vertcat(q, -2.0 * ca.sin(p) - 0.5 * q + u),
        diffusion=ca.vertcat(0, 0.02 * q), jump=ca.vertcat(0, 0.05 * q), output=p,
        jump_intensity=0.1, region={"p": (-1.0, 1.0)},
    )  # fmt: skip
    fm = polynomial_fuzzy_model(plant)
    d = design(fm, DesignParameters(verification_samples=500), log=None)
    assert plant.n_actuator_faults == 0 and plant.n_sensor_faults == 0
    assert d.check.holds and np.isfinite(d.rho)
