"""Step II (33)-(35) as the design runs it: fixed observer gains when asked (Kalman), ρ
minimised at each scale c, the polish on the face of min-ρ points, and probes that name the
cause when no scale is certified.

The program itself is :class:`toolbox.synthesis.step2.Step2Program`; every solve here goes
through :func:`toolbox.synthesis.step2.solve_posed` (looked up on that module, so a test can
watch every Step II solve of a design in one place).
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from toolbox.augmented.vertices import vertex_conditions
from toolbox.errors import InfeasibleDesignError, SolverFailureError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.synthesis import step2
from toolbox.synthesis.diagnosis import probe_summary, step2_probes
from toolbox.synthesis.kalman import kalman_gains
from toolbox.synthesis.parameters import FREE_SCALE
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step2 import Step2Options, Step2Result, scale_text

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from toolbox.synthesis.resolve import Posed, ResolvedDesign

__all__ = ["STEP2_PROBE_BUDGET", "kalman_phases", "polish", "search_step2", "step2_options"]

#: Step II probes run only when the failed solves took less than this (seconds).
STEP2_PROBE_BUDGET = 120.0


def step2_options(posed: Posed, c: float | str, rho: float | None, **changes) -> Step2Options:
    """Step II as the design poses it at scale ``c`` and ρ (None: minimised).

    Parameters
    ----------
    posed : Posed
        Its parameters give the gain scheduling, margin, backend, feedforward and Lyapunov
        structure, and its mismatch box the plant–observer mismatch.
    c : float or "free"
        The scale of (33).
    rho : float or None
    **changes
        Other :class:`~toolbox.synthesis.step2.Step2Options` fields; the observer disk only
        where given.

    Returns
    -------
    Step2Options
    """
    params = posed.params
    return replace(Step2Options(c, rho, params.gain_scheduling, params.margin,
                                params.backend_step2, feedforward=params.feedforward_mode,
                                lyapunov_structure=params.lyapunov_structure,
                                mismatch=posed.mismatch), **changes)  # fmt: skip


def kalman_phases(fm: FuzzyModel, resolved: ResolvedDesign) -> np.ndarray | None:
    """Fixed observer gains per phase (S, G, N, p): [start-up,] running, from the Kalman
    filters of :func:`toolbox.synthesis.kalman.kalman_gains`; None when Step II chooses L (the
    paper's route, ``observer = "step2"``).

    Parameters
    ----------
    fm : FuzzyModel
    resolved : ResolvedDesign

    Returns
    -------
    ndarray or None
        In the plant's units.
    """
    params, grid = resolved.params, resolved.scheduling
    if params.observer != "kalman":
        return None
    phases = np.stack([
        kalman_gains(fm, params.leaky_faults, noise, params.gain_scheduling, grid.corners,
                     grid.points)
        for noise in params.noise.phases
    ])  # fmt: skip
    _n, conditions = vertex_conditions(fm.n_rules, grid.corners.shape[0], params.gain_scheduling)
    vertex_observers = {t for terms in conditions for t in terms}
    rules = resolved.rules
    for k, L in enumerate(phases):
        poles = max(
            float(np.abs(np.linalg.eigvals(rules.A[i, v] - L[g] @ rules.C[i, v])).max())
            for i, v, g in vertex_observers
        )
        name = "start-up" if k < len(phases) - 1 else "running"
        logger.info(f"[design] Kalman observer gains ({name}): {L.shape[0]} sets, max |L| "
            f"{np.abs(L).max():.3g}, fastest vertex-observer pole {poles:.3g} s⁻¹")  # fmt: skip
    if len(phases) > 1:
        t0, t1 = params.noise.startup_window
        logger.info(
            f"[design]   start-up gains blend into the running ones over [{t0:g}, {t1:g}] s"
        )
    logger.info("[design]   Step II certifies ρ for " + ("both sets with one Lyapunov function"
                                                  if len(phases) > 1 else "them"))  # fmt: skip
    return phases


def search_step2(posed: Posed, s1: Step1Result, fixed_L=None) -> Step2Result:
    """Step II with ρ minimised at each scale c; the smallest certified ρ wins.

    Γ is monotone in ρ (its ṽ block is −ρI), so a point certified at ρ_min also satisfies the
    conditions at every prescribed ρ ≥ ρ_min: a prescribed ρ is checked against ρ_min, and one
    pass gives both the answer and, when it fails, the smallest feasible ρ. The search stops at
    the first scale whose ρ_min meets a prescribed ρ. With fixed observer gains and a
    prescribed ρ, each scale is one feasibility problem at that ρ instead: with ρ ~ 10⁶ the
    min-ρ point can miss its certificate by round-off (:func:`_certify_fixed_gains`), and one
    solve at a ρ with slack halves the time.

    Parameters
    ----------
    posed : Posed
        Steps I and II's data, in their coordinates.
    s1 : Step1Result
    fixed_L : ndarray, optional
        Fixed observer gains per phase, in ``posed``'s coordinates.

    Returns
    -------
    Step2Result

    Raises
    ------
    InfeasibleDesignError
        No scale is certified (with the probes' findings), or the prescribed ρ is below the
        smallest certified one (``smallest_rho``).
    SolverFailureError
        The solver failed at every scale.
    """
    params = posed.params
    target = params.prescribed_rho
    direct = fixed_L is not None and target is not None
    # the coupled P̄ has no scale c: its tracking block is a decision as a whole
    scales = params.scales if params.lyapunov_structure == "diagonal" else params.scales[:1]
    if len(scales) < len(params.scales):
        logger.info(f"[design] the coupled P̄ has no scale c: one Step II solve, not one per scale in "
            f"{list(params.scales)} (lyapunov_structure = 'diagonal' searches them)")  # fmt: skip
    t0 = time.perf_counter()
    best, failures = _over_scales(posed, s1, fixed_L, scales, direct)
    if best is None and len(failures) == len(scales):
        raise SolverFailureError(
            "Step II: the solver failed at every scale tried; " + "; ".join(failures)
        )
    if best is None:
        probes = _step2_probes(posed, s1, fixed_L, scales[0], time.perf_counter() - t0,
                               direct)  # fmt: skip
        raise _no_certificate(posed, fixed_L, direct, probes)
    if target is not None and best.rho > target:
        raise InfeasibleDesignError(
            f"Step II is infeasible for ρ = {target:g} at every scale c tried; "
            f"the smallest feasible ρ found with this run's Step I is {best.rho:.4g} "
            f"(c = {best.c:g}). Rerun with --min-rho or --rho {best.rho * 1.01:.4g}.",
            step="II",
            smallest_rho=best.rho,
        )
    return best


def _over_scales(posed: Posed, s1: Step1Result, fixed_L, scales, direct: bool
                 ) -> tuple[Step2Result | None, list[str]]:  # fmt: skip
    """One Step II solve per scale, logged: the best certified answer and the solver failures."""
    params = posed.params
    target = params.prescribed_rho
    best: Step2Result | None = None
    failures: list[str] = []
    for c in scales:
        logger.info(f"[design] Step II (33)-(35) at c = {scale_text(c)}"
            + (f", feasibility at ρ = {target:.4g} ..." if direct else " ..."))  # fmt: skip
        try:
            r = step2.solve_posed(
                posed.rules,
                s1,
                posed.weights,
                step2_options(
                    posed,
                    c,
                    target if direct else None,
                    observer_disk=params.observer_disk,
                    fixed_L=fixed_L,
                ),
            )
        except SolverFailureError as exc:  # one scale's numerical trouble: try the next
            logger.info(f"[design]   solver failure at c = {scale_text(c)}: {exc}")
            failures.append(f"c = {scale_text(c)}: {exc}")
            continue
        cert = r.summary.get("certificate")
        if not r.feasible and cert and fixed_L is not None and not direct and np.isfinite(r.rho):
            r = _certify_fixed_gains(posed, s1, fixed_L, c, r)
        logger.info(f"[design]   {_solve_state(r, direct)} ({r.summary['solve_seconds']:.1f} s, "
            f"{r.summary['solver_status']}"
            + (f"; Clarabel after {r.summary['fallback_from']}"
               if r.summary.get("fallback_from") else "")
            + ("; Clarabel's check skipped: a large working set"
               if r.summary.get("clarabel_check") else "") + ")")  # fmt: skip
        if r.feasible and (best is None or r.rho < best.rho):
            best = r
            if target is not None and r.rho <= target:
                break
    return best, failures


def _solve_state(r: Step2Result, direct: bool) -> str:
    """One solve's outcome, for the log."""
    cert = r.summary.get("certificate")
    if r.feasible:
        return f"ρ = {r.rho:.4g} certified" if direct else f"ρ_min = {r.rho:.4g}"
    if cert:  # solved, but the certificate does not hold
        return (f"not certified (ρ = {r.rho:.4g}, min Gram λ {cert['min_lambda']:.2e}, max "
                f"residual {cert['max_residual']:.2e}, {len(cert['failures'])} failing, e.g. "
                f"{cert['failures'][:1]})")  # fmt: skip
    return "infeasible"


def _no_certificate(posed: Posed, fixed_L, direct: bool, probes: list) -> InfeasibleDesignError:
    """The error of a Step II with no certified scale: the probes' findings, else hints."""
    params = posed.params
    scaled = params.lyapunov_structure == "diagonal"  # only the diagonal P̄ has a scale c
    hints = ["other scales (--scales)", "a larger margin"] if scaled else ["a larger margin"]
    if params.observer == "kalman":
        hints.append("smaller fault priors q_a, q_s (slower Kalman gains)")
    if params.gain_scheduling != "common":
        hints.append("common gains")
    where = f"at ρ = {params.prescribed_rho:g}" if direct else "for any ρ"
    if direct:
        hints.insert(0, "a larger ρ, or ρ minimised (--min-rho)")
    if posed.mismatch is not None:
        hints.append("a smaller region or scheduling box (the mismatch between plant and "
                     "observer grows with it: the Jacobian box above), or memberships = "
                     "'shared', whose certificate does not cover the loop that runs")  # fmt: skip
    return InfeasibleDesignError(
        "Step II has no certified solution "
        + (f"at any scale c in {list(params.scales)}, " if scaled else "")
        + f"{where} (the log above gives each solve's certificate)."
        + (probe_summary(probes) if any(p.feasible for p in probes) else
           f" Try {', '.join(hints)}."),
        step="II",
    )  # fmt: skip


def _step2_probes(posed: Posed, s1: Step1Result, fixed_L, c, elapsed: float,
                  prescribed: bool) -> list:  # fmt: skip
    """:func:`~toolbox.synthesis.diagnosis.step2_probes` at the first scale, at the failed
    solve's ρ; skipped (said) when the failed solves took longer than the budget."""
    if elapsed > STEP2_PROBE_BUDGET:
        logger.info(f"[design] Step II took {elapsed:.0f} s: no probes (each would take as long)")
        return []
    logger.info("[design] Step II has no solution; probing which setting is the cause:")
    params = posed.params
    base = {"margin": params.margin, "observer_disk": params.observer_disk,
            "weights": posed.weights, "fixed_L": fixed_L, "mismatch": posed.mismatch,
            "rho": params.prescribed_rho if prescribed else None}  # fmt: skip

    def solve(**override):
        o = {**base, **override}
        return step2.solve_posed(
            posed.rules,
            s1,
            o["weights"],
            step2_options(
                posed,
                c,
                o["rho"],
                margin=o["margin"],
                observer_disk=o["observer_disk"],
                fixed_L=o["fixed_L"],
                mismatch=o["mismatch"],
            ),
        )

    return step2_probes(solve, {**base, "fixed": fixed_L is not None, "prescribed": prescribed})  # fmt: skip


def _certify_fixed_gains(posed: Posed, s1: Step1Result, fixed_L, c,
                         first: Step2Result) -> Step2Result:  # fmt: skip
    """Fixed observer gains whose min-ρ point is not certified: solve again at a ρ above it.

    At the min-ρ optimum the vertex inequalities are active, and with ρ ~ 10⁶ the solver's
    round-off can leave a clique Gram slightly indefinite. A feasibility problem at
    ``(1 + observer_polish)·ρ`` (or 10% above) is solved to an interior point, whose
    certificate has slack.
    """
    rho = (1.0 + (posed.params.observer_polish or 0.1)) * first.rho
    cert = first.summary["certificate"]
    logger.info(f"[design]   min-ρ point (ρ = {first.rho:.4g}) not certified (min Gram λ "
        f"{cert['min_lambda']:.2e}); feasibility at ρ = {rho:.4g} ...")  # fmt: skip
    r = step2.solve_posed(posed.rules, s1, posed.weights,
                          step2_options(posed, c, rho, fixed_L=fixed_L),
                          start={k: v for k, v in first.decisions.items() if k != "rho"})  # fmt: skip
    r.summary["rho_min_uncertified"] = first.rho
    return r


def polish(posed: Posed, s1: Step1Result, s2: Step2Result) -> Step2Result:
    """Step II again at ρ slightly above the minimum: the observer gains on the face of min-ρ
    points, picked by ``observer_objective``.

    ``"none"`` keeps the min-ρ point with an observer disk; without one, ``"none"`` and
    ``"least_norm"`` take the smallest gains (the least-norm point's L is unbounded there:
    P̄₃ → εI).

    Parameters
    ----------
    posed : Posed
    s1 : Step1Result
    s2 : Step2Result
        The min-ρ answer of :func:`search_step2`.

    Returns
    -------
    Step2Result
        The polished answer, or ``s2`` when no polish is asked for or it is not certified.
    """
    params = posed.params
    objective, disk = params.observer_objective, params.observer_disk is not None
    if params.observer_polish is None or (objective == "none" and disk):
        return s2
    selection = ("size" if objective == "none" or (objective == "least_norm" and not disk)
                 else objective)  # fmt: skip
    rho_fix = params.prescribed_rho or (1 + params.observer_polish) * s2.rho
    what = {"size": "the smallest observer gains",
            "h2": "the observer gains of the smallest H2 cost",
            "least_norm": "the least-norm point, whose observer gains are unique"}[selection]  # fmt: skip
    units = " in the normalised coordinates" if params.scaling == "auto" else ""
    logger.info(f"[design] Step II polish at ρ = {rho_fix:.4g}: {what} "
        f"(min-ρ gave max |L| = {np.abs(s2.L).max():.3g}{units}) ...")  # fmt: skip
    p0 = float(np.linalg.eigvalsh(s2.P3).min())  # the min-ρ point satisfies P̄₃ ⪰ p₀I
    # a scale found by the solver is on the face too: it stays free where it was
    c = FREE_SCALE if selection == "least_norm" and s2.summary.get("c_decision") else s2.c
    polished = step2.solve_posed(
        posed.rules,
        s1,
        posed.weights,
        step2_options(
            posed,
            c,
            rho_fix,
            p3_floor=0.999 * p0 if selection == "size" else 0.0,
            observer_disk=params.observer_disk,
            selection=selection,
        ),
    )
    if not polished.feasible:
        logger.info(f"[design]   polish not certified ({polished.summary['solver_status']}); "
            "keeping the min-ρ gains")  # fmt: skip
        return s2
    polished.summary["rho_min"] = s2.rho
    # design.json keeps how the minimum was found (e.g. DSDP's stall finished by Clarabel)
    polished.summary["min_rho_solve"] = {k: s2.summary[k] for k in (
        "solver_status", "fallback_from", "solve_seconds", "c") if k in s2.summary}  # fmt: skip
    logger.info(f"[design]   max |L| = {np.abs(polished.L).max():.3g}{units} "
        f"({polished.summary['solve_seconds']:.1f} s)")  # fmt: skip
    return polished
