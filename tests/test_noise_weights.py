"""``noise_levels``: the noise channels of ṽ (15) per unit of their declared levels."""

from __future__ import annotations

import numpy as np
import pytest
from test_fault_leak import cart

import toolbox
from toolbox.app.config import load_config
from toolbox.app.workflow import scenario_noise
from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import ConfigError, SynthesisError
from toolbox.progress import progress_to
from toolbox.simulation.scenario import set_point_scenario
from toolbox.synthesis.certificate import certificate_weights
from toolbox.synthesis.conditions import dissipation_matrix
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import model_time

LEVELS = {"process": [0.0, 0.01], "measurement": [0.002, 0.0]}


@pytest.fixture(scope="module")
def cart_design():
    fm = toolbox.fuzzy_model(cart())
    log: list[str] = []
    d = toolbox.design(fm, DesignParameters(noise_levels=LEVELS), log=log.append)
    return fm, d, log


def test_the_noise_channels_are_weighed_by_their_levels_and_a_noise_free_one_drops(cart_design):
    """S = σ on v and n; the fault-rate and reference channels keep their per-unit scale; a level 0
    leaves that channel of ṽ₁ out of Γ: its row and column are zero but for −ρ on the diagonal."""
    fm, d, log = cart_design
    rules = augmented_rules(fm, d.parameters.leaky_faults, np.zeros((1, 2)))
    unit_params = model_time(fm, DesignParameters(fault_leak=1.0, noise_levels="unit"))[0]
    unit = certificate_weights(fm, unit_params, rules, d.similarity)
    w = d.certificate_weights(rules)
    N = rules.n_aug
    np.testing.assert_array_equal(w.scale[:2], LEVELS["process"])
    np.testing.assert_array_equal(w.scale[N : N + 2], LEVELS["measurement"])
    np.testing.assert_array_equal(w.scale[2:N], unit.scale[2:N])  # fault rates: per unit
    np.testing.assert_array_equal(w.scale[N + 2 :], unit.scale[N + 2 :])  # the reference
    assert not np.array_equal(w.scale, unit.scale)
    plant = {k: getattr(rules, k)[0, 0] for k in "ABCHO"}
    g = {"K1": d.step1.K1[0], "K2": d.step2.K2[0], "L": d.step2.L[0]}
    if d.step2.K3 is not None:
        g["K3"] = d.step2.K3[0]
    lyap = d.step2.lyapunov(d.step1.P2)
    G = dissipation_matrix(plant, g, lyap, w, d.rho)
    b = G.shape[0] - w.scale.size  # ṽ₁ comes after the state block
    for k in (b + 0, b + N + 1):  # v on x and n on y₂: level 0
        row = np.delete(G[k], k)
        assert np.abs(row).max() == 0.0 and G[k, k] == pytest.approx(-d.rho)
    assert np.abs(np.delete(G[b + 1], b + 1)).max() > 0  # v on v: level 0.01, still there
    assert d.check.holds
    assert d.diagnostics["noise_weights"]["noise_free"] == ["process 0", "measurement 1"]
    assert any("no noise channel on process 0, measurement 1" in line for line in log)


def test_bad_levels_are_clear_errors(tmp_path):
    with pytest.raises(SynthesisError, match="noise_levels must be"):
        DesignParameters(noise_levels={"process": [0.1]})
    with pytest.raises(SynthesisError, match="noise_levels must be"):
        DesignParameters(noise_levels={"process": [-1.0], "measurement": [0.1]})
    fm = toolbox.fuzzy_model(cart())  # lengths are checked against the plant
    with pytest.raises(
        SynthesisError, match="process has 1 entries and measurement 2; the plant has 2"
    ):
        toolbox.design(fm, DesignParameters(noise_levels={"process": [0.1], "measurement": [0.1, 0.1]}),
                       log=lambda *_: None)  # fmt: skip
    path = tmp_path / "design.toml"
    path.write_text(
        "[design]\nnoise_levels = { process = [0.0, 0.01], measurement = [0.002, 0.0] }\n"
    )
    assert load_config(path).parameters.noise_levels == LEVELS
    path.write_text("[design]\nnoise_levels = 3\n")
    with pytest.raises(ConfigError, match="noise_levels"):
        load_config(path)


def test_the_scenario_gives_the_levels_and_without_one_design_says_it_uses_unit_weights(tmp_path):
    sc = set_point_scenario(name="s", levels=[0.1, 0.0], ramp=(0.5, 1.0), horizon=1.0, dt=1e-3,
                            v_std=[0.0, 0.02], n_std=[1e-3, 0.0])  # fmt: skip
    model = tmp_path / "plant.py"
    model.write_text(
        "from toolbox.simulation.scenario import set_point_scenario\n"
        "def make_scenario():\n    return set_point_scenario(name='s', levels=[0.1, 0.0], "
        "ramp=(0.5, 1.0), horizon=1.0, dt=1e-3, v_std=[0.0, 0.02], n_std=[1e-3, 0.0])\n"
    )
    log: list[str] = []
    asked = DesignParameters(noise_levels="scenario")
    got = scenario_noise(asked, f"{model}:make_system", None)
    assert got.noise_levels == {"process": list(sc.v_std), "measurement": list(sc.n_std)}
    assert (
        scenario_noise(DesignParameters(noise_levels="unit"), f"{model}:x", None).noise_levels
        == "unit"
    )
    assert scenario_noise(DesignParameters(), f"{model}:x", None).noise_levels == "unit"
    with progress_to(log.append):
        none = scenario_noise(asked, "nowhere", None)
    assert (
        none.noise_levels == "scenario" and "no scenario to take the noise levels from" in log[-1]
    )
    # "scenario" left unresolved (no scenario known): design() weighs per unit and says so
    d_log: list[str] = []
    d = toolbox.design(toolbox.fuzzy_model(cart()), asked, log=d_log.append)
    assert (
        d.parameters.noise_levels == "unit"
        and d.diagnostics["noise_weights"]["requested"] == "scenario"
    )
    assert any("ṽ per unit" in line for line in d_log)


def test_the_h2_selection_lowers_the_guaranteed_estimation_cost_on_the_min_rho_face():
    """At ρ = 1.1·ρ_min the observer gains of the smallest guaranteed H2 cost ρ·trace(C_z P̄₃⁻¹ C_zᵀ)
    are chosen instead of the solver's point on the min-ρ face; the design stays verified."""
    fm = toolbox.fuzzy_model(cart())
    # the plant's units: P̄₃ as Step II solved it, not replaced by a recertification
    base = {"scaling": "none", "noise_levels": LEVELS, "recertify": False}
    quiet = {"log": lambda *_: None}
    plain = toolbox.design(fm, DesignParameters(observer_objective="none", **base), **quiet)
    chosen = toolbox.design(fm, DesignParameters(observer_objective="h2", **base), **quiet)
    assert chosen.check.holds and chosen.step2.summary["vertex_lmis"]["holds"]
    assert chosen.rho == pytest.approx(1.1 * plain.rho, rel=1e-9)
    assert chosen.step2.summary["rho_min"] == pytest.approx(plain.rho, rel=1e-6)

    def cost(d):  # Q_E = 2I on e
        return d.rho * 2.0 * np.trace(np.linalg.inv(d.step2.P3))

    assert cost(chosen) < 0.9 * cost(plain), (cost(chosen), cost(plain))
    with pytest.raises(SynthesisError, match="observer_objective must be"):
        DesignParameters(observer_objective="kalman")
