"""Kalman observer gains (toolbox.synthesis.kalman), certified for ρ by Step II with the gains fixed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla
from conftest import small_pendulum

from toolbox.app.config import load_config
from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.vertices import augmented_rules, plant_gain_conditions
from toolbox.errors import ConfigError, SynthesisError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.synthesis.design import design
from toolbox.synthesis.kalman import KalmanNoise, kalman_gains
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import model_time

NOISE = {"process": [0.0, 1e-3], "measurement": [1e-3], "q_a": 1e-3, "q_s": 1e-2}


@pytest.fixture(scope="module")
def fm():
    return polynomial_fuzzy_model(small_pendulum())


def test_kalman_gains_solve_the_filter_riccati_equation(fm):
    params = model_time(
        fm, DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={}, fault_leak=(1.0, 0.95))
    )[0]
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
        Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", observer="kalman", kalman_noise=NOISE
    )
    d = design(fm, params, log=lambda *_: None)
    expected = kalman_gains(
        fm, d.parameters.leaky_faults, params.noise, "pdc", np.zeros((1, 0)), None
    )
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
    with pytest.raises(SynthesisError, match="finite and ≥ 0") as bad:
        DesignParameters(observer="kalman", kalman_noise={**NOISE, "q_s": -1.0})
    assert "q_s = -1.0" in str(bad.value) and "KalmanNoise(" not in str(bad.value)  # the key
    with pytest.raises(SynthesisError, match=r"measurement\[0\] = nan"):
        DesignParameters(
            observer="kalman", kalman_noise={**NOISE, "measurement": [float("nan")] * 3}
        )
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


def test_startup_gains_are_certified_with_the_running_gains(fm, tmp_path):
    """Start-up and running Kalman gains share one certificate, so every blend holds."""
    from toolbox.synthesis.record import Design

    noise = {**NOISE, "startup_q_s": 1e-4, "startup_window": [1.0, 2.0]}
    # q_a, q_s are fault-rate intensities for the smoothing step h = 0.1 s; with the default
    # h = 0.35τ = 0.21 s these Kalman gains leave Step II without a certified point
    params = DesignParameters(
        Q_T=[2.0, 1.0],
        scheduling_bounds={},
        rho="minimise",
        observer="kalman",
        kalman_noise=noise,
        faults=FaultModelSpec(h=0.1),
    )
    d = design(fm, params, log=lambda *_: None)
    start, running = (
        kalman_gains(fm, d.parameters.leaky_faults, k, "pdc", np.zeros((1, 0)), None)
        for k in params.noise.phases
    )
    np.testing.assert_array_equal(d.L_start, start)
    np.testing.assert_array_equal(d.step2.L, running)
    assert np.abs(start - running).max() > 1e-3 * np.abs(running).max()  # two distinct sets
    assert d.step2.feasible and d.check.holds and d.startup == (1.0, 2.0)
    both = d.diagnostics["startup"]["sampled_max_eigenvalue"]
    assert both["startup"] < 0 and both["running"] < 0
    per_phase = len(plant_gain_conditions(fm.n_rules, 1, "pdc", d.parameters.memberships)[1])
    assert d.step2.summary["vertex_lmis"]["count"] == 2 * per_phase
    # an independent check of a blend that Step II never saw, on the design's own loop
    assert _phase_check(fm, d, 1.0).max_eigenvalue == pytest.approx(both["running"])
    assert _phase_check(fm, d, 0.3).holds
    path = d.save(tmp_path / "design.json")
    sched = Design.load(path, fm).controller().schedule
    assert sched.startup == (1.0, 2.0)
    np.testing.assert_array_equal(sched.L_start, start)


def _phase_check(fm, d, s: float):
    """The design's sampled check (the loop that runs, its weights, K₃, gain weights) of the
    observer gains (1 − s)·L_start + s·L."""
    from toolbox.synthesis.verification import sampled_check

    p = d.parameters
    rules = augmented_rules(fm, p.leaky_faults, np.asarray(fm.system.nominal)[None])
    w = d.certificate_weights(rules)
    gains = {"K1": d.step1.K1, "K2": d.step2.K2, "L": (1 - s) * d.L_start + s * d.step2.L}
    if d.step2.K3 is not None:
        gains["K3"] = d.step2.K3
    return sampled_check(fm, p.leaky_faults, gains, d.step2.lyapunov(d.step1.P2), w, d.rho,
                         d.scheduling_box, samples=p.verification_samples, seed=p.seed,
                         gain_weights=d.schedule().weights, memberships=p.memberships)  # fmt: skip


def test_the_alternation_moves_both_gain_phases_and_keeps_them_certified(fm):
    """alternate = "K1+L" from Kalman gains with a start-up phase: both phases' L are chosen
    again with K₁, the design keeps the new start-up gains (not the Kalman ones), and both
    phases and a blend pass the sampled check, with one P̄ for both in every vertex LMI."""
    noise = {**NOISE, "startup_q_s": 1e-4, "startup_window": [1.0, 2.0]}
    params = DesignParameters(
        Q_T=[2.0, 1.0],
        scheduling_bounds={},
        rho="minimise",
        observer="kalman",
        kalman_noise=noise,
        faults=FaultModelSpec(h=0.1),
        verification_samples=2000,
    )
    d0 = design(fm, params, log=lambda *_: None)
    d = design(fm, replace(params, alternations=2, alternate="K1+L"), log=lambda *_: None)
    assert d.rho < d0.rho and d.check.holds
    assert np.abs(d.L_start - d0.L_start).max() > 1e-6 * np.abs(d0.L_start).max()
    assert np.abs(d.step2.L - d0.step2.L).max() > 1e-6 * np.abs(d0.step2.L).max()
    both = d.diagnostics["startup"]["sampled_max_eigenvalue"]
    assert both["startup"] < 0 and both["running"] < 0  # the loop that runs, each phase
    # one P̄ for both phases in every LMI: Γ is affine in L, so every blend is certified too
    per_phase = len(plant_gain_conditions(fm.n_rules, 1, "pdc", d.parameters.memberships)[1])
    assert d.step2.summary["vertex_lmis"]["count"] == 2 * per_phase
    assert d.step2.summary["vertex_lmis"]["holds"]
    assert _phase_check(fm, d, 0.0).max_eigenvalue == pytest.approx(both["startup"])
    assert _phase_check(fm, d, 0.3).holds


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"startup_q_s": 1e-3}, "both startup_q_s and startup_window"),
        ({"startup_window": [1.0, 2.0]}, "both startup_q_s and startup_window"),
        ({"startup_q_s": 1e-3, "startup_window": [2.0, 1.0]}, "0 ≤ t0 < t1"),
        ({"startup_q_s": 1e-3, "startup_window": 2.0}, "lists of numbers"),
        ({"startup_q_s": -1.0, "startup_window": [1.0, 2.0]}, "finite and ≥ 0"),
    ],
)
def test_startup_gains_need_a_valid_window(extra, match):
    with pytest.raises(SynthesisError, match=match):
        DesignParameters(observer="kalman", kalman_noise={**NOISE, **extra})


def test_fixed_gains_at_a_prescribed_rho_are_one_feasibility_solve(fm):
    """A prescribed ρ with fixed gains is solved as feasibility at that ρ; below ρ_min it fails."""
    from toolbox.errors import InfeasibleDesignError

    base = {"Q_T": [2.0, 1.0], "scheduling_bounds": {}, "observer": "kalman",
            "kalman_noise": NOISE}  # fmt: skip
    rho_min = design(fm, DesignParameters(rho="minimise", **base), log=lambda *_: None).rho
    log: list[str] = []
    d = design(fm, DesignParameters(rho=2 * rho_min, **base), log=log.append)
    assert d.rho == 2 * rho_min and d.step2.feasible and d.check.holds
    assert sum("Step II (33)-(35)" in line for line in log) == 1
    assert any(f"feasibility at ρ = {2 * rho_min:.4g}" in line for line in log)
    with pytest.raises(InfeasibleDesignError, match=r'at ρ = .*It becomes feasible with \[design\] '
                       r'rho = "min"'):  # fmt: skip
        design(fm, DesignParameters(rho=0.5 * rho_min, **base), log=lambda *_: None)


def test_an_uncertified_min_rho_point_is_solved_again_above_it(fm, monkeypatch):
    """When the min-ρ point of fixed gains misses its certificate, Step II is solved again as
    feasibility at (1 + observer_polish)·ρ, and that point is what the design certifies."""
    import dataclasses

    import toolbox.synthesis.step2 as step2_module

    calls = []
    real = step2_module.solve_posed

    def spoiled(rules, s1, weights, opts, start=None):
        r = real(rules, s1, weights, opts, start)
        if opts.lyapunov_structure == "full":
            return r  # the recertification of the gains Step II settled on
        calls.append(opts.rho)
        if opts.rho is None:  # the min-ρ solve: pretend its certificate failed
            r = dataclasses.replace(r, feasible=False)
        return r

    monkeypatch.setattr(step2_module, "solve_posed", spoiled)
    # without the recertification: Step II's own min-ρ solve is the certificate
    params = DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", observer="kalman",
                              kalman_noise=NOISE, recertify=False)  # fmt: skip
    d = design(fm, params, log=lambda *_: None)
    first = d.step2_certificate["rho_min_uncertified"]
    assert calls == [None, pytest.approx(1.1 * first)]
    assert d.rho == pytest.approx(1.1 * first) and d.step2.feasible and d.check.holds


def test_fixed_gains_with_rho_minimised_solve_the_whole_lyapunov_matrix_alone(fm, monkeypatch):
    """Every gain fixed (Kalman L, K₁ from Step I, no free K₂) and ρ minimised: P̄ whole contains
    Step II's diagonal P̄, so its minimum is solved alone, in one Step II solve, and certifies
    a ρ no larger than Step II followed by the recertification."""
    import toolbox.synthesis.design as design_module
    import toolbox.synthesis.step2 as step2_module

    structures, real = [], step2_module.solve_posed

    def spy(rules, s1, weights, opts, start=None):
        structures.append(opts.lyapunov_structure)
        return real(rules, s1, weights, opts, start)

    monkeypatch.setattr(step2_module, "solve_posed", spy)
    params = DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", observer="kalman",
                              kalman_noise=NOISE)  # fmt: skip
    log: list[str] = []
    d = design(fm, params, log=log.append)
    assert structures == ["full"] and d.step2.Pte is not None
    assert "whole_first" in d.step2.summary and d.step2.feasible and d.check.holds
    assert any("every gain fixed" in line for line in log)
    structures.clear()
    monkeypatch.setattr(design_module, "whole_certificate", lambda *a: None)  # the route before
    before = design(fm, params, log=lambda *_: None)
    assert structures[0] != "full" and structures[-1] == "full"  # Step II, then P̄ whole
    assert d.rho <= before.rho * (1 + 1e-6), (d.rho, before.rho)
    np.testing.assert_array_equal(d.step2.L, before.step2.L)
