"""Why a step failed: cheap probes that each relax one setting and solve again.

When Step I (31)-(32) has no solution, the cause is usually one setting, not
the plant: a prescribed ρ whose disturbance term ``D̄D̄ᵀ/4ρ`` is too large, an
input weight R too large for the units of the input, a decay rate the plant
cannot reach, a margin ε at the scale of the plant's matrices. Each probe
relaxes exactly one of them and solves Step I again; the message then names
the settings whose relaxation restores feasibility, with the value to try.

Step II (33)-(35) gets the same treatment (:func:`step2_probes`): a prescribed
ρ, the margin, the observer disk, the performance weights, fixed (Kalman)
observer gains and, for the loop that runs, the plant–observer mismatch, one at
a time. The mismatch probe only locates the cause: shared memberships do not
certify the loop that runs.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from toolbox.errors import InfeasibleDesignError, SolverFailureError, UnverifiedDesignError

logger = logging.getLogger(__name__)

__all__ = ["Probe", "decay_note", "probe_summary", "step1_probes", "step2_probes"]


@dataclass(frozen=True)
class Probe:
    """One relaxed setting and what it did.

    Attributes
    ----------
    setting : str
        The design-file key (``"[design] rho"``, ``"[weights] R"``, ...).
    change : str
        The relaxed value, in words (``"minimised"``, ``"0.0001"``, ...).
    feasible : bool
        Whether Step I then has a solution.
    """

    setting: str
    change: str
    feasible: bool


def step1_probes(solve: Callable[..., object], settings: dict) -> list[Probe]:
    """Run Step I again with one setting relaxed at a time.

    Parameters
    ----------
    solve : callable
        ``solve(**overrides)`` runs Step I with the overrides of ``settings``
        (keys ``kappa``, ``margin``, ``performance``, ``memberships``) and raises
        :class:`~toolbox.errors.InfeasibleDesignError` when it fails.
    settings : dict
        The failed solve's ``kappa`` (with the decay rate ``decay``), ``margin``,
        ``performance`` (or None), the prescribed ``rho`` (or None) and ``memberships``
        (with ``"independent"`` the plant's vertices meet every gain: ``"shared"`` is probed).

    Returns
    -------
    list of Probe
    """
    perf, decay, rho = settings["performance"], settings["decay"], settings["rho"]
    trials: list[tuple[str, str, dict]] = []
    if perf is not None and rho is not None and np.any(perf["DD"]):
        trials.append(("[design] rho", f'"min" (or above {rho:g})',
                       {"performance": {**perf, "DD": np.zeros_like(perf["DD"])}}))  # fmt: skip
    if perf is not None:
        R = np.asarray(perf["R"])
        trials.append(("[weights] R", f"{_scalar(R) / 100:g} (R/100)",
                       {"performance": {**perf, "R": R / 100.0}}))  # fmt: skip
        trials.append(("[weights] Q_T", "Q_T/100",
                       {"performance": {**perf, "Q_half": perf["Q_half"] / 10.0}}))  # fmt: skip
    if decay > 0:
        trials.append(("[design] step1_decay", "0", {"kappa": settings["kappa"] - decay}))
    trials.append(("[design] margin", f"{settings['margin'] / 100:g} (margin/100)",
                   {"margin": settings["margin"] / 100.0}))  # fmt: skip
    if settings.get("memberships") == "independent":  # every plant vertex meets every gain
        trials.append(("[design] memberships", '"shared" (locates the cause: every plant vertex '
                       "meets every gain, scheduled on x̂; it certifies the wrong loop)",
                       {"memberships": "shared"}))  # fmt: skip
    out = []
    for setting, change, override in trials:
        try:
            solve(**override)
            ok = True
        except (InfeasibleDesignError, SolverFailureError, UnverifiedDesignError):
            ok = False
        logger.info(
            f"[design]   probe {setting} = {change}: {'feasible' if ok else 'still infeasible'}"
        )
        out.append(Probe(setting, change, ok))
    return out


#: A decay rate this many times the plant-derived default is named as the likely cause.
_FAST_DECAY = 10.0


def decay_note(decay_tau: float, tau: float, default_tau: float, unit: str) -> str:
    """A sentence naming the decay rate as the likely cause, or ``""``.

    Every probe may restore feasibility at once (cheaper inputs or a smaller
    margin buy a faster decay too); a decay far above what the plant's own
    time scale suggests is then the setting to change.

    Parameters
    ----------
    decay_tau : float
        The Step-I decay σ in units of the plant's time scale (σ·τ).
    tau : float
        τ, in the model's time unit ``unit``.
    default_tau : float
        The plant-derived default σ·τ
        (:data:`~toolbox.synthesis.parameters.PLANT_TIME_DEFAULTS`).
    unit : str
        The model's time unit.

    Returns
    -------
    str
    """
    if decay_tau <= _FAST_DECAY * default_tau:
        return ""
    return (
        f" The likely cause: step1_decay = {decay_tau / tau:.3g} per {unit} is "
        f"{decay_tau:.3g}/τ, {decay_tau / default_tau:.3g}× the plant-derived default "
        f"{default_tau:g}/τ = {default_tau / tau:.3g} per {unit} (τ = {tau:.4g} {unit}, "
        "the plant's time scale): leave step1_decay out to take it from the plant."
    )


def step2_probes(solve: Callable[..., object], settings: dict) -> list[Probe]:
    """Run Step II again with one setting relaxed at a time, at the failed solve's ρ
    (prescribed, or minimised); a prescribed ρ is itself one of the probes.

    Parameters
    ----------
    solve : callable
        ``solve(**overrides)`` runs Step II with overrides of ``rho``, ``margin``,
        ``observer_disk``, ``weights``, ``fixed_L``, ``mismatch`` and returns a result
        with ``feasible``; it may raise :class:`~toolbox.errors.SolverFailureError`.
    settings : dict
        The failed solve's ``margin``, ``observer_disk`` (or None), ``weights``,
        ``fixed`` (whether the observer gains were fixed), ``mismatch`` (or None) and
        ``prescribed`` (whether it was solved at a prescribed ρ).

    Returns
    -------
    list[Probe]
        One record per relaxed setting.
    """
    trials: list[tuple[str, str, dict]] = []
    if settings.get("prescribed"):  # the others keep the prescribed ρ
        trials.append(("[design] rho", '"min"', {"rho": None}))
    trials.append(("[design] margin", f"{settings['margin'] / 100:g} (margin/100)",
                   {"margin": settings["margin"] / 100.0}))  # fmt: skip
    if settings["observer_disk"] is not None:
        trials.append(("[design] observer_disk", "none (no pole region)", {"observer_disk": None}))
    w = settings["weights"]
    trials.append(("[weights] Q_T, Q_E", "/100", {"weights": replace(w, Q=w.Q / 100.0)}))
    if settings["fixed"]:
        trials.append(("[observer] kind", '"lmi" (gains decided by Step II)', {"fixed_L": None}))
    if settings["mismatch"] is not None:
        trials.append(("[design] memberships", '"shared" (locates the cause, certifies the wrong '
                       "loop: declare input_bounds or shrink the region instead)",
                       {"mismatch": None}))  # fmt: skip
    out = []
    for setting, change, override in trials:
        try:
            ok = bool(solve(**override).feasible)
        except SolverFailureError:
            ok = False
        logger.info(
            f"[design]   probe {setting} = {change}: {'feasible' if ok else 'still infeasible'}"
        )
        out.append(Probe(setting, change, ok))
    return out


def _scalar(R: np.ndarray) -> float:
    return float(np.max(np.diag(np.atleast_2d(R))))


def probe_summary(probes: list[Probe]) -> str:
    """One sentence: which relaxed settings restore feasibility (or that none does).

    Parameters
    ----------
    probes : list[Probe]
        The probes' records.

    Returns
    -------
    str
    """
    good = [p for p in probes if p.feasible]
    if not good:
        tried = ", ".join(p.setting for p in probes)
        return (f" Relaxing one setting at a time ({tried}) does not restore it: check the "
                "structural diagnostics above (uncontrollable modes, fault modes that need a "
                "leak) or shrink the region or scheduling box.")  # fmt: skip
    return (
        " It becomes feasible with " + "; or ".join(f"{p.setting} = {p.change}" for p in good) + "."
    )
