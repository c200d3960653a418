"""The data a design's certificate is for: the weights of (15) and the box it is checked on.

The design (:mod:`toolbox.synthesis.design`) builds these once for Steps I and II; a
loaded design (:meth:`toolbox.synthesis.record.Design.load`), the worst-case test and the
baseline rebuild the same data from the design's own record, so every check of a
certificate weighs what the design weighed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from toolbox.augmented.closed_loop import disturbance_matrices
from toolbox.augmented.reference import extended_reference
from toolbox.augmented.vertices import corner_states, scheduling_box
from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.synthesis.conditions import NoiseFloor, Weights, performance_weight
from toolbox.synthesis.mismatch import jacobian_states
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.scaling import Similarity

__all__ = [
    "certificate_weights",
    "declared_noise",
    "design_weights",
    "noise_floor",
    "scheduling_points",
    "split_bounds",
]


def design_weights(
    fm: FuzzyModel, params: DesignParameters, N: int, n_fa: int, n_fs: int
) -> Weights:
    """The performance data of (15) and the reference model (12) of a design, in x̃ coordinates.

    ``N``, ``n_fa``, ``n_fs``: sizes of x̄ and of the fault chains (:class:`AugmentedRules`).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    N : int
        Size of x̄.
    n_fa : int
        Samples in the actuator-fault chain.
    n_fs : int
        Samples in the sensor-fault chain.

    Returns
    -------
    Weights
    """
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
            floor=noise_floor(fm, N, n),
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
        floor=noise_floor(fm, N, N),
    )


def noise_floor(fm: FuzzyModel, N: int, n_tracked: int) -> NoiseFloor | None:
    """The plant's additive noise ``h(0)``, ``o(0)`` on ``x̃ = [x̄_r; x̄; e]``, or None.

    The noise enters the plant rows of x̄ and, since the observer does not see it, of
    ``e = x̄ − x̂`` with the same sign (:class:`toolbox.synthesis.conditions.NoiseFloor`).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    N : int
        Size of x̄.
    n_tracked : int
        Size of the tracked block x̄_r.

    Returns
    -------
    NoiseFloor | None
    """
    sysm = fm.system
    if not sysm.has_noise_floor:
        return None
    n = sysm.n_states

    def on_loop(v):
        out = np.zeros(2 * n_tracked + N)
        out[n_tracked : n_tracked + n] = v
        out[2 * n_tracked : 2 * n_tracked + n] = v
        return out

    return NoiseFloor(on_loop(sysm.diffusion_floor), on_loop(sysm.jump_floor),
                      cross_diffusion=bool(fm.entries["H"]), cross_jump=bool(fm.entries["O"]))  # fmt: skip


def certificate_weights(
    fm: FuzzyModel, params: DesignParameters, rules, similarity: Similarity | None
) -> Weights:
    """The weights a design's certificate is for: :func:`design_weights`, per unit of the
    plant's scales when the design was normalised (``similarity``, :attr:`Design.similarity`),
    with the noise channels per unit of their declared levels (``noise_levels``).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    params : DesignParameters
        The design parameters.
    rules : AugmentedRules
        The augmented vertex models (8).
    similarity : Similarity | None
        The plant's scales when the design was normalised, else None.

    Returns
    -------
    Weights
    """
    w = design_weights(fm, params, rules.n_aug, rules.n_fa, rules.n_fs)
    w = w if similarity is None else similarity.per_unit(w)
    return declared_noise(w, params.noise_levels, fm.system.n_states, fm.system.n_outputs)


def declared_noise(w: Weights, levels, n: int, p: int) -> Weights:
    """The weights of (15) with its noise channels per unit of their declared levels.

    ṽ = [v; δ̄; n; r] (8), ṽ = Sṽ₁ (:attr:`Weights.scale`): the process noise v on
    the n plant states and the measurement noise n on the p outputs get
    ``S = σ`` from ``levels = {"process": σ_v, "measurement": σ_n}``, so ρ bounds
    the energy of the noise per unit of its standard deviation; a level 0 removes
    that channel from ṽ. The fault-rate and reference channels keep their scale.
    ``levels`` ``"unit"`` or ``"scenario"`` (none given) leaves ``w`` unchanged.

    Parameters
    ----------
    w : Weights
        The weights of (15).
    levels
        ``{"process": σ_v, "measurement": σ_n}``, or ``"unit"``.
    n : int
        Plant states.
    p : int
        Outputs.

    Returns
    -------
    Weights
    """
    if not isinstance(levels, dict):
        return w
    sv, sn = (np.asarray(levels[k], dtype=float) for k in ("process", "measurement"))
    if sv.size != n or sn.size != p:
        raise SynthesisError(
            f"noise_levels: process has {sv.size} entries and measurement {sn.size}; the plant "
            f"has {n} states and {p} outputs"
        )
    N = w.D1.shape[0]
    scale = np.ones(w.n_disturbance) if w.scale is None else w.scale.copy()
    scale[:n], scale[N : N + p] = sv, sn
    return replace(w, scale=scale)


def split_bounds(fm: FuzzyModel, bounds: dict | None, memberships: str, variables
                 ) -> tuple[dict, dict]:  # fmt: skip
    """The scheduling box, and the given bounds of states only the mismatch needs (the
    Jacobian of f or c depends on them, no rule matrix does).

    ``bounds`` and ``memberships`` are the design's ``scheduling_bounds`` and ``memberships``.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    bounds : dict | None
        The design's ``scheduling_bounds``.
    memberships : str
        The design's ``memberships``.
    variables
        The scheduling variables (:func:`~toolbox.augmented.vertices.scheduling_variables`).

    Returns
    -------
    tuple[dict, dict]
        The scheduling box, and the bounds only the mismatch needs.
    """
    given = dict(bounds or {})
    needed = set(jacobian_states(fm)) if memberships == "independent" else set()
    extra = {k: tuple(float(b) for b in v) for k, v in given.items()
             if k not in variables and k in needed}  # fmt: skip
    box = scheduling_box(fm, {k: v for k, v in given.items() if k not in extra})
    return box, extra


def scheduling_points(fm: FuzzyModel, scheduling: dict) -> np.ndarray:
    """The vertex states of a design's record ``scheduling`` (``variables``, ``corners``):
    one plant state per corner of its scheduling box, as Step II evaluated them.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    scheduling : dict
        The record's ``scheduling``.

    Returns
    -------
    ndarray
        (V, n) plant states.
    """
    variables = tuple(scheduling["variables"])
    corners = np.asarray(scheduling["corners"], dtype=float).reshape(
        len(scheduling["corners"]), len(variables)
    )
    return corner_states(fm, variables, corners)
