"""Deviation coordinates: a plant written in physical units, shifted to its operating point."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import toolbox
from toolbox.errors import ModelError
from toolbox.model.system import StochasticSystem


def tank(noise_offset: float = 1.0) -> StochasticSystem:
    """A tank: ḣ = q − ½√h, q̇ = −2q + u; level h measured; equilibrium where ½√h = q = u/2."""
    h, q = ca.SX.sym("h"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return StochasticSystem(
        name="tank", states=ca.vertcat(h, q), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(q - 0.5 * ca.sqrt(h), -2.0 * q + u + fa),
        diffusion=ca.vertcat(0, 0.01 * (q - noise_offset)), jump=ca.vertcat(0, 0), output=h + fs,
        jump_intensity=0.0, region={"h": (1.0, 7.0)}, nominal={"h": 4.0},
        units={"h": "m", "q": "m³/s", "u": "m³/s", "fa": "m³/s", "fs": "m"},
    )  # fmt: skip


def test_the_operating_point_for_an_output_set_point_is_found_and_checked():
    op = toolbox.find_operating_point(tank(), y={0: 4.0}, guess={"q": 1.0})
    np.testing.assert_allclose(op.x, [4.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(op.u, [2.0], atol=1e-12)
    np.testing.assert_allclose(op.y, [4.0], atol=1e-12)
    with pytest.raises(ModelError, match="unknowns and 2 equations"):
        toolbox.find_operating_point(tank())  # h, q, u free: f = 0 alone does not fix them
    with pytest.raises(ModelError, match="no equilibrium found"):
        toolbox.find_operating_point(tank(), x={"h": 4.0, "q": 0.3}, u={"u": 2.0})


def test_the_deviation_model_is_exact_and_remembers_its_operating_point():
    """√h around h* = 4 becomes √(4 + δh) − 2: its constant cancels only in the sum, exactly."""
    plant = tank()
    op = toolbox.find_operating_point(plant, y={0: 4.0}, guess={"q": 1.0})
    dev = toolbox.deviation_model(plant, op)
    np.testing.assert_array_equal(dev.operating_point.x, op.x)
    assert dev.region["h"] == (-3.0, 3.0)
    assert dev.hash() != plant.hash()
    fm = toolbox.fuzzy_model(dev)
    assert fm.exactness()["drift"]["max_relative_error"] < 1e-12
    # the shifted drift at δx is the physical drift at x* + δx, with u* added
    dx = np.array([0.7, -0.2])
    phys = ca.Function("f", [plant.x, plant.u], [plant.f + ca.mtimes(plant.g, plant.u)])
    shifted = ca.Function("f", [dev.x, dev.u], [dev.f + ca.mtimes(dev.g, dev.u)])
    np.testing.assert_allclose(np.asarray(shifted(dx, 0.3)).ravel(),
                               np.asarray(phys(op.x + dx, op.u + 0.3)).ravel(), atol=1e-14)  # fmt: skip


def test_noise_that_vanishes_to_round_off_at_the_operating_point_is_removed_exactly():
    """h(x*) = 0.01(q* − (0.1 + 0.2)) is 5.6e-19, not 0, at q* = 0.3: the shifted plant keeps no
    such constant (a fuzzy model of it found one at the origin and refused the plant)."""
    plant = tank(noise_offset=0.1 + 0.2)  # 0.30000000000000004
    op = toolbox.find_operating_point(plant, x={"h": 0.36, "q": 0.3})
    assert ca.Function("h", [plant.x], [plant.h])(op.x)[1] != 0.0  # the round-off is there
    dev = toolbox.deviation_model(plant, op)
    for term in (dev.h, dev.o):
        assert np.asarray(ca.Function("t", [dev.x], [term])(np.zeros(2))).ravel().tolist() == [
            0.0,
            0.0,
        ]
    toolbox.fuzzy_model(dev)  # no constant at the origin


def test_noise_that_does_not_vanish_at_the_operating_point_becomes_a_noise_floor():
    """h(x*) ≠ 0 is additive noise after the shift: kept as the plant's floor, not a constant the
    fuzzy model must hold (tests/test_noise_floor.py designs with it)."""
    plant = tank(noise_offset=0.0)
    dev = toolbox.deviation_model(plant, toolbox.find_operating_point(plant, y={0: 4.0},
                                                                      guess={"q": 1.0}))  # fmt: skip
    np.testing.assert_allclose(dev.diffusion_floor, [0.0, 0.01], atol=1e-15)
    fm = toolbox.fuzzy_model(dev)
    assert fm.exactness()["diffusion"]["max_relative_error"] < 1e-12


def designed_at_level(plant: StochasticSystem, level: float = 4.0):
    """A tank shifted to the operating point of a level, designed with the toolbox defaults."""
    dev = toolbox.deviation_model(plant, toolbox.find_operating_point(plant, y={0: level},
                                                                      guess={"q": 1.0}))  # fmt: skip
    return toolbox.design(toolbox.fuzzy_model(dev), toolbox.DesignParameters(
        observer_disk=(20.0, 20.0), verification_samples=4000), log=lambda *_: None)  # fmt: skip


@pytest.fixture(scope="module")
def tank_design():
    return designed_at_level(tank())


def test_the_generated_c_takes_and_gives_physical_units(tank_design, tmp_path):
    """A deviation design's C has a physical API (y − y*, u* + δu, the physical reference
    input), checked against Python, and it holds the physical tank at h = 5."""
    import shutil

    import codegen

    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    d, dt = tank_design, 5e-3
    dep = codegen.generate(d, tmp_path / "src", dt=dt, samples=400)
    assert dep.errors["step_physical"] <= codegen.TOLERANCE
    name = codegen.c_name(d.system)
    header = (tmp_path / "src" / f"{name}.h").read_text()
    assert f"int {name}_step_physical(" in header and f"{name}_y_star[" in header
    k = codegen.build_kernels(d, dt, prefix=f"{name}_k_")
    c = codegen.CController(
        codegen.build_shared(tmp_path / "src", name, tmp_path / "lib"), name, k.sizes
    )
    # the physical plant, stepped by Euler, with the C controller in physical units
    plant = tank()
    f = ca.Function("f", [plant.x, plant.u], [plant.f + ca.mtimes(plant.g, plant.u)])
    x_d = np.array([5.0, 0.5 * np.sqrt(5.0)])  # h = 5 and its equilibrium flow
    n = plant.n_states
    r = np.linalg.solve(k.reference.B[:n, :], -k.reference.A[:n, :n] @ x_d)  # constant x_d
    x = np.array([4.0, 1.0])
    status, state = c.new_state_physical(x, x)
    assert status == 0
    for _ in range(round(20.0 / dt)):
        status, u = c.step_physical(state, x[:1], r)
        assert status == 0
        x = x + dt * np.asarray(f(x, u)).ravel()
    assert abs(x[0] - 5.0) < 0.05, x
    status, xhat = c.estimate_physical(state)
    assert status == 0 and abs(xhat[0] - x[0]) < 0.05
    # a non-finite measurement leaves the state as it was
    before = (list(state.xhat), list(state.xr), state.steps)
    assert c.step_physical(state, np.array([np.nan]), r)[0] == -2
    assert (list(state.xhat), list(state.xr), state.steps) == before


def test_a_design_on_the_deviation_model_tracks_a_set_point_change(tank_design):
    """The tank around h* = 4: verified design, and a set-point step of +1 held to a few %."""
    from toolbox.simulation.scenario import Scenario

    d = tank_design
    assert d.check.holds
    target = np.array([1.0, 0.5 * (np.sqrt(5.0) - 2.0)])  # δh = 1: q* = ½√5
    sc = Scenario(name="step", horizon=20.0, dt=5e-3, desired=lambda t: (target, np.zeros(2)),
                  f_a=lambda t: np.zeros(1), f_s=lambda t: np.zeros(1), v_std=np.zeros(2),
                  n_std=np.array([1e-3]), x0=np.zeros(2), xhat0=np.zeros(2))  # fmt: skip
    res = toolbox.simulate(d, sc, runs=2, seed=0, baseline=False)
    final = res.campaign.proposed.x[:, -200:, 0].mean()
    assert abs(final - 1.0) < 0.05, final
    # figures in physical units, labelled with the plant's names and units
    import matplotlib.pyplot as plt

    figs = {f.get_label(): f for f in res.plot()}
    states = figs["fig_states.png"].axes
    assert [ax.get_ylabel() for ax in states] == ["h (m)", "q (m³/s)"]
    h_line = next(ln for ln in states[0].get_lines() if ln.get_label() == "proposed")
    assert h_line.get_ydata()[-1] == pytest.approx(5.0, abs=0.1)  # h* + δh, not δh
    assert figs["fig_control.png"].axes[0].get_ylabel() == "u (m³/s)"
    faults = figs["fig5_faults.png"].axes  # every fault signal in its own units
    assert [ax.get_ylabel() for ax in faults] == ["fa (m³/s)", "fs (m)"]
    assert "mc_tracking_band_h.png" in figs  # one band per tracked state
    plt.close("all")


def test_input_bounds_are_shifted_to_the_operating_point_and_must_contain_it():
    plant = tank()
    h, q = plant.x[0], plant.x[1]
    u, fa, fs = plant.u, plant.fa, plant.fs

    def bounded(lo, hi):
        return StochasticSystem(
            name="tank", states=ca.vertcat(h, q), inputs=u, actuator_fault=fa, sensor_fault=fs,
            drift=ca.vertcat(q - 0.5 * ca.sqrt(h), -2.0 * q + u + fa),
            diffusion=ca.vertcat(0, 0.01 * (q - 1.0)), jump=ca.vertcat(0, 0), output=h + fs,
            jump_intensity=0.0, region={"h": (1.0, 7.0)}, nominal={"h": 4.0},
            input_bounds={"u": (lo, hi)},
        )  # fmt: skip

    op = toolbox.find_operating_point(bounded(0.0, 5.0), y={0: 4.0}, guess={"q": 1.0})
    dev = toolbox.deviation_model(bounded(0.0, 5.0), op)  # u* = 2
    assert dev.input_bounds["u"] == pytest.approx((-2.0, 3.0))
    with pytest.raises(ModelError, match=r"the input u = 2 ∉ \[2.5, 5\].*input_bounds"):
        toolbox.deviation_model(bounded(2.5, 5.0), op)


def test_the_worst_case_test_runs_on_a_plant_without_jumps(tank_design):
    """λ = 0 (this tank): the injection has no jump term to simulate (it raised before)."""
    from toolbox.simulation.worst_case import worst_case_test

    assert tank_design.fuzzy.system.jump_intensity == 0.0
    res = worst_case_test(tank_design, horizon=1.0, dt=1e-3, paths=2, seed=1)
    assert np.isfinite(res.ratio) and 0 < res.ratio <= tank_design.rho


def test_the_report_says_the_set_of_validity_is_in_deviations(tank_design):
    """A deviation design's set of validity bounds δx: the report names the operating point."""
    from toolbox.app.report import design_report

    assert tank_design.diagnostics["validity"]["level"] > 0
    row = next(line for line in design_report(tank_design).splitlines()
               if line.startswith("| set of validity"))  # fmt: skip
    assert "deviations from the operating point h = 4, q = 1" in row, row


def cart(drag_noise: float = 0.02) -> StochasticSystem:
    """A cart at its cruising speed: ṗ = v, v̇ = −v/2 − v³/10 + u. The position only integrates
    the speed (cyclic), so the cruise is a trim, p*(t) = v*t; the noise 0.02v does not vanish."""
    p, v = ca.SX.sym("p"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return StochasticSystem(
        name="cart", states=ca.vertcat(p, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, -0.5 * v - 0.1 * v**3 + u + fa), diffusion=ca.vertcat(0, drag_noise * v),
        jump=ca.vertcat(0, 0.05 * v), output=p + fs, jump_intensity=0.2,
        region={"v": (0.0, 2.0)}, nominal={"v": 1.0},
    )  # fmt: skip


def test_a_trim_moves_along_its_cyclic_state_and_the_shifted_plant_does_not_depend_on_t():
    plant = cart()
    op = toolbox.find_operating_point(plant, x={"v": 1.0}, moving=("p",))
    np.testing.assert_allclose(op.u, [0.6 - 0.2 * 0.05], atol=1e-12)  # the mean jump balanced
    np.testing.assert_allclose(op.rate, [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(op.output_rate, [1.0], atol=1e-12)
    np.testing.assert_allclose(op.state_at([0.0, 3.0]), [[0.0, 1.0], [3.0, 1.0]])
    dev = toolbox.deviation_model(plant, op)
    assert dev.region["v"] == (-1.0, 1.0) and dev.operating_point.to_dict()["rate"]["p"] == 1.0
    f_phys = ca.Function("f", [plant.x, plant.u], [plant.f + ca.mtimes(plant.g, plant.u)])
    f_dev = ca.Function("f", [dev.x, dev.u], [dev.f + ca.mtimes(dev.g, dev.u)])
    dx, du = np.array([0.3, -0.4]), 0.2
    for t in (0.0, 7.5):  # δẋ = f(x*(t) + δx, u* + δu) − ẋ* at every t
        want = np.asarray(f_phys(op.state_at(t) + dx, op.u + du)).ravel() - op.rate
        np.testing.assert_allclose(np.asarray(f_dev(dx, du)).ravel(), want, atol=1e-14)
    fm = toolbox.fuzzy_model(dev)  # exact: each component to round-off of its own size
    assert max(max(v["per_component"]) for v in fm.exactness().values()) < 1e-14


def test_a_moving_state_that_the_plant_depends_on_is_refused():
    with pytest.raises(ModelError, match="moving state v must be cyclic, but f"):
        toolbox.find_operating_point(cart(), x={"p": 0.0}, moving=("v",))


def test_a_scenario_in_the_moving_frame_is_the_physical_one_less_the_trim():
    from toolbox.simulation.scenario import deviation_scenario, set_point_scenario

    op = toolbox.find_operating_point(cart(), x={"v": 1.0}, moving=("p",))
    phys = set_point_scenario(name="cruise", levels=[2.0, 0.0], ramp=(1.0, 3.0), horizon=5.0,
                              dt=1e-2, v_std=[0.0, 0.01], n_std=[0.01])  # fmt: skip
    dev = deviation_scenario(phys, op)
    for t in (0.0, 2.0, 4.5):
        xd, dxd = phys.desired(t)
        got, dgot = dev.desired(t)
        np.testing.assert_allclose(got, xd - op.state_at(t), atol=1e-15)
        np.testing.assert_allclose(dgot, dxd - op.rate, atol=1e-15)
    np.testing.assert_allclose(dev.x0, phys.x0 - op.x)
    assert dev.description["frame"]["moving"] == {"p": 1.0}


@pytest.fixture(scope="module")
def cart_design():
    plant = cart()
    dev = toolbox.deviation_model(plant, toolbox.find_operating_point(plant, x={"v": 1.0},
                                                                      moving=("p",)))  # fmt: skip
    return toolbox.design(toolbox.fuzzy_model(dev), toolbox.DesignParameters(
        verification_samples=4000), log=lambda *_: None)  # fmt: skip


def test_the_generated_c_of_a_trim_moves_its_physical_offsets_with_time(cart_design, tmp_path):
    """y*(t) = y* + ẏ*t and δr = r + B_r⁻¹(A_r x*(t) − ẋ*) in C, against Python over 10 s of
    sample counts; and the C holds the physical cart on its cruise, p(t) ≈ t."""
    import shutil

    import codegen

    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    d, dt = cart_design, 1e-2
    assert d.check.holds and d.diagnostics["noise_floor"]["c0"] > 0
    dep = codegen.generate(d, tmp_path / "src", dt=dt, samples=400)
    assert dep.errors["step_physical"] <= codegen.TOLERANCE
    name = codegen.c_name(d.system)
    k = codegen.build_kernels(d, dt, prefix=f"{name}_k_")
    c = codegen.CController(
        codegen.build_shared(tmp_path / "src", name, tmp_path / "lib"), name, k.sizes
    )
    plant = cart()
    f = ca.Function("f", [plant.x, plant.u], [plant.f + ca.mtimes(plant.g, plant.u)])
    n = plant.n_states
    x = np.array([0.0, 1.0])
    status, state = c.new_state_physical(x, x)
    assert status == 0
    for step in range(round(20.0 / dt)):
        t = step * dt
        xd, dxd = np.array([t, 1.0]), np.array([1.0, 0.0])  # the cruise itself
        r = np.linalg.solve(k.reference.B[:n, :], dxd - k.reference.A[:n, :n] @ xd)
        status, u = c.step_physical(state, x[:1], r)
        assert status == 0
        x = x + dt * np.asarray(f(x, u)).ravel()
    assert abs(x[0] - 20.0) < 0.05 and abs(x[1] - 1.0) < 0.01, x
    status, xhat = c.estimate_physical(state)
    assert status == 0 and abs(xhat[0] - x[0]) < 0.05


def test_the_agv_frame_is_its_straight_run_and_the_lane_change_maps_into_it():
    """agv_frame: X moves at 15 m/s, the rear steering balances the mean jump of Vx
    (λ·0.1·15·m/(2(C_af + C_ar))), the noise 0.01·Vx and the jump 0.1·Vx stay as a floor,
    the sector model is exact; the lane change in the frame is the physical one less x*(t)."""
    from toolbox.models.agv import AGV_PARAMETERS as P
    from toolbox.models.agv import agv_frame
    from toolbox.models.agv_lane_change import double_lane_change, double_lane_change_frame

    dev = agv_frame()
    op = dev.operating_point
    assert op.to_dict()["rate"] == {"X": 15.0, "Y": 0.0, "theta": 0.0, "Vx": 0.0, "Vy": 0.0,
                                    "Vtheta": 0.0}  # fmt: skip
    db = P["lambda"] * 0.1 * 15.0 * P["m"] / (2 * (P["Caf"] + P["Car"]))
    np.testing.assert_allclose(op.u, [0.0, db], atol=1e-12)
    np.testing.assert_allclose(dev.diffusion_floor[3], 0.15, rtol=1e-12)
    np.testing.assert_allclose(dev.jump_floor[3], 1.5, rtol=1e-12)
    assert dev.region["Vx"] == (-5.0, 5.0)
    fm = toolbox.fuzzy_model(dev)
    assert fm.n_rules == 27  # 1/(15 + Vx) is one atom wherever a constant multiplies it
    assert max(max(v["per_component"]) for v in fm.exactness().values()) < 1e-13
    phys, frame = double_lane_change(horizon=12.0), double_lane_change_frame(horizon=12.0)
    for t in (0.0, 6.0, 11.0):
        np.testing.assert_allclose(frame.desired(t)[0], phys.desired(t)[0] - op.state_at(t),
                                   atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(frame.x0, [0.0, 1.0, 0.0, -1.0, 0.0, 0.0], atol=1e-12)


def test_spfs_model_states_the_trim_and_the_additive_noise(tmp_path):
    from toolbox.app import model_report as mr

    plant = cart()
    dev = toolbox.deviation_model(plant, toolbox.find_operating_point(plant, x={"v": 1.0},
                                                                      moving=("p",)))  # fmt: skip
    stage = mr.build_model_stage(dev, n_samples=500, log=lambda *_: None)
    text = mr.model_summary(stage)
    assert "moving frame: p at 1/s" in text and "h(0) = [0.0, 0.02]" in text
    assert "shifted to x* (p = 0, v = 1), u* (u = 0.59)" in text, text
    doc = mr.load_model_json(mr.write_model_json(stage, tmp_path / "model.json"))
    assert doc["model"]["trim_rate"] == {"p": 1.0, "v": 0.0}
    assert doc["model"]["noise_floor"] == {"diffusion": [0.0, 0.02], "jump": [0.0, 0.05]}
    level = toolbox.deviation_model(tank(), toolbox.find_operating_point(tank(), y={0: 4.0},
                                                                         guess={"q": 1.0}))  # fmt: skip
    plain = mr.model_summary(mr.build_model_stage(level, n_samples=500, log=lambda *_: None))
    assert "moving frame" not in plain and "additive" not in plain


def test_an_operating_point_found_to_round_off_leaves_no_constant_in_a_shifted_function():
    """tanh((v* + δv)/0.05) at v* = −1.7·10⁻¹⁸ (least squares' zero) is −3.5·10⁻¹⁷ at δv = 0:
    shifted, the row keeps a constant of 10⁻¹⁷, round-off of coefficients of order 1. It was
    refused as "not an equilibrium" of a plant that already was in deviation coordinates."""
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    plant = StochasticSystem(
        name="stage", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, u + fa - 200.0 * x - 2.0 * v - 0.5 * ca.tanh(v / 0.05)),
        diffusion=ca.vertcat(0, 0.05 * v), jump=ca.vertcat(0, 0), output=ca.vertcat(x + fs, v),
        jump_intensity=0.0, region={"v": (-0.3, 0.3)}, nominal={"x": 0.02},
    )  # fmt: skip
    op = toolbox.OperatingPoint(np.array([0.02, -1.74297104e-18]), np.array([4.0]),
                                np.array([0.02, -1.74297104e-18]), ("x", "v"), ("u",))  # fmt: skip
    dev = toolbox.deviation_model(plant, op)
    fm = toolbox.fuzzy_model(dev)
    assert max(max(r["per_component"]) for r in fm.exactness().values()) < 1e-14
