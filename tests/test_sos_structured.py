"""SOS problems shaped like the synthesis: AGV vertex models, scaling, fallbacks."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import sos_problems as pb

from toolbox.sos import AffinePoly, SOSProgram


def test_agv_step1_shape_is_certified():
    vertices = pb.agv_step1_data(reduction="simplex")
    prog, P = pb.build_agv_step1(vertices)
    assert len(vertices) == 18
    assert prog.size()["largest_gram"] == 12  # bipartite Newton bases: y ⊗ {1} here
    res = prog.solve()
    assert res.certified, res.summary()
    Pv = res.value(P)
    assert np.linalg.eigvalsh(Pv)[0] >= 1e-3 - 1e-9


def test_agv_step1_with_polynomial_x_row_is_infeasible_and_says_so():
    # factoring −Vy sin θ through θ leaves Vy in the X row, which no input reaches
    vertices = pb.agv_step1_data(reduction="simplex", prefer={"A": {"X": "theta"}})
    prog, _ = pb.build_agv_step1(vertices)
    res = prog.solve()
    assert res.status == "infeasible" and res.infeasibility["holds"], res.summary()
    assert not res.certified


def test_dense_step1_two_rules_certified_by_both_backends():
    v, B = pb.step1_data(2)
    for backend in ("clarabel", "cvxpy-clarabel"):
        prog, _ = pb.build_step1(v, B)
        res = prog.solve(backend=backend)
        assert res.certified, res.summary()


def test_matrix_sos_benchmark_problem_is_certified():
    prog, _ = pb.build_matrix_sos_feasibility(pb.matrix_sos_data())
    res = prog.solve()
    assert res.certified, res.summary()
    assert prog.size()["largest_gram"] == 36


def test_identity_helpers():
    assert AffinePoly.identity(3, 2).numeric()(np.zeros(2)).tolist() == np.eye(3).tolist()


def test_agv_polynomial_input_gives_a_boundary_problem():
    # B̄(x) has (l_f Vθ + Vy)/Vx·c in the V̇x row; times a degree-1 gain this puts a product of
    # two linear forms on the diagonal, so no Gram matrix is positive definite: the solver finds
    # a point, the engine must not certify it, and a margin makes the problem infeasible
    vertices = pb.agv_step1_data(reduction="simplex", nominal_input=False)[:4]
    prog, _ = pb.build_agv_step1(vertices)
    res = prog.solve()
    assert res.status == "optimal" and not res.certified
    strict = SOSProgram(["Vy", "Vtheta"])
    n, m = 12, 2
    P = strict.new_symmetric(n)
    strict.add_psd(P - 1e-3 * AffinePoly.identity(n, 2))
    for A_terms, B_terms in vertices:
        A = AffinePoly.from_matrix_coefficients(A_terms, 2)
        B = AffinePoly.from_matrix_coefficients(B_terms, 2)
        N = strict.new_poly(degree=1, shape=(m, n))
        strict.add_matrix_sos(
            -((A @ P + B @ N).sym()) - 1e-3 * AffinePoly.identity(n, 2), margin=1e-4
        )
    res = strict.solve()
    assert res.status == "infeasible" and res.infeasibility["holds"], res.summary()
