"""Augmented closed loop (19) of plant (8), observer (10), reference (12) and controller (14).

With ``x̃ = [x̄_r; x̄; e]``, ``e = x̄ − x̂`` and ``ṽ = [v̄; r]``, rule pair (i, j)
gives ``dx̃ = [Ã_ij x̃ + D̃_j ṽ]dt + H̃_i x̃ dw + Õ_i x̃ dp``. Every block is a
function of the matrices evaluated at the current point (``Ā_i, B̄_i, C̄_i``
at x̄; ``Ā_j, B̄_j, C̄_j, L_j`` at x̂; the gains at (x̂, x̄_r)).
"""

from __future__ import annotations

import numpy as np

__all__ = ["closed_loop_blocks", "disturbance_matrices"]


def disturbance_matrices(n: int, n_fa: int, n_fs: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """D₁ and D₂ of (8) for ``v̄ = [v; δ̄_a; δ̄_s; n]``.

    Parameters
    ----------
    n, n_fa, n_fs, m : int
        Sizes of x, F_a, F_s (all k+1 samples) and y.
    """
    N = n + n_fa + n_fs
    D1 = np.hstack([np.eye(N), np.zeros((N, m))])
    D2 = np.hstack([np.zeros((m, N)), np.eye(m)])
    return D1, D2


def closed_loop_blocks(Ai, Bi, Ci, Aj, Bj, Cj, Lj, K1, K2, Ar, Br, D1, D2, Hi=None, Oi=None):
    """The matrices Ã_ij, D̃_j, H̃_i, Õ_i of (19).

    Every argument may carry leading batch dimensions (broadcast together).

    Returns
    -------
    A_tilde : ndarray (3N, 3N)
        ``[[Ā_r, 0, 0], [B̄_i(K₂−K₁), Ā_i+B̄_iK₁, −B̄_iK₁],
        [(B̄_i−B̄_j)(K₂−K₁), Ā_i−Ā_j−L_j(C̄_i−C̄_j)+(B̄_i−B̄_j)K₁, Ā_j−L_jC̄_j−(B̄_i−B̄_j)K₁]]``
    D_tilde : ndarray (3N, n_v + n_r)
        ``[[0, B̄_r], [D₁, 0], [D₁ − L_jD₂, 0]]``
    H_tilde, O_tilde : ndarray (3N, 3N)
        ``H̄_i`` (``Ō_i``) in the x̄ and e rows of the x̄ column; zeros if not given.
    """
    Ai, Bi, Aj, Bj, Lj, K1, K2 = (np.asarray(m, dtype=float) for m in (Ai, Bi, Aj, Bj, Lj, K1, K2))
    Ci, Cj = np.asarray(Ci, dtype=float), np.asarray(Cj, dtype=float)
    N = Ai.shape[-1]
    batch = np.broadcast_shapes(*(m.shape[:-2] for m in (Ai, Bi, Ci, Aj, Bj, Cj, Lj, K1, K2)))
    dB = Bi - Bj
    A = np.zeros((*batch, 3 * N, 3 * N))
    A[..., :N, :N] = Ar
    A[..., N : 2 * N, :N] = Bi @ (K2 - K1)
    A[..., N : 2 * N, N : 2 * N] = Ai + Bi @ K1
    A[..., N : 2 * N, 2 * N :] = -Bi @ K1
    A[..., 2 * N :, :N] = dB @ (K2 - K1)
    A[..., 2 * N :, N : 2 * N] = Ai - Aj - Lj @ (Ci - Cj) + dB @ K1
    A[..., 2 * N :, 2 * N :] = Aj - Lj @ Cj - dB @ K1
    nv, nr = D1.shape[1], Br.shape[1]
    D = np.zeros((*batch, 3 * N, nv + nr))
    D[..., :N, nv:] = Br
    D[..., N : 2 * N, :nv] = D1
    D[..., 2 * N :, :nv] = D1 - Lj @ D2
    out = [A, D]
    for M in (Hi, Oi):
        T = np.zeros((*batch, 3 * N, 3 * N))
        if M is not None:
            T[..., N : 2 * N, N : 2 * N] = M
            T[..., 2 * N :, N : 2 * N] = M
        out.append(T)
    return tuple(out)
