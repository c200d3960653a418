"""Plain cvxpy Gram-matrix formulations of the benchmark problems (the "cvxpy route").

Written the way a user writes SOS by hand in cvxpy: a PSD Gram variable per
constraint, one equality per monomial coefficient, solved by Clarabel through
cvxpy's canonicalisation.
"""

from __future__ import annotations

import itertools
import time

import cvxpy as cp
import numpy as np

__all__ = [
    "agv_step1_cvxpy",
    "agv_step1_poly_cvxpy",
    "dense_bound_cvxpy",
    "matrix_sos_cvxpy",
    "step1_cvxpy",
]


def _basis_products(basis):
    prods: dict[tuple[int, ...], list[tuple[int, int]]] = {}
    for a, ba in enumerate(basis):
        for b, bb in enumerate(basis):
            prods.setdefault(tuple(u + v for u, v in zip(ba, bb, strict=True)), []).append((a, b))
    return prods


def dense_bound_cvxpy(coef: dict, margin: float = 1e-7):
    """max g s.t. p − g = zᵀQz, Q ⪰ margin·I, z = all monomials with exponents ≤ 2."""
    t0 = time.perf_counter()
    basis = list(itertools.product(range(3), repeat=4))
    Q = cp.Variable((81, 81), symmetric=True)
    g = cp.Variable()
    cons = [Q >> margin * np.eye(81)]
    for alpha, pairs in _basis_products(basis).items():
        lhs = cp.sum([Q[a, b] for a, b in pairs])
        rhs = coef.get(alpha, 0.0) - (g if alpha == (0, 0, 0, 0) else 0.0)
        cons.append(lhs == rhs)
    prob = cp.Problem(cp.Maximize(g), cons)
    build = time.perf_counter() - t0
    prob.solve(solver=cp.CLARABEL)
    return prob, g, build


def matrix_sos_cvxpy(M: dict):
    """yᵀMy SOS with basis y ⊗ {1, x1, x2, x1², x1x2, x2²} (as dense as a user would write it)."""
    t0 = time.perf_counter()
    mono = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]
    r = 6
    Q = cp.Variable((r * len(mono), r * len(mono)), symmetric=True)
    cons = [Q >> 0]
    prods = _basis_products(mono)
    for alpha in set(prods) | set(M):
        lhs = sum(Q[a * r : (a + 1) * r, b * r : (b + 1) * r] for a, b in prods.get(alpha, []))
        cons.append(lhs == M.get(alpha, np.zeros((r, r))))
    prob = cp.Problem(cp.Minimize(0), cons)
    build = time.perf_counter() - t0
    prob.solve(solver=cp.CLARABEL)
    return prob, build


def step1_cvxpy(vertices, B, eps: float = 1e-3):
    """The Step-I-shaped problem: P, N_j(x) = N0 + x1 N1 + x2 N2, Gram over y ⊗ {1, x1, x2}."""
    t0 = time.perf_counter()
    n, m = B.shape
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> eps * np.eye(n)]
    for A0, A1, A2 in vertices:
        N = [cp.Variable((m, n)) for _ in range(3)]
        Q = cp.Variable((3 * n, 3 * n), symmetric=True)
        cons.append(Q >> 0)
        blk = {
            (a, b): Q[a * n : (a + 1) * n, b * n : (b + 1) * n] for a in range(3) for b in range(3)
        }

        def sym(X):
            return X + X.T

        # coefficients of M(x) = −sym(A(x)P + B N(x)) + (x1² + x2² − eps) I
        coeffs = {
            (0, 0): -sym(A0 @ P + B @ N[0]) - eps * np.eye(n),
            (1, 0): -sym(A1 @ P + B @ N[1]),
            (0, 1): -sym(A2 @ P + B @ N[2]),
            (2, 0): np.eye(n),
            (0, 2): np.eye(n),
            (1, 1): np.zeros((n, n)),
        }
        gram = {
            (0, 0): blk[0, 0],
            (1, 0): blk[0, 1] + blk[1, 0],
            (0, 1): blk[0, 2] + blk[2, 0],
            (2, 0): blk[1, 1],
            (0, 2): blk[2, 2],
            (1, 1): blk[1, 2] + blk[2, 1],
        }
        cons += [gram[k] == coeffs[k] for k in coeffs]
    prob = cp.Problem(cp.Minimize(0), cons)
    build = time.perf_counter() - t0
    prob.solve(solver=cp.CLARABEL)
    return prob, P, build


def _closed_loop_coefficients(A_terms, B_terms, P, N):
    """Coefficients of Ā(x)P + B̄(x)N(x) per monomial, as cvxpy expressions."""
    coeff: dict[tuple[int, int], object] = {}
    for e, A in A_terms.items():
        coeff[e] = coeff.get(e, 0) + A @ P
    for eb, Bm in B_terms.items():
        for en, Nm in N.items():
            e = (eb[0] + en[0], eb[1] + en[1])
            coeff[e] = coeff.get(e, 0) + Bm @ Nm
    return coeff


def agv_step1_cvxpy(vertices, eps: float = 1e-3):
    """The AGV Step-I-shaped problem: degree-1 polynomial matrices, so the Gram basis is y ⊗ {1}.

    M_j(x) = −sym(Ā_j(x)P + B̄_j N_j(x)) − εI has degree 1; its constant coefficient must
    equal the Gram matrix and its degree-1 coefficients must vanish.
    """
    t0 = time.perf_counter()
    n = next(iter(vertices[0][0].values())).shape[0]
    m = next(iter(vertices[0][1].values())).shape[1]
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> eps * np.eye(n)]
    monos = [(0, 0), (1, 0), (0, 1)]
    for A_terms, B_terms in vertices:
        N = {e: cp.Variable((m, n)) for e in monos}
        Q = cp.Variable((n, n), symmetric=True)
        cons.append(Q >> 0)
        coeff = _closed_loop_coefficients(A_terms, B_terms, P, N)
        for e, c in coeff.items():
            sym = -(c + c.T)
            if e == (0, 0):
                cons.append(sym - eps * np.eye(n) == Q)
            else:
                cons.append(sym == 0)
    prob = cp.Problem(cp.Minimize(0), cons)
    build = time.perf_counter() - t0
    prob.solve(solver=cp.CLARABEL)
    return prob, P, build


def agv_step1_poly_cvxpy(vertices, eps: float = 1e-3):
    """The AGV Step-I shape with B̄(x) of degree 1: M_j has degree 2, uniform basis y ⊗ {1, Vy, Vθ}."""
    t0 = time.perf_counter()
    n = next(iter(vertices[0][0].values())).shape[0]
    m = next(iter(vertices[0][1].values())).shape[1]
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> eps * np.eye(n)]
    basis = [(0, 0), (1, 0), (0, 1)]
    for A_terms, B_terms in vertices:
        N = {e: cp.Variable((m, n)) for e in basis}
        Q = cp.Variable((3 * n, 3 * n), symmetric=True)
        cons.append(Q >> 0)
        coeff = _closed_loop_coefficients(A_terms, B_terms, P, N)
        gram: dict[tuple[int, int], object] = {}
        for a, ea in enumerate(basis):
            for b, eb in enumerate(basis):
                e = (ea[0] + eb[0], ea[1] + eb[1])
                gram[e] = gram.get(e, 0) + Q[a * n : (a + 1) * n, b * n : (b + 1) * n]
        for e in set(coeff) | set(gram):
            c = coeff.get(e)
            lhs = -(c + c.T) if c is not None else np.zeros((n, n))
            if e == (0, 0):
                lhs = lhs - eps * np.eye(n)
            cons.append(gram.get(e, np.zeros((n, n))) == lhs)
    prob = cp.Problem(cp.Minimize(0), cons)
    build = time.perf_counter() - t0
    prob.solve(solver=cp.CLARABEL)
    return prob, P, build
