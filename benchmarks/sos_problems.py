"""The SOS benchmark problems, built with this engine (peers build their own copies).

* ``dense_bound``: global lower bound of a 4-variable degree-16 polynomial whose
  support is the full box [0, 4]^4 (Gram 81×81, no sign symmetry), with a
  known minimum: p = z(x)ᵀ A z(x) + 1.5, A ⪰ 0, A z(x*) = 0.
* ``matrix_sos``: a 6×6 polynomial matrix in 2 variables, degree 4, known PSD.
* ``step1``: shaped like Step I of the AGV design: a common constant P (12×12)
  and per rule a degree-1 polynomial gain N_j(x) (2×12) in 2 variables with
  ``−sym(A_j(x)P + B N_j(x)) − εI + |x|² I`` matrix-SOS for l rules (the
  ``|x|² I`` term stands for the state-dependent weights of the real condition
  and gives every row the basis {1, x1, x2}). The x-dependence of A_j is matched
  (in the range of B), so a feasible point exists by construction.
"""

from __future__ import annotations

import itertools

import numpy as np

from toolbox.sos import AffinePoly, SOSProgram

__all__ = [
    "agv_step1_data",
    "build_agv_step1",
    "build_dense_bound",
    "build_matrix_sos",
    "build_matrix_sos_feasibility",
    "build_step1",
    "dense_bound_data",
    "matrix_sos_data",
    "step1_data",
]


def dense_bound_data(seed: int = 0):
    """Coefficients ``{exponent: value}`` and the known minimum of the dense bound problem."""
    rng = np.random.default_rng(seed)
    basis = list(itertools.product(range(3), repeat=4))
    xs = np.array([0.3, -0.5, 0.7, 0.2])
    z = np.array([np.prod(xs ** np.array(b)) for b in basis])
    B = rng.standard_normal((80, 81))
    B -= np.outer(B @ z, z) / (z @ z)
    A = B.T @ B / 81
    coef: dict[tuple[int, ...], float] = {}
    for i, bi in enumerate(basis):
        for j, bj in enumerate(basis):
            k = tuple(u + v for u, v in zip(bi, bj, strict=True))
            coef[k] = coef.get(k, 0.0) + A[i, j]
    coef[(0, 0, 0, 0)] += 1.5
    return coef, 1.5, float(z @ z)


def build_dense_bound(coef, margin: float = 1e-7):
    prog = SOSProgram(["x1", "x2", "x3", "x4"])
    p = AffinePoly.from_coefficients(coef, 4)
    g = prog.new_scalar("g")
    prog.add_sos(p - g, margin=margin)
    prog.maximize(g)
    return prog, g


def matrix_sos_data(seed: int = 1):
    """M(x) = F(x)ᵀF(x) + 0.1 (1 + x1² + x2²)² I, F a random 6×6 matrix of degree-2 polynomials.

    The second term has a positive definite Gram matrix, so M is strictly inside the
    matrix-SOS cone and a certificate can be verified.
    """
    rng = np.random.default_rng(seed)
    monos = [m for d in range(3) for m in itertools.combinations_with_replacement(range(2), d)]
    exps = []
    for m in monos:
        e = [0, 0]
        for v in m:
            e[v] += 1
        exps.append(tuple(e))
    F = {e: rng.standard_normal((6, 6)) / 3 for e in exps}
    M: dict[tuple[int, ...], np.ndarray] = {}
    for ea, Fa in F.items():
        for eb, Fb in F.items():
            k = (ea[0] + eb[0], ea[1] + eb[1])
            M[k] = M.get(k, np.zeros((6, 6))) + Fa.T @ Fb
    for e, c in {(0, 0): 1, (2, 0): 2, (0, 2): 2, (4, 0): 1, (2, 2): 2, (0, 4): 1}.items():
        M[e] = M.get(e, np.zeros((6, 6))) + 0.1 * c * np.eye(6)
    return M


def build_matrix_sos(M):
    prog = SOSProgram(["x1", "x2"])
    expr = AffinePoly.from_matrix_coefficients(M, 2)
    t = prog.new_scalar("t")
    prog.add_matrix_sos(expr - t * AffinePoly.identity(6, 2))
    prog.maximize(t)
    return prog, t


def build_matrix_sos_feasibility(M):
    """Feasibility: M(x) is matrix-SOS (it is: FᵀF + 0.1 I)."""
    prog = SOSProgram(["x1", "x2"])
    con = prog.add_matrix_sos(AffinePoly.from_matrix_coefficients(M, 2))
    return prog, con


def step1_data(rules: int, n: int = 12, m: int = 2, seed: int = 2):
    """Vertex data (A0_j, A1_j, A2_j, B) with matched x-dependence, so the problem is feasible."""
    rng = np.random.default_rng(seed)
    A0 = rng.standard_normal((n, n)) / np.sqrt(n) - 0.5 * np.eye(n)
    B = rng.standard_normal((n, m))
    out = []
    for _ in range(rules):
        Aj = A0 + 0.1 * rng.standard_normal((n, n)) / np.sqrt(n)
        A1 = B @ rng.standard_normal((m, n)) * 0.3
        A2 = B @ rng.standard_normal((m, n)) * 0.3
        out.append((Aj, A1, A2))
    return out, B


def build_step1(vertices, B, eps: float = 1e-3):
    n, m = B.shape
    prog = SOSProgram(["x1", "x2"])
    x1, x2 = prog.x
    P = prog.new_symmetric(n, "P")
    prog.add_psd(P - eps * AffinePoly.identity(n, 2), name="P>0")
    Bc = AffinePoly.constant(B, 2)
    weight = x1**2 + x2**2 - eps
    for j, (A0, A1, A2) in enumerate(vertices):
        A = (
            AffinePoly.constant(A0, 2)
            + x1 * AffinePoly.constant(A1, 2)
            + x2 * AffinePoly.constant(A2, 2)
        )
        N = prog.new_poly(degree=1, shape=(m, n), name=f"N{j}")
        M = -((A @ P + Bc @ N).sym()) + weight * AffinePoly.identity(n, 2)
        prog.add_matrix_sos(M, name=f"rule{j}")
    return prog, P


def agv_step1_data(
    mode: str = "sector",
    reduction: str = "box",
    leak: float = 0.95,
    prefer: dict | None = None,
    nominal_input: bool = True,
):
    """Augmented AGV vertex matrices (8) as polynomials in (Vy, Vθ), with leaky fault models.

    Returns a list of (Ā_i, B̄_i) numeric polynomial matrices over the two
    polynomial variables, from the toolbox's own fuzzy model of eq. (36).
    With ``nominal_input`` the input matrix is taken at Vy = Vθ = 0: its
    (l_f Vθ + Vy)/Vx entry times a polynomial gain gives a product of two
    linear forms on the diagonal, which no positive definite Gram matrix can
    carry (the synthesis issue handles that term; the benchmark keeps the shape).
    """
    from toolbox.augmented.faults import FaultModelSpec, augment
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
    from toolbox.models import agv

    fm = polynomial_fuzzy_model(agv(), mode=mode, reduction=reduction, prefer=prefer)
    spec = FaultModelSpec(
        alpha=tuple(leak * a for a in (0.8, 0.16, 0.04)),
        beta=tuple(leak * b for b in (0.7, 0.2, 0.1)),
    )
    Aa, As = spec.actuator_matrix(1), spec.sensor_matrix(1)
    keep = [fm.system.state_index("Vy"), fm.system.state_index("Vtheta")]
    out = []
    for i in range(fm.n_rules):
        mats = {k: fm.matrices[k][i] for k in ("A", "B", "G", "C", "S")}
        if nominal_input:
            from toolbox.sos.polymatrix import PolyMatrix

            mats["B"] = PolyMatrix.constant(mats["B"](fm.system.nominal), fm.system.n_states)
        monos = sorted({tuple(e) for k in ("A", "B") for e in mats[k].exponents})
        A_terms, B_terms = {}, {}
        for e in monos:

            def coeff(pm, e=e):
                hit = [c for ex, c in zip(pm.exponents, pm.coeffs, strict=True) if tuple(ex) == e]
                return hit[0] if hit else np.zeros(pm.shape)

            const = sum(e) == 0
            Ab, Bb, _ = augment(
                coeff(mats["A"]),
                coeff(mats["B"]),
                mats["G"].coeffs[0] if const else np.zeros(mats["G"].shape),
                mats["C"].coeffs[0],
                mats["S"].coeffs[0],
                Aa if const else 0 * Aa,
                As if const else 0 * As,
            )
            key = tuple(e[k] for k in keep)
            A_terms[key], B_terms[key] = Ab, Bb
        out.append((A_terms, B_terms))
    return out


def build_agv_step1(vertices, eps: float = 1e-3):
    """``P ⪰ εI`` and ``−sym(Ā_i(x)P + B̄_i(x)N_i(x)) − εI`` matrix-SOS per rule (N_i of degree 1)."""
    n = next(iter(vertices[0][0].values())).shape[0]
    m = next(iter(vertices[0][1].values())).shape[1]
    prog = SOSProgram(["Vy", "Vtheta"])
    P = prog.new_symmetric(n, "P")
    prog.add_psd(P - eps * AffinePoly.identity(n, 2), name="P>0")
    for j, (A_terms, B_terms) in enumerate(vertices):
        A = AffinePoly.from_matrix_coefficients(A_terms, 2)
        B = AffinePoly.from_matrix_coefficients(B_terms, 2)
        N = prog.new_poly(degree=1, shape=(m, n), name=f"N{j}")
        M = -((A @ P + B @ N).sym()) - eps * AffinePoly.identity(n, 2)
        prog.add_matrix_sos(M, name=f"rule{j}")
    return prog, P
