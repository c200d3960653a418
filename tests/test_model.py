"""StochasticSystem: splitting of plant (1) and validation of bad input."""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest

from toolbox import ModelError, NonAffineError, RegionError, StochasticSystem
from toolbox.models import AGV_PARAMETERS, agv


def _simple(**over):
    x1, x2, u = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("u")
    kw = dict(
        states=ca.vertcat(x1, x2),
        inputs=u,
        drift=ca.vertcat(x2, -x1 + u),
        diffusion=ca.vertcat(0, 0.1 * x2),
        jump=ca.vertcat(0, 0),
        output=x1,
        jump_intensity=0.1,
        region={"x1": (-1, 1)},
    )
    kw.update(over)
    return kw, (x1, x2, u)


def test_agv_terms_match_equation_36(agv_system):
    p = AGV_PARAMETERS
    x = np.array([3.0, -1.0, 0.3, 14.0, 0.7, -0.2])
    _X, _Y, th, vx, vy, vth = x
    g = agv_system.evaluate("g", x[None])[0]
    assert g[3, 0] == pytest.approx(2 * p["Caf"] * (p["lf"] * vth + vy) / (p["m"] * vx), rel=1e-14)
    assert g[3, 1] == pytest.approx(-2 * (p["Caf"] + p["Car"]) / p["m"], rel=1e-14)
    assert g[4, 0] == pytest.approx(2 * p["Caf"] / p["m"], rel=1e-14)
    assert g[5, 0] == pytest.approx(2 * p["lf"] * p["Caf"] / p["Iz"], rel=1e-14)
    np.testing.assert_allclose(agv_system.evaluate("d_a", x[None])[0][:, 0], g[:, 0], rtol=1e-15)
    f = agv_system.evaluate("f", x[None])[0][:, 0]
    assert f[0] == pytest.approx(vx * math.cos(th) - vy * math.sin(th), rel=1e-14)
    assert f[3] == pytest.approx(vy * vth, rel=1e-14)
    np.testing.assert_allclose(
        agv_system.evaluate("h", x[None])[0][:, 0], [0, 0, 0, 0.01 * vx, 0.01 * vy, 0.01 * vth]
    )
    np.testing.assert_allclose(
        agv_system.evaluate("o", x[None])[0][:, 0], [0, 0, 0, 0.1 * vx, 0.01 * vy, 0.01 * vth]
    )
    np.testing.assert_allclose(agv_system.evaluate("d_s", x[None])[0][:, 0], [1, 0.05, 0.05])
    assert agv_system.jump_intensity == 0.1
    assert agv_system.region.to_dict() == {"Vx": [10.0, 20.0], "theta": [-math.pi / 4, math.pi / 4]}


def test_hash_is_stable_and_sensitive():
    assert agv().hash() == agv().hash()
    assert agv().hash() != agv(parameters={"m": 1300.0}).hash()


def test_valid_simple_system_builds():
    kw, _ = _simple()
    s = StochasticSystem(**kw)
    assert s.n_states == 2 and s.n_inputs == 1 and s.n_actuator_faults == 0


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("drift", "len", "expected 2"),
        ("diffusion", "u", "disallowed symbol"),
        ("drift", "stray", "undeclared or disallowed symbol"),
        ("drift", "nan", "non-finite parameter"),
        ("jump_intensity", float("inf"), "jump_intensity"),
        ("jump_intensity", -1.0, "jump_intensity"),
        ("states", "notsym", "not a plain symbol"),
    ],
)
def test_bad_model_input(field, value, match):
    kw, (x1, x2, u) = _simple()
    if value == "len":
        kw["drift"] = ca.vertcat(x2, -x1 + u, x1)
    elif value == "u":
        kw["diffusion"] = ca.vertcat(0, u)
    elif value == "stray":
        kw["drift"] = ca.vertcat(x2, -x1 + u * ca.SX.sym("k"))
    elif value == "nan":
        kw["drift"] = ca.vertcat(x2, -x1 * float("nan") + u)
    elif value == "notsym":
        kw["states"] = ca.vertcat(x1, 2 * x2)
    else:
        kw[field] = value
    with pytest.raises(ModelError, match=match):
        StochasticSystem(**kw)


def test_not_affine_in_input_names_term_and_input():
    kw, (x1, x2, u) = _simple()
    kw["drift"] = ca.vertcat(x2, -x1 + ca.sin(u))
    with pytest.raises(NonAffineError, match=r"drift\[1\].*x2/dt.*not affine in 'u'"):
        StochasticSystem(**kw)


def test_not_affine_in_fault():
    kw, (x1, x2, u) = _simple()
    fa = ca.SX.sym("fa")
    kw["actuator_fault"] = fa
    kw["drift"] = ca.vertcat(x2, -x1 + u * fa)
    with pytest.raises(NonAffineError, match="not affine"):
        StochasticSystem(**kw)


@pytest.mark.parametrize(
    "region,match",
    [
        ({"x1": (1, -1)}, "inverted"),
        ({"x1": (0.5, 0.5)}, "empty"),
        ({"x1": (0, float("inf"))}, "not finite"),
        ({"z": (0, 1)}, "unknown states"),
        ({"x1": (0, 1, 2)}, "pair"),
    ],
)
def test_bad_region(region, match):
    kw, _ = _simple(region=region)
    with pytest.raises(RegionError, match=match):
        StochasticSystem(**kw)


def test_nominal_outside_region():
    kw, _ = _simple(nominal={"x1": 5.0})
    with pytest.raises(RegionError, match="outside the region"):
        StochasticSystem(**kw)


def test_duplicate_names():
    kw, (x1, x2, _u) = _simple()
    kw["inputs"] = ca.SX.sym("x1")
    kw["drift"] = ca.vertcat(x2, -x1)
    with pytest.raises(ModelError, match="distinct"):
        StochasticSystem(**kw)


def test_unknown_agv_parameter():
    with pytest.raises(ModelError, match="unknown AGV parameter"):
        agv(parameters={"mass": 1.0})


@pytest.mark.parametrize(
    "bounds,match",
    [
        ({"u": (2, -2)}, "input bound for 'u' is inverted"),
        ({"u": (0, float("nan"))}, "input bound for 'u' is not finite"),
        ({"w": (0, 1)}, r"input_bounds names unknown inputs \['w'\]"),
    ],
)
def test_bad_input_bounds(bounds, match):
    kw, _ = _simple(input_bounds=bounds)
    with pytest.raises(RegionError, match=match):
        StochasticSystem(**kw)


def test_input_bounds_enter_the_hash_only_when_declared():
    kw, _ = _simple()
    plain = StochasticSystem(**kw)
    assert StochasticSystem(**kw, input_bounds={}).hash() == plain.hash()
    a = StochasticSystem(**kw, input_bounds={"u": (-1, 1)})
    b = StochasticSystem(**kw, input_bounds={"u": (-1, 2)})
    assert len({plain.hash(), a.hash(), b.hash()}) == 3
    assert a.input_bounds["u"] == (-1.0, 1.0)


def test_one_reader_of_references_names_what_it_was_for(tmp_path):
    """The plant, the scenario factory and a worker's copy of both read references the same way."""
    from toolbox.model.loading import resolve_reference

    model = tmp_path / "plant.py"
    model.write_text("def make_scenario(**settings):\n    return settings\n")
    assert resolve_reference(f"{model}:make_scenario", "scenario")(a=1) == {"a": 1}
    assert callable(resolve_reference("toolbox.models.agv_lane_change:double_lane_change",
                                      "scenario"))  # fmt: skip
    (tmp_path / "table.csv").write_text("1,2\n")
    for ref, message in ((f"{model}:missing", "has no function 'missing' (scenario reference"),
                         (f"{tmp_path / 'table.csv'}:f", "is not a Python file"),
                         ("no.such.module:f", "scenario reference 'no.such.module:f': no module"),
                         ("plain", "is not 'path/file.py:function'")):  # fmt: skip
        with pytest.raises(ModelError, match=re.escape(message)):
            resolve_reference(ref, "scenario")
