"""Operating points and deviation coordinates of a plant (1) written in physical coordinates.

The fuzzy model (2) needs ``f(0) = 0``: the origin must be an equilibrium. A plant
written in physical units has its equilibrium elsewhere, at ``(x*, u*)`` with
``f(x*) + g(x*)u* = 0``. :func:`find_operating_point` solves for it (given some
of x*, u*, or the output y* to hold), :func:`deviation_model` shifts the plant
symbolically to ``δx = x − x*``, ``δu = u − u*``, ``δy = y − y*``, and cancels
the constant exactly. The shifted system remembers its operating point
(:attr:`toolbox.model.system.StochasticSystem.operating_point`), so results can
be mapped back to physical units (:meth:`OperatingPoint.physical_input`, the
figures, the generated C).

Noise and jumps need not vanish at the operating point. Where ``h(x*)`` or
``o(x*)`` is not zero, the shifted plant has additive noise, which (2) cannot
represent and whose energy is not finite: the equilibrium is then one of the
mean, ``f(x*) + g(x*)u* + λo(x*) = 0``, and the design certifies (15) with a
noise floor, ``E∫|z|² ≤ V(x̃₀) + ρE∫|ṽ|² + c₀T`` (docs/synthesis.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from toolbox.arguments import checked
from toolbox.errors import ModelError
from toolbox.model.system import TIME_UNITS, StochasticSystem, floor_values

__all__ = ["OperatingPoint", "deviation_model", "find_operating_point"]

_TOL = 1e-9  # equilibrium residual, relative to the size of the terms that cancel


@dataclass(frozen=True)
class OperatingPoint:
    """An equilibrium ``(x*, u*)`` of a plant and its output ``y* = c(x*)``, or a trim.

    A trim moves along states that no term of the plant depends on (a position
    that only integrates a speed, :func:`find_operating_point` ``moving=``):
    ``x*(t) = x* + ẋ*t`` with ``ẋ*`` the mean drift there, nonzero only on those
    states, and ``y*(t) = y* + ẏ*t``. The shifted plant is the same at every t.

    Attributes
    ----------
    x, u, y : ndarray
        State, input and fault-free output at the equilibrium (at t = 0 for a trim).
    state_names, input_names : tuple of str
    rate, output_rate : ndarray or None
        ``ẋ*`` and ``ẏ* = (∂c/∂x)ẋ*`` of a trim; None for an equilibrium.
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    rate: np.ndarray | None = None
    output_rate: np.ndarray | None = None

    def state_at(self, t=0.0) -> np.ndarray:
        """``x*(t)``; rows for an array of times.

        Parameters
        ----------
        t : float or ndarray, optional
            Time (s), or an array of times.

        Returns
        -------
        ndarray
        """
        t = np.asarray(t, dtype=float)[..., None]
        return self.x + t * (0.0 if self.rate is None else self.rate)

    def output_at(self, t=0.0) -> np.ndarray:
        """``y*(t)``; rows for an array of times.

        Parameters
        ----------
        t : float or ndarray, optional
            Time (s), or an array of times.

        Returns
        -------
        ndarray
        """
        t = np.asarray(t, dtype=float)[..., None]
        return self.y + t * (0.0 if self.output_rate is None else self.output_rate)

    def physical_state(self, dx: np.ndarray, t=0.0) -> np.ndarray:
        """``x = x*(t) + δx`` (rows of δx; t broadcast against them).

        Parameters
        ----------
        dx : ndarray
            Deviations δx, a row per point.
        t : float or ndarray, optional
            Time (s), broadcast against the rows.

        Returns
        -------
        ndarray
        """
        return np.asarray(dx) + self.state_at(t)

    def physical_input(self, du: np.ndarray) -> np.ndarray:
        """``u = u* + δu`` (rows of δu).

        Parameters
        ----------
        du : ndarray
            Deviations δu, a row per point.

        Returns
        -------
        ndarray
        """
        return np.asarray(du) + self.u

    def deviation_output(self, y: np.ndarray, t=0.0) -> np.ndarray:
        """``δy = y − y*(t)`` (rows of y).

        Parameters
        ----------
        y : ndarray
            Physical outputs, a row per point.
        t : float or ndarray, optional
            Time (s), broadcast against the rows.

        Returns
        -------
        ndarray
        """
        return np.asarray(y) - self.output_at(t)

    def to_dict(self) -> dict:
        """JSON-ready form.

        Returns
        -------
        dict
            x*, u*, y* and the rates, as lists.
        """
        out = {"x": dict(zip(self.state_names, self.x.tolist(), strict=True)),
               "u": dict(zip(self.input_names, self.u.tolist(), strict=True)),
               "y": self.y.tolist()}  # fmt: skip
        if self.rate is not None:  # an equilibrium keeps the form (and model hash) it had
            out["rate"] = dict(zip(self.state_names, self.rate.tolist(), strict=True))
            out["output_rate"] = self.output_rate.tolist()
        return out


def _values(system: StochasticSystem, given: Mapping[str, float] | None, names, what: str):
    given = dict(given or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise ModelError(f"operating point: {what} names {unknown} are not {what}s; "
                         f"the {what}s are {list(names)}")  # fmt: skip
    return {names.index(k): float(v) for k, v in given.items()}


def _drift_at(system: StochasticSystem):
    """``(x, u) → f(x) + g(x)u + λo(x)``, the mean drift, as a CasADi function (faults zero)."""
    expr = system.f + ca.mtimes(system.g, system.u) + system.jump_intensity * system.o
    return ca.Function("drift", [system.x, system.u], [expr])


@checked("toolbox.find_operating_point")
def find_operating_point(
    system: StochasticSystem,
    x: Mapping[str, float] | None = None,
    u: Mapping[str, float] | None = None,
    y: Mapping[int, float] | None = None,
    guess: Mapping[str, float] | None = None,
    moving: Sequence[str] = (),
) -> OperatingPoint:
    """An equilibrium of the mean, ``f(x*) + g(x*)u* + λo(x*) = 0``, with the given parts of
    x*, u* and y* held.

    Parameters
    ----------
    system : StochasticSystem
        The plant in physical coordinates.
    x, u : mapping, optional
        Known states and inputs by name; the others are unknowns.
    y : mapping, optional
        Outputs to hold, ``{output index: value}`` (e.g. the set point of a
        regulated output): each adds the equation ``c_k(x*) = value``.
    guess : mapping, optional
        Starting values of unknown states and inputs (default: the nominal
        state, zero inputs).
    moving : sequence of str
        States that may move: a trim instead of an equilibrium (a vehicle's
        position at its running speed). Their rows are not equations, their
        values are the given or nominal ones, and their rate is the mean drift
        there. Each must be cyclic: no term but the output depends on it, and
        the output only linearly.

    Returns
    -------
    OperatingPoint

    Raises
    ------
    ModelError
        When no equilibrium is found to round-off (the residual is given), the
        equations do not determine the unknowns, or a moving state is not cyclic.
    """
    n, m = system.n_states, system.n_inputs
    movers = _cyclic(system, moving)
    if movers:  # their values are fixed (given or nominal): no term depends on them
        x = {**{system.state_names[j]: system.nominal[j] for j in movers}, **dict(x or {})}
    fx = _values(system, x, system.state_names, "state")
    fu = _values(system, u, system.input_names, "input")
    y = {int(k): float(v) for k, v in (y or {}).items()}
    bad = [k for k in y if not 0 <= k < system.n_outputs]
    if bad:
        raise ModelError(
            f"operating point: output indices {bad} out of range 0..{system.n_outputs - 1}"
        )
    free = [("x", j) for j in range(n) if j not in fx] + [("u", j) for j in range(m) if j not in fu]
    rows = [j for j in range(n) if j not in movers]
    n_eq = len(rows) + len(y)
    if len(free) > n_eq:
        raise ModelError(
            f"operating point: {len(free)} unknowns and {n_eq} equations (f = 0 and the held "
            "outputs): give more of x*, u* or y* (e.g. the inputs, or a set point per input)"
        )
    drift = _drift_at(system)
    out = ca.Function("c", [system.x], [system.c])
    start = dict(guess or {})

    def unpack(z):
        xs, us = np.array(system.nominal, dtype=float), np.zeros(m)
        for j, v in fx.items():
            xs[j] = v
        for j, v in fu.items():
            us[j] = v
        for (kind, j), v in zip(free, z, strict=True):
            (xs if kind == "x" else us)[j] = v
        return xs, us

    def residual(z):
        xs, us = unpack(z)
        r = np.asarray(drift(xs, us), dtype=float).ravel()[rows]
        c = np.asarray(out(xs), dtype=float).ravel()
        return np.concatenate([r, [c[k] - v for k, v in y.items()]])

    names = list(system.state_names) + list(system.input_names)
    z0 = []
    for kind, j in free:
        key = names[j] if kind == "x" else system.input_names[j]
        z0.append(float(start.get(key, system.nominal[j] if kind == "x" else 0.0)))
    z = np.asarray(z0, dtype=float)
    if free:
        z = least_squares(residual, z, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000).x
    xs, us = unpack(z)
    _check_equilibrium(system, xs, us, np.abs(residual(z)).max() if n_eq else 0.0)
    rate = output_rate = None
    if movers:
        rate = np.zeros(n)
        rate[movers] = np.asarray(drift(xs, us), dtype=float).ravel()[movers]
        J = np.asarray(ca.Function("J", [system.x], [ca.jacobian(system.c, system.x)])(xs))
        output_rate = J @ rate
    return OperatingPoint(xs, us, np.asarray(out(xs), dtype=float).ravel(),
                          tuple(system.state_names), tuple(system.input_names), rate,
                          output_rate)  # fmt: skip


def _cyclic(system: StochasticSystem, moving: Sequence[str]) -> list[int]:
    """Indices of the moving states, checked cyclic: only the output sees them, linearly."""
    out = []
    for name in moving:
        j = system.state_index(name)
        xj = system.x[j]
        terms = system.terms()
        seen = [k for k in ("f", "g", "d_a", "h", "o", "d_s") if ca.depends_on(terms[k], xj)]
        if ca.depends_on(ca.jacobian(system.c, xj), system.x):
            seen.append("c (not linearly)")
        if seen:
            raise ModelError(
                f"operating point: the moving state {name} must be cyclic, but {', '.join(seen)} "
                "depend(s) on it: a trim moves only along states that no term but the output "
                "sees (a position that integrates a speed)"
            )
        out.append(j)
    return out


def _scale(system: StochasticSystem, xs: np.ndarray, us: np.ndarray) -> float:
    """Size of the terms that must cancel at the equilibrium: |f|, |g u| and |λo| entry by entry."""
    f = np.abs(np.asarray(ca.Function("f", [system.x], [system.f])(xs), dtype=float)).ravel()
    gu = np.abs(np.asarray(ca.Function("g", [system.x], [system.g])(xs), dtype=float)) @ np.abs(us)
    jump = system.jump_intensity * np.abs(_value_at(system.o, system.x, xs))
    return max(1.0, float(np.max(f + gu.ravel() + jump, initial=0.0)))


def _value_at(term, x, xs) -> np.ndarray:
    """A state-dependent term evaluated at x*."""
    return np.asarray(ca.Function("t", [x], [term])(xs), dtype=float).ravel()


def _check_equilibrium(system: StochasticSystem, xs, us, residual: float) -> None:
    scale = _scale(system, xs, us)
    if residual > _TOL * scale:
        raise ModelError(
            f"operating point: no equilibrium found; the largest residual of f(x*) + g(x*)u* "
            f"+ λo(x*) (and of the held outputs) is {residual:.3g} at x* = "
            f"{np.round(xs, 6).tolist()}, u* = {np.round(us, 6).tolist()}. Give other known "
            "values or a better guess"
        )


def _removed(term, x, xs, over) -> np.ndarray:
    """What the shift removes from a noise term at x*: its round-off, not its floor."""
    val = _value_at(term, x, xs)
    return np.where(np.isfinite(val), val - _floor(term, x, xs, over), 0.0)


def _floor(term, x, xs, over) -> np.ndarray:
    """``term(x*)`` where it does not vanish (the noise floor), else zero: an entry that is
    round-off of the terms that cancel in it, or of its size over the region's corners
    ``over``, is removed (:func:`floor_values`)."""
    return floor_values(term, x, xs, over)


@checked("toolbox.deviation_model", point="toolbox.find_operating_point(plant, ...)")
def deviation_model(system: StochasticSystem, point: OperatingPoint) -> StochasticSystem:
    """The plant in deviation coordinates ``δx = x − x*``, ``δu = u − u*``, ``δy = y − y*``.

    The symbols keep their names (they now mean deviations); the region and the
    nominal point are shifted by x*, the input bounds by u*; the constant ``f(x*) + g(x*)u*`` is checked
    to round-off and removed exactly. The result records ``point`` as its
    :attr:`~toolbox.model.system.StochasticSystem.operating_point`. For a trim
    (``point.rate``) the moving states are deviations from ``x*(t) = x* + ẋ*t``, the
    outputs from ``y*(t)``: their drift loses ``ẋ*``, and the shifted plant does not
    depend on t because nothing but the output sees those states.

    Parameters
    ----------
    system : StochasticSystem
        The plant (1) in physical coordinates.
    point : OperatingPoint
        Its operating point x*, u*.

    Returns
    -------
    StochasticSystem
        The plant in deviation coordinates, with ``system.operating_point`` set.

    Raises
    ------
    ModelError
        When ``point`` is not an equilibrium of the mean of ``system`` (off its moving states).
    """
    xs, us = np.asarray(point.x, dtype=float), np.asarray(point.u, dtype=float)
    if xs.size != system.n_states or us.size != system.n_inputs:
        raise ModelError(f"operating point has {xs.size} states and {us.size} inputs; the plant "
                         f"has {system.n_states} and {system.n_inputs}")  # fmt: skip
    moving = (
        []
        if point.rate is None
        else _cyclic(system, [system.state_names[j] for j in np.flatnonzero(point.rate)])
    )
    rows = [j for j in range(system.n_states) if j not in moving]
    mean = np.asarray(_drift_at(system)(xs, us), dtype=float).ravel()
    _check_equilibrium(system, xs, us, float(np.abs(mean[rows]).max(initial=0.0)))
    if moving and np.abs(mean[moving] - point.rate[moving]).max() > _TOL * _scale(system, xs, us):
        raise ModelError(f"operating point: the rate {point.rate[moving].tolist()} of the moving "
                         f"states is not their mean drift {mean[moving].tolist()} at x*")  # fmt: skip
    dx = ca.vertcat(*[ca.SX.sym(nm) for nm in system.state_names])
    du = ca.vertcat(*[ca.SX.sym(nm) for nm in system.input_names])
    fa = ca.vertcat(*[ca.SX.sym(nm) for nm in system.actuator_fault_names])
    fs = ca.vertcat(*[ca.SX.sym(nm) for nm in system.sensor_fault_names])
    x_phys, u_phys = ca.DM(xs) + dx, ca.DM(us) + du

    def at(expr, *pairs):
        return ca.substitute([expr], [p[0] for p in pairs], [p[1] for p in pairs])[0]

    # the residual of the mean drift is round-off (the rate ẋ* on moving states), removed; the
    # drift keeps −λo(x*) where the jump does not vanish there, which balances the mean jump
    o_star = _value_at(system.o, system.x, xs)
    corners = system.region_corners()
    f0 = (np.asarray(_drift_at(system)(xs, us), dtype=float).ravel()
          - system.jump_intensity * (o_star - _floor(system.o, system.x, xs, corners)))  # fmt: skip
    drift = (at(system.f, (system.x, x_phys)) + ca.mtimes(at(system.g, (system.x, x_phys)), u_phys)
             - ca.DM(f0))  # fmt: skip
    if system.n_actuator_faults:
        drift = drift + ca.mtimes(at(system.d_a, (system.x, x_phys)), fa)
    y0 = np.asarray(ca.Function("c", [system.x], [system.c])(xs), dtype=float).ravel()
    output = at(system.c, (system.x, x_phys)) - ca.DM(y0)
    if system.n_sensor_faults:
        output = output + ca.mtimes(at(system.d_s, (system.x, x_phys)), fs)
    # h(x*), o(x*) that vanish to round-off are removed exactly, or the fuzzy model would find
    # a floor of 1e-17 at the origin; the others stay: the noise floor
    noise = [at(term, (system.x, x_phys)) - ca.DM(_removed(term, system.x, xs, corners))
             for term in (system.h, system.o)]  # fmt: skip
    region = {k: (lo - xs[system.state_index(k)], hi - xs[system.state_index(k)])
              for k, (lo, hi) in system.region.bounds.items()}  # fmt: skip
    inputs = {k: (lo - us[system.input_names.index(k)], hi - us[system.input_names.index(k)])
              for k, (lo, hi) in system.input_bounds.bounds.items()}  # fmt: skip
    outside = [f"{k} = {us[system.input_names.index(k)]:g} ∉ [{lo:g}, {hi:g}]"
               for k, (lo, hi) in system.input_bounds.bounds.items()
               if not lo < us[system.input_names.index(k)] < hi]  # fmt: skip
    if outside:
        raise ModelError(f"operating point: the input {', '.join(outside)} is not inside its "
                         "declared input_bounds; widen the bounds or choose another operating "
                         "point")  # fmt: skip
    nominal = np.asarray(system.nominal, dtype=float) - xs
    for k, (lo, hi) in region.items():
        j = system.state_index(k)
        nominal[j] = min(max(nominal[j], lo), hi)
    return StochasticSystem(
        name=f"{system.name}@op", states=dx, inputs=du,
        actuator_fault=fa if system.n_actuator_faults else None,
        sensor_fault=fs if system.n_sensor_faults else None,
        drift=drift, diffusion=noise[0], jump=noise[1], output=output,
        jump_intensity=system.jump_intensity, region=region, nominal=nominal.tolist(),
        operating_point=OperatingPoint(xs, us, y0, tuple(system.state_names),
                                       tuple(system.input_names), point.rate,
                                       point.output_rate), units=system.units,
        time_unit=system.time_unit if system.time_unit in TIME_UNITS else system.seconds_per_unit,
        input_bounds=inputs,
    )  # fmt: skip
