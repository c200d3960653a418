"""The two-step robust H∞ observer-based fault-tolerant tracking design (Theorem 3).

:func:`design` runs the procedure with progress lines, each stage in a module of its own:

1. :func:`~toolbox.synthesis.resolve.resolve_design`: the parameters and the plant resolved
   once (time scale, fault leak, noise weights, gain scheduling), the fault modes (6)-(7),
   the PBH test of every vertex model (8), the certificate's weights and the scaling;
2. :func:`~toolbox.synthesis.step1_design.design_step1`: Step I (31)-(32);
3. :func:`~toolbox.synthesis.step2_design.search_step2`: Step II (33)-(35) over the scales c,
   with fixed Kalman gains when asked, and its polish;
4. :mod:`~toolbox.synthesis.refinement`: the recertification and the alternation;
5. :mod:`~toolbox.synthesis.certification`: the sampled check of (25)/(30), the lower bound
   of ρ, the noise floor and the set of validity.

It returns a :class:`~toolbox.synthesis.record.Design`, which stores itself
(:meth:`~toolbox.synthesis.record.Design.save`, ``docs/design-json.md``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from toolbox.arguments import checked
from toolbox.errors import (
    SolverFailureError,
    SolverProcessError,
    UnverifiedDesignError,
    refuse_while_reimported,
)
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.progress import progress_to
from toolbox.sos.interrupt import heartbeat
from toolbox.synthesis.certification import (
    bound_record,
    loop_bounds,
    noise_floor_record,
    validity_record,
    verify_design,
)
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.record import Design
from toolbox.synthesis.refinement import alternated, recertified, whole_certificate
from toolbox.synthesis.resolve import (
    ResolvedDesign,
    condition_counts,
    resolve_design,
    resolve_gain_scheduling,
)
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step1_design import design_step1
from toolbox.synthesis.step2 import Step2Result
from toolbox.synthesis.step2_design import kalman_phases, polish, search_step2

logger = logging.getLogger(__name__)

__all__ = ["design"]


@checked(
    "toolbox.design",
    fm="build it from the plant with toolbox.fuzzy_model(plant)",
    params="toolbox.DesignParameters(...), or load_config(path).parameters",
    log="print, or lambda line: None",
)
def design(
    fm: FuzzyModel,
    params: DesignParameters | None = None,
    log: Callable[[str], None] | None = print,
) -> Design:
    """Run the two-step design of Theorem 3 and verify it.

    The stages are those of the module docstring.

    Parameters
    ----------
    fm : FuzzyModel
        Polynomial fuzzy model (2) of the plant.
    params : DesignParameters, optional
        Defaults: the paper's values for the AGV.
    log : callable or None
        Receives each progress line (:mod:`toolbox.progress`); None keeps the design quiet.

    Returns
    -------
    Design

    Raises
    ------
    SynthesisError
        Marginal fault modes without a remedy, an augmented vertex model that is
        not stabilisable/detectable, or a bad scheduling box.
    InfeasibleDesignError
        Step I or Step II has no solution (with the smallest feasible ρ when
        a prescribed ρ fails and the minimum could be computed).
    SolverFailureError
        The solver stopped without an answer.
    UnverifiedDesignError
        A certificate or the sampled check fails.

    Notes
    -----
    A solve that runs longer than :data:`~toolbox.sos.interrupt.HEARTBEAT_SECONDS` logs a
    line every so often: the time elapsed and, for Clarabel in a child process, its
    iteration, objective and gap (:func:`toolbox.sos.interrupt.heartbeat`).
    """
    refuse_while_reimported("toolbox.design")
    params = params or DesignParameters()
    with progress_to(log), heartbeat(lambda line: logger.info(f"[design]   {line}")):
        try:
            return _design(fm, params)
        except SolverProcessError as exc:  # most often out of memory: say how to make it smaller
            raise SolverFailureError(f"{exc}. {_problem_size(fm, params)}") from exc


def _problem_size(fm: FuzzyModel, params: DesignParameters) -> str:
    """How many vertex conditions the design's programs hold, and how to have fewer."""
    params, _record = resolve_gain_scheduling(fm, params)
    corners, count = condition_counts(fm, params)
    mine = count[params.gain_scheduling]
    text = (
        f"The design has {fm.n_rules} rules × {corners} scheduling corner(s) and gains "
        f"'{params.gain_scheduling}': {mine} vertex conditions in Step II. Fewer: "
    )
    ways = []
    if mine > count["common"]:
        ways.append(f"gains = 'common' ({count['common']})")
    if fm.mode == "sector":
        other = "box" if fm.reduction == "simplex" else "simplex"
        ways.append(f"[model] reduction = '{other}' (`spfs model` gives its rule count)")
    ways.append("a smaller region or scheduling box, or fewer premise nonlinearities")
    return text + "; ".join(ways)


def _design(fm: FuzzyModel, params: DesignParameters) -> Design:
    """The body of :func:`design`: the stages in order, timed."""
    times: dict[str, float] = {}
    t_all = time.perf_counter()
    logger.info(
        f"[design] {fm.system.name}: {fm.n_rules} rules, gains '{params.gain_scheduling}', s = 2"
    )
    resolved = resolve_design(fm, params)
    diagnostics = dict(resolved.record)
    params = resolved.params
    t = time.perf_counter()
    s1, relaxed = design_step1(resolved)
    if relaxed is not None:  # the decay the design used, on record
        diagnostics["step1_decay_relaxed"] = relaxed
        params = replace(params, step1_decay=relaxed["used"])
    times["step1"] = time.perf_counter() - t
    s1, s2, fixed_L, lb, times["step2"], times["lower_bound"] = _step2(
        fm, resolved, s1, diagnostics
    )
    L_start, startup = None, None
    if fixed_L is not None and fixed_L.shape[0] > 1:
        L_start, startup = fixed_L[0], params.noise.startup_window
    t = time.perf_counter()
    check, poles = verify_design(fm, resolved, s1, s2, L_start, startup)
    diagnostics.update(poles)
    times["verification"] = time.perf_counter() - t
    diagnostics["lower_bound"] = bound_record(lb, s2.rho)
    if s2.rho < lb[0].value * (1 - 1e-6):  # a sound certificate never is: weights not PSD?
        raise UnverifiedDesignError(
            f"ρ = {s2.rho:.6g} is below the loop's own lower bound {lb[0].value:.6g}: the "
            "certificate contradicts itself (are the weights Q_T, Q_E, R positive semidefinite?)"
        )
    floor = diagnostics["noise_floor"] = noise_floor_record(fm, resolved, s1, s2)
    diagnostics["validity"] = validity_record(fm, resolved, s1, s2,
                                              0.0 if floor is None else floor["c0"])  # fmt: skip
    times["total"] = time.perf_counter() - t_all
    grid = resolved.scheduling
    scheduling = {"variables": list(grid.variables), "corners": grid.corners.tolist()}
    return Design(params, fm.system.hash(), fm, scheduling, diagnostics, s1, s2, check, times,
                  L_start, startup)  # fmt: skip


def _step2(fm: FuzzyModel, resolved: ResolvedDesign, s1: Step1Result, diagnostics: dict):
    """Step II, its polish, recertification and alternation, and the loop's lower bound.

    Returns ``(s1, s2, fixed_L, bounds, step2_seconds, bound_seconds)``, the answers in the
    plant's units. The bound
    depends on the gains alone, which the recertification keeps: it is computed while the
    recertification's solver runs (in its own process for a large problem).
    """
    posed, sim = resolved.posed, resolved.similarity
    params = resolved.params
    t = time.perf_counter()
    fixed_L = kalman_phases(fm, resolved)
    wL = fixed_L if sim is None else sim.observer_gains(fixed_L)
    s2 = whole_certificate(posed, s1, wL)
    whole = s2 is not None
    if not whole:
        s2 = search_step2(posed, s1, wL)
    if fixed_L is None:
        s2 = polish(posed, s1, s2)

    def physical(s1: Step1Result, s2: Step2Result):  # the gains and certificate in plant units
        if sim is None:
            return s1, s2
        s1, s2 = sim.physical_step1(s1), sim.physical_step2(s2)
        if fixed_L is not None and s2.feasible:  # fixed gains are data: the given ones exactly
            s2.L = fixed_L[-1] if fixed_L.ndim == 4 else fixed_L
        return s1, s2

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="spfs-bound")
    try:
        # with an alternation the gains, hence the bound, are known only after it
        bound = (None if params.alternations else
                 pool.submit(_timed, loop_bounds, fm, resolved, *physical(s1, s2)))  # fmt: skip
        if params.recertify and not whole:
            s2 = recertified(posed, s1, s2, wL)
        if params.alternations:
            s1, s2, wL, record = alternated(posed, s1, s2, wL)
            if record is not None:
                diagnostics["alternation"] = record
            if fixed_L is not None:  # the observer gains the alternation ended with
                fixed_L = wL if sim is None else sim.physical_observer_gains(wL)
        s1, s2 = physical(s1, s2)
        step2_seconds = time.perf_counter() - t
        if bound is None:  # the loop the alternation ended with (new gains: a new loop)
            lb, seconds = _timed(loop_bounds, fm, resolved, s1, s2)
        else:
            lb, seconds = bound.result()  # its own time, beside the recertification
    finally:  # a Ctrl-C does not wait for the bound
        pool.shutdown(wait=False, cancel_futures=True)
    return s1, s2, fixed_L, lb, step2_seconds, seconds


def _timed(fn, *args):
    """``(fn(*args), seconds)``."""
    t = time.perf_counter()
    return fn(*args), time.perf_counter() - t
