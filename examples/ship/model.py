"""Second example plant: ship heading with Norrbin's nonlinear manoeuvring model.

    ψ̇ = r
    ṙ = −(r + a·r³)/T + (K/T)(δ + f_a)          (cubic yaw damping, rudder fault f_a)
    y = [ψ, r + f_s]                             (compass, rate gyro with bias f_s)

with multiplicative wave noise 0.02·r dw on the yaw rate and yaw jumps 0.05·r dp
(slamming) at λ = 0.2 /s. Parameters of a small cargo ship (K = 0.5 /s,
T = 10 s, a = 10 s²). The nonlinearity is the cubic damping r³, which the
fuzzy model turns into the sector of r² on the region |r| ≤ 0.3 rad/s.

The sensor fault sits on the rate gyro, not on the compass: a compass bias
is structurally invisible (a heading offset gives the same measurement, the
PBH check names the mode), while a gyro bias is seen against ψ̇ of the
compass (docs/ship.md).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import Scenario, smooth_step

PARAMETERS = {"K": 0.5, "T": 10.0, "a": 10.0, "lambda": 0.2}


def make_system() -> StochasticSystem:
    """The Norrbin ship-heading plant as a StochasticSystem."""
    K, T, a = PARAMETERS["K"], PARAMETERS["T"], PARAMETERS["a"]
    psi, r = ca.SX.sym("psi"), ca.SX.sym("r")
    delta, fa, fs = ca.SX.sym("delta"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="ship",
        states=ca.vertcat(psi, r),
        inputs=delta,
        actuator_fault=fa,
        sensor_fault=fs,
        drift=ca.vertcat(r, -(r + a * r**3) / T + K / T * (delta + fa)),
        diffusion=ca.vertcat(0, 0.02 * r),
        jump=ca.vertcat(0, 0.05 * r),
        output=ca.vertcat(psi, r + fs),
        jump_intensity=PARAMETERS["lambda"],
        region={"r": (-0.3, 0.3)},
        units={"psi": "rad", "r": "rad/s", "delta": "rad", "f_a": "rad", "f_s": "rad/s"},
    )


def make_scenario(
    horizon: float = 120.0,
    dt: float = 0.01,
    course_change_deg: float = 30.0,
    change_start: float = 20.0,
    change_duration: float = 30.0,
) -> Scenario:
    """A 30° course change, a rudder bias of 2° from 60 s and a drifting gyro bias.

    The desired heading is a quintic smooth step, so ψ_d and r_d = ψ̇_d are
    consistent; the reference model (11) reproduces them through
    :func:`toolbox.simulation.scenario.reference_input`.
    """
    dpsi = math.radians(course_change_deg)
    t0, t1 = change_start, change_start + change_duration

    def desired(t: float):
        s = float(smooth_step(t, t0, t1))
        u = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        ds = 30.0 * u**2 * (1 - u) ** 2 / (t1 - t0)
        dds = 60.0 * u * (1 - u) * (1 - 2 * u) / (t1 - t0) ** 2
        return np.array([dpsi * s, dpsi * ds]), np.array([dpsi * ds, dpsi * dds])

    return Scenario(
        name="ship-course-change",
        horizon=horizon,
        dt=dt,
        desired=desired,
        f_a=lambda t: np.array([math.radians(2.0) * float(smooth_step(t, 60.0, 62.0))]),
        f_s=lambda t: np.array([0.005 * math.sin(2 * math.pi * t / 40.0)]),
        v_std=np.array([0.0, 0.002]),
        n_std=np.array([0.005, 0.0005]),
        x0=np.array([math.radians(5.0), 0.0]),
        xhat0=np.zeros(2),
        tracked=("psi",),  # the heading is the tracked output; r follows from it
        description={
            "course_change_deg": course_change_deg,
            "change_start_s": change_start,
            "change_duration_s": change_duration,
            "horizon_s": horizon,
            "dt_s": dt,
            "faults": "f_a: 2° rudder bias from 60 s (2-s quintic ramp); "
            "f_s = 0.005 sin(2πt/40) rad/s on the rate gyro",
            "noise": "v_r ~ N(0, 0.002²) held per step; n ~ N(0, 0.005²) on the compass, "
            "N(0, 0.0005²) on the gyro",
            "initial": "ψ(0) = 5°, r(0) = 0; the observer starts at 0",
        },
        factory=f"{__file__}:make_scenario",
        settings={
            "horizon": horizon,
            "dt": dt,
            "course_change_deg": course_change_deg,
            "change_start": change_start,
            "change_duration": change_duration,
        },
    )
