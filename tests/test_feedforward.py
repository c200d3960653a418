"""The tracking feedforward: K₂, K₃ by model inversion, certified in Γ, and a loop that tracks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_pendulum

from toolbox.augmented.vertices import AugmentedRules
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.synthesis.conditions import (
    Weights,
    dissipation_matrix,
    generator_value,
    performance_weight,
)
from toolbox.synthesis.design import design
from toolbox.synthesis.feedforward import inversion_gains
from toolbox.synthesis.parameters import DesignParameters


def _case(rng, n=2, m=2, N=4):
    plant = {"A": rng.standard_normal((N, N)), "B": rng.standard_normal((N, m)),
             "C": rng.standard_normal((1, N)), "H": 0.1 * np.eye(N), "O": 0.1 * np.eye(N)}  # fmt: skip
    gains = {"K1": rng.standard_normal((m, N)), "K2": rng.standard_normal((m, N)),
             "L": rng.standard_normal((N, 1)), "K3": rng.standard_normal((m, N))}  # fmt: skip
    X = rng.standard_normal((N, N))
    lyap = {"P1": X @ X.T + N * np.eye(N), "P3": X.T @ X + N * np.eye(N), "c": 2.0,
            "Y": np.linalg.inv(X @ X.T + np.eye(N))}  # fmt: skip
    w = Weights(Q=performance_weight(np.eye(N), 2 * np.eye(N), N), R=np.diag([0.1, 0.3]),
                Ar=-np.eye(N), Br=np.eye(N), D1=np.hstack([np.eye(N), np.zeros((N, 1))]),
                D2=np.hstack([np.zeros((1, N)), np.eye(1)]), jump_intensity=0.2)  # fmt: skip
    return plant, gains, lyap, w


def test_the_feedforward_of_r_enters_gamma_as_the_generator_says():
    """With u = K₁(x̂ − x_r) + K₂x_r + K₃r, the Schur form of Γ equals LV + zᵀz − ρṽᵀṽ, and the
    K₃ part is exactly x̃ᵀP̄[0; BK₃r; 0] + the change of uᵀRu (computed here by hand)."""
    rng = np.random.default_rng(4)
    plant, gains, lyap, w = _case(rng)
    N, m, rho = w.N, 2, 3.0
    G = dissipation_matrix(plant, gains, lyap, w, rho)
    a, b = 3 * N, 3 * N + m
    keep = np.r_[0:a, b : G.shape[0]]
    W = G[np.ix_(keep, keep)] - G[np.ix_(keep, range(a, b))] @ np.linalg.solve(
        G[a:b, a:b], G[np.ix_(range(a, b), keep)])  # fmt: skip
    without = {k: v for k, v in gains.items() if k != "K3"}
    P = np.zeros((3 * N, 3 * N))
    P[:N, :N], P[N : 2 * N, N : 2 * N], P[2 * N :, 2 * N :] = (
        lyap["P1"],
        2.0 * lyap["Y"],
        lyap["P3"],
    )
    for _ in range(10):
        xt, vt = rng.standard_normal(3 * N), rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        full = generator_value(plant, gains, lyap, w, rho, xt, vt)
        assert z @ W @ z == pytest.approx(full, rel=1e-10, abs=1e-9)
        r = vt[N + 1 :]
        u0 = (
            (gains["K2"] - gains["K1"]) @ xt[:N]
            + gains["K1"] @ xt[N : 2 * N]
            - gains["K1"] @ xt[2 * N :]
        )
        u1 = u0 + gains["K3"] @ r
        push = np.zeros(3 * N)
        push[N : 2 * N] = plant["B"] @ gains["K3"] @ r
        by_hand = (generator_value(plant, without, lyap, w, rho, xt, vt) + (P @ xt) @ push
                   + u1 @ w.R @ u1 - u0 @ w.R @ u0)  # fmt: skip
        assert full == pytest.approx(by_hand, rel=1e-10, abs=1e-9)


def test_inversion_gains_hold_a_realisable_reference_exactly():
    """For a plant with B invertible every reference is realisable: B(K₂x_r + K₃r) must equal
    ẋ_r − A x_r for any x_r, r (no residual), at every vertex the gain serves."""
    rng = np.random.default_rng(5)
    n_rules, V, N, m = 2, 1, 2, 2
    A = rng.standard_normal((n_rules, V, N, N))
    B = np.broadcast_to(rng.standard_normal((N, m)), (n_rules, V, N, m)).copy()
    zeros = np.zeros((n_rules, V, N, N))
    rules = AugmentedRules(A=A, B=B, C=np.zeros((n_rules, V, 1, N)), H=zeros, O=zeros, n=N,
                           n_fa=0, n_fs=0)  # fmt: skip
    Ar, Br = -2.0 * np.eye(N), 2.0 * np.eye(N)
    w = Weights(Q=np.eye(3 * N), R=np.eye(m), Ar=Ar, Br=Br, D1=np.eye(N), D2=np.zeros((1, N)),
                jump_intensity=0.0)  # fmt: skip
    K2, K3 = inversion_gains(rules, w, "pdc")
    for i in range(n_rules):
        xr, r = rng.standard_normal(N), rng.standard_normal(N)
        np.testing.assert_allclose(B[i, 0] @ (K2[i] @ xr + K3[i] @ r), Ar @ xr + Br @ r - A[i, 0] @ xr,
                                   atol=1e-12)  # fmt: skip
    K2c, _ = inversion_gains(rules, w, "common")  # one gain: the mean over the vertex models
    np.testing.assert_allclose(K2c[0], K2.mean(axis=0), atol=1e-12)


@pytest.fixture(scope="module")
def pendulum_pair():
    from toolbox.simulation.monte_carlo import simulate
    from toolbox.simulation.scenario import Scenario

    fm = polynomial_fuzzy_model(small_pendulum())
    out = {}
    for ff in ("none", "inversion"):
        params = DesignParameters(Q_T=[2.0, 1.0], observer_disk=(20.0, 20.0), feedforward=ff,
                                  verification_samples=4000)  # fmt: skip
        d = design(fm, params, log=lambda *_: None)
        sc = Scenario(name="hold", horizon=6.0, dt=2e-3,
                      desired=lambda t: (np.array([0.5, 0.0]), np.zeros(2)),
                      f_a=lambda t: np.zeros(1), f_s=lambda t: np.zeros(1),
                      v_std=np.array([0.0, 0.01]), n_std=np.array([0.002]), x0=np.zeros(2),
                      xhat0=np.zeros(2))  # fmt: skip
        out[ff] = (d, simulate(d, sc, runs=2, seed=1, baseline=False))
    return out


def test_the_loop_holds_a_constant_reference_against_gravity(pendulum_pair):
    """q̇ = −2 sin p − q/2 + u: holding p = 0.5 takes u = 2 sin 0.5. Without feedforward the
    loop settles 0.35 short (measured); with it 0.0145 (2.9%): what remains is the sensor-fault
    model's share of the offset (y = p + f_s cannot tell a constant f_s from an offset in p)."""
    err = {}
    for ff, (d, res) in pendulum_pair.items():
        c = res.campaign
        err[ff] = float(np.mean(c.proposed.x[:, -500:, 0] - c.proposed.xr[:, -500:, 0]))
        assert d.check.holds and d.step2.summary["vertex_lmis"]["holds"]
    assert abs(err["inversion"]) < 0.05 * 0.5 and abs(err["inversion"]) < 0.1 * abs(err["none"]), (
        err
    )
    d = pendulum_pair["inversion"][0]
    assert d.step2.K3 is not None and d.step2.K3.shape == (d.step1.K1.shape[0], 1, 2)
