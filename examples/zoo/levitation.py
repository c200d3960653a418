"""Magnetic levitation (rational, open-loop unstable), about its operating point.

    ẋ = v,   v̇ = g − (k/m)·u/x²       (x the gap in mm, u the squared coil current in A²)

A steel ball held at a 20 mm gap; written in physical units and shifted to the
equilibrium of that gap. A gap change of +2 mm. The input matrix varies by 80%
over the region, so the certificate of the loop that runs (observer at x̂)
needs the coil's range, 0 ≤ u ≤ U_MAX: the mismatch (g(x) − g(x̂))u is then
bounded by the slope of g times the command (toolbox.synthesis.mismatch).
"""

from __future__ import annotations

import casadi as ca

from toolbox.model.operating_point import deviation_model, find_operating_point
from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import set_point_scenario

G, K, M, GAP = 9810.0, 1.0e5, 0.05, 20.0  # mm/s², k in mm³·kg/(s²·A²), kg, mm
U_MAX = 6.0  # A²: the coil's limit (2.45 A); a squared current is never negative


def physical_system() -> StochasticSystem:
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="maglev", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, G - K / M * (u + fa) / x**2),
        diffusion=ca.vertcat(0, 0.02 * v), jump=ca.vertcat(0, 0.05 * v), output=ca.vertcat(x, v + fs),
        jump_intensity=0.1, region={"x": (12.0, 28.0)}, nominal={"x": GAP},
        input_bounds={"u": (0.0, U_MAX)},
        units={"x": "mm", "v": "mm/s", "u": "A²", "f_a": "A²", "f_s": "mm/s"},
    )  # fmt: skip


def make_system() -> StochasticSystem:
    plant = physical_system()
    return deviation_model(plant, find_operating_point(plant, x={"x": GAP, "v": 0.0}))


def make_scenario(horizon: float = 10.0, dt: float = 5e-4):
    return set_point_scenario(
        name="maglev-gap-change", levels=[2.0, 0.0], chain=(0, 1), ramp=(1.0, 2.0),
        horizon=horizon, dt=dt, v_std=[0.0, 0.1], n_std=[0.01, 0.01], fault_step=(0.05, 4.0),
        fault_sine=(1.0, 5.0), tracked=("x",), factory=f"{__file__}:make_scenario",
        settings={"horizon": horizon, "dt": dt},
    )  # fmt: skip
