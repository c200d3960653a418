"""Kalman observer gains (toolbox.kalman), certified for ρ by Step II with the gains fixed."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from conftest import small_pendulum

from toolbox.config import load_config
from toolbox.design import design
from toolbox.design_parameters import DesignParameters
from toolbox.errors import ConfigError, SynthesisError
from toolbox.fuzzy_model import polynomial_fuzzy_model
from toolbox.kalman import KalmanNoise, kalman_gains
from toolbox.vertices import augmented_rules

NOISE = {"process": [0.0, 1e-3], "measurement": [1e-3], "q_a": 1e-3, "q_s": 1e-2}


@pytest.fixture(scope="module")
def fm():
    return polynomial_fuzzy_model(small_pendulum())


def test_kalman_gains_solve_the_filter_riccati_equation(fm):
    params = DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={})
    noise = KalmanNoise((0.0, 1e-3), (1e-3,), 1e-3, 1e-2)
    L = kalman_gains(fm, params.leaky_faults, noise, "common", np.zeros((1, 0)), None)
    x0 = np.asarray(fm.system.nominal, dtype=float)[None]
    rules = augmented_rules(fm, params.leaky_faults, x0)
    w = fm.membership(x0)[0]
    A = np.einsum("l,l...->...", w, rules.A[:, 0])
    C = np.einsum("l,l...->...", w, rules.C[:, 0])
    h, o = fm.system.evaluate("h", x0)[0][:, 0], fm.system.evaluate("o", x0)[0][:, 0]
    Q = sla.block_diag(
        np.diag(noise.process) + np.outer(h, h) + fm.system.jump_intensity * np.outer(o, o),
        1e-3 * np.eye(3), 1e-2 * np.eye(3),
    )  # fmt: skip
    R = np.diag(noise.measurement)
    P = sla.solve_continuous_are(A.T, C.T, Q, R)
    np.testing.assert_allclose(L[0], P @ C.T @ np.linalg.inv(R), rtol=1e-10)
    riccati = A @ P + P @ A.T - P @ C.T @ np.linalg.solve(R, C @ P) + Q
    assert np.abs(riccati).max() < 1e-8 * max(1.0, np.abs(P).max())
    assert np.linalg.eigvals(A - L[0] @ C).real.max() < 0
    with pytest.raises(SynthesisError, match="process and 1 measurement"):
        kalman_gains(fm, params.leaky_faults, KalmanNoise((0.0,), (1e-3,)), "common",
                     np.zeros((1, 0)), None)  # fmt: skip


def test_kalman_observer_design_is_certified_with_the_gains_fixed(fm):
    params = DesignParameters(
        Q_T=[2.0, 1.0], scheduling_bounds={}, rho=None, observer="kalman", kalman_noise=NOISE
    )
    d = design(fm, params, log=lambda *_: None)
    expected = kalman_gains(fm, params.leaky_faults, params.noise, "pdc", np.zeros((1, 0)), None)
    np.testing.assert_array_equal(d.step2.L, expected)  # Step II did not change them
    assert d.step2.feasible and d.check.holds and np.isfinite(d.rho)
    assert d.diagnostics["observer_poles"]["max_real"] < 0


def test_kalman_observer_needs_its_noise_model(tmp_path):
    with pytest.raises(SynthesisError, match="needs kalman_noise"):
        DesignParameters(observer="kalman")
    with pytest.raises(SynthesisError, match="observer must be"):
        DesignParameters(observer="luenberger")
    with pytest.raises(SynthesisError, match="unknown kalman_noise"):
        DesignParameters(observer="kalman", kalman_noise={**NOISE, "q_x": 1.0})
    with pytest.raises(SynthesisError, match="finite and ≥ 0"):
        DesignParameters(observer="kalman", kalman_noise={**NOISE, "q_s": -1.0})
    f = tmp_path / "design.toml"
    f.write_text('[observer]\nkind = "kalman"\nprocess = [0.0, 1e-3]\nmeasurement = [1e-3]\n')
    p = load_config(f).parameters
    assert p.observer == "kalman" and p.noise.process == (0.0, 1e-3)
    f.write_text('[observer]\nkind = "ekf"\n')
    with pytest.raises(ConfigError, match=r"\[observer\] kind: must be one of hinf, kalman"):
        load_config(f)
    f.write_text('[observer]\nkind = "kalman"\n')
    with pytest.raises(ConfigError, match="needs kalman_noise"):
        load_config(f)
