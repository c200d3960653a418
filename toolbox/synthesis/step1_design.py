"""Step I (31)-(32) as the design runs it: P̄₂ and K₁, a smaller plant-derived decay when the
requested one has no solution, and probes that name the cause when nothing does.

The program itself is :func:`toolbox.synthesis.step1.solve_step1`; this module poses it from
a :class:`~toolbox.synthesis.resolve.ResolvedDesign`.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from toolbox.errors import InfeasibleDesignError, SolverFailureError
from toolbox.synthesis.compensation import compensated_gains, tracked_rules
from toolbox.synthesis.conditions import Weights
from toolbox.synthesis.diagnosis import decay_note, probe_summary, step1_probes
from toolbox.synthesis.parameters import PLANT_TIME_DEFAULTS
from toolbox.synthesis.step1 import Step1Result, solve_step1

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from toolbox.synthesis.resolve import Posed, ResolvedDesign

__all__ = ["DECAY_FALLBACK", "design_step1", "step1_performance"]

#: A plant-derived Step-I decay that leaves Step I infeasible is tried at these fractions
#: (:func:`_smaller_decay`); a decay the user gave is kept.
DECAY_FALLBACK = (0.1, 0.0)


def design_step1(resolved: ResolvedDesign) -> tuple[Step1Result, dict | None]:
    """Step I (31)-(32) of the design: P̄₂ and K₁ (on the tracked block under matched
    compensation), in the coordinates of ``resolved.posed``.

    Parameters
    ----------
    resolved : ResolvedDesign

    Returns
    -------
    (Step1Result, dict or None)
        Step I's answer, with K₁ compensated, and ``diagnostics.step1_decay_relaxed`` when a
        plant-derived decay was relaxed (:data:`DECAY_FALLBACK`), else None.

    Raises
    ------
    InfeasibleDesignError
        No decay tried has a solution (the probes' findings in the message).
    SolverFailureError
        The solver failed, and no probe found a solvable setting.
    """
    logger.info("[design] Step I (31)-(32) ...")
    posed = resolved.posed
    params = posed.params
    rho = params.step1_rho if params.step1_rho is not None else params.prescribed_rho
    base = {
        "kappa": posed.kappa, "margin": params.margin,
        "performance": step1_performance(posed.weights, rho) if params.step1_performance
        else None, "memberships": params.memberships,
    }  # fmt: skip

    def solve(**override):
        opts = {**base, **override}
        return solve_step1(
            tracked_rules(posed.rules) if params.matched else posed.rules, opts["kappa"],
            params.gain_scheduling, opts["margin"], params.backend_step1,
            performance=opts["performance"], memberships=opts["memberships"],
        )  # fmt: skip

    try:
        return _compensated(posed, solve()), None
    except (InfeasibleDesignError, SolverFailureError) as exc:
        relaxed = (_smaller_decay(resolved, solve)
                   if isinstance(exc, InfeasibleDesignError) else None)  # fmt: skip
        if relaxed is not None:
            return _compensated(posed, relaxed[0]), relaxed[1]
        logger.info(
            f"[design] Step I failed ({type(exc).__name__}); probing which setting is the cause:"
        )
        probes = step1_probes(solve, {**base, "decay": params.step1_decay,
                                      "rho": params.prescribed_rho})  # fmt: skip
        if isinstance(exc, SolverFailureError) and not any(p.feasible for p in probes):
            raise SolverFailureError(f"{exc}{probe_summary(probes)}") from exc
        raise InfeasibleDesignError(
            "Step I has no solution: no common P̄₂ and gains make every vertex model of the "
            "augmented system decay at the requested rate with these weights."
            + _decay_cause(resolved)
            + probe_summary(probes),
            step="I",
        ) from exc


def _compensated(posed: Posed, s1: Step1Result) -> Step1Result:
    """Step I's gains with the matched compensation, logged."""
    if posed.compensation is not None:
        s1.K1 = compensated_gains(s1.K1, posed.compensation, posed.rules.n_aug)
    logger.info(
        f"[design] Step I: {s1.summary['status']}, {s1.summary['solve_seconds']:.1f} s, worst "
        f"vertex eigenvalue {s1.worst_vertex_eigenvalue:.2e}, max |K1| {np.abs(s1.K1).max():.3g}"
    )
    return s1


def _smaller_decay(resolved: ResolvedDesign, solve) -> tuple[Step1Result, dict] | None:
    """Step I again at :data:`DECAY_FALLBACK` times a plant-derived decay σ that left it infeasible.

    σ = 0.03/τ is a default, not a requirement: a ball and beam a new user wrote had no Step I
    at it and verified at σ/10 (ρ/bound 1.01). A decay the user gave is kept (the probes then
    name it). Returns Step I's answer and ``diagnostics.step1_decay_relaxed``; the design
    records the decay used in its parameters.
    """
    from_plant = resolved.record["time_unit"]["time_scale"]["from_plant"]
    decay = resolved.posed.params.step1_decay
    if "step1_decay" not in from_plant or decay <= 0:
        return None
    for factor in DECAY_FALLBACK:
        logger.info(f"[design] Step I has no solution at the plant-derived decay σ = "
            f"{from_plant['step1_decay']:.4g}; trying {factor:g}·σ ...")  # fmt: skip
        try:
            s1 = solve(kappa=resolved.posed.kappa - (1.0 - factor) * decay)
        except (InfeasibleDesignError, SolverFailureError):
            continue
        return s1, {"factor": factor, "plant_derived": from_plant["step1_decay"],
                    "used": factor * from_plant["step1_decay"]}  # fmt: skip
    return None


def _decay_cause(resolved: ResolvedDesign) -> str:
    """:func:`~toolbox.synthesis.diagnosis.decay_note` for a given (not plant-derived) decay;
    under scaling the normalised decay is σ·τ."""
    scaling = resolved.record.get("scaling")
    clock = resolved.record["time_unit"]
    if scaling is None or "step1_decay" in clock["time_scale"]["from_plant"]:
        return ""
    return decay_note(resolved.posed.params.step1_decay, scaling["time_unit"],
                      PLANT_TIME_DEFAULTS["step1_decay"], clock["unit"])  # fmt: skip


def step1_performance(w: Weights, rho: float | None) -> dict:
    """Q^{1/2}, R and the disturbance term of the x̄ block of (30), for Step I at c = 1.

    Parameters
    ----------
    w : Weights
        The certificate's weights (15), in Step I's coordinates.
    rho : float or None
        Weighs the disturbance term D D^T / 4ρ (the design's ``step1_rho``, else its
        prescribed ρ); None leaves it out.

    Returns
    -------
    dict
        ``Q_half``, ``R`` and ``DD``, as :func:`toolbox.synthesis.step1.solve_step1` takes them.
    """
    t = w.n_tracked
    T = w.Q[t : 2 * t, t : 2 * t]
    lam, vec = np.linalg.eigh(T)
    keep = lam > 1e-12 * max(lam.max(), 1.0)
    Q_half = vec[:, keep] * np.sqrt(lam[keep])
    D = w.D1[:t] if w.scale is None else w.D1[:t] * w.scale[: w.D1.shape[1]]
    DD = np.zeros((t, t)) if rho is None else D @ D.T / (4.0 * rho)
    return {"Q_half": Q_half, "R": w.R, "DD": DD}
