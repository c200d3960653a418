"""Hardening spring (polynomial, stiff): ẍ = −(k x + k₃ x³)/m − (c/m) ẋ + (u + f_a)/m.

A stiff spring (k = 40 N/m, k₃ = 20 N/m³, m = 1 kg): holding x = 0.8 m takes a
force of 42 N, which a pure state feedback on the error cannot supply.
"""

from __future__ import annotations

import casadi as ca

from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import set_point_scenario

K, K3, C, M = 40.0, 20.0, 1.0, 1.0


def make_system() -> StochasticSystem:
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("F"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="hardening-spring", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa,
        sensor_fault=fs, drift=ca.vertcat(v, -(K * x + K3 * x**3) / M - C / M * v + (u + fa) / M),
        diffusion=ca.vertcat(0, 0.02 * v), jump=ca.vertcat(0, 0.05 * v), output=ca.vertcat(x, v + fs),
        jump_intensity=0.1, region={"x": (-1.5, 1.5)},
        units={"x": "m", "v": "m/s", "F": "N", "f_a": "N", "f_s": "m/s"},
    )  # fmt: skip


def make_scenario(horizon: float = 20.0, dt: float = 1e-3):
    return set_point_scenario(
        name="spring-set-point", levels=[0.8, 0.0], chain=(0, 1), ramp=(2.0, 4.0),
        horizon=horizon, dt=dt, v_std=[0.0, 0.02], n_std=[0.002, 0.002], fault_step=(5.0, 8.0),
        fault_sine=(0.05, 10.0), tracked=("x",), factory=f"{__file__}:make_scenario",
        settings={"horizon": horizon, "dt": dt},
    )  # fmt: skip
