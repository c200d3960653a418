"""Tank with a valve (square root, away from the origin): ḣ = q − a√h, q̇ = (u − q)/τ.

Written in physical units and shifted to the operating point of a 4-m level
(toolbox.find_operating_point, toolbox.deviation_model). A level change of +1 m.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolbox.model.operating_point import deviation_model, find_operating_point
from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import set_point_scenario

A, TAU, LEVEL = 0.5, 0.5, 4.0


def physical_system() -> StochasticSystem:
    h, q = ca.SX.sym("h"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    q_star = A * np.sqrt(LEVEL)
    return StochasticSystem(
        name="tank", states=ca.vertcat(h, q), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(q - A * ca.sqrt(h), (u + fa - q) / TAU),
        diffusion=ca.vertcat(0, 0.02 * (q - q_star)), jump=ca.vertcat(0, 0.05 * (q - q_star)),
        output=ca.vertcat(h, q + fs), jump_intensity=0.1, region={"h": (1.0, 7.0)}, nominal={"h": LEVEL},
        units={"h": "m", "q": "m³/s", "u": "m³/s", "f_a": "m³/s", "f_s": "m³/s"},
    )  # fmt: skip


def make_system() -> StochasticSystem:
    plant = physical_system()
    return deviation_model(plant, find_operating_point(plant, y={0: LEVEL}, guess={"q": 1.0}))


def make_scenario(horizon: float = 30.0, dt: float = 2e-3):
    dq = A * np.sqrt(LEVEL + 1.0) - A * np.sqrt(LEVEL)  # the inflow at the new level
    return set_point_scenario(
        name="tank-level-change", levels=[1.0, dq], ramp=(2.0, 8.0), horizon=horizon, dt=dt,
        v_std=[0.0, 0.005], n_std=[0.002, 0.001], fault_step=(0.1, 12.0), fault_sine=(0.05, 15.0),
        tracked=("h",), factory=f"{__file__}:make_scenario", settings={"horizon": horizon, "dt": dt},
    )  # fmt: skip
