"""The certificate of the loop that runs: plant at x, observer and controller at x̂ (issue 19)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import pendulum_like

from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import default_sample_box, polynomial_fuzzy_model
from toolbox.model.loading import load_system
from toolbox.synthesis.conditions import Weights, dissipation_matrix, performance_weight
from toolbox.synthesis.design import design
from toolbox.synthesis.mismatch import jacobian_box, mean_jacobians
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.verification import sampled_check

ZOO = Path(__file__).resolve().parents[1] / "examples" / "zoo"


def _zoo(name: str):
    return polynomial_fuzzy_model(load_system(f"{ZOO / name}.py:make_system"))


def _case(rng, n=2, n_f=2, m=1, p=1):
    N = n + n_f
    plant = {"A": rng.standard_normal((N, N)), "B": rng.standard_normal((N, m)),
             "C": rng.standard_normal((p, N)), "H": 0.1 * np.eye(N), "O": 0.1 * np.eye(N)}  # fmt: skip
    gains = {"K1": rng.standard_normal((m, N)), "K2": np.zeros((m, N)),
             "L": rng.standard_normal((N, p))}  # fmt: skip
    X = rng.standard_normal((3, N, N))
    spd = X @ np.swapaxes(X, 1, 2) + N * np.eye(N)
    lyap = {"P1": spd[0], "P3": spd[1], "c": 1.5, "Y": np.linalg.inv(spd[2])}
    w = Weights(Q=performance_weight(np.eye(n), 2 * np.eye(N), N), R=np.eye(m),
                Ar=-np.eye(N), Br=np.vstack([np.eye(n), np.zeros((n_f, n))]),
                D1=np.hstack([np.eye(N), np.zeros((N, p))]),
                D2=np.hstack([np.zeros((p, N)), np.eye(p)]), jump_intensity=0.2)  # fmt: skip
    return plant, gains, lyap, w


@pytest.mark.parametrize("structure", ["diagonal", "full"])
@pytest.mark.parametrize("kinds", [("f", "c"), ("B", "G", "S")])
def test_the_s_procedure_rows_bound_every_mismatch_in_the_box(kinds, structure):
    """[z; w]ᵀΓ_aug[z; w] = zᵀΓ(mismatch δ)z + Σ τr²s²(1 − δ²) for w = δ r s, s the channel's
    input (e_j, u_k or x̂_j): so Γ_aug ⪯ 0 implies Γ ⪯ 0 for every mismatch in the box. Γ(δ)
    is the loop that runs, with the observer's own matrices at x̂ (the rule-pair form). With
    the full P̄ of a recertification the output channels reach the tracking rows too."""
    from toolbox.synthesis.conditions import _input_map

    rng = np.random.default_rng(5)
    plant, gains, lyap, w = _case(rng)
    if structure == "full":
        N = w.N
        X = rng.standard_normal((3 * N, 3 * N))
        P = X @ X.T + 3 * N * np.eye(3 * N)
        lyap = {**lyap, "P1": P[:N, :N], "P12": P[:N, N : 2 * N], "P22": P[N : 2 * N, N : 2 * N],
                "P3": P[2 * N :, 2 * N :], "Pte": P[: 2 * N, 2 * N :]}  # fmt: skip
    n = 2
    J0, Jc0 = rng.standard_normal((2, 2)), rng.standard_normal((1, 2))
    nominal = {"A": plant["A"], "B": plant["B"], "C": plant["C"], "J": J0, "Jc": Jc0}
    table = {"f": ("f", 1, 0, 0.7), "c": ("c", 0, 1, 0.9), "B": ("B", 1, 0, 0.6),
             "G": ("G", 1, n + 1, 0.5), "S": ("S", 0, n, 0.8)}  # fmt: skip
    channels = [table[k] for k in kinds] + ([("f", 0, 1, 0.4)] if "f" in kinds else [])
    tau = rng.uniform(0.5, 2.0, len(channels))
    aug = dissipation_matrix(plant, gains, lyap, w, 2.0, nominal,
                             {"channels": channels, "tau": tau})  # fmt: skip
    size, t, e = aug.shape[0] - len(channels), w.N, 2 * w.N
    M = _input_map(gains, t)
    for _ in range(10):
        delta = rng.uniform(-1, 1, len(channels))
        obs = {k: np.array(v) for k, v in nominal.items()}
        for (kind, i, j, r), d in zip(channels, delta, strict=True):
            if kind == "f":
                obs["J"][i, j] += d * r
            elif kind == "c":
                obs["Jc"][i, j] += d * r
            elif kind == "B":  # the observer's B̄ is the plant's minus the mismatch
                obs["B"][i, j] -= d * r
            elif kind == "G":
                obs["A"][i, j] -= d * r
            else:
                obs["C"][i, j] -= d * r
        G = dissipation_matrix(plant, gains, lyap, w, 2.0, obs)
        z = rng.standard_normal(size)
        xt = z[: e + w.N]
        s_in = np.array([_channel_input(k, j, xt, M, t, e) for k, _i, j, _r in channels])
        rs = np.array([r for *_x, r in channels])
        zw = np.concatenate([z, delta * rs * s_in])
        slack = np.sum(tau * rs**2 * s_in**2 * (1 - delta**2))
        assert zw @ aug @ zw == pytest.approx(z @ G @ z + slack, rel=1e-10, abs=1e-9)


def _channel_input(kind, j, xt, M, t, e):
    """The signal a channel scales: e_j (f, c), the input u_k (B) or the estimate x̂_j (G, S)."""
    if kind in ("f", "c"):
        return xt[e + j]
    if kind == "B":
        return (M @ xt)[j]
    return xt[t + j] - xt[e + j]


def test_the_jacobian_box_encloses_the_mean_value_jacobian():
    fm = polynomial_fuzzy_model(pendulum_like())
    box = jacobian_box(fm, {})
    lo, hi = default_sample_box(fm.system)
    for name in fm.system.region.names:  # only the region's states are sampled apart
        k = fm.system.state_index(name)
        assert box.bounds.get(name, (lo[k], hi[k])) == (lo[k], hi[k])
    rng = np.random.default_rng(3)
    n = fm.system.n_states
    xs = rng.uniform(lo, hi, (400, n))
    xh = rng.uniform(lo, hi, (400, n))
    xs[:, 2], xh[:, 2] = 0.3, -0.2  # r is unbounded: the Jacobian does not depend on it
    J, Jc = mean_jacobians(fm, xs, xh)
    f = np.asarray(fm.system.term_function("f")(xs.T)).T
    fh = np.asarray(fm.system.term_function("f")(xh.T)).T
    np.testing.assert_allclose(np.einsum("sij,sj->si", J, xs - xh), f - fh, atol=1e-8)
    assert np.all(J >= box.J0 - box.R - 1e-12) and np.all(J <= box.J0 + box.R + 1e-12)
    assert np.all(Jc >= box.Jc0 - box.Rc - 1e-12) and np.all(Jc <= box.Jc0 + box.Rc + 1e-12)
    assert box.channels  # sin and the rational atom make some entries uncertain


def test_an_unbounded_state_in_the_jacobian_is_a_clear_error():
    import casadi as ca

    from toolbox.model.system import StochasticSystem

    x, v, u = ca.SX.sym("x"), ca.SX.sym("v"), ca.SX.sym("u")
    fa, fs = ca.SX.sym("f_a"), ca.SX.sym("f_s")
    vdp = StochasticSystem(  # (1 − x²)v: ∂/∂x depends on v, which the region leaves free
        name="vdp", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, (1 - x**2) * v - x + u + fa), diffusion=ca.vertcat(0, 0.02 * v),
        jump=ca.vertcat(0, 0.05 * v), jump_intensity=0.1, output=ca.vertcat(x, v + fs),
        region={"x": (-2.0, 2.0)},
    )  # fmt: skip
    with pytest.raises(SynthesisError, match=r"depends on \['v'\].*scheduling_bounds\] v"):
        design(polynomial_fuzzy_model(vdp), DesignParameters(), log=lambda *_: None)


@pytest.fixture(scope="module")
def spring_designs():
    fm = _zoo("duffing")
    quiet = {"log": lambda *_: None}
    return (
        fm,
        design(fm, DesignParameters(), **quiet),
        design(fm, DesignParameters(memberships="shared"), **quiet),
    )


def test_the_certificate_covers_the_loop_that_runs(spring_designs):
    _fm, independent, shared = spring_designs
    assert independent.check.holds  # sampled on independent x and x̂, mean Jacobians
    mm = independent.diagnostics["memberships"]
    assert mm["mode"] == "independent" and mm["covers_running_loop"] and mm["channels"]
    assert len(independent.step2.summary["memberships"]["channels"]) >= len(mm["channels"])
    assert not shared.diagnostics["memberships"]["covers_running_loop"]


def test_a_certificate_of_shared_memberships_fails_on_the_loop_that_runs(spring_designs):
    """The old certificate (plant and observer at one point) holds on its own check, and fails
    the sampled check of the real loop, where x̂ ≠ x."""
    fm, _independent, shared = spring_designs
    d = shared
    assert d.check.holds
    lyap = d.step2.lyapunov(d.step1.P2)
    from toolbox.synthesis.certificate import design_weights

    w = design_weights(fm, d.parameters, d.step2.P3.shape[0], 3, 3)
    gains = {k: d.gains[k] for k in ("K1", "K2", "L")}
    if d.step2.K3 is not None:
        gains["K3"] = d.step2.K3
    real = sampled_check(fm, d.parameters.leaky_faults, gains, lyap, w, d.rho, {}, 4000,
                         memberships="independent")  # fmt: skip
    assert not real.holds and real.max_eigenvalue > 0


def test_the_independent_certificate_costs_what_the_box_costs(spring_designs):
    """ρ with the mismatch is larger (the Jacobian box of k₃x² is 3× its sector), and it is
    still a certificate of the same form: both verified."""
    _fm, independent, shared = spring_designs
    assert shared.check.holds and independent.check.holds
    assert independent.rho >= shared.rho * (1 - 1e-6)


def test_memberships_must_be_named():
    with pytest.raises(SynthesisError, match="memberships must be one of"):
        replace(DesignParameters(), memberships="same")


def test_the_report_says_which_loop_is_certified(spring_designs, tmp_path):
    from toolbox.app.report import design_report
    from toolbox.synthesis.record import Design

    fm, independent, shared = spring_designs
    texts = {}
    for name, d in (("independent", independent), ("shared", shared)):
        path = d.save(tmp_path / f"{name}.json")
        texts[name] = design_report(Design.load(path, fm.system))
    assert "| loop certified | the loop that runs: plant at x" in texts["independent"]
    assert "**not** the loop that runs" in texts["shared"]


def test_the_box_with_declared_inputs_encloses_the_mean_jacobian_of_f_plus_gu():
    """F(x, u) − F(x̂, u) = J̄_u (x − x̂) for F = f + g u, and J̄_u lies in the box taken over
    the region × the declared input range (the levitation: g = −(k/m)/x²)."""
    fm = _zoo("levitation")
    sysm = fm.system
    box = jacobian_box(fm, {})
    assert box.inputs == {"u": sysm.input_bounds["u"]} and box.input_columns == (0,)
    plain = jacobian_box(replace_bounds(fm, {}), {})
    assert box.R[1, 0] > 2 * plain.R[1, 0]  # the slope of g times the range, on top of f's
    rng = np.random.default_rng(11)
    lo, hi = sysm.region["x"]
    xs = np.column_stack([rng.uniform(lo, hi, 300), rng.normal(0, 50, 300)])
    xh = np.column_stack([rng.uniform(lo, hi, 300), rng.normal(0, 50, 300)])
    us = rng.uniform(*sysm.input_bounds["u"], (300, 1))
    J, _Jc = mean_jacobians(fm, xs, xh, {"u": us[:, 0]})

    def F(x, u):
        f = np.asarray(sysm.term_function("f")(x.T)).T
        g = sysm.evaluate("g", x)[:, :, 0]
        return f + g * u

    np.testing.assert_allclose(np.einsum("sij,sj->si", J, xs - xh), F(xs, us) - F(xh, us),
                               rtol=1e-9, atol=1e-7)  # fmt: skip
    assert np.all(J >= box.J0 - box.R - 1e-9) and np.all(J <= box.J0 + box.R + 1e-9)


def replace_bounds(fm, bounds):
    """The same fuzzy model with other declared input ranges."""
    import copy

    from toolbox.model.system import Region

    out = copy.copy(fm)
    out.system = copy.copy(fm.system)
    out.system.input_bounds = Region(bounds, what="input")
    return out


@pytest.fixture(scope="module")
def levitation_design():
    fm = _zoo("levitation")
    return fm, design(fm, DesignParameters(), log=lambda *_: None)


def test_declared_input_ranges_certify_the_levitation_at_x_hat(levitation_design):
    """Its input matrix varies by 80% over the region: through the full range of g times |u|
    Step II had no solution; with the coil's range the loop that runs is certified, and the
    set of validity keeps the command in the range."""
    _fm, d = levitation_design
    assert d.check.holds
    mm = d.diagnostics["memberships"]
    assert mm["covers_running_loop"] and mm["inputs"] == {"u": [-1.962, 4.038]}
    assert not [c for c in d.step2.summary["memberships"]["channels"] if c[0] == "B"]
    v = d.diagnostics["validity"]
    assert v["level"] > 0 and v["binding"].startswith("u: u within")
    u = v["inputs"]["u"]
    assert u["max_feedback_in_set"] + u["reference_reserve"] == pytest.approx(1.962)


def test_the_sampled_check_fails_outside_the_certified_input_range(levitation_design):
    """The check of the real loop is not the design's box: drawn over a range 5× wider, or with
    the exact (g(x) − g(x̂))u for every command (no range), the same certificate fails. (The
    recertified certificate, P̄ whole, still holds 3× wider, −1.2·10⁻⁶, where Step II's own
    failed, +0.055; 5× wider: +0.24.)"""
    from toolbox.augmented.vertices import augmented_rules

    fm, d = levitation_design
    lyap = d.step2.lyapunov(d.step1.P2)
    p = d.parameters
    rules = augmented_rules(fm, p.leaky_faults, np.zeros((1, fm.system.n_states)))
    w = d.certificate_weights(rules)
    gains = {k: d.gains[k] for k in ("K1", "K2", "L")}
    if d.step2.K3 is not None:
        gains["K3"] = d.step2.K3

    def check(bounds):
        return sampled_check(fm, p.leaky_faults, gains, lyap, w, d.rho, {}, 2000,
                             input_bounds=bounds)  # fmt: skip

    assert check({"u": (-1.962, 4.038)}).holds
    assert not check({"u": (1.038 - 5 * 3.0, 1.038 + 5 * 3.0)}).holds  # 5× about its middle
    assert not check(None).holds
