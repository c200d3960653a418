"""Symbolic nonlinear stochastic plant, eq. (1) of the paper.

``dx = [f(x) + g(x)u + d_a(x)f_a + v]dt + h(x)dw + o(x)dp``,
``y = c(x) + d_s(x)f_s + n``, with ``w`` a 1-D Wiener process and ``p`` a
Poisson counting process of intensity ``λ``.

The user writes the drift and the output as CasADi SX expressions; the
toolbox splits them into ``f, g, d_a`` and ``c, d_s`` and checks that they are
affine in the input and the faults.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from toolbox.errors import ModelError, NonAffineError, RegionError

__all__ = ["Region", "StochasticSystem", "as_column", "nonfinite_constants"]


@dataclass(frozen=True)
class Region:
    """A box on some states: ``bounds[name] = (lower, upper)`` with lower < upper.

    The modelling region of the sector-nonlinearity construction: every state
    that a non-polynomial term depends on must be bounded here.
    """

    bounds: Mapping[str, tuple[float, float]]
    what: str = field(default="region", compare=False)

    def __post_init__(self) -> None:
        clean: dict[str, tuple[float, float]] = {}
        what = self.what
        for name, pair in self.bounds.items():
            try:
                lo, hi = (float(v) for v in pair)
            except (TypeError, ValueError) as exc:
                raise RegionError(
                    f"{what} bound for '{name}' must be a pair (lower, upper) of numbers, "
                    f"got {pair!r}"
                ) from exc
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise RegionError(
                    f"{what} bound for '{name}' is not finite: [{lo}, {hi}]; give finite limits"
                )
            if lo > hi:
                raise RegionError(
                    f"{what} bound for '{name}' is inverted: lower {lo} > upper {hi}; swap them"
                )
            if lo == hi:
                raise RegionError(
                    f"{what} bound for '{name}' is empty: lower = upper = {lo}; "
                    "give an interval of positive width"
                )
            clean[name] = (lo, hi)
        object.__setattr__(self, "bounds", dict(clean))

    def __contains__(self, name: object) -> bool:
        return name in self.bounds

    def __getitem__(self, name: str) -> tuple[float, float]:
        return self.bounds[name]

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the bounded states, in insertion order."""
        return tuple(self.bounds)

    def to_dict(self) -> dict[str, list[float]]:
        """Plain-JSON form ``{name: [lower, upper]}``.

        Returns
        -------
        dict[str, list[float]]
        """
        return {k: [lo, hi] for k, (lo, hi) in self.bounds.items()}


def as_column(expr: object, what: str) -> ca.SX:
    """Convert a scalar, list, numpy array, DM or SX into an SX column vector.

    Raises :class:`ModelError` naming ``what`` when the value cannot be converted.

    Parameters
    ----------
    expr : object
        The value.
    what : str
        What it is, for the message.

    Returns
    -------
    ca.SX
    """
    if isinstance(expr, ca.SX):
        out = expr
    elif isinstance(expr, (list, tuple)):
        try:
            out = ca.vertcat(*[ca.SX(e) if not isinstance(e, ca.SX) else e for e in expr])
        except Exception as exc:  # casadi raises NotImplementedError/RuntimeError
            raise ModelError(f"{what}: cannot build a vector from {expr!r}") from exc
    else:
        try:
            out = (
                ca.SX(np.asarray(expr, dtype=float)) if not isinstance(expr, ca.DM) else ca.SX(expr)
            )
        except Exception as exc:
            raise ModelError(f"{what}: expected a CasADi SX expression, got {type(expr)}") from exc
    if out.is_empty():
        return ca.SX(0, 1)
    if out.shape[1] != 1:
        if out.shape[0] == 1:
            out = out.T
        else:
            raise ModelError(f"{what} must be a vector, got shape {out.shape}")
    return out


def nonfinite_constants(expr: ca.SX) -> list[float]:
    """Return the non-finite numeric constants that appear in ``expr``.

    Parameters
    ----------
    expr : ca.SX
        An expression.

    Returns
    -------
    list[float]
        The inf and NaN constants found.
    """
    fn = ca.Function("scan", list(ca.symvar(expr)), [expr])
    bad = []
    for k in range(fn.n_instructions()):
        if fn.instruction_id(k) == ca.OP_CONST:
            c = fn.instruction_constant(k)
            if not math.isfinite(c):
                bad.append(c)
    return bad


_NONSMOOTH = {
    getattr(ca, f"OP_{op}"): text
    for op, text in (("FABS", "fabs"), ("SIGN", "sign"), ("FMIN", "fmin"), ("FMAX", "fmax"),
                     ("FLOOR", "floor"), ("CEIL", "ceil"), ("FMOD", "fmod"),
                     ("REMAINDER", "remainder"), ("COPYSIGN", "copysign"),
                     ("IF_ELSE_ZERO", "if_else"), ("LT", "<"), ("LE", "<="), ("EQ", "=="),
                     ("NE", "!="), ("NOT", "logical not"), ("AND", "logical and"),
                     ("OR", "logical or"))
    if hasattr(ca, f"OP_{op}")
}  # fmt: skip


def nonsmooth_operations(expr: ca.SX) -> list[str]:
    """The non-smooth operations (``fabs``, ``sign``, ``fmin``, ``floor``, ``if_else``, ...) in ``expr``.

    Parameters
    ----------
    expr : ca.SX
        An expression.

    Returns
    -------
    list[str]
        Their CasADi names.
    """
    fn = ca.Function("scan", list(ca.symvar(expr)), [expr])
    found = {_NONSMOOTH[fn.instruction_id(k)] for k in range(fn.n_instructions())
             if fn.instruction_id(k) in _NONSMOOTH}  # fmt: skip
    return sorted(found)


def _symbol_vector(sym: object, what: str, allow_empty: bool) -> ca.SX:
    vec = as_column(sym, what) if sym is not None else ca.SX(0, 1)
    if vec.numel() == 0 and not allow_empty:
        raise ModelError(f"{what} must contain at least one symbol")
    for k in range(vec.numel()):
        if not vec[k].is_symbolic():
            raise ModelError(
                f"{what}[{k}] = {vec[k]} is not a plain symbol; declare it with casadi.SX.sym"
            )
    return vec


#: Seconds per unit of the time units a model may declare.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "min": 60.0, "h": 3600.0}


def _time_unit(value) -> tuple[str, float]:
    """``(label, seconds per unit)`` of ``StochasticSystem(time_unit=...)``."""
    if isinstance(value, str) and value in TIME_UNITS:
        return value, TIME_UNITS[value]
    if (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    ):
        named = [k for k, v in TIME_UNITS.items() if v == float(value)]
        return (named[0] if named else f"{float(value):g} s"), float(value)
    raise ModelError(
        f"time_unit must be one of {list(TIME_UNITS)} or a positive number of seconds, got {value!r}"
    )


def _names(vec: ca.SX) -> list[str]:
    return [vec[k].name() for k in range(vec.numel())]


def additive_size(expr: ca.SX, x: ca.SX, at: np.ndarray) -> float:
    """The size of the terms that cancel in a scalar expression at a point.

    Each sum is replaced by the sum of its terms' sizes, a product by the product,
    a quotient by the numerator's size over ``|denominator|``, and every other node
    (a state, a constant, a function) by its absolute value: the value the expression
    would have if nothing cancelled. A value below 10⁻¹² of it is round-off, whatever
    the units (the size is in the expression's own units).

    Parameters
    ----------
    expr : ca.SX
        A scalar expression.
    x : ca.SX
        The state symbols, a column.
    at : ndarray
        (n,) the point.

    Returns
    -------
    float
    """
    memo: dict[int, ca.SX] = {}

    def size(e: ca.SX) -> ca.SX:
        key = e.element_hash()
        if key in memo:
            return memo[key]
        op = e.op() if e.n_dep() else None
        if op in (ca.OP_ADD, ca.OP_SUB):
            out = size(e.dep(0)) + size(e.dep(1))
        elif op == ca.OP_MUL:
            out = size(e.dep(0)) * size(e.dep(1))
        elif op == ca.OP_DIV:
            out = size(e.dep(0)) / ca.fabs(e.dep(1))
        elif op in (ca.OP_NEG, ca.OP_TWICE):
            out = (2.0 if op == ca.OP_TWICE else 1.0) * size(e.dep(0))
        else:
            out = ca.fabs(e)
        memo[key] = out
        return out

    with np.errstate(all="ignore"):
        val = float(np.asarray(ca.Function("s", [x], [size(expr)])(at), dtype=float).ravel()[0])
    return val if np.isfinite(val) else 0.0


def term_size(expr: ca.SX, x: ca.SX, at: np.ndarray, over: np.ndarray | None = None) -> float:
    """What a value of a scalar term at ``at`` is round-off of: the larger of the terms that
    cancel there (:func:`additive_size`) and the term's size at the points ``over`` (rows:
    the region's corners). An operating point found to 10⁻¹⁸ leaves 0.05·v* ≈ 10⁻¹⁹ in a
    noise 0.05·v whose size over the region is 0.015.

    Parameters
    ----------
    expr : ca.SX
        A scalar expression.
    x : ca.SX
        The state symbols, a column.
    at : ndarray
        (n,) the point.
    over : ndarray, optional
        Points whose values give the term's size; none by default.

    Returns
    -------
    float
    """
    size = additive_size(expr, x, at)
    if over is not None and len(over):
        with np.errstate(all="ignore"):
            vals = np.abs(
                np.asarray(ca.Function("t", [x], [expr])(np.asarray(over).T), dtype=float)
            )
        vals = vals[np.isfinite(vals)]
        size = max(size, float(vals.max(initial=0.0)))
    return size


def floor_values(term: ca.SX, x: ca.SX, at: np.ndarray, over: np.ndarray | None = None
                 ) -> np.ndarray:  # fmt: skip
    """A vector term at ``at``, its round-off (:func:`term_size`) and non-finite entries set to 0.

    Parameters
    ----------
    term : ca.SX
        A vector expression.
    x : ca.SX
        The state symbols, a column.
    at : ndarray
        (n,) the point.
    over : ndarray, optional
        Points whose values give each entry's size; none by default.

    Returns
    -------
    ndarray
    """
    with np.errstate(all="ignore"):
        val = np.asarray(ca.Function("t", [x], [term])(at), dtype=float).ravel()
    for i, v in enumerate(val):
        if v != 0.0 and (not np.isfinite(v) or abs(v) <= 1e-12 * term_size(term[i], x, at, over)):
            val[i] = 0.0
    return val


class StochasticSystem:
    """Nonlinear stochastic plant (1) held as CasADi SX expressions.

    Parameters
    ----------
    states, inputs : casadi.SX
        Column vectors of distinct plain symbols: the state ``x`` and input ``u``.
    drift : casadi.SX
        ``f(x) + g(x)u + d_a(x)f_a`` (length n). Must be affine in ``u`` and ``f_a``.
    diffusion : casadi.SX
        ``h(x)``, the coefficient of the 1-D Wiener increment ``dw`` (length n).
    jump : casadi.SX
        ``o(x)``, the jump size at a Poisson event (length n).
    output : casadi.SX
        ``c(x) + d_s(x)f_s`` (length m). Must be affine in ``f_s``.
    actuator_fault, sensor_fault : casadi.SX, optional
        Symbols of the system fault ``f_a`` and the sensor fault ``f_s``.
    jump_intensity : float
        Poisson intensity ``λ > 0``.
    region : mapping
        Modelling region: ``{state name: (lower, upper)}``.
    nominal : mapping or sequence
        Nominal operating point (values of all states); unnamed states default to 0.
    name : str
        A short identifier of the model.
    input_bounds : mapping, optional
        ``{input name: (lower, upper)}``: the range of an input (an actuator's
        limits). Where the input matrix g(x) varies with the state, the
        certificate of the loop that runs needs it: the mismatch
        ``(g(x) − g(x̂))u`` is then bounded by the Jacobian of ``g(x)u`` over
        this range, times the estimation error, instead of the full range of g
        times ``|u|`` (:mod:`toolbox.synthesis.mismatch`), and the set of validity
        keeps the command inside it. Not a saturation: the simulated input is
        not clipped.
    units : mapping, optional
        ``{symbol name: unit}`` for states, inputs and faults, used to label
        figures (not part of the model hash).
    time_unit : str or float
        The model's time unit: ``"s"`` (default), ``"ms"``, ``"us"``, ``"min"``, ``"h"``,
        or seconds per unit. The rates and times of the design parameters
        (decay, observer disk, reference model, smoothing step h) are in seconds,
        and ``design()`` converts them to this unit (docs/synthesis.md).
    operating_point : OperatingPoint, optional
        Set by :func:`toolbox.model.operating_point.deviation_model`: the states,
        inputs and outputs are deviations from this equilibrium of a plant
        written in physical coordinates.

    Notes
    -----
    Implements plant (1). The split ``f = drift|_{u=0,f_a=0}``, ``g = ∂drift/∂u``,
    ``d_a = ∂drift/∂f_a`` is exact because affinity is checked symbolically.
    """

    def __init__(
        self,
        *,
        states: ca.SX,
        inputs: ca.SX,
        drift: ca.SX,
        diffusion: ca.SX,
        jump: ca.SX,
        output: ca.SX,
        actuator_fault: ca.SX | None = None,
        sensor_fault: ca.SX | None = None,
        jump_intensity: float,
        region: Mapping[str, tuple[float, float]] | Region,
        nominal: Mapping[str, float] | Sequence[float] | None = None,
        name: str = "system",
        operating_point=None,
        units: Mapping[str, str] | None = None,
        time_unit: str | float = "s",
        input_bounds: Mapping[str, tuple[float, float]] | None = None,
    ) -> None:
        self.name = str(name)
        self.operating_point = operating_point
        self.x = _symbol_vector(states, "states", allow_empty=False)
        self.u = _symbol_vector(inputs, "inputs", allow_empty=False)
        self.fa = _symbol_vector(actuator_fault, "actuator_fault", allow_empty=True)
        self.fs = _symbol_vector(sensor_fault, "sensor_fault", allow_empty=True)
        self.state_names = _names(self.x)
        self.input_names = _names(self.u)
        self.actuator_fault_names = _names(self.fa)
        self.sensor_fault_names = _names(self.fs)
        all_names = (
            self.state_names
            + self.input_names
            + self.actuator_fault_names
            + self.sensor_fault_names
        )
        dup = sorted({n for n in all_names if all_names.count(n) > 1})
        if dup:
            raise ModelError(f"symbol names must be distinct; repeated: {', '.join(dup)}")
        n = self.n_states
        drift = self._term(drift, "drift", n, [self.x, self.u, self.fa])
        self.h = self._term(diffusion, "diffusion h(x)", n, [self.x])
        self.o = self._term(jump, "jump o(x)", n, [self.x])
        output = self._term(output, "output", None, [self.x, self.fs])
        if output.numel() == 0:
            raise ModelError("output must have at least one component")
        self.f, self.g, self.d_a = self._split_affine(drift, "drift", [self.u, self.fa])
        self.c, (self.d_s,) = self._split_affine_single(output, "output", self.fs)
        lam = float(jump_intensity)
        if not (math.isfinite(lam) and lam >= 0.0):
            raise ModelError(f"jump_intensity λ must be finite and ≥ 0, got {jump_intensity!r}")
        self.jump_intensity = lam
        self.region = region if isinstance(region, Region) else Region(dict(region))
        unknown = [k for k in self.region.names if k not in self.state_names]
        if unknown:
            raise RegionError(
                f"region names unknown states {unknown}; states are {self.state_names}"
            )
        self.nominal = self._nominal(nominal)
        self.input_bounds = Region(dict(input_bounds or {}), what="input")
        unknown = [k for k in self.input_bounds.names if k not in self.input_names]
        if unknown:
            raise RegionError(
                f"input_bounds names unknown inputs {unknown}; inputs are {self.input_names}"
            )
        self.diffusion_floor, self.jump_floor = self._floors()
        self._mean_terms: dict[str, ca.SX] | None = None
        self.time_unit, self.seconds_per_unit = _time_unit(time_unit)
        self.units = dict(units or {})
        unknown = sorted(set(self.units) - set(all_names))
        if unknown:
            raise ModelError(f"units name unknown symbols {unknown}; the symbols are {all_names}")

    # -- construction helpers -------------------------------------------------
    def _floors(self) -> tuple[np.ndarray, np.ndarray]:
        """``h(0)`` and ``o(0)``: the additive part of the noise, which (2) does not represent.

        An entry that is round-off (:func:`term_size`: of the terms that cancel in it, and
        of its size over the region's corners) is no floor, nor one that is not finite at 0
        (``0.01·Vy/Vx``: the factorisation decides whether it vanishes there).
        """
        zero = np.zeros(self.n_states)
        corners = self.region_corners()
        return tuple(floor_values(term, self.x, zero, corners) for term in (self.h, self.o))

    def region_corners(self) -> np.ndarray:
        """The corners of the modelling region (rows), the other states at their nominal values.

        Returns
        -------
        ndarray
            (2^k, n) states.
        """
        names = list(self.region.bounds)
        out = np.tile(self.nominal, (2 ** len(names), 1))
        for k, name in enumerate(names):
            lo, hi = self.region.bounds[name]
            bit = (np.arange(out.shape[0]) >> k) & 1
            out[:, self.state_index(name)] = np.where(bit, hi, lo)
        return out

    @property
    def has_noise_floor(self) -> bool:
        """True when ``h(0)`` or ``o(0)`` is not zero: additive noise, a floor c₀ in (15)."""
        return bool(np.any(self.diffusion_floor) or np.any(self.jump_floor))

    def mean_terms(self) -> dict[str, ca.SX]:
        """The terms the fuzzy model (2) represents: ``f + λo(0)``, ``h − h(0)``, ``o − o(0)``, c.

        Without a noise floor these are :meth:`terms` themselves. With one, ``h(0)dw``
        and ``o(0)(dp − λdt)`` are zero-mean additive noise (docs/synthesis.md, the noise
        floor), and the origin must be an equilibrium of the mean, ``f(0) + λo(0) = 0``.

        Returns
        -------
        dict[str, ca.SX]
            ``{name: SX}``.

        Raises
        ------
        ModelError
            When the origin is not an equilibrium of the mean.
        """
        terms = self.terms()
        if not self.has_noise_floor:
            return terms
        if self._mean_terms is None:  # the terms are fixed once built: check and shift once
            self._mean_terms = self._shifted_mean_terms(terms)
        return dict(self._mean_terms)

    def _shifted_mean_terms(self, terms: dict[str, ca.SX]) -> dict[str, ca.SX]:
        """:meth:`mean_terms` with a noise floor, after checking the mean equilibrium."""
        zero = np.zeros(self.n_states)
        jump = self.jump_intensity * self.jump_floor
        mean = np.asarray(ca.Function("f", [self.x], [self.f])(zero), dtype=float).ravel() + jump
        # round-off of each row's terms (term_size: those that cancel, the row over the region)
        corners = self.region_corners()
        scale = np.array([term_size(self.f[i], self.x, zero, corners)
                          for i in range(self.n_states)])  # fmt: skip
        if not np.all(np.isfinite(mean)) or np.any(np.abs(mean) > 1e-9 * (scale + np.abs(jump))):
            k = int(np.nanargmax(np.where(np.isfinite(mean), np.abs(mean), np.inf)))
            raise ModelError(
                f"the origin is not an equilibrium of the mean: f(0) + λo(0) = {mean.tolist()} "
                f"(largest in d{self.state_names[k]}/dt). The noise h(0), o(0) need not vanish "
                "there, but the drift must balance the mean jump λo(0): shift the model to an "
                "operating point (toolbox.find_operating_point, toolbox.deviation_model)"
            )
        terms["f"] = self.f + ca.DM(self.jump_intensity * self.jump_floor)
        terms["h"] = self.h - ca.DM(self.diffusion_floor)
        terms["o"] = self.o - ca.DM(self.jump_floor)
        return terms

    def _term(self, expr: object, what: str, length: int | None, allowed: list[ca.SX]) -> ca.SX:
        vec = as_column(expr, what)
        if length is not None and vec.numel() != length:
            raise ModelError(
                f"{what} has {vec.numel()} components, expected {length} (one per state)"
            )
        allowed_names = {s.name() for grp in allowed for s in ca.symvar(grp)} if allowed else set()
        for k in range(vec.numel()):
            used = {s.name() for s in ca.symvar(vec[k])}
            stray = sorted(used - allowed_names)
            if stray:
                raise ModelError(
                    f"{what}[{k}] uses undeclared or disallowed symbol(s) {stray}; "
                    f"allowed here: {sorted(allowed_names)}"
                )
            rough = nonsmooth_operations(vec[k])
            if rough:
                raise ModelError(
                    f"{what}[{k}] uses {', '.join(rough)}, which is not smooth: the sector model "
                    "needs smooth terms (a Jacobian and rigorous interval bounds everywhere in "
                    "the region). Replace it with a smooth form, e.g. |x| ≈ sqrt(x² + ε²), "
                    "sign(x) ≈ tanh(x/ε), min(a, b) ≈ (a + b − sqrt((a − b)² + ε²))/2"
                )
            bad = nonfinite_constants(vec[k])
            if bad:
                raise ModelError(
                    f"{what}[{k}] contains non-finite parameter value(s) {bad}; "
                    "check the model's parameters"
                )
        return vec

    def _split_affine(self, expr: ca.SX, what: str, groups: list[ca.SX]):
        zero_subs = [g for g in groups if g.numel() > 0]
        base = expr
        for g in zero_subs:
            base = ca.substitute(base, g, ca.DM.zeros(g.numel()))
        mats = []
        for g in groups:
            if g.numel() == 0:
                mats.append(ca.SX(expr.numel(), 0))
                continue
            jac = ca.jacobian(expr, g)
            for r in range(jac.shape[0]):
                for col in range(jac.shape[1]):
                    entry = jac[r, col]
                    for other in zero_subs:
                        if ca.depends_on(entry, other):
                            raise NonAffineError(
                                f"{what}[{r}] ({self._row_name(what, r)}) is not affine in "
                                f"'{g[col].name()}': ∂/∂{g[col].name()} = {entry} still depends on "
                                f"{[s.name() for s in ca.symvar(other)]}; plant (1) needs "
                                "f(x) + g(x)u + d_a(x)f_a — rewrite the term or add the input as a state"
                            )
            mats.append(jac)
        return (ca.simplify(base), *mats)

    def _split_affine_single(self, expr: ca.SX, what: str, sym: ca.SX):
        base, mat = self._split_affine(expr, what, [sym])
        return base, (mat,)

    def _row_name(self, what: str, r: int) -> str:
        if what == "drift" and r < len(self.state_names):
            return f"d{self.state_names[r]}/dt"
        return f"y{r + 1}"

    def _nominal(self, nominal) -> np.ndarray:
        x0 = np.zeros(self.n_states)
        if nominal is None:
            pass
        elif isinstance(nominal, Mapping):
            for k, v in nominal.items():
                if k not in self.state_names:
                    raise ModelError(
                        f"nominal point names unknown state '{k}'; states are {self.state_names}"
                    )
                x0[self.state_names.index(k)] = float(v)
        else:
            arr = np.asarray(nominal, dtype=float).ravel()
            if arr.size != self.n_states:
                raise ModelError(f"nominal point has {arr.size} values, expected {self.n_states}")
            x0[:] = arr
        if not np.all(np.isfinite(x0)):
            raise ModelError(f"nominal point is not finite: {x0.tolist()}")
        for k, (lo, hi) in self.region.bounds.items():
            v = x0[self.state_names.index(k)]
            if not lo <= v <= hi:
                raise RegionError(
                    f"nominal value {k} = {v} lies outside the region [{lo}, {hi}]; "
                    "pick a nominal point inside the modelling region"
                )
        return x0

    # -- sizes and names ------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Number of states n."""
        return int(self.x.numel())

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return int(self.u.numel())

    @property
    def n_outputs(self) -> int:
        """Number of measured outputs m."""
        return int(self.c.numel())

    @property
    def n_actuator_faults(self) -> int:
        """Dimension n_a of the system fault f_a."""
        return int(self.fa.numel())

    @property
    def n_sensor_faults(self) -> int:
        """Dimension m_s of the sensor fault f_s."""
        return int(self.fs.numel())

    def state_index(self, name: str) -> int:
        """Index of a state by name; raises :class:`ModelError` if unknown.

        Parameters
        ----------
        name : str
            The state's name.

        Returns
        -------
        int
        """
        try:
            return self.state_names.index(name)
        except ValueError as exc:
            raise ModelError(f"unknown state '{name}'; states are {self.state_names}") from exc

    # -- numerical evaluation -------------------------------------------------
    def terms(self) -> dict[str, ca.SX]:
        """All the model's terms by name: f, g, d_a, h, o, c, d_s (SX, functions of x).

        Returns
        -------
        dict[str, ca.SX]
            ``{name: SX}``.
        """
        return {
            "f": self.f,
            "g": self.g,
            "d_a": self.d_a,
            "h": self.h,
            "o": self.o,
            "c": self.c,
            "d_s": self.d_s,
        }

    def term_function(self, name: str) -> ca.Function:
        """CasADi Function x ↦ term (flattened column-major) for one of :meth:`terms`.

        Parameters
        ----------
        name : str
            One of :meth:`terms`.

        Returns
        -------
        ca.Function
        """
        expr = self.terms()[name]
        return ca.Function(name, [self.x], [ca.vec(expr)])

    def evaluate(self, name: str, xs: np.ndarray, mean: bool = False) -> np.ndarray:
        """Evaluate a term at the rows of ``xs`` (N, n); returns (N, rows, cols).

        ``mean=True`` evaluates the term the fuzzy model represents (:meth:`mean_terms`).

        Parameters
        ----------
        name : str
            One of :meth:`terms`.
        xs : ndarray
            (N, n) states.
        mean : bool, optional
            Evaluate the term the fuzzy model represents (:meth:`mean_terms`).

        Returns
        -------
        ndarray
            (N, rows, cols) values.
        """
        xs = np.atleast_2d(np.asarray(xs, dtype=float))
        expr = (self.mean_terms() if mean else self.terms())[name]
        if expr.numel() == 0:
            return np.zeros((xs.shape[0], *expr.shape))
        vals = np.asarray(ca.Function(name, [self.x], [ca.vec(expr)])(xs.T))
        return vals.T.reshape(xs.shape[0], expr.shape[1], expr.shape[0]).transpose(0, 2, 1)

    def hash(self) -> str:
        """SHA-256 of a canonical text form of the model (names, terms, λ, region, nominal).

        Returns
        -------
        str
            Hex digest.
        """
        parts = [
            self.name,
            repr(self.state_names),
            repr(self.input_names),
            repr(self.actuator_fault_names),
            repr(self.sensor_fault_names),
            *(f"{k}={v}" for k, v in self.terms().items()),
            repr(self.jump_intensity),
            repr(sorted(self.region.to_dict().items())),
            repr(self.nominal.tolist()),
        ]
        if self.operating_point is not None:
            parts.append(repr(self.operating_point.to_dict()))
        if self.seconds_per_unit != 1.0:  # a model in seconds keeps the hash it always had
            parts.append(f"time_unit={self.seconds_per_unit!r}")
        if self.input_bounds.names:  # likewise a model without input bounds
            parts.append(repr(sorted(self.input_bounds.to_dict().items())))
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()

    def __repr__(self) -> str:
        return (
            f"StochasticSystem('{self.name}', states={self.state_names}, inputs={self.input_names}, "
            f"f_a={self.actuator_fault_names}, f_s={self.sensor_fault_names}, λ={self.jump_intensity})"
        )
