"""The AGV double-lane-change scenario: a consistent reference, the faults (37), the noise of (36)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolbox.errors import ToolboxError
from toolbox.models.agv_lane_change import LANE_CHANGE, double_lane_change
from toolbox.simulation.scenario import reference_input, smooth_step


@pytest.fixture(scope="module")
def scenario():
    return double_lane_change()


def test_smooth_step_joins_with_zero_slope():
    t = np.linspace(23.0, 27.0, 4001)
    s = smooth_step(t, 24.0, 26.0)
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) >= 0)
    slope = np.gradient(s, t)
    assert abs(slope[t.searchsorted(24.0)]) < 1e-5 and abs(slope[t.searchsorted(26.0) - 1]) < 1e-5


def test_faults_follow_equation_37(scenario):
    assert scenario.f_a(0.0)[0] == 0.15 and scenario.f_a(24.0)[0] == 0.15
    assert scenario.f_a(26.0)[0] == pytest.approx(0.1) and scenario.f_a(50.0)[0] == pytest.approx(
        0.1
    )
    assert 0.1 < scenario.f_a(25.0)[0] < 0.15
    for t in (0.0, 1.3, 2.5, 7.5, 33.0):
        assert scenario.f_s(t)[0] == pytest.approx(math.sin(0.2 * math.pi * t))


def test_noise_levels_follow_equation_36(scenario):
    assert np.allclose(scenario.v_std**2, [0, 0, 0, 0.1, 0.1, 0.1])
    assert np.allclose(scenario.n_std**2, [0.1, 0.1, 0.0])  # n₃ = 0 as in (38)


def test_desired_trajectory_is_kinematically_consistent(scenario):
    """ẋ_d is the derivative of x_d; Ẋ = Vx cos θ − Vy sin θ, Ẏ = Vx sin θ + Vy cos θ, θ̇ = Vθ."""
    h = 1e-4
    for t in np.linspace(0.5, 49.5, 60):
        xd, dxd = scenario.desired(t)
        fd = (scenario.desired(t + h)[0] - scenario.desired(t - h)[0]) / (2 * h)
        assert np.allclose(fd, dxd, atol=1e-5), (t, fd, dxd)
        _X, _Y, th, vx, vy, vth = xd
        assert dxd[0] == pytest.approx(vx * math.cos(th) - vy * math.sin(th), abs=1e-12)
        assert dxd[1] == pytest.approx(vx * math.sin(th) + vy * math.cos(th), abs=1e-12)
        assert dxd[2] == pytest.approx(vth, abs=1e-12)


def test_double_lane_change_shifts_one_lane_and_back(scenario):
    p = LANE_CHANGE
    end_first = p["first_change"] + p["duration"]
    assert scenario.desired(end_first + 1.0)[0][1] == pytest.approx(p["lane_width"], abs=1e-6)
    end_second = p["second_change"] + p["duration"]
    assert scenario.desired(end_second + 1.0)[0][1] == pytest.approx(0.0, abs=1e-6)
    assert scenario.desired(0.0)[0][1] == 0.0


def test_reference_input_reproduces_the_desired_trajectory(scenario):
    """Integrating (11) with r(t) from :func:`reference_input` returns x_d (A_r = −2I, B_r = 2I)."""
    A, B = -2.0 * np.eye(6), 2.0 * np.eye(6)
    r = reference_input(scenario.desired, A, B)
    xr, dt = scenario.desired(0.0)[0], 1e-3
    for k in range(12_000):  # RK4 over 12 s, through the first lane change
        t = k * dt
        f = lambda s, x: A @ x + B @ r(s)  # noqa: E731
        k1 = f(t, xr)
        k2 = f(t + dt / 2, xr + dt / 2 * k1)
        k3 = f(t + dt / 2, xr + dt / 2 * k2)
        k4 = f(t + dt, xr + dt * k3)
        xr = xr + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.allclose(xr, scenario.desired(12.0)[0], atol=1e-6)


def test_bad_scenario_input_is_rejected():
    with pytest.raises(ToolboxError, match="unknown lane-change setting"):
        double_lane_change(speed_kmh=50)
    with pytest.raises(ToolboxError, match="square and invertible"):
        reference_input(lambda t: (np.zeros(2), np.zeros(2)), -np.eye(2), np.ones((2, 1)))
    with pytest.raises(ToolboxError, match="0 < dt < horizon"):
        double_lane_change(dt=0.0)
