"""The worst-case test of the real loop: the frozen loop's peak sinusoid, injected (Python and C)."""

from __future__ import annotations

import json
from pathlib import Path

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


def test_the_generated_c_in_the_loop_gives_the_same_ratio(tank, tmp_path):
    from codegen import c_in_the_loop

    py = worst_case_test(tank, horizon=2.0, dt=1e-3, paths=2, seed=3)
    loop = c_in_the_loop(tank, 1e-3, tmp_path)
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
