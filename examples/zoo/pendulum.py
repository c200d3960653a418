"""Inverted pendulum (trigonometric, open-loop unstable): θ̈ = (g/l) sin θ − b θ̇ + u/(m l²).

Torque u in N·m, a motor bias f_a; an encoder on θ and a rate gyro with a bias f_s. Multiplicative noise and
jumps on the rate. Swing from upright to θ = 0.5 rad.
"""

from __future__ import annotations

import casadi as ca

from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import set_point_scenario

G, L, B, M = 9.81, 1.0, 0.5, 1.0


def make_system() -> StochasticSystem:
    th, w = ca.SX.sym("theta"), ca.SX.sym("omega")
    u, fa, fs = ca.SX.sym("tau"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="inverted-pendulum", states=ca.vertcat(th, w), inputs=u, actuator_fault=fa,
        sensor_fault=fs, drift=ca.vertcat(w, G / L * ca.sin(th) - B * w + (u + fa) / (M * L**2)),
        diffusion=ca.vertcat(0, 0.02 * w), jump=ca.vertcat(0, 0.05 * w), output=ca.vertcat(th, w + fs),
        jump_intensity=0.1, region={"theta": (-1.0, 1.0)},
        units={"theta": "rad", "omega": "rad/s", "tau": "N·m", "f_a": "N·m", "f_s": "rad/s"},
    )  # fmt: skip


def make_scenario(horizon: float = 20.0, dt: float = 2e-3):
    return set_point_scenario(
        name="pendulum-swing", levels=[0.5, 0.0], chain=(0, 1), ramp=(2.0, 4.0),
        horizon=horizon, dt=dt, v_std=[0.0, 0.02], n_std=[0.002, 0.002], fault_step=(0.5, 8.0),
        fault_sine=(0.05, 10.0), tracked=("theta",), factory=f"{__file__}:make_scenario",
        settings={"horizon": horizon, "dt": dt},
    )  # fmt: skip
