"""Constraint generation (toolbox.sos.working_set): a robust LMI over many vertices solved on a
working set gives the whole program's minimum, with its certificate checked on every vertex."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from toolbox.sos import AffinePoly, SOSProgram, WorkingSet
from toolbox.sos.errors import SOSError
from toolbox.sos.working_set import Round, generate


def _robust_program(n_vertices: int = 40, seed: int = 3):
    """min t s.t. AᵢᵀP + PAᵢ ⪯ −I at every vertex, P ⪯ t·I, P ⪰ I: a common Lyapunov matrix
    of a polytope of stable matrices with the smallest largest eigenvalue."""
    rng = np.random.default_rng(seed)
    base = np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.5], [0.0, -0.5, -2.0]])
    prog = SOSProgram(["_"])
    P = prog.new_symmetric(3, "P")
    t = prog.new_scalar("t")
    eye = AffinePoly.identity(3, 1)
    names = []
    for k in range(n_vertices):
        A = AffinePoly.constant(base + 0.25 * rng.standard_normal((3, 3)), 1)
        name = f"vertex {k}"
        prog.add_psd(-(A.T @ P + P @ A) - eye, name=name, margin=1e-6)
        names.append(name)
    prog.add_psd(P - eye, name="P ⪰ I", margin=1e-6)
    prog.add_psd(t * eye - P, name="P ⪯ tI", margin=1e-6)
    prog.minimize(t)
    return prog, t, names


def test_the_working_set_answer_is_the_whole_programs_minimum_certified_on_every_vertex(caplog):
    whole_prog, t_whole, _ = _robust_program()
    whole = whole_prog.solve(backend="dsdp")
    assert whole.status == "optimal" and whole.certified, whole.solver_status
    prog, t, names = _robust_program()
    with caplog.at_level(logging.INFO, logger="toolbox.sos.working_set"):
        res = prog.solve(backend="dsdp", working_set=WorkingSet(frozenset(names)))
    assert res.certified, res.solver_status  # every constraint, not only the working set
    assert len(res.verify().checks) == len(names) + 2
    assert all(c.holds for c in res.verify().checks)
    assert res.value(t) == pytest.approx(whole.value(t_whole), rel=1e-5)
    size = int(res.solver_status.split("working set ")[1].split(" of")[0])
    assert 4 + 2 <= size < len(names) + 2  # it grew from the first round, and not to all
    rounds = [r for r in caplog.records if "working set" in r.getMessage()]
    assert len(rounds) >= 2 and "0 violated" in rounds[-1].getMessage()
    assert " active, " in rounds[-1].getMessage() and ", gap " in rounds[-1].getMessage()


@pytest.mark.parametrize(
    "slacks",
    [
        [0.0, 5e-4, 3.0, 10.0],  # a and b rest on their margins
        [0.0, 5e-4, 0.5, 1e6],  # one large slack elsewhere does not make c active (it did)
        [0.0, 5e-4, 0.5, -2.0],  # a violated condition is not active: d is outside the set
    ],
)
def test_a_round_counts_the_conditions_at_their_margin_as_active(slacks):
    """Active: a slack (smallest eigenvalue less the margin) of at most ACTIVE_TOL, in the
    margin's units. A fraction of the largest slack counted 218 of 219 LMIs active on the AGV's
    loop that runs. The gap is the solver's own."""
    from types import SimpleNamespace

    names = ["a", "b", "c", "d"]
    slacks = np.array(slacks)

    def solve(indices, start):
        return "optimal", "raw", np.zeros(1), 0.5, SimpleNamespace(relative=3e-4)

    _answer, _W, rounds = generate(WorkingSet(frozenset(names), initial=4), names, solve,
                                  lambda d: slacks, lambda d: 1.0, np.zeros(1))  # fmt: skip
    (r,) = rounds
    assert (r.active, r.violated, r.gap, r.worst) == (2, 0, 3e-4, slacks.min())
    assert r.describe(4).startswith("working set 4 of 4 LMIs: objective 1, gap 3.0e-04, 2 active")


def test_the_first_round_holds_every_non_member_and_spreads_the_members():
    ws = WorkingSet(frozenset(f"v{k}" for k in range(10)), initial=3)
    names = ["a", *(f"v{k}" for k in range(10)), "b"]
    assert ws.first(names) == [0, 1, 5, 10, 11]  # a, v0, v4 (4.5 rounds to even), v9, b
    assert WorkingSet(frozenset({"x"}), initial=5).first(["x", "y"]) == [0, 1]


@pytest.mark.parametrize("field", ["initial", "add", "max_rounds"])
def test_a_working_set_refuses_counts_that_are_not_positive(field):
    with pytest.raises(SOSError, match=f"WorkingSet.{field} must be a positive integer"):
        WorkingSet(frozenset({"x"}), **{field: 0})


def test_the_step_doubles_after_a_round_that_repaired_no_more_than_joined():
    """The AGV's rounds (violated 136, 88, 46, ...) keep four a round; the cart-pole's PDC
    pairs (351 violated, then 354 after four joined) double it."""
    ws = WorkingSet(frozenset({"x"}))

    def r(size, violated):
        return Round(size, 0.0, violated, -1.0, 0.1)

    assert ws.step([r(6, 136)], 4) == 4
    assert ws.step([r(6, 136), r(10, 88)], 4) == 4
    assert ws.step([r(74, 351), r(78, 354)], 4) == 8
    assert ws.step([r(10, 8), r(18, 0)], 8) == 16  # fell by 8 with 8 joined: no more
    assert ws.step([r(10, 20), r(18, 11)], 8) == 8


def test_hundreds_of_violated_members_are_reached_in_few_rounds():
    """Every member outside the working set violated (near-copies of one condition): each round
    repairs only those that joined, so the step doubles and 400 members need 8 rounds, not
    100 (four a round)."""
    names = [f"v{k}" for k in range(400)]
    calls = []

    def solve(indices, start):
        calls.append(list(indices))
        return "optimal", "raw", np.zeros(1), 0.1, None

    def slack(d):
        s = np.full(len(names), -1.0)
        s[calls[-1]] = 0.0
        return s

    _answer, W, rounds = generate(WorkingSet(frozenset(names)), names, solve, slack,
                                  lambda d: 0.0, np.zeros(1))  # fmt: skip
    assert len(W) == 400 and rounds[-1].violated == 0
    assert [r.size for r in rounds] == [4, 8, 16, 32, 64, 128, 256, 400]


def test_rounds_that_run_out_end_in_one_solve_of_every_constraint():
    """A working set that never stops growing short of the whole (max_rounds) is not returned as
    an answer: the last round solves every constraint, from the last answer."""
    calls = []
    names = [f"v{k}" for k in range(6)]

    def solve(indices, start):
        calls.append(list(indices))
        return "optimal", "raw", np.zeros(1), 0.1, None

    def slack(d):  # everything outside the first round's set stays violated
        s = np.full(len(names), -1.0)
        s[calls[-1]] = 0.0
        return s

    _answer, W, rounds = generate(WorkingSet(frozenset(names), initial=1, add=1, max_rounds=2),
                                 names, solve, slack, lambda d: 0.0, np.zeros(1))  # fmt: skip
    assert calls[-1] == W == list(range(6)) and len(calls) == 3 and len(rounds) == 3


def test_an_infeasible_working_set_is_the_answer_for_the_whole_program():
    """A relaxation that is infeasible makes the whole program infeasible: no more rounds."""
    prog = SOSProgram(["_"])
    P = prog.new_symmetric(2, "P")
    eye = AffinePoly.identity(2, 1)
    prog.add_psd(P - 2 * eye, name="P ⪰ 2I")
    prog.add_psd(eye - P, name="P ⪯ I")
    res = prog.solve(backend="dsdp", working_set=WorkingSet(frozenset({"P ⪯ I"})))
    assert res.status == "infeasible", res.solver_status


def test_a_working_set_is_for_lmi_programs_only():
    prog = SOSProgram(["x"])
    x = prog.x[0]
    g = prog.new_scalar("g")
    prog.add_sos(x**4 + 1 - g, name="p − γ")
    prog.maximize(g)
    with pytest.raises(SOSError, match="'working_set': it is for LMI programs"):
        prog.solve(backend="dsdp", working_set=WorkingSet(frozenset({"p − γ"})))
