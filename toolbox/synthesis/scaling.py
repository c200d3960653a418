"""Automatic scaling: Steps I and II solved in normalised coordinates, the results mapped back.

A plant written in SI units can give the solver numbers that span ten orders of
magnitude (a suspension: positions of 0.1 m, forces of 10⁴ N), and the SDP then
stops with a numerical error although the problem is well posed. Before any
SOS problem is built, :func:`plant_similarity` chooses a diagonal change of
coordinates and of time from the plant alone,

    x̄ = D x̃,   u = D_u ũ,   y = D_y ỹ,   t = τ t̃,

and :class:`Similarity` maps the vertex models, the weights, the mismatch box and
the observer disk to it. ṽ and z are not changed, so ρ is the same number in both
coordinates. Steps I and II are solved on the normalised data, and the gains and
the Lyapunov matrices are mapped back (:meth:`Similarity.physical_step1`,
:meth:`Similarity.physical_step2`); everything after them (the sampled check, the
lower bound, the set of validity, the simulation, the C) works in the plant's own
units.

The scales are *equivariant*: writing the plant in other units (metres or
millimetres, newtons or kilonewtons, seconds or milliseconds) multiplies them by
the conversion factors, so the normalised problem, and hence the design, is the
same (``tests/test_scaling.py``). The rules:

* a plant state: the larger bound of the region or the scheduling box; a state nothing
  bounds gets the scale that balances its row and column of D⁻¹|A|D (Osborne), e.g. a
  velocity its position's scale times the natural frequency; a state that only
  integrates others (no row depends on it: the position of a trim) gets the scale at
  which its row's rate is the rate of the others;
* a fault chain: the column of its fault in Ā (actuator) or C̄ (sensor) has unit norm;
* an input: its column of D⁻¹B̄ has unit norm, the largest over the vertices;
* an output: its row of C̄ D on the plant states has unit norm;
* time: τ = 1 / max ‖D⁻¹ A D‖₂ over the vertices (the plant block), its fastest rate;
  the input and fault scales are taken after it, from τB and τG.

The margin ε of Steps I and II applies in the normalised coordinates: it is a
numerical safeguard, and there it means the same in every unit system.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from toolbox.augmented.vertices import AugmentedRules
from toolbox.synthesis.conditions import Weights
from toolbox.synthesis.mismatch import JacobianBox
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step2 import Step2Result

__all__ = ["Similarity", "plant_similarity"]


def _congruent(M: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``diag(left) · M · diag(right)`` on the last two axes."""
    return np.asarray(M) * left[:, None] * right[None, :]


@dataclass(frozen=True)
class Similarity:
    """The change of coordinates ``x̄ = D x̃, u = D_u ũ, y = D_y ỹ, t = τ t̃``.

    Attributes
    ----------
    x : ndarray (N,)
        Diagonal of D on the augmented state x̄ = [x; F_a; F_s].
    u, y : ndarray (m,), (p,)
    tau : float
        Time unit of the normalised problem, in the plant's time unit.
    n : int
        Plant states (the first n entries of ``x``).
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    tau: float
    n: int

    # -- data into normalised coordinates ------------------------------------
    def rules(self, r: AugmentedRules) -> AugmentedRules:
        """Ã = τD⁻¹ĀD, B̃ = τD⁻¹B̄D_u, C̃ = D_y⁻¹C̄D, H̃ = √τ D⁻¹H̄D, Õ = D⁻¹ŌD (jumps: λ → τλ).

        Parameters
        ----------
        r : AugmentedRules
            The augmented vertex models (8).

        Returns
        -------
        AugmentedRules
        """
        d, t = self.x, self.tau
        return replace(
            r,
            A=t * _congruent(r.A, 1 / d, d),
            B=t * _congruent(r.B, 1 / d, self.u),
            C=_congruent(r.C, 1 / self.y, d),
            H=np.sqrt(t) * _congruent(r.H, 1 / d, d),
            O=_congruent(r.O, 1 / d, d),
        )

    def weights(self, w: Weights) -> Weights:
        """Q̃ = D_ξ Q D_ξ on ξ = [x̄_r; x̄; e], R̃ = D_u R D_u, the reference model and D₁, D₂;
        a noise floor as H̄ and Ō are: s̃ = √τ D_ξ⁻¹s, j̃ = D_ξ⁻¹j.

        Parameters
        ----------
        w : Weights
            The design's weights of (15).

        Returns
        -------
        Weights
        """
        d, t, Nt = self.x, self.tau, w.n_tracked
        dr = d[: w.Ar.shape[0]]
        xi = np.concatenate([d[:Nt], d[:Nt], d])
        floor = (
            None
            if w.floor is None
            else replace(
                w.floor, diffusion=np.sqrt(t) * w.floor.diffusion / xi, jump=w.floor.jump / xi
            )
        )
        return replace(
            w,
            Q=_congruent(w.Q, xi, xi),
            R=_congruent(w.R, self.u, self.u),
            Ar=t * _congruent(w.Ar, 1 / dr, dr),
            Br=t * w.Br / dr[:, None],  # r is a signal of ṽ: unchanged
            D1=t * w.D1 / d[:, None],
            D2=w.D2 / self.y[:, None],
            jump_intensity=t * w.jump_intensity,
            floor=floor,
        )

    def per_unit(self, w: Weights) -> Weights:
        """The weights of a design file read per unit of the plant's scales, in its own units.

        ``Q_T, Q_E, R`` weigh normalised errors and inputs: ``Q = D_ξ⁻¹Q D_ξ⁻¹``,
        ``R = D_u⁻¹RD_u⁻¹`` here. The disturbances ṽ = [v; δ̄; n; r] are counted per unit
        too, ``ṽ = Sṽ₁`` with ``S = [D/τ, D_y, D_r]`` (:attr:`Weights.scale`): v and δ̄
        are rates of x̄, n has the units of y, r those of the reference states. The
        time-dimensioned data (A_r, B_r, λ) stay in the plant's time unit.

        Parameters
        ----------
        w : Weights
            The design's weights of (15).

        Returns
        -------
        Weights
        """
        d, Nt = self.x, w.n_tracked
        xi = np.concatenate([d[:Nt], d[:Nt], d])
        nr = w.Br.shape[1]
        scale = np.concatenate([d / self.tau, self.y, d[:nr]])
        return replace(w, Q=_congruent(w.Q, 1 / xi, 1 / xi), R=_congruent(w.R, 1 / self.u, 1 / self.u),
                       scale=scale)  # fmt: skip

    def mismatch(self, box: JacobianBox | None) -> JacobianBox | None:
        """The Jacobian box of f and c in normalised coordinates (f is a rate: × τ).

        Parameters
        ----------
        box : JacobianBox | None
            The Jacobian box in plant units.

        Returns
        -------
        JacobianBox | None
        """
        if box is None:
            return None
        dx, t = self.x[: self.n], self.tau
        return replace(
            box,
            J0=t * _congruent(box.J0, 1 / dx, dx), R=t * _congruent(box.R, 1 / dx, dx),
            Jc0=_congruent(box.Jc0, 1 / self.y, dx), Rc=_congruent(box.Rc, 1 / self.y, dx),
        )  # fmt: skip

    def compensation(self, Pi: np.ndarray | None) -> np.ndarray | None:
        """Π̃ = D_u⁻¹ Π D_a of the matched compensation G = BΠ.

        Parameters
        ----------
        Pi : ndarray | None
            Π, or None.

        Returns
        -------
        ndarray | None
        """
        if Pi is None:
            return None
        da = self.x[self.n : self.n + Pi.shape[1]]
        return _congruent(Pi, 1 / self.u, da)

    def observer_gains(self, L: np.ndarray | None) -> np.ndarray | None:
        """L̃ = τ D⁻¹ L D_y (any leading axes: phases, gain indices).

        Parameters
        ----------
        L : ndarray | None
            Observer gains in plant units, or None.

        Returns
        -------
        ndarray | None
        """
        return None if L is None else self.tau * _congruent(L, 1 / self.x, self.y)

    def physical_observer_gains(self, L: np.ndarray | None) -> np.ndarray | None:
        """L = D L̃ D_y⁻¹/τ, the inverse of :meth:`observer_gains` (any leading axes).

        Parameters
        ----------
        L : ndarray | None
            Observer gains in normalised units, or None.

        Returns
        -------
        ndarray | None
        """
        return None if L is None else _congruent(L, self.x, 1 / self.y) / self.tau

    def rate(self, value: float) -> float:
        """A rate (decay, κ, a disk's centre or radius) in the normalised time unit.

        Parameters
        ----------
        value : float
            The rate in the plant's time unit.

        Returns
        -------
        float
        """
        return self.tau * value

    # -- results back to the plant's units -----------------------------------
    def physical_step1(self, s1: Step1Result) -> Step1Result:
        """P̄₂ = D P̃₂ D/τ (V = x̄ᵀP̄₂⁻¹x̄), N₁ = D_u Ñ₁ D/τ, K₁ = D_u K̃₁ D⁻¹.

        V is a storage function: in normalised time its rate is τ times the
        plant's, so the plant's V is τ times the normalised one.

        Parameters
        ----------
        s1 : Step1Result
            Step I's answer in normalised units.

        Returns
        -------
        Step1Result
        """
        return _step1_by(s1, self.x, self.u, self.tau)

    def physical_step2(self, s2: Step2Result) -> Step2Result:
        """P̄ = τD⁻¹P̃D⁻¹ (V = ξᵀP̄ξ), K₂ = D_uK̃₂D⁻¹, K₃ = D_uK̃₃, L = D L̃ D_y⁻¹/τ, N₄ = P̄₃L.

        Parameters
        ----------
        s2 : Step2Result
            Step II's answer in normalised units.

        Returns
        -------
        Step2Result
        """
        return _step2_by(s2, self.x, self.u, self.y, self.tau)

    # -- a design's record back into the normalised coordinates ----------------
    def normalised_step1(self, s1: Step1Result) -> Step1Result:
        """The inverse of :meth:`physical_step1`: P̃₂ = τD⁻¹P̄₂D⁻¹, Ñ₁ = τD_u⁻¹N₁D⁻¹,
        K̃₁ = D_u⁻¹K₁D (what Step II saw): the same map with every scale inverted.

        Parameters
        ----------
        s1 : Step1Result
            Step I's answer in plant units.

        Returns
        -------
        Step1Result
        """
        return _step1_by(s1, 1 / self.x, 1 / self.u, 1 / self.tau)

    def normalised_step2(self, s2: Step2Result) -> Step2Result:
        """The inverse of :meth:`physical_step2`: P̃ = DP̄D/τ, K̃₂ = D_u⁻¹K₂D, K̃₃ = D_u⁻¹K₃,
        L̃ = τD⁻¹LD_y, Ñ₄ = DN₄D_y (the S-procedure multipliers are kept normalised).

        Parameters
        ----------
        s2 : Step2Result
            Step II's answer in plant units.

        Returns
        -------
        Step2Result
        """
        return _step2_by(s2, 1 / self.x, 1 / self.u, 1 / self.y, 1 / self.tau)

    @classmethod
    def from_dict(cls, data: dict) -> Similarity:
        """Inverse of :meth:`to_dict` (``diagnostics.scaling`` of a design.json).

        Parameters
        ----------
        data : dict
            The form :meth:`to_dict` writes.

        Returns
        -------
        Similarity
        """
        x = np.asarray(data["augmented"], dtype=float)
        return cls(x=x, u=np.asarray(list(data["inputs"].values()), dtype=float),
                   y=np.asarray(data["outputs"], dtype=float), tau=float(data["time_unit"]),
                   n=len(data["states"]))  # fmt: skip

    def to_dict(self, state_names, input_names) -> dict:
        """JSON-ready record of the scales (design.json ``diagnostics.scaling``).

        Parameters
        ----------
        state_names : list of str
            The plant's states.
        input_names : list of str
            Its inputs.

        Returns
        -------
        dict
        """
        return {
            "states": dict(zip(state_names, self.x[: self.n].tolist(), strict=True)),
            "augmented": self.x.tolist(),
            "inputs": dict(zip(input_names, self.u.tolist(), strict=True)),
            "outputs": self.y.tolist(),
            "time_unit": self.tau,
        }


def _step1_by(s1: Step1Result, d: np.ndarray, du: np.ndarray, t: float) -> Step1Result:
    """Step I's result under the scales (d, d_u, τ): P̄₂ = DP₂D/τ, N₁ = D_uN₁D/τ, K₁ = D_uK₁D⁻¹."""
    k = s1.P2.shape[0]
    return replace(
        s1,
        P2=_congruent(s1.P2, d[:k], d[:k]) / t,
        N1=None if s1.N1 is None else _congruent(s1.N1, du, d[: s1.N1.shape[-1]]) / t,
        K1=_congruent(s1.K1, du, 1 / d[: s1.K1.shape[-1]]),
    )


def _step2_by(s2: Step2Result, d: np.ndarray, du: np.ndarray, dy: np.ndarray, t: float
              ) -> Step2Result:  # fmt: skip
    """Step II's result under the scales (d, d_u, d_y, τ): P̄ = τD⁻¹PD⁻¹, K₂ = D_uK₂D⁻¹,
    K₃ = D_uK₃, L = DLD_y⁻¹/τ, N₄ = D⁻¹N₄D_y⁻¹."""
    if not s2.feasible:
        return s2

    def lyap(P, rows, cols):
        return t * _congruent(P, 1 / rows, 1 / cols)

    t2 = None if s2.Pte is None else np.concatenate([d[: s2.Pte.shape[0] // 2]] * 2)
    return replace(
        s2,
        P1=lyap(s2.P1, d[: s2.P1.shape[0]], d[: s2.P1.shape[0]]),
        P3=lyap(s2.P3, d[: s2.P3.shape[0]], d[: s2.P3.shape[0]]),
        P12=None if s2.P12 is None else lyap(s2.P12, d[: s2.P12.shape[0]], d[: s2.P12.shape[0]]),
        P22=None if s2.P22 is None else lyap(s2.P22, d[: s2.P22.shape[0]], d[: s2.P22.shape[0]]),
        Pte=None if s2.Pte is None else lyap(s2.Pte, t2, d[: s2.Pte.shape[1]]),
        K2=None if s2.K2 is None else _congruent(s2.K2, du, 1 / d[: s2.K2.shape[-1]]),
        K3=None if s2.K3 is None else s2.K3 * du[:, None],
        L=None if s2.L is None else _congruent(s2.L, d, 1 / dy) / t,
        N4=None if s2.N4 is None else _congruent(s2.N4, 1 / d, 1 / dy),
    )


def _balanced(M: np.ndarray, d: np.ndarray, fixed: np.ndarray, sweeps: int = 100) -> np.ndarray:
    """Scales of the states nothing bounds, by Osborne's balancing of ``D⁻¹MD``.

    The bounded states keep their scales; each free state's scale makes the
    off-diagonal norms of its row and column of ``D⁻¹|A|D`` equal (a velocity gets
    its position's scale times the natural frequency). Balancing commutes with a
    change of units, so the result does too. A free state coupled to nothing keeps 1.
    """
    d = d.copy()
    M = np.abs(M) * (1.0 - np.eye(M.shape[0]))
    for _ in range(sweeps):
        change = 0.0
        for j in np.flatnonzero(~fixed):
            row = float(np.sum(M[j, :] * d)) / d[j]  # Σ_k |M_jk| d_k / d_j
            col = float(np.sum(M[:, j] / d)) * d[j]  # Σ_k |M_kj| d_j / d_k
            if row > 0 and col > 0:
                f = np.sqrt(row / col)
                d[j] *= f
                change = max(change, abs(np.log(f)))
        if change < 1e-12:
            break
    return d


def _integrators(M: np.ndarray, fixed: np.ndarray) -> list[int]:
    """The free states no other row depends on but whose own row depends on others."""
    off = M * (1.0 - np.eye(M.shape[0]))
    return [j for j in np.flatnonzero(~fixed) if not off[:, j].any() and off[j, :].any()]


def _integrator_scales(A: np.ndarray, d: np.ndarray, ends: list[int]) -> np.ndarray:
    """Scales of the free states that only integrate others (no row depends on them).

    Balancing leaves such a state (a position that only integrates its speed, the
    cyclic state of a trim) at 1, and its row then sets the fastest rate, hence τ,
    from the unit it happens to be written in. It gets instead the scale that
    makes its row's rate the rate of the other states, ``d_j = Σ_k|A_jk|d_k / r``:
    the distance its rates cover in the plant's own time unit. The balancing of the
    others leaves its row out (:func:`plant_similarity`), so both are equivariant.
    Where the other states have no rate, it keeps its scale.
    """
    d = d.copy()
    M = np.max(np.abs(A), axis=0) * (1.0 - np.eye(A.shape[-1]))
    rest = np.setdiff1d(np.arange(A.shape[-1]), ends)
    if not ends or rest.size == 0:
        return d
    Ar = A[:, rest][:, :, rest] / d[rest][None, :, None] * d[rest][None, None, :]
    rate = float(np.max(np.linalg.norm(Ar, ord=2, axis=(1, 2))))
    if not (np.isfinite(rate) and rate > 0):
        return d
    for j in ends:
        d[j] = float(np.sum(M[j, :] * d)) / rate
    return d


def _unit(norms: np.ndarray) -> np.ndarray:
    """Scales that give these column or row norms the value 1 (1 where a norm is zero)."""
    norms = np.asarray(norms, dtype=float)
    return np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)


def plant_similarity(rules: AugmentedRules, state_names, bounds: dict, n_fa: int, n_fs: int
                     ) -> Similarity:  # fmt: skip
    """The scales of the module docstring, from the vertex models and the state bounds.

    Parameters
    ----------
    rules : AugmentedRules
        The augmented vertex models (8), in the plant's units.
    state_names : sequence of str
        The plant states, in order.
    bounds : dict
        State name → (lower, upper): the region and the scheduling box.
    n_fa, n_fs : int
        Actuator and sensor fault signals; each has a chain of k + 1 samples in x̄, laid
        out sample by sample (:func:`toolbox.augmented.faults.smoothed_fault_matrix`).

    Returns
    -------
    Similarity
    """
    n, N = rules.n, rules.n_aug
    dx = np.ones(n)
    fixed = np.zeros(n, dtype=bool)
    for j, name in enumerate(state_names):
        if name in bounds:
            big = max(abs(float(bounds[name][0])), abs(float(bounds[name][1])))
            if np.isfinite(big) and big > 0:
                dx[j], fixed[j] = big, True
    A = rules.A.reshape(-1, N, N)
    M = np.max(np.abs(A[:, :n, :n]), axis=0)
    ends = _integrators(M, fixed)
    M[ends, :] = 0.0  # their rows, in their own units, must not move the balanced scales
    dx = _balanced(M, dx, fixed)
    dx = _integrator_scales(A[:, :n, :n], dx, ends)
    B = rules.B.reshape(-1, N, rules.B.shape[-1])
    C = rules.C.reshape(-1, rules.C.shape[-2], N)
    # time first: the input and fault scales are taken from rates in the normalised time unit
    Ahat = A[:, :n, :n] / dx[None, :, None] * dx[None, None, :]
    rate = float(np.max(np.linalg.norm(Ahat, ord=2, axis=(1, 2)))) if n else 0.0
    tau = 1.0 / rate if np.isfinite(rate) and rate > 0 else 1.0
    du = _unit(np.max(np.linalg.norm(tau * B[:, :n, :] / dx[:, None], axis=1), axis=0))
    dy = 1.0 / _unit(np.max(np.linalg.norm(C[:, :, :n] * dx[None, :], axis=2), axis=0))
    d = np.ones(N)
    d[:n] = dx
    if n_fa:  # f_a(t) enters the plant rows of Ā through G
        ga = np.max(np.linalg.norm(tau * A[:, :n, n : n + n_fa] / dx[:, None], axis=1), axis=0)
        d[n : n + rules.n_fa] = np.tile(_unit(ga), rules.n_fa // n_fa)
    if n_fs:  # f_s(t) enters the outputs through S
        s0 = n + rules.n_fa
        gs = np.max(np.linalg.norm(C[:, :, s0 : s0 + n_fs] / dy[:, None], axis=1), axis=0)
        d[s0:] = np.tile(_unit(gs), rules.n_fs // n_fs)
    return Similarity(x=d, u=du, y=dy, tau=tau, n=n)
