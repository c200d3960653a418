"""A closed-loop simulation scenario: reference, faults, noise levels, horizon and initial states.

The paper's reference model (11) is ``dx_r = A_r x_r + B_r r``. To make ``x_r``
a consistent, drivable trajectory, the scenario starts from a desired
trajectory ``x_d(t)`` (built from the plant's kinematics) and inverts the
reference model: ``r = B_r⁻¹(ẋ_d − A_r x_d)``. With ``x_r(0) = x_d(0)`` the
reference model then reproduces ``x_d`` exactly (:func:`reference_input`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from toolbox.augmented.gains import smooth_step
from toolbox.errors import ToolboxError

__all__ = [
    "Scenario",
    "deviation_scenario",
    "finite_value",
    "reference_input",
    "set_point_scenario",
    "smooth_step",
    "smooth_step_derivatives",
]


def reference_input(
    trajectory: Callable[[float], tuple[np.ndarray, np.ndarray]],
    A_r: np.ndarray,
    B_r: np.ndarray,
) -> Callable[[float], np.ndarray]:
    """``r(t) = B_r⁻¹(ẋ_d(t) − A_r x_d(t))``: the input of (11) that reproduces ``x_d``.

    Parameters
    ----------
    trajectory : callable
        ``t → (x_d, ẋ_d)``.
    A_r, B_r : ndarray
        Reference model (11); ``B_r`` must be square and invertible.

    Returns
    -------
    Callable[[float], ndarray]
        ``t → r(t)``.

    Raises
    ------
    ToolboxError
        When ``B_r`` is not square or is singular.
    """
    A_r, B_r = np.atleast_2d(A_r), np.atleast_2d(B_r)
    if B_r.shape[0] != B_r.shape[1] or np.linalg.matrix_rank(B_r) < B_r.shape[0]:
        raise ToolboxError(
            f"reference_input: B_r (shape {B_r.shape}) must be square and invertible to "
            "reproduce a desired trajectory; give r(t) directly instead"
        )
    B_inv = np.linalg.inv(B_r)

    def r(t: float) -> np.ndarray:
        xd, dxd = trajectory(t)
        return B_inv @ (dxd - A_r @ xd)

    return r


def finite_value(name: str, t: float, value):
    """``value`` of the scenario's signal ``name`` at t, refused when it is not finite.

    Parameters
    ----------
    name : str
        The signal.
    t : float
        Time (s).
    value
        Its value.

    Returns
    -------

        ``value``.
    """
    if not np.all(np.isfinite(value)):
        raise ToolboxError(
            f"the scenario's {name}({t:g}) is {np.asarray(value).tolist()}, not finite: its "
            "signals must be finite over the whole horizon"
        )
    return value


@dataclass
class Scenario:
    """Everything a closed-loop run needs besides the design.

    Attributes
    ----------
    name : str
    horizon : float
        Final time t_f (s).
    dt : float
        Simulation step (s); the baseline samples y at the same step.
    desired : callable
        ``t → (x_d, ẋ_d)``, the trajectory the reference model reproduces.
    f_a, f_s : callable
        True faults ``t → (n_a,)``, ``t → (n_s,)``.
    v_std, n_std : ndarray
        Standard deviations of the process noise v (n,) and measurement noise n (p,).
    x0 : ndarray (n,)
        Initial plant state.
    xhat0 : ndarray (n,)
        Initial estimate of the plant states (fault states start at zero).
    description : dict
        Documented choices, written into metrics.json.
    factory : str
        ``"module:function"`` or ``"path.py:function"`` that rebuilds this
        scenario from ``settings`` (needed to run a campaign in other processes).
    settings : dict
        Keyword arguments of ``factory``.
    tracked : tuple of str or None
        States whose tracking errors the metrics report. Default: every state
        the desired trajectory moves (all states when it moves none).
    """

    name: str
    horizon: float
    dt: float
    desired: Callable[[float], tuple[np.ndarray, np.ndarray]]
    f_a: Callable[[float], np.ndarray]
    f_s: Callable[[float], np.ndarray]
    v_std: np.ndarray
    n_std: np.ndarray
    x0: np.ndarray
    xhat0: np.ndarray
    description: dict = field(default_factory=dict)
    factory: str = ""
    settings: dict = field(default_factory=dict)
    tracked: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not all(
            isinstance(v, int | float | np.number) and not isinstance(v, bool)
            for v in (self.dt, self.horizon)
        ):
            raise ToolboxError(
                f"scenario '{self.name}': dt and horizon must be numbers, got "
                f"dt = {self.dt!r}, horizon = {self.horizon!r}"
            )
        if not (
            np.isfinite(self.dt)
            and self.dt > 0
            and np.isfinite(self.horizon)
            and self.horizon > self.dt
        ):
            raise ToolboxError(
                f"scenario '{self.name}': need 0 < dt < horizon, got dt = {self.dt}, "
                f"horizon = {self.horizon}"
            )
        self.v_std = np.asarray(self.v_std, dtype=float)
        self.n_std = np.asarray(self.n_std, dtype=float)
        self.x0 = np.asarray(self.x0, dtype=float)
        self.xhat0 = np.asarray(self.xhat0, dtype=float)

    def check_for(self, n: int, p: int, n_a: int, n_s: int) -> None:
        """Refuse a scenario that does not fit a plant of ``n`` states, ``p`` outputs and
        ``n_a``, ``n_s`` faults: shapes, finite values, non-negative noise, and callables that
        answer at the start, the middle and the end of the horizon.

        Parameters
        ----------
        n : int
            The plant's states.
        p : int
            Its outputs.
        n_a : int
            Its actuator faults.
        n_s : int
            Its sensor faults.

        Raises
        ------
        ToolboxError
            Naming the field, what it holds and what the plant needs.
        """
        where = f"scenario '{self.name}'"
        for field_name, size in (("x0", n), ("xhat0", n), ("v_std", n), ("n_std", p)):
            v = getattr(self, field_name)
            if v.shape != (size,):
                raise ToolboxError(
                    f"{where}: {field_name} has shape {v.shape}; the plant needs ({size},)"
                )
            if not np.all(np.isfinite(v)):
                raise ToolboxError(f"{where}: {field_name} must be finite, got {v.tolist()}")
        for field_name in ("v_std", "n_std"):
            if np.any(getattr(self, field_name) < 0):
                raise ToolboxError(
                    f"{where}: {field_name} is a standard deviation and must be "
                    f"≥ 0, got {getattr(self, field_name).tolist()}"
                )
        for t in (0.0, 0.5 * self.horizon, self.horizon):
            xd, dxd = self._answer("desired", t, 2)
            self._answer_shape("desired", t, "x_d", xd, n)
            self._answer_shape("desired", t, "ẋ_d", dxd, n)
            self._answer_shape("f_a", t, "f_a", self._answer("f_a", t), n_a)
            self._answer_shape("f_s", t, "f_s", self._answer("f_s", t), n_s)

    def _answer(self, name: str, t: float, parts: int = 0):
        try:
            out = getattr(self, name)(t)
            return tuple(out) if parts else out
        except Exception as exc:  # the user's function: say which and when
            raise ToolboxError(
                f"scenario '{self.name}': {name}({t:g}) raised {type(exc).__name__}: {exc}"
            ) from exc

    def _answer_shape(self, name: str, t: float, what: str, value, size: int) -> None:
        try:
            arr = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.size != size:
            raise ToolboxError(
                f"scenario '{self.name}': {name}({t:g}) gives {what} = {value!r}; "
                f"the plant needs {size} number(s)"
            )
        if not np.all(np.isfinite(arr)):
            raise ToolboxError(
                f"scenario '{self.name}': {name}({t:g}) gives a non-finite {what} {arr.tolist()}"
            )

    def tracked_states(self, names: list[str]) -> list[str]:
        """The states whose tracking the metrics report (:attr:`tracked`, or the moving ones).

        Parameters
        ----------
        names : list[str]
            The plant's state names.

        Returns
        -------
        list[str]
        """
        if self.tracked is not None:
            unknown = [v for v in self.tracked if v not in names]
            if unknown:
                raise ToolboxError(
                    f"scenario '{self.name}': tracked states {unknown} are not states of the "
                    f"plant; its states are {names}"
                )
            return list(self.tracked)
        xd = np.stack([np.asarray(self.desired(t)[0], dtype=float)
                       for t in np.linspace(0.0, self.horizon, 51)])  # fmt: skip
        moving = [name for j, name in enumerate(names) if np.ptp(xd[:, j]) > 0]
        return moving or list(names)

    @property
    def n_steps(self) -> int:
        """Number of simulation steps."""
        return round(self.horizon / self.dt)


def smooth_step_derivatives(t: float, t0: float, t1: float) -> tuple[float, float, float]:
    """The quintic :func:`smooth_step` on ``[t0, t1]`` and its first two time derivatives.

    Parameters
    ----------
    t : float
        Time (s).
    t0 : float
        Start of the step.
    t1 : float
        End of the step.

    Returns
    -------
    tuple[float, float, float]
        The value and its two derivatives.
    """
    u = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    T = t1 - t0
    return (u**3 * (10 - 15 * u + 6 * u**2), 30 * u**2 * (1 - u) ** 2 / T,
            60 * u * (1 - u) * (1 - 2 * u) / T**2)  # fmt: skip


def set_point_scenario(
    *,
    name: str,
    levels,
    ramp: tuple[float, float],
    horizon: float,
    dt: float,
    v_std,
    n_std,
    fault_step: tuple[float, float] = (0.0, 0.0),
    fault_sine: tuple[float, float] = (0.0, 1.0),
    chain: tuple[int, int] | None = None,
    tracked: tuple[str, ...] | None = None,
    factory: str = "",
    settings: dict | None = None,
) -> Scenario:
    """A set-point change with an actuator-fault step and a sinusoidal sensor fault.

    The desired state moves from 0 to ``levels`` along a quintic smooth step over
    ``ramp``. ``chain = (i, j)`` makes state j the derivative of state i
    (position and velocity), so the pair stays consistent:
    ``x_d[j] = ẋ_d[i]``. The actuator fault is a step of ``fault_step = (size,
    time)`` with a 2-s quintic joint, the sensor fault ``a·sin(2πt/period)`` for
    ``fault_sine = (a, period)``. The plant and the observer start at 0.

    Parameters
    ----------
    name : str
        The scenario's name.
    levels : array_like
        The set point of every state.
    ramp : tuple[float, float]
        ``(t0, t1)`` of the smooth step.
    horizon : float
        The final time (s).
    dt : float
        The simulator's step (s).
    v_std : array_like
        Process-noise intensity per state.
    n_std : array_like
        Measurement-noise intensity per output.
    fault_step : tuple[float, float], optional
        ``(size, time)`` of the actuator-fault step.
    fault_sine : tuple[float, float], optional
        ``(a, period)`` of the sensor fault.
    chain : tuple[int, int], optional
        ``(i, j)``: state j is the derivative of state i.
    tracked : tuple[str, ...], optional
        The states whose tracking is reported.
    factory : str, optional
        The reference that rebuilds it, recorded in design.json.
    settings : dict, optional
        The settings it was called with, recorded too.

    Returns
    -------
    Scenario
    """
    levels = np.asarray(levels, dtype=float)
    n = levels.size
    t0, t1 = ramp

    def desired(t: float):
        s, ds, dds = smooth_step_derivatives(t, t0, t1)
        x, dx = levels * s, levels * ds
        if chain is not None:
            i, j = chain
            x[j], dx[j] = levels[i] * ds, levels[i] * dds
        return x, dx

    size, at = fault_step
    amp, period = fault_sine
    return Scenario(
        name=name, horizon=horizon, dt=dt, desired=desired,
        f_a=lambda t: np.array([size * float(smooth_step(t, at, at + 2.0))]),
        f_s=lambda t: np.array([amp * np.sin(2 * np.pi * t / period)]),
        v_std=np.asarray(v_std, dtype=float), n_std=np.asarray(n_std, dtype=float),
        x0=np.zeros(n), xhat0=np.zeros(n), tracked=tracked,
        description={"levels": levels.tolist(), "ramp_s": list(ramp), "fault_step": list(fault_step),
                     "fault_sine": list(fault_sine), "horizon_s": horizon, "dt_s": dt},
        factory=factory, settings=dict(settings or {}),
    )  # fmt: skip


def deviation_scenario(scenario: Scenario, point, factory: str = "") -> Scenario:
    """A scenario written in physical coordinates, in the deviation coordinates of ``point``.

    ``x_d(t) − x*(t)`` and ``ẋ_d(t) − ẋ*`` for the desired trajectory, ``x₀ − x*(0)``
    and ``x̂₀ − x*(0)`` for the initial states: for a trim
    (:class:`toolbox.model.operating_point.OperatingPoint` with a rate) the frame
    moves with ``x*(t) = x* + ẋ*t``. Faults and noise levels are unchanged.

    Parameters
    ----------
    scenario : Scenario
        In the physical coordinates of the plant that ``point`` shifts.
    point : OperatingPoint
    factory : str
        ``"module:function"`` that rebuilds the result (the campaign's other processes).

    Returns
    -------
    Scenario
    """
    rate = np.zeros_like(point.x) if point.rate is None else point.rate
    phys = scenario.desired

    def desired(t: float):
        xd, dxd = phys(t)
        return np.asarray(xd, dtype=float) - point.state_at(t), np.asarray(dxd, dtype=float) - rate

    moving = {k: v for k, v in zip(point.state_names, rate.tolist(), strict=True) if v}
    return Scenario(
        name=f"{scenario.name}@op", horizon=scenario.horizon, dt=scenario.dt, desired=desired,
        f_a=scenario.f_a, f_s=scenario.f_s, v_std=scenario.v_std, n_std=scenario.n_std,
        x0=scenario.x0 - point.state_at(0.0), xhat0=scenario.xhat0 - point.state_at(0.0),
        description={**scenario.description, "frame": {"operating_point": point.to_dict(),
                     "moving": moving}},
        factory=factory or scenario.factory, settings=dict(scenario.settings),
        tracked=scenario.tracked,
    )  # fmt: skip
