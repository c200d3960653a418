"""The designed gains as functions of the estimate: ``K_{j,1}(x̂), K_{j,2}(x̂), L_j(x̂)`` of (13)/(10).

A gain set holds one coefficient matrix per gain index g, and interpolation
weights ``ω_g(x̂)``. For ``"pdc"`` they are the memberships h_j(x̂); for
``"scheduled"`` the multilinear corner weights of the scheduling box, which
are polynomials in the scheduling states; for ``"common"`` a single 1.
So ``K₁(x̂) = Σ_g ω_g(x̂) K_{g,1}`` and the controller (14) is
``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂) x̄_r + K₃(x̂) r``; the feedforward ``K₃`` of the
reference input r is not in (14) (:mod:`toolbox.synthesis.feedforward`). Both numpy (batched) and CasADi forms
are given; the CasADi form is what the code generator emits.

An optional start-up observer gain ``L_start`` (Kalman observers,
:mod:`toolbox.synthesis.kalman`) is blended into the running gain over a time window
``[t₀, t₁]``: ``L(t, x̂) = (1 − σ(t)) L_start(x̂) + σ(t) L(x̂)`` with σ the
quintic :func:`smooth_step`. Both gain sets are certified
with the same Lyapunov function (:func:`toolbox.synthesis.step2.solve_step2`), and Γ is
affine in L, so every blend is certified too.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.errors import SchemaError
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = ["GainSchedule", "smooth_step"]


def smooth_step(t, t0: float, t1: float):
    """Quintic ``0 → 1`` on ``[t0, t1]``, with zero first and second derivatives at both ends.

    Used for the smooth joint of f_a in (37) ("fitted by a smooth function
    within 24 s < t < 26 s") and for the start-up blend of observer gains
    (:class:`toolbox.augmented.gains.GainSchedule`). ``t`` is a float, an array or a
    CasADi SX expression (then so is the result).

    Parameters
    ----------
    t : float, ndarray or ca.SX
        Time.
    t0 : float
        Start of the step.
    t1 : float
        End of the step.

    Returns
    -------
    float, ndarray or ca.SX
        The step's value, of the kind of ``t``.
    """
    if isinstance(t, ca.SX):
        s = ca.fmin(ca.fmax((t - t0) / (t1 - t0), 0.0), 1.0)
    elif isinstance(t, float | int):  # one time (a scenario's signal, per step): plain floats
        s = min(max((float(t) - t0) / (t1 - t0), 0.0), 1.0)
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
    K3 : ndarray (G, m, n) or None
        Feedforward of the reference input r (None: no such term).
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
    K3: np.ndarray | None = None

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

        Parameters
        ----------
        t : float, ndarray or ca.SX
            Time.

        Returns
        -------
        float, ndarray or ca.SX
            σ(t).
        """
        if self.startup is None:
            return 1.0
        return smooth_step(t, *self.startup)

    # -- the symbolic builders: the one definition of each gain ------------------------
    def weights_sx(self, x: ca.SX) -> ca.SX:
        """``ω(x̂)`` as a CasADi column (premises and scheduling variables clamped to their box).

        Parameters
        ----------
        x : ca.SX
            The estimate's plant-state symbols.

        Returns
        -------
        ca.SX
            (G, 1) gain weights.
        """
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

    def gains_sx(self, w: ca.SX, t: ca.SX | None = None) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``K₁ = Σω_g K_{1,g}``, ``K₂``, and ``L(t) = σ(t)Σω_g L_g + (1 − σ(t))Σω_g L_start,g``.

        ``t = None`` gives the running observer gain.

        Parameters
        ----------
        w : ca.SX
            The gain weights ω (:meth:`weights_sx`).
        t : ca.SX, optional
            The time, for the start-up blend.

        Returns
        -------
        tuple[ca.SX, ca.SX, ca.SX]
            ``(K₁, K₂, L)``.
        """
        L = _blend_sx(w, self.L)
        if self.startup is not None and t is not None:
            sigma = self.startup_weight(t)
            L = sigma * L + (1 - sigma) * _blend_sx(w, self.L_start)
        return _blend_sx(w, self.K1), _blend_sx(w, self.K2), L

    @property
    def n_reference_input(self) -> int:
        """Size of the reference input r of (11)."""
        return self.fm.system.n_states

    def control_sx(self, xhat: ca.SX, xr: ca.SX, r: ca.SX | None = None) -> ca.SX:
        """Controller (14) with feedforward: ``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂)x̄_r + K₃(x̂)r``.

        ``r`` may be None only for a schedule without K₃.

        Parameters
        ----------
        xhat : ca.SX
            The estimate x̂ (N,).
        xr : ca.SX
            The reference state x̄_r (N,).
        r : ca.SX, optional
            The reference input r.

        Returns
        -------
        ca.SX
            u (m,).
        """
        w = self.weights_sx(xhat[: self.fm.system.n_states])
        K1, K2, _ = self.gains_sx(w)
        u = ca.mtimes(K1, xhat - xr) + ca.mtimes(K2, xr)
        if self.K3 is not None:
            if r is None:
                raise SchemaError("gains: this schedule has a feedforward K3 of r; give r")
            u = u + ca.mtimes(_blend_sx(w, self.K3), r)
        return u

    def observer_gain_sx(self, x: ca.SX, t: ca.SX) -> ca.SX:
        """``L(t, x̂)`` of (10) as a CasADi matrix of the plant states of x̂ and the time t.

        Parameters
        ----------
        x : ca.SX
            The estimate's plant-state symbols.
        t : ca.SX
            The time.

        Returns
        -------
        ca.SX
            (N, p).
        """
        return self.gains_sx(self.weights_sx(x), t)[2]

    # -- numeric evaluation over batches, through CasADi functions of the builders -----
    @functools.cached_property
    def _functions(self) -> dict[str, ca.Function]:
        n, N, G = self.fm.system.n_states, self.L.shape[1], self.L.shape[0]
        x, xh, xr = ca.SX.sym("x", n), ca.SX.sym("xhat", N), ca.SX.sym("xr", N)
        r = ca.SX.sym("r", self.n_reference_input)
        w, t = ca.SX.sym("w", G), ca.SX.sym("t")
        K1, K2, L = self.gains_sx(w, t if self.startup is not None else None)
        return {
            "weights": ca.Function("weights", [x], [self.weights_sx(x)]),
            "gains": ca.Function("gains", [w, t], [ca.vec(K1), ca.vec(K2), ca.vec(L)]),
            "running": ca.Function("running", [w], [ca.vec(self.gains_sx(w)[2])]),
            "control": ca.Function("control", [xh, xr, r], [self.control_sx(xh, xr, r)]),
        }

    def control_function(self) -> ca.Function:
        """``(x̂, x̄_r, r) → u`` of (14) as a CasADi function (for compiling over batches).

        Returns
        -------
        ca.Function
        """
        return self._functions["control"]

    def weights(self, xs: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """``ω_g`` at the plant-state rows of ``xs`` (S, n) → (S, G); ``h`` overrides memberships.

        Parameters
        ----------
        xs : ndarray
            (S, n) plant states, or augmented states whose first n entries are the plant's.
        h : ndarray, optional
            (S, l) memberships overriding those at ``xs``.

        Returns
        -------
        ndarray
            (S, G) gain weights.
        """
        xs = np.atleast_2d(xs)
        if self.mode == "pdc" and h is not None:
            return np.atleast_2d(h)
        return _rows(self._functions["weights"], xs)[0]

    def blended(self, xs: np.ndarray, h: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Running ``K1(x̂), K2(x̂), L(x̂)`` at the rows of ``xs`` → (S, m, N), (S, m, N), (S, N, p).

        Parameters
        ----------
        xs : ndarray
            (S, n) plant states, or augmented states whose first n entries are the plant's.
        h : ndarray, optional
            (S, l) memberships overriding those at ``xs``.

        Returns
        -------
        dict[str, ndarray]
            ``{"K1", "K2", "L"}``.
        """
        w = self.weights(xs, h)
        K1, K2, _ = _rows(self._functions["gains"], w, np.ones((w.shape[0], 1)))
        (L,) = _rows(self._functions["running"], w)
        return {"K1": _unvec(K1, self.K1.shape[1:]), "K2": _unvec(K2, self.K2.shape[1:]),
                "L": _unvec(L, self.L.shape[1:])}  # fmt: skip

    def observer_gain(
        self, xs: np.ndarray, t: float | np.ndarray, h: np.ndarray | None = None
    ) -> np.ndarray:
        """``L(t, x̂)`` of (10) at the plant-state rows of ``xs`` → (S, N, p); t scalar or (S,).

        Parameters
        ----------
        xs : ndarray
            (S, n) plant states, or augmented states whose first n entries are the plant's.
        t : float | ndarray
            Time, a scalar or one per row.
        h : ndarray, optional
            (S, l) memberships overriding those at ``xs``.

        Returns
        -------
        ndarray
            (S, N, p).
        """
        w = self.weights(xs, h)
        ts = np.broadcast_to(np.asarray(t, dtype=float), (w.shape[0],))[:, None]
        return _unvec(_rows(self._functions["gains"], w, ts)[2], self.L.shape[1:])

    def control(self, xhat: np.ndarray, xr: np.ndarray, r: np.ndarray | None = None) -> np.ndarray:
        """Controller (14) for rows of x̂ (S, N), x̄_r (S, N) and r (S, n) → (S, m).

        ``r`` None is 0 (no reference input, e.g. a design without feedforward).

        Parameters
        ----------
        xhat : ndarray
            (S, N) estimates.
        xr : ndarray
            (S, N) reference states.
        r : ndarray, optional
            (S, n_r) reference inputs.

        Returns
        -------
        ndarray
            (S, m) inputs.
        """
        xhat, xr = np.atleast_2d(xhat), np.atleast_2d(xr)
        r = np.zeros((xhat.shape[0], self.n_reference_input)) if r is None else r
        r = np.broadcast_to(np.atleast_2d(r), (xhat.shape[0], self.n_reference_input))
        return _rows(self._functions["control"], xhat, xr, r)[0]


def _rows(fn: ca.Function, *args: np.ndarray) -> list[np.ndarray]:
    """``fn`` at every row of the (S, ·) arrays ``args`` → one (S, ·) array per output."""
    S = args[0].shape[0]
    out = fn(*[np.asarray(a, dtype=float).T for a in args])
    out = out if isinstance(out, tuple) else (out,)
    return [np.asarray(o, dtype=float).reshape(-1, S, order="F").T for o in out]


def _unvec(rows: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Rows of column-major ``vec(M)`` → (S, *shape)."""
    return rows.reshape(rows.shape[0], shape[1], shape[0]).transpose(0, 2, 1)


def _blend_sx(w: ca.SX, mats: np.ndarray) -> ca.SX:
    """``Σ_g w_g M_g`` as a CasADi matrix."""
    return sum((w[g] * ca.DM(mats[g]) for g in range(mats.shape[0])), ca.SX.zeros(*mats.shape[1:]))
