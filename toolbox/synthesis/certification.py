"""What the design checks and records once its gains and certificate are in the plant's units:
the sampled check of (25)/(30) and the observer poles, the loop's lower bound of ρ with the
structural floor, the noise floor c₀ and the set of validity.

Each function takes the :class:`~toolbox.synthesis.resolve.ResolvedDesign` and Steps I and
II's answers, and returns what ``design.json`` records (``diagnostics``).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from toolbox.augmented.gains import GainSchedule
from toolbox.errors import UnverifiedDesignError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.synthesis.conditions import command_map, lyapunov_matrix, reference_subspace
from toolbox.synthesis.floor import StructuralFloor, structural_floor
from toolbox.synthesis.lower_bound import LowerBound, grid_states, lower_bound
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step2 import Step2Result
from toolbox.synthesis.validity import InputBound, region_validity
from toolbox.synthesis.verification import SampledCheck, observer_pole_report, sampled_check

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from toolbox.synthesis.resolve import ResolvedDesign

__all__ = ["bound_record", "loop_bounds", "noise_floor_record", "validity_record", "verify_design"]


def _schedule(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result, s2: Step2Result,
              L=None) -> GainSchedule:  # fmt: skip
    """The gains as the loop schedules them (``L`` instead of Step II's, when given)."""
    grid = resolved.scheduling
    return GainSchedule(resolved.params.gain_scheduling, s1.K1, s2.K2, s2.L if L is None else L,
                        fm, grid.variables, grid.corners, K3=s2.K3)  # fmt: skip


def verify_design(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result, s2: Step2Result,
                  L_start, startup) -> tuple[SampledCheck, dict]:  # fmt: skip
    """The sampled check of (25)/(30) for every observer-gain phase, and the observer poles.

    Γ is affine in L, so the phases cover every start-up blend.

    Parameters
    ----------
    fm : FuzzyModel
    resolved : ResolvedDesign
    s1, s2 : Step1Result, Step2Result
        In the plant's units.
    L_start : ndarray or None
        The start-up observer gains, when the design has a start-up phase.
    startup : tuple or None
        Its window ``(t0, t1)``.

    Returns
    -------
    (SampledCheck, dict)
        The worst phase's check, and ``diagnostics`` entries ``observer_poles`` (and
        ``startup``).

    Raises
    ------
    UnverifiedDesignError
        The blended inequality fails at a sample.
    """
    params = resolved.params
    logger.info(f"[design] sampled check of (25)/(30) at {params.verification_samples} points ...")
    lyap = s2.lyapunov(s1.P2)
    schedule = _schedule(fm, resolved, s1, s2)
    inputs = None if resolved.mismatch is None else resolved.mismatch.inputs
    checks = [
        sampled_check(fm, params.leaky_faults,
                      {"K1": s1.K1, "K2": s2.K2, "L": L, **({} if s2.K3 is None else {"K3": s2.K3})},
                      lyap, resolved.weights, s2.rho, resolved.box,
                      samples=params.verification_samples, seed=params.seed,
                      gain_weights=schedule.weights, memberships=params.memberships,
                      input_bounds=inputs)
        for L in ([s2.L] if L_start is None else [L_start, s2.L])
    ]  # fmt: skip
    check = next((c for c in checks if not c.holds), max(checks, key=lambda c: c.max_eigenvalue))
    record = {}
    if L_start is not None:
        record["startup"] = {
            "window_s": list(startup),
            "sampled_max_eigenvalue": {"startup": checks[0].max_eigenvalue,
                                       "running": checks[1].max_eigenvalue},
            "observer_poles": _poles(fm, resolved, replace(schedule, L=L_start)),
        }  # fmt: skip
    record["observer_poles"] = _poles(fm, resolved, schedule)
    _log_observer_poles(record["observer_poles"], np.abs(s2.L).max())
    logger.info(f"[design] sampled check: max eigenvalue {check.max_eigenvalue:.3e} "
        f"(tolerance {check.tolerance:.1e}) → {'holds' if check.holds else 'FAILS'}")  # fmt: skip
    if not check.holds:
        raise UnverifiedDesignError(
            f"the blended inequality (30) fails at {check.worst_point} "
            f"({check.worst_memberships} memberships): max eigenvalue {check.max_eigenvalue:.3e}"
        )
    return check, record


def _poles(fm: FuzzyModel, resolved: ResolvedDesign, schedule: GainSchedule) -> dict:
    """The blended observer poles of one phase (:func:`observer_pole_report`)."""
    params = resolved.params
    return observer_pole_report(fm, params.leaky_faults, schedule, resolved.box,
                                params.observer_disk, seed=params.seed)  # fmt: skip


def _log_observer_poles(poles: dict, max_gain: float) -> None:
    msg = (
        f"[design] observer: max |L| = {max_gain:.3g}; blended poles at {poles['samples']} "
        f"points: slowest Re {poles['max_real']:.3g}, fastest |s| {poles['max_modulus']:.3g}"
    )
    if "disk" in poles:
        q, r = poles["disk"]
        msg += (
            f", max |s + {q:g}| = {poles['max_disk_distance']:.3g} (disk radius {r:g}; "
            f"{100 * poles['fraction_in_disk']:.1f}% of points inside)"
        )
    logger.info(msg)


def loop_bounds(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result, s2: Step2Result
                ) -> tuple[LowerBound, StructuralFloor]:  # fmt: skip
    """The frozen-point lower bound of ρ for the running gains (:mod:`toolbox.synthesis.lower_bound`),
    and the structural floor of the plant and weights (:mod:`toolbox.synthesis.floor`).

    The floor is evaluated on the grid of the region × scheduling box and at the bound's worst
    point.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    resolved : ResolvedDesign
        The design's resolved parameters and plant (:func:`~toolbox.synthesis.resolve.resolve_design`).
    s1 : Step1Result
        Step I's answer (31)–(32).
    s2 : Step2Result
        Step II's answer (33)–(35).

    Returns
    -------
    (LowerBound, StructuralFloor)
    """
    params = resolved.params
    faults = params.leaky_faults
    lb = lower_bound(fm, faults, _schedule(fm, resolved, s1, s2), resolved.weights, resolved.box,
                     seed=params.seed)  # fmt: skip
    points = np.vstack([grid_states(fm, resolved.box), [lb.point]])
    return lb, structural_floor(fm, faults, resolved.weights, points)


def bound_record(bounds: tuple[LowerBound, StructuralFloor], rho: float) -> dict:
    """design.json's record of the lower bound, with the certified ρ's ratio to it, and the floor.

    Parameters
    ----------
    bounds : tuple[LowerBound, StructuralFloor]
        The lower bound and the structural floor (:func:`loop_bounds`).
    rho : float
        The certified ρ.

    Returns
    -------
    dict
        ``diagnostics.lower_bound``.
    """
    lb, floor = bounds
    out = {**lb.to_dict(), "ratio": rho / lb.value if lb.value > 0 else None,
           "floor": floor.to_dict()}  # fmt: skip
    logger.info(f"[design] lower bound of ρ for this loop (frozen points, {lb.evaluated} evaluated): "
        f"{lb.value:.4g}; ρ / bound = {out['ratio']:.3g}")  # fmt: skip
    if floor.value > 0:
        logger.info(f"[design] structural floor: no observer and controller beats ρ = {floor.value:.4g} "
            f"with these weights (disturbances the outputs cannot see; frozen points, "
            f"{floor.evaluated} evaluated)")  # fmt: skip
    return out


def noise_floor_record(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result,
                       s2: Step2Result) -> dict | None:  # fmt: skip
    """``c₀`` of the certificate when the plant has additive noise, else None.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    resolved : ResolvedDesign
        The design's resolved parameters and plant (:func:`~toolbox.synthesis.resolve.resolve_design`).
    s1 : Step1Result
        Step I's answer (31)–(32).
    s2 : Step2Result
        Step II's answer (33)–(35).

    Returns
    -------
    dict or None
        ``diagnostics.noise_floor``: c₀ of :class:`~toolbox.synthesis.conditions.NoiseFloor`
        and the noise it is for.
    """
    w = resolved.weights
    if w.floor is None:
        return None
    sysm = fm.system
    c0 = w.floor.value(lyapunov_matrix(s2.lyapunov(s1.P2)), w.jump_intensity)
    logger.info(f"[design] additive noise h(0) = {sysm.diffusion_floor.tolist()}, o(0) = "
        f"{sysm.jump_floor.tolist()}: ρ bounds E∫|z|² ≤ V(x̃₀) + ρE∫|ṽ|² + c₀T with the noise "
        f"floor c₀ = {c0:.4g} per {sysm.time_unit}")  # fmt: skip
    return {"c0": c0, "diffusion": sysm.diffusion_floor.tolist(),
            "jump": sysm.jump_floor.tolist(), "cross_diffusion": w.floor.doubles_diffusion,
            "cross_jump": w.floor.doubles_jump, "time_unit": sysm.time_unit,
            "bound": "E∫₀ᵀ|z|² ≤ V(x̃₀) + ρE∫₀ᵀ|ṽ|² + c₀T"}  # fmt: skip


def validity_record(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result, s2: Step2Result,
                    c0: float) -> dict:  # fmt: skip
    """The largest level set of V in the region × scheduling box (:mod:`toolbox.synthesis.validity`).

    Parameters
    ----------
    fm : FuzzyModel
    resolved : ResolvedDesign
    s1, s2 : Step1Result, Step2Result
    c0 : float
        The noise floor (0 without additive noise).

    Returns
    -------
    dict
        ``diagnostics.validity``.
    """
    P = lyapunov_matrix(s2.lyapunov(s1.P2))
    w = resolved.weights
    v = region_validity(P, fm.system, resolved.box, w.n_tracked, s2.rho,
                        reference_subspace(w, P.shape[0]), _input_bounds(fm, resolved, s1, s2),
                        c0)  # fmt: skip
    if v.level > 0:
        logger.info(f"[design] certificate valid in V ≤ {v.level:.4g} ({v.binding}); disturbance energy "
            f"up to {v.disturbance_energy:.3g} from x̃₀ = 0")  # fmt: skip
        if v.floor_horizon is not None:
            logger.info(f"[design] the noise floor alone uses that set in {v.floor_horizon:.4g} "
                f"{fm.system.time_unit} (Ville: P(exit before T) ≤ (V₀ + ρW + c₀T)/γ*)")  # fmt: skip
    else:
        logger.info(f"[design] no level set of V lies in the region × scheduling box: {v.binding}")
    return v.to_dict()


def _input_bounds(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result, s2: Step2Result
                  ) -> list[InputBound]:  # fmt: skip
    """The commands whose range the input mismatch assumed (:attr:`JacobianBox.inputs`)."""
    mismatch = resolved.mismatch
    if mismatch is None or not mismatch.inputs:
        return []
    M = command_map({"K1": s1.K1, "K2": s2.K2}, resolved.weights)
    M = M.reshape(-1, *M.shape[-2:])
    K3 = None if s2.K3 is None else np.asarray(s2.K3).reshape(-1, *np.shape(s2.K3)[-2:])
    names = fm.system.input_names
    return [InputBound(name, M[:, names.index(name), :],
                       None if K3 is None else K3[:, names.index(name), :], lo, hi)
            for name, (lo, hi) in mismatch.inputs.items()]  # fmt: skip
