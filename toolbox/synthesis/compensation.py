"""Matched fault compensation: the fault states as exogenous signals, cancelled through u.

With ``Σα = 1`` the smoothed actuator-fault model (6) is exact for constant
and ramp faults, but its constant-fault mode is marginal and no input reaches
it, so Step I cannot stabilise the augmented x̄ (docs/deviations.md). When the
fault enters through the inputs, ``G_i(x) = B_i(x) Π`` with a constant Π, the
controller (14) can cancel it instead: the fault columns of K₁ are fixed to
``−Π T_a``, so ``u = K₁(x̂ − x̄_r) − Π f̂_a`` and the plant sees
``B(u + Π f_a) = B(K₁(x̂ − x̄_r) + Π(f_a − f̂_a))``. The fault states then leave
the tracking dynamics, appear only in the estimation error e, and the
observer keeps the exact (integrating) fault model. This module finds Π,
checks the matching, and assembles K₁.
"""

from __future__ import annotations

import numpy as np

from toolbox.augmented.vertices import AugmentedRules
from toolbox.errors import SynthesisError

__all__ = ["compensated_gains", "matched_input_map", "matched_residual", "tracked_rules"]


def matched_input_map(
    rules: AugmentedRules, n_fault_signals: int, rtol: float = 1e-9
) -> np.ndarray:
    """Π with ``G_i = B_i Π`` at every rule and corner (least squares, then checked).

    Parameters
    ----------
    rules : AugmentedRules
        Augmented rule matrices (8) at the scheduling corners.
    n_fault_signals : int
        Dimension of the actuator fault f_a (the columns of G).
    rtol : float
        Allowed residual ``max |B_i Π − G_i|`` relative to ``max |G_i|``.

    Returns
    -------
    ndarray (m, n_fault_signals)

    Raises
    ------
    SynthesisError
        When some vertex has a fault direction that no input can produce.
    """
    n, d = rules.n, n_fault_signals
    if d == 0:  # no actuator fault: nothing to compensate
        return np.zeros((rules.B.shape[-1], 0))
    B = rules.B[..., :n, :].reshape(-1, n, rules.B.shape[-1])
    G = rules.A[..., :n, n : n + d].reshape(-1, n, d)
    Pi = np.linalg.lstsq(np.concatenate(B), np.concatenate(G), rcond=None)[0]
    resid = np.abs(B @ Pi - G)
    scale = max(float(np.abs(G).max()), 1e-300)
    worst = np.unravel_index(int(np.argmax(resid)), resid.shape)
    if resid.max() > rtol * scale:
        l_rules = rules.B.shape[0]
        k = worst[0]
        raise SynthesisError(
            "matched fault compensation needs the actuator fault to enter through the inputs, "
            f"G_i(x) = B_i(x)·Π with one constant Π; at rule {k // (B.shape[0] // l_rules)}, "
            f"corner {k % (B.shape[0] // l_rules)} the best Π leaves a residual "
            f"{resid.max():.3g} (|G| up to {scale:.3g}) in state row {worst[1]}. Use "
            "fault_treatment = 'leak' for an unmatched fault."
        )
    return Pi


def tracked_rules(rules: AugmentedRules) -> AugmentedRules:
    """The plant block of the rules (x rows and columns): what Step I sees under compensation.

    Parameters
    ----------
    rules : AugmentedRules
        The augmented vertex models (8).

    Returns
    -------
    AugmentedRules
    """
    n = rules.n
    return AugmentedRules(
        A=rules.A[..., :n, :n],
        B=rules.B[..., :n, :],
        C=rules.C[..., :n],
        H=rules.H[..., :n, :n],
        O=rules.O[..., :n, :n],
        n=n,
        n_fa=0,
        n_fs=0,
    )


def compensated_gains(K1_plant: np.ndarray, Pi: np.ndarray, N: int) -> np.ndarray:
    """``K̄₁ = [K₁, −Π T_a, 0]`` (l_g, m, N) from the plant gains K₁ (l_g, m, n).

    Parameters
    ----------
    K1_plant : ndarray
        (l_g, m, n) plant gains.
    Pi : ndarray
        Π of G = BΠ.
    N : int
        Size of x̄.

    Returns
    -------
    ndarray
        (l_g, m, N).
    """
    K1_plant = np.asarray(K1_plant, dtype=float)
    n, d = K1_plant.shape[-1], Pi.shape[1]
    out = np.zeros((*K1_plant.shape[:-1], N))
    out[..., :n] = K1_plant
    out[..., n : n + d] = -Pi
    return out


def matched_residual(A: np.ndarray, B: np.ndarray, K1: np.ndarray, n: int) -> float:
    """``max |(Ā + B̄K̄₁)[x rows, fault columns]|``: the coupling the compensation must cancel.

    Zero (to round-off) when the fault states are exogenous to the tracking
    loop; the sampled check evaluates it on blended matrices.

    Parameters
    ----------
    A : ndarray
        Ā (…, N, N).
    B : ndarray
        B̄ (…, N, m).
    K1 : ndarray
        K̄₁ (…, m, N).
    n : int
        Plant states.

    Returns
    -------
    float
    """
    M = A[..., :n, n:] + B[..., :n, :] @ K1[..., n:]
    return float(np.abs(M).max()) if M.size else 0.0
