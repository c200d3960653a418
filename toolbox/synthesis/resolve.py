"""The design parameters resolved from the plant, once, before Steps I and II.

What a design file may leave to the toolbox is resolved here, in this order, each recorded
in ``design.json`` (``diagnostics``): the rates and times in the model's time unit and from
the plant's time scale (:func:`model_time`), the fault leak (:func:`resolve_fault_leak`),
the noise weights (:func:`resolve_noise_weights`) and the gain scheduling
(:func:`resolve_gain_scheduling`). :func:`resolve_parameters` applies all four.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from toolbox.augmented.faults import FaultModelSpec, smoothed_fault_matrix
from toolbox.augmented.structure import constant_fault_visibility
from toolbox.augmented.vertices import (
    augmented_rules,
    corner_states,
    plant_gain_conditions,
    scheduling_corners,
    scheduling_variables,
)
from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.synthesis.certificate import split_bounds
from toolbox.synthesis.parameters import (
    AUTO_GAINS,
    AUTO_LEAK,
    GAIN_CONDITIONS_LIMIT,
    PLANT_TIME_DEFAULTS,
    SCENARIO_NOISE,
    UNIT_NOISE,
    DesignParameters,
)
from toolbox.synthesis.scaling import plant_similarity

__all__ = ["DEFAULT_LEAK", "VISIBLE", "Resolution", "fault_memory", "fault_mode_diagnostics",
           "in_model_time", "model_time", "plant_time_scale", "resolve_fault_leak",
           "resolve_gain_scheduling", "resolve_noise_weights", "resolve_parameters",
           "resolve_time_scale"]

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
    """How long a leaked fault model remembers a constant fault: 1/|λ| of its slowest mode.

    ``mode`` is one entry of :func:`fault_mode_diagnostics`; the time is the model's. None for
    an exact model, which keeps a constant fault for ever (integral action).
    """
    fast = mode["slowest_mode_with_leak"]
    return None if fast >= -1e-12 else 1.0 / abs(fast)

def resolve_fault_leak(fm: FuzzyModel, params: DesignParameters, log=print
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
    exact = replace(params, fault_leak=1.0)
    box = split_bounds(fm, exact, scheduling_variables(fm))[0]
    rules = augmented_rules(fm, exact.leaky_faults, _vertex_points(fm, exact))
    sim = plant_similarity(rules, sysm.state_names, {**sysm.region.bounds, **box},
                           sysm.n_actuator_faults, sysm.n_sensor_faults)  # fmt: skip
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
    log(f"[design] fault leak (auto): {text}" + (f" ({tried})" if tried else "")
        + (f"; leaked: {reason}" if leaked else ""))  # fmt: skip
    record = {
        "requested": AUTO_LEAK,
        "used": list(pair),
        "visibility": seen,
        "leaked_because": leaked,
    }
    return replace(params, fault_leak=pair), record

def in_model_time(params: DesignParameters, seconds: float, label: str = "s", log=print
                  ) -> tuple[DesignParameters, dict]:  # fmt: skip
    """The design parameters' rates and times, given in seconds, in the model's time unit.

    Rates (the Step-I decay σ, the observer disk (q, r), A_r, B_r and the virtual
    A_v of (12)) are multiplied by the seconds per unit, times (the smoothing step
    h of (6)-(7)) divided by it. A model in seconds is returned unchanged. The
    ``kalman_noise`` intensities are taken in the model's unit as given.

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
    log(f"[design] time unit {label} ({seconds:g} s): decay {out.step1_decay}, disk "
        f"{out.observer_disk}, smoothing step h {out.faults.h} in the model's unit")  # fmt: skip
    return out, record

def model_time(fm: FuzzyModel, params: DesignParameters, log=print) -> tuple[DesignParameters, dict]:
    """Every rate and time of the design as a number in the model's time unit.

    Numbers, given in seconds, are converted (:func:`in_model_time`); those left at
    ``"plant"`` (:data:`~toolbox.synthesis.parameters.PLANT_TIME`, the defaults) are
    taken from the plant's time scale τ (:func:`resolve_time_scale`). :func:`design`
    starts here, and so does a condition built by hand from the defaults (the baseline takes
    a design's parameters, already in model time, and resolves only the ``"plant"`` ones).

    Returns
    -------
    (DesignParameters, dict)
        The parameters, and ``diagnostics.time_unit`` with its ``time_scale``.
    """
    params, clock = in_model_time(params, fm.system.seconds_per_unit, fm.system.time_unit, log)
    params, clock["time_scale"] = resolve_time_scale(fm, params, log)
    return params, clock

def plant_time_scale(fm: FuzzyModel, params: DesignParameters) -> float:
    """τ, the plant's time scale in its own time unit: 1 / its fastest rate.

    The time unit of the automatic scaling (:func:`toolbox.synthesis.scaling.plant_similarity`),
    from the plant block of the vertex models; the fault models do not enter it.
    """
    sysm = fm.system
    box = split_bounds(fm, params, scheduling_variables(fm))[0]
    probe = FaultModelSpec(params.faults.alpha, params.faults.beta, h=1.0)  # h does not enter τ
    rules = augmented_rules(fm, probe, _vertex_points(fm, params))
    sim = plant_similarity(rules, sysm.state_names, {**sysm.region.bounds, **box},
                           sysm.n_actuator_faults, sysm.n_sensor_faults)  # fmt: skip
    return float(sim.tau)

def resolve_time_scale(fm: FuzzyModel, params: DesignParameters, log=print
                       ) -> tuple[DesignParameters, dict]:  # fmt: skip
    """The rates and times left at ``"plant"`` (:data:`~toolbox.synthesis.parameters.PLANT_TIME`),
    from the plant's time scale τ (:func:`plant_time_scale`).

    The Step-I decay σ, the observer disk (q, r), A_r, B_r of (11), A_v of (12) and the
    smoothing step h of (6)-(7) are
    :data:`~toolbox.synthesis.parameters.PLANT_TIME_DEFAULTS` per τ. The same plant on a
    time scale 1000× slower or faster then gets the same design (docs/synthesis.md);
    defaults in seconds made Step I infeasible on the slow one.

    Returns
    -------
    (DesignParameters, dict)
        The parameters with numbers in the model's time unit, and ``diagnostics.time_scale``:
        τ and the values taken from it.
    """
    names = params.time_scaled
    if not names:
        return params, {"tau": None, "from_plant": {}}
    tau = plant_time_scale(fm, params)
    k = PLANT_TIME_DEFAULTS
    values = {name: (k[name] * tau if name == "h" else k[name] / tau) for name in names}
    changes = {n: v for n, v in values.items() if n not in ("observer_disk", "h")}
    if "observer_disk" in values:
        changes["observer_disk"] = (values["observer_disk"], values["observer_disk"])
    if "h" in values:
        changes["faults"] = replace(params.faults, h=values["h"])
    shown = ", ".join(f"{n} {v:.4g}" for n, v in values.items())
    log(f"[design] from the plant's time scale τ = {tau:.4g} ({fm.system.time_unit}): {shown}")
    return replace(params, **changes), {"tau": tau, "from_plant": values}

def resolve_noise_weights(params: DesignParameters, log) -> tuple[DesignParameters, dict]:
    """``noise_levels``: the declared levels, or the unit weights (said) when none were given."""
    levels = params.noise_levels
    if levels == SCENARIO_NOISE:
        log("[design] noise weights: no scenario's noise levels were given (spfs design and spfs "
            "run fill them in from the design file's scenario): ṽ per unit")  # fmt: skip
        return replace(params, noise_levels=UNIT_NOISE), {
            "requested": SCENARIO_NOISE,
            "used": UNIT_NOISE,
        }
    if levels == UNIT_NOISE:
        return params, {"requested": UNIT_NOISE, "used": UNIT_NOISE}
    off = [f"{k} {i}" for k, v in levels.items() for i, s in enumerate(v) if s == 0]
    free = f"; no noise channel on {', '.join(off)}" if off else ""
    log(f"[design] noise weights: per unit of the declared levels, process "
        f"{list(levels['process'])}, measurement {list(levels['measurement'])}{free}")  # fmt: skip
    return params, {"requested": levels, "used": levels, "noise_free": off}

def _condition_counts(fm: FuzzyModel, params: DesignParameters) -> tuple[int, dict[str, int]]:
    """``(corners, {gains: vertex conditions of Step II})`` for PDC, common and the design's own."""
    variables = scheduling_variables(fm)
    box, _extra = split_bounds(fm, params, variables)
    corners = scheduling_corners(variables, box).shape[0]
    kinds = {"pdc", "common", params.gain_scheduling} - {AUTO_GAINS}
    return corners, {g: len(plant_gain_conditions(fm.n_rules, corners, g, params.memberships)[1])
                     for g in kinds}  # fmt: skip

def resolve_gain_scheduling(fm: FuzzyModel, params: DesignParameters, log=print
                            ) -> tuple[DesignParameters, dict | None]:  # fmt: skip
    """``gain_scheduling = "auto"``: PDC up to :data:`GAIN_CONDITIONS_LIMIT` vertex conditions of
    Step II, common gains beyond (the record for ``diagnostics.gain_scheduling``; None when the
    parameters name the gains)."""
    if params.gain_scheduling != AUTO_GAINS:
        return params, None
    corners, count = _condition_counts(fm, params)
    used = "pdc" if count["pdc"] <= GAIN_CONDITIONS_LIMIT else "common"
    log(f"[design] gains 'auto': {used}" + (
        f" ({count['pdc']} vertex conditions)" if used == "pdc" else
        f": PDC would need {count['pdc']} vertex conditions (more than {GAIN_CONDITIONS_LIMIT}; the "
        f"memory and time of Step II grow with them), common gains {count['common']}; "
        "gains = 'pdc' asks for it anyway"))  # fmt: skip
    record = {"requested": AUTO_GAINS, "used": used, "conditions": count, "corners": corners}
    return replace(params, gain_scheduling=used), record

def _vertex_points(fm: FuzzyModel, params: DesignParameters) -> np.ndarray:
    """The states at which the vertex models are evaluated: one per scheduling corner."""
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, split_bounds(fm, params, variables)[0])
    return corner_states(fm, variables, corners)


@dataclass(frozen=True)
class Resolution:
    """The design parameters as resolved (:func:`resolve_parameters`), and what was done.

    Attributes
    ----------
    requested : dict
        The parameters as they were asked for (``DesignParameters.to_dict``).
    params : DesignParameters
        Every rate and time a number in the model's time unit, the fault leak, the noise
        weights and the gain scheduling resolved.
    record : dict
        ``time_unit``, ``fault_leak``, ``noise_weights`` and, when it was ``"auto"``,
        ``gain_scheduling``: the entries of ``diagnostics``.
    """

    requested: dict
    params: DesignParameters
    record: dict


def resolve_parameters(fm: FuzzyModel, params: DesignParameters, log=print) -> Resolution:
    """Resolve every parameter the design may take from the plant, once, in the design's order.

    Parameters
    ----------
    fm : FuzzyModel
    params : DesignParameters
        As asked for.
    log : callable

    Returns
    -------
    Resolution
    """
    requested = params.to_dict()  # what was asked for: `spfs run` reuses a design by it
    params, clock = model_time(fm, params, log)
    params, leak = resolve_fault_leak(fm, params, log)
    params, noise = resolve_noise_weights(params, log)
    params, gains = resolve_gain_scheduling(fm, params, log)
    record = {"time_unit": clock, "fault_leak": leak, "noise_weights": noise}
    if gains is not None:
        record["gain_scheduling"] = gains
    return Resolution(requested, params, record)
