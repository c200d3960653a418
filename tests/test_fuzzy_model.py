"""Automatic polynomial fuzzy modelling, eqs. (2)-(3): exactness, memberships, options, errors."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox import FactorizationError, FuzzyModelError, StochasticSystem, UnboundedAtomError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model

TOL = 1e-9  # the exactness target; observed errors are ~1e-15 (rounding only)


def _assert_exact(fm, n=10_000):
    rep = fm.exactness(n_samples=n, seed=7)
    for term in ("drift", "output", "diffusion", "jump"):
        assert rep[term]["max_relative_error"] <= TOL, (term, rep[term])
    return rep


def test_agv_sector_box_is_exact(agv_box):
    assert agv_box.n_rules == 32  # cos θ, sin θ, sin θ/θ, 1/Vx, Vx: 2^5
    labels = sorted(g.labels[0] for g in agv_box.groups)
    assert labels == ["(sin(theta))/theta", "1/Vx", "Vx", "cos(theta)", "sin(theta)"]
    _assert_exact(agv_box)


def test_agv_simplex_is_exact_with_fewer_rules(agv_simplex):
    # sin θ alone (2), a triangle for (cos θ, sin θ/θ) (3), a triangle for (1/Vx, Vx) (3)
    assert agv_simplex.n_rules == 18
    _assert_exact(agv_simplex)
    assert all(g.spread() < 1.01 for g in agv_simplex.groups)
    assert sorted(len(g.labels) for g in agv_simplex.groups) == [1, 2, 2]


def test_simplex_spread_limit_trades_rules_for_spread(agv_system):
    loose = polynomial_fuzzy_model(agv_system, reduction="simplex", simplex_spread_limit=10.0)
    assert loose.n_rules == 12  # one simplex for all three θ atoms: 4 vertices
    assert max(g.spread() for g in loose.groups) > 2.0
    _assert_exact(loose, n=2000)


def test_other_plant_is_exact(other_system):
    for reduction in ("box", "simplex"):
        fm = polynomial_fuzzy_model(other_system, reduction=reduction)
        _assert_exact(fm)
    kinds = {a.kind for a in fm.table.atoms}
    assert {"divided", "inverse", "state"} <= kinds


def test_memberships_are_convex_weights(agv_simplex, agv_box):
    rng = np.random.default_rng(3)
    xs = rng.uniform(
        [-50, -50, -2, 0, -5, -3], [50, 50, 2, 40, 5, 3], size=(5000, 6)
    )  # also outside the region
    for fm in (agv_simplex, agv_box):
        h = fm.membership(xs)
        assert h.shape == (5000, fm.n_rules)
        assert h.min() >= -1e-12
        np.testing.assert_allclose(h.sum(axis=1), 1.0, atol=1e-12)


def test_membership_sx_matches_numeric(agv_simplex):
    x = agv_simplex.system.x
    fn = ca.Function("h", [x], [agv_simplex.membership_sx(x)])
    pt = np.array([1.0, 2.0, 0.3, 12.0, 0.5, 0.1])
    np.testing.assert_allclose(
        np.asarray(fn(pt)).ravel(), agv_simplex.membership(pt[None])[0], rtol=1e-14
    )


def test_default_factorisation_matches_jacobian_at_nominal(agv_simplex):
    sysm = agv_simplex.system
    x0 = sysm.nominal
    A0 = agv_simplex.blend("A", x0[None])[0]
    J = np.asarray(ca.Function("J", [sysm.x], [ca.jacobian(sysm.f, sysm.x)])(x0))
    np.testing.assert_allclose(A0, J, atol=1e-12)
    # Vx sin θ is factored through θ, keeping the steering coupling θ → Y
    y_row = next(c for c in agv_simplex.choices["A"] if c.term == "(Vx*sin(theta))")
    assert sysm.state_names[y_row.column] == "theta"
    # −Vy sin θ goes through Vy: the X row then has no polynomial term in Vy, which
    # no input could compensate in the SOS conditions
    x_row = next(c for c in agv_simplex.choices["A"] if c.term == "(-(Vy*sin(theta)))")
    assert sysm.state_names[x_row.column] == "Vy" and x_row.reason == "degree"
    assert agv_simplex.matrices["A"][0].variables() == (5,)  # only Vθ (from Vy·Vθ) remains in A


def test_user_can_override_the_factorisation(agv_system):
    fm = polynomial_fuzzy_model(agv_system, reduction="box", prefer={"A": {"Y": "Vx"}})
    y_row = next(c for c in fm.choices["A"] if c.term == "(Vx*sin(theta))")
    assert agv_system.state_names[y_row.column] == "Vx" and y_row.reason == "prefer"
    _assert_exact(fm, n=2000)


def test_explicit_matrix_override_is_checked(agv_system):
    x = agv_system.x
    good = ca.jacobian(agv_system.f, x)  # not a valid A(x) for the nonlinear rows
    with pytest.raises(FactorizationError, match="does not reproduce"):
        polynomial_fuzzy_model(agv_system, overrides={"A": good})
    with pytest.raises(FactorizationError, match="shape"):
        polynomial_fuzzy_model(agv_system, overrides={"A": ca.SX.zeros(2, 2)})


def test_operating_point_mode_reports_the_papers_error(agv_points):
    assert agv_points.n_rules == 4
    sysm = agv_points.system
    x = np.array([[0.0, 0.0, 0.0, 15.0, 0.0, 0.0]])
    true = sysm.evaluate("f", x)[0, 0, 0]
    approx = agv_points.drift(x, np.zeros((1, 2)), np.zeros((1, 1)))[0, 0]
    # interpolating cos(±π/4) at θ = 0: the 30 % error in dX/dt
    assert abs(approx - true) / true == pytest.approx(1 - math.cos(math.pi / 4), rel=1e-9)
    rep = agv_points.exactness(n_samples=2000)
    assert rep["drift"]["max_relative_error"] > 0.2


def _with_region(**region):
    x1, x2, u = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("u")
    return StochasticSystem(
        states=ca.vertcat(x1, x2),
        inputs=u,
        drift=ca.vertcat(x2, -x2 / x1 + u * ca.sin(x2)),
        diffusion=ca.vertcat(0, 0),
        jump=ca.vertcat(0, 0),
        output=x1,
        jump_intensity=0.0,
        region=region,
        nominal={"x1": 1.0},
    )


def test_unbounded_atom_names_it_and_the_range():
    with pytest.raises(UnboundedAtomError, match=r"1/x1.*x1 ∈ \[-1, 2\]"):
        polynomial_fuzzy_model(_with_region(x1=(-1.0, 2.0), x2=(-1.0, 1.0)))


def test_atom_on_unbounded_state_names_the_state():
    with pytest.raises(UnboundedAtomError, match="'x2', which has no bounds"):
        polynomial_fuzzy_model(_with_region(x1=(0.5, 2.0)))


def test_term_not_vanishing_at_origin():
    x1, u = ca.SX.sym("x1"), ca.SX.sym("u")
    s = StochasticSystem(
        states=x1,
        inputs=u,
        drift=ca.cos(x1) + u,
        diffusion=0,
        jump=0,
        output=x1,
        jump_intensity=0.0,
        region={"x1": (-1, 1)},
    )
    with pytest.raises(
        FactorizationError, match=r"= 1 at x = 0 \(from the term cos\(x1\)\).*equilibrium"
    ):
        polynomial_fuzzy_model(s)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"mode": "tsk"}, "mode must be"),
        ({"reduction": "tiny"}, "reduction must be"),
        ({"overrides": {"Q": ca.SX(1)}}, "unknown matrices"),
        ({"prefer": {"B": {"Y": "Vx"}}}, "not a factored matrix"),
        ({"operating_points": {"Vx": [10, 20]}}, "only used with mode"),
    ],
)
def test_bad_options(agv_system, kw, match):
    with pytest.raises(FuzzyModelError, match=match):
        polynomial_fuzzy_model(agv_system, **kw)


def test_repr_is_one_line_with_mode_rules_and_premises(agv_system):
    """A new user's first look at the model (it used to dump every internal array)."""
    text = repr(polynomial_fuzzy_model(agv_system, reduction="simplex"))
    assert text.startswith("FuzzyModel('agv', sector, simplex: 18 rules, premises ")
    assert "\n" not in text and len(text) < 200


def _cart_pole() -> StochasticSystem:
    """The new user's cart-pole of the benchmarks (M = 1, m = 0.1, l = 0.5): products of atoms
    of φ."""
    from toolbox.model.loading import load_system

    root = Path(__file__).resolve().parents[1]
    return load_system(str(root / "benchmarks" / "cartpole.py:make_system"))


def test_the_default_reduction_takes_the_fewer_rules(agv_system):
    """Simplex usually needs fewer rules (the AGV: 18 against 32), but products of atoms of one
    state that the spread limit splits into groups of their own can need more (the cart-pole:
    128 against the box's 32). "auto", the default, takes the fewer, simplex on a tie."""
    counts = {
        r: polynomial_fuzzy_model(_cart_pole(), reduction=r).n_rules for r in ("simplex", "box")
    }
    assert counts == {"simplex": 128, "box": 32}
    auto = polynomial_fuzzy_model(_cart_pole())
    assert (auto.reduction, auto.n_rules) == ("box", 32)
    assert auto.exactness()["drift"]["max_relative_error"] < 1e-12
    agv = polynomial_fuzzy_model(agv_system, reduction="auto")
    assert (agv.reduction, agv.n_rules) == ("simplex", 18)
    with pytest.raises(FuzzyModelError, match="reduction must be one of auto, simplex, box"):
        polynomial_fuzzy_model(agv_system, reduction="cube")


def test_automatic_gains_are_pdc_unless_its_vertex_conditions_are_too_many():
    """gains 'auto': PDC on the pendulum (2 rules: 4 conditions with the observer at x̂), common
    gains on the cart-pole (32 rules: PDC would need 1024, which ran out of 24 GB); the record
    says why. Gains the parameters name are kept."""
    from conftest import small_pendulum

    from toolbox.progress import progress_to
    from toolbox.synthesis.parameters import GAIN_CONDITIONS_LIMIT, DesignParameters
    from toolbox.synthesis.resolve import resolve_gain_scheduling

    log: list[str] = []
    cart = polynomial_fuzzy_model(_cart_pole())
    with progress_to(log.append):
        params, record = resolve_gain_scheduling(cart, DesignParameters())
    assert params.gain_scheduling == "common" and record["used"] == "common"
    assert record["conditions"] == {"pdc": 1024, "common": 32} and 1024 > GAIN_CONDITIONS_LIMIT
    assert "PDC would need 1024 vertex conditions" in log[0]
    params, record = resolve_gain_scheduling(polynomial_fuzzy_model(small_pendulum()),
                                             DesignParameters())  # fmt: skip
    assert params.gain_scheduling == "pdc" and record["conditions"]["pdc"] == 4
    kept, none = resolve_gain_scheduling(cart, DesignParameters(gain_scheduling="pdc"))
    assert kept.gain_scheduling == "pdc" and none is None
