"""The design parameters and the plant resolved once, before Steps I and II.

:func:`resolve_design` turns the requested :class:`DesignParameters` and the plant into one
frozen :class:`ResolvedDesign`: everything Steps I and II and the checks after them use, each
computed once, and the record of how (``design.json``'s ``diagnostics``). In this order:

1. the scheduling box, its corners and the vertex states (:class:`Scheduling`);
2. the plant's similarity (:mod:`toolbox.synthesis.scaling`) and its time scale τ;
3. the rates and times in the model's time unit and from τ (:func:`model_time`), the fault
   leak (:func:`resolve_fault_leak`), the noise weights (:func:`resolve_noise_weights`) and
   the gain scheduling (:func:`resolve_gain_scheduling`);
4. the prechecks: the fault modes (6)-(7), the PBH test of every vertex model (8), the
   matched compensation and κ of (31);
5. the certificate's weights (15), the plant–observer mismatch box and the data of Steps I
   and II in the coordinates they are solved in (:class:`Posed`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from toolbox.augmented.faults import FaultModelSpec, smoothed_fault_matrix
from toolbox.augmented.structure import (
    blocking_failures,
    constant_fault_visibility,
    structural_checks,
    summarize,
)
from toolbox.augmented.vertices import (
    AugmentedRules,
    augmented_rules,
    corner_states,
    plant_gain_conditions,
    scheduling_corners,
    scheduling_variables,
    with_fault_models,
)
from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.fuzzy.lipschitz import lipschitz_constants
from toolbox.synthesis.certificate import certificate_weights, split_bounds
from toolbox.synthesis.compensation import matched_input_map
from toolbox.synthesis.conditions import Weights
from toolbox.synthesis.mismatch import JacobianBox, jacobian_box, varying_inputs
from toolbox.synthesis.parameters import (
    AUTO_GAINS,
    AUTO_LEAK,
    GAIN_CONDITIONS_LIMIT,
    PLANT_TIME_DEFAULTS,
    SCENARIO_NOISE,
    UNIT_NOISE,
    DesignParameters,
)
from toolbox.synthesis.scaling import Similarity, plant_similarity

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_LEAK",
    "VISIBLE",
    "Posed",
    "ResolvedDesign",
    "Scheduling",
    "condition_counts",
    "fault_memory",
    "fault_mode_diagnostics",
    "in_model_time",
    "model_time",
    "plant_time_scale",
    "resolve_design",
    "resolve_fault_leak",
    "resolve_gain_scheduling",
    "resolve_noise_weights",
    "resolve_time_scale",
    "scheduling_grid",
]

#: ``fault_leak = "auto"``: the leak of a fault model whose constant fault is barely visible,
#: and the visibility below which it is leaked (:func:`resolve_fault_leak`).
DEFAULT_LEAK = 0.95
VISIBLE = 0.1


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

    Parameters
    ----------
    faults : FaultModelSpec
        The fault models (6)-(7).
    leak : float | tuple[float, float]
        The leak factors (actuator, sensor), or one for both.
    treatment : str, optional
        ``"leak"`` or ``"compensate"``.

    Returns
    -------
    dict
        Per chain: Σα, the slowest mode and what it means.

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


def fault_memory(mode: dict) -> float | None:
    """How long a leaked fault model remembers a constant fault: ``1/|λ|`` of its slowest mode.

    ``mode`` is one entry of :func:`fault_mode_diagnostics`; the time is the model's. None for
    an exact model, which keeps a constant fault for ever (integral action).

    Parameters
    ----------
    mode : dict
        One entry of :func:`fault_mode_diagnostics`.

    Returns
    -------
    float | None
    """
    fast = mode["slowest_mode_with_leak"]
    return None if fast >= -1e-12 else 1.0 / abs(fast)


def resolve_fault_leak(fm: FuzzyModel, params: DesignParameters, *,
                       rules: AugmentedRules | None = None, similarity: Similarity | None = None
                       ) -> tuple[DesignParameters, dict]:  # fmt: skip
    """The leak factors of ``fault_leak = "auto"``, from the plant (the fault models (6)-(7)).

    An exact fault model (Σα = 1, Σβ = 1) gives the observer integral action, so a
    constant fault is estimated without bias; it needs that constant to be visible
    in y. Under matched compensation the candidates (actuator, sensor) exact =
    (yes, yes), (yes, no), (no, yes) are tried in this order, and the first whose
    exact faults are visible together
    (:func:`toolbox.augmented.structure.constant_fault_visibility` ≥ :data:`VISIBLE`,
    in the normalised coordinates of :mod:`toolbox.synthesis.scaling`) is kept;
    the others are leaked by :data:`DEFAULT_LEAK`. A constant that a steady state
    (nearly) explains is estimated only through huge observer gains and a huge ρ;
    with one output, two constant faults are never both visible. Under
    ``fault_treatment = "leak"`` the fault states stay in Step I's block, which
    needs them to decay: both are leaked. A given number or
    pair is returned unchanged.

    ``rules`` and ``similarity``: the vertex models (any fault models) and the plant's
    similarity, when the caller has them (:func:`resolve_design`); else they are built.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    rules : AugmentedRules, optional
        The exact fault models' vertex models, when already built.
    similarity : Similarity, optional
        The plant's scales, for the visibility measure.

    Returns
    -------
    (DesignParameters, dict)
        The parameters with the leak as numbers, and ``diagnostics.fault_leak``:
        ``requested``, ``used``, the ``visibility`` of each kind and the reason
        for each leak.
    """
    if params.fault_leak != AUTO_LEAK:
        return params, {"requested": params.fault_leak, "used": list(params.leaks)}
    sysm = fm.system
    exact = replace(params, fault_leak=1.0).leaky_faults
    if rules is None:
        rules = augmented_rules(fm, exact, scheduling_grid(fm, params).points)
    else:
        rules = with_fault_models(rules, exact, sysm.n_actuator_faults, sysm.n_sensor_faults)
    sim = similarity or _similarity(fm, rules, scheduling_grid(fm, params))
    normalised = sim.rules(rules)
    kinds = ("actuator", "sensor")
    seen = {}  # visibility of the faults kept exact, per candidate
    candidates = (
        [(True, True), (True, False), (False, True), (False, False)] if params.matched else []
    )
    for keep in candidates:
        exact_kinds = tuple(k for k, e in zip(kinds, keep, strict=True) if e)
        seen[" + ".join(exact_kinds) or "none"] = v = constant_fault_visibility(
            normalised, sysm.n_actuator_faults, sysm.n_sensor_faults, exact_kinds
        )
        if v >= VISIBLE:
            break
    else:
        keep = (False, False)
    pair = tuple(1.0 if e else DEFAULT_LEAK for e in keep)
    if not params.matched:
        reason = "fault_treatment = 'leak': the fault states must decay in Step I"
    else:
        first = next(iter(seen.items()))
        reason = (f"constant {first[0]} faults are nearly explained by a steady state "
                  f"(visibility {first[1]:.3g} < {VISIBLE:g})")  # fmt: skip
    leaked = {k: reason for k, e in zip(kinds, keep, strict=True) if not e}
    text = ", ".join(f"{k} {lk:g}" for k, lk in zip(kinds, pair, strict=True))
    tried = "; ".join(f"visibility of constant {k}: {v:.3g}" for k, v in seen.items())
    logger.info(f"[design] fault leak (auto): {text}" + (f" ({tried})" if tried else "")
        + (f"; leaked: {reason}" if leaked else ""))  # fmt: skip
    record = {
        "requested": AUTO_LEAK,
        "used": list(pair),
        "visibility": seen,
        "leaked_because": leaked,
    }
    return replace(params, fault_leak=pair), record


def in_model_time(params: DesignParameters, seconds: float, label: str = "s"
                  ) -> tuple[DesignParameters, dict]:  # fmt: skip
    """The design parameters' rates and times, given in seconds, in the model's time unit.

    Rates (the Step-I decay σ, the observer disk (q, r), A_r, B_r and the virtual
    A_v of (12)) are multiplied by the seconds per unit, times (the smoothing step
    h of (6)-(7)) divided by it. A model in seconds is returned unchanged. The
    ``kalman_noise`` intensities are taken in the model's unit as given.

    Parameters
    ----------
    params : DesignParameters
        The design parameters.
    seconds : float
        Seconds per model time unit.
    label : str, optional
        The unit's name.

    Returns
    -------
    (DesignParameters, dict)
        The parameters in model time, and ``diagnostics.time_unit``.
    """
    record = {"unit": label, "seconds_per_unit": seconds}
    if seconds == 1.0:
        return params, record

    def rate(v):  # "plant" is resolved later, in the model's unit
        if v is None or isinstance(v, str):
            return v
        return (np.asarray(v, dtype=float) * seconds).tolist()

    disk, h = params.observer_disk, params.faults.h
    out = replace(
        params, step1_decay=rate(params.step1_decay),
        observer_disk=disk if disk is None or isinstance(disk, str) else tuple(rate(list(disk))),
        reference_A=rate(params.reference_A), reference_B=rate(params.reference_B),
        virtual_A=rate(params.virtual_A),
        faults=replace(params.faults, h=h if isinstance(h, str) else h / seconds),
    )  # fmt: skip
    logger.info(f"[design] time unit {label} ({seconds:g} s): decay {out.step1_decay}, disk "
        f"{out.observer_disk}, smoothing step h {out.faults.h} in the model's unit")  # fmt: skip
    return out, record


def model_time(fm: FuzzyModel, params: DesignParameters, *,
               similarity: Similarity | None = None) -> tuple[DesignParameters, dict]:  # fmt: skip
    """Every rate and time of the design as a number in the model's time unit.

    Numbers, given in seconds, are converted (:func:`in_model_time`); those left at
    ``"plant"`` (:data:`~toolbox.synthesis.parameters.PLANT_TIME`, the defaults) are
    taken from the plant's time scale τ (:func:`resolve_time_scale`). :func:`design`
    starts here, and so does a condition built by hand from the defaults (the baseline takes
    a design's parameters, already in model time, and resolves only the ``"plant"`` ones).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    similarity : Similarity, optional
        The plant's scales, when already computed.

    Returns
    -------
    (DesignParameters, dict)
        The parameters, and ``diagnostics.time_unit`` with its ``time_scale``.
    """
    params, clock = in_model_time(params, fm.system.seconds_per_unit, fm.system.time_unit)
    params, clock["time_scale"] = resolve_time_scale(fm, params, similarity=similarity)
    return params, clock


def plant_time_scale(fm: FuzzyModel, params: DesignParameters) -> float:
    """τ, the plant's time scale in its own time unit: 1 / its fastest rate.

    The time unit of the automatic scaling (:func:`toolbox.synthesis.scaling.plant_similarity`),
    from the plant block of the vertex models; the fault models do not enter it.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.

    Returns
    -------
    float
    """
    grid = scheduling_grid(fm, params)
    return float(_similarity(fm, _probe_rules(fm, params, grid), grid).tau)


def _probe_rules(fm: FuzzyModel, params: DesignParameters, grid: Scheduling) -> AugmentedRules:
    """The vertex models with the fault models' coefficients at h = 1: the similarity, which
    their rates do not enter, is taken from them before h and the leak are resolved."""
    probe = FaultModelSpec(params.faults.alpha, params.faults.beta, h=1.0)
    return augmented_rules(fm, probe, grid.points)


def _similarity(fm: FuzzyModel, rules: AugmentedRules, grid: Scheduling) -> Similarity:
    """The plant's similarity (:func:`~toolbox.synthesis.scaling.plant_similarity`) on the
    region and the scheduling box."""
    sysm = fm.system
    return plant_similarity(rules, sysm.state_names, {**sysm.region.bounds, **grid.bounds},
                            sysm.n_actuator_faults, sysm.n_sensor_faults)  # fmt: skip


def resolve_time_scale(fm: FuzzyModel, params: DesignParameters, *,
                       similarity: Similarity | None = None
                       ) -> tuple[DesignParameters, dict]:  # fmt: skip
    """The rates and times left at ``"plant"`` (:data:`~toolbox.synthesis.parameters.PLANT_TIME`),
    from the plant's time scale τ (:func:`plant_time_scale`).

    The Step-I decay σ, the observer disk (q, r), A_r, B_r of (11), A_v of (12) and the
    smoothing step h of (6)-(7) are
    :data:`~toolbox.synthesis.parameters.PLANT_TIME_DEFAULTS` per τ. The same plant on a
    time scale 1000× slower or faster then gets the same design (docs/synthesis.md);
    defaults in seconds made Step I infeasible on the slow one.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    similarity : Similarity, optional
        The plant's scales, when already computed.

    Returns
    -------
    (DesignParameters, dict)
        The parameters with numbers in the model's time unit, and ``diagnostics.time_scale``:
        τ and the values taken from it.
    """
    names = params.time_scaled
    if not names:
        return params, {"tau": None, "from_plant": {}}
    tau = plant_time_scale(fm, params) if similarity is None else float(similarity.tau)
    k = PLANT_TIME_DEFAULTS
    values = {name: (k[name] * tau if name == "h" else k[name] / tau) for name in names}
    changes = {n: v for n, v in values.items() if n not in ("observer_disk", "h")}
    if "observer_disk" in values:
        changes["observer_disk"] = (values["observer_disk"], values["observer_disk"])
    if "h" in values:
        changes["faults"] = replace(params.faults, h=values["h"])
    shown = ", ".join(f"{n} {v:.4g}" for n, v in values.items())
    logger.info(
        f"[design] from the plant's time scale τ = {tau:.4g} ({fm.system.time_unit}): {shown}"
    )
    return replace(params, **changes), {"tau": tau, "from_plant": values}


def resolve_noise_weights(params: DesignParameters) -> tuple[DesignParameters, dict]:
    """``noise_levels``: the declared levels, or the unit weights (said) when none were given.

    Parameters
    ----------
    params : DesignParameters
        The design parameters.

    Returns
    -------
    tuple[DesignParameters, dict]
        The parameters resolved, and the record for design.json.
    """
    levels = params.noise_levels
    if levels == SCENARIO_NOISE:
        logger.info("[design] noise weights: no scenario's noise levels were given (spfs design and spfs "
            "run fill them in from the design file's scenario): ṽ per unit")  # fmt: skip
        return replace(params, noise_levels=UNIT_NOISE), {
            "requested": SCENARIO_NOISE,
            "used": UNIT_NOISE,
        }
    if levels == UNIT_NOISE:
        return params, {"requested": UNIT_NOISE, "used": UNIT_NOISE}
    off = [f"{k} {i}" for k, v in levels.items() for i, s in enumerate(v) if s == 0]
    free = f"; no noise channel on {', '.join(off)}" if off else ""
    logger.info(f"[design] noise weights: per unit of the declared levels, process "
        f"{list(levels['process'])}, measurement {list(levels['measurement'])}{free}")  # fmt: skip
    return params, {"requested": levels, "used": levels, "noise_free": off}


def condition_counts(fm: FuzzyModel, params: DesignParameters, corners: int | None = None
                     ) -> tuple[int, dict[str, int]]:  # fmt: skip
    """``(corners, {gains: vertex conditions of Step II})`` for PDC, common and the design's own
    (``corners``: the count of scheduling corners, when the caller has it).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    corners : int, optional
        The scheduling corners, when already counted.

    Returns
    -------
    tuple[int, dict[str, int]]
    """
    if corners is None:
        corners = scheduling_grid(fm, params).corners.shape[0]
    kinds = {"pdc", "common", params.gain_scheduling} - {AUTO_GAINS}
    return corners, {g: len(plant_gain_conditions(fm.n_rules, corners, g, params.memberships)[1])
                     for g in kinds}  # fmt: skip


def resolve_gain_scheduling(fm: FuzzyModel, params: DesignParameters, *,
                            corners: int | None = None
                            ) -> tuple[DesignParameters, dict | None]:  # fmt: skip
    """``gain_scheduling = "auto"``: PDC up to :data:`GAIN_CONDITIONS_LIMIT` vertex conditions of
    Step II, common gains beyond (the record for ``diagnostics.gain_scheduling``; None when the
    parameters name the gains).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    corners : int, optional
        The scheduling corners, when already counted.

    Returns
    -------
    tuple[DesignParameters, dict | None]
    """
    if params.gain_scheduling != AUTO_GAINS:
        return params, None
    corners, count = condition_counts(fm, params, corners)
    used = "pdc" if count["pdc"] <= GAIN_CONDITIONS_LIMIT else "common"
    logger.info(f"[design] gains 'auto': {used}" + (
        f" ({count['pdc']} vertex conditions)" if used == "pdc" else
        f": PDC would need {count['pdc']} vertex conditions (more than {GAIN_CONDITIONS_LIMIT}; the "
        f"memory and time of Step II grow with them), common gains {count['common']}; "
        "gains = 'pdc' asks for it anyway"))  # fmt: skip
    record = {"requested": AUTO_GAINS, "used": used, "conditions": count, "corners": corners}
    return replace(params, gain_scheduling=used), record


@dataclass(frozen=True)
class Scheduling:
    """The box of the scheduling variables and its corners, at which the vertex models (8) are
    evaluated (one plant state per corner).

    Attributes
    ----------
    variables : tuple of str
        The states some rule matrix depends on.
    box : dict
        Their box: the design's ``scheduling_bounds``, else the region's.
    extra : dict
        Given bounds of states only the plant–observer mismatch needs.
    corners : ndarray, shape (2^q, q)
    points : ndarray, shape (2^q, n)
        The plant state at each corner (the other states at the nominal point).
    """

    variables: tuple[str, ...]
    box: dict
    extra: dict
    corners: np.ndarray
    points: np.ndarray

    @property
    def bounds(self) -> dict:
        """The box with the extra bounds: where the certificate is checked."""
        return {**self.box, **self.extra}


def scheduling_grid(fm: FuzzyModel, params: DesignParameters) -> Scheduling:
    """The design's :class:`Scheduling` (its ``scheduling_bounds`` and ``memberships``).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.

    Returns
    -------
    Scheduling
    """
    variables = scheduling_variables(fm)
    box, extra = split_bounds(fm, params.scheduling_bounds, params.memberships, variables)
    corners = scheduling_corners(variables, box)
    return Scheduling(variables, box, extra, corners, corner_states(fm, variables, corners))


@dataclass(frozen=True)
class Posed:
    """The data of Steps I (31)-(32) and II (33)-(35), in the coordinates they are solved in:
    normalised (``scaling = "auto"``, :mod:`toolbox.synthesis.scaling`) or the plant's own."""

    rules: AugmentedRules
    weights: Weights
    kappa: float
    mismatch: JacobianBox | None
    compensation: np.ndarray | None
    params: DesignParameters  # the rates (decay, observer disk) in the solve's time unit


@dataclass(frozen=True)
class ResolvedDesign:
    """The design parameters and the plant, resolved once (:func:`resolve_design`).

    Attributes
    ----------
    requested : dict
        The parameters as they were asked for (``DesignParameters.to_dict``).
    params : DesignParameters
        Every rate and time a number in the model's time unit, the fault leak, the noise
        weights and the gain scheduling resolved.
    scheduling : Scheduling
    rules : AugmentedRules
        The vertex models (8) with the design's fault models, in the plant's units.
    compensation : ndarray or None
        Π of the matched compensation G_i = B_i Π.
    kappa : float
        κ of (31): the jump term and the Step-I decay.
    weights : Weights
        The certificate's weights (15), in the plant's units.
    mismatch : JacobianBox or None
        The plant–observer mismatch box; None when they share memberships.
    similarity : Similarity or None
        The plant's scales, when the design is normalised.
    posed : Posed
        Steps I and II's data in their coordinates.
    record : dict
        The entries of ``design.json``'s ``diagnostics`` the resolution writes.
    """

    requested: dict
    params: DesignParameters
    scheduling: Scheduling
    rules: AugmentedRules
    compensation: np.ndarray | None
    kappa: float
    weights: Weights
    mismatch: JacobianBox | None
    similarity: Similarity | None
    posed: Posed
    record: dict

    @property
    def box(self) -> dict:
        """The scheduling box with the mismatch's extra bounds."""
        return self.scheduling.bounds


def resolve_design(fm: FuzzyModel, params: DesignParameters) -> ResolvedDesign:
    """Resolve every parameter the design takes from the plant, and everything Steps I and II
    use, once, in the order of the module docstring.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2).
    params : DesignParameters
        As asked for.

    Returns
    -------
    ResolvedDesign

    Raises
    ------
    SynthesisError
        A marginal fault mode without a remedy (6)-(7), or a vertex model (8) that fails
        the PBH test.
    """
    requested = params.to_dict()  # what was asked for: `spfs run` reuses a design by it
    grid = scheduling_grid(fm, params)
    probe = _probe_rules(fm, params, grid)
    sim = _similarity(fm, probe, grid)
    params, clock = model_time(fm, params, similarity=sim)
    params, leak = resolve_fault_leak(fm, params, rules=probe, similarity=sim)
    params, noise = resolve_noise_weights(params)
    params, gains = resolve_gain_scheduling(fm, params, corners=grid.corners.shape[0])
    record = _prechecks(fm, params, grid)
    record.update(requested=requested, time_unit=clock, fault_leak=leak, noise_weights=noise)
    if gains is not None:
        record["gain_scheduling"] = gains
    sysm = fm.system
    rules = with_fault_models(probe, params.leaky_faults, sysm.n_actuator_faults,
                              sysm.n_sensor_faults)  # fmt: skip
    compensation = _compensation(rules, params, sysm.n_actuator_faults, record)
    similarity = sim if params.scaling == "auto" else None
    weights = certificate_weights(fm, params, rules, similarity)
    kappa = _kappa(fm, params, grid)
    mismatch = _mismatch_box(fm, params.memberships, grid.bounds, record)
    plant = Posed(rules, weights, kappa, mismatch, compensation, params)
    posed = plant if similarity is None else _normalised(fm, plant, similarity, record)
    return ResolvedDesign(requested, params, grid, rules, compensation, kappa, weights, mismatch,
                          similarity, posed, record)  # fmt: skip


def _prechecks(fm: FuzzyModel, params: DesignParameters, grid: Scheduling) -> dict:
    """The fault modes (6)-(7) and the PBH test of every vertex model (rule × corner)."""
    faults = params.leaky_faults
    record = {
        "fault_modes": fault_mode_diagnostics(params.faults, params.leaks, params.fault_treatment),
        "fault_treatment": params.fault_treatment,
    }
    for (k, v), lk in zip(record["fault_modes"].items(), params.leaks, strict=True):
        memory = fault_memory(v)
        logger.info(f"[design] {k} fault model: Σ = {v['sum']:.3f}, slowest mode {v['slowest_mode']:+.3f}"
            f" → {v['slowest_mode_with_leak']:+.3f} with leak {lk:g}"
            + ("" if memory is None else f": it forgets a constant {k} fault with time constant "
               f"{memory:.3g}, so slower {k} faults are not estimated"))  # fmt: skip
    vertex_checks = [c for x in grid.points for c in structural_checks(fm, faults, point=x)]
    record["pbh"] = checks = summarize(vertex_checks)
    needed = blocking_failures(vertex_checks, params.matched)
    if needed:
        what = ("the plant (A, B) and the augmented (Ā, C̄)" if params.matched
                else "the augmented system (8)")  # fmt: skip
        raise SynthesisError(f"{what} fail the PBH test at some vertex: " + "; ".join(needed[:3]))
    logger.info(f"[design] PBH: all {checks['rules']} vertex models (rules × corners) "
        + ("stabilisable on x and detectable on x̄ (matched compensation)" if params.matched
           else "stabilisable and detectable"))  # fmt: skip
    return record


def _compensation(
    rules: AugmentedRules, params: DesignParameters, n_fa: int, record: dict
) -> np.ndarray | None:
    """Π of the matched compensation G_i = B_i Π, when the design asks for it."""
    if not params.matched:
        return None
    compensation = matched_input_map(rules, n_fa)
    record["compensation"] = {"Pi": compensation.tolist()}
    shown = (np.round(compensation, 12) + 0.0).tolist()  # + 0.0: no "-0.0" in the log
    logger.info(f"[design] matched compensation: G_i = B_i Π at every vertex, Π = {shown}")
    return compensation


def _kappa(fm: FuzzyModel, params: DesignParameters, grid: Scheduling) -> float:
    """κ of (31): the jump term (1 + L_poi)² − 1 of the Itô–Lévy generator and the decay."""
    sysm = fm.system
    L_poi = lipschitz_constants(sysm)["o"].upper
    kappa = sysm.jump_intensity * ((1 + L_poi) ** 2 - 1) / 2 + params.step1_decay
    logger.info(f"[design] scheduling {list(grid.variables)} on {grid.box}: "
        f"{grid.corners.shape[0]} corners; L_poi = {L_poi:g}, κ = {kappa:.4g}")  # fmt: skip
    _corners, count = condition_counts(fm, params, grid.corners.shape[0])
    mine = count[params.gain_scheduling]
    logger.info(f"[design] {mine} vertex conditions in Step II"
        + (f" (gains 'common' would need {count['common']}: the memory and time of a solve "
           "grow with them)" if mine > 4 * count["common"] else ""))  # fmt: skip
    return kappa


def _mismatch_box(fm: FuzzyModel, memberships: str, box: dict, record: dict) -> JacobianBox | None:
    """The Jacobian box of the plant–observer mismatch (:mod:`toolbox.synthesis.mismatch`)."""
    if memberships != "independent":
        record["memberships"] = {"mode": "shared", "covers_running_loop": False}
        logger.info("[design] memberships shared by plant and observer: the certificate does not cover "
            "the loop that runs, which schedules the observer on x̂")  # fmt: skip
        return None
    jb = jacobian_box(fm, box)
    record["memberships"] = {"mode": "independent", "covers_running_loop": True, **jb.to_dict()}
    widths = ", ".join(f"∂{k}{i}/∂{fm.system.state_names[j]} ± {r:.3g}"
                       for k, i, j, r in jb.channels[:6])  # fmt: skip
    logger.info(f"[design] plant at x, observer at x̂: Jacobian box of the {jb.source} model"
        + (" with g(x)u" if jb.inputs else "")
        + f", {len(jb.channels)} uncertain entries" + (f" ({widths})" if widths else ""))  # fmt: skip
    names = fm.system.input_names
    varying = [names[k] for k in varying_inputs(fm)]
    if jb.inputs:
        logger.info("[design]   input mismatch (g(x) − g(x̂))u bounded by the declared input ranges "
            + ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]" for k, (lo, hi) in jb.inputs.items())
            + ": the certificate holds while the command stays in them")  # fmt: skip
    elif varying:
        missing = [k for k in varying if k not in fm.system.input_bounds]
        logger.info(f"[design]   input mismatch (g(x) − g(x̂))u of {varying} through the full range of g "
            f"times |u|; declaring input_bounds for {missing} in the model bounds it by the "
            "slope of g instead")  # fmt: skip
    return jb


def _normalised(fm: FuzzyModel, plant: Posed, sim: Similarity, record: dict) -> Posed:
    """Steps I and II's data in the normalised coordinates of ``sim``, logged and recorded."""
    sysm, params = fm.system, plant.params
    disk = params.observer_disk
    work = replace(params, step1_decay=sim.rate(params.step1_decay),
                   observer_disk=None if disk is None else tuple(sim.rate(v) for v in disk))  # fmt: skip
    record["scaling"] = scaling = sim.to_dict(sysm.state_names, sysm.input_names)
    states = ", ".join(f"{k} {v:.3g}" for k, v in scaling["states"].items())
    inputs = ", ".join(f"{k} {v:.3g}" for k, v in scaling["inputs"].items())
    logger.info(f"[design] scaling: states {states}; inputs {inputs}; outputs "
        f"{', '.join(f'{v:.3g}' for v in sim.y)}; time unit {sim.tau:.3g}")  # fmt: skip
    return Posed(sim.rules(plant.rules), sim.weights(plant.weights), sim.rate(plant.kappa),
                 sim.mismatch(plant.mismatch), sim.compensation(plant.compensation), work)  # fmt: skip
