"""The closed loop of Section III: true plant (1), fuzzy observer (10), reference model (12), controller (14).

The stacked state is ``z = [x; x̂; x̄_r]``: the true nonlinear state (not the
fuzzy model), the observer's estimate of the augmented state (8) (plant
states and both smoothed fault chains), and the extended reference. With
``ω(x̂)`` the gain weights (:class:`toolbox.augmented.gains.GainSchedule`) and ``h(x̂)``
the memberships:

* ``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂)x̄_r`` (14); the columns of K₁ on the fault
  states feed the estimated faults back: active fault compensation;
* ``dx = [f(x) + g(x)u + d_a(x)f_a(t) + v]dt + h(x)dw + o(x)dp`` (1);
* ``y = c(x) + d_s(x)f_s(t) + n``;
* ``dx̂ = Σ h_i(x̂)[Ā_i(x̂)x̂ + B̄_i(x̂)u] + L(x̂)(y − Σ h_i C̄_i(x̂)x̂)`` (10);
* ``dx̄_r = Ā_r x̄_r + B̄_r r(t)`` (12).

Noise convention (the paper states variances only): the process noise v and
the measurement noise n are drawn once per step, ``N(0, σ²)``, and held over
the step; the observer sees the measurement of the current step. A component
whose standard deviation is zero draws nothing (:func:`noise_channels`): a
noise-free channel costs no random numbers, and the other channels' draws do
not depend on it being declared.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.observer import observer_function
from toolbox.augmented.reference import ReferenceModel
from toolbox.errors import ToolboxError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.simulation.scenario import finite_value
from toolbox.simulation.time_loop import FIELD_INPUTS, FIELD_OUTPUTS, CompiledTimeLoop

__all__ = ["CompiledFields", "ObserverBasedLoop", "StochasticPlant", "noise_channels"]

_PER_PATH = (True, False, False, False, True, True, False)  # z, r, f_a, f_s, v, n, t


def noise_channels(std, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The components of a k-dimensional noise source that are drawn, and their standard deviations.

    Parameters
    ----------
    std : float or array_like
        Standard deviation, a scalar for every component or one per component.
    k : int
        Dimension of the source (states for v, outputs for n).

    Returns
    -------
    index : ndarray of int
        The components with a non-zero standard deviation, in order: the simulator
        draws one standard normal number per step for each, and none for the others.
    scale : ndarray
        Their standard deviations.
    """
    full = np.broadcast_to(np.asarray(std, dtype=float), (k,))
    index = np.flatnonzero(full)
    return index, full[index].copy()


def _drawn(name: str, draws: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The draws of a noise source, checked against the components that are drawn."""
    draws = np.asarray(draws, dtype=float)
    if draws.shape[-1:] != index.shape:
        raise ToolboxError(
            f"noise source {name} has {draws.shape[-1] if draws.ndim else 0} columns, but only the "
            f"{index.size} components with a non-zero standard deviation ({index.tolist()}) are "
            "drawn: pass one column per drawn component (the loop's `sources`)"
        )
    return draws


def _embedded(index: np.ndarray, scale: np.ndarray, k: int, draws: ca.SX) -> ca.SX:
    """The k-vector with ``scale·draws`` at ``index`` and zeros elsewhere."""
    out = ca.SX.zeros(k)
    for j, i in enumerate(index):
        out[int(i)] = float(scale[j]) * draws[j]
    return out


def _batched(fn: ca.Function, shape: tuple[int, int]):
    def call(X: np.ndarray) -> np.ndarray:
        vals = np.asarray(fn(X.T))
        return vals.T.reshape(X.shape[0], shape[1], shape[0]).transpose(0, 2, 1)

    return call


#: The terms of plant (1), in the order :meth:`StochasticPlant.terms_at` evaluates them.
_TERMS = ("f", "g", "d_a", "h", "o", "c", "d_s")


class FiniteSignal:
    """A scenario's signal ``t → array`` that refuses a value that is not finite, at the step
    it comes at (a NaN fault once ran every path to its end as 'not completed', exit 0)."""

    def __init__(self, name: str, fn: Callable[[float], np.ndarray]):
        self.name, self.fn = name, fn

    def __call__(self, t: float):
        return finite_value(self.name, t, self.fn(t))


class StochasticPlant:
    """The true nonlinear plant (1), batched over rows of x, with its faults and noise.

    Parameters
    ----------
    system : StochasticSystem
    f_a, f_s : callable
        True faults ``t → (n_a,)``, ``t → (n_s,)``.
    v_std, n_std : float or ndarray
        Standard deviations of the process noise v and the measurement noise n.
    """

    def __init__(self, system, f_a, f_s, v_std=0.0, n_std=0.0):
        self.system = system
        self.f_a, self.f_s = FiniteSignal("f_a", f_a), FiniteSignal("f_s", f_s)
        self.v_std, self.n_std = v_std, n_std
        self.n, self.p = system.n_states, system.n_outputs
        self._v = noise_channels(v_std, self.n)
        self._n = noise_channels(n_std, self.p)
        terms = system.terms()
        self._terms = {
            k: _batched(ca.Function(k, [system.x], [terms[k]]), terms[k].shape) for k in _TERMS
        }
        # one dense output: a single conversion to numpy per call
        self._all = ca.Function(
            "terms", [system.x], [ca.vertcat(*[ca.vec(ca.densify(terms[k])) for k in _TERMS])]
        )
        self._shapes = {k: terms[k].shape for k in _TERMS}

    def terms_at(self, X: np.ndarray) -> dict[str, np.ndarray]:
        """Every term of (1) at the rows of x in one call: ``{name: (P, rows, cols)}``.

        For a caller that needs several of them at the same state (:meth:`drift`,
        :meth:`output` and :meth:`stacked` take the result as ``terms``).

        Parameters
        ----------
        X : ndarray
            (P, n) plant states.

        Returns
        -------
        dict[str, ndarray]
        """
        flat = np.asarray(self._all(X.T)).T  # (P, Σ rows·cols), each term column-major
        out, at = {}, 0
        for k in _TERMS:
            rows, cols = self._shapes[k]
            block = flat[:, at : at + rows * cols]
            out[k] = block.reshape(X.shape[0], cols, rows).transpose(0, 2, 1)
            at += rows * cols
        return out

    @property
    def sources(self) -> dict[str, int]:
        """Extra noise sources of the simulator: process noise v and measurement noise n.

        Their dimensions count the components with non-zero standard deviation only
        (:func:`noise_channels`).
        """
        return {"v": self._v[0].size, "n": self._n[0].size}

    def _term(self, key: str, X: np.ndarray, terms: dict | None) -> np.ndarray:
        return self._terms[key](X) if terms is None else terms[key]

    def drift(self, t: float, X: np.ndarray, u: np.ndarray, v: np.ndarray,
              terms: dict | None = None) -> np.ndarray:  # fmt: skip
        """``f(x) + g(x)u + d_a(x)f_a(t) + v`` of (1), v given as standard normal draws.

        ``v`` has one column per drawn component (:attr:`sources`); ``terms`` from
        :meth:`terms_at` at the same rows, if the caller has them.

        Parameters
        ----------
        t : float
            Time (s).
        X : ndarray
            (P, n) plant states.
        u : ndarray
            (P, m) inputs.
        v : ndarray
            (P, ·) standard normal draws.
        terms : dict, optional
            The terms at ``X`` (:meth:`terms_at`).

        Returns
        -------
        ndarray
            (P, n).
        """
        fa = np.atleast_1d(self.f_a(t))
        dx = self._term("f", X, terms)[..., 0] + np.einsum(
            "pij,pj->pi", self._term("g", X, terms), u
        )
        if fa.size:
            dx = dx + np.einsum("pij,j->pi", self._term("d_a", X, terms), fa)
        index, scale = self._v
        dx[:, index] += scale * _drawn("v", v, index)
        return dx

    def output(self, t: float, X: np.ndarray, noise: np.ndarray | None = None,
               terms: dict | None = None) -> np.ndarray:  # fmt: skip
        """``y = c(x) + d_s(x) f_s(t) + n`` for rows of x (``terms`` as in :meth:`drift`).

        Parameters
        ----------
        t : float
            Time (s).
        X : ndarray
            (P, n) plant states.
        noise : ndarray, optional
            (P, p) measurement noise.
        terms : dict, optional
            The terms at ``X``.

        Returns
        -------
        ndarray
            (P, p).
        """
        y = self._term("c", X, terms)[..., 0]
        fs = np.atleast_1d(self.f_s(t))
        if fs.size:
            y = y + np.einsum("pij,j->pi", self._term("d_s", X, terms), fs)
        if noise is not None:
            index, scale = self._n
            y[:, index] += scale * _drawn("n", noise, index)
        return y

    def stacked(self, key: str, Z: np.ndarray, terms: dict | None = None) -> np.ndarray:
        """The Wiener (``"h"``) or Poisson (``"o"``) term on the plant rows of a stacked state
        (``terms`` as in :meth:`drift`, at its plant rows).

        Parameters
        ----------
        key : str
            ``"h"`` or ``"o"``.
        Z : ndarray
            (P, ·) stacked states of P paths.
        terms : dict, optional
            The terms at the plant rows.

        Returns
        -------
        ndarray
            (P, ·) with zeros off the plant rows.
        """
        out = np.zeros_like(Z)
        out[:, : self.n] = self._term(key, Z[:, : self.n], terms)[..., 0]
        return out

    def fields_sx(self, x: ca.SX, control, fa: ca.SX, fs: ca.SX, v: ca.SX, n: ca.SX):
        """``(dx, y, h, o)`` of (1) as CasADi expressions, v and n the standard normal draws.

        ``control(y) → u``: the input may depend on the measurement (the
        baseline's) or not (the observer-based loop's); the model terms are
        evaluated once either way.

        Parameters
        ----------
        x : ca.SX
            The plant-state symbols.
        control : callable
            ``control(y) → u``.
        fa : ca.SX
            The actuator faults.
        fs : ca.SX
            The sensor faults.
        v : ca.SX
            The process-noise draws.
        n : ca.SX
            The measurement-noise draws.

        Returns
        -------
        tuple
            ``(dx, y, h, o)``.
        """
        sysm = self.system
        keys = ("f", "g", "d_a", "c", "d_s", "h", "o")
        terms = sysm.terms()
        f, g, da, c, ds, h, o = ca.Function("terms", [sysm.x], [terms[k] for k in keys])(x)
        y = c + ca.mtimes(ds, fs) + _embedded(*self._n, self.p, n)
        u = control(y)
        dx = f + ca.mtimes(g, u) + ca.mtimes(da, fa) + _embedded(*self._v, self.n, v)
        return dx, y, h, o

    def symbols(self, width: int, n_reference: int) -> tuple[ca.SX, ...]:
        """Inputs ``z, r, f_a, f_s, v, n, t`` of a stacked loop's fields function.

        Parameters
        ----------
        width : int
            Rows of the stacked state.
        n_reference : int
            Entries of r.

        Returns
        -------
        tuple[ca.SX, ...]
        """
        sysm = self.system
        return (
            ca.SX.sym("z", width),
            ca.SX.sym("r", n_reference),
            ca.SX.sym("f_a", sysm.n_actuator_faults),
            ca.SX.sym("f_s", sysm.n_sensor_faults),
            ca.SX.sym("v", self._v[0].size),
            ca.SX.sym("n", self._n[0].size),
            ca.SX.sym("t"),
        )


class CompiledFields:
    """Mixin: a stacked loop's drift, Wiener and Poisson terms through one compiled function.

    The loop provides ``plant``, ``r`` and ``fields_function()`` with inputs
    ``(z, r, f_a, f_s, v, n, t)`` and outputs ``(drift, h, o, u)``. ``drift``
    computes them at once and keeps h and o for the simulator's next two
    calls at the same state array. :meth:`time_loop` compiles the whole time
    loop around the same function (:mod:`toolbox.simulation.time_loop`).
    """

    def _init_fields(self, compiled: bool | None, schedule: GainSchedule) -> bool:
        self._batch, self._cache, self._control = None, None, schedule.control
        self._time_loop = None
        if compiled is not False:
            from toolbox.simulation.compiled import compile_batch

            try:
                self._batch = compile_batch(self.fields_function(), _PER_PATH, self.LIBRARY)
                # the recorded control: (14) from the same builder, compiled over the paths
                batch = compile_batch(schedule.control_function(), (True, True, False),
                                      "spfs_control")  # fmt: skip
                self._control = lambda Xh, Xr, r: batch(Xh, Xr, r)[0]
            except ToolboxError:
                if compiled:
                    raise
        return self._batch is not None

    def shared(self, t: float) -> tuple:
        """The inputs every path shares at time t: ``r(t), f_a(t), f_s(t)``, each checked finite.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        tuple
            ``(r, f_a, f_s)``.
        """
        return finite_value("r", t, self.r(t)), self.plant.f_a(t), self.plant.f_s(t)

    def shared_unchecked(self, t: float) -> tuple:
        """:meth:`shared` without the check per step: for the compiled time loop, which checks
        its whole table of them at once.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        tuple
            ``(r, f_a, f_s)``.
        """
        return self.r(t), self.plant.f_a.fn(t), self.plant.f_s.fn(t)

    def time_loop(self):
        """The whole time loop of this loop in C (:class:`toolbox.simulation.time_loop.CompiledTimeLoop`).

        Compiled on first use, then kept.

        Raises
        ------
        ToolboxError
            Without gcc or numpy's C random library.
        """
        if self._time_loop is None:
            self._time_loop = CompiledTimeLoop(self.fields_function(), f"{self.LIBRARY}_time_loop")
        return self._time_loop

    def _compiled_drift(self, t: float, Z: np.ndarray, xi: dict) -> np.ndarray:
        F, H, O, _ = self._batch(Z, *self.shared(t), xi["v"], xi["n"], np.array([t]))  # noqa: E741
        self._cache = (Z, H, O)
        return F

    def diffusion(self, t: float, Z: np.ndarray) -> np.ndarray:
        """Wiener term: the plant's h(x); the rest of the stacked state is noise-free.

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.

        Returns
        -------
        ndarray
        """
        if self._cache is not None and self._cache[0] is Z:
            return self._cache[1]
        return self.plant.stacked("h", Z)

    def jump(self, t: float, Z: np.ndarray) -> np.ndarray:
        """Poisson term: the plant's o(x).

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.

        Returns
        -------
        ndarray
        """
        if self._cache is not None and self._cache[0] is Z:
            return self._cache[2]
        return self.plant.stacked("o", Z)


@dataclass
class ObserverBasedLoop(CompiledFields):
    """Vector fields of the closed loop, for :func:`toolbox.simulation.sde.simulate_sde`.

    Attributes
    ----------
    fm : FuzzyModel
    faults : FaultModelSpec
        The smoothed fault models the observer uses (with the design's leak).
    schedule : GainSchedule
    reference : ReferenceModel
    r : callable
        Reference input ``r(t)`` → (n_r,).
    f_a, f_s : callable
        True faults ``f_a(t)``, ``f_s(t)`` → arrays of the fault dimensions.
    v_std, n_std : float or ndarray
        Standard deviations of the process and measurement noise.
    compiled : bool or None
        Evaluate the stacked vector fields through one compiled C function
        over all paths (:mod:`toolbox.simulation.compiled`): None (default) when gcc is
        available, True to require it, False for the CasADi/numpy path. Both
        evaluate the same expressions (they agree to round-off; tests).
    """

    LIBRARY = "spfs_loop"

    fm: FuzzyModel
    faults: FaultModelSpec
    schedule: GainSchedule
    reference: ReferenceModel
    r: Callable[[float], np.ndarray]
    f_a: Callable[[float], np.ndarray]
    f_s: Callable[[float], np.ndarray]
    v_std: float | np.ndarray = 0.0
    n_std: float | np.ndarray = 0.0
    compiled: bool | None = None

    def __post_init__(self) -> None:
        self.plant = StochasticPlant(self.fm.system, self.f_a, self.f_s, self.v_std, self.n_std)
        self.n, self.p = self.plant.n, self.plant.p
        self.N = self.reference.A.shape[0]
        self._observer = observer_function(self.fm, self.faults, self.schedule)
        self.compiled = self._init_fields(self.compiled, self.schedule)

    def fields_function(self) -> ca.Function:
        """``(z, r, f_a, f_s, v, n, t) → (drift, h, o, u)`` of the stacked loop, one CasADi function.

        The same expressions as :meth:`drift`, :meth:`diffusion`, :meth:`jump`
        and :meth:`control`, for one path, with the noise draws v, n of the step
        (common subexpressions merged: the same values, fewer operations).

        Returns
        -------
        ca.Function
        """
        n, N = self.n, self.N
        args = self.plant.symbols(n + 2 * N, self.reference.B.shape[1])
        z, r, fa, fs, v, nn, t = args
        x, xh, xr = z[:n], z[n : n + N], z[n + N :]
        u = self.schedule.control_sx(xh, xr, r)
        dx, y, h, o = self.plant.fields_sx(x, lambda _y: u, fa, fs, v, nn)
        zero = ca.SX.zeros(2 * N, 1)
        drift = ca.vertcat(dx, self._observer(xh, u, y, t), self.reference.derivative_sx(xr, r))
        outs = [drift, ca.vertcat(h, zero), ca.vertcat(o, zero), u]
        return ca.Function("loop_fields", list(args), outs, list(FIELD_INPUTS), FIELD_OUTPUTS,
                           {"cse": True})  # fmt: skip

    # -- pieces -------------------------------------------------------------------------
    @property
    def sources(self) -> dict[str, int]:
        """Extra noise sources of the simulator: process noise v and measurement noise n."""
        return self.plant.sources

    def split(self, Z: np.ndarray):
        """``x, x̂, x̄_r`` from stacked rows.

        Parameters
        ----------
        Z : ndarray
            (P, ·) stacked states of P paths.

        Returns
        -------
        tuple
            ``(x, x̂, x̄_r)``.
        """
        n, N = self.n, self.N
        return Z[..., :n], Z[..., n : n + N], Z[..., n + N :]

    def output(self, t: float, X: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """``y = c(x) + d_s(x) f_s(t) + n`` for rows of x.

        Parameters
        ----------
        t : float
            Time (s).
        X : ndarray
            (P, n) plant states.
        noise : ndarray, optional
            (P, p) measurement noise.

        Returns
        -------
        ndarray
            (P, p).
        """
        return self.plant.output(t, X, noise)

    def control(self, Xh: np.ndarray, Xr: np.ndarray, t: float) -> np.ndarray:
        """Controller (14) for rows of x̂ and x̄_r at time t (the feedforward needs r(t)).

        Parameters
        ----------
        Xh : ndarray
            (P, N) estimates.
        Xr : ndarray
            (P, N) reference states.
        t : float
            Time (s).

        Returns
        -------
        ndarray
            (P, m).
        """
        return self._control(Xh, Xr, np.asarray(self.r(t), dtype=float))

    def observer_drift(
        self, Xh: np.ndarray, u: np.ndarray, y: np.ndarray, t: float = 0.0
    ) -> np.ndarray:
        """Right-hand side of the observer (10) for rows of x̂.

        See :func:`toolbox.augmented.observer.observer_function`.

        Parameters
        ----------
        Xh : ndarray
            (P, N) estimates.
        u : ndarray
            (P, m) inputs.
        y : ndarray
            (P, p) measurements.
        t : float, optional
            Time (s).

        Returns
        -------
        ndarray
            (P, N).
        """
        return np.asarray(self._observer(Xh.T, u.T, y.T, t)).T

    # -- the simulator's callbacks -------------------------------------------------------
    def drift(self, t: float, Z: np.ndarray, xi: dict) -> np.ndarray:
        """Drift of the stacked loop; ``xi`` holds the standard normal draws v, n of this step.

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.
        xi : dict
            The standard normal draws of this step, per source (``v``, ``n``).

        Returns
        -------
        ndarray
        """
        if self._batch is not None:
            return self._compiled_drift(t, Z, xi)
        X, Xh, Xr = self.split(Z)
        u = self.control(Xh, Xr, t)
        dx = self.plant.drift(t, X, u, xi["v"])
        y = self.output(t, X, xi["n"])
        dxh = self.observer_drift(Xh, u, y, t)
        dxr = self.reference.derivative(
            Xr, np.broadcast_to(self.r(t), (Z.shape[0], self.reference.B.shape[1]))
        )
        return np.hstack([dx, dxh, dxr])
