"""Independent numpy references (oracles) for the symbolic builders of the toolbox.

The toolbox builds each equation once, as CasADi expressions or batched numpy blocks. These
plain-numpy forms are written from the paper's formulas separately, point by point and block by
block, and import nothing of the toolbox, so the tests compare two ways of writing one formula.
"""

from __future__ import annotations

import itertools

import numpy as np


def fault_chain(coefficients, h: float, dim: int) -> np.ndarray:
    """``A_a`` of (6) (``A_s`` of (7)) from its difference equations, one sample at a time:
    ``ḟ(t) ≈ (Σ_i α_i f(t − ih) − f(t))/h`` and ``ḟ(t − ih) ≈ (f(t − (i−1)h) − f(t − ih))/h``."""
    k = len(coefficients) - 1
    A = np.zeros((k + 1, k + 1))
    A[0, :] = np.asarray(coefficients, dtype=float) / h
    A[0, 0] -= 1.0 / h
    for i in range(1, k + 1):
        A[i, i - 1], A[i, i] = 1.0 / h, -1.0 / h
    return np.kron(A, np.eye(dim))


def augment(A, B, G, C, S, Aa, As):
    """``Ā, B̄, C̄`` of (8) at one point, assembled block by block:
    ``[[A, G T_a, 0], [0, A_a, 0], [0, 0, A_s]]``, ``[B; 0; 0]``, ``[C, 0, S T_s]``,
    with ``T_a = [I 0 … 0]`` picking the current fault sample."""
    A, B, G, C, S = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, G, C, S))
    n, p = A.shape[0], C.shape[0]
    na, ns = Aa.shape[0], As.shape[0]
    Ta = np.eye(G.shape[1], na)  # [I 0 … 0]
    Ts = np.eye(S.shape[1], ns)
    Abar = np.block([
        [A, G @ Ta, np.zeros((n, ns))],
        [np.zeros((na, n)), Aa, np.zeros((na, ns))],
        [np.zeros((ns, n)), np.zeros((ns, na)), As],
    ])  # fmt: skip
    Bbar = np.vstack([B, np.zeros((na + ns, B.shape[1]))])
    Cbar = np.hstack([C, np.zeros((p, na)), S @ Ts])
    return Abar, Bbar, Cbar


def augmented_rules(fm, faults, xs):
    """Every rule's (8) at the rows of ``xs``: arrays (l, P, ·, ·) of Ā, B̄, C̄, H̄, Ō, point by
    point; the fault chains from (6)-(7) (:func:`fault_chain`)."""
    xs = np.atleast_2d(np.asarray(xs, dtype=float))
    sysm = fm.system
    n, m, p = sysm.n_states, sysm.n_inputs, sysm.n_outputs
    n_fa, n_fs = sysm.n_actuator_faults, sysm.n_sensor_faults
    Aa = fault_chain(faults.alpha, faults.h, n_fa) if n_fa else np.zeros((0, 0))
    As = fault_chain(faults.beta, faults.h, n_fs) if n_fs else np.zeros((0, 0))
    shapes = {"A": (n, n), "B": (n, m), "G": (n, n_fa), "C": (p, n), "S": (p, n_fs),
              "H": (n, n), "O": (n, n)}  # fmt: skip

    def rule(key, i, x):
        mats = fm.matrices.get(key)
        return (
            np.asarray(mats[i](x[None]), dtype=float).reshape(shapes[key])
            if mats
            else np.zeros(shapes[key])
        )

    out = {k: [] for k in ("A", "B", "C", "H", "O")}
    for i in range(fm.n_rules):
        per_point = {k: [] for k in out}
        for x in xs:
            Ab, Bb, Cb = augment(*(rule(k, i, x) for k in "ABGCS"), Aa, As)
            N = Ab.shape[0]
            for key, M in (("A", Ab), ("B", Bb), ("C", Cb)):
                per_point[key].append(M)
            for key in ("H", "O"):  # diag(H_i, 0, 0)
                per_point[key].append(np.pad(rule(key, i, x), ((0, N - n), (0, N - n))))
        for key in out:
            out[key].append(np.stack(per_point[key]))
    return {k: np.stack(v) for k, v in out.items()}


def corner_weights(values, corners):
    """Multilinear interpolation weights: ``w_c(p) = Π_k (p_k − lo_k)/(hi_k − lo_k)`` on the
    upper side of coordinate k, ``(hi_k − p_k)/(hi_k − lo_k)`` on the lower side, with p
    clamped to the box; corner by corner."""
    values, corners = np.atleast_2d(values), np.atleast_2d(corners)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    out = np.ones((values.shape[0], corners.shape[0]))
    for c, k in itertools.product(range(corners.shape[0]), range(corners.shape[1])):
        t = (np.clip(values[:, k], lo[k], hi[k]) - lo[k]) / (hi[k] - lo[k])
        out[:, c] *= t if corners[c, k] == hi[k] else 1.0 - t
    return out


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
