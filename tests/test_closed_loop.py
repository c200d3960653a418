"""Blocks of the augmented closed loop (19) against the loop assembled by hand."""

from __future__ import annotations

import numpy as np
import pytest
from oracle import closed_loop_blocks

from toolbox.augmented.closed_loop import disturbance_matrices
from toolbox.augmented.reference import extended_reference
from toolbox.errors import ToolboxError

RNG = np.random.default_rng(4)


def test_extended_reference_model_of_the_paper():
    ref = extended_reference(-2 * np.eye(6), 2 * np.eye(6), -np.eye(3), -np.eye(3))
    assert ref.A.shape == (12, 12) and ref.B.shape == (12, 6)
    np.testing.assert_array_equal(np.diag(ref.A), [-2] * 6 + [-1] * 6)
    # the virtual states stay at zero from zero, whatever r is
    xr = np.zeros(12)
    assert np.all(ref.derivative(xr, np.ones(6))[6:] == 0)
    with pytest.raises(ToolboxError, match="Hurwitz"):
        extended_reference(np.eye(2), np.eye(2), -np.eye(1), -np.eye(1))


def test_closed_loop_matches_the_loop_built_by_hand():
    N, m, p = 5, 2, 2  # augmented state, inputs, outputs
    Ai, Aj = RNG.standard_normal((2, N, N))
    Bi, Bj = RNG.standard_normal((2, N, m))
    Ci, Cj = RNG.standard_normal((2, p, N))
    Lj = RNG.standard_normal((N, p))
    K1, K2 = RNG.standard_normal((2, m, N))
    ref = extended_reference(-np.eye(N), RNG.standard_normal((N, 3)), -np.eye(0), -np.eye(0))
    D1, D2 = disturbance_matrices(3, 1, 1, p)
    H = RNG.standard_normal((N, N))
    A_t, D_t, H_t, _ = closed_loop_blocks(
        Ai, Bi, Ci, Aj, Bj, Cj, Lj, K1, K2, ref.A, ref.B, D1, D2, Hi=H
    )
    xr, xbar, xhat = RNG.standard_normal((3, N))
    vbar = RNG.standard_normal(D1.shape[1])
    r = RNG.standard_normal(3)
    # the loop by hand: plant (8) with rule i, observer (10) with rule j, controller (14)
    u = K1 @ (xhat - xr) + K2 @ xr
    y = Ci @ xbar + D2 @ vbar
    dxr = ref.A @ xr + ref.B @ r
    dxbar = Ai @ xbar + Bi @ u + D1 @ vbar
    dxhat = Aj @ xhat + Bj @ u + Lj @ (y - Cj @ xhat)
    xt = np.concatenate([xr, xbar, xbar - xhat])
    expect = np.concatenate([dxr, dxbar, dxbar - dxhat])
    np.testing.assert_allclose(
        A_t @ xt + D_t @ np.concatenate([vbar, r]), expect, rtol=1e-12, atol=1e-12
    )
    # diffusion acts on x̄ and, through e = x̄ − x̂ with a noise-free observer, on e alike
    np.testing.assert_allclose(H_t @ xt, np.concatenate([np.zeros(N), H @ xbar, H @ xbar]))
