"""The designed gains as functions of the estimate: ``K_{j,1}(x̂), K_{j,2}(x̂), L_j(x̂)`` of (13)/(10).

A gain set holds one coefficient matrix per gain index g, and interpolation
weights ``ω_g(x̂)``. For ``"pdc"`` they are the memberships h_j(x̂); for
``"scheduled"`` the multilinear corner weights of the scheduling box, which
are polynomials in the scheduling states; for ``"common"`` a single 1.
So ``K₁(x̂) = Σ_g ω_g(x̂) K_{g,1}`` and the controller (14) is
``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂) x̄_r``. Both numpy (batched) and CasADi forms
are given; the CasADi form is what the code generator emits.

An optional start-up observer gain ``L_start`` (Kalman observers,
:mod:`toolbox.synthesis.kalman`) is blended into the running gain over a time window
``[t₀, t₁]``: ``L(t, x̂) = (1 − σ(t)) L_start(x̂) + σ(t) L(x̂)`` with σ the
quintic :func:`smooth_step`. Both gain sets are certified
with the same Lyapunov function (:func:`toolbox.synthesis.step2.solve_step2`), and Γ is
affine in L, so every blend is certified too.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.augmented.vertices import corner_weights
from toolbox.errors import SchemaError
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = ["GainSchedule", "smooth_step"]


def smooth_step(t, t0: float, t1: float):
    """Quintic ``0 → 1`` on ``[t0, t1]``, with zero first and second derivatives at both ends.

    Used for the smooth joint of f_a in (37) ("fitted by a smooth function
    within 24 s < t < 26 s") and for the start-up blend of observer gains
    (:class:`toolbox.augmented.gains.GainSchedule`). ``t`` is a float, an array or a
    CasADi SX expression (then so is the result).
    """
    if isinstance(t, ca.SX):
        s = ca.fmin(ca.fmax((t - t0) / (t1 - t0), 0.0), 1.0)
    else:
        s = np.clip((np.asarray(t, dtype=float) - t0) / (t1 - t0), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


@dataclass
class GainSchedule:
    """Gains ``K1, K2 (G, m, N)`` and ``L (G, N, p)`` with their interpolation weights.

    Attributes
    ----------
    mode : {"common", "pdc", "scheduled"}
    K1, K2, L : ndarray
    fm : FuzzyModel
        For the memberships (``"pdc"``) and the state indices.
    variables : tuple of str
        Scheduling variables (``"scheduled"``).
    corners : ndarray (G, q)
        Scheduling corners (``"scheduled"``).
    L_start : ndarray (G, N, p) or None
        Start-up observer gains, blended into ``L`` over ``startup``.
    startup : (float, float) or None
        The blend window ``[t₀, t₁]`` (s): ``L_start`` before t₀, ``L`` after t₁.
    """

    mode: str
    K1: np.ndarray
    K2: np.ndarray
    L: np.ndarray
    fm: FuzzyModel
    variables: tuple[str, ...] = ()
    corners: np.ndarray | None = None
    L_start: np.ndarray | None = None
    startup: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if (self.L_start is None) != (self.startup is None):
            raise SchemaError("gains: L_start and startup come together (both or neither)")
        if self.L_start is not None and np.shape(self.L_start) != np.shape(self.L):
            raise SchemaError(
                f"gains: L_start has shape {np.shape(self.L_start)}, L {np.shape(self.L)}; they must match"
            )
        if self.startup is not None and not (0.0 <= self.startup[0] < self.startup[1]):
            raise SchemaError(f"gains: startup window {self.startup} must be 0 ≤ t₀ < t₁ (s)")

    def startup_weight(self, t):
        """σ(t): 0 on the start-up gains, 1 on the running gains (1 without a start-up).

        ``t`` is a float, an array or a CasADi SX scalar.
        """
        if self.startup is None:
            return 1.0
        return smooth_step(t, *self.startup)

    def observer_gain(
        self, xs: np.ndarray, t: float | np.ndarray, h: np.ndarray | None = None
    ) -> np.ndarray:
        """``L(t, x̂)`` of (10) at the plant-state rows of ``xs`` → (S, N, p); t scalar or (S,)."""
        w = self.weights(xs, h)
        L = np.einsum("sg,g...->s...", w, self.L)
        if self.startup is None:
            return L
        sigma = np.broadcast_to(self.startup_weight(t), (w.shape[0],))[:, None, None]
        return sigma * L + (1.0 - sigma) * np.einsum("sg,g...->s...", w, self.L_start)

    def observer_gain_sx(self, x: ca.SX, t: ca.SX) -> ca.SX:
        """``L(t, x̂)`` as a CasADi matrix of the plant states of x̂ and the time t."""
        w = self.weights_sx(x)
        L = _blend_sx(w, self.L)
        if self.startup is None:
            return L
        sigma = self.startup_weight(t)
        return sigma * L + (1 - sigma) * _blend_sx(w, self.L_start)

    def weights(self, xs: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """``ω_g`` at the plant-state rows of ``xs`` (S, n) → (S, G); ``h`` overrides memberships."""
        xs = np.atleast_2d(xs)
        if self.mode == "common":
            return np.ones((xs.shape[0], 1))
        if self.mode == "pdc":
            return self.fm.membership(xs) if h is None else h
        idx = [self.fm.system.state_index(v) for v in self.variables]
        return corner_weights(xs[:, idx], self.corners)

    def blended(self, xs: np.ndarray, h: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``K1(x̂), K2(x̂), L(x̂)`` at the rows of ``xs`` → (S, m, N), (S, m, N), (S, N, p)."""
        w = self.weights(xs, h)
        return {k: np.einsum("sg,g...->s...", w, getattr(self, k)) for k in ("K1", "K2", "L")}

    def control(self, xhat: np.ndarray, xr: np.ndarray) -> np.ndarray:
        """Controller (14): ``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂)x̄_r`` for rows of x̂ (S, N), x̄_r (S, N)."""
        xhat, xr = np.atleast_2d(xhat), np.atleast_2d(xr)
        n = self.fm.system.n_states
        g = self.blended(xhat[:, :n])
        return np.einsum("smn,sn->sm", g["K1"], xhat - xr) + np.einsum("smn,sn->sm", g["K2"], xr)

    def weights_sx(self, x: ca.SX) -> ca.SX:
        """``ω(x̂)`` as a CasADi column (premises and scheduling variables clamped to their box)."""
        if self.mode == "common":
            return ca.SX.ones(1, 1)
        if self.mode == "pdc":
            return self.fm.membership_sx(x)
        lo, hi = self.corners.min(axis=0), self.corners.max(axis=0)
        t = [
            (ca.fmin(ca.fmax(x[self.fm.system.state_index(v)], lo[k]), hi[k]) - lo[k])
            / (hi[k] - lo[k])
            for k, v in enumerate(self.variables)
        ]
        out = []
        for c in self.corners:
            w = ca.SX(1)
            for k in range(len(self.variables)):
                w = w * (t[k] if c[k] == hi[k] else 1 - t[k])
            out.append(w)
        return ca.vertcat(*out)

    def control_sx(self, xhat: ca.SX, xr: ca.SX) -> ca.SX:
        """Controller (14) as a CasADi expression of x̂ (N) and x̄_r (N)."""
        w = self.weights_sx(xhat[: self.fm.system.n_states])
        return ca.mtimes(_blend_sx(w, self.K1), xhat - xr) + ca.mtimes(_blend_sx(w, self.K2), xr)


def _blend_sx(w: ca.SX, mats: np.ndarray) -> ca.SX:
    """``Σ_g w_g M_g`` as a CasADi matrix."""
    return sum((w[g] * ca.DM(mats[g]) for g in range(mats.shape[0])), ca.SX.zeros(*mats.shape[1:]))
