"""A lower bound on ρ that any certificate of the designed loop must dominate.

Freeze the closed loop (19) at a point of the region × scheduling box: the
memberships, the gain weights and the scheduling states are fixed there. The
Wiener and Poisson terms multiply the state and p is the raw counter, so the
mean ``E x̃`` obeys the linear system ``(Ã + λÕ, D̃)``, and ``E|z|² ≥ |E z|²``.
A certificate of (20) holds at every frozen point, so the squared H∞ norm of
that mean system, from ṽ to ``z = [Q̃^{1/2} x̃; R^{1/2} u]``, bounds ρ from
below. :func:`lower_bound` maximises it over a grid and random points, then
refines the best points locally (Nelder–Mead). The ratio ρ / bound says how much
of ρ the certificate's structure costs (docs/synthesis.md).

Only the running gains are used: a start-up blend is not a frozen loop.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import SynthesisError
from toolbox.synthesis.conditions import Weights, _closed_loop, _input_map, reference_subspace

__all__ = [
    "LowerBound",
    "box_states",
    "frozen_hinf_norm",
    "frozen_loops",
    "frozen_plants",
    "frozen_system",
    "grid_states",
    "hinf_norm",
    "lower_bound",
    "worst_input",
]


@dataclass(frozen=True)
class LowerBound:
    """The frozen-point lower bound of ρ.

    Attributes
    ----------
    value : float
        ``max_x ‖G_x‖²∞`` found: no certificate of this loop can have a smaller ρ.
    point : list of float
        The plant state where it was found.
    frequency : float
        The peak frequency (rad/s).
    channel : int
        The component of ṽ = [v̄; r] that carries most of the worst-case input.
    evaluated : int
        Frozen points evaluated.
    """

    value: float
    point: list[float]
    frequency: float
    channel: int
    evaluated: int

    def to_dict(self) -> dict:
        """JSON-ready form.

        Returns
        -------
        dict
        """
        return {"value": self.value, "point": self.point, "frequency_rad_s": self.frequency,
                "channel": self.channel, "evaluated": self.evaluated}  # fmt: skip


#: Poles whose frequencies start the H∞ iteration (with DC).
_START_POLES = 4


def _imaginary_eigs(H: np.ndarray, tol: float) -> np.ndarray:
    ev = np.linalg.eigvals(H)
    return np.sort(np.abs(ev.imag[np.abs(ev.real) <= tol * max(1.0, np.abs(ev).max())]))


def hinf_norm(A, B, C, D, rtol: float = 1e-6) -> tuple[float, float]:
    """H∞ norm of a stable ``(A, B, C, D)`` and its peak frequency (Bruinsma–Steinbuch).

    γ > ‖G‖∞ iff the Hamiltonian of γ has no eigenvalue on the imaginary axis
    (Boyd–Balakrishnan–Kabamba). The two-step iteration raises a lower bound γ_lo
    to the largest σ_max at the midpoints of the crossings of (1 + 2·rtol)γ_lo,
    which converges quadratically, until that level has no crossing: then
    γ_lo ≤ ‖G‖∞ < (1 + 2·rtol)γ_lo. Returns ``(inf, nan)`` for an unstable A.

    Parameters
    ----------
    A : ndarray
        (n, n), Hurwitz.
    B : ndarray
        (n, k).
    C : ndarray
        (p, n).
    D : ndarray
        (p, k).
    rtol : float, optional
        Relative accuracy of the norm.

    Returns
    -------
    tuple[float, float]
        ‖G‖∞ and ω at the peak.
    """
    poles = np.linalg.eigvals(A)
    if poles.real.max() >= 0:
        return float("inf"), float("nan")
    n = A.shape[0]

    def sigma(w: float) -> float:
        G = C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D
        return float(np.linalg.svd(G, compute_uv=False)[0])

    # the first lower bound: DC and the frequencies of the least damped poles (a resonance
    # peaks near them); the iteration needs only a start, not the best of all poles
    upper = poles[poles.imag > 0]
    least_damped = upper[np.argsort(-upper.real / np.abs(upper))][:_START_POLES]
    # the moduli of real poles too: a zero DC gain with real poles peaks near them
    cand = np.concatenate([[0.0], least_damped.imag, np.abs(poles[poles.imag == 0])])
    sig = [sigma(w) for w in cand]
    lo, lo_w = max(sig), float(cand[int(np.argmax(sig))])
    for _ in range(100):
        g = max((1.0 + 2.0 * rtol) * lo, 1e-12)  # γ²I − DᵀD must stay invertible
        w = _crossing(A, B, C, D, g)
        if not w.size:
            return g, lo_w
        # σ_max ≥ γ between consecutive crossings: their midpoints raise the lower bound
        mids = np.concatenate([0.5 * (w[:-1] + w[1:]), w]) if w.size > 1 else w
        s = [sigma(x) for x in mids]
        k = int(np.argmax(s))
        if s[k] <= lo:  # round-off at the peak: the level is the norm to rtol
            return g, lo_w
        lo, lo_w = s[k], float(mids[k])
    raise SynthesisError(
        "lower bound: the H∞ norm iteration did not converge in 100 steps "
        f"(last level {g:.6g}); the frozen loop may be nearly unstable"
    )


def _crossing(A, B, C, D, g: float) -> np.ndarray:
    """Frequencies where σ_max(G(jω)) = γ (imaginary eigenvalues of the Hamiltonian)."""
    m = B.shape[1]
    R = g * g * np.eye(m) - D.T @ D
    Ri = np.linalg.inv(R)
    Ah = A + B @ Ri @ D.T @ C
    S = np.eye(C.shape[0]) + D @ Ri @ D.T
    H = np.block([[Ah, B @ Ri @ B.T], [-C.T @ S @ C, -Ah.T]])
    return _imaginary_eigs(H, 1e-8)


def frozen_system(plant: dict, gains: dict, w: Weights):
    """``(A, D, C, Dz)`` of the mean loop ``(Ã + λÕ, D̃)`` → ``z`` at one frozen point.

    Parameters
    ----------
    plant : dict
        The augmented plant (8) frozen at one point (:func:`frozen_plants`).
    gains : dict
        The running gains ``K1, K2, L`` at that point.
    w : Weights
        The design's weights of (15).

    Returns
    -------
    tuple
        ``(A, D, C, Dz)``.
    """
    A, D, _H, O = _closed_loop(plant["A"], plant["B"], plant["C"], plant["H"], plant["O"],  # noqa: E741
                               gains["K1"], gains["K2"], gains["L"], w, gains.get("K3"))  # fmt: skip
    A = A + w.jump_intensity * O
    keep = reference_subspace(w, A.shape[0])
    A, D = A[np.ix_(keep, keep)], D[keep]
    Q = w.Q[np.ix_(keep, keep)]
    lam, vec = np.linalg.eigh(Q)
    Qh = (vec * np.sqrt(np.clip(lam, 0.0, None))).T
    Rh = np.linalg.cholesky(w.R).T
    M = _input_map(gains, w.n_tracked)[:, keep]
    Du = np.zeros((w.R.shape[0], D.shape[1]))
    if gains.get("K3") is not None:
        Du[:, w.D1.shape[1] :] = gains["K3"]
    if w.scale is not None:  # the inputs are ṽ₁ = S⁻¹ṽ, as the certificate's
        D, Du = D * w.scale, Du * w.scale
    C = np.vstack([Qh, Rh @ M])
    Dz = np.vstack([np.zeros((Qh.shape[0], D.shape[1])), Rh @ Du])
    return A, D, C, Dz


def frozen_hinf_norm(plant: dict, gains: dict, w: Weights) -> tuple[float, float, int]:
    """``‖G‖²∞`` of the mean loop ``(Ã + λÕ, D̃)`` → ``z`` at one frozen point; peak ω; channel.

    Parameters
    ----------
    plant : dict
        The augmented plant (8) frozen at one point (:func:`frozen_plants`).
    gains : dict
        The running gains ``K1, K2, L`` at that point.
    w : Weights
        The design's weights of (15).

    Returns
    -------
    tuple[float, float, int]
        ``(‖G‖²∞, ω, channel)``, channel −1 when ṽ is not one channel.
    """
    g2, freq, a = worst_input(plant, gains, w)
    return g2, freq, (-1 if a is None else int(np.argmax(np.abs(a))))


def worst_input(plant: dict, gains: dict, w: Weights, channels: np.ndarray | None = None):
    """The worst sinusoidal ṽ of the frozen mean loop: ``(‖G‖²∞, ω, a)``.

    ``ṽ(t) = Re(a e^{jωt})`` with ``a`` the unit right singular vector of G(jω)
    at the peak attains the norm in steady state. ``channels`` restricts ṽ to
    those components of ``[v̄; r]`` (the others held at zero); ``a`` then has
    zeros there. ``a`` is None for an unstable frozen loop (norm ∞).

    Parameters
    ----------
    plant : dict
        The augmented plant (8) frozen at one point (:func:`frozen_plants`).
    gains : dict
        The running gains ``K1, K2, L`` at that point.
    w : Weights
        The design's weights of (15).
    channels : ndarray, optional
        The components of ṽ allowed.

    Returns
    -------
    tuple
        ``(‖G‖²∞, ω, a)``.
    """
    A, D, C, Dz = frozen_system(plant, gains, w)
    cols = np.arange(D.shape[1]) if channels is None else np.asarray(channels)
    g, freq = hinf_norm(A, D[:, cols], C, Dz[:, cols])
    if not np.isfinite(g):
        return float("inf"), float("nan"), None
    n = A.shape[0]
    G = C @ np.linalg.solve(1j * freq * np.eye(n) - A, D[:, cols]) + Dz[:, cols]
    a = np.zeros(D.shape[1], dtype=complex)
    a[cols] = np.linalg.svd(G)[2][0].conj()
    return g * g, freq, a


def frozen_plants(fm, faults, X: np.ndarray) -> list[dict]:
    """The augmented plant (8) frozen at each row of X: its matrices blended by the memberships.

    Parameters
    ----------
    fm : FuzzyModel
        The fuzzy model (2).
    faults : FaultModelSpec
        The design's smoothed fault models (6)-(7), with its leak.
    X : ndarray
        (P, n) plant states.

    Returns
    -------
    list[dict]
    """
    X = np.atleast_2d(X)
    h = fm.membership(X)
    rules = augmented_rules(fm, faults, X)
    plant = {k: np.einsum("sl,ls...->s...", h, getattr(rules, k)) for k in "ABCHO"}
    return [{k: v[s] for k, v in plant.items()} for s in range(X.shape[0])]


def frozen_loops(fm, faults, schedule, X: np.ndarray) -> list[tuple[dict, dict]]:
    """The loop frozen at each row of X: blended plant matrices (8) and running gains (14).

    Returns one ``(plant, gains)`` pair per row, as :func:`frozen_hinf_norm` takes them.

    Parameters
    ----------
    fm : FuzzyModel
        The fuzzy model (2).
    faults : FaultModelSpec
        The design's smoothed fault models (6)-(7), with its leak.
    schedule : GainSchedule
        The running gains.
    X : ndarray
        (P, n) plant states.

    Returns
    -------
    list[tuple[dict, dict]]
    """
    X = np.atleast_2d(X)
    g = schedule.blended(X)
    K3 = None
    if schedule.K3 is not None:
        K3 = np.einsum("sg,g...->s...", schedule.weights(X), schedule.K3)
    out = []
    for s, plant in enumerate(frozen_plants(fm, faults, X)):
        gains = {"K1": g["K1"][s], "K2": g["K2"][s], "L": g["L"][s]}
        if K3 is not None:
            gains["K3"] = K3[s]
        out.append((plant, gains))
    return out


def box_states(fm, box: dict):
    """``(names, state)``: the bounded variables of the region × scheduling box, and the map
    from the unit cube of them to a plant state (the others at the nominal point).

    Parameters
    ----------
    fm : FuzzyModel
        The fuzzy model (2).
    box : dict
        The scheduling box.

    Returns
    -------
    tuple
        ``(names, state)``.
    """
    sysm = fm.system
    bounds = {**sysm.region.bounds, **box}
    names = list(bounds)
    lo = np.array([bounds[k][0] for k in names])
    hi = np.array([bounds[k][1] for k in names])
    idx = [sysm.state_index(k) for k in names]

    def state(u: np.ndarray) -> np.ndarray:
        x = np.array(sysm.nominal, dtype=float)
        x[idx] = lo + np.clip(u, 0.0, 1.0) * (hi - lo)
        return x

    return names, state


def _unit_grid(dim: int, grid: int) -> np.ndarray:
    axis = np.linspace(0.0, 1.0, grid)
    return np.array(list(itertools.product(*[axis] * dim)) if dim else [[]], dtype=float)


def grid_states(fm, box: dict, grid: int = 3) -> np.ndarray:
    """Plant states on a grid of ``grid`` points per bounded variable of the region × box.

    Parameters
    ----------
    fm : FuzzyModel
        The fuzzy model (2).
    box : dict
        The scheduling box.
    grid : int, optional
        Points per bounded variable.

    Returns
    -------
    ndarray
        (grid^k, n) plant states.
    """
    names, state = box_states(fm, box)
    return np.stack([state(u) for u in _unit_grid(len(names), grid)])


def lower_bound(fm, faults, schedule, weights: Weights, box: dict, grid: int = 3,
                samples: int = 100, refine: int = 2, seed: int = 0) -> LowerBound:  # fmt: skip
    """Maximise the frozen-point squared H∞ norm over the region × scheduling box.

    Parameters
    ----------
    fm : FuzzyModel
    faults : FaultModelSpec
        The smoothed fault models of the design (with its leak).
    schedule : GainSchedule
        The running gains (no start-up blend).
    weights : Weights
    box : dict
        The scheduling box (:func:`toolbox.augmented.vertices.scheduling_box`).
    grid, samples, refine : int
        Points per axis of the grid, random points, and local refinements from the best.
    seed : int, optional
        Seed of the random points (:class:`numpy.random.SeedSequence`).

    Returns
    -------
    LowerBound
        The largest frozen-point norm, where, and how many points were evaluated.
    """
    names, state = box_states(fm, box)
    rng = np.random.default_rng(np.random.SeedSequence(seed))

    def values(U: np.ndarray) -> list[tuple[float, float, int]]:
        X = np.stack([state(u) for u in U])
        return [frozen_hinf_norm(pl, g, weights) for pl, g in frozen_loops(fm, faults, schedule, X)]

    U = _unit_grid(len(names), grid)
    U = np.vstack([U, rng.uniform(0.0, 1.0, (samples, len(names)))]) if names else U
    scored = sorted(zip(values(U), U, strict=True), key=lambda s: -s[0][0])
    best, count = scored[0], len(U)
    for _v, u0 in scored[:refine] if names else []:
        res = minimize(lambda u: -values(u[None])[0][0], u0, method="Nelder-Mead",
                       options={"xatol": 1e-3, "fatol": 1e-6 * abs(_v[0]), "maxfev": 100})  # fmt: skip
        count += res.nfev
        u = np.clip(res.x, 0.0, 1.0)
        cand = (values(u[None])[0], u)
        if cand[0][0] > best[0][0]:
            best = cand
    (g2, freq, channel), u = best
    return LowerBound(float(g2), state(u).tolist(), float(freq), int(channel), count)
