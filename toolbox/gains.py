"""The designed gains as functions of the estimate: ``K_{j,1}(x̂), K_{j,2}(x̂), L_j(x̂)`` of (13)/(10).

A gain set holds one coefficient matrix per gain index g, and interpolation
weights ``ω_g(x̂)``. For ``"pdc"`` they are the memberships h_j(x̂); for
``"scheduled"`` the multilinear corner weights of the scheduling box, which
are polynomials in the scheduling states; for ``"common"`` a single 1.
So ``K₁(x̂) = Σ_g ω_g(x̂) K_{g,1}`` and the controller (14) is
``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂) x̄_r``. Both numpy (batched) and CasADi forms
are given; the CasADi form is what the code generator emits.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .fuzzy_model import FuzzyModel
from .vertices import corner_weights

__all__ = ["GainSchedule", "schedule_from_design"]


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
    """

    mode: str
    K1: np.ndarray
    K2: np.ndarray
    L: np.ndarray
    fm: FuzzyModel
    variables: tuple[str, ...] = ()
    corners: np.ndarray | None = None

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
        K1 = sum(
            (w[g] * ca.DM(self.K1[g]) for g in range(self.K1.shape[0])),
            ca.SX.zeros(*self.K1.shape[1:]),
        )
        K2 = sum(
            (w[g] * ca.DM(self.K2[g]) for g in range(self.K2.shape[0])),
            ca.SX.zeros(*self.K2.shape[1:]),
        )
        return ca.mtimes(K1, xhat - xr) + ca.mtimes(K2, xr)


def schedule_from_design(doc: dict, fm: FuzzyModel) -> GainSchedule:
    """The :class:`GainSchedule` of a loaded ``design.json`` (:func:`toolbox.design.load_design_json`).

    Parameters
    ----------
    doc : dict
        The validated document; its gains are ndarrays.
    fm : FuzzyModel
        The fuzzy model the design was made for (same hash).
    """
    g = doc["gains"]
    sched = doc["scheduling"]
    return GainSchedule(
        g["mode"],
        np.asarray(g["K1"]),
        np.asarray(g["K2"]),
        np.asarray(g["L"]),
        fm,
        tuple(sched["variables"]),
        np.asarray(sched["corners"], dtype=float),
    )
