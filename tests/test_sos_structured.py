"""SOS problems shaped like the synthesis: AGV vertex models, scaling, fallbacks."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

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


def test_badly_scaled_data():
    # coefficients spanning 12 orders of magnitude: the row scaling keeps this solvable
    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    g = prog.new_scalar("g")
    p = 1e6 * (x**4 - 2 * x**2 + 3) + 1e-6 * (y**2 + 1) - g
    # the margin must exceed the solver's accuracy at the data's scale (1e-8 × 1e6)
    prog.add_sos(p, margin=1.0)
    prog.maximize(g)
    res = prog.solve()
    assert res.certified, res.summary()
    # min is 2e6 + 1e-6 at x = ±1, y = 0; the margin costs at most 1·‖z(x*)‖² = 3
    assert 2e6 - 3 - 1e-2 <= res.objective <= 2e6 + 1e-2


def test_matrix_sos_benchmark_problem_is_certified():
    prog, _ = pb.build_matrix_sos_feasibility(pb.matrix_sos_data())
    res = prog.solve()
    assert res.certified, res.summary()
    assert prog.size()["largest_gram"] == 36


def test_identity_helpers():
    assert AffinePoly.identity(3, 2).numeric()(np.zeros(2)).tolist() == np.eye(3).tolist()
