"""The closed loop of Section III: true plant (1), fuzzy observer (10), reference model (12), controller (14).

The stacked state is ``z = [x; x̂; x̄_r]``: the true nonlinear state (not the
fuzzy model), the observer's estimate of the augmented state (8) (plant
states and both smoothed fault chains), and the extended reference. With
``ω(x̂)`` the gain weights (:class:`toolbox.gains.GainSchedule`) and ``h(x̂)``
the memberships:

* ``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂)x̄_r`` (14); the columns of K₁ on the fault
  states feed the estimated faults back: active fault compensation;
* ``dx = [f(x) + g(x)u + d_a(x)f_a(t) + v]dt + h(x)dw + o(x)dp`` (1);
* ``y = c(x) + d_s(x)f_s(t) + n``;
* ``dx̂ = Σ h_i(x̂)[Ā_i(x̂)x̂ + B̄_i(x̂)u] + L(x̂)(y − Σ h_i C̄_i(x̂)x̂)`` (10);
* ``dx̄_r = Ā_r x̄_r + B̄_r r(t)`` (12).

Noise convention (the paper states variances only): the process noise v and
the measurement noise n are drawn once per step, ``N(0, σ²)``, and held over
the step; the observer sees the measurement of the current step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .faults import FaultModelSpec
from .fuzzy_model import FuzzyModel
from .gains import GainSchedule
from .reference import ReferenceModel
from .vertices import augmented_rules

__all__ = ["ObserverBasedLoop"]


def _batched(fn: ca.Function, shape: tuple[int, int]):
    def call(X: np.ndarray) -> np.ndarray:
        vals = np.asarray(fn(X.T))
        return vals.T.reshape(X.shape[0], shape[1], shape[0]).transpose(0, 2, 1)

    return call


@dataclass
class ObserverBasedLoop:
    """Vector fields of the closed loop, for :func:`toolbox.simulate.simulate_sde`.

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
    """

    fm: FuzzyModel
    faults: FaultModelSpec
    schedule: GainSchedule
    reference: ReferenceModel
    r: Callable[[float], np.ndarray]
    f_a: Callable[[float], np.ndarray]
    f_s: Callable[[float], np.ndarray]
    v_std: float | np.ndarray = 0.0
    n_std: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        sysm = self.fm.system
        self.n = sysm.n_states
        self.N = self.reference.A.shape[0]
        self.p = sysm.n_outputs
        terms = sysm.terms()
        self._terms = {
            k: _batched(ca.Function(k, [sysm.x], [terms[k]]), terms[k].shape)
            for k in ("f", "g", "d_a", "h", "o", "c", "d_s")
        }

    # -- pieces -------------------------------------------------------------------------
    @property
    def sources(self) -> dict[str, int]:
        """Extra noise sources of the simulator: process noise v and measurement noise n."""
        return {"v": self.n, "n": self.p}

    def split(self, Z: np.ndarray):
        """``x, x̂, x̄_r`` from stacked rows."""
        n, N = self.n, self.N
        return Z[:, :n], Z[:, n : n + N], Z[:, n + N :]

    def output(self, t: float, X: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """``y = c(x) + d_s(x) f_s(t) + n`` for rows of x."""
        y = self._terms["c"](X)[..., 0]
        fs = np.atleast_1d(self.f_s(t))
        if fs.size:
            y = y + np.einsum("pij,j->pi", self._terms["d_s"](X), fs)
        return y if noise is None else y + self.n_std * noise

    def control(self, Xh: np.ndarray, Xr: np.ndarray) -> np.ndarray:
        """Controller (14)."""
        return self.schedule.control(Xh, Xr)

    def observer_drift(self, Xh: np.ndarray, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Right-hand side of the observer (10) for rows of x̂."""
        xs = Xh[:, : self.n]
        h = self.fm.membership(xs)
        rules = augmented_rules(self.fm, self.faults, xs)
        A = np.einsum("pl,lpij->pij", h, rules.A)
        B = np.einsum("pl,lpij->pij", h, rules.B)
        C = np.einsum("pl,lpij->pij", h, rules.C)
        L = self.schedule.blended(xs)["L"]
        yhat = np.einsum("pij,pj->pi", C, Xh)
        return (
            np.einsum("pij,pj->pi", A, Xh)
            + np.einsum("pij,pj->pi", B, u)
            + np.einsum("pij,pj->pi", L, y - yhat)
        )

    # -- the simulator's callbacks -------------------------------------------------------
    def drift(self, t: float, Z: np.ndarray, xi: dict) -> np.ndarray:
        """Drift of the stacked loop; ``xi`` holds the standard normal draws v, n of this step."""
        X, Xh, Xr = self.split(Z)
        u = self.control(Xh, Xr)
        fa = np.atleast_1d(self.f_a(t))
        dx = self._terms["f"](X)[..., 0] + np.einsum("pij,pj->pi", self._terms["g"](X), u)
        if fa.size:
            dx = dx + np.einsum("pij,j->pi", self._terms["d_a"](X), fa)
        dx = dx + self.v_std * xi["v"]
        y = self.output(t, X, xi["n"])
        dxh = self.observer_drift(Xh, u, y)
        dxr = self.reference.derivative(
            Xr, np.broadcast_to(self.r(t), (Z.shape[0], self.reference.B.shape[1]))
        )
        return np.hstack([dx, dxh, dxr])

    def diffusion(self, t: float, Z: np.ndarray) -> np.ndarray:
        """Wiener term: the plant's h(x); the observer and reference are noise-free."""
        out = np.zeros_like(Z)
        out[:, : self.n] = self._terms["h"](Z[:, : self.n])[..., 0]
        return out

    def jump(self, t: float, Z: np.ndarray) -> np.ndarray:
        """Poisson term: the plant's o(x)."""
        out = np.zeros_like(Z)
        out[:, : self.n] = self._terms["o"](Z[:, : self.n])[..., 0]
        return out
