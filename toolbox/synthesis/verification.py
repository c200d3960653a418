"""Sampled check of the blended dissipation inequality (25)/(30) after a design.

The SOS/LMI certificates cover the vertex conditions. This check is
independent of them: at random points of the modelling region (premise states
uniform in the region, scheduling variables uniform in their box) it blends the
augmented rule matrices and the gains with memberships, builds the closed-loop
dissipation matrix of (30) for the blended loop, and takes its largest
eigenvalue. Half of the samples use the model's memberships at the point; the
other half use memberships drawn uniformly from the simplex, because the
relaxation of (32)/(35) must hold for every convex combination.

With ``memberships="independent"`` (the loop that runs) the plant's point x
and the observer's point x̂ are drawn independently: the plant's matrices are
blended at x, the observer's model and the gains at x̂, and Γ carries the
mismatch terms of (19) with the drift and output mismatch ``f(x) − f(x̂)``
as the mean Jacobian along the segment (:func:`toolbox.synthesis.mismatch.mean_jacobians`),
the exact value for that pair of points rather than the box the design used.
Where the design bounded the input mismatch by the declared input ranges
(:attr:`toolbox.synthesis.mismatch.JacobianBox.inputs`), each sample also draws
the observer's command u uniformly in those ranges, and J̄ is that of
``f + gu`` at it (the input matrices' difference is then inside J̄).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import ToolboxError
from toolbox.fuzzy.fuzzy_model import FuzzyModel, default_sample_box
from toolbox.synthesis.compensation import matched_residual
from toolbox.synthesis.conditions import Weights, dissipation_matrix, on_reference_subspace
from toolbox.synthesis.mismatch import mean_jacobians

__all__ = [
    "COMPENSATION_TOL",
    "SampledCheck",
    "observer_pole_report",
    "sample_points",
    "sampled_check",
]

#: The largest residual ‖G_i − B_iΠ‖ of the matched compensation that counts as cancelled.
COMPENSATION_TOL = 1e-9


@dataclass
class SampledCheck:
    """Result of :func:`sampled_check`.

    Attributes
    ----------
    samples : int
    max_eigenvalue : float
        Largest eigenvalue of the blended Γ over all samples (≤ 0 required).
    tolerance : float
        Allowed round-off: ``1e-9 · max |Γ|``.
    worst_point : list of float
        Plant state of the worst sample.
    worst_memberships : str
        ``"model"`` or ``"random"``.
    compensation_residual : float or None
        Under matched compensation, ``max |(Ā + B̄K̄₁)[x, faults]|`` over the
        samples (:func:`toolbox.synthesis.compensation.matched_residual`): the coupling
        Γ leaves out, which must vanish to round-off.
    """

    samples: int
    max_eigenvalue: float
    tolerance: float
    worst_point: list[float]
    worst_memberships: str
    compensation_residual: float | None = None

    @property
    def holds(self) -> bool:
        """Whether the blended inequality holds on every sample, up to the tolerance."""
        cancelled = (
            self.compensation_residual is None or self.compensation_residual <= COMPENSATION_TOL
        )
        return self.max_eigenvalue <= self.tolerance and cancelled

    def to_dict(self) -> dict:
        """JSON-ready summary.

        Returns
        -------
        dict
        """
        return {
            "samples": self.samples,
            "max_eigenvalue": self.max_eigenvalue,
            "tolerance": self.tolerance,
            "holds": self.holds,
            "worst_point": self.worst_point,
            "worst_memberships": self.worst_memberships,
            "compensation_residual": self.compensation_residual,
        }


def sample_points(
    fm: FuzzyModel,
    scheduling_bounds: dict[str, tuple[float, float]],
    count: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Uniform points of the modelling region × scheduling box (other states at nominal).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    scheduling_bounds : dict[str, tuple[float, float]]
        The scheduling box.
    count : int
        How many points.
    rng : np.random.Generator
        The seeded generator.

    Returns
    -------
    ndarray
        (count, n) plant states.
    """
    sysm = fm.system
    lo, hi = default_sample_box(sysm, scheduling_bounds)
    xs = np.tile(np.asarray(sysm.nominal, dtype=float), (count, 1))
    for name in list(sysm.region.names) + list(scheduling_bounds):
        j = sysm.state_index(name)
        xs[:, j] = rng.uniform(lo[j], hi[j], count)
    return xs


def sampled_check(
    fm: FuzzyModel,
    faults: FaultModelSpec,
    gains: dict[str, np.ndarray],
    lyap: dict,
    weights: Weights,
    rho: float,
    scheduling_bounds: dict[str, tuple[float, float]],
    samples: int = 10_000,
    seed: int = 0,
    chunk: int = 1000,
    gain_weights=None,
    memberships: str = "independent",
    input_bounds: dict[str, tuple[float, float]] | None = None,
) -> SampledCheck:
    """Largest eigenvalue of the blended Γ of (30) over random points and memberships.

    Parameters
    ----------
    gains : dict
        ``K1, K2`` of shape ``(l_g, m, N)`` and ``L`` of shape ``(l_g, N, p)``;
        ``l_g`` is 1 (common gains) or the number of rules.
    lyap : dict
        ``P1, P3, c, Y`` as in :func:`toolbox.synthesis.conditions.dissipation_matrix`.
    gain_weights : callable, optional
        ``(xs, h) → (S, G)`` interpolation weights of the gains, e.g.
        :meth:`toolbox.augmented.gains.GainSchedule.weights`; default: the memberships when
        there is one gain per rule, else a single gain.
    memberships : {"independent", "shared"}
        Draw the observer's point x̂ independently of the plant's x (the loop
        that runs), or use x̂ = x.
    input_bounds : dict, optional
        ``{input: (lo, hi)}``, the ranges whose ``g(x)u`` the design's
        Jacobian box includes (independent memberships only).
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    faults : FaultModelSpec
        The design's smoothed fault models (6)-(7), with its leak.
    weights : Weights
        The design's weights of (15).
    rho : float
        ρ.
    scheduling_bounds : dict[str, tuple[float, float]]
        The scheduling box.
    samples : int, optional
        Points checked.
    seed : int, optional
        Seed of the points (:class:`numpy.random.SeedSequence`).
    chunk : int, optional
        Points evaluated together (the same answer whatever it is).

    Returns
    -------
    SampledCheck
        The largest eigenvalue, where, and whether it holds.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    n_rules = fm.n_rules
    worst, worst_x, worst_kind, scale = -np.inf, None, "model", 0.0
    matched = weights.n_tracked < weights.N
    residual = 0.0 if matched else None
    done = 0
    while done < samples:
        n = min(chunk, samples - done)
        xs = sample_points(fm, scheduling_bounds, n, rng)
        h = _memberships(fm, xs, rng)
        plant = _blend(fm, faults, xs, h, "ABCHO")
        if memberships == "independent":
            xh = sample_points(fm, scheduling_bounds, n, rng)
            hh = _memberships(fm, xh, rng)
            observer = _blend(fm, faults, xh, hh, "ABC")
            us = None
            if input_bounds:  # (g(x) − g(x̂))u is inside J̄_u: the observer sees the plant's g
                us = _draw_inputs(fm, input_bounds, n, rng)
                _plant_input_matrix(fm, observer, plant, input_bounds, matched)
            # f(x) − f(x̂) = J̄ e_x: the mean Jacobians along the segment, not the box
            observer["J"], observer["Jc"] = mean_jacobians(fm, xs, xh, us)
        else:
            xh, hh, observer = xs, h, None
        half = n // 2
        if gain_weights is not None:
            hg = gain_weights(xh, hh)
        else:
            hg = hh if gains["K1"].shape[0] == n_rules else np.ones((n, 1))
        blended = {k: np.einsum("sl,l...->s...", hg, gains[k]) for k in ("K1", "K2", "L", "K3")
                   if k in gains}  # fmt: skip
        if matched:
            residual = max(
                residual,
                matched_residual(plant["A"], plant["B"], blended["K1"], weights.n_tracked),
            )
        G = dissipation_matrix(plant, blended, lyap, weights, rho, observer)
        G = on_reference_subspace(G, weights)
        eig = np.linalg.eigvalsh(G)[:, -1]
        k = int(np.argmax(eig))
        scale = max(scale, float(np.abs(G).max()))
        if eig[k] > worst:
            worst, worst_x, worst_kind = float(eig[k]), xs[k], "model" if k < half else "random"
        done += n
    return SampledCheck(
        samples=samples,
        max_eigenvalue=worst,
        tolerance=1e-9 * scale,
        worst_point=[float(v) for v in worst_x],
        worst_memberships=worst_kind,
        compensation_residual=residual,
    )


def _draw_inputs(fm: FuzzyModel, bounds: dict, count: int,
                 rng: np.random.Generator) -> dict[str, np.ndarray]:  # fmt: skip
    """Observer commands uniform in their ranges, ``count`` per input (in u's order)."""
    unknown = sorted(set(bounds) - set(fm.system.input_names))
    if unknown:
        raise ToolboxError(f"sampled_check: input_bounds names unknown inputs {unknown}; the "
                           f"inputs are {fm.system.input_names}")  # fmt: skip
    return {nm: rng.uniform(*bounds[nm], count) for nm in fm.system.input_names if nm in bounds}


def _plant_input_matrix(fm: FuzzyModel, observer: dict, plant: dict, bounds: dict,
                        matched: bool) -> None:  # fmt: skip
    """Give the observer the plant's input columns (and, under matched compensation, its
    fault columns G = BΠ): their mismatch is carried by J̄_u."""
    n = fm.system.n_states
    cols = [k for k, nm in enumerate(fm.system.input_names) if nm in bounds]
    observer["B"] = np.array(observer["B"])
    observer["B"][..., cols] = plant["B"][..., cols]
    if matched:
        observer["A"] = np.array(observer["A"])
        observer["A"][..., :n, n:] = plant["A"][..., :n, n:]


def _memberships(fm: FuzzyModel, xs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The model's memberships at the first half of ``xs``, random simplex points after."""
    h = fm.membership(xs)
    half = xs.shape[0] // 2
    h[half:] = rng.dirichlet(np.ones(fm.n_rules), xs.shape[0] - half)
    return h


def _blend(fm, faults, xs, h, keys: str) -> dict[str, np.ndarray]:
    """The augmented matrices (8) at the rows of ``xs``, blended with memberships ``h``."""
    rules = augmented_rules(fm, faults, xs)
    return {k: np.einsum("sl,ls...->s...", h, getattr(rules, k)) for k in keys}


def observer_pole_report(
    fm: FuzzyModel,
    faults: FaultModelSpec,
    schedule,
    scheduling_bounds: dict[str, tuple[float, float]],
    disk: tuple[float, float] | None,
    samples: int = 2000,
    seed: int = 0,
) -> dict:
    """Poles of the blended, frozen observer error dynamics ``Ā(x) − L(x)C̄(x)`` of (10).

    The disk LMI is imposed at the vertex observers only, so this reports
    (it does not certify) where the blended poles land at random points of
    the region, with ``x̂ = x``.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    faults : FaultModelSpec
        The design's smoothed fault models (6)-(7), with its leak.
    schedule : GainSchedule
        The running gains.
    scheduling_bounds : dict[str, tuple[float, float]]
        The scheduling box.
    disk : tuple[float, float] | None
        The observer disk (q, r) asked for, or None.
    samples : int, optional
        Points evaluated.
    seed : int, optional
        Seed of the points (:class:`numpy.random.SeedSequence`).

    Returns
    -------
    dict
        ``samples``, ``max_real`` (slowest pole), ``max_modulus`` (fastest),
        ``max_disk_distance`` (``max |s + q|``, to compare with r) and
        ``fraction_in_disk``.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    xs = sample_points(fm, scheduling_bounds, samples, rng)
    h = fm.membership(xs)
    rules = augmented_rules(fm, faults, xs)
    A = np.einsum("sl,ls...->s...", h, rules.A)
    C = np.einsum("sl,ls...->s...", h, rules.C)
    eig = np.linalg.eigvals(A - schedule.blended(xs)["L"] @ C)
    out = {
        "samples": samples,
        "max_real": float(eig.real.max()),
        "max_modulus": float(np.abs(eig).max()),
    }
    if disk is not None:
        dist = np.abs(eig + disk[0]).max(axis=1)
        out["disk"] = list(disk)
        out["max_disk_distance"] = float(dist.max())
        out["fraction_in_disk"] = float(np.mean(dist < disk[1]))
    return out
