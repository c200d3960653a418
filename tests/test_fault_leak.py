"""``fault_leak = "auto"``: exact fault models where a constant fault is visible, a leak where not."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import small_pendulum
from test_scaling import UNITS, suspension

import toolbox
from toolbox.app.config import load_config
from toolbox.augmented.structure import constant_fault_visibility
from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import ConfigError, SynthesisError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.system import StochasticSystem
from toolbox.models import agv
from toolbox.models.agv import agv_design_parameters
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import model_time, resolve_fault_leak
from toolbox.synthesis.scaling import plant_similarity


def cart() -> StochasticSystem:
    """ẋ = v, v̇ = −v − x³ + u + f_a, y = (x, v + f_s): both constants move y in a way no steady
    state explains (v = 0 in steady state, so the bias on v shows)."""
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    bias = ca.DM([0.0, 1.0])
    return StochasticSystem(
        name="cart", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, -v - x**3 + u + fa), diffusion=ca.vertcat(0, 0.01 * v),
        jump=ca.vertcat(0, 0), output=ca.vertcat(x, v) + bias * fs, jump_intensity=0.0,
        region={"x": (-1.0, 1.0)},
    )  # fmt: skip


def integrator() -> StochasticSystem:
    """ẋ = v, v̇ = −v + u + f_a, y = (x + f_s, v): x only integrates, so a constant bias on its
    sensor looks like an offset of x forever (the AGV's X)."""
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="integrator", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, -v - 0.1 * v**3 + u + fa), diffusion=ca.vertcat(0, 0.01 * v),
        jump=ca.vertcat(0, 0), output=ca.vertcat(x + fs, v), jump_intensity=0.0,
        region={"v": (-1.0, 1.0)},
    )  # fmt: skip


def _used(system, **kw) -> tuple[list, dict]:
    fm = polynomial_fuzzy_model(system)
    params, record = resolve_fault_leak(fm, model_time(fm, DesignParameters(**kw))[0])
    assert list(params.leaks) == record["used"]
    return record["used"], record


def test_a_visible_constant_fault_keeps_its_exact_model():
    used, record = _used(cart())
    assert used == [1.0, 1.0] and record["leaked_because"] == {}
    assert record["visibility"]["actuator + sensor"] >= 0.1


def test_a_bias_a_steady_state_explains_is_leaked():
    """The bias on the integrating position: no observer can tell it from an offset of x."""
    used, record = _used(integrator())
    assert used == [1.0, 0.95]
    assert (
        record["visibility"]["actuator + sensor"] < 1e-9 and record["visibility"]["actuator"] > 0.5
    )
    assert "steady state" in record["leaked_because"]["sensor"]


def test_one_output_and_two_constant_faults_leak_the_sensor_model():
    """y = p + f_s alone: a constant f_a moves p by f_a/2, which a constant f_s cancels."""
    used, record = _used(small_pendulum())
    assert used == [1.0, 0.95] and record["visibility"]["actuator + sensor"] < 1e-9


def test_the_agv_gets_the_leak_its_design_files_set():
    """The GPS bias on X is seen only through the 0.05 of S on Y and θ: visible in principle (PBH
    passes), barely in fact (visibility 0.03), so it is leaked, as the AGV's design files do."""
    fm = polynomial_fuzzy_model(agv(), mode="operating-points")
    params, record = resolve_fault_leak(fm, agv_design_parameters(fault_leak="auto"))
    assert params.leaks == agv_design_parameters().leaks == (1.0, 0.95)
    assert 0.01 < record["visibility"]["actuator + sensor"] < 0.1


def test_the_leak_treatment_leaks_both_and_a_given_leak_is_kept():
    used, record = _used(cart(), fault_treatment="leak")
    assert used == [0.95, 0.95] and set(record["leaked_because"]) == {"actuator", "sensor"}
    used, record = _used(cart(), fault_leak=(1.0, 0.9))
    assert used == [1.0, 0.9] and record["requested"] == (1.0, 0.9)


def test_the_visibility_does_not_depend_on_the_units():
    seen = []
    for args in ((1.0, 1.0, 1.0), UNITS):
        fm = toolbox.fuzzy_model(suspension(*args))
        given = model_time(fm, DesignParameters(fault_leak=1.0))[0]  # h from τ, in each unit
        r = augmented_rules(fm, given.leaky_faults, np.zeros((1, 2)))
        sim = plant_similarity(r, fm.system.state_names, fm.system.region.bounds, 1, 1)
        seen.append([constant_fault_visibility(sim.rules(r), 1, 1, kinds)
                     for kinds in (("actuator", "sensor"), ("actuator",), ("sensor",))])  # fmt: skip
    np.testing.assert_allclose(seen[0], seen[1], rtol=1e-9, atol=1e-12)
    # a constant force and a position-sensor bias balance (kx = f_a): each alone is visible
    assert seen[0][0] < 1e-12 and min(seen[0][1:]) > 0.1


def test_an_unresolved_leak_is_a_clear_error_and_a_design_file_may_ask_for_auto(tmp_path):
    with pytest.raises(SynthesisError, match="resolved from the plant by design"):
        DesignParameters().leaky_faults  # noqa: B018
    path = tmp_path / "design.toml"
    path.write_text('[faults]\nleak = "auto"\n')
    assert load_config(path).parameters.fault_leak == "auto"
    path.write_text('[faults]\nleak = "exact"\n')
    with pytest.raises(ConfigError, match=r"\[faults\] leak.*\"auto\""):
        load_config(path)
    with pytest.raises(SynthesisError, match="fault_leak must be 'auto'"):
        DesignParameters(fault_leak="exact")
