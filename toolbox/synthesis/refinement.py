"""After Step II, a smaller certified ρ for the same plant: the recertification of the designed
loop with P̄ whole (``recertify``) and the alternation of gains and P̄ (``alternations``).

Both keep the first certificate when they do not improve on it, and neither runs for a
prescribed ρ (that ρ is what was asked for) or a free K₂ (which Step II chooses with K₁).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from toolbox.errors import SolverFailureError
from toolbox.synthesis import step2
from toolbox.synthesis.alternation import alternate
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step2 import Step2Result, recertify_start
from toolbox.synthesis.step2_design import step2_options

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from toolbox.synthesis.resolve import Posed

__all__ = ["alternated", "recertified", "whole_certificate"]

#: ``certificates.step2.summary`` key of a whole-P̄ certificate solved in place of Step II's.
WHOLE_FIRST = "whole_first"


def recertified(posed: Posed, s1: Step1Result, s2: Step2Result,
                fixed_L=None) -> Step2Result:  # fmt: skip
    """The loop Step II designed, certified again with P̄ whole on [x̄_r; x̄; e], its gains fixed.

    Γ is affine in P̄ once K₁, K₂ and L are fixed, so the smallest ρ of that loop under a
    common quadratic V is one more LMI solve; the smaller certified ρ is kept.

    Parameters
    ----------
    posed : Posed
    s1 : Step1Result
    s2 : Step2Result
        Step II's answer (after the polish).
    fixed_L : ndarray, optional
        Fixed observer gains per phase; else Step II's L.

    Returns
    -------
    Step2Result
        The recertified answer (with ``recertified_from``: the first certificate), or ``s2``.
    """
    params = posed.params
    if params.prescribed_rho is not None or not s2.feasible:
        return s2  # a prescribed ρ is what was asked for
    if params.feedforward_mode == "free":
        logger.info("[design] recertify: not with a free K₂, which Step II would choose again")
        return s2
    gains = s2.L if fixed_L is None else fixed_L
    logger.info(f"[design] recertify: the loop of these gains with P̄ whole on [x̄_r; x̄; e] "
        f"(ρ = {s2.rho:.4g} with P̄ {params.lyapunov_structure}) ...")  # fmt: skip

    def solve(start):
        return step2.solve_posed(
            posed.rules,
            s1,
            posed.weights,
            step2_options(posed, 1.0, None, fixed_L=gains, lyapunov_structure="full"),
            start,
        )

    try:
        again = solve(recertify_start(s1, s2))
        if params.backend_step2 == "dsdp" and (not again.feasible or again.rho >= s2.rho):
            # Step II's point lies on the boundary of the LMIs; on the AGV's default design
            # (ρ minimised) DSDP made no progress from it, and from d = 0 it certified 7× less
            logger.info(f"[design]   no progress from Step II's point ({again.summary['solver_status']});"
                " once more from d = 0 ...")  # fmt: skip
            again = solve(None)
    except SolverFailureError as err:  # the first certificate stands: nothing is lost
        logger.info(f"[design]   solver failure ({err}); keeping the first certificate")
        return s2
    state = f"ρ = {again.rho:.4g}" if again.feasible else "not certified"
    logger.info(f"[design]   {state} ({again.summary['solve_seconds']:.1f} s, "
        f"{again.summary['solver_status']})")  # fmt: skip
    if "clarabel_check" in again.summary:
        logger.info(
            "[design]   an unfinished DSDP minimum of a large problem: Clarabel's check skipped"
        )
    if not again.feasible or again.rho >= s2.rho:
        logger.info("[design]   keeping the first certificate")
        return s2
    again.L = s2.L  # the designed gains, exactly
    # the first certificate whole: what Step II found (ρ_min, the polish, c) stays on record
    again.summary["recertified_from"] = {**s2.summary, "rho": s2.rho,
                                         "lyapunov_structure": params.lyapunov_structure}  # fmt: skip
    return again


def whole_certificate(posed: Posed, s1: Step1Result, fixed_L) -> Step2Result | None:
    """Every gain fixed: the smallest ρ of the loop with P̄ whole, solved in place of Step II.

    With K₁ from Step I, K₂ not a decision and the observer gains fixed (Kalman), Step II
    decides only P̄ and ρ; P̄ whole on [x̄_r; x̄; e] contains every P̄ of Step II's structure,
    so its minimum is at most Step II's, and Step II's solve would only be a start the
    recertification does not need (on the AGV's default design with ρ minimised, DSDP made no
    progress from that start and certified 7× less from d = 0). None when the design is not
    of that kind (free gains, a prescribed ρ, no ``recertify``, an alternation), or when this
    solve certifies nothing: Step II then runs as always.

    Parameters
    ----------
    posed : Posed
    s1 : Step1Result
    fixed_L : ndarray or None
        The fixed observer gains per phase, in ``posed``'s coordinates.

    Returns
    -------
    Step2Result or None
    """
    params = posed.params
    if (fixed_L is None or params.feedforward_mode == "free" or params.prescribed_rho is not None
            or not params.recertify or params.alternations):  # fmt: skip
        return None
    logger.info(f"[design] Step II with every gain fixed: P̄ whole on [x̄_r; x̄; e] (it contains P̄ "
        f"{params.lyapunov_structure}), ρ minimised ...")  # fmt: skip
    try:
        r = step2.solve_posed(
            posed.rules,
            s1,
            posed.weights,
            step2_options(posed, 1.0, None, fixed_L=fixed_L, lyapunov_structure="full"),
        )
    except SolverFailureError as err:
        logger.info(f"[design]   solver failure ({err}); Step II as posed instead")
        return None
    state = f"ρ_min = {r.rho:.4g}" if r.feasible else "not certified"
    logger.info(
        f"[design]   {state} ({r.summary['solve_seconds']:.1f} s, {r.summary['solver_status']})"
    )
    if not r.feasible:
        logger.info("[design]   Step II as posed instead")
        return None
    r.summary[WHOLE_FIRST] = {"lyapunov_structure": params.lyapunov_structure}
    return r


def alternated(posed: Posed, s1: Step1Result, s2: Step2Result, fixed_L=None
               ) -> tuple[Step1Result, Step2Result, np.ndarray | None, dict | None]:  # fmt: skip
    """The gains and P̄ in turn (``alternations``, :func:`toolbox.synthesis.alternation.alternate`).

    Parameters
    ----------
    posed : Posed
    s1 : Step1Result
    s2 : Step2Result
    fixed_L : ndarray, optional
        Fixed observer gains per phase.

    Returns
    -------
    (Step1Result, Step2Result, ndarray or None, dict or None)
        The answers it ends with, the fixed observer gains it ends with (``fixed_L`` itself
        unless ``alternate = "K1+L"`` changed them), and ``diagnostics.alternation`` (None when
        it did not run).
    """
    params = posed.params
    if params.prescribed_rho is not None or not s2.feasible:
        return s1, s2, fixed_L, None  # a prescribed ρ is what was asked for
    if params.feedforward_mode == "free":
        logger.info("[design] alternation: not with a free K₂, which Step II chooses with K₁")
        return s1, s2, fixed_L, None
    what = "K₁ and L" if params.alternate == "K1+L" else "K₁"
    logger.info(f"[design] alternation: {what} for the fixed P̄, then P̄ for them, at most "
        f"{params.alternations} rounds (ρ = {s2.rho:.4g}) ...")  # fmt: skip
    gains = s2.L if fixed_L is None else fixed_L
    n1, n2, record = alternate(posed.rules, s1, s2, posed.weights, gains, params.gain_scheduling,
                               params.margin, params.alternations, params.backend_step2,
                               posed.mismatch, free_L=params.alternate == "K1+L")  # fmt: skip
    logger.info(f"[design]   {record.stopped}: ρ {record.rho[0]:.4g} → {n2.rho:.4g}")
    ended = fixed_L if fixed_L is None or n1 is s1 else record.observer_gains
    return n1, n2, ended, {"gains": params.alternate, **record.to_dict()}
