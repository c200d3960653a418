"""The autonomous ground vehicle (AGV) of the paper, eq. (36)."""

from __future__ import annotations

import math

import casadi as ca

from toolbox.model.system import StochasticSystem

__all__ = ["AGV_PARAMETERS", "AGV_SCHEDULING_BOUNDS", "agv", "agv_design_parameters", "agv_frame"]

#: Physical parameters of (36): mass, yaw inertia, cornering stiffnesses, axle distances, λ.
AGV_PARAMETERS: dict[str, float] = {
    "m": 1280.0,  # kg
    "Iz": 2500.0,  # kg m^2
    "Caf": 3.0e4,  # N/rad
    "Car": 3.0e4,  # N/rad
    "lf": 1.22,  # m
    "lr": 1.2,  # m
    "lambda": 0.1,  # 1/s, Poisson intensity
}

#: The box of the AGV's non-premise states Vy (m/s) and Vθ (rad/s) that its design files use:
#: the largest lateral speed and yaw rate a lane change at 10–20 m/s sees.
AGV_SCHEDULING_BOUNDS: dict[str, tuple[float, float]] = {"Vy": (-2.0, 2.0), "Vtheta": (-1.0, 1.0)}


def agv(
    parameters: dict[str, float] | None = None,
    vx_range: tuple[float, float] = (10.0, 20.0),
    theta_range: tuple[float, float] = (-math.pi / 4, math.pi / 4),
    nominal_speed: float = 15.0,
    input_bounds: dict[str, tuple[float, float]] | None = None,
) -> StochasticSystem:
    """Build the AGV of eq. (36) as a :class:`StochasticSystem`.

    States ``x = [X, Y, theta, Vx, Vy, Vtheta]``, inputs ``u = [delta_f, delta_b]``,
    system fault ``f_a`` (a bias on the steering angle), sensor fault ``f_s``
    entering the GPS output through ``S = [1, 0.05, 0.05]ᵀ``.

    Parameters
    ----------
    parameters : dict, optional
        Overrides of :data:`AGV_PARAMETERS`.
    vx_range, theta_range : tuple of float
        Modelling region (the paper's operating points span Vx ∈ [10, 20], θ ∈ [−π/4, π/4]).
    nominal_speed : float
        Vx at the nominal operating point (the paper leaves it out; mid-range).
    input_bounds : dict, optional
        Ranges of δ_f and δ_b (rad), for a certificate of the loop that runs
        (:class:`StochasticSystem`); the paper gives none.

    Returns
    -------
    StochasticSystem
        Plant (1) with the drift, diffusion ``0.01(Vx, Vy, Vθ)``, jump
        ``(0.1Vx, 0.01Vy, 0.01Vθ)`` and output of (36).
    """
    p = dict(AGV_PARAMETERS)
    if parameters:
        unknown = set(parameters) - set(p)
        if unknown:
            from toolbox.errors import ModelError

            raise ModelError(f"unknown AGV parameter(s) {sorted(unknown)}; known: {sorted(p)}")
        p.update({k: float(v) for k, v in parameters.items()})
    m, iz, caf, car, lf, lr = (p[k] for k in ("m", "Iz", "Caf", "Car", "lf", "lr"))

    X, Y, th, vx, vy, vth = (ca.SX.sym(n) for n in ("X", "Y", "theta", "Vx", "Vy", "Vtheta"))
    df, db = ca.SX.sym("delta_f"), ca.SX.sym("delta_b")
    fa, fs = ca.SX.sym("f_a"), ca.SX.sym("f_s")
    steer = df + fa  # the system fault biases the front steering angle
    drift = ca.vertcat(
        vx * ca.cos(th) - vy * ca.sin(th),
        vx * ca.sin(th) + vy * ca.cos(th),
        vth,
        vy * vth + 2 * caf * (lf * vth + vy) / (m * vx) * steer - 2 * (caf + car) / m * db,
        -vx * vth
        + 2 / m * (-caf * (lf * vth + vy) / vx + car * (lr * vth - vy) / vx)
        + 2 * caf / m * steer,
        -2 / iz * (lf * caf * (lf * vth + vy) / vx + lr * car * (lr * vth - vy) / vx)
        + 2 * lf * caf / iz * steer,
    )
    zero = ca.SX(0)
    diffusion = ca.vertcat(zero, zero, zero, 0.01 * vx, 0.01 * vy, 0.01 * vth)
    jump = ca.vertcat(zero, zero, zero, 0.1 * vx, 0.01 * vy, 0.01 * vth)
    output = ca.vertcat(X, Y, th) + ca.DM([1.0, 0.05, 0.05]) * fs
    return StochasticSystem(
        name="agv",
        states=ca.vertcat(X, Y, th, vx, vy, vth),
        inputs=ca.vertcat(df, db),
        actuator_fault=fa,
        sensor_fault=fs,
        drift=drift,
        diffusion=diffusion,
        jump=jump,
        output=output,
        jump_intensity=p["lambda"],
        region={"Vx": vx_range, "theta": theta_range},
        nominal={"Vx": nominal_speed},
        input_bounds=input_bounds,
    )


def agv_frame(plant: StochasticSystem | None = None) -> StochasticSystem:
    """The AGV of :func:`agv` in deviation coordinates about its straight run.

    The trim ``θ = Vy = Vθ = 0``, ``Y = 0``, Vx at the plant's nominal speed, with
    the rear steering balancing the mean jump of Vx, and X moving at that speed
    (:func:`toolbox.find_operating_point` with ``moving=("X",)``): δX = X − Ẋ*t. The
    region is centred there (δVx ∈ [−5, 5] by default), so level sets of V fit in
    it. The noise 0.01·Vx and the jump 0.1·Vx do not vanish at the trim: additive
    noise, so ρ bounds (15) with a noise floor (docs/synthesis.md).

    Parameters
    ----------
    plant : StochasticSystem, optional
        An AGV from :func:`agv` (its region, nominal speed, input bounds); default ``agv()``.

    Returns
    -------
    StochasticSystem
        ``agv@op``, whose :attr:`operating_point` holds the trim and its rate.
    """
    from toolbox.model.operating_point import deviation_model, find_operating_point

    plant = agv() if plant is None else plant
    speed = float(plant.nominal[plant.state_index("Vx")])
    trim = {"Y": 0.0, "theta": 0.0, "Vx": speed, "Vy": 0.0, "Vtheta": 0.0}
    return deviation_model(plant, find_operating_point(plant, x=trim, moving=("X",)))


def agv_design_parameters(**overrides):
    """The AGV's design parameters: the paper's weights (41) and its scheduling box.

    What the AGV's design files (``examples/agv/design*.toml``) set beyond the
    defaults, which hold for any plant: ``Q_T = diag(2I₃, I₃)``, the box of
    Vy and Vθ, :data:`AGV_SCHEDULING_BOUNDS`, on which the rule matrices of the
    sector model depend although the region does not bound them, the
    paper's controller (14) without feedforward, and plant and observer at one
    point (``memberships = "shared"``): with the observer at x̂ no certified
    point exists (docs/synthesis.md), so the AGV's certificate does not cover
    the loop that runs (the committed AGV designs). The paper's weights are in the
    AGV's own units, so ``scaling = "none"``, and its index weighs every channel of ṽ by 1
    (``noise_levels = "unit"``). The paper's route takes the observer gains of the
    min-ρ point (``observer_objective = "none"``).

    Parameters
    ----------
    **overrides
        Other :class:`toolbox.synthesis.parameters.DesignParameters` fields.

    Returns
    -------
    DesignParameters
    """
    from toolbox.augmented.faults import FaultModelSpec
    from toolbox.synthesis.parameters import DesignParameters

    base = {
        "Q_T": [2.0, 2.0, 2.0, 1.0, 1.0, 1.0],
        "scheduling_bounds": dict(AGV_SCHEDULING_BOUNDS),
        "fault_leak": (1.0, 0.95),
        "gain_scheduling": "pdc",
        "feedforward": False,
        "memberships": "shared",
        "scaling": "none",
        "noise_levels": "unit",
        "observer_objective": "none",
        "lyapunov_structure": "diagonal",
        # the AGV's rates and times in seconds, as its design files have them
        "step1_decay": 0.1,
        "observer_disk": (50.0, 50.0),
        "reference_A": -2.0,
        "reference_B": 2.0,
        "virtual_A": -1.0,
        "faults": FaultModelSpec(),
    }
    return DesignParameters(**{**base, **overrides})
