"""Smoothed fault models (6)-(7), augmentation (8) and the PBH checks."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.augmented.faults import FaultModelSpec, augment, smoothed_fault_matrix
from toolbox.augmented.structure import pbh_failures, structural_checks, summarize


def test_smoothed_fault_matrix_by_hand():
    a0, a1, a2, h = 0.8, 0.16, 0.04, 0.1
    expect = np.array([[(-1 + a0) / h, a1 / h, a2 / h], [1 / h, -1 / h, 0], [0, 1 / h, -1 / h]])
    np.testing.assert_allclose(smoothed_fault_matrix([a0, a1, a2], h), expect, rtol=1e-15)
    big = smoothed_fault_matrix([a0, a1, a2], h, dim=2)
    np.testing.assert_allclose(big, np.kron(expect, np.eye(2)))


def test_unit_sum_puts_an_eigenvalue_at_zero():
    eig = np.sort_complex(np.linalg.eigvals(smoothed_fault_matrix([0.8, 0.16, 0.04], 0.1)))
    np.testing.assert_allclose(eig, [-11 - np.sqrt(3) * 1j, -11 + np.sqrt(3) * 1j, 0], atol=1e-9)


def test_fault_model_tracks_a_delay_chain():
    # dF = A_a F dt with F = [f(t), f(t-h), f(t-2h)]: rows 2..k are (f(t-(i-1)h) - f(t-ih))/h
    A = smoothed_fault_matrix([0.8, 0.16, 0.04], 0.1)
    F = np.array([1.0, 2.0, 4.0])
    np.testing.assert_allclose((A @ F)[1:], [(1 - 2) / 0.1, (2 - 4) / 0.1])


def test_augment_layout():
    A, B, G = np.diag([1.0, 2.0]), np.array([[1.0], [0.0]]), np.array([[0.0], [3.0]])
    C, S = np.array([[1.0, 0.0]]), np.array([[0.5]])
    Aa, As = smoothed_fault_matrix([1.0], 1.0), smoothed_fault_matrix([0.5, 0.5], 1.0)
    Ab, Bb, Cb = augment(A, B, G, C, S, Aa, As)
    assert Ab.shape == (5, 5) and Bb.shape == (5, 1) and Cb.shape == (1, 5)
    assert Ab[1, 2] == 3.0 and Ab[2, 2] == Aa[0, 0] and np.all(Ab[3:, 3:] == As)
    assert Cb[0, 3] == 0.5 and Cb[0, 4] == 0.0


def test_pbh_detects_uncontrollable_unstable_mode():
    A = np.diag([1.0, -1.0])
    fails = pbh_failures(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), ["a", "b"])
    assert [(f.test, f.states) for f in fails] == [("stabilisability", ("a",))]
    assert (
        pbh_failures(A, np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]]), ["a", "b"])[0].test
        == "detectability"
    )


def test_agv_checks(agv_simplex):
    checks = structural_checks(agv_simplex)
    s = summarize(checks)
    assert s["plain_ok"] == agv_simplex.n_rules
    assert (
        s["augmented_ok"] == 0
    )  # Σα = Σβ = 1: the constant-fault modes are marginal and unreachable
    (fail,) = {f for c in checks for f in c.augmented}
    assert fail.eigenvalue == pytest.approx(0.0, abs=1e-9) and fail.deficiency == 2
    assert any(name.startswith("f_a") for name in fail.states)
    assert any(name.startswith("f_s") for name in fail.states)
    leak = FaultModelSpec(alpha=(0.76, 0.152, 0.038), beta=(0.665, 0.19, 0.095))
    assert summarize(structural_checks(agv_simplex, leak))["augmented_ok"] == agv_simplex.n_rules
