"""Small Gram bases: Newton polytope pruning and sign-symmetry block splitting.

For ``p(x) = z(x)ᵀ Q z(x)``, only monomials ``β`` with ``2β`` in the Newton
polytope of ``p`` (the convex hull of its support) can appear in ``z``
(Reznick). For a matrix constraint ``yᵀM(x)y`` the bipartite basis is
``y_i · m_i(x)`` with ``m_i`` from the Newton polytope of the diagonal entry
``M_ii`` alone. Sign symmetries (``x_k → −x_k`` maps of the support that fix
every exponent's parity) split the Gram matrix into independent blocks
(Löfberg, "Pre- and post-processing sum-of-squares programs in practice", 2009).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence

import numpy as np

__all__ = ["half_newton_basis", "sign_symmetry_blocks", "unique_rows"]


def unique_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_inverse=True)`` for non-negative integer rows, fast.

    Rows are packed into one int64 by mixed radix when that fits (the common
    case), which turns a structured sort into a plain integer sort.

    Parameters
    ----------
    rows : ndarray
        (N, k) non-negative integers.

    Returns
    -------
    tuple[ndarray, ndarray]
        The unique rows, sorted, and for each input row the index of its unique row.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.shape[0] == 0:
        return rows.reshape(0, rows.shape[1]), np.zeros(0, dtype=np.int64)
    if np.any(rows < 0):
        uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
        return uniq, inverse.ravel()
    codes = _radix_codes(rows)
    if codes.shape[1] == 1:
        _, first, inverse = np.unique(codes[:, 0], return_index=True, return_inverse=True)
    else:  # a few code columns sort as the rows do, and far faster than every column
        _, first, inverse = np.unique(codes, axis=0, return_index=True, return_inverse=True)
    return rows[first], inverse.ravel()


def _radix_codes(rows: np.ndarray) -> np.ndarray:
    """Non-negative integer rows packed by mixed radix into as few int64 columns as fit.

    Consecutive columns share a code while the product of their radices stays below 2⁶²,
    so the codes order lexicographically as the rows do (the parity rows of a 47 × 47 matrix
    constraint: 53 columns in one).
    """
    radix = rows.max(axis=0) + 1
    groups, start, size = [], 0, 1.0
    for k, r in enumerate(radix.astype(float)):
        if k > start and size * r >= 2.0**62:
            groups.append((start, k))
            start, size = k, 1.0
        size *= r
    groups.append((start, rows.shape[1]))
    codes = np.empty((rows.shape[0], len(groups)), dtype=np.int64)
    for g, (a, b) in enumerate(groups):
        rdx = radix[a:b]
        weights = np.concatenate([np.cumprod(rdx[::-1])[::-1][1:], [1]]).astype(np.int64)
        codes[:, g] = rows[:, a:b] @ weights
    return codes


def _candidates(support: np.ndarray) -> np.ndarray:
    lo = np.floor(support.min(axis=0) / 2).astype(int)
    hi = np.floor(support.max(axis=0) / 2).astype(int)
    dmin = int(np.ceil(support.sum(axis=1).min() / 2))
    dmax = int(np.floor(support.sum(axis=1).max() / 2))
    ranges = [range(a, b + 1) for a, b in zip(lo, hi, strict=True)]
    cands = np.array(list(itertools.product(*ranges)), dtype=np.int64).reshape(-1, support.shape[1])
    deg = cands.sum(axis=1)
    return cands[(deg >= dmin) & (deg <= dmax)]


def _in_hull(points: np.ndarray, queries: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Which ``queries`` lie in the convex hull of ``points`` (both integer arrays)."""
    from scipy.spatial import ConvexHull, QhullError

    base = points[0].astype(float)
    P = points.astype(float) - base
    Qs = queries.astype(float) - base
    # work in the affine hull of the points
    _, s, vt = np.linalg.svd(P, full_matrices=False)
    rank = int(np.sum(s > 1e-9 * max(1.0, s[0] if s.size else 1.0)))
    if rank == 0:
        return np.all(np.abs(Qs) < tol, axis=1)
    V = vt[:rank]
    in_span = np.linalg.norm(Qs - (Qs @ V.T) @ V, axis=1) < 1e-7
    Pp, Qp = P @ V.T, Qs @ V.T
    if rank == 1:
        lo, hi = Pp.min(), Pp.max()
        return in_span & (Qp[:, 0] >= lo - tol) & (Qp[:, 0] <= hi + tol)
    try:
        hull = ConvexHull(Pp)
    except QhullError:  # pragma: no cover - degenerate after projection
        return in_span
    eq = hull.equations  # a·x + b ≤ 0 inside
    scale = np.linalg.norm(eq[:, :-1], axis=1)
    ok = (Qp @ eq[:, :-1].T + eq[:, -1]) <= tol * np.maximum(scale, 1.0)
    return in_span & np.all(ok, axis=1)


def half_newton_basis(support: Sequence[Sequence[int]]) -> list[tuple[int, ...]]:
    """Monomials ``β`` with ``2β`` in the Newton polytope of ``support`` (cached; see below).

    Parameters
    ----------
    support : sequence[sequence[int]]
        The exponent tuples of a polynomial's monomials.

    Returns
    -------
    list[tuple[int, ...]]
        The Gram basis monomials β, sorted.
    """
    key = tuple(sorted({tuple(int(e) for e in m) for m in support}))
    return list(_half_newton_cached(key))


@functools.lru_cache(maxsize=4096)
def _half_newton_cached(support: tuple[tuple[int, ...], ...]) -> tuple[tuple[int, ...], ...]:
    return tuple(_half_newton(support))


def _half_newton(support: Sequence[Sequence[int]]) -> list[tuple[int, ...]]:
    """Monomials ``β`` with ``2β`` in the Newton polytope of ``support``.

    Parameters
    ----------
    support : sequence of exponent tuples
        Monomials with non-zero coefficient in the polynomial to be written as SOS.

    Returns
    -------
    list of tuple
        Sorted by degree, then lexicographically. Empty for an empty support.
    """
    if len(support) == 0:
        return []
    S = np.unique(np.asarray(support, dtype=np.int64), axis=0)
    cands = _candidates(S)
    if cands.size == 0:
        return []
    keep = _in_hull(S, 2 * cands)
    basis = [tuple(int(v) for v in c) for c in cands[keep]]
    return sorted(basis, key=lambda m: (sum(m), m))


def _gf2_nullspace(rows: np.ndarray) -> np.ndarray:
    """Basis (as rows) of {s ∈ GF(2)^n : rows @ s = 0 mod 2}."""
    A = unique_rows(np.asarray(rows) % 2)[0].astype(np.uint8)  # parity rows, deduplicated
    m, n = A.shape
    pivots = []
    r = 0
    for c in range(n):
        piv = next((i for i in range(r, m) if A[i, c]), None)
        if piv is None:
            continue
        A[[r, piv]] = A[[piv, r]]
        hit = A[:, c].astype(bool)
        hit[r] = False
        A[hit] ^= A[r]
        pivots.append(c)
        r += 1
        if r == m:
            break
    free = [c for c in range(n) if c not in pivots]
    basis = []
    for f in free:
        s = np.zeros(n, dtype=np.uint8)
        s[f] = 1
        for i, c in enumerate(pivots):
            if A[i, f]:
                s[c] = 1
        basis.append(s)
    return np.array(basis, dtype=np.uint8).reshape(-1, n)


def sign_symmetry_blocks(points: np.ndarray, basis: np.ndarray) -> list[np.ndarray]:
    """Split a Gram basis into blocks by the sign symmetries of a support.

    Parameters
    ----------
    points : ndarray (K, n)
        Exponents of the polynomial's support (for a matrix constraint, in the
        joint (y, x) variables).
    basis : ndarray (N, n)
        Gram basis exponents in the same variables.

    Returns
    -------
    list of ndarray
        Index arrays into ``basis``, one per block. Entries ``Q_ab`` between
        blocks can be set to zero without loss: their products have a parity
        pattern that no monomial of the support has.
    """
    if basis.shape[0] == 0:
        return []
    sym = _gf2_nullspace(np.asarray(points, dtype=np.int64))
    if sym.shape[0] == 0:
        return [np.arange(basis.shape[0])]
    signature = (np.asarray(basis, dtype=np.int64) @ sym.T.astype(np.int64)) % 2
    _, labels = unique_rows(signature)
    return [np.flatnonzero(labels == k) for k in range(labels.max() + 1)]
