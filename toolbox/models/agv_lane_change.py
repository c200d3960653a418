"""The AGV double-lane-change scenario of Section IV, with the faults (37) and noise of (36).

The paper leaves out the reference input r(t), the speed, the step and the
initial states; the values chosen here are documented in
``docs/simulation.md`` and written into ``metrics.json``.

Desired trajectory (kinematically consistent, ``Vy = 0``): constant speed U,
heading ``θ_d(t) = θ_m [b((t − t₁)/T) − b((t − t₂)/T)]`` with the bump
``b(s) = sin⁴(πs)`` on ``[0, 1]`` (zero, with zero first and second
derivatives, outside), ``Ẋ_d = U cos θ_d``, ``Ẏ_d = U sin θ_d``,
``Vθ_d = θ̇_d``. θ_m is set so that each manoeuvre shifts the vehicle by one
lane width D. r(t) follows from :func:`toolbox.simulation.scenario.reference_input`.
"""

from __future__ import annotations

import math

import numpy as np

from toolbox.simulation.scenario import Scenario, smooth_step

__all__ = ["LANE_CHANGE", "double_lane_change", "double_lane_change_frame"]

#: The scenario's documented choices (the paper gives none of these).
LANE_CHANGE: dict[str, float] = {
    "speed": 15.0,  # m/s, mid-range of the model's Vx ∈ [10, 20]
    "lane_width": 3.5,  # m
    "duration": 5.0,  # s per lane change
    "first_change": 5.0,  # s ("the turn around command ... at 5 s", Fig. 6)
    "second_change": 32.0,  # s, after the f_a step of 24-26 s
    "horizon": 50.0,  # s
    "dt": 0.001,  # s; measurement noise is held per step, so Δt sets its spectral density σ²Δt
    "initial_lateral_offset": 1.0,  # m, Y(0)
    "initial_speed": 14.0,  # m/s, Vx(0)
}


def _bump(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``b = sin⁴(πs)`` on [0, 1] and its first two derivatives in s."""
    inside = (s >= 0) & (s <= 1)
    a = math.pi * np.clip(s, 0.0, 1.0)
    sn, cs = np.sin(a), np.cos(a)
    b = sn**4
    db = 4 * math.pi * sn**3 * cs
    ddb = 4 * math.pi**2 * (3 * sn**2 * cs**2 - sn**4)
    return (np.where(inside, v, 0.0) for v in (b, db, ddb))


def _bump_scalar(s: float) -> tuple[float, float, float]:
    """:func:`_bump` at one point, with math instead of numpy (it runs once per time step)."""
    if not 0.0 <= s <= 1.0:
        return 0.0, 0.0, 0.0
    sn, cs = math.sin(math.pi * s), math.cos(math.pi * s)
    return sn**4, 4 * math.pi * sn**3 * cs, 4 * math.pi**2 * (3 * sn**2 * cs**2 - sn**4)


class _Trajectory:
    """``t → (x_d, ẋ_d)`` of the double lane change, positions integrated on a fine grid."""

    def __init__(self, p: dict[str, float]):
        self.p = p
        T, U = p["duration"], p["speed"]
        # ∫ b = 3/8; θ_m from the small-angle shift, then refined on the exact integral
        self.theta_m = p["lane_width"] / (U * T * 3.0 / 8.0)
        end = max(p["horizon"], p["second_change"] + T) + 1.0
        grid = np.arange(0.0, end, 1e-4)
        for _ in range(3):
            self.grid, self.X, self.Y = grid, *self._integrate(grid)
            first = self.Y[np.searchsorted(grid, p["first_change"] + T)]
            self.theta_m *= p["lane_width"] / first

    def heading(self, t):
        p, T = self.p, self.p["duration"]
        b1, d1, dd1 = _bump((np.asarray(t) - p["first_change"]) / T)
        b2, d2, dd2 = _bump((np.asarray(t) - p["second_change"]) / T)
        m = self.theta_m
        return m * (b1 - b2), m * (d1 - d2) / T, m * (dd1 - dd2) / T**2

    def _integrate(self, grid):
        th, _, _ = self.heading(grid)
        U, h = self.p["speed"], grid[1] - grid[0]
        vx, vy = U * np.cos(th), U * np.sin(th)
        X = np.concatenate([[0.0], np.cumsum(0.5 * h * (vx[1:] + vx[:-1]))])
        Y = np.concatenate([[0.0], np.cumsum(0.5 * h * (vy[1:] + vy[:-1]))])
        return X, Y

    def heading_at(self, t: float) -> tuple[float, float, float]:
        """:meth:`heading` at one time."""
        p, T, m = self.p, self.p["duration"], self.theta_m
        b1 = _bump_scalar((t - p["first_change"]) / T)
        b2 = _bump_scalar((t - p["second_change"]) / T)
        return m * (b1[0] - b2[0]), m * (b1[1] - b2[1]) / T, m * (b1[2] - b2[2]) / T**2

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        th, dth, ddth = self.heading_at(float(t))
        U = self.p["speed"]
        X, Y = np.interp(t, self.grid, self.X), np.interp(t, self.grid, self.Y)
        xd = np.array([X, Y, th, U, 0.0, dth])
        dxd = np.array([U * math.cos(th), U * math.sin(th), dth, 0.0, 0.0, ddth])
        return xd, dxd


def _f_a(t: float) -> np.ndarray:
    """f_a of (37): 0.15 up to 24 s, 0.1 from 26 s, joined by :func:`smooth_step`."""
    return np.array([0.15 - 0.05 * float(smooth_step(t, 24.0, 26.0))])


def _f_s(t: float) -> np.ndarray:
    """f_s of (37): sin(0.2πt)."""
    return np.array([math.sin(0.2 * math.pi * t)])


def double_lane_change(**overrides: float) -> Scenario:
    """The AGV double lane change with faults (37) and the noise of (36).

    Parameters
    ----------
    **overrides
        Any key of :data:`LANE_CHANGE` (e.g. ``horizon=10`` for a short run).

    Returns
    -------
    Scenario
        v: variance 0.1 on the three velocity rows (v₁..₃); n: variance 0.1 on X
        and Y, 0 on θ (n₃ = 0, as in (38)). The Wiener and Poisson terms are the
        plant's own (:func:`toolbox.models.agv.agv`). The observer starts on the
        desired trajectory with zero fault estimates, so the initial estimation
        error is the initial lateral offset, the speed error and the faults.
    """
    unknown = set(overrides) - set(LANE_CHANGE)
    if unknown:
        from toolbox.errors import ToolboxError

        raise ToolboxError(
            f"unknown lane-change setting(s) {sorted(unknown)}; known: {sorted(LANE_CHANGE)}"
        )
    p = {**LANE_CHANGE, **{k: float(v) for k, v in overrides.items()}}
    traj = _Trajectory(p)
    xd0, _ = traj(0.0)
    x0 = xd0.copy()
    x0[1] = p["initial_lateral_offset"]
    x0[3] = p["initial_speed"]
    sd = math.sqrt(0.1)
    return Scenario(
        name="agv-double-lane-change",
        horizon=p["horizon"],
        dt=p["dt"],
        desired=traj,
        f_a=_f_a,
        f_s=_f_s,
        v_std=np.array([0.0, 0.0, 0.0, sd, sd, sd]),
        n_std=np.array([sd, sd, 0.0]),
        x0=x0,
        xhat0=xd0,
        description={
            **p,
            "heading_amplitude_rad": traj.theta_m,
            "faults": "f_a = 0.15 (t ≤ 24 s), 0.1 (t ≥ 26 s), quintic joint; f_s = sin(0.2πt)",
            "noise": "v₄..₆ ~ N(0, 0.1), n₁, n₂ ~ N(0, 0.1), n₃ = 0, drawn per step and held",
        },
        factory="toolbox.models.agv_lane_change:double_lane_change",
        settings=dict(overrides),
    )


def double_lane_change_frame(**overrides: float) -> Scenario:
    """:func:`double_lane_change` in the moving frame of :func:`toolbox.models.agv.agv_frame`.

    The same run: the desired trajectory and the initial states less the trim
    ``x*(t)`` (X − 15t, Vx − 15), for a design of ``agv_frame()``.

    Parameters
    ----------
    **overrides
        Settings of :func:`double_lane_change`.

    Returns
    -------
    Scenario
    """
    from toolbox.models.agv import agv_frame
    from toolbox.simulation.scenario import deviation_scenario

    return deviation_scenario(double_lane_change(**overrides), agv_frame().operating_point,
                              "toolbox.models.agv_lane_change:double_lane_change_frame")  # fmt: skip
