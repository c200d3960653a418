"""The matrix inequalities of Theorem 3 for s = 2, written once in numpy.

These functions are the single source of the design conditions: the SOS
programs of Steps I and II extract their (affine) coefficients from them, the
tests check them against the Itô–Lévy generator, and the sampled verification
evaluates them at blended matrices. Every argument may carry leading batch
dimensions.

With s = 2 the homogeneous Lyapunov function (26) is quadratic,
``V = ½ x̃ᵀ P̄ x̃`` with constant ``P̄ = diag(P̄₁, c·P̄₂⁻¹, P̄₃)`` (27); ``c > 0``
is the free scale on the fixed Step-I block (``adj P̄₂ = det P̄₂ · P̄₂⁻¹``).
For the closed loop (19) with rule pair (i, j) the dissipation inequality
``LV + zᵀz − ρ ṽᵀṽ ≤ 0`` (20), with ``zᵀz = x̃ᵀQ̃x̃ + uᵀRu``, is the matrix
inequality ``Γ_ij ⪯ 0`` of :func:`dissipation_matrix` (the Schur form (30)).
See ``docs/synthesis.md`` for the derivation and how it differs from the
printed (29)–(35).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.errors import SynthesisError

__all__ = [
    "NoiseFloor",
    "Weights",
    "dissipation_matrix",
    "generator_value",
    "on_reference_subspace",
    "performance_weight",
    "step1_matrix",
    "step1_performance_matrix",
]


def _he(X: np.ndarray) -> np.ndarray:
    """``X + Xᵀ`` over the last two axes."""
    return X + np.swapaxes(X, -1, -2)


def _t(X: np.ndarray) -> np.ndarray:
    return np.swapaxes(X, -1, -2)


def step1_matrix(A, B, P2, N1, kappa: float) -> np.ndarray:
    """Step I matrix ``Υ_ij = ½ He(Ā_i P̄₂ + B̄_i N_{j,1}) + κ P̄₂`` of (31)–(32), s = 2.

    ``Υ_ij ⪯ 0`` is ``Θ²_ij ⪯ 0`` of (29) pre- and post-multiplied by ``P̄₂``
    with ``N_{j,1} = K_{j,1} P̄₂``. ``κ`` collects the jump bound
    ``λ((1+L_poi)^s − 1)/(s(s−1))`` and the decay rate asked of Step I.

    Parameters
    ----------
    A
        Ā_i (N, N).
    B
        B̄_i (N, m).
    P2
        P̄₂ (N, N).
    N1
        N_{j,1} (m, N).
    kappa : float
        κ.

    Returns
    -------
    ndarray
        Υ_ij (N, N).
    """
    return 0.5 * _he(A @ P2 + B @ N1) + kappa * P2


def step1_performance_matrix(A, B, P2, N1, kappa: float, Q_half, R, DD) -> np.ndarray:
    """The x̄-diagonal block of (30) at c = 1, congruent with ``P̄₂``, in Schur form.

    ``[[Υ_ij + DD, P̄₂Q^{1/2}, N_{j,1}ᵀ], [·, −I, 0], [·, 0, −R⁻¹]]`` with
    ``Υ_ij`` of :func:`step1_matrix`: it is ``⪯ 0`` iff
    ``½He(Y(Ā+B̄K)) + κY + Q_x̄ + KᵀRK + Y·DD·Y ⪯ 0`` for ``Y = P̄₂⁻¹``, the
    block of Γ that Step II cannot change except through c. The printed Step I
    keeps only Υ (Θ² of (29)); the Q, R and D terms are the rest of the same
    diagonal block of (30), so this is still a necessary condition, and it
    gives Step I the scale of the performance index.

    Parameters
    ----------
    A
        Ā_i (N, N).
    B
        B̄_i (N, m).
    P2
        P̄₂ (N, N).
    N1
        N_{j,1} (m, N).
    kappa : float
        κ.
    Q_half
        Q^{1/2} of the tracking weight on x̄.
    R
        R of (15).
    DD
        The diffusion term on x̄.

    Returns
    -------
    ndarray
        The Schur-form block.
    """
    ups = step1_matrix(A, B, P2, N1, kappa) + DD
    N, r, m = ups.shape[-1], Q_half.shape[1], R.shape[0]
    batch = ups.shape[:-2]
    G = np.zeros((*batch, N + r + m, N + r + m))
    G[..., :N, :N] = ups
    PQ = P2 @ Q_half
    G[..., :N, N : N + r] = PQ
    G[..., N : N + r, :N] = _t(PQ)
    G[..., N : N + r, N : N + r] = -np.eye(r)
    G[..., :N, N + r :] = _t(N1)
    G[..., N + r :, :N] = N1
    G[..., N + r :, N + r :] = -np.linalg.inv(R)
    return G


@dataclass(frozen=True)
class NoiseFloor:
    """The additive noise of a plant whose ``h(0)``, ``o(0)`` do not vanish, in x̃ coordinates.

    The loop is then ``dx̃ = (…)dt + (H̃x̃ + s)dw + Õx̃ dp + j(dp − λdt)``, and for
    ``V = ½x̃ᵀP̄x̃`` Young's inequality on the cross terms gives
    ``LV ≤ [the quadratic form of Γ, with H̃ᵀP̄H̃ and ÕᵀP̄Õ counted twice] + c₀``,
    ``c₀ = sᵀP̄s + λjᵀP̄j`` (:meth:`value`). Where the loop has no multiplicative term
    of that kind (``cross_*`` False) there is no cross term: nothing is doubled and that
    part of c₀ is halved. (15) then holds with the floor,
    ``E∫₀ᵀ|z|² ≤ V(x̃₀) + ρE∫₀ᵀ|ṽ|² + c₀T`` (docs/synthesis.md, the noise floor).

    Attributes
    ----------
    diffusion, jump : ndarray (2N_t + N,)
        ``s`` and ``j``: ``h(0)`` and ``o(0)`` on the plant rows of x̄ and of e.
    cross_diffusion, cross_jump : bool
        Whether the plant has a multiplicative diffusion H (jump O) as well.
    """

    diffusion: np.ndarray
    jump: np.ndarray
    cross_diffusion: bool = True
    cross_jump: bool = True

    @property
    def doubles_diffusion(self) -> bool:
        """Whether Γ counts H̃ᵀP̄H̃ twice: a diffusion floor with a multiplicative diffusion."""
        return bool(self.cross_diffusion and np.any(self.diffusion))

    @property
    def doubles_jump(self) -> bool:
        """Whether Γ counts ÕᵀP̄Õ twice: a jump floor with a multiplicative jump."""
        return bool(self.cross_jump and np.any(self.jump))

    def value(self, P: np.ndarray, jump_intensity: float) -> float:
        """``c₀`` for the Lyapunov matrix ``P̄`` (plant time unit⁻¹ times the units of V).

        Parameters
        ----------
        P : ndarray
            P̄ of (27).
        jump_intensity : float
            λ of the Poisson process.

        Returns
        -------
        float
        """
        s, j = self.diffusion, self.jump
        ks = 1.0 if self.cross_diffusion else 0.5
        kj = 1.0 if self.cross_jump else 0.5
        return float(ks * s @ P @ s + jump_intensity * kj * j @ P @ j)


@dataclass(frozen=True)
class Weights:
    """Performance data of (15) and the reference model (12) in closed-loop coordinates.

    Attributes
    ----------
    Q : ndarray (2N_t + N, 2N_t + N)
        ``Q̃`` of (29): ``(x − x_r)ᵀQ_T(x − x_r) + eᵀQ_E e`` in ``x̃ = [x̄_r; x̄; e]``.
        ``N_t`` (:attr:`n_tracked`) is the size of the x̄ block: ``N`` with the
        leaky fault models, ``n`` under matched compensation, where the fault
        states leave the tracking block (they are exogenous and cancelled by
        the compensation, see :func:`dissipation_matrix`).
    R : ndarray (m, m)
        Input weight.
    Ar, Br : ndarray
        ``Ā_r``, ``B̄_r`` of (12).
    D1, D2 : ndarray
        Disturbance matrices of (8).
    jump_intensity : float
        Poisson intensity λ.
    n_reference : int or None
        Number of real reference states x_r; the remaining entries of x̄_r are
        the virtual states of (12), identically zero (Remark 8), and
        :func:`on_reference_subspace` removes them. None keeps them.
    scale : ndarray (n_ṽ,) or None
        ``ṽ = S ṽ₁``: the certificate bounds the energy of ``ṽ₁ = S⁻¹ṽ``, the disturbances
        per unit of the plant's scales (automatic scaling, :mod:`toolbox.synthesis.scaling`).
        None: S = I, ṽ in the plant's units.
    floor : NoiseFloor or None
        The plant's additive noise; None when ``h(0) = o(0) = 0``, the paper's case.
    """

    Q: np.ndarray
    R: np.ndarray
    Ar: np.ndarray
    Br: np.ndarray
    D1: np.ndarray
    D2: np.ndarray
    jump_intensity: float
    n_reference: int | None = None
    scale: np.ndarray | None = None
    floor: NoiseFloor | None = None

    @property
    def N(self) -> int:
        """Dimension of x̄ (and of the estimation error e)."""
        return self.D1.shape[0]

    @property
    def n_tracked(self) -> int:
        """Dimension of the x̄ block of x̃: ``N``, or ``n`` under matched compensation."""
        return self.Ar.shape[0]

    @property
    def n_disturbance(self) -> int:
        """Dimension of ṽ = [v̄; r]."""
        return self.D1.shape[1] + self.Br.shape[1]


def performance_weight(
    Q_T: np.ndarray, Q_E: np.ndarray, N: int, n_tracked: int | None = None
) -> np.ndarray:
    """``Q̃`` of (29) for ``x̃ = [x̄_r; x̄; e]``: tracking on the first ``n`` entries, estimation on e.

    Implements the numerator of (15): ``(x − x_r)ᵀQ_T(x − x_r) + (x̄ − x̂)ᵀQ_E(x̄ − x̂)``.
    ``n_tracked`` is the size of the x̄_r and x̄ blocks (default N).

    Parameters
    ----------
    Q_T : ndarray
        The tracking weight.
    Q_E : ndarray
        The estimation weight.
    N : int
        Size of x̄ and e.
    n_tracked : int, optional
        Size of the x̄_r and x̄ blocks.

    Returns
    -------
    ndarray
        Q̃.
    """
    n = Q_T.shape[0]
    Nt = N if n_tracked is None else n_tracked
    T = np.zeros((Nt, Nt))
    T[:n, :n] = Q_T
    Q = np.zeros((2 * Nt + N, 2 * Nt + N))
    Q[:Nt, :Nt] = T
    Q[Nt : 2 * Nt, Nt : 2 * Nt] = T
    Q[:Nt, Nt : 2 * Nt] = -T
    Q[Nt : 2 * Nt, :Nt] = -T
    Q[2 * Nt :, 2 * Nt :] = Q_E
    return Q


def _lyapunov(lyap: dict) -> np.ndarray:
    """``P̄`` of (27), batched: ``diag(P̄₁, c·Y, P̄₃)``, or with ``P12`` and ``P22`` the coupled
    ``diag([[P̄₁, P̄₁₂], [P̄₁₂ᵀ, P̄₂₂]], P̄₃)``, and with ``Pte`` its block between the tracking
    states and e (the full P̄)."""
    P1, P3 = np.asarray(lyap["P1"]), np.asarray(lyap["P3"])
    if lyap.get("P22") is not None:
        P12, P22 = np.asarray(lyap["P12"]), np.asarray(lyap["P22"])
    else:
        P12 = None
        P22 = np.asarray(lyap["c"], dtype=float)[..., None, None] * np.asarray(lyap["Y"])
    Nt, N = P22.shape[-1], P3.shape[-1]
    shapes = [P1.shape[:-2], P3.shape[:-2], P22.shape[:-2]] + (
        [] if P12 is None else [P12.shape[:-2]]
    )
    P = np.zeros((*np.broadcast_shapes(*shapes), 2 * Nt + N, 2 * Nt + N))
    P[..., :Nt, :Nt] = P1
    P[..., Nt : 2 * Nt, Nt : 2 * Nt] = P22
    if P12 is not None:
        P[..., :Nt, Nt : 2 * Nt] = P12
        P[..., Nt : 2 * Nt, :Nt] = _t(P12)
    P[..., 2 * Nt :, 2 * Nt :] = P3
    if lyap.get("Pte") is not None:  # the full P̄: the tracking states meet e
        Pte = np.asarray(lyap["Pte"])
        P[..., : 2 * Nt, 2 * Nt :] = Pte
        P[..., 2 * Nt :, : 2 * Nt] = _t(Pte)
    return P


def _closed_loop(Ai, Bi, Ci, Hi, Oi, K1, K2, L, w: Weights, K3=None, observer=None):
    """``Ã``, ``D̃``, ``H̃``, ``Õ`` of the loop (8)+(10)+(12)+(14), i.e. (19).

    ``K3`` (m, n_r) is the feedforward of the reference input r
    (``u = K₁(x̂ − x̄_r) + K₂x̄_r + K₃r``, :mod:`toolbox.synthesis.feedforward`); None is 0.

    ``observer`` holds ``A, B, C``: the observer's model at its own scheduling
    point x̂ (rule j of (19)), while ``Ai, Bi, Ci`` are the plant's at x (rule i).
    The error rows are then those of (19),
    ``ė = (Ā_i − Ā_j − L(C̄_i − C̄_j))x̄ + (Ā_j − LC̄_j)e + (B̄_i − B̄_j)u + (D₁ − LD₂)v̄``,
    with the mismatch terms in ``Ā_i − Ā_j``, ``C̄_i − C̄_j`` and ``B̄_i − B̄_j``.
    None gives the observer the plant's point: the mismatch terms vanish.
    With ``J`` and ``Jc`` (the mean Jacobians of f and c between x̂ and x,
    :mod:`toolbox.synthesis.mismatch`) in ``observer``, the drift and output
    parts of the mismatch, ``f(x) − f(x̂) = J e_x``, replace the rule-pair
    differences of the plant-state block: :func:`_observer_error_model`.

    Under matched compensation (``N_t = n < N``) the x̄ block holds the plant
    states only: the fault columns of K₁ are ``−Π T_a``, so ``B̄_i K₁`` cancels
    ``G_i T_a`` in the x rows and the fault states leave x̃ (the caller checks
    ``G_i = B_i Π``, :func:`toolbox.synthesis.compensation.matched_residual`).
    The error rows must then not see the fault states either:
    :func:`_dropped_mismatch` checks it.
    """
    N, t = w.N, w.n_tracked
    e = 2 * t
    mats = (Ai, Bi, Ci, K1, K2, L) + (() if K3 is None else (K3,))
    if observer is not None:
        mats += (observer["A"], observer["B"], observer["C"])
    batch = np.broadcast_shapes(*(np.shape(m)[:-2] for m in mats))
    Bt = Bi[..., :t, :]
    A = np.zeros((*batch, e + N, e + N))
    A[..., :t, :t] = w.Ar
    A[..., t:e, :t] = Bt @ (K2[..., :t] - K1[..., :t])
    A[..., t:e, t:e] = Ai[..., :t, :t] + Bt @ K1[..., :t]
    A[..., t:e, e:] = -(Bt @ K1)
    Aj, Cj = (Ai, Ci) if observer is None else _observer_error_model(observer)
    A[..., e:, e:] = Aj - L @ Cj
    nv = w.D1.shape[1]
    D = np.zeros((*batch, e + N, w.n_disturbance))
    D[..., :t, nv:] = w.Br
    D[..., t:e, :nv] = w.D1[:t]
    if K3 is not None:
        D[..., t:e, nv:] += Bt @ K3
    D[..., e:, :nv] = w.D1 - L @ w.D2
    if observer is not None:
        dB = Bi - observer["B"]
        M = _input_map({"K1": K1, "K2": K2}, t)  # u = M x̃ (+ K₃ r)
        A[..., e:, :] += dB @ M
        dA, dC = _mismatch(Ai, Ci, observer)
        A[..., e:, t:e] += dA[..., :t] - L @ dC[..., :t]
        if K3 is not None:
            D[..., e:, nv:] += dB @ K3
    H = np.zeros((*np.shape(Hi)[:-2], e + N, e + N))
    O = np.zeros_like(H)  # noqa: E741 - the paper's name
    for T, M in ((H, Hi), (O, Oi)):
        T[..., t:e, t:e] = M[..., :t, :t]
        T[..., e:, t:e] = M[..., :, :t]  # e = x̄ − x̂ inherits the plant's noise and jumps
    return A, D, H, O


def _observer_error_model(observer: dict) -> tuple[np.ndarray, np.ndarray]:
    """``Ā_j`` and ``C̄_j`` of the error rows: the plant-state blocks replaced by ``J``, ``Jc``.

    Exact for the loop that runs: ``Ā(x)x̄ − Ā(x̂)x̂`` has the drift part
    ``f(x) − f(x̂) = J(x − x̂)`` on the plant states and ``Ā_j e`` plus a
    rule-pair difference on the fault columns.
    """
    Aj, Cj = observer["A"], observer["C"]
    if "J" not in observer:
        return Aj, Cj
    J, Jc = observer["J"], observer["Jc"]
    n = J.shape[-1]
    Aj = np.array(np.broadcast_to(Aj, (*np.broadcast_shapes(Aj.shape[:-2], J.shape[:-2]),
                                       *Aj.shape[-2:])))  # fmt: skip
    Cj = np.array(np.broadcast_to(Cj, (*np.broadcast_shapes(Cj.shape[:-2], Jc.shape[:-2]),
                                       *Cj.shape[-2:])))  # fmt: skip
    Aj[..., :n, :n] = J
    Cj[..., :, :n] = Jc
    return Aj, Cj


def _mismatch(Ai, Ci, observer: dict) -> tuple[np.ndarray, np.ndarray]:
    """``Ā_i − Ā_j`` and ``C̄_i − C̄_j`` on x̄; with ``J`` given, without the plant-state blocks
    (their mismatch is ``J e_x``, in the error block)."""
    dA, dC = Ai - observer["A"], Ci - observer["C"]
    if "J" in observer:
        n = observer["J"].shape[-1]
        dA, dC = np.array(dA), np.array(dC)
        dA[..., :n, :n] = 0.0
        dC[..., :, :n] = 0.0
    return dA, dC


def _dropped_mismatch(plant: dict, observer: dict, K1, L, w: Weights) -> None:
    """Refuse mismatch terms on the fault states that matched compensation drops from x̃.

    With ``N_t = n < N`` the error rows of (19) see the fault states through
    ``(Ā_i − Ā_j)_F − L(C̄_i − C̄_j)_F + (B̄_i − B̄_j)(K₁)_F``; the actuator part
    cancels when ``G = BΠ`` at both points, the sensor part when ``S`` does not
    depend on the premise. ``L`` may be None (it is a decision, ``N₄ = P̄₃L``):
    then ``C̄_i − C̄_j`` must vanish on the fault states by itself.
    """
    t = w.n_tracked
    if t == w.N:
        return
    dA, dC = _mismatch(plant["A"], plant["C"], observer)
    dA = dA[..., t:] + (plant["B"] - observer["B"]) @ K1[..., t:]
    dC = dC[..., t:]
    parts = (dA, dC) if L is None else (dA - L @ dC,)
    scale = max(1.0, float(np.abs(plant["A"]).max()))
    worst = max(float(np.abs(p).max()) if p.size else 0.0 for p in parts)
    if worst > 1e-9 * scale:
        raise SynthesisError(
            "matched compensation with plant and observer at different points: the fault "
            f"states reach the estimation error through the mismatch (size {worst:.3g}); "
            "G(x) = B(x)Π and S must hold at every point. Use treatment = 'leaky' for these "
            "faults, or memberships = 'shared'"
        )


def dissipation_matrix(
    plant: dict,
    gains: dict,
    lyap: dict,
    w: Weights,
    rho,
    observer: dict | None = None,
    uncertainty: dict | None = None,
) -> np.ndarray:
    """``Γ_ij`` of (30)/(34): ``Γ_ij ⪯ 0`` gives ``LV + zᵀz − ρ ṽᵀṽ ≤ 0`` for rule pair (i, j).

    Parameters
    ----------
    plant : dict
        ``A, B, C, H, O``: augmented matrices of rule i (8), or their blend.
    gains : dict
        ``K1, K2`` (controller (14)) and ``L`` (observer (10)) of rule j, or
        their blend; ``N4 = P̄₃ L`` may be given instead of ``L`` (Step II's
        linearising change of variables); optionally ``K3``, the feedforward
        of the reference input r (``u = K₁(x̂ − x̄_r) + K₂x̄_r + K₃r``).
    lyap : dict
        ``P1, P3`` (symmetric), ``c`` (scale) and ``Y = P̄₂⁻¹``; or with ``P12``, ``P22`` the
        coupled tracking block (:func:`lyapunov_matrix`).
    w : Weights
    rho : float or ndarray
        Attenuation level ρ.
    observer : dict, optional
        ``A, B, C``: the observer's model at its own point x̂ (rule j), for the
        loop that runs, where the plant is at x and the observer and the
        controller at x̂ (the mismatch terms of (19)). None: the plant's point.
        With ``J``, ``Jc`` the drift and output mismatch is ``J e_x``
        (:func:`_observer_error_model`).
    uncertainty : dict, optional
        ``channels``, a list of ``(kind, i, j, r)`` (:attr:`toolbox.synthesis.mismatch.JacobianBox.channels`),
        and ``tau`` (..., k): entry (i, j) of ``J`` (kind ``"f"``) or of ``Jc``
        (``"c"``) is ``J₀ + δr`` with ``|δ| ≤ 1``, i.e. an input ``w = δ r e_j``
        to error row i (through ``−L`` for an output entry). The S-procedure
        ``τ(r²e_j² − w²) ≥ 0`` appends one row and column per channel:
        ``[[Γ + Σ τ r² E_jᵀE_j, ½P̄E_w], [·, −diag τ]]``, ``⪯ 0`` for every δ.

    Returns
    -------
    ndarray (..., 2N_t + N + m + n_ṽ, 2N_t + N + m + n_ṽ)
        ``[[Θ, Mᵀ, ½P̄D̃], [M, −R⁻¹, 0], [½D̃ᵀP̄, 0, −ρI]]`` with
        ``Θ = ½He(P̄Ã) + ½H̃ᵀP̄H̃ + (λ/2)(ÕᵀP̄ + P̄Õ + ÕᵀP̄Õ) + Q̃``.
        The jump term is the exact increment of a quadratic V; the Schur blocks
        carry ``uᵀRu`` and ``(1/4ρ)P̄D̃D̃ᵀP̄``.

    Notes
    -----
    ``Γ`` is affine in every unknown of Step II (P̄₁, P̄₃, K_{j,2}, N_{j,4}, ρ)
    when c, Y and K_{j,1} are fixed, and affine in the rule-i and rule-j data
    separately except for the ``H̃ᵀP̄H̃`` and ``ÕᵀP̄Õ`` terms, which are convex in
    them; so ``Σ h_i h_j Γ_ij`` bounds the blended Γ from above (Lemma 2).

    Under matched compensation (``w.n_tracked = n``) the weighted input is the
    net actuation ``u + Π f_a = K₁(x̂ − x̄_r) + Π(f_a − f̂_a)``, the input the
    plant feels: the compensation ``−Π f̂_a`` itself tracks an exogenous fault
    and is not a cost.
    """
    P = _lyapunov(lyap)
    N, e = w.N, 2 * w.n_tracked
    if "N4" in gains:
        L_eff = np.zeros(np.broadcast_shapes(np.shape(gains["N4"]), (N, w.D2.shape[0])))
        A, D, H, O = _closed_loop(  # noqa: E741 - the paper's Õ
            plant["A"], plant["B"], plant["C"], plant["H"], plant["O"],
            gains["K1"], gains["K2"], L_eff, w, gains.get("K3"), observer,
        )  # fmt: skip
        PA = P @ A
        PD = P @ D
        # P̄₃ L_j C̄_j, P̄₃ L_j (C̄_i − C̄_j) and P̄₃ L_j D₂ enter through N_{j,4} = P̄₃ L_j
        Cj = plant["C"] if observer is None else _observer_error_model(observer)[1]
        PA[..., e:, e:] -= gains["N4"] @ Cj
        if observer is not None:
            _dropped_mismatch(plant, observer, gains["K1"], None, w)
            dC = _mismatch(plant["A"], plant["C"], observer)[1]
            PA[..., e:, w.n_tracked : e] -= gains["N4"] @ dC[..., : w.n_tracked]
        PD[..., e:, : w.D1.shape[1]] -= gains["N4"] @ w.D2
    else:
        if observer is not None:
            _dropped_mismatch(plant, observer, gains["K1"], gains["L"], w)
        A, D, H, O = _closed_loop(  # noqa: E741 - the paper's Õ
            plant["A"], plant["B"], plant["C"], plant["H"], plant["O"],
            gains["K1"], gains["K2"], gains["L"], w, gains.get("K3"), observer,
        )  # fmt: skip
        PA, PD = P @ A, P @ D
    lam = w.jump_intensity
    PO = P @ O
    ks, kj = _young(w.floor)
    theta = (
        0.5 * _he(PA) + 0.5 * ks * _t(H) @ P @ H + 0.5 * lam * (_he(PO) + kj * _t(O) @ P @ O) + w.Q
    )
    M = _input_map(gains, w.n_tracked)
    m, nd = w.R.shape[0], w.n_disturbance
    size = e + N + m + nd
    K3 = gains.get("K3")
    k3_batch = () if K3 is None else np.shape(K3)[:-2]
    batch = np.broadcast_shapes(theta.shape[:-2], M.shape[:-2], PD.shape[:-2], np.shape(rho),
                                k3_batch)  # fmt: skip
    G = np.zeros((*batch, size, size))
    a, b = e + N, e + N + m
    G[..., :a, :a] = theta
    G[..., a:b, :a] = M
    G[..., :a, a:b] = _t(M)
    G[..., a:b, a:b] = -np.linalg.inv(w.R)
    G[..., :a, b:] = 0.5 * PD
    G[..., b:, :a] = 0.5 * _t(PD)
    G[..., b:, b:] = -np.asarray(rho, dtype=float)[..., None, None] * np.eye(nd)
    if K3 is not None:  # u = M x̃ + K₃ r: the Schur block of uᵀRu sees r too
        nv = w.D1.shape[1]
        G[..., a:b, b + nv :] = K3
        G[..., b + nv :, a:b] = _t(K3)
    if uncertainty is not None:
        G = _with_uncertainty(G, P, gains, lyap, w, uncertainty)
    return _per_unit(G, rho, w, b)


def _young(floor: NoiseFloor | None) -> tuple[float, float]:
    """The factors on ``H̃ᵀP̄H̃`` and ``ÕᵀP̄Õ``: 2 where a noise floor has a cross term with them."""
    if floor is None:
        return 1.0, 1.0
    return 2.0 if floor.doubles_diffusion else 1.0, 2.0 if floor.doubles_jump else 1.0


def _per_unit(G: np.ndarray, rho, w: Weights, b: int) -> np.ndarray:
    """Γ in ṽ₁ = S⁻¹ṽ (:attr:`Weights.scale`): the congruence diag(I, S, I) on every term but
    the −ρI of the ṽ block, which bounds ∫|ṽ₁|²."""
    if w.scale is None:
        return G
    nd = w.n_disturbance
    T = np.ones(G.shape[-1])
    T[b : b + nd] = w.scale
    E = np.zeros(G.shape[-1])
    E[b : b + nd] = 1.0
    R = np.asarray(rho, dtype=float)[..., None, None] * np.diag(E)
    return (G + R) * T[:, None] * T[None, :] - R


def _with_uncertainty(G, P, gains, lyap, w: Weights, uncertainty: dict) -> np.ndarray:
    """Γ with the S-procedure rows of the mismatch channels (see :func:`dissipation_matrix`).

    Kinds (:mod:`toolbox.synthesis.mismatch`): ``"f"``, ``"c"``: ``w = δ r e_j``;
    ``"B"``: ``w = δ r u_k`` with the observer's input; ``"G"``, ``"S"``:
    ``w = δ r x̂_j``. ``"f"``, ``"B"``, ``"G"`` enter error row i, ``"c"`` and
    ``"S"`` output i, so the error rows through −L.
    """
    channels = uncertainty["channels"]
    k = len(channels)
    tau = np.asarray(uncertainty["tau"], dtype=float)
    t = w.n_tracked
    e, a = 2 * t, 2 * t + w.N
    # P̄ times the error rows' −L: N₄ = P̄₃L on e when P̄ is block diagonal there, else the
    # whole column block of P̄ on e (the full P̄ of a recertification) times L
    PL = gains["N4"] if "N4" in gains else P[..., :, e:a] @ gains["L"]
    rows = slice(e, a) if "N4" in gains else slice(0, a)
    u_obs = command_map(gains, w)
    K3 = gains.get("K3")
    size = G.shape[-1]
    batch = np.broadcast_shapes(G.shape[:-2], tau.shape[:-1], P.shape[:-2], PL.shape[:-2],
                                u_obs.shape[:-2])  # fmt: skip
    PE = np.zeros((*batch, a, k))
    ER = np.zeros((*batch, k, size))  # the channel inputs on [x̃; u; ṽ]
    for col, (kind, i, j, r) in enumerate(channels):
        if kind in ("f", "c"):
            ER[..., col, e + j] = r
        elif kind == "B":
            ER[..., col, :a] = r * u_obs[..., j, :]
            if K3 is not None:
                ER[..., col, size - w.Br.shape[1] :] = r * K3[..., j, :]
        else:  # "G", "S": the estimate x̂_j = x̄_j − e_j of a fault state
            ER[..., col, t + j] = r
            ER[..., col, e + j] = -r
        if kind in ("f", "B", "G"):
            PE[..., :, col] = P[..., :, e + i]
        else:
            PE[..., rows, col] = -PL[..., :, i]
    out = np.zeros((*batch, size + k, size + k))
    out[..., :size, :size] = G
    out[..., :size, :size] += _t(ER) @ (tau[..., :, None] * ER)
    out[..., :a, size:] = 0.5 * PE
    out[..., size:, :a] = 0.5 * _t(PE)
    out[..., size:, size:] = -tau[..., None, :] * np.eye(k)
    return out


def on_reference_subspace(G: np.ndarray, w: Weights) -> np.ndarray:
    """Γ restricted to the invariant subspace ``x_{r,v1} = x_{r,v2} = 0`` of (12).

    The virtual states start at zero and no input reaches them, so (20) only
    needs ``Γ ⪯ 0`` on that subspace: dropping their rows and columns is exact
    and makes every LMI smaller.

    Parameters
    ----------
    G : ndarray
        Γ, or a batch of them.
    w : Weights
        The design's weights of (15).

    Returns
    -------
    ndarray
        Γ without the virtual states' rows and columns.
    """
    if w.n_reference is None:
        return G
    keep = reference_subspace(w, G.shape[-1])
    return G[..., keep[:, None], keep[None, :]]


def reference_subspace(w: Weights, size: int) -> np.ndarray:
    """The entries of x̃ (or of Γ's rows) that are not virtual reference states of (12).

    Parameters
    ----------
    w : Weights
        The design's weights of (15).
    size : int
        The length of x̃ (or Γ's order).

    Returns
    -------
    ndarray
        The indices kept.
    """
    if w.n_reference is None:
        return np.arange(size)
    return np.setdiff1d(np.arange(size), np.arange(w.n_reference, w.n_tracked))


def lyapunov_matrix(lyap: dict) -> np.ndarray:
    """``P̄`` of (27), ``V = ½x̃ᵀP̄x̃`` on ``x̃ = [x̄_r; x̄; e]``.

    Parameters
    ----------
    lyap : dict
        ``P1, P3, c, Y`` (``Y = P̄₂⁻¹``): the paper's ``diag(P̄₁, c·Y, P̄₃)``; with ``P12``
        and ``P22`` (Step II's ``lyapunov_structure = "coupled"``) the tracking block is
        ``[[P̄₁, P̄₁₂], [P̄₁₂ᵀ, P̄₂₂]]``, so V couples the reference and the plant states.

    Returns
    -------
    ndarray
        P̄.
    """
    return _lyapunov(lyap)


def generator_value(plant, gains, lyap, w: Weights, rho, xt, vt, observer=None) -> np.ndarray:
    """``LV + zᵀz − ρ ṽᵀṽ`` evaluated directly from the closed-loop vector fields (20)-(21).

    Independent of :func:`dissipation_matrix` (used to test it): drift, diffusion
    and jump of (19) are applied to ``x̃`` and ``ṽ``, and the Itô–Lévy formula
    for ``V = ½x̃ᵀP̄x̃`` is evaluated term by term. ``observer`` as in
    :func:`dissipation_matrix`. With a noise floor (:attr:`Weights.floor`) the
    additive noise is included, and ``Γ ⪯ 0`` bounds this value by ``c₀``.

    Parameters
    ----------
    plant : dict
        The augmented plant (8) at the point.
    gains : dict
        ``K1, K2, L`` (and K3).
    lyap : dict
        The blocks of P̄.
    w : Weights
        The design's weights of (15).
    rho : float
        ρ.
    xt : ndarray
        x̃.
    vt : ndarray
        ṽ.
    observer : dict, optional
        The observer's matrices at x̂, for the loop that runs.

    Returns
    -------
    ndarray
    """
    P = _lyapunov(lyap)
    A, D, H, O = _closed_loop(  # noqa: E741 - the paper's Õ
        plant["A"], plant["B"], plant["C"], plant["H"], plant["O"],
        gains["K1"], gains["K2"], gains["L"], w, gains.get("K3"), observer,
    )  # fmt: skip
    v = vt if w.scale is None else w.scale * vt  # vt is ṽ₁ = S⁻¹ṽ
    drift = A @ xt + D @ v
    diffusion = H @ xt
    jump = O @ xt
    compensated = np.zeros_like(xt)
    if w.floor is not None:  # additive noise: h(0)dw and o(0)(dp − λdt)
        diffusion = diffusion + w.floor.diffusion
        jump = jump + w.floor.jump
        compensated = w.floor.jump
    V = 0.5 * xt @ P @ xt
    LV = (
        (P @ xt) @ (drift - w.jump_intensity * compensated)
        + 0.5 * diffusion @ P @ diffusion
        + w.jump_intensity * (0.5 * (xt + jump) @ P @ (xt + jump) - V)
    )
    u = _input_map(gains, w.n_tracked) @ xt
    if gains.get("K3") is not None:
        u = u + gains["K3"] @ v[w.D1.shape[1] :]
    return LV + xt @ w.Q @ xt + u @ w.R @ u - rho * vt @ vt


def command_map(gains: dict, w: Weights) -> np.ndarray:
    """``M`` with the observer's command ``u = M x̃ (+ K₃r)`` of (14); under matched
    compensation its feedback part, without ``−Π f̂_a`` (the input the input matrices'
    mismatch multiplies, :mod:`toolbox.synthesis.mismatch`).

    Parameters
    ----------
    gains : dict
        ``K1, K2`` (and K3, Π).
    w : Weights
        The design's weights of (15).

    Returns
    -------
    ndarray
        (m, ·).
    """
    t = w.n_tracked
    M = _input_map(gains, t)
    if t < w.N:
        M = np.array(M)
        M[..., 2 * t + t :] = 0.0
    return M


def _input_map(gains: dict, t: int) -> np.ndarray:
    """``M`` with ``u = M x̃``: ``[(K₂ − K₁)_t, (K₁)_t, −K₁]`` on ``[x̄_r; x̄; e]``."""
    K1, K2 = np.asarray(gains["K1"]), np.asarray(gains["K2"])
    parts = (K2[..., :t] - K1[..., :t], K1[..., :t], -K1)
    batch = np.broadcast_shapes(*(p.shape[:-1] for p in parts))
    return np.concatenate([np.broadcast_to(p, (*batch, p.shape[-1])) for p in parts], axis=-1)
