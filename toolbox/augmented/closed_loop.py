"""The disturbance channels of the augmented closed loop (19).

The blocks of (19) that Steps I and II impose are built in
:func:`toolbox.synthesis.conditions.dissipation_matrix` (plant and observer
sharing memberships); the full rule-pair form, with the mismatch terms, is the
test oracle ``tests/oracle.py::closed_loop_blocks``.

With ``x̃ = [x̄_r; x̄; e]``, ``e = x̄ − x̂`` and ``ṽ = [v̄; r]``, rule pair (i, j)
gives ``dx̃ = [Ã_ij x̃ + D̃_j ṽ]dt + H̃_i x̃ dw + Õ_i x̃ dp``. Every block is a
function of the matrices evaluated at the current point (``Ā_i, B̄_i, C̄_i``
at x̄; ``Ā_j, B̄_j, C̄_j, L_j`` at x̂; the gains at (x̂, x̄_r)).
"""

from __future__ import annotations

import numpy as np

__all__ = ["disturbance_matrices"]


def disturbance_matrices(n: int, n_fa: int, n_fs: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """D₁ and D₂ of (8) for ``v̄ = [v; δ̄_a; δ̄_s; n]``.

    Parameters
    ----------
    n, n_fa, n_fs, m : int
        Sizes of x, F_a, F_s (all k+1 samples) and y.

    Returns
    -------
    tuple[ndarray, ndarray]
        D₁ (N, ·) and D₂ (p, ·).
    """
    N = n + n_fa + n_fs
    D1 = np.hstack([np.eye(N), np.zeros((N, m))])
    D2 = np.hstack([np.zeros((m, N)), np.eye(m)])
    return D1, D2
