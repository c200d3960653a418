# ---------------- common data generation (identical in every snippet file) ----------------
import itertools, time, sys, numpy as np

def gen_problem1(seed=0):
    """p = z^T A z + 1.5, z = 81 monomials with exponents in {0,1,2}^4; min p = 1.5 at x*."""
    rng = np.random.default_rng(seed)
    Z = np.array(list(itertools.product(range(3), repeat=4)))           # 81 x 4 exponents
    xs = np.array([0.3, -0.5, 0.7, 0.2])
    zs = np.prod(xs[None, :] ** Z, axis=1)
    B = rng.standard_normal((80, 81))
    B -= np.outer(B @ zs, zs) / (zs @ zs)
    A = B.T @ B / 81
    coeffs = {}
    for i in range(81):
        for j in range(81):
            e = tuple(int(v) for v in Z[i] + Z[j])
            coeffs[e] = coeffs.get(e, 0.0) + A[i, j]
    coeffs[(0, 0, 0, 0)] += 1.5
    return coeffs            # 625 monomials, each exponent 0..4

def gen_problem2(seed=1):
    """M(x) = F(x)^T F(x) + 0.1 (1 + x1^2 + x2^2)^2 I, F random 6x6 with degree<=2 entries
    (the same data as benchmarks/sos_problems.matrix_sos_data)."""
    rng = np.random.default_rng(seed)
    mons = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]
    Fk = {m: rng.standard_normal((6, 6)) / 3 for m in mons}
    M = {}
    for a in mons:
        for b in mons:
            e = (a[0] + b[0], a[1] + b[1])
            M[e] = M.get(e, np.zeros((6, 6))) + Fk[a].T @ Fk[b]
    for e, c in {(0, 0): 1, (2, 0): 2, (0, 2): 2, (4, 0): 1, (2, 2): 2, (0, 4): 1}.items():
        M[e] = M.get(e, np.zeros((6, 6))) + 0.1 * c * np.eye(6)
    return M                 # 15 monomials, 6x6 numpy arrays (symmetric)

def gen_problem3(L=4, n=12, m=2):
    rng = np.random.default_rng(2)
    A0 = rng.standard_normal((n, n)) / np.sqrt(n) - 0.5 * np.eye(n)
    B = rng.standard_normal((n, m))
    rules = []
    for _ in range(L):
        Aj = A0 + 0.1 * rng.standard_normal((n, n)) / np.sqrt(n)
        A1 = B @ rng.standard_normal((m, n)) * 0.3
        A2 = B @ rng.standard_normal((m, n)) * 0.3
        rules.append((Aj, A1, A2))
    return rules, B
# ------------------------------------------------------------------------------------------

def check_problem3(rules, B, Pv, Nv, samples=200, seed=7):
    """Independent a-posteriori check of a Problem-3 solution.  Nv[j] = (N0, N1, N2) numeric.
    Returns (min eig(P) - 1e-3, min over random x in [-3,3]^2 of min eig M_j(x)); both should be >= ~0."""
    rng = np.random.default_rng(seed); n = Pv.shape[0]; worst = np.inf
    for (A0, A1, A2), (N0, N1, N2) in zip(rules, Nv):
        for _ in range(samples):
            x = rng.uniform(-3, 3, 2)
            T = (A0 + x[0] * A1 + x[1] * A2) @ Pv + B @ (N0 + x[0] * N1 + x[1] * N2)
            Mj = -(T + T.T) + (x @ x - 1e-3) * np.eye(n)
            worst = min(worst, np.linalg.eigvalsh(Mj).min())
    return float(np.linalg.eigvalsh(Pv).min() - 1e-3), float(worst)
