"""The worst-case test of the real loop: the frozen loop's peak sinusoid, injected (Python and C)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tests_paths import AGV_DESIGN

from toolbox.app.cli import main
from toolbox.errors import ToolboxError
from toolbox.model.loading import load_system
from toolbox.simulation.worst_case import worst_case_test
from toolbox.synthesis.record import Design

ZOO = Path(__file__).resolve().parents[1] / "examples" / "zoo"


@pytest.fixture(scope="module")
def tank(tmp_path_factory):
    out = tmp_path_factory.mktemp("tank") / "design.json"
    ref = f"{ZOO / 'tank'}.py:make_system"
    # in the plant's units, as measured when this test was written (the zoo's test covers the
    # default scaling on every plant)
    assert main(["design", ref, "--config", str(ZOO / "tank.toml"), "--scaling", "none",
                 "--out", str(out)]) == 0  # fmt: skip
    return Design.load(out, load_system(ref))


def test_the_injected_worst_case_stays_below_rho_and_near_the_frozen_norm(tank):
    res = worst_case_test(tank, horizon=5.0, dt=1e-3, paths=4, seed=1)
    assert res.stopped == 0 and res.holds
    assert res.ratio <= tank.rho
    # the input is the frozen loop's worst one: the nonlinear loop shows most of that norm
    assert 0.6 * res.frozen_norm <= res.ratio <= 1.05 * res.frozen_norm
    admitted = tank.diagnostics["validity"]["disturbance_energy"]
    assert res.frequency > 0 and res.energy == pytest.approx(0.5 * admitted)
    # a certificate claiming less than the measured gain would fail this test
    assert res.ratio > 0.5 * tank.diagnostics["lower_bound"]["value"]


def test_the_generated_c_in_the_loop_gives_the_same_ratio(tank, tmp_path, monkeypatch):
    import codegen
    from codegen import c_in_the_loop

    built = []
    real = codegen.build_kernels
    monkeypatch.setattr(codegen, "build_kernels", lambda *a, **k: built.append(1) or real(*a, **k))
    py = worst_case_test(tank, horizon=2.0, dt=1e-3, paths=2, seed=3)
    loop = c_in_the_loop(tank, 1e-3, tmp_path)
    assert len(built) == 1  # the kernels of the emitted C, not built again for their sizes
    c = worst_case_test(tank, horizon=2.0, dt=1e-3, paths=2, seed=3, controller=loop)
    assert c.holds and c.ratio == pytest.approx(py.ratio, rel=1e-9)


def test_a_design_without_a_set_of_validity_is_refused(agv_system):
    d = Design.load(AGV_DESIGN, agv_system)
    assert json.loads(AGV_DESIGN.read_text())["diagnostics"]["validity"]["level"] == 0
    with pytest.raises(ToolboxError, match="no set of validity"):
        worst_case_test(d, horizon=1.0, dt=1e-3)


def test_a_step_the_fastest_mode_cannot_take_is_refused(tank):
    with pytest.raises(ToolboxError, match="too long for the loop's fastest mode"):
        worst_case_test(tank, horizon=1.0, dt=1.0)


def test_the_euler_inflation_is_the_discrete_loops_peak_over_the_continuous_one():
    """A resonance (ζ = 0.05, ω₀ = 10): the Euler step raises its peak, by O(Δt); its DC gain
    is exact. Against the discrete system (I + ΔtA, ΔtB) evaluated on the unit circle."""
    from toolbox.simulation.worst_case import euler_inflation
    from toolbox.synthesis.lower_bound import hinf_norm

    A = np.array([[0.0, 1.0], [-100.0, -1.0]])
    B, C, D = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    _g, w0 = hinf_norm(A, B, C, D)
    grid = w0 * np.r_[1.0, np.linspace(0.25, 2.0, 176)]
    g2 = max(abs((C @ np.linalg.solve(1j * w * np.eye(2) - A, B))[0, 0]) for w in grid) ** 2
    values = []
    for h in (4e-3, 2e-3, 1e-3):
        Phi = np.eye(2) + h * A
        peak = max(abs((C @ np.linalg.solve(np.exp(1j * w * h) * np.eye(2) - Phi, h * B))[0, 0])
                   for w in grid) ** 2  # fmt: skip
        values.append(euler_inflation(A, B, C, D, w0, h))
        assert values[-1] == pytest.approx(peak / g2, rel=1e-9)
    assert values[0] > values[1] > values[2] > 1.0  # toward 1 as Δt → 0
    assert euler_inflation(np.array([[-1.0]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)),
                           0.0, 0.5) == pytest.approx(1.0)  # fmt: skip


def test_a_step_too_coarse_to_measure_the_gain_is_refined_or_refused(tank):
    """At 20 ms the Euler step raises the tank's frozen gain by more than 1%: the Python loop is
    simulated at a halved step until it does not; a controller built for 20 ms is refused."""
    from toolbox.simulation.worst_case import EULER_INFLATION

    res = worst_case_test(tank, horizon=1.0, dt=0.02, paths=2, seed=1)
    assert res.dt < 0.02 and res.euler_inflation <= 1 + EULER_INFLATION
    assert worst_case_test(tank, horizon=1.0, dt=1e-3, paths=2, seed=1).dt == 1e-3
    with pytest.raises(ToolboxError, match=r"build the controller for Δt = "):
        worst_case_test(tank, horizon=1.0, dt=0.02, controller=lambda loop: None)
