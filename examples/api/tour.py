"""The whole pipeline from Python, with the public API only: model → gains → simulation → C.

Run ``python examples/api/tour.py agv OUT`` for the AGV (the paper's route: its 4-rule
operating-point model and the paper's observer, about 2 min) or
``python examples/api/tour.py pendulum OUT`` for a damped pendulum written here in a
few lines. Nothing is written unless ``OUT`` is given.
"""

from __future__ import annotations

import sys

import casadi as ca
import control
import numpy as np

import codegen
import toolbox
from toolbox.models import agv, agv_design_parameters
from toolbox.models.agv_lane_change import double_lane_change


def pendulum() -> toolbox.StochasticSystem:
    """A damped pendulum: sin p on |p| ≤ 1, matched actuator fault, sensor fault on the angle."""
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return toolbox.StochasticSystem(
        name="pendulum", states=ca.vertcat(p, q), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(q, -2.0 * ca.sin(p) - 0.5 * q + u + fa),
        diffusion=ca.vertcat(0, 0.02 * q), jump=ca.vertcat(0, 0.05 * q), output=p + fs,
        jump_intensity=0.1, region={"p": (-1.0, 1.0)},
    )  # fmt: skip


def pendulum_step(horizon: float = 4.0) -> toolbox.Scenario:
    """Track p = 0.2 rad with a constant actuator fault and a slow sensor fault."""
    return toolbox.Scenario(
        name="pendulum-step", horizon=horizon, dt=2e-3,
        desired=lambda t: (np.array([0.2, 0.0]), np.zeros(2)),
        f_a=lambda t: np.array([0.1]), f_s=lambda t: np.array([0.05 * np.sin(t)]),
        v_std=np.array([0.0, 0.1]), n_std=np.array([0.05]),
        x0=np.array([0.3, 0.0]), xhat0=np.zeros(2),
    )  # fmt: skip


def tracking_rms(metrics: dict) -> float:
    """The proposed loop's RMS tracking error (position for the AGV, first state otherwise)."""
    p = metrics["proposed"]
    return (p.get("rms_position_error_m") or p["rms_tracking_error"])["mean"]


def tour(plant_name: str, out: str | None = None, runs: int = 4, horizon: float = 4.0) -> dict:
    """Run every stage; returns what each produced (and writes into ``out`` only if given)."""
    if plant_name == "agv":
        plant = agv()  # (36)
        fm = toolbox.fuzzy_model(plant, mode="operating-points")  # the paper's 4 rules
        params = agv_design_parameters(gain_scheduling="scheduled")  # (41), the Vy, Vθ box
        scenario = double_lane_change(horizon=horizon)
    else:
        plant = pendulum()
        fm = toolbox.fuzzy_model(plant)  # exact sector model
        params = toolbox.DesignParameters(Q_T=[2.0, 1.0], observer_disk=(20.0, 20.0))
        scenario = pendulum_step(horizon)
    d = toolbox.design(fm, params)  # Theorem 3, certificates and the sampled check verified
    res = toolbox.simulate(d, scenario, runs=runs, seed=0)
    metrics = res.metrics()
    figures = res.plot(out and f"{out}/figures")
    # python-control: the loop at a frozen point, and its frequency response
    ctl = toolbox.controller_iosys(d.controller())
    loop = control.interconnect(
        [toolbox.plant_iosys(plant), ctl],
        inplist=[*plant.actuator_fault_names, *plant.sensor_fault_names,
                 *[s for s in ctl.input_labels if s.startswith("r[")]],
        outlist=[f"y[{k}]" for k in range(plant.n_outputs)],
    )  # fmt: skip
    z0 = np.concatenate([plant.nominal, np.zeros(2 * d.controller().n_aug - plant.n_states)])
    frozen = control.linearize(loop, z0, np.zeros(loop.ninputs))
    deployment = codegen.generate(d, out and f"{out}/c", dt=scenario.dt) if out else None
    return {"design": d, "metrics": metrics, "figures": figures, "frozen": frozen,
            "deployment": deployment}  # fmt: skip


if __name__ == "__main__":
    got = tour(sys.argv[1] if len(sys.argv) > 1 else "pendulum", *sys.argv[2:3])
    d, m = got["design"], got["metrics"]
    rms = tracking_rms(m)
    print(f"{d.system.name}: ρ = {d.rho:.4g}, {d.fuzzy.n_rules} rules, verified "
          f"({d.check.samples} samples); tracking RMS {rms:.3g}")  # fmt: skip
    print(f"frozen loop poles: max Re {np.linalg.eigvals(got['frozen'].A).real.max():.3g}")
    if got["deployment"] is not None:
        print(got["deployment"].summary())
