"""The two-step robust H∞ observer-based fault-tolerant tracking design (Theorem 3).

:func:`design` runs the whole procedure with progress lines: diagnostics of
the fault modes and of every vertex model, Step I (31)–(32), Step II (33)–(35)
over the free scale c, the sampled check of the blended inequality (25)/(30),
and returns a :class:`~toolbox.synthesis.record.Design`, which stores itself
(:meth:`~toolbox.synthesis.record.Design.save`, schema ``spfs.design`` v1,
``docs/design-json.md``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from toolbox.arguments import checked
from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.structure import (
    blocking_failures,
    structural_checks,
    summarize,
)
from toolbox.augmented.vertices import (
    AugmentedRules,
    augmented_rules,
    corner_states,
    scheduling_corners,
    scheduling_variables,
    vertex_conditions,
)
from toolbox.errors import (
    InfeasibleDesignError,
    SolverFailureError,
    SolverProcessError,
    SynthesisError,
    UnverifiedDesignError,
    refuse_while_reimported,
)
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.fuzzy.lipschitz import lipschitz_constants
from toolbox.sos.interrupt import heartbeat
from toolbox.synthesis.alternation import alternate
from toolbox.synthesis.certificate import (
    declared_noise,
    design_weights,
    split_bounds,
)
from toolbox.synthesis.compensation import compensated_gains, matched_input_map, tracked_rules
from toolbox.synthesis.conditions import (
    Weights,
    command_map,
    lyapunov_matrix,
    reference_subspace,
)
from toolbox.synthesis.diagnosis import decay_note, probe_summary, step1_probes, step2_probes
from toolbox.synthesis.floor import StructuralFloor, structural_floor
from toolbox.synthesis.kalman import kalman_gains
from toolbox.synthesis.lower_bound import LowerBound, grid_states, lower_bound
from toolbox.synthesis.mismatch import JacobianBox, jacobian_box, varying_inputs
from toolbox.synthesis.parameters import (
    FREE_SCALE,
    PLANT_TIME_DEFAULTS,
    DesignParameters,
)
from toolbox.synthesis.record import Design
from toolbox.synthesis.resolve import (
    _condition_counts,
    fault_memory,
    fault_mode_diagnostics,
    resolve_gain_scheduling,
    resolve_parameters,
)
from toolbox.synthesis.scaling import plant_similarity
from toolbox.synthesis.step1 import Step1Result, solve_step1
from toolbox.synthesis.step2 import (
    Step2Options,
    Step2Result,
    recertify_start,
    scale_text,
    solve_posed,
)
from toolbox.synthesis.validity import InputBound, region_validity
from toolbox.synthesis.verification import SampledCheck, observer_pole_report, sampled_check

__all__ = ["design"]

#: A plant-derived Step-I decay that leaves Step I infeasible is tried at these fractions
#: (:func:`_smaller_decay`); a decay the user gave is kept.
DECAY_FALLBACK = (0.1, 0.0)


@dataclass
class _Setup:
    """What the prechecks find and every later stage uses."""

    variables: tuple[str, ...]
    box: dict  # scheduling box: the design's bounds, else the region's
    corners: np.ndarray
    points: np.ndarray
    rules: AugmentedRules
    compensation: np.ndarray | None
    kappa: float
    weights: Weights
    diagnostics: dict
    mismatch: JacobianBox | None  # None: plant and observer share memberships


@checked("toolbox.design", fm="build it from the plant with toolbox.fuzzy_model(plant)",
         params="toolbox.DesignParameters(...), or load_config(path).parameters",
         log="print, or lambda line: None")
def design(fm: FuzzyModel, params: DesignParameters | None = None,
           log: Callable[[str], None] = print) -> Design:
    """Run the two-step design of Theorem 3 and verify it.

    The stages, each a function below: :func:`_prechecks` (fault modes (6)-(7),
    PBH of every vertex model, matched compensation, κ), :func:`_step1` (31)-(32),
    :func:`_observer_gains` (Kalman gains, when asked), :func:`_step2_search`
    (33)-(35) over the scales c, and :func:`_verify` (the sampled check of (30)).

    Parameters
    ----------
    fm : FuzzyModel
        Polynomial fuzzy model (2) of the plant.
    params : DesignParameters, optional
        Defaults: the paper's values for the AGV.
    log : callable
        Receives one progress line per step.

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
    with heartbeat(lambda line: log(f"[design]   {line}")):
        try:
            return _design(fm, params, log)
        except SolverProcessError as exc:  # most often out of memory: say how to make it smaller
            raise SolverFailureError(f"{exc}. {_problem_size(fm, params)}") from exc


def _problem_size(fm: FuzzyModel, params: DesignParameters) -> str:
    """How many vertex conditions the design's programs hold, and how to have fewer."""
    params, _record = resolve_gain_scheduling(fm, params, log=lambda *_: None)
    corners, count = _condition_counts(fm, params)
    mine = count[params.gain_scheduling]
    text = (f"The design has {fm.n_rules} rules × {corners} scheduling corner(s) and gains "
            f"'{params.gain_scheduling}': {mine} vertex conditions in Step II. Fewer: ")
    ways = []
    if mine > count["common"]:
        ways.append(f"gains = 'common' ({count['common']})")
    if fm.mode == "sector":
        other = "box" if fm.reduction == "simplex" else "simplex"
        ways.append(f"[model] reduction = '{other}' (`spfs model` gives its rule count)")
    ways.append("a smaller region or scheduling box, or fewer premise nonlinearities")
    return text + "; ".join(ways)


def _design(fm: FuzzyModel, params: DesignParameters, log) -> Design:
    """The body of :func:`design`."""
    times: dict[str, float] = {}
    t_all = time.perf_counter()
    log(f"[design] {fm.system.name}: {fm.n_rules} rules, gains '{params.gain_scheduling}', s = 2")
    resolved = resolve_parameters(fm, params, log)
    params = resolved.params
    setup = _prechecks(fm, params, log)
    setup.diagnostics.update(requested=resolved.requested, **resolved.record)
    sim, work, wparams = _normalised(fm, setup, params, log)
    t = time.perf_counter()
    s1 = _step1(work, wparams, log)
    if "step1_decay_relaxed" in setup.diagnostics:  # the decay the design used, on record
        params = replace(params, step1_decay=setup.diagnostics["step1_decay_relaxed"]["used"])
    times["step1"] = time.perf_counter() - t
    t = time.perf_counter()
    fixed_L = _observer_gains(fm, setup, params, log)
    wL = fixed_L if sim is None else sim.observer_gains(fixed_L)
    s2 = _step2_search(work.rules, s1, work.weights, wparams, log, wL, work.mismatch)
    if fixed_L is None:
        s2 = _polish(work, s1, s2, wparams, log)

    def physical(s1, s2):  # the gains and the certificate in the plant's units
        if sim is None:
            return s1, s2
        s1, s2 = sim.physical_step1(s1), sim.physical_step2(s2)
        if fixed_L is not None and s2.feasible:  # fixed gains are data: the given ones exactly
            s2.L = fixed_L[-1] if fixed_L.ndim == 4 else fixed_L
        return s1, s2

    # the bound depends on the gains alone, which the recertification keeps: it is computed
    # while the recertification's solver runs (in its own process for a large problem)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="spfs-bound")
    try:
        # with an alternation the gains, hence the bound, are known only after it
        bound = (None if params.alternations else
                 pool.submit(_timed, _lower_bound, fm, setup, *physical(s1, s2), params))  # fmt: skip
        if params.recertify:
            s2 = _recertify(work, s1, s2, wparams, log, wL)
        if params.alternations:
            s1, s2, wL = _alternate(work, s1, s2, wparams, log, wL)
            if fixed_L is not None:  # the observer gains the alternation ended with
                fixed_L = wL if sim is None else sim.physical_observer_gains(wL)
        s1, s2 = physical(s1, s2)
        times["step2"] = time.perf_counter() - t
        if bound is None:  # the loop the alternation ended with (new gains: a new loop)
            lb, times["lower_bound"] = _timed(_lower_bound, fm, setup, s1, s2, params)
        else:
            lb, times["lower_bound"] = bound.result()  # its own time, beside the recertification
    finally:  # a Ctrl-C does not wait for the bound
        pool.shutdown(wait=False, cancel_futures=True)
    L_start, startup = None, None
    if fixed_L is not None and fixed_L.shape[0] > 1:
        L_start, startup = fixed_L[0], params.noise.startup_window
    t = time.perf_counter()
    check = _verify(fm, setup, s1, s2, params, L_start, startup, log)
    times["verification"] = time.perf_counter() - t
    setup.diagnostics["lower_bound"] = _bound_record(lb, s2.rho, log)
    if s2.rho < lb[0].value * (1 - 1e-6):  # a sound certificate never is: weights not PSD?
        raise UnverifiedDesignError(
            f"ρ = {s2.rho:.6g} is below the loop's own lower bound {lb[0].value:.6g}: the "
            "certificate contradicts itself (are the weights Q_T, Q_E, R positive semidefinite?)")
    setup.diagnostics["noise_floor"] = _noise_floor_record(fm, setup, s1, s2, log)
    setup.diagnostics["validity"] = _validity(fm, setup, s1, s2, log)
    times["total"] = time.perf_counter() - t_all
    scheduling = {"variables": list(setup.variables), "corners": setup.corners.tolist()}
    return Design(params, fm.system.hash(), fm, scheduling, setup.diagnostics, s1, s2, check,
                  times, L_start, startup)  # fmt: skip


def _prechecks(fm: FuzzyModel, params: DesignParameters, log) -> _Setup:
    """Fault modes, PBH of every vertex model (rule × scheduling corner), compensation, κ."""
    sysm = fm.system
    faults = params.leaky_faults
    diag = {
        "fault_modes": fault_mode_diagnostics(params.faults, params.leaks, params.fault_treatment),
        "fault_treatment": params.fault_treatment,
    }
    for (k, v), lk in zip(diag["fault_modes"].items(), params.leaks, strict=True):
        memory = fault_memory(v)
        log(
            f"[design] {k} fault model: Σ = {v['sum']:.3f}, slowest mode {v['slowest_mode']:+.3f}"
            f" → {v['slowest_mode_with_leak']:+.3f} with leak {lk:g}"
            + ("" if memory is None else f": it forgets a constant {k} fault with time constant "
               f"{memory:.3g}, so slower {k} faults are not estimated")
        )
    variables = scheduling_variables(fm)
    box, extra = split_bounds(fm, params, variables)
    corners = scheduling_corners(variables, box)
    points = corner_states(fm, variables, corners)
    vertex_checks = [c for x in points for c in structural_checks(fm, faults, point=x)]
    checks = summarize(vertex_checks)
    diag["pbh"] = checks
    needed = blocking_failures(vertex_checks, params.matched)
    if needed:
        raise SynthesisError(
            f"{'the plant (A, B) and the augmented (Ā, C̄)' if params.matched else 'the augmented system (8)'}"
            " fail the PBH test at some vertex: " + "; ".join(needed[:3])
        )
    log(
        f"[design] PBH: all {checks['rules']} vertex models (rules × corners) "
        + (
            "stabilisable on x and detectable on x̄ (matched compensation)"
            if params.matched
            else "stabilisable and detectable"
        )
    )
    rules = augmented_rules(fm, faults, points)
    compensation = None
    if params.matched:
        compensation = matched_input_map(rules, sysm.n_actuator_faults)
        diag["compensation"] = {"Pi": compensation.tolist()}
        shown = (np.round(compensation, 12) + 0.0).tolist()  # + 0.0: no "-0.0" in the log
        log(f"[design] matched compensation: G_i = B_i Π at every vertex, Π = {shown}")
    L_poi = lipschitz_constants(sysm)["o"].upper
    kappa = sysm.jump_intensity * ((1 + L_poi) ** 2 - 1) / 2 + params.step1_decay
    log(
        f"[design] scheduling {list(variables)} on {box}: "
        f"{corners.shape[0]} corners; L_poi = {L_poi:g}, κ = {kappa:.4g}"
    )
    _corners, count = _condition_counts(fm, params)
    mine = count.get(params.gain_scheduling)  # None: 'auto' not resolved (design() resolves it)
    if mine is not None:
        log(f"[design] {mine} vertex conditions in Step II"
            + (f" (gains 'common' would need {count['common']}: the memory and time of a solve "
               "grow with them)" if mine > 4 * count["common"] else ""))  # fmt: skip
    weights = design_weights(fm, params, rules.n_aug, rules.n_fa, rules.n_fs)
    box = {**box, **extra}
    mismatch = _mismatch_box(fm, params, box, diag, log)
    return _Setup(variables, box, corners, points, rules, compensation, kappa, weights, diag,
                  mismatch)  # fmt: skip


def _normalised(fm: FuzzyModel, setup: _Setup, params: DesignParameters, log):
    """``(similarity, setup, parameters)`` of Steps I and II: normalised (``scaling = "auto"``,
    :mod:`toolbox.synthesis.scaling`) or the plant's own (``"none"``, similarity None)."""
    n, p = fm.system.n_states, fm.system.n_outputs
    if params.scaling == "none":
        setup.weights = declared_noise(setup.weights, params.noise_levels, n, p)
        return None, setup, params
    sysm = fm.system
    sim = plant_similarity(setup.rules, sysm.state_names, {**sysm.region.bounds, **setup.box},
                           sysm.n_actuator_faults, sysm.n_sensor_faults)  # fmt: skip
    # the certificate's weights, in the plant's units
    setup.weights = declared_noise(sim.per_unit(setup.weights), params.noise_levels, n, p)
    work = replace(
        setup, rules=sim.rules(setup.rules), weights=sim.weights(setup.weights),
        kappa=sim.rate(setup.kappa), mismatch=sim.mismatch(setup.mismatch),
        compensation=sim.compensation(setup.compensation),
    )  # fmt: skip
    disk = params.observer_disk
    wparams = replace(params, step1_decay=sim.rate(params.step1_decay),
                      observer_disk=None if disk is None else tuple(sim.rate(v) for v in disk))  # fmt: skip
    setup.diagnostics["scaling"] = sim.to_dict(sysm.state_names, sysm.input_names)
    scales = ", ".join(f"{k} {v:.3g}" for k, v in setup.diagnostics["scaling"]["states"].items())
    inputs = ", ".join(f"{k} {v:.3g}" for k, v in setup.diagnostics["scaling"]["inputs"].items())
    log(f"[design] scaling: states {scales}; inputs {inputs}; outputs "
        f"{', '.join(f'{v:.3g}' for v in sim.y)}; time unit {sim.tau:.3g}")  # fmt: skip
    return sim, work, wparams


def _mismatch_box(fm, params: DesignParameters, box: dict, diag: dict, log):
    """The Jacobian box of the plant–observer mismatch (:mod:`toolbox.synthesis.mismatch`)."""
    if params.memberships != "independent":
        diag["memberships"] = {"mode": "shared", "covers_running_loop": False}
        log("[design] memberships shared by plant and observer: the certificate does not cover "
            "the loop that runs, which schedules the observer on x̂")  # fmt: skip
        return None
    jb = jacobian_box(fm, box)
    diag["memberships"] = {"mode": "independent", "covers_running_loop": True, **jb.to_dict()}
    widths = ", ".join(f"∂{k}{i}/∂{fm.system.state_names[j]} ± {r:.3g}"
                       for k, i, j, r in jb.channels[:6])  # fmt: skip
    log(
        f"[design] plant at x, observer at x̂: Jacobian box of the {jb.source} model"
        + (" with g(x)u" if jb.inputs else "")
        + f", {len(jb.channels)} uncertain entries" + (f" ({widths})" if widths else "")
    )
    names = fm.system.input_names
    varying = [names[k] for k in varying_inputs(fm)]
    if jb.inputs:
        log("[design]   input mismatch (g(x) − g(x̂))u bounded by the declared input ranges "
            + ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]" for k, (lo, hi) in jb.inputs.items())
            + ": the certificate holds while the command stays in them")  # fmt: skip
    elif varying:
        missing = [k for k in varying if k not in fm.system.input_bounds]
        log(f"[design]   input mismatch (g(x) − g(x̂))u of {varying} through the full range of g "
            f"times |u|; declaring input_bounds for {missing} in the model bounds it by the "
            "slope of g instead")  # fmt: skip
    return jb


def _step1(setup: _Setup, params: DesignParameters, log) -> Step1Result:
    """Step I (31)-(32): P̄₂ and K₁ (on the tracked block under matched compensation)."""
    log("[design] Step I (31)-(32) ...")
    rules = setup.rules
    base = {
        "kappa": setup.kappa, "margin": params.margin,
        "performance": _step1_performance(setup.weights, params) if params.step1_performance
        else None, "memberships": params.memberships,
    }  # fmt: skip

    def solve(**override):
        opts = {**base, **override}
        return solve_step1(
            tracked_rules(rules) if params.matched else rules, opts["kappa"],
            params.gain_scheduling, opts["margin"], params.backend_step1,
            performance=opts["performance"], memberships=opts["memberships"],
        )  # fmt: skip

    try:
        s1 = solve()
    except (InfeasibleDesignError, SolverFailureError) as exc:
        s1 = _smaller_decay(setup, params, solve, log) if isinstance(exc, InfeasibleDesignError) else None
        if s1 is not None:
            return _step1_done(setup, s1, log)
        log(f"[design] Step I failed ({type(exc).__name__}); probing which setting is the cause:")
        probes = step1_probes(solve, {**base, "decay": params.step1_decay,
                                      "rho": params.prescribed_rho}, log)  # fmt: skip
        if isinstance(exc, SolverFailureError) and not any(p.feasible for p in probes):
            raise SolverFailureError(f"{exc}{probe_summary(probes)}") from exc
        raise InfeasibleDesignError(
            "Step I has no solution: no common P̄₂ and gains make every vertex model of the "
            "augmented system decay at the requested rate with these weights."
            + _decay_cause(setup, params) + probe_summary(probes),
            step="I",
        ) from exc
    return _step1_done(setup, s1, log)


def _step1_done(setup: _Setup, s1: Step1Result, log) -> Step1Result:
    """Step I's gains with the matched compensation, logged."""
    if setup.compensation is not None:
        s1.K1 = compensated_gains(s1.K1, setup.compensation, setup.rules.n_aug)
    log(
        f"[design] Step I: {s1.summary['status']}, {s1.summary['solve_seconds']:.1f} s, worst "
        f"vertex eigenvalue {s1.worst_vertex_eigenvalue:.2e}, max |K1| {np.abs(s1.K1).max():.3g}"
    )
    return s1


def _smaller_decay(setup: _Setup, params: DesignParameters, solve, log) -> Step1Result | None:
    """Step I again at :data:`DECAY_FALLBACK` times a plant-derived decay σ that left it infeasible.

    σ = 0.03/τ is a default, not a requirement: a ball and beam a new user wrote had no Step I
    at it and verified at σ/10 (ρ/bound 1.01). A decay the user gave is kept (the probes then
    name it). The factor used goes to ``diagnostics.step1_decay_relaxed``, and :func:`_design`
    records the decay used in the design's parameters.
    """
    from_plant = setup.diagnostics.get("time_unit", {}).get("time_scale", {}).get("from_plant", {})
    decay = params.step1_decay
    if "step1_decay" not in from_plant or decay <= 0:
        return None
    for factor in DECAY_FALLBACK:
        log(f"[design] Step I has no solution at the plant-derived decay σ = "
            f"{from_plant['step1_decay']:.4g}; trying {factor:g}·σ ...")  # fmt: skip
        try:
            s1 = solve(kappa=setup.kappa - (1.0 - factor) * decay)
        except (InfeasibleDesignError, SolverFailureError):
            continue
        setup.diagnostics["step1_decay_relaxed"] = {
            "factor": factor, "plant_derived": from_plant["step1_decay"],
            "used": factor * from_plant["step1_decay"]}  # fmt: skip
        return s1
    return None


def _decay_cause(setup: _Setup, params: DesignParameters) -> str:
    """:func:`~toolbox.synthesis.diagnosis.decay_note` for a given (not plant-derived) decay;
    under scaling the normalised decay is σ·τ."""
    scaling = setup.diagnostics.get("scaling")
    from_plant = setup.diagnostics.get("time_unit", {}).get("time_scale", {}).get("from_plant", {})
    if scaling is None or "step1_decay" in from_plant:
        return ""
    unit = setup.diagnostics.get("time_unit", {}).get("unit", "s")
    return decay_note(params.step1_decay, scaling["time_unit"], PLANT_TIME_DEFAULTS["step1_decay"],
                      unit)  # fmt: skip


def _observer_gains(fm: FuzzyModel, setup: _Setup, params: DesignParameters, log):
    """Fixed observer gains per phase (Kalman), or None when Step II chooses L (the paper's)."""
    if params.observer != "kalman":
        return None
    return _kalman_phases(fm, params.leaky_faults, params, setup.rules, setup.corners,
                          setup.points, log)  # fmt: skip


def _polish(setup: _Setup, s1: Step1Result, s2: Step2Result, params: DesignParameters,
            log) -> Step2Result:  # fmt: skip
    """Step II again at ρ slightly above the minimum: the observer gains on the face of min-ρ
    points, picked by ``observer_objective`` (:func:`toolbox.synthesis.step2.solve_step2`,
    ``selection``). ``"none"`` keeps the min-ρ point with an observer disk; without one,
    ``"none"`` and ``"least_norm"`` take the smallest gains."""
    objective, disk = params.observer_objective, params.observer_disk is not None
    if params.observer_polish is None or (objective == "none" and disk):
        return s2
    # without a disk the least-norm point's L is unbounded (P̄₃ → εI): the smallest gains
    selection = "size" if objective == "none" or (objective == "least_norm" and not disk) else objective
    rho_fix = params.prescribed_rho or (1 + params.observer_polish) * s2.rho
    what = {"size": "the smallest observer gains",
            "h2": "the observer gains of the smallest H2 cost",
            "least_norm": "the least-norm point, whose observer gains are unique"}[selection]  # fmt: skip
    units = " in the normalised coordinates" if params.scaling == "auto" else ""
    log(
        f"[design] Step II polish at ρ = {rho_fix:.4g}: {what} "
        f"(min-ρ gave max |L| = {np.abs(s2.L).max():.3g}{units}) ..."
    )
    p0 = float(np.linalg.eigvalsh(s2.P3).min())  # the min-ρ point satisfies P̄₃ ⪰ p₀I
    # a scale found by the solver is on the face too: it stays free where it was
    c = FREE_SCALE if selection == "least_norm" and s2.summary.get("c_decision") else s2.c
    polished = solve_posed(setup.rules, s1, setup.weights, step2_options(
        params, c, rho_fix, p3_floor=0.999 * p0 if selection == "size" else 0.0,
        observer_disk=params.observer_disk, mismatch=setup.mismatch, selection=selection))
    if not polished.feasible:
        log(f"[design]   polish not certified ({polished.summary['solver_status']}); "
            "keeping the min-ρ gains")  # fmt: skip
        return s2
    polished.summary["rho_min"] = s2.rho
    # design.json keeps how the minimum was found (e.g. DSDP's stall finished by Clarabel)
    polished.summary["min_rho_solve"] = {k: s2.summary[k] for k in (
        "solver_status", "fallback_from", "solve_seconds", "c") if k in s2.summary}  # fmt: skip
    log(f"[design]   max |L| = {np.abs(polished.L).max():.3g}{units} "
        f"({polished.summary['solve_seconds']:.1f} s)")  # fmt: skip
    return polished


def _recertify(setup: _Setup, s1: Step1Result, s2: Step2Result, params: DesignParameters, log,
               fixed_L=None) -> Step2Result:  # fmt: skip
    """The loop Step II designed, certified again with P̄ whole (``recertify``; its gains fixed).

    Γ is affine in P̄ on [x̄_r; x̄; e] once K₁, K₂ and L are fixed, so the smallest ρ of that
    loop under a common quadratic V is one more LMI solve; the smaller certified ρ is kept.
    """
    if params.prescribed_rho is not None or not s2.feasible:
        return s2  # a prescribed ρ is what was asked for
    if params.feedforward_mode == "free":
        log("[design] recertify: not with a free K₂, which Step II would choose again")
        return s2
    gains = s2.L if fixed_L is None else fixed_L
    log(f"[design] recertify: the loop of these gains with P̄ whole on [x̄_r; x̄; e] "
        f"(ρ = {s2.rho:.4g} with P̄ {params.lyapunov_structure}) ...")  # fmt: skip
    def solve(start):
        return solve_posed(setup.rules, s1, setup.weights, step2_options(
            params, 1.0, None, fixed_L=gains, mismatch=setup.mismatch,
            lyapunov_structure="full"), start)

    try:
        again = solve(recertify_start(s1, s2))
        if params.backend_step2 == "dsdp" and (not again.feasible or again.rho >= s2.rho):
            # Step II's point lies on the boundary of the LMIs; on the AGV's default design
            # (ρ minimised) DSDP made no progress from it, and from d = 0 it certified 7× less
            log(f"[design]   no progress from Step II's point ({again.summary['solver_status']});"
                " once more from d = 0 ...")  # fmt: skip
            again = solve(None)
    except SolverFailureError as err:  # the first certificate stands: nothing is lost
        log(f"[design]   solver failure ({err}); keeping the first certificate")
        return s2
    state = f"ρ = {again.rho:.4g}" if again.feasible else "not certified"
    log(f"[design]   {state} ({again.summary['solve_seconds']:.1f} s, "
        f"{again.summary['solver_status']})")  # fmt: skip
    if "clarabel_check" in again.summary:
        log("[design]   an unfinished DSDP minimum of a large problem: Clarabel's check skipped")
    if not again.feasible or again.rho >= s2.rho:
        log("[design]   keeping the first certificate")
        return s2
    again.L = s2.L  # the designed gains, exactly
    # the first certificate whole: what Step II found (ρ_min, the polish, c) stays on record
    again.summary["recertified_from"] = {**s2.summary, "rho": s2.rho,
                                         "lyapunov_structure": params.lyapunov_structure}  # fmt: skip
    return again


def _alternate(setup: _Setup, s1: Step1Result, s2: Step2Result, params: DesignParameters, log,
               fixed_L=None) -> tuple[Step1Result, Step2Result, np.ndarray | None]:  # fmt: skip
    """The gains and P̄ in turn (``alternations``, :func:`toolbox.synthesis.alternation.alternate`);
    the fixed observer gains it ends with (``fixed_L`` itself unless ``alternate = "K1+L"``)."""
    if params.prescribed_rho is not None or not s2.feasible:
        return s1, s2, fixed_L  # a prescribed ρ is what was asked for
    if params.feedforward_mode == "free":
        log("[design] alternation: not with a free K₂, which Step II chooses with K₁")
        return s1, s2, fixed_L
    what = "K₁ and L" if params.alternate == "K1+L" else "K₁"
    log(f"[design] alternation: {what} for the fixed P̄, then P̄ for them, at most "
        f"{params.alternations} rounds (ρ = {s2.rho:.4g}) ...")  # fmt: skip
    gains = s2.L if fixed_L is None else fixed_L
    n1, n2, record = alternate(setup.rules, s1, s2, setup.weights, gains, params.gain_scheduling,
                               params.margin, params.alternations, params.backend_step2,
                               setup.mismatch, log, free_L=params.alternate == "K1+L")  # fmt: skip
    setup.diagnostics["alternation"] = {"gains": params.alternate, **record.to_dict()}
    log(f"[design]   {record.stopped}: ρ {record.rho[0]:.4g} → {n2.rho:.4g}")
    return n1, n2, fixed_L if fixed_L is None or n1 is s1 else record.observer_gains


def _verify(fm, setup: _Setup, s1, s2, params: DesignParameters, L_start, startup,
            log) -> SampledCheck:  # fmt: skip
    """The sampled check of (25)/(30) for every observer-gain phase, and the observer poles."""
    faults, diag = params.leaky_faults, setup.diagnostics
    log(f"[design] sampled check of (25)/(30) at {params.verification_samples} points ...")
    lyap = s2.lyapunov(s1.P2)
    schedule = GainSchedule(params.gain_scheduling, s1.K1, s2.K2, s2.L, fm, setup.variables,
                            setup.corners, K3=s2.K3)  # fmt: skip
    phases = [s2.L] if L_start is None else [L_start, s2.L]
    inputs = None if setup.mismatch is None else setup.mismatch.inputs
    checks = [_check(fm, faults, params, setup.box, s1.K1, s2.K2, L, lyap, setup.weights, s2.rho,
                     schedule, s2.K3, inputs)
              for L in phases]  # fmt: skip
    check = next((c for c in checks if not c.holds), max(checks, key=lambda c: c.max_eigenvalue))
    if L_start is not None:
        diag["startup"] = {
            "window_s": list(startup),
            "sampled_max_eigenvalue": {"startup": checks[0].max_eigenvalue,
                                       "running": checks[1].max_eigenvalue},
            "observer_poles": observer_pole_report(fm, faults, replace(schedule, L=L_start),
                                                   setup.box, params.observer_disk,
                                                   seed=params.seed),
        }  # fmt: skip
    diag["observer_poles"] = observer_pole_report(
        fm, faults, schedule, setup.box, params.observer_disk, seed=params.seed
    )
    _log_observer_poles(diag["observer_poles"], np.abs(s2.L).max(), log)
    log(
        f"[design] sampled check: max eigenvalue {check.max_eigenvalue:.3e} "
        f"(tolerance {check.tolerance:.1e}) → {'holds' if check.holds else 'FAILS'}"
    )
    if not check.holds:
        raise UnverifiedDesignError(
            f"the blended inequality (30) fails at {check.worst_point} "
            f"({check.worst_memberships} memberships): max eigenvalue {check.max_eigenvalue:.3e}"
        )
    return check


def _timed(fn, *args):
    """``(fn(*args), seconds)``."""
    t = time.perf_counter()
    return fn(*args), time.perf_counter() - t


def _lower_bound(fm, setup: _Setup, s1, s2, params: DesignParameters
                 ) -> tuple[LowerBound, StructuralFloor]:  # fmt: skip
    """The frozen-point lower bound of ρ for the running gains (:mod:`toolbox.synthesis.lower_bound`),
    and the structural floor of the plant and weights (:mod:`toolbox.synthesis.floor`) on the
    grid of the region × scheduling box and at the bound's worst point."""
    schedule = GainSchedule(params.gain_scheduling, s1.K1, s2.K2, s2.L, fm, setup.variables,
                            setup.corners, K3=s2.K3)  # fmt: skip
    faults = params.leaky_faults
    lb = lower_bound(fm, faults, schedule, setup.weights, setup.box, seed=params.seed)
    points = np.vstack([grid_states(fm, setup.box), [lb.point]])
    return lb, structural_floor(fm, faults, setup.weights, points)


def _bound_record(bounds: tuple[LowerBound, StructuralFloor], rho: float, log) -> dict:
    """design.json's record of the lower bound, with the certified ρ's ratio to it, and the floor."""
    lb, floor = bounds
    out = {**lb.to_dict(), "ratio": rho / lb.value if lb.value > 0 else None,
           "floor": floor.to_dict()}  # fmt: skip
    log(f"[design] lower bound of ρ for this loop (frozen points, {lb.evaluated} evaluated): "
        f"{lb.value:.4g}; ρ / bound = {out['ratio']:.3g}")  # fmt: skip
    if floor.value > 0:
        log(f"[design] structural floor: no observer and controller beats ρ = {floor.value:.4g} "
            f"with these weights (disturbances the outputs cannot see; frozen points, "
            f"{floor.evaluated} evaluated)")  # fmt: skip
    return out


def _noise_floor_record(fm, setup: _Setup, s1, s2, log) -> dict | None:
    """``c₀`` of the certificate when the plant has additive noise (:class:`NoiseFloor`), else None."""
    floor = setup.weights.floor
    if floor is None:
        return None
    sysm = fm.system
    c0 = floor.value(lyapunov_matrix(s2.lyapunov(s1.P2)), setup.weights.jump_intensity)
    log(f"[design] additive noise h(0) = {sysm.diffusion_floor.tolist()}, o(0) = "
        f"{sysm.jump_floor.tolist()}: ρ bounds E∫|z|² ≤ V(x̃₀) + ρE∫|ṽ|² + c₀T with the noise "
        f"floor c₀ = {c0:.4g} per {sysm.time_unit}")  # fmt: skip
    return {"c0": c0, "diffusion": sysm.diffusion_floor.tolist(),
            "jump": sysm.jump_floor.tolist(), "cross_diffusion": floor.doubles_diffusion,
            "cross_jump": floor.doubles_jump, "time_unit": sysm.time_unit,
            "bound": "E∫₀ᵀ|z|² ≤ V(x̃₀) + ρE∫₀ᵀ|ṽ|² + c₀T"}  # fmt: skip


def _validity(fm, setup: _Setup, s1, s2, log) -> dict:
    """The largest level set of V in the region × scheduling box (:mod:`toolbox.synthesis.validity`)."""
    P = lyapunov_matrix(s2.lyapunov(s1.P2))
    w = setup.weights
    floor = setup.diagnostics.get("noise_floor")
    v = region_validity(
        P, fm.system, setup.box, w.n_tracked, s2.rho, reference_subspace(w, P.shape[0]),
        _input_bounds(fm, setup, s1, s2), 0.0 if floor is None else floor["c0"],
    )
    if v.level > 0:
        log(f"[design] certificate valid in V ≤ {v.level:.4g} ({v.binding}); disturbance energy "
            f"up to {v.disturbance_energy:.3g} from x̃₀ = 0")  # fmt: skip
        if v.floor_horizon is not None:
            log(f"[design] the noise floor alone uses that set in {v.floor_horizon:.4g} "
                f"{fm.system.time_unit} (Ville: P(exit before T) ≤ (V₀ + ρW + c₀T)/γ*)")  # fmt: skip
    else:
        log(f"[design] no level set of V lies in the region × scheduling box: {v.binding}")
    return v.to_dict()


def _input_bounds(fm, setup: _Setup, s1, s2) -> list[InputBound]:
    """The commands whose range the input mismatch assumed (:attr:`JacobianBox.inputs`)."""
    if setup.mismatch is None or not setup.mismatch.inputs:
        return []
    sysm = fm.system
    M = command_map({"K1": s1.K1, "K2": s2.K2}, setup.weights)
    M = M.reshape(-1, *M.shape[-2:])
    K3 = None if s2.K3 is None else np.asarray(s2.K3).reshape(-1, *np.shape(s2.K3)[-2:])
    out = []
    for name, (lo, hi) in setup.mismatch.inputs.items():
        k = sysm.input_names.index(name)
        out.append(InputBound(name, M[:, k, :], None if K3 is None else K3[:, k, :], lo, hi))
    return out


#: Step II probes run only when the failed solves took less than this (seconds).
STEP2_PROBE_BUDGET = 120.0


def _step2_probes(rules, s1, weights, params: DesignParameters, log, fixed_L, mismatch, c,
                  elapsed: float, prescribed: bool) -> list:  # fmt: skip
    """:func:`~toolbox.synthesis.diagnosis.step2_probes` at the first scale, at the failed
    solve's ρ; skipped (said) when the failed solves took longer than the budget."""
    if elapsed > STEP2_PROBE_BUDGET:
        log(f"[design] Step II took {elapsed:.0f} s: no probes (each would take as long)")
        return []
    log("[design] Step II has no solution; probing which setting is the cause:")
    base = {"margin": params.margin, "observer_disk": params.observer_disk, "weights": weights,
            "fixed_L": fixed_L, "mismatch": mismatch,
            "rho": params.prescribed_rho if prescribed else None}  # fmt: skip

    def solve(**override):
        o = {**base, **override}
        return solve_posed(rules, s1, o["weights"], step2_options(
            params, c, o["rho"], margin=o["margin"], observer_disk=o["observer_disk"],
            fixed_L=o["fixed_L"], mismatch=o["mismatch"]))

    return step2_probes(solve, {**base, "fixed": fixed_L is not None, "prescribed": prescribed},
                        log)  # fmt: skip


def _certify_fixed_gains(rules, s1, weights, params, log, fixed_L, c, first, mismatch=None
                         ) -> Step2Result:  # fmt: skip
    """Fixed observer gains whose min-ρ point is not certified: solve again at a ρ above it.

    At the min-ρ optimum the vertex inequalities are active, and with ρ ~ 10⁶
    the solver's round-off can leave a clique Gram slightly indefinite. A
    feasibility problem at ``(1 + observer_polish)·ρ`` (or 10% above) is solved
    to an interior point, whose certificate has slack.
    """
    rho = (1.0 + (params.observer_polish or 0.1)) * first.rho
    cert = first.summary["certificate"]
    log(
        f"[design]   min-ρ point (ρ = {first.rho:.4g}) not certified (min Gram λ "
        f"{cert['min_lambda']:.2e}); feasibility at ρ = {rho:.4g} ..."
    )
    r = solve_posed(rules, s1, weights,
                    step2_options(params, c, rho, fixed_L=fixed_L, mismatch=mismatch),
                    start={k: v for k, v in first.decisions.items() if k != "rho"})  # ρ: data
    r.summary["rho_min_uncertified"] = first.rho
    return r


def step2_options(params: DesignParameters, c: float | str, rho: float | None,
                  **changes) -> Step2Options:  # fmt: skip
    """Step II as the design parameters pose it at scale ``c`` and ρ (None: minimised), with
    ``changes`` (:class:`~toolbox.synthesis.step2.Step2Options` fields); the observer disk
    and the mismatch only where given."""
    return replace(Step2Options(c, rho, params.gain_scheduling, params.margin,
                                params.backend_step2, feedforward=params.feedforward_mode,
                                lyapunov_structure=params.lyapunov_structure), **changes)  # fmt: skip


def _check(
    fm, faults, params, box, K1, K2, L, lyap, weights, rho, schedule, K3=None, input_bounds=None
) -> SampledCheck:
    """Sampled check of (30) for one observer-gain phase (Γ is affine in L: the phases
    cover every start-up blend)."""
    return sampled_check(
        fm, faults, {"K1": K1, "K2": K2, "L": L, **({} if K3 is None else {"K3": K3})}, lyap,
        weights, rho, box,
        samples=params.verification_samples, seed=params.seed, gain_weights=schedule.weights,
        memberships=params.memberships, input_bounds=input_bounds,
    )  # fmt: skip


def _kalman_phases(fm, faults, params: DesignParameters, rules, corners, points, log) -> np.ndarray:
    """Kalman observer gains of each phase (S, G, N, p): [start-up,] running."""
    phases = np.stack([
        kalman_gains(fm, faults, noise, params.gain_scheduling, corners, points)
        for noise in params.noise.phases
    ])  # fmt: skip
    _n, conditions = vertex_conditions(fm.n_rules, corners.shape[0], params.gain_scheduling)
    vertex_observers = {t for terms in conditions for t in terms}
    for k, L in enumerate(phases):
        poles = max(
            float(np.abs(np.linalg.eigvals(rules.A[i, v] - L[g] @ rules.C[i, v])).max())
            for i, v, g in vertex_observers
        )
        name = "start-up" if k < len(phases) - 1 else "running"
        log(
            f"[design] Kalman observer gains ({name}): {L.shape[0]} sets, max |L| "
            f"{np.abs(L).max():.3g}, fastest vertex-observer pole {poles:.3g} s⁻¹"
        )
    if len(phases) > 1:
        t0, t1 = params.noise.startup_window
        log(f"[design]   start-up gains blend into the running ones over [{t0:g}, {t1:g}] s")
    log("[design]   Step II certifies ρ for " + ("both sets with one Lyapunov function"
                                                  if len(phases) > 1 else "them"))  # fmt: skip
    return phases


def _log_observer_poles(poles: dict, max_gain: float, log) -> None:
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
    log(msg)


def _step1_performance(w: Weights, params: DesignParameters) -> dict:
    """Q^{1/2}, R and the disturbance term of the x̄ block of (30), for Step I at c = 1."""
    t = w.n_tracked
    T = w.Q[t : 2 * t, t : 2 * t]
    lam, vec = np.linalg.eigh(T)
    keep = lam > 1e-12 * max(lam.max(), 1.0)
    Q_half = vec[:, keep] * np.sqrt(lam[keep])
    rho = params.step1_rho if params.step1_rho is not None else params.prescribed_rho
    D = w.D1[:t] if w.scale is None else w.D1[:t] * w.scale[: w.D1.shape[1]]
    DD = np.zeros((t, t)) if rho is None else D @ D.T / (4.0 * rho)
    return {"Q_half": Q_half, "R": w.R, "DD": DD}


def _step2_search(
    rules, s1, weights, params: DesignParameters, log, fixed_L=None, mismatch=None
) -> Step2Result:
    """Step II with ρ minimised at each scale c; the smallest certified ρ wins.

    Γ is monotone in ρ (its ṽ block is −ρI), so a point certified at ρ_min also
    satisfies the conditions at every prescribed ρ ≥ ρ_min: a prescribed ρ is
    checked against ρ_min, and one pass gives both the answer and, when it
    fails, the smallest feasible ρ. The search stops at the first scale whose
    ρ_min meets a prescribed ρ.

    With fixed observer gains and a prescribed ρ, each scale is one
    feasibility problem at that ρ instead: with ρ ~ 10⁶ the min-ρ point can
    miss its certificate by round-off (:func:`_certify_fixed_gains`), and one
    solve at a ρ with slack halves the time.
    """
    best: Step2Result | None = None
    target = params.prescribed_rho
    direct = fixed_L is not None and target is not None
    failures: list[str] = []
    # the coupled P̄ has no scale c: its tracking block is a decision as a whole
    scales = params.scales if params.lyapunov_structure == "diagonal" else params.scales[:1]
    if len(scales) < len(params.scales):
        log(f"[design] the coupled P̄ has no scale c: one Step II solve, not one per scale in "
            f"{list(params.scales)} (lyapunov_structure = 'diagonal' searches them)")  # fmt: skip
    t0 = time.perf_counter()
    for c in scales:
        log(f"[design] Step II (33)-(35) at c = {scale_text(c)}"
            + (f", feasibility at ρ = {target:.4g} ..." if direct else " ..."))  # fmt: skip
        try:
            r = solve_posed(rules, s1, weights, step2_options(
                params, c, target if direct else None, observer_disk=params.observer_disk,
                fixed_L=fixed_L, mismatch=mismatch))
        except SolverFailureError as exc:  # one scale's numerical trouble: try the next
            log(f"[design]   solver failure at c = {scale_text(c)}: {exc}")
            failures.append(f"c = {scale_text(c)}: {exc}")
            continue
        cert = r.summary.get("certificate")
        if not r.feasible and cert and fixed_L is not None and not direct and np.isfinite(r.rho):
            r = _certify_fixed_gains(rules, s1, weights, params, log, fixed_L, c, r, mismatch)
            cert = r.summary.get("certificate")
        if r.feasible:
            state = f"ρ = {r.rho:.4g} certified" if direct else f"ρ_min = {r.rho:.4g}"
        elif cert:  # solved, but the certificate does not hold
            state = (
                f"not certified (ρ = {r.rho:.4g}, min Gram λ {cert['min_lambda']:.2e}, max residual "
                f"{cert['max_residual']:.2e}, {len(cert['failures'])} failing, e.g. "
                f"{cert['failures'][:1]})"
            )
        else:
            state = "infeasible"
        fallback = r.summary.get("fallback_from")
        log(
            f"[design]   {state} ({r.summary['solve_seconds']:.1f} s, {r.summary['solver_status']}"
            + (f"; Clarabel after {fallback}" if fallback else "")
            + ")"
        )
        if r.feasible and (best is None or r.rho < best.rho):
            best = r
            if target is not None and r.rho <= target:
                break
    elapsed = time.perf_counter() - t0
    if best is None and len(failures) == len(scales):
        raise SolverFailureError(
            "Step II: the solver failed at every scale tried; " + "; ".join(failures)
        )
    if best is None:
        probes = _step2_probes(rules, s1, weights, params, log, fixed_L, mismatch, scales[0],
                               elapsed, direct)  # fmt: skip
        scaled = params.lyapunov_structure == "diagonal"  # only the diagonal P̄ has a scale c
        hints = ["other scales (--scales)", "a larger margin"] if scaled else ["a larger margin"]
        if params.observer == "kalman":
            hints.append("smaller fault priors q_a, q_s (slower Kalman gains)")
        if params.gain_scheduling != "common":
            hints.append("common gains")
        where = f"at ρ = {target:g}" if direct else "for any ρ"
        if direct:
            hints.insert(0, "a larger ρ, or ρ minimised (--min-rho)")
        if mismatch is not None:
            hints.append("a smaller region or scheduling box (the mismatch between plant and "
                         "observer grows with it: the Jacobian box above), or memberships = "
                         "'shared', whose certificate does not cover the loop that runs")  # fmt: skip
        raise InfeasibleDesignError(
            "Step II has no certified solution "
            + (f"at any scale c in {list(params.scales)}, " if scaled else "")
            + f"{where} (the log above gives each solve's certificate)."
            + (probe_summary(probes) if any(p.feasible for p in probes) else
               f" Try {', '.join(hints)}."),
            step="II",
        )
    if target is not None and best.rho > target:
        raise InfeasibleDesignError(
            f"Step II is infeasible for ρ = {target:g} at every scale c tried; "
            f"the smallest feasible ρ found with this run's Step I is {best.rho:.4g} "
            f"(c = {best.c:g}). Rerun with --min-rho or --rho {best.rho * 1.01:.4g}.",
            step="II",
            smallest_rho=best.rho,
        )
    return best
