"""Exothermic reactor (exponential, Arrhenius), shifted to its operating point.

    Ṫ  = −a(T − T_j) + q·exp(−E/T)        reactor temperature (K)
    Ṫ_j = −b(T_j − T) + u + f_a            jacket, heated or cooled by u (K/s)

Operated at T* = 350 K; the jacket temperature and the input follow from the
equilibrium. A set-point change of +5 K.
"""

from __future__ import annotations

import casadi as ca

from toolbox.model.operating_point import deviation_model, find_operating_point
from toolbox.model.system import StochasticSystem
from toolbox.simulation.scenario import set_point_scenario

A, B, Q, E, T_STAR = 0.5, 1.0, 2.0e6, 5000.0, 350.0


def physical_system() -> StochasticSystem:
    T, Tj = ca.SX.sym("T"), ca.SX.sym("T_j")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="reactor", states=ca.vertcat(T, Tj), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(-A * (T - Tj) + Q * ca.exp(-E / T), -B * (Tj - T) + u + fa),
        diffusion=ca.vertcat(0.002 * (T - T_STAR), 0), jump=ca.vertcat(0.01 * (T - T_STAR), 0),
        output=ca.vertcat(T, Tj + fs), jump_intensity=0.1, region={"T": (335.0, 365.0)},
        nominal={"T": T_STAR},
        units={"T": "K", "T_j": "K", "u": "K/s", "f_a": "K/s", "f_s": "K"},
    )  # fmt: skip


def make_system() -> StochasticSystem:
    plant = physical_system()
    return deviation_model(
        plant, find_operating_point(plant, x={"T": T_STAR}, guess={"T_j": 340.0})
    )


def make_scenario(horizon: float = 30.0, dt: float = 2e-3):
    import numpy as np

    heat = Q * (np.exp(-E / (T_STAR + 5.0)) - np.exp(-E / T_STAR))
    return set_point_scenario(
        name="reactor-set-point", levels=[5.0, 5.0 - heat / A], ramp=(2.0, 8.0), horizon=horizon,
        dt=dt, v_std=[0.01, 0.0], n_std=[0.05, 0.05], fault_step=(1.0, 12.0), fault_sine=(0.3, 15.0),
        tracked=("T",), factory=f"{__file__}:make_scenario", settings={"horizon": horizon, "dt": dt},
    )  # fmt: skip
