"""The backend fallback policy of toolbox.sos: verdicts, when a second backend solves, what is kept."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from toolbox.errors import SOSError
from toolbox.sos import Fallback, SOSProgram
from toolbox.sos.fallback import verdict


def _quartic(margin: float = 1e-6) -> SOSProgram:
    """max g with x⁴ − 2x² + 3 − g SOS: g* = 2."""
    prog = SOSProgram(["x"])
    (x,) = prog.x
    g = prog.new_scalar("g")
    prog.add_sos(x**4 - 2 * x**2 + 3 - g, margin=margin)
    prog.maximize(g)
    return prog


def _answer(status="optimal", certified=True, objective=1.0, sense="min"):
    return SimpleNamespace(status=status, certified=certified, objective=objective,
                           prog=SimpleNamespace(sense=sense))  # fmt: skip


@pytest.mark.parametrize(
    "status,certified,expected",
    [("optimal", True, "trusted"), ("inaccurate", True, "inaccurate"),
     ("optimal", False, "uncertified"), ("inaccurate", False, "uncertified"),
     ("infeasible", False, "infeasible"), ("failed", False, "failed"),
     ("unbounded", False, "failed")],
)  # fmt: skip
def test_verdicts(status, certified, expected):
    assert verdict(_answer(status, certified)) == expected


def test_a_failed_first_solve_is_solved_again_without_its_settings():
    prog = _quartic()
    first = prog.solve(max_iter=2)
    assert first.status == "failed" and first.fallback_from is None
    res = prog.solve(max_iter=2, fallback=Fallback("clarabel", when=("failed",)))
    assert res.certified and res.objective == pytest.approx(2.0, abs=1e-5)
    assert res.fallback_from == "clarabel: MaxIterations"


def test_a_trusted_answer_calls_no_fallback():
    prog = _quartic()
    called = []
    res = prog.solve(fallback=Fallback("dsdp", when=("failed", "uncertified"),
                                       program=lambda: called.append(1)))  # fmt: skip
    assert res.backend == "clarabel" and res.fallback_from is None and not called


def test_an_untrusted_fallback_answer_is_not_kept():
    # no margin: the optimum is on the boundary, neither backend's Gram certifies it
    prog = _quartic(margin=0.0)
    res = prog.solve(fallback=Fallback("clarabel", when=("uncertified",), keep="trusted"))
    assert res.status == "optimal" and not res.certified and res.fallback_from is None


def test_another_formulation_solves_again_and_the_label_names_the_first():
    built = []

    def other():
        built.append(_quartic())
        return built[-1]

    res = _quartic().solve(max_iter=2, fallback=Fallback(
        "dsdp", when=("failed",), keep="always", program=other,
        label=lambda r: f"first {r.status}"))  # fmt: skip
    assert res.prog is built[0] and res.backend == "dsdp" and res.fallback_from == "first failed"


@pytest.mark.parametrize(
    "first,second,sense,kept",
    [(1.0, 0.5, "min", True), (1.0, 1.5, "min", False),
     (1.0, 1.5, "max", True), (1.0, 0.5, "max", False)],
)  # fmt: skip
def test_better_is_in_the_programs_sense(first, second, sense, kept):
    fb = Fallback("clarabel", when=("inaccurate",), keep="better")
    a = _answer("inaccurate", objective=first, sense=sense)
    assert fb.kept(a, _answer(objective=second, sense=sense)) is kept
    # an untrusted first answer is always replaced by a trusted one, never by an untrusted one
    assert fb.kept(_answer(certified=False, objective=first), _answer(objective=second + 10))
    assert not fb.kept(a, _answer(certified=False, objective=first - 10))


def test_keep_may_be_the_callers_judgement():
    seen = []
    fb = Fallback("clarabel", when=("inaccurate",), keep=lambda a, b: seen.append((a, b)) or False)
    a, b = _answer("inaccurate"), _answer()
    assert not fb.kept(a, b) and seen == [(a, b)]


@pytest.mark.parametrize(
    "kwargs,match",
    [({"when": ("broken",)}, "unknown verdict 'broken'"),
     ({"when": ("failed",), "keep": "lowest"}, "unknown keep 'lowest'")],
)  # fmt: skip
def test_a_policy_with_an_unknown_word_is_refused(kwargs, match):
    with pytest.raises(SOSError, match=match):
        Fallback("clarabel", **kwargs)
