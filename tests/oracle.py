"""Independent numpy references (oracles) for the symbolic builders of the toolbox.

The toolbox builds each equation once, as CasADi expressions, and evaluates it
numerically through CasADi functions. These plain-numpy forms are written from
the paper's formulas separately, so the tests can compare the two.
"""

from __future__ import annotations

import numpy as np

from toolbox.augmented.vertices import corner_weights


def augment(A, B, G, C, S, Aa, As):
    """``Ā, B̄, C̄`` of (8): ``[[A, G T_a, 0], [0, A_a, 0], [0, 0, A_s]]``, ``[B; 0; 0]``,
    ``[C, 0, S T_s]``, batched over leading dimensions."""
    A, B, G, C, S = (np.asarray(m, dtype=float) for m in (A, B, G, C, S))
    batch = A.shape[:-2]
    n, m_in, p = A.shape[-1], B.shape[-1], C.shape[-2]
    na, ns = Aa.shape[0], As.shape[0]
    nfa, nfs = G.shape[-1], S.shape[-1]
    N = n + na + ns
    Abar = np.zeros((*batch, N, N))
    Abar[..., :n, :n] = A
    Abar[..., :n, n : n + nfa] = G
    Abar[..., n : n + na, n : n + na] = Aa
    Abar[..., n + na :, n + na :] = As
    Bbar = np.zeros((*batch, N, m_in))
    Bbar[..., :n, :] = B
    Cbar = np.zeros((*batch, p, N))
    Cbar[..., :n] = C
    Cbar[..., n + na : n + na + nfs] = S
    return Abar, Bbar, Cbar


def augmented_rules(fm, faults, xs):
    """Every rule's (8) at the rows of ``xs``: arrays (l, P, ·, ·) of Ā, B̄, C̄, H̄, Ō."""
    xs = np.atleast_2d(np.asarray(xs, dtype=float))
    sysm = fm.system
    n, P = sysm.n_states, xs.shape[0]
    n_fa, n_fs = sysm.n_actuator_faults, sysm.n_sensor_faults
    Aa = faults.actuator_matrix(n_fa) if n_fa else np.zeros((0, 0))
    As = faults.sensor_matrix(n_fs) if n_fs else np.zeros((0, 0))

    def rule(key, i, shape):
        mats = fm.matrices.get(key)
        return mats[i](xs) if mats else np.zeros((P, *shape))

    out = {k: [] for k in ("A", "B", "C", "H", "O")}
    p, m = sysm.n_outputs, sysm.n_inputs
    for i in range(fm.n_rules):
        Ab, Bb, Cb = augment(rule("A", i, (n, n)), rule("B", i, (n, m)), rule("G", i, (n, n_fa)),
                             rule("C", i, (p, n)), rule("S", i, (p, n_fs)), Aa, As)  # fmt: skip
        N = Ab.shape[-1]
        for key in ("H", "O"):
            full = np.zeros((P, N, N))
            full[:, :n, :n] = rule(key, i, (n, n))
            out[key].append(full)
        out["A"].append(Ab)
        out["B"].append(Bb)
        out["C"].append(Cb)
    return {k: np.stack(v) for k, v in out.items()}


def gain_weights(schedule, xs, h=None):
    """ω_g(x̂): 1 (common), memberships (pdc) or multilinear corner weights (scheduled)."""
    xs = np.atleast_2d(xs)
    if schedule.mode == "common":
        return np.ones((xs.shape[0], 1))
    if schedule.mode == "pdc":
        return schedule.fm.membership(xs) if h is None else h
    idx = [schedule.fm.system.state_index(v) for v in schedule.variables]
    return corner_weights(xs[:, idx], schedule.corners)


def _sigma(schedule, t):
    t0, t1 = schedule.startup
    s = np.clip((np.asarray(t, dtype=float) - t0) / (t1 - t0), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def observer_gain(schedule, xs, t, h=None):
    """``L(t, x̂) = σ(t) Σω_g L_g + (1 − σ(t)) Σω_g L_start,g``."""
    w = gain_weights(schedule, xs, h)
    L = np.einsum("sg,g...->s...", w, schedule.L)
    if schedule.startup is None:
        return L
    sigma = np.broadcast_to(_sigma(schedule, t), (w.shape[0],))[:, None, None]
    return sigma * L + (1.0 - sigma) * np.einsum("sg,g...->s...", w, schedule.L_start)


def control(schedule, xhat, xr):
    """Controller (14): ``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂)x̄_r``."""
    xhat, xr = np.atleast_2d(xhat), np.atleast_2d(xr)
    w = gain_weights(schedule, xhat[:, : schedule.fm.system.n_states])
    K1 = np.einsum("sg,g...->s...", w, schedule.K1)
    K2 = np.einsum("sg,g...->s...", w, schedule.K2)
    return np.einsum("smn,sn->sm", K1, xhat - xr) + np.einsum("smn,sn->sm", K2, xr)


def observer_drift(fm, faults, schedule, Xh, u, y, t=0.0):
    """The observer (10), batched over rows."""
    n = fm.system.n_states
    xs = Xh[:, :n]
    h = fm.membership(xs)
    rules = augmented_rules(fm, faults, xs)
    A, B, C = (np.einsum("pl,lpij->pij", h, rules[k]) for k in ("A", "B", "C"))
    L = observer_gain(schedule, xs, t)
    yhat = np.einsum("pij,pj->pi", C, Xh)
    return (np.einsum("pij,pj->pi", A, Xh) + np.einsum("pij,pj->pi", B, u)
            + np.einsum("pij,pj->pi", L, y - yhat))  # fmt: skip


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
