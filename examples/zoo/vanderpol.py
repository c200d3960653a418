"""Van der Pol oscillator (polynomial, unstable origin): ẍ = μ(1 − x²)ẋ − x + u, μ = 1.

The cubic term x²ẋ makes x a premise variable on |x| ≤ 2. A set point x = 1.
The region also bounds the velocity, |ẋ| ≤ 3: the Jacobian of x²ẋ depends on ẋ,
and the certificate of the loop that runs needs it bounded (toolbox.synthesis.mismatch).
"""

from __future__ import annotations

import casadi as ca

from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import set_point_scenario

MU = 1.0


def make_system() -> StochasticSystem:
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="van-der-pol", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa,
        sensor_fault=fs, drift=ca.vertcat(v, MU * (1 - x**2) * v - x + u + fa),
        diffusion=ca.vertcat(0, 0.02 * v), jump=ca.vertcat(0, 0.05 * v), output=ca.vertcat(x, v + fs),
        jump_intensity=0.1, region={"x": (-2.0, 2.0), "v": (-3.0, 3.0)},
    )  # fmt: skip


def make_scenario(horizon: float = 20.0, dt: float = 2e-3):
    return set_point_scenario(
        name="vdp-set-point", levels=[1.0, 0.0], chain=(0, 1), ramp=(2.0, 5.0), horizon=horizon,
        dt=dt, v_std=[0.0, 0.02], n_std=[0.002, 0.002], fault_step=(0.3, 8.0), fault_sine=(0.05, 10.0),
        tracked=("x",), factory=f"{__file__}:make_scenario", settings={"horizon": horizon, "dt": dt},
    )  # fmt: skip
