"""The two-step robust H∞ observer-based fault-tolerant tracking design (Theorem 3).

:func:`design` runs the whole procedure with progress lines: diagnostics of
the fault modes and of every vertex model, Step I (31)–(32), Step II (33)–(35)
over the free scale c, the sampled check of the blended inequality (25)/(30),
and returns a :class:`Design`. :func:`write_design_json` and
:func:`load_design_json` store it (schema ``spfs.design`` v1,
``docs/design-json.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .artefacts import atomic_write_json, load_artefact
from .closed_loop import disturbance_matrices
from .compensation import compensated_gains, matched_input_map, tracked_rules
from .conditions import Weights, performance_weight
from .design_parameters import DesignParameters
from .errors import InfeasibleDesignError, SchemaError, SynthesisError, UnverifiedDesignError
from .faults import FaultModelSpec, smoothed_fault_matrix
from .fuzzy_model import FuzzyModel
from .gains import GainSchedule
from .kalman import kalman_gains
from .lipschitz import lipschitz_constants
from .reference import extended_reference
from .step1 import Step1Result, solve_step1
from .step2 import Step2Result, solve_step2
from .structure import blocking_failures, structural_checks, summarize
from .verification import SampledCheck, observer_pole_report, sampled_check
from .vertices import (
    augmented_rules,
    corner_states,
    scheduling_corners,
    scheduling_variables,
    vertex_conditions,
)

__all__ = [
    "DESIGN_SCHEMA",
    "DESIGN_SCHEMA_VERSION",
    "Design",
    "design",
    "fault_mode_diagnostics",
    "fuzzy_model_for",
    "load_design_json",
    "write_design_json",
]

DESIGN_SCHEMA = "spfs.design"
DESIGN_SCHEMA_VERSION = 1


def fault_mode_diagnostics(
    faults: FaultModelSpec, leak: float | tuple[float, float], treatment: str = "leak"
) -> dict:
    """Explain the smoothed fault modes (6)-(7) before any solve.

    With Σα = 1 each row of A_a sums to zero, so A_a·1 = 0: the constant-fault
    mode is marginal, and no input reaches it. Step I needs every mode of
    Ā_i + B̄_i K to decay, so it is infeasible as printed. The leak multiplies
    α (β) by ``leak`` < 1 (a pair: actuator, sensor factor). Under matched
    compensation (``treatment="matched"``) the fault states leave Step I, so
    Σ = 1 is allowed: only detectability (the PBH check) matters.

    Raises
    ------
    SynthesisError
        When a sum equals 1, no leak is configured and the fault states stay
        in the tracking block.
    """
    leaks = np.broadcast_to(np.asarray(leak, dtype=float), (2,))
    out = {}
    for (name, coeffs, fn), lk in zip(
        (
            ("actuator", faults.alpha, faults.actuator_matrix),
            ("sensor", faults.beta, faults.sensor_matrix),
        ),
        leaks,
        strict=True,
    ):
        total = float(sum(coeffs))
        eig = np.linalg.eigvals(fn(1))
        out[name] = {"sum": total, "slowest_mode": float(eig.real.max())}
        if abs(total - 1.0) < 1e-12 and lk >= 1.0 and treatment != "matched":
            raise SynthesisError(
                f"the {name} fault model has Σ coefficients = 1, so its matrix is singular "
                f"(eigenvalue {eig.real.max():.2e}): the constant-fault mode is marginal and "
                "uncontrollable from u, and Step I cannot make it decay. Set fault_leak < 1 "
                "(e.g. 0.95), or fault_treatment = 'matched' when the actuator fault enters "
                "through the inputs (docs/synthesis.md)."
            )
        leaky = np.linalg.eigvals(smoothed_fault_matrix([lk * a for a in coeffs], faults.h))
        out[name]["slowest_mode_with_leak"] = float(leaky.real.max())
    return out


@dataclass
class Design:
    """A verified design: gains, Lyapunov data, certificates and the sampled check."""

    parameters: DesignParameters
    model_hash: str
    fuzzy: FuzzyModel
    scheduling: dict
    diagnostics: dict
    step1: Step1Result
    step2: Step2Result
    check: SampledCheck
    timings: dict = field(default_factory=dict)
    L_start: np.ndarray | None = None
    startup: tuple[float, float] | None = None

    @property
    def rho(self) -> float:
        """Attenuation level the written gains guarantee."""
        return self.step2.rho

    @property
    def rho_min(self) -> float:
        """Smallest ρ Step II found (before the observer-gain polish)."""
        return self.step2.summary.get("rho_min", self.step2.rho)

    @property
    def gains(self) -> dict[str, np.ndarray]:
        """``K1 (l_g, m, N)``, ``K2 (l_g, m, N)``, ``L (l_g, N, p)``."""
        return {"K1": self.step1.K1, "K2": self.step2.K2, "L": self.step2.L}


def _weights(fm: FuzzyModel, params: DesignParameters, N: int, n_fa: int, n_fs: int) -> Weights:
    sysm = fm.system
    n = sysm.n_states
    mats = params.matrices(n, N, sysm.n_inputs, n_fa, n_fs)
    D1, D2 = disturbance_matrices(n, n_fa, n_fs, sysm.n_outputs)
    if params.matched:  # fault states exogenous: x̄_r and x̄ blocks hold the plant states only
        return Weights(
            Q=performance_weight(mats["Q_T"], mats["Q_E"], N, n_tracked=n),
            R=mats["R"],
            Ar=mats["A_r"],
            Br=mats["B_r"],
            D1=D1,
            D2=D2,
            jump_intensity=float(sysm.jump_intensity),
        )
    ref = extended_reference(mats["A_r"], mats["B_r"], mats["A_v1"], mats["A_v2"])
    return Weights(
        Q=performance_weight(mats["Q_T"], mats["Q_E"], N),
        R=mats["R"],
        Ar=ref.A,
        Br=ref.B,
        D1=D1,
        D2=D2,
        jump_intensity=float(sysm.jump_intensity),
        n_reference=n,
    )


def design(fm: FuzzyModel, params: DesignParameters | None = None, log=print) -> Design:
    """Run the two-step design of Theorem 3 and verify it.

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
    """
    params = params or DesignParameters()
    times: dict[str, float] = {}
    t_all = time.perf_counter()
    sysm = fm.system
    faults = params.leaky_faults
    log(f"[design] {sysm.name}: {fm.n_rules} rules, gains '{params.gain_scheduling}', s = 2")
    diag = {
        "fault_modes": fault_mode_diagnostics(params.faults, params.leaks, params.fault_treatment),
        "fault_treatment": params.fault_treatment,
    }
    for (k, v), lk in zip(diag["fault_modes"].items(), params.leaks, strict=True):
        log(
            f"[design] {k} fault model: Σ = {v['sum']:.3f}, slowest mode {v['slowest_mode']:+.3f}"
            f" → {v['slowest_mode_with_leak']:+.3f} with leak {lk:g}"
        )
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, params.scheduling_bounds)
    points = corner_states(fm, variables, corners)
    # every vertex model: each rule at each scheduling corner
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
        f"[design] scheduling {list(variables)} on {params.scheduling_bounds}: "
        f"{corners.shape[0]} corners; L_poi = {L_poi:g}, κ = {kappa:.4g}"
    )
    N = rules.n_aug
    weights = _weights(fm, params, N, rules.n_fa, rules.n_fs)
    t = time.perf_counter()
    log("[design] Step I (31)-(32) ...")
    s1 = solve_step1(
        tracked_rules(rules) if params.matched else rules, kappa, params.gain_scheduling,
        params.margin, params.backend_step1,
        performance=_step1_performance(weights, params) if params.step1_performance else None,
    )  # fmt: skip
    if compensation is not None:
        s1.K1 = compensated_gains(s1.K1, compensation, N)
    times["step1"] = time.perf_counter() - t
    log(
        f"[design] Step I: {s1.summary['status']}, {s1.summary['solve_seconds']:.1f} s, worst "
        f"vertex eigenvalue {s1.worst_vertex_eigenvalue:.2e}, max |K1| {np.abs(s1.K1).max():.3g}"
    )
    t = time.perf_counter()
    fixed_L, L_start, startup = None, None, None
    if params.observer == "kalman":
        fixed_L = _kalman_phases(fm, faults, params, rules, corners, points, log)
        if fixed_L.shape[0] > 1:
            L_start, startup = fixed_L[0], params.noise.startup_window
    s2 = _step2_over_scales(rules, s1, weights, params, log, fixed_L)
    if (
        params.observer_polish is not None and params.observer_disk is None and fixed_L is None
    ):  # a disk bounds L; fixed gains need no polish
        rho_fix = params.rho if params.rho is not None else (1 + params.observer_polish) * s2.rho
        log(
            f"[design] Step II polish at ρ = {rho_fix:.4g}: smallest observer gains "
            f"(min-ρ gave max |L| = {np.abs(s2.L).max():.3g}) ..."
        )
        p0 = float(np.linalg.eigvalsh(s2.P3).min())  # the min-ρ point satisfies P̄₃ ⪰ p₀I
        polished = solve_step2(
            rules, s1, weights, s2.c, rho_fix, params.gain_scheduling, params.margin,
            params.backend_step2, p3_floor=0.999 * p0, observer_disk=params.observer_disk,
            feedforward=params.feedforward,
        )  # fmt: skip
        if polished.feasible:
            polished.summary["rho_min"] = s2.rho
            s2 = polished
            log(
                f"[design]   max |L| = {np.abs(s2.L).max():.3g} ({s2.summary['solve_seconds']:.1f} s)"
            )
        else:
            log(
                f"[design]   polish not certified ({polished.summary['solver_status']}); "
                "keeping the min-ρ gains"
            )
    times["step2"] = time.perf_counter() - t
    t = time.perf_counter()
    log(f"[design] sampled check of (25)/(30) at {params.verification_samples} points ...")
    lyap = {"P1": s2.P1, "P3": s2.P3, "c": s2.c, "Y": np.linalg.inv(s1.P2)}
    schedule = GainSchedule(params.gain_scheduling, s1.K1, s2.K2, s2.L, fm, variables, corners)
    phases = [s2.L] if L_start is None else [L_start, s2.L]
    checks = [_check(fm, faults, params, s1.K1, s2.K2, L, lyap, weights, s2.rho, schedule)
              for L in phases]  # fmt: skip
    check = next((c for c in checks if not c.holds), max(checks, key=lambda c: c.max_eigenvalue))
    if L_start is not None:
        diag["startup"] = {
            "window_s": list(startup),
            "sampled_max_eigenvalue": {"startup": checks[0].max_eigenvalue,
                                       "running": checks[1].max_eigenvalue},
            "observer_poles": observer_pole_report(fm, faults, replace(schedule, L=L_start),
                                                   params.scheduling_bounds, params.observer_disk,
                                                   seed=params.seed),
        }  # fmt: skip
    diag["observer_poles"] = observer_pole_report(
        fm, faults, schedule, params.scheduling_bounds, params.observer_disk, seed=params.seed
    )
    times["verification"] = time.perf_counter() - t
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
    times["total"] = time.perf_counter() - t_all
    scheduling = {"variables": list(variables), "corners": corners.tolist()}
    return Design(params, sysm.hash(), fm, scheduling, diag, s1, s2, check, times, L_start,
                  startup)  # fmt: skip


def _certify_fixed_gains(rules, s1, weights, params, log, fixed_L, c, first) -> Step2Result:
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
    r = solve_step2(
        rules, s1, weights, c, rho, params.gain_scheduling, params.margin, params.backend_step2,
        feedforward=params.feedforward, fixed_L=fixed_L,
    )  # fmt: skip
    r.summary["rho_min_uncertified"] = first.rho
    return r


def _check(fm, faults, params, K1, K2, L, lyap, weights, rho, schedule) -> SampledCheck:
    """Sampled check of (30) for one observer-gain phase (Γ is affine in L: the phases
    cover every start-up blend)."""
    return sampled_check(
        fm, faults, {"K1": K1, "K2": K2, "L": L}, lyap, weights, rho, params.scheduling_bounds,
        samples=params.verification_samples, seed=params.seed, gain_weights=schedule.weights,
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
    rho = params.step1_rho if params.step1_rho is not None else params.rho
    D = w.D1[:t]
    DD = np.zeros((t, t)) if rho is None else D @ D.T / (4.0 * rho)
    return {"Q_half": Q_half, "R": w.R, "DD": DD}


def _step2_over_scales(
    rules, s1, weights, params: DesignParameters, log, fixed_L=None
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
    direct = fixed_L is not None and params.rho is not None
    for c in params.scales:
        log(f"[design] Step II (33)-(35) at c = {c:g}"
            + (f", feasibility at ρ = {params.rho:.4g} ..." if direct else " ..."))  # fmt: skip
        r = solve_step2(
            rules, s1, weights, c, params.rho if direct else None, params.gain_scheduling,
            params.margin, params.backend_step2, observer_disk=params.observer_disk,
            feedforward=params.feedforward, fixed_L=fixed_L,
        )  # fmt: skip
        cert = r.summary.get("certificate")
        if not r.feasible and cert and fixed_L is not None and not direct and np.isfinite(r.rho):
            r = _certify_fixed_gains(rules, s1, weights, params, log, fixed_L, c, r)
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
        log(
            f"[design]   {state} ({r.summary['solve_seconds']:.1f} s, {r.summary['solver_status']})"
        )
        if r.feasible and (best is None or r.rho < best.rho):
            best = r
            if params.rho is not None and r.rho <= params.rho:
                break
    if best is None:
        hints = ["other scales (--scales)", "a larger margin"]
        if params.observer == "kalman":
            hints.append("smaller fault priors q_a, q_s (slower Kalman gains)")
        if params.gain_scheduling != "common":
            hints.append("common gains")
        where = f"at ρ = {params.rho:g}" if direct else "for any ρ"
        if direct:
            hints.insert(0, "a larger ρ, or ρ minimised (--min-rho)")
        raise InfeasibleDesignError(
            f"Step II has no certified solution at any scale c in {list(params.scales)}, "
            f"{where} (the log above gives each solve's certificate). Try {', '.join(hints)}.",
            step="II",
        )
    if params.rho is not None and best.rho > params.rho:
        raise InfeasibleDesignError(
            f"Step II is infeasible for ρ = {params.rho:g} at every scale c tried; "
            f"the smallest feasible ρ found with this run's Step I is {best.rho:.4g} "
            f"(c = {best.c:g}). Rerun with --min-rho or --rho {best.rho * 1.01:.4g}.",
            step="II",
            smallest_rho=best.rho,
        )
    return best


def design_document(
    d: Design, source: str | None = None, simulation: dict | None = None
) -> dict[str, Any]:
    """The ``design.json`` document (schema in ``docs/design-json.md``).

    ``source`` is the model reference (``"agv"`` or ``"path/model.py:function"``)
    that ``spfs simulate`` and ``spfs codegen`` load the plant from;
    ``simulation`` the design file's ``[simulation]`` table.
    """
    fm = d.fuzzy
    sysm = fm.system
    doc = {
        "schema": DESIGN_SCHEMA,
        "schema_version": DESIGN_SCHEMA_VERSION,
        "model": {
            "name": sysm.name,
            "hash": d.model_hash,
            "mode": fm.mode,
            "reduction": fm.reduction,
            "rules": fm.n_rules,
            "states": list(sysm.state_names),
        },
        "parameters": d.parameters.to_dict(),
        "scheduling": d.scheduling,
        "diagnostics": d.diagnostics,
        "rho": d.rho,
        "rho_mode": "prescribed" if d.parameters.rho is not None else "minimised",
        "rho_min": d.rho_min,
        "gains": {
            "mode": d.parameters.gain_scheduling,
            "description": "one coefficient matrix per gain index g, interpolated by "
            "weights ω_g(x̂): memberships h_g (pdc), multilinear corner weights of the "
            "scheduling box (scheduled: polynomial in the scheduling states) or 1 (common); "
            "u = K1(x̂)(x̂ − x̄_r) + K2(x̂) x̄_r, observer gain L(x̂) (toolbox.gains)",
            "K1": d.step1.K1.tolist(),
            "K2": d.step2.K2.tolist(),
            "L": d.step2.L.tolist(),
            "L_start": None if d.L_start is None else d.L_start.tolist(),
            "startup": None if d.startup is None else list(d.startup),
        },
        "lyapunov": {
            "P2": d.step1.P2.tolist(),
            "P1": d.step2.P1.tolist(),
            "P3": d.step2.P3.tolist(),
            "c": d.step2.c,
        },
        "certificates": {
            "step1": d.step1.summary,
            "step1_worst_vertex_eigenvalue": d.step1.worst_vertex_eigenvalue,
            "step2": d.step2.summary,
            "step2_worst_vertex_eigenvalue": d.step2.worst_vertex_eigenvalue,
        },
        "verification": d.check.to_dict(),
        "timings_seconds": {k: round(v, 3) for k, v in d.timings.items()},
    }
    doc["model"]["source"] = source if source is not None else sysm.name
    if simulation:
        doc["simulation"] = simulation
    return doc


def write_design_json(
    d: Design, path: str | Path, source: str | None = None, simulation: dict | None = None
) -> Path:
    """Write ``design.json`` atomically (see :func:`design_document`)."""
    return atomic_write_json(path, design_document(d, source, simulation))


_REQUIRED = ("model", "parameters", "rho", "gains", "lyapunov", "certificates", "verification")


def load_design_json(path: str | Path) -> dict[str, Any]:
    """Load and validate a ``design.json``; gains come back as ndarrays.

    Raises
    ------
    SchemaError
        Wrong schema or version, missing keys, inconsistent gain shapes, or a
        design whose verification did not hold.
    """
    data = load_artefact(path, DESIGN_SCHEMA, DESIGN_SCHEMA_VERSION, _REQUIRED)
    try:
        gains = {k: np.asarray(data["gains"][k], dtype=float) for k in ("K1", "K2", "L")}
    except (KeyError, TypeError, ValueError) as exc:
        raise SchemaError(f"{path}: gains are malformed ({exc})") from exc
    if gains["K1"].ndim != 3 or gains["K1"].shape != gains["K2"].shape:
        raise SchemaError(f"{path}: K1 and K2 must both have shape (rules, m, N)")
    if gains["L"].ndim != 3 or gains["L"].shape[:2] != (gains["K1"].shape[0], gains["K1"].shape[2]):
        raise SchemaError(f"{path}: L must have shape (rules, N, p) matching K1")
    start, window = data["gains"].get("L_start"), data["gains"].get("startup")
    if (start is None) != (window is None):
        raise SchemaError(
            f"{path}: gains.L_start and gains.startup come together (both or neither)"
        )
    if start is not None:
        gains["L_start"] = np.asarray(start, dtype=float)
        if gains["L_start"].shape != gains["L"].shape:
            raise SchemaError(f"{path}: gains.L_start must have the shape of L {gains['L'].shape}")
        if len(window) != 2 or not 0 <= float(window[0]) < float(window[1]):
            raise SchemaError(
                f"{path}: gains.startup must be [t0, t1] with 0 ≤ t0 < t1, got {window}"
            )
    if not data["verification"].get("holds"):
        raise SchemaError(f"{path}: the design's sampled verification does not hold")
    if data["gains"].get("mode") not in ("common", "pdc", "scheduled"):
        raise SchemaError(f"{path}: gains.mode must be 'common', 'pdc' or 'scheduled'")
    data["gains"] = {**data["gains"], **gains}
    return data


def fuzzy_model_for(doc: dict[str, Any], system) -> FuzzyModel:
    """Rebuild the fuzzy model a loaded design was made for, checking the model hash.

    Raises
    ------
    SchemaError
        When ``system`` is not the model the design was made for.
    """
    from .fuzzy_model import polynomial_fuzzy_model

    if system.hash() != doc["model"]["hash"]:
        raise SchemaError(
            f"the design was made for model hash {doc['model']['hash'][:12]}…, but "
            f"{system.name} has hash {system.hash()[:12]}…: the model changed since; "
            "run `spfs design` again"
        )
    reduction = doc["model"]["reduction"]
    return polynomial_fuzzy_model(
        system,
        mode=doc["model"]["mode"],
        reduction=reduction if reduction in ("box", "simplex") else "box",
    )
