"""Design conditions (Theorem 3, s = 2), Steps I and II, sampled verification, design.json."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import small_pendulum

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.vertices import scheduling_corners, scheduling_variables
from toolbox.errors import InfeasibleDesignError, SchemaError, SOSError, SynthesisError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.models.agv import agv_design_parameters
from toolbox.sos import AffinePoly, SOSProgram
from toolbox.sos.affine import affine_from_function
from toolbox.synthesis.conditions import (
    Weights,
    dissipation_matrix,
    generator_value,
    lyapunov_matrix,
    performance_weight,
    step1_matrix,
)
from toolbox.synthesis.design import design
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.record import Design
from toolbox.synthesis.resolve import fault_mode_diagnostics, model_time
from toolbox.synthesis.verification import sampled_check


def _random_case(rng, n=2, n_fa=3, n_fs=3, m=1, p=1):
    N = n + n_fa + n_fs
    plant = {
        "A": rng.standard_normal((N, N)),
        "B": rng.standard_normal((N, m)),
        "C": rng.standard_normal((p, N)),
        "H": np.diag(rng.uniform(0, 0.2, N)),
        "O": np.diag(rng.uniform(0, 0.2, N)),
    }
    gains = {
        "K1": rng.standard_normal((m, N)),
        "K2": rng.standard_normal((m, N)),
        "L": rng.standard_normal((N, p)),
    }

    def spd(k):
        X = rng.standard_normal((k, k))
        return X @ X.T + k * np.eye(k)

    lyap = {"P1": spd(N), "P3": spd(N), "c": 2.5, "Y": np.linalg.inv(spd(N))}
    D1 = np.hstack([np.eye(N), np.zeros((N, p))])
    D2 = np.hstack([np.zeros((p, N)), np.eye(p)])
    w = Weights(
        Q=performance_weight(np.diag(rng.uniform(0.5, 2, n)), 2 * np.eye(N), N),
        R=np.diag(rng.uniform(0.01, 1, m)),
        Ar=-np.diag(rng.uniform(0.5, 3, N)),
        Br=np.vstack([np.eye(n), np.zeros((N - n, n))]),
        D1=D1,
        D2=D2,
        jump_intensity=0.3,
    )
    return plant, gains, lyap, w


def _reduced_form(G, w):
    """Eliminate the u block of Γ (Schur complement) → the quadratic form on [x̃; ṽ]."""
    a, b = 3 * w.N, 3 * w.N + w.R.shape[0]
    keep = np.r_[0:a, b : G.shape[0]]
    Gu = G[a:b, a:b]
    return G[np.ix_(keep, keep)] - G[np.ix_(keep, range(a, b))] @ np.linalg.solve(
        Gu, G[np.ix_(range(a, b), keep)]
    )


def test_dissipation_matrix_is_the_ito_levy_generator():
    rng = np.random.default_rng(1)
    plant, gains, lyap, w = _random_case(rng)
    rho = 1.7
    W = _reduced_form(dissipation_matrix(plant, gains, lyap, w, rho), w)
    for _ in range(20):
        xt = rng.standard_normal(3 * w.N)
        vt = rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        direct = generator_value(plant, gains, lyap, w, rho, xt, vt)
        assert z @ W @ z == pytest.approx(direct, rel=1e-10, abs=1e-9)


def test_the_coupled_lyapunov_matrix_keeps_gamma_the_generator_and_affine_in_n4():
    """lyapunov_structure = "coupled": P̄ = diag([[P̄₁, P̄₁₂], [P̄₁₂ᵀ, P̄₂₂]], P̄₃). Γ is still the
    Itô–Lévy generator, and Step II's N₄ = P̄₃L form still gives it: P̄ stays block diagonal
    between the tracking states and e, so L enters only through the error rows."""
    rng = np.random.default_rng(5)
    plant, gains, lyap, w = _random_case(rng)
    N = w.N
    X = rng.standard_normal((2 * N, 2 * N))
    top = X @ X.T + 2 * N * np.eye(2 * N)
    coupled = {**lyap, "P1": top[:N, :N], "P12": top[:N, N:], "P22": top[N:, N:]}
    P = lyapunov_matrix(coupled)
    np.testing.assert_array_equal(P, np.block([[top, np.zeros((2 * N, N))],
                                               [np.zeros((N, 2 * N)), lyap["P3"]]]))  # fmt: skip
    assert np.abs(coupled["P12"]).min() > 0  # the coupling is there, not a diagonal P̄ again
    rho = 2.3
    G = dissipation_matrix(plant, gains, coupled, w, rho)
    via_n4 = {**gains, "N4": lyap["P3"] @ gains["L"]}
    del via_n4["L"]
    np.testing.assert_allclose(dissipation_matrix(plant, via_n4, coupled, w, rho), G,
                               rtol=1e-11, atol=1e-9)  # fmt: skip
    W = _reduced_form(G, w)
    for _ in range(20):
        xt = rng.standard_normal(3 * N)
        vt = rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        direct = generator_value(plant, gains, coupled, w, rho, xt, vt)
        assert z @ W @ z == pytest.approx(direct, rel=1e-10, abs=1e-9)
    diagonal = dissipation_matrix(plant, gains, lyap, w, rho)
    assert np.abs(G - diagonal).max() > 1.0  # the structure reaches Γ


def test_a_coupled_step2_certifies_at_most_the_diagonal_rho(small_model, small_params):
    """The coupled P̄ contains the paper's diag(P̄₁, c·P̄₂⁻¹, P̄₃) (P̄₁₂ = 0, P̄₂₂ = cP̄₂⁻¹), so its
    minimum of ρ is no larger; each design passes its own vertex LMIs and sampled check."""
    base = replace(small_params, scales=("free",), verification_samples=2000, recertify=False)
    diag = design(small_model, replace(base, lyapunov_structure="diagonal"), log=lambda *_: None)
    coup = design(small_model, replace(base, lyapunov_structure="coupled"), log=lambda *_: None)
    assert diag.check.holds and coup.check.holds
    assert coup.step2.summary["vertex_lmis"]["holds"]
    assert coup.step2.summary["lyapunov_structure"] == "coupled" and coup.step2.P12 is not None
    assert coup.rho_min <= diag.rho_min * (1 + 1e-6), (coup.rho_min, diag.rho_min)
    doc = coup.to_dict()
    assert Design.from_dict(doc, small_model.system).step2.P12 == pytest.approx(coup.step2.P12)
    from toolbox.app.report import _lyapunov_row

    assert _lyapunov_row(doc).startswith("coupled") and _lyapunov_row(diag.to_dict()).startswith(
        "diag"
    )
    with pytest.raises(SynthesisError, match="lyapunov_structure must be"):
        DesignParameters(lyapunov_structure="full")


def test_the_full_lyapunov_matrix_keeps_gamma_the_generator():
    """P̄ whole on [x̄_r; x̄; e] (the recertification of fixed gains): Γ with the block Pte
    between the tracking states and e is still the Itô–Lévy generator, term by term."""
    rng = np.random.default_rng(7)
    plant, gains, lyap, w = _random_case(rng)
    N = w.N
    X = rng.standard_normal((3 * N, 3 * N))
    P = X @ X.T + 3 * N * np.eye(3 * N)
    full = {**lyap, "P1": P[:N, :N], "P12": P[:N, N : 2 * N], "P22": P[N : 2 * N, N : 2 * N],
            "P3": P[2 * N :, 2 * N :], "Pte": P[: 2 * N, 2 * N :]}  # fmt: skip
    np.testing.assert_array_equal(lyapunov_matrix(full), P)
    rho = 1.9
    G = dissipation_matrix(plant, gains, full, w, rho)
    W = _reduced_form(G, w)
    for _ in range(20):
        xt = rng.standard_normal(3 * N)
        vt = rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        assert z @ W @ z == pytest.approx(generator_value(plant, gains, full, w, rho, xt, vt),
                                          rel=1e-10, abs=1e-9)  # fmt: skip
    without = dissipation_matrix(plant, gains, {**full, "Pte": None}, w, rho)
    assert np.abs(G - without).max() > 1.0  # the coupling to e reaches Γ


def test_recertify_certifies_the_same_loop_with_a_smaller_rho(small_model, small_params):
    """recertify = true: the gains Step II chose, certified again with P̄ whole. The loop (K₁,
    K₂, L) is the same to the last bit; ρ falls and stays above the loop's lower bound; the
    vertex LMIs and the sampled check hold; design.json keeps Pte and where ρ came from."""
    base = replace(small_params, scales=("free",), verification_samples=2000,
                   lyapunov_structure="diagonal", recertify=False)  # fmt: skip
    first = design(small_model, base, log=lambda *_: None)
    again = design(small_model, replace(base, recertify=True), log=lambda *_: None)
    for k in ("K1",):
        np.testing.assert_array_equal(getattr(again.step1, k), getattr(first.step1, k))
    for k in ("L", "K2"):
        np.testing.assert_array_equal(getattr(again.step2, k), getattr(first.step2, k))
    bound = again.diagnostics["lower_bound"]["value"]
    assert bound <= again.rho < first.rho, (bound, again.rho, first.rho)
    assert again.check.holds and again.step2.summary["vertex_lmis"]["holds"]
    assert again.step2.Pte is not None and np.abs(again.step2.Pte).max() > 0
    assert again.step2.summary["recertified_from"]["rho"] == pytest.approx(first.rho)
    assert again.rho_min == pytest.approx(first.rho_min)  # Step II's own, kept on record
    assert again.step2_certificate["solver_status"] == first.step2.summary["solver_status"]
    doc = again.to_dict()
    back = Design.from_dict(doc, small_model.system)
    np.testing.assert_allclose(back.step2.Pte, again.step2.Pte)
    from toolbox.app.report import _lyapunov_row

    assert _lyapunov_row(doc).startswith("full") and "recertified" in _lyapunov_row(doc)
    from toolbox.app.report import _rho_origin

    assert f"Step II certified {first.rho:.4g}" in _rho_origin(doc)
    assert _rho_origin(first.to_dict()) == f" (Step II's minimum {first.rho_min:.4g})"
    free = design(small_model, replace(base, recertify=True, feedforward="free", scales=(3.0,)),
                  log=lambda *_: None)  # fmt: skip
    assert "recertified_from" not in free.step2.summary and free.step2.Pte is None
    with pytest.raises(SynthesisError, match="recertify must be true or false"):
        replace(base, recertify="yes")


def test_the_alternation_lowers_rho_and_verifies_the_new_loop(small_model, small_params):
    """alternations: the gains for the fixed P̄, then P̄ for the gains. ρ never rises from the
    recertified one, every step is a checked LMI solve, the new loop passes the sampled check,
    and its lower bound is its own (the loop changed)."""
    base = replace(small_params, scales=("free",), verification_samples=2000)
    first = design(small_model, base, log=lambda *_: None)
    d = design(small_model, replace(base, alternations=2, alternate="K1+L"), log=lambda *_: None)
    rec = d.diagnostics["alternation"]
    assert rec["gains"] == "K1+L" and rec["rho"][0] == pytest.approx(first.rho)
    solves = [rec["rho"][0], *rec["steps"]]
    assert all(b <= a for a, b in itertools.pairwise(solves)), solves
    assert rec["rounds"] == len(rec["rho"]) - 1 >= 1 and rec["rho"] == [solves[0], *solves[2::2]]
    assert d.rho == rec["rho"][-1] < 0.99 * first.rho, (d.rho, first.rho)
    from toolbox.app.report import _alternation_row

    row = _alternation_row(d.to_dict()["diagnostics"]["alternation"])
    assert "K₁ and L" in row and f"{first.rho:.4g} → " in row and f"{d.rho:.4g}" in row
    assert not np.allclose(d.step1.K1, first.step1.K1) and not np.allclose(d.step2.L, first.step2.L)
    assert d.check.holds and d.step2.summary["vertex_lmis"]["holds"]
    bound = d.diagnostics["lower_bound"]["value"]
    assert bound <= d.rho and bound != first.diagnostics["lower_bound"]["value"]
    K1_only = design(small_model, replace(base, alternations=1), log=lambda *_: None)
    np.testing.assert_array_equal(K1_only.step2.L, first.step2.L)  # "K1": L stays Step II's
    assert K1_only.rho <= first.rho and K1_only.check.holds
    back = DesignParameters.from_dict(d.parameters.to_dict())
    assert (back.alternations, back.alternate) == (2, "K1+L")
    for bad, match in (({"alternations": -1}, "alternations must be a whole number"),
                       ({"alternations": True}, "alternations must be a whole number"),
                       ({"alternate": "L"}, "alternate must be one of")):  # fmt: skip
        with pytest.raises(SynthesisError, match=match):
            replace(base, **bad)


@pytest.mark.parametrize("structure", ["diagonal", "coupled"])
def test_the_recertification_starts_at_step2s_certificate(small_model, small_params, structure,
                                                          monkeypatch):  # fmt: skip
    """recertify_start is Step II's P̄ as a whole P̄ (so the start is feasible), and DSDP from it
    ends at the minimum DSDP finds from 0, both certified."""
    import toolbox.synthesis.step2 as step2_module
    from toolbox.synthesis.conditions import lyapunov_matrix
    from toolbox.synthesis.step2 import recertify_start

    seen = {"step2": []}
    real = step2_module.solve_posed

    def spy(rules, s1, weights, opts, start=None):
        out = real(rules, s1, weights, opts, start)
        if opts.lyapunov_structure != "full":
            seen["step2"].append(out)  # the last one before the recertification is its Step II
        elif "warm" not in seen:
            seen.update(warm=out, start=start, s2=seen["step2"][-1],
                        cold=real(rules, s1, weights, opts, None))  # fmt: skip
        return out

    monkeypatch.setattr(step2_module, "solve_posed", spy)
    base = replace(small_params, scales=("free",), verification_samples=2000,
                   lyapunov_structure=structure, recertify=True)  # fmt: skip
    d = design(small_model, base, log=lambda *_: None)
    s2, start = seen["s2"], seen["start"]
    assert start.keys() == recertify_start(d.step1, s2).keys()
    whole = lyapunov_matrix({"P1": start["P1"], "P3": start["P3"], "P12": start["P12"],
                             "P22": start["P22"], "Pte": start["Pte"], "c": 1.0,
                             "Y": np.linalg.inv(d.step1.P2)})  # fmt: skip
    np.testing.assert_allclose(whole, lyapunov_matrix(s2.lyapunov(d.step1.P2)), atol=1e-12)
    assert start["rho"] == s2.rho and d.rho == seen["warm"].rho < s2.rho
    assert seen["warm"].feasible and seen["cold"].feasible
    assert seen["warm"].rho == pytest.approx(seen["cold"].rho, rel=1e-5)


def test_a_recertification_stuck_at_step2s_point_is_solved_again_from_zero(small_model, small_params,
                                                                          monkeypatch):  # fmt: skip
    """DSDP begun at Step II's point (on the LMIs' boundary) can end there; the recertification is
    then solved once more from d = 0, and that answer is the design's."""
    from dataclasses import replace as copy

    import toolbox.synthesis.step2 as step2_module

    real, starts, logged = step2_module.solve_posed, [], []

    def stuck(rules, s1, weights, opts, start=None):
        out = real(rules, s1, weights, opts, start)
        if opts.lyapunov_structure == "full":
            starts.append(start)
            if start is not None:  # no progress from the start
                return copy(out, rho=float("inf"))
        return out

    monkeypatch.setattr(step2_module, "solve_posed", stuck)
    base = replace(small_params, scales=("free",), verification_samples=2000, recertify=True)
    d = design(small_model, base, log=logged.append)
    assert len(starts) == 2 and starts[0] is not None and starts[1] is None
    assert any("once more from d = 0" in line for line in logged)
    assert d.step2.summary["recertified_from"] and d.check.holds and np.isfinite(d.rho)


def test_a_solver_failure_of_the_recertification_keeps_the_first_certificate(small_model, small_params,
                                                                           monkeypatch):  # fmt: skip
    """The extra solve only improves on a certificate in hand: its solver failure is logged,
    and the design is Step II's, verified."""
    import toolbox.synthesis.step2 as step2_module
    from toolbox.errors import SolverFailureError

    real = step2_module.solve_posed

    def failing(rules, s1, weights, opts, start=None):
        if opts.lyapunov_structure == "full":
            raise SolverFailureError("Step II (c = 1): the solver stopped with 'NumericalError'")
        return real(rules, s1, weights, opts, start)

    monkeypatch.setattr(step2_module, "solve_posed", failing)
    log: list[str] = []
    d = design(small_model, replace(small_params, verification_samples=2000), log=log.append)
    assert d.check.holds and d.step2.Pte is None and "recertified_from" not in d.step2.summary
    assert any("solver failure" in line and "keeping the first certificate" in line for line in log)


def test_a_large_recertification_keeps_dsdps_verdict_without_clarabel(small_model, small_params,
                                                                     monkeypatch):  # fmt: skip
    """Above RECERTIFY_CHECK_ENTRIES (here 0) an unfinished DSDP recertification (every DSDP
    minimum made 'inaccurate' here) is taken as DSDP left it, not re-solved by Clarabel; Step
    II's own unfinished minimum still is. Measured on this plant in its own units: DSDP's
    recertification stops at its box, 197.1 against Step II's 161, and the first certificate
    stands; Clarabel's check of it reaches 149.6."""
    import toolbox.sos.lmi as lmi
    import toolbox.synthesis.step2 as step2_module

    real = lmi._status
    monkeypatch.setattr(lmi, "_status", lambda raw, d, r: "inaccurate" if real(raw, d, r) == "optimal"
                        else real(raw, d, r))  # fmt: skip
    monkeypatch.setattr(step2_module, "RECERTIFY_CHECK_ENTRIES", 0)
    log: list[str] = []
    d = design(small_model, replace(small_params, verification_samples=2000), log=log.append)
    assert d.check.holds and any("Clarabel's check skipped" in line for line in log)
    assert d.step2_certificate["min_rho_solve"]["fallback_from"].startswith("dsdp: ")
    if d.step2.Pte is not None:  # kept only below the first certificate, and as DSDP left it
        assert d.rho < d.step2_certificate["rho"] and "fallback_from" not in d.step2.summary
    else:
        assert any("keeping the first certificate" in line for line in log)


def test_a_full_lyapunov_matrix_with_free_observer_gains_is_refused():
    """P̄L is bilinear when L is a decision: the full P̄ is for fixed gains only."""
    from toolbox.synthesis.step2 import solve_step2

    with pytest.raises(SynthesisError, match="'full' needs fixed observer gains"):
        solve_step2(None, None, None, 1.0, None, lyapunov_structure="full")


def _observer_model(rng, plant):
    """The observer's model at its own point x̂: the plant's matrices, perturbed."""
    return {k: plant[k] + 0.5 * rng.standard_normal(plant[k].shape) for k in "ABC"}


def test_mismatch_loop_is_the_rule_pair_form_of_19():
    """Plant at x (rule i), observer and controller at x̂ (rule j): the error rows of the
    conditions' loop equal the oracle's (19), mismatch terms included."""
    from oracle import closed_loop_blocks

    from toolbox.synthesis.conditions import _closed_loop

    rng = np.random.default_rng(11)
    plant, gains, _lyap, w = _random_case(rng)
    obs = _observer_model(rng, plant)
    A, D, H, O = _closed_loop(plant["A"], plant["B"], plant["C"], plant["H"], plant["O"],  # noqa: E741
                              gains["K1"], gains["K2"], gains["L"], w, None, obs)  # fmt: skip
    ref = closed_loop_blocks(plant["A"], plant["B"], plant["C"], obs["A"], obs["B"], obs["C"],
                             gains["L"], gains["K1"], gains["K2"], w.Ar, w.Br, w.D1, w.D2,
                             plant["H"], plant["O"])  # fmt: skip
    for mine, theirs in zip((A, D, H, O), ref, strict=True):
        np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-12)
    # and the mismatch is not silently zero
    shared = _closed_loop(plant["A"], plant["B"], plant["C"], plant["H"], plant["O"],
                          gains["K1"], gains["K2"], gains["L"], w)[0]  # fmt: skip
    assert np.abs(A - shared).max() > 0.1


def test_mismatch_gamma_is_the_generator_and_splits_into_plant_and_observer_parts():
    rng = np.random.default_rng(12)
    plant, gains, lyap, w = _random_case(rng)
    obs, obs0 = _observer_model(rng, plant), _observer_model(rng, plant)
    plant0 = {**plant, **_observer_model(rng, plant)}
    rho = 1.3
    G = dissipation_matrix(plant, gains, lyap, w, rho, obs)
    W = _reduced_form(G, w)
    for _ in range(10):
        xt, vt = rng.standard_normal(3 * w.N), rng.standard_normal(w.n_disturbance)
        z = np.concatenate([xt, vt])
        direct = generator_value(plant, gains, lyap, w, rho, xt, vt, obs)
        assert z @ W @ z == pytest.approx(direct, rel=1e-10, abs=1e-9)
    # N₄ = P̄₃L is exact with the mismatch terms too
    with_n4 = {"K1": gains["K1"], "K2": gains["K2"], "N4": lyap["P3"] @ gains["L"]}
    np.testing.assert_allclose(dissipation_matrix(plant, with_n4, lyap, w, rho, obs), G,
                               atol=1e-9)  # fmt: skip
    # Γ(p, o) = Γ(p, o₀) + Γ(p₀, o) − Γ(p₀, o₀): the split relaxation of Step II rests on it
    split = (dissipation_matrix(plant, gains, lyap, w, rho, obs0)
             + dissipation_matrix(plant0, gains, lyap, w, rho, obs)
             - dissipation_matrix(plant0, gains, lyap, w, rho, obs0))  # fmt: skip
    np.testing.assert_allclose(split, G, atol=1e-8 * np.abs(G).max())


def test_observer_change_of_variables_is_exact():
    rng = np.random.default_rng(2)
    plant, gains, lyap, w = _random_case(rng)
    with_n4 = {"K1": gains["K1"], "K2": gains["K2"], "N4": lyap["P3"] @ gains["L"]}
    a = dissipation_matrix(plant, gains, lyap, w, 0.9)
    b = dissipation_matrix(plant, with_n4, lyap, w, 0.9)
    np.testing.assert_allclose(a, b, atol=1e-10)


def test_step1_matrix_is_the_congruent_state_feedback_condition():
    rng = np.random.default_rng(3)
    N, m = 6, 2
    A, B = rng.standard_normal((N, N)), rng.standard_normal((N, m))
    X = rng.standard_normal((N, N))
    P2 = X @ X.T + np.eye(N)
    N1 = rng.standard_normal((m, N))
    K1, Y = N1 @ np.linalg.inv(P2), np.linalg.inv(P2)
    ups = step1_matrix(A, B, P2, N1, 0.3)
    theta2 = 0.5 * (Y @ (A + B @ K1) + (A + B @ K1).T @ Y) + 0.3 * Y
    np.testing.assert_allclose(Y @ ups @ Y, theta2, atol=1e-10)


def test_affine_from_function_reads_exact_coefficients_and_rejects_nonaffine():
    prog = SOSProgram(["_"])
    P = prog.new_symmetric(3, "P")
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
    F = affine_from_function(
        lambda v: A.T @ v["P"] + v["P"] @ A + np.eye(3), {"P": P}, prog.n_dec, prog.n
    )
    direct = AffinePoly.constant(A.T, 1) @ P + P @ AffinePoly.constant(A, 1) + np.eye(3)
    d = np.random.default_rng(0).standard_normal(prog.n_dec)
    np.testing.assert_allclose(F.coefficients(d)[(0,)], direct.coefficients(d)[(0,)])
    with pytest.raises(SOSError, match="not affine"):
        affine_from_function(lambda v: v["P"] @ v["P"], {"P": P}, prog.n_dec, prog.n)


def test_scs_backend_agrees_with_clarabel_on_an_lmi():
    prog = SOSProgram(["_"])
    P = prog.new_symmetric(3, "P")
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
    prog.add_psd(P - AffinePoly.identity(3, 1))
    lyap = AffinePoly.constant(A.T, 1) @ P + P @ AffinePoly.constant(A, 1)
    prog.add_psd(-lyap, margin=1e-3)
    trace = P[0, 0] + P[1, 1] + P[2, 2]
    prog.minimize(trace)
    a = prog.solve(backend="clarabel").value(trace)
    b = prog.solve(backend="scs").value(trace)
    assert a == pytest.approx(b, rel=1e-5)


# -- reduced end-to-end synthesis --------------------------------------------------------
@pytest.fixture(scope="module")
def small_model():
    return polynomial_fuzzy_model(small_pendulum())


@pytest.fixture(scope="module")
def small_params():
    # the leaky treatment (matched compensation: tests/test_compensation.py)
    return DesignParameters(
        Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", scales=(1.0, 3.0, 10.0),
        verification_samples=10_000, observer_disk=None, fault_treatment="leak",
        fault_leak=0.95, scaling="none",  # the plant's units: some tests re-solve Step II on them
    )  # fmt: skip


@pytest.fixture(scope="module")
def small_design(small_model, small_params):
    return design(small_model, small_params, log=lambda *_: None)


def test_reduced_synthesis_is_certified_and_verified(small_design):
    d = small_design
    assert d.step1.summary["certificate"]["holds"]
    assert d.step2.summary["certificate"]["holds"]
    assert d.step1.worst_vertex_eigenvalue < 0 and d.step2.worst_vertex_eigenvalue < 0
    assert d.check.samples >= 10_000 and d.check.holds
    assert np.isfinite(d.rho) and d.rho > 0
    N = 2 + 3 + 3
    assert d.gains["K1"].shape == (2, 1, N) and d.gains["L"].shape == (2, N, 1)


@pytest.mark.parametrize(
    ("model_name", "mode", "treatment"),
    [
        ("small", "pdc", "leak"),
        ("small", "pdc", "matched"),
        ("agv", "pdc", "leak"),
        ("agv", "scheduled", "leak"),
        ("agv", "scheduled", "matched"),
        ("agv", "common", "leak"),
    ],
)
def test_vertex_conditions_imply_the_blended_inequality(
    model_name, mode, treatment, small_model, agv_simplex
):
    """Random gains and Lyapunov matrices; shift Γ by the worst vertex value s, so that the
    imposed conditions (each vertex sum of k terms ⪯ k·sI) hold with equality at worst. The
    blended Γ at random points and memberships must then stay ⪯ sI: this exercises the
    relaxations of every gain structure and the corner enumeration. (Shared memberships: the
    conditions of the loop that runs are checked in tests/test_mismatch.py.)"""
    from toolbox.augmented.gains import GainSchedule
    from toolbox.augmented.vertices import augmented_rules, corner_states, vertex_conditions
    from toolbox.synthesis.certificate import design_weights
    from toolbox.synthesis.compensation import compensated_gains, matched_input_map

    fm = small_model if model_name == "small" else agv_simplex
    treat = {"fault_treatment": treatment, "fault_leak": 0.95 if treatment == "leak" else (1, 0.95)}
    if model_name == "small":
        params = model_time(fm, DesignParameters(scheduling_bounds={}, Q_T=[2.0, 1.0], **treat))[0]
    else:
        params = agv_design_parameters(**treat)
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, params.scheduling_bounds)
    faults = params.leaky_faults
    rules = augmented_rules(fm, faults, corner_states(fm, variables, corners))
    n_rules, V, N, m = rules.B.shape
    p = rules.C.shape[2]
    w = design_weights(fm, params, N, rules.n_fa, rules.n_fs)
    n_gain, conditions = vertex_conditions(n_rules, V, mode)
    rng = np.random.default_rng(7)
    gains = {
        "K1": 0.3 * rng.standard_normal((n_gain, m, N)),
        "K2": 0.3 * rng.standard_normal((n_gain, m, N)),
        "L": 0.3 * rng.standard_normal((n_gain, N, p)),
    }
    t = w.n_tracked
    if params.matched:
        Pi = matched_input_map(rules, fm.system.n_actuator_faults)
        gains["K1"] = compensated_gains(gains["K1"][..., : rules.n], Pi, N)
    X = rng.standard_normal((3, N, N))
    spd = X @ np.swapaxes(X, 1, 2) + N * np.eye(N)
    lyap = {"P1": spd[0][:t, :t], "P3": spd[1], "c": 3.0, "Y": np.linalg.inv(spd[2][:t, :t])}
    rho = 2.0

    def gam(i, v, g):
        plant = {k: getattr(rules, k)[i, v] for k in "ABCHO"}
        return dissipation_matrix(plant, {k: gains[k][g] for k in gains}, lyap, w, rho)

    s = max(
        np.linalg.eigvalsh(sum(gam(*t) for t in terms)).max() / len(terms) for terms in conditions
    )
    sched = GainSchedule(mode, gains["K1"], gains["K2"], gains["L"], fm, variables, corners)
    check = sampled_check(
        fm, faults, gains, lyap, w, rho, params.scheduling_bounds, 4000, seed=3,
        gain_weights=sched.weights, memberships="shared",
    )  # fmt: skip
    assert check.max_eigenvalue <= s + 1e-9 * abs(s)
    # and the bound is not vacuous: some sample comes within 50 % of it
    assert check.max_eigenvalue > s - 0.5 * abs(s)


def test_wrong_gains_fail_the_sampled_check(small_design, small_model):
    d = small_design
    from toolbox.synthesis.certificate import design_weights

    w = design_weights(small_model, d.parameters, 8, 3, 3)
    lyap = d.step2.lyapunov(d.step1.P2)
    bad = dict(d.gains, L=-d.gains["L"])  # an observer that amplifies the output error
    check = sampled_check(small_model, d.parameters.leaky_faults, bad, lyap, w, d.rho, {}, 500)
    assert not check.holds and check.max_eigenvalue > 0


def test_prescribed_rho_below_the_minimum_reports_the_smallest(
    small_design, small_model, small_params
):
    with pytest.raises(InfeasibleDesignError) as err:
        design(
            small_model, replace(small_params, rho=0.5 * small_design.rho_min), log=lambda *_: None
        )
    assert err.value.step == "II"
    smallest = err.value.smallest_rho
    assert "smallest feasible ρ" in str(err.value)
    # same ballpark as the min-ρ design (Step I differs: it sees the requested ρ)
    assert smallest == pytest.approx(small_design.rho_min, rel=0.05)
    # and it is feasible: a design at (just above) the reported value succeeds
    again = replace(
        small_params, rho=1.001 * smallest, step1_rho=0.5 * small_design.rho_min,
        verification_samples=2000,
    )  # fmt: skip
    assert design(small_model, again, log=lambda *_: None).check.holds


def test_prescribed_rho_above_the_minimum_is_feasible(small_design, small_model, small_params):
    rho = 1.5 * small_design.rho
    d = design(
        small_model, replace(small_params, rho=rho, verification_samples=2000), log=lambda *_: None
    )
    assert d.rho == rho and d.check.holds


def test_marginal_fault_modes_without_leak_are_explained():
    with pytest.raises(SynthesisError, match=r"singular.*fault_leak"):
        fault_mode_diagnostics(FaultModelSpec(h=0.1), leak=1.0)
    info = fault_mode_diagnostics(FaultModelSpec(h=0.1), leak=0.95)
    assert abs(info["actuator"]["slowest_mode"]) < 1e-9
    assert info["actuator"]["slowest_mode_with_leak"] < -0.1


def test_unbounded_scheduling_variables_are_reported(agv_simplex):
    variables = scheduling_variables(agv_simplex)
    assert set(variables) == {"Vy", "Vtheta"}
    with pytest.raises(SynthesisError, match="Vy"):
        scheduling_corners(variables, {})
    assert scheduling_corners(variables, {"Vy": (-1, 1), "Vtheta": (-2, 2)}).shape == (4, 2)


def test_bad_parameters_are_rejected():
    with pytest.raises(SynthesisError, match="lyapunov_degree"):
        DesignParameters(lyapunov_degree=4)
    with pytest.raises(SynthesisError, match="gain_scheduling"):
        DesignParameters(gain_scheduling="fuzzy")
    with pytest.raises(SynthesisError, match="rho"):
        DesignParameters(rho=-1.0)


def test_design_json_round_trip_and_schema_errors(small_design, tmp_path):
    path = small_design.save(tmp_path / "design.json")
    data = Design.load(path, small_design.fuzzy)
    for key in ("K1", "K2", "L"):
        np.testing.assert_array_equal(data.gains[key], small_design.gains[key])
    assert data.model_hash == small_design.model_hash and data.rho == small_design.rho
    assert data.check.samples >= 10_000 and data.check.holds
    assert data.to_dict() == json.loads(json.dumps(small_design.to_dict()))  # a fixed point
    doc = small_design.to_dict()
    for mutate, message in (
        (lambda d: d.update(schema="other"), "schema"),
        (lambda d: d.pop("gains"), "missing"),
        (lambda d: d["verification"].update(holds=False), "does not hold"),
        (lambda d: d["gains"].update(L=[[1.0]]), "shape"),
    ):
        bad = json.loads(json.dumps(doc, default=lambda o: o.tolist()))
        mutate(bad)
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(SchemaError, match=message):
            Design.load(p, small_design.fuzzy)


def test_chordal_split_gives_the_dense_optimum_and_checks_its_cliques():
    """min t s.t. [[t, a, 0], [a, t, b], [0, b, t]] ⪰ 0 (an arrow-free chain: cliques {0,1}, {1,2})."""
    from toolbox.sos.chordal import add_chordal_psd

    def build(chordal: bool):
        prog = SOSProgram(["_"])
        t = prog.new_scalar("t")
        M = AffinePoly.block(
            [
                [t, AffinePoly.constant([[1.0]], 1), None],
                [AffinePoly.constant([[1.0]], 1), t, 2.0 * AffinePoly.identity(1, 1)],
                [None, 2.0 * AffinePoly.identity(1, 1), t],
            ]
        )
        if chordal:
            add_chordal_psd(prog, M, [np.array([0, 1]), np.array([1, 2])], "chain")
        else:
            prog.add_psd(M)
        prog.minimize(t)
        return prog.solve().value(t)

    assert build(True) == pytest.approx(build(False), rel=1e-6)
    assert build(False) == pytest.approx(
        np.sqrt(5.0), rel=1e-6
    )  # λmax of [[0,1,0],[1,0,2],[0,2,0]]
    prog = SOSProgram(["_"])
    t = prog.new_scalar("t")
    M = AffinePoly.block([[t, t], [t, t]])
    with pytest.raises(SOSError, match="no clique covers"):
        add_chordal_psd(prog, M, [np.array([0]), np.array([1])], "bad")


def test_a_step1_answer_clarabel_cannot_certify_is_solved_again_by_dsdp(small_model, small_params,
                                                                       monkeypatch):  # fmt: skip
    """Clarabel's Step I answer with a failing certificate (as on the 12-state ladder) is solved
    again with DSDP, whose certified answer is Step I's, on record; with DSDP failing too the
    design stops with the certificate's failure."""
    from toolbox.errors import UnverifiedDesignError
    from toolbox.sos import backends as sos_backends
    from toolbox.synthesis.resolve import resolve_design
    from toolbox.synthesis.step1 import solve_step1

    posed = resolve_design(small_model, small_params).posed
    original, backends = sos_backends.solve_program, []

    def spoiled(
        prog, backend="clarabel", **settings
    ):  # one backend's solve, as the policy calls it
        backends.append(backend)
        res = original(prog, backend=backend, **settings)
        if backend in spoil:
            res._verification = replace(
                res.verify(),
                checks=[replace(c, holds=False) for c in res.verify().checks],
            )
        return res

    monkeypatch.setattr(sos_backends, "solve_program", spoiled)
    spoil = {"clarabel"}
    s1 = solve_step1(posed.rules, posed.kappa, "pdc", 1e-3, "clarabel")
    assert backends == ["clarabel", "dsdp"]
    assert s1.summary["fallback_from"].startswith("clarabel:") and s1.summary["certificate"]
    spoil, backends[:] = {"clarabel", "dsdp"}, []
    with pytest.raises(UnverifiedDesignError, match="certificate check failed"):
        solve_step1(posed.rules, posed.kappa, "pdc", 1e-3, "clarabel")


def test_solver_failure_and_unverified_design_are_reported(small_model, small_params, monkeypatch):
    import toolbox.synthesis.certification as certification
    from toolbox.errors import SolverFailureError, UnverifiedDesignError
    from toolbox.sos.program import SOSProgram as Program
    from toolbox.synthesis.verification import SampledCheck

    original = Program.solve

    def starved(self, backend="clarabel", verbose=False, **settings):
        return original(self, backend=backend, verbose=verbose, max_iter=2)

    with monkeypatch.context() as m:
        m.setattr(Program, "solve", starved)
        with pytest.raises(SolverFailureError, match="MaxIterations"):
            design(small_model, small_params, log=lambda *_: None)

    def failing_check(*args, **kwargs):
        return SampledCheck(10_000, 0.5, 1e-9, [0.3, 0.0], "random")

    monkeypatch.setattr(certification, "sampled_check", failing_check)
    with pytest.raises(UnverifiedDesignError, match="fails at"):
        design(small_model, small_params, log=lambda *_: None)


def test_corner_weights_interpolate_multiaffine_matrices_exactly(agv_simplex):
    from toolbox.augmented.vertices import augmented_rules, corner_states, corner_weights

    fm = agv_simplex
    variables = scheduling_variables(fm)
    bounds = {"Vy": (-2.0, 2.0), "Vtheta": (-1.0, 1.0)}
    corners = scheduling_corners(variables, bounds)
    faults = agv_design_parameters().leaky_faults
    at_corners = augmented_rules(fm, faults, corner_states(fm, variables, corners))
    rng = np.random.default_rng(11)
    p = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1, 1, 50)])
    w = corner_weights(p, corners)
    assert np.all(w >= 0) and np.allclose(w.sum(axis=1), 1.0)
    at_points = augmented_rules(fm, faults, corner_states(fm, variables, p))
    for key in ("A", "B"):
        interp = np.einsum("sc,lc...->ls...", w, getattr(at_corners, key))
        np.testing.assert_allclose(interp, getattr(at_points, key), atol=1e-12)


def test_gain_schedule_numpy_and_casadi_agree(agv_simplex):
    import casadi as ca

    from toolbox.augmented.gains import GainSchedule

    fm = agv_simplex
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, {"Vy": (-2.0, 2.0), "Vtheta": (-1.0, 1.0)})
    rng = np.random.default_rng(12)
    N, m, p = 12, 2, 3
    for mode, G in (("scheduled", 4), ("pdc", fm.n_rules), ("common", 1)):
        sched = GainSchedule(
            mode, rng.standard_normal((G, m, N)), rng.standard_normal((G, m, N)),
            rng.standard_normal((G, N, p)), fm, variables, corners,
        )  # fmt: skip
        xh, xr = ca.SX.sym("xh", N), ca.SX.sym("xr", N)
        f = ca.Function("u", [xh, xr], [sched.control_sx(xh, xr)])
        lo, hi = np.array([-5, -5, -0.7, 10.5, -2.5, -1.2]), np.array([5, 5, 0.7, 19.5, 2.5, 1.2])
        X = np.hstack([rng.uniform(lo, hi, (20, 6)), rng.standard_normal((20, 6))])
        R = rng.standard_normal((20, N))
        expect = np.array([np.asarray(f(x, r)).ravel() for x, r in zip(X, R, strict=True)])
        np.testing.assert_allclose(sched.control(X, R), expect, rtol=1e-12, atol=1e-12)


def test_step2_at_a_fixed_rho_is_monotone(small_design, small_model):
    """At a fixed ρ Step II is a feasibility problem: feasible above ρ_min, not below."""
    from toolbox.augmented.vertices import augmented_rules, corner_states
    from toolbox.synthesis.certificate import design_weights
    from toolbox.synthesis.step2 import solve_step2

    d, fm = small_design, small_model
    rules = augmented_rules(fm, d.parameters.leaky_faults, corner_states(fm, (), np.zeros((1, 0))))
    w = design_weights(fm, d.parameters, rules.n_aug, rules.n_fa, rules.n_fs)
    above = solve_step2(rules, d.step1, w, d.step2.c, 1.5 * d.rho_min, "pdc", 1e-4)
    below = solve_step2(rules, d.step1, w, d.step2.c, 0.5 * d.rho_min, "pdc", 1e-4)
    assert above.feasible and above.rho == 1.5 * d.rho_min
    assert not below.feasible


def test_observer_gain_polish_bounds_the_observer_gain(small_model, small_params):
    """Min-ρ alone leaves L unbounded (measured on this plant with shared memberships: max |L|
    9.7; 1.7e6 on the AGV); the polish at 1.1·ρ_min must give moderate gains, keeping the
    guarantee."""
    d = design(small_model, replace(small_params, memberships="shared"), log=lambda *_: None)
    assert d.step2_certificate["rho"] == pytest.approx(1.1 * d.rho_min, rel=1e-9)
    assert d.rho <= d.step2_certificate["rho"]  # recertified: the same gains, ρ no larger
    assert np.abs(d.gains["L"]).max() < 100.0
    assert d.check.holds


def test_observer_gain_polish_for_the_loop_that_runs(small_design, small_model, small_params):
    """With the observer at x̂ the min-ρ gains are larger (measured: max |L| 577, polished 143,
    against 9.7 and 1.8 with shared memberships); the polish still cuts them, keeping ρ."""
    unpolished = design(small_model, replace(small_params, observer_polish=None),
                        log=lambda *_: None)  # fmt: skip
    d = small_design
    assert d.step2_certificate["rho"] == pytest.approx(1.1 * d.rho_min, rel=1e-9) and d.check.holds
    assert d.rho <= d.step2_certificate["rho"]
    assert np.abs(d.gains["L"]).max() < 0.5 * np.abs(unpolished.gains["L"]).max()


def test_observer_disk_places_every_vertex_observer_pole(small_model, small_params):
    from toolbox.augmented.vertices import augmented_rules, corner_states

    q, r = 20.0, 20.0
    params = replace(small_params, observer_disk=(q, r), scales=(3.0,), verification_samples=2000)
    d = design(small_model, params, log=lambda *_: None)
    assert d.check.holds and d.step2.summary["vertex_lmis"]["holds"]
    rules = augmented_rules(
        small_model, d.parameters.leaky_faults, corner_states(small_model, (), np.zeros((1, 0)))
    )
    for i in range(small_model.n_rules):
        for g in range(d.gains["L"].shape[0]):
            eig = np.linalg.eigvals(rules.A[i, 0] - d.gains["L"][g] @ rules.C[i, 0])
            assert np.all(np.abs(eig + q) < r), eig


def test_step2_with_dsdp_matches_clarabels_chordal_form(small_model, small_params):
    """The same Step II through both backends: DSDP on the whole vertex LMIs (the default) and
    Clarabel on the chordal split. Each certified; DSDP's ρ no higher (the split stacks one
    margin per clique) and within 1% (on the AGV's paper route: 5790 against 6086). Step II's
    own ρ: each design's gains are then recertified, each at or below it."""
    rho = {}
    for backend in ("dsdp", "clarabel"):
        d = design(small_model, replace(small_params, backend_step2=backend, scales=(3.0,),
                                        verification_samples=2000), log=lambda *_: None)  # fmt: skip
        assert d.step2.summary["vertex_lmis"]["holds"] and d.check.holds, backend
        assert d.step2.summary["certificate"]["holds_on_gram_constraints"], backend
        rho[backend] = d.step2_certificate["rho"]
        assert d.rho <= rho[backend], backend
    assert rho["dsdp"] <= rho["clarabel"] * (1 + 1e-6)
    assert rho["dsdp"] >= 0.99 * rho["clarabel"], rho


def test_a_dsdp_failure_in_step2_is_checked_by_clarabel(small_model, small_params, monkeypatch):
    """DSDP has no infeasibility certificate and can stall (the ship at step1_decay 0.03 ended
    at its box with a positive penalty): Step II then solves again with Clarabel, and says so."""
    import toolbox.sos.lmi as lmi

    monkeypatch.setattr(lmi, "_status", lambda raw, d, r: "failed")
    log: list[str] = []
    d = design(small_model, replace(small_params, scales=(3.0,), verification_samples=2000),
               log=log.append)  # fmt: skip
    assert d.check.holds and d.step2.summary["fallback_from"].startswith("dsdp: ")
    assert any("Clarabel after dsdp" in line for line in log)


def test_a_free_scale_certifies_at_most_the_best_listed_one():
    """c as a decision variable of Step II (Γ affine in c): one solve, ρ no worse than a list's."""
    fm = polynomial_fuzzy_model(small_pendulum())
    base = dict(
        Q_T=[2.0, 1.0],
        scheduling_bounds={},
        rho="minimise",
        verification_samples=1000,
        observer_disk=(20.0, 20.0),
        lyapunov_structure="diagonal",
        recertify=False,
    )  # c is the diagonal P̄'s, which recertify would replace
    free = design(fm, DesignParameters(scales=("free",), **base), log=lambda *_: None)
    listed = design(fm, DesignParameters(scales=(1.0, 3.0, 10.0), **base), log=lambda *_: None)
    assert free.check.holds and free.step2.summary["vertex_lmis"]["holds"]
    assert free.step2.summary["c_decision"] and free.step2.c > 0
    assert free.rho <= listed.rho * (1 + 1e-6)
    assert free.step2.c not in (1.0, 3.0, 10.0)


def test_a_free_scale_with_a_free_k2_is_refused():
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise",
                              scales=("free",), feedforward="free", verification_samples=1000)  # fmt: skip
    with pytest.raises(SynthesisError, match="bilinear"):
        design(fm, params, log=lambda *_: None)


def test_scales_must_be_numbers_or_free():
    with pytest.raises(SynthesisError, match="positive numbers or 'free'"):
        DesignParameters(scales=("fixed",))


def test_an_unfinished_dsdp_minimisation_is_checked_by_clarabel():
    """On the zoo's spring DSDP stops at DSDP_UNKNOWN far above the optimum; Clarabel's ρ is kept."""
    from pathlib import Path

    from toolbox.model.loading import load_system

    zoo = Path(__file__).resolve().parents[1] / "examples" / "zoo"
    fm = polynomial_fuzzy_model(load_system(f"{zoo / 'duffing'}.py:make_system"))
    # in the plant's units, where DSDP stops short (normalised, it does not: docs/zoo.md); the
    # least-norm polish follows, and design.json keeps how its minimum was found
    # at the rates and times it was measured with (in seconds); with the τ defaults (decay
    # 0.29 s⁻¹, disk 146 s⁻¹) Clarabel's chordal form finds no certified point in these units
    # and with the paper's diagonal P̄ (coupled: 2.4·10⁵ against Clarabel's 1.9·10⁵)
    seconds = {"step1_decay": 0.1, "observer_disk": (50.0, 50.0), "reference_A": -2.0,
               "reference_B": 2.0, "virtual_A": -1.0, "faults": FaultModelSpec(h=0.1),
               "lyapunov_structure": "diagonal"}  # fmt: skip
    d = design(fm, DesignParameters(scaling="none", **seconds), log=lambda *_: None)
    ref = design(fm, DesignParameters(backend_step2="clarabel", scaling="none", **seconds),
                 log=lambda *_: None)  # fmt: skip
    first = d.step2_certificate["min_rho_solve"]
    assert first["fallback_from"].startswith("dsdp: DSDP_UNKNOWN")
    assert d.check.holds and d.rho_min <= ref.rho_min * (1 + 1e-6)
    assert d.rho_min < 0.7 * float(first["fallback_from"].rsplit("ρ ", 1)[1])
    recorded = d.to_dict()["certificates"]["step2"]
    assert recorded.get("recertified_from", recorded)["min_rho_solve"] == first


def test_a_solver_failure_with_the_coupled_lyapunov_matrix_does_not_suggest_scales(small_design,
                                                                                   small_model,
                                                                                   monkeypatch):  # fmt: skip
    """The coupled P̄ has no scale c: its Step II failure names the structure, not a scale, and
    does not send the user to --scales, which would change nothing."""
    import dataclasses

    from toolbox.augmented.vertices import augmented_rules, corner_states
    from toolbox.errors import SolverFailureError
    from toolbox.sos import SOSProgram
    from toolbox.synthesis.certificate import design_weights
    from toolbox.synthesis.step2 import solve_step2

    d, fm = small_design, small_model
    rules = augmented_rules(fm, d.parameters.leaky_faults, corner_states(fm, (), np.zeros((1, 0))))
    w = design_weights(fm, d.parameters, rules.n_aug, rules.n_fa, rules.n_fs)
    real = SOSProgram.solve
    monkeypatch.setattr(SOSProgram, "solve", lambda self, **k: dataclasses.replace(
        real(self, **k), status="failed", solver_status="NumericalError"))  # fmt: skip
    for structure, text in (("coupled", "Step II (P̄ coupled)"), ("diagonal", "Step II (c = 3)")):
        with pytest.raises(SolverFailureError) as err:
            solve_step2(rules, d.step1, w, 3.0, None, "pdc", 1e-4, backend="clarabel",
                        lyapunov_structure=structure)  # fmt: skip
        assert str(err.value).startswith(text)
        assert ("--scales" in str(err.value)) == (structure == "diagonal")


def test_a_solver_process_that_dies_is_reported_with_the_design_size(small_model, small_params,
                                                                     monkeypatch):  # fmt: skip
    """Out of memory, the solver's child process is killed: the design says how many vertex
    conditions it holds and what makes them fewer, as a SolverFailureError (a user error)."""
    import toolbox.synthesis.step2 as step2_module
    from toolbox.errors import SolverFailureError, SolverProcessError

    def killed(*_args, **_kwargs):
        raise SolverProcessError("the solver process ended without an answer (exit code -9); "
                                 "out of memory?")  # fmt: skip

    monkeypatch.setattr(step2_module, "solve_posed", killed)
    params = replace(small_params, gain_scheduling="pdc", verification_samples=2000)
    with pytest.raises(SolverFailureError) as info:
        design(small_model, params, log=lambda *_: None)
    text = str(info.value)
    assert "exit code -9" in text and f"{small_model.n_rules} rules" in text
    assert "gains = 'common' (" in text and "reduction = " in text, text
