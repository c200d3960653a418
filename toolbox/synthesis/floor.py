"""The structural floor of the index (15): the ρ no causal observer and controller can beat.

A disturbance the measurements cannot see cannot be attenuated. Freeze the
plant (8) at a point of the region × scheduling box, as the lower bound does
(:mod:`toolbox.synthesis.lower_bound`), and take its mean dynamics
``(Ā + λŌ, D₁)`` from v̄ = [v; δ̄; n] (the reference r is known to the
controller and is left out). A v̄ whose output is ``y ≡ 0`` from rest leaves
every causal observer and controller where they were: x̂ and u do not move, so
the state deviation δ it causes is both a tracking error and an estimation
error, and

    z = Q̃^{1/2} [0; δ_t; δ]   (x̃ = [x̄_r; x̄; e], no input part).

By Parseval such inputs are, frequency by frequency, the null space of the
output's response ``G_y(jω) = C̄(jωI − A)⁻¹D₁ + D₂``, and

    floor = sup_ω  σ_max(G_z(jω) N(jω))²,  N(jω) an orthonormal basis of ker G_y(jω),

(narrow-band inputs at ω attain it; an unstable or integrating mode is
avoided by an all-pass factor of the input, which changes neither energy).
Every design of this plant with these weights has ρ ≥ floor at that point;
the maximum over the points is recorded. Examples: with the AGV's weights, a
constant offset in X and a constant noise on the measured X cancel, and X
only integrates, so no design beats ρ = Q_T,X + Q_E,X = 4 without the faults
(NOTES); an integrator ẋ = v, y = x + n gives q_T + q_E
(``tests/test_lower_bound.py``).

Like the lower bound it is a statement about the mean plant: the Wiener and
Poisson terms are averaged out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from toolbox.synthesis.conditions import Weights

__all__ = ["StructuralFloor", "frozen_floor", "structural_floor"]

#: Frequencies of the sweep, from a ten-thousandth of the slowest mode to a thousand times the
#: fastest (log-spaced, about 8 a decade), before the local refinement of the best.
_SWEEP = 80
#: Singular values of G_y(jω) below this fraction of the largest count as its null space.
_NULL_TOL = 1e-9


@dataclass(frozen=True)
class StructuralFloor:
    """The structural floor of ρ over the points evaluated.

    Attributes
    ----------
    value : float
        ``max_x sup_ω σ_max(G_z N)²`` found; 0 when every disturbance is seen.
    point : list of float
        The plant state where it was found.
    frequency : float
        The frequency (rad/s) of the invisible input that attains it; the lowest
        of the sweep means "as ω → 0" (a constant that integrates).
    evaluated : int
        Frozen points evaluated.
    """

    value: float
    point: list[float]
    frequency: float
    evaluated: int

    def to_dict(self) -> dict:
        """JSON-ready form.

        Returns
        -------
        dict
        """
        return {"value": self.value, "point": self.point, "frequency_rad_s": self.frequency,
                "evaluated": self.evaluated}  # fmt: skip


def _matrices(plant: dict, w: Weights):
    """``(A, B, C_y, D_y, C_z)`` of the frozen mean plant from v̄ to y and to z."""
    A = plant["A"] + w.jump_intensity * plant["O"]
    nv = w.D1.shape[1]
    scale = np.ones(nv) if w.scale is None else np.asarray(w.scale)[:nv]
    t, N = w.n_tracked, w.N
    lift = np.zeros((2 * t + N, N))  # δ ↦ [δx̄_r; δx̄; δe] = [0; δ_t; δ]
    lift[t : 2 * t, :t] = np.eye(t)
    lift[2 * t :] = np.eye(N)
    lam, vec = np.linalg.eigh(w.Q)
    Qh = (vec * np.sqrt(np.clip(lam, 0.0, None))).T
    return A, w.D1 * scale, plant["C"], w.D2 * scale, Qh @ lift


def _ratios(A, B, Cy, Dy, Cz, omegas: np.ndarray) -> np.ndarray:
    """``sup |z|²/|v̄|²`` over the inputs at each ω whose output vanishes: ``σ_max(G_z N)²``.

    Solved on the pencil ``[[jωI − A, −B], [C_y, D_y]]·[δ; v̄] = 0`` rather than through
    ``(jωI − A)⁻¹``, whose entries grow as ω^{−k} near integrators and would blur the null
    space: its basis ``[Z_δ; Z_v]`` gives the ratio ``σ_max(C_z Z_δ R⁻¹)²`` with ``Z_v = QR``.
    """
    n = A.shape[0]
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    M = np.zeros((omegas.size, n + Cy.shape[0], n + B.shape[1]), dtype=complex)
    M[:, :n, :n] = 1j * omegas[:, None, None] * np.eye(n) - A
    M[:, :n, n:] = -B
    M[:, n:, :n], M[:, n:, n:] = Cy, Dy
    _u, s, vh = np.linalg.svd(M)  # batched over the frequencies
    out = np.zeros(omegas.size)
    for k in range(omegas.size):
        rank = int(np.sum(s[k] > _NULL_TOL * max(float(s[k, 0]) if s.shape[1] else 0.0, 1e-300)))
        Z = vh[k, rank:].conj().T
        if Z.shape[1] == 0:
            continue
        _q, r = np.linalg.qr(Z[n:])
        if np.abs(np.diag(r)).min(initial=np.inf) <= _NULL_TOL * max(np.abs(r).max(), 1e-300):
            out[k] = np.inf  # a mode at jω the outputs do not see, moving with no input
            continue
        out[k] = np.linalg.svd(Cz @ Z[:n] @ np.linalg.inv(r), compute_uv=False)[0] ** 2
    return out


def frozen_floor(plant: dict, w: Weights) -> tuple[float, float]:
    """The floor at one frozen point: ``(sup_ω σ_max(G_z N)², ω at the supremum)``.

    Parameters
    ----------
    plant : dict
        ``A, C, O`` of the augmented plant (8) blended at the point
        (:func:`toolbox.synthesis.lower_bound.frozen_plants`).
    w : Weights
        The design's weights (15): ``Q̃``, D₁, D₂, λ and the scale of ṽ.

    Returns
    -------
    tuple[float, float]
    """
    mats = _matrices(plant, w)
    modes = np.abs(np.linalg.eigvals(mats[0]))
    modes = modes[modes > 1e-9]
    slow, fast = (modes.min(), modes.max()) if modes.size else (1.0, 1.0)
    grid = np.logspace(np.log10(1e-4 * slow), np.log10(1e3 * fast), _SWEEP)
    values = _ratios(*mats, grid)
    k = int(np.argmax(values))
    best, best_w = float(values[k]), float(grid[k])
    if 0 < k < grid.size - 1 and np.isfinite(best):  # an interior peak: refine it in log ω
        lo, hi = np.log10(grid[k - 1]), np.log10(grid[k + 1])
        res = minimize_scalar(lambda lw: -_ratios(*mats, 10.0**lw)[0], bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-4})  # fmt: skip
        if -res.fun > best:
            best, best_w = float(-res.fun), float(10.0**res.x)
    return best, best_w


def structural_floor(fm, faults, weights: Weights, X: np.ndarray) -> StructuralFloor:
    """The largest frozen-point floor over the plant states X (rows).

    Parameters
    ----------
    fm : FuzzyModel
        The plant's fuzzy model, frozen at each row of X.
    faults : FaultModelSpec
        The design's fault models (with its leak): their states are moved by the fault-rate
        channels of v̄, and a sensor fault the outputs cannot tell from noise is invisible.
    weights : Weights
        The design's index (15).
    X : ndarray (S, n)
        Plant states in the region × scheduling box.

    Returns
    -------
    StructuralFloor
    """
    from toolbox.synthesis.lower_bound import frozen_plants

    X = np.atleast_2d(X)
    best = (0.0, float("nan"), 0)
    for s, plant in enumerate(frozen_plants(fm, faults, X)):
        value, omega = frozen_floor(plant, weights)
        if value > best[0]:
            best = (value, omega, s)
    return StructuralFloor(best[0], X[best[2]].tolist(), best[1], X.shape[0])
