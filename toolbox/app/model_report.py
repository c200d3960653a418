"""The model stage of the pipeline: fuzzy model, checks, summary and ``model.json``.

``model.json`` (schema ``spfs.model``, version 1) is documented in
``docs/model-json.md``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.artefacts import atomic_write_json, load_artefact
from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.structure import RuleCheck, blocking_failures, structural_checks, summarize
from toolbox.fuzzy.fuzzy_model import DEFAULT_REDUCTION, FuzzyModel, polynomial_fuzzy_model
from toolbox.fuzzy.lipschitz import LipschitzBound, lipschitz_constants
from toolbox.model.system import StochasticSystem
from toolbox.progress import reports_progress
from toolbox.version import __version__

logger = logging.getLogger(__name__)

__all__ = [
    "MODEL_SCHEMA",
    "MODEL_SCHEMA_VERSION",
    "ModelStage",
    "build_model_stage",
    "load_model_json",
    "model_summary",
    "write_model_json",
]

MODEL_SCHEMA = "spfs.model"
MODEL_SCHEMA_VERSION = 1


class ModelStage:
    """Everything the model stage computes, kept together for reporting."""

    def __init__(
        self,
        fuzzy: FuzzyModel,
        exactness: dict,
        lipschitz: dict[str, LipschitzBound],
        checks: list[RuleCheck],
        faults: FaultModelSpec,
        seconds: float,
        alternative_rules: dict[str, int],
    ) -> None:
        self.fuzzy = fuzzy
        self.exactness = exactness
        self.lipschitz = lipschitz
        self.checks = checks
        self.faults = faults
        self.seconds = seconds
        self.alternative_rules = alternative_rules


@reports_progress
def build_model_stage(
    system: StochasticSystem,
    *,
    mode: str = "sector",
    reduction: str = DEFAULT_REDUCTION,
    faults: FaultModelSpec | None = None,
    n_samples: int = 10_000,
    seed: int = 0,
    log: Callable[[str], None] | None = print,
    compare_reductions: bool = True,
    **fuzzy_options: Any,
) -> ModelStage:
    """Build the fuzzy model and run every check on it, logging progress.

    Parameters
    ----------
    system : StochasticSystem
    mode, reduction : str
        See :func:`toolbox.fuzzy.fuzzy_model.polynomial_fuzzy_model`.
    faults : FaultModelSpec, optional
        Fault models for the augmented structural check (8).
    n_samples, seed : int
        Exactness check sample size and seed.
    log : callable or None
        Receives one line per step (:mod:`toolbox.progress`); None keeps it quiet.
    compare_reductions : bool
        Also build the other sector reduction, to report its rule count.
    **fuzzy_options
        Further options of :func:`toolbox.fuzzy.fuzzy_model.polynomial_fuzzy_model`.

    Returns
    -------
    ModelStage
    """
    faults = faults or FaultModelSpec()
    t0 = time.perf_counter()
    logger.info(
        f"[model] {system.name}: {system.n_states} states, {system.n_inputs} inputs, "
        f"region {system.region.to_dict()}"
    )
    fuzzy = polynomial_fuzzy_model(system, mode=mode, reduction=reduction, **fuzzy_options)
    chosen = fuzzy.reduction + (" (auto: the fewer rules)" if reduction == "auto" else "")
    logger.info(
        f"[model] {mode} mode{'' if mode != 'sector' else ', ' + chosen}: "
        f"{fuzzy.n_rules} rules from {len(fuzzy.groups)} premise group(s)"
    )
    alternatives = {}
    if mode == "sector" and compare_reductions:
        other = "box" if fuzzy.reduction == "simplex" else "simplex"
        alt = polynomial_fuzzy_model(system, mode=mode, reduction=other, **fuzzy_options)
        alternatives[other] = alt.n_rules
    logger.info(f"[model] exactness check at {n_samples} random points ...")
    exactness = fuzzy.exactness(n_samples=n_samples, seed=seed)
    if mode == "operating-points":
        exactness["at_nominal"] = nominal_error(fuzzy)
    logger.info("[model] Lipschitz bounds ...")
    lips = lipschitz_constants(system)
    logger.info("[model] PBH checks of every vertex model ...")
    checks = structural_checks(fuzzy, faults)
    return ModelStage(
        fuzzy, exactness, lips, checks, faults, time.perf_counter() - t0, alternatives
    )


def nominal_error(fuzzy: FuzzyModel) -> dict[str, float]:
    """Relative drift error per state equation at the nominal point (u = 0, f_a = 0).

    Parameters
    ----------
    fuzzy : FuzzyModel
        The fuzzy model (2) of the plant.

    Returns
    -------
    dict[str, float]
        ``{state: relative error}``.
    """
    sysm = fuzzy.system
    x0 = sysm.nominal[None, :]
    true = sysm.evaluate("f", x0, mean=True)[0, :, 0]
    approx = fuzzy.drift(x0, np.zeros((1, sysm.n_inputs)), np.zeros((1, sysm.n_actuator_faults)))[0]
    out = {}
    for k, name in enumerate(sysm.state_names):
        out[name] = (
            float(abs(approx[k] - true[k]) / abs(true[k]))
            if true[k] != 0
            else float(abs(approx[k]))
        )
    return out


def _group_dict(g) -> dict:
    return {
        "kind": g.kind,
        "labels": g.labels,
        "coordinates": [list(map(list, c)) for c in g.coordinates],
        "depends": list(g.depends),
        "vertices": g.vertices,
        "barycentric": g.barycentric,
        "plateau": g.plateau,
        "spread": g.spread(),
        "bounds": [
            {
                "lower": b.lower,
                "upper": b.upper,
                "sampled_lower": b.sampled_lower,
                "sampled_upper": b.sampled_upper,
            }
            for b in g.bounds
        ],
    }


def model_document(stage: ModelStage) -> dict[str, Any]:
    """The ``model.json`` document of a model stage.

    Parameters
    ----------
    stage : ModelStage
        The model stage (:func:`build_model_stage`).

    Returns
    -------
    dict[str, Any]
        The document (docs/model-json.md).
    """
    fm = stage.fuzzy
    sysm = fm.system
    used = fm.atoms_used()
    return {
        "schema": MODEL_SCHEMA,
        "schema_version": MODEL_SCHEMA_VERSION,
        "toolbox_version": __version__,
        "model": {
            "name": sysm.name,
            "hash": sysm.hash(),
            "states": sysm.state_names,
            "inputs": sysm.input_names,
            "actuator_faults": sysm.actuator_fault_names,
            "sensor_faults": sysm.sensor_fault_names,
            "region": sysm.region.to_dict(),
            "input_bounds": sysm.input_bounds.to_dict(),
            "nominal": sysm.nominal,
            "jump_intensity": sysm.jump_intensity,
            "terms": {k: [str(v[i]) for i in range(v.numel())] for k, v in sysm.terms().items()},
            "noise_floor": _noise_floor(sysm),
            "trim_rate": _trim_rate(sysm),
        },
        "fuzzy": {
            "mode": fm.mode,
            "reduction": fm.reduction,
            "n_rules": fm.n_rules,
            "alternative_rules": stage.alternative_rules,
            "premise_states": [sysm.state_names[j] for j in fm.premise_states],
            "atoms": [
                {
                    "index": i,
                    "key": fm.table.atoms[i].key,
                    "kind": fm.table.atoms[i].kind,
                    "depends": [sysm.state_names[j] for j in fm.table.atoms[i].depends],
                }
                for i in used
            ],
            "groups": [_group_dict(g) for g in fm.groups],
            "rules": [{"index": r.index, "vertex": list(r.vertex)} for r in fm.rules],
            "matrices": {k: [m.to_dict() for m in mats] for k, mats in fm.matrices.items()},
            "factorization": {
                k: [
                    {
                        "row": c.row,
                        "term": c.term,
                        "column": sysm.state_names[c.column],
                        "reason": c.reason,
                        "jacobian_mismatch": c.mismatch,
                        "alternatives": [sysm.state_names[a] for a in c.alternatives],
                    }
                    for c in ch
                ]
                for k, ch in fm.choices.items()
            },
        },
        "exactness": stage.exactness,
        "lipschitz": {k: v.to_dict() for k, v in stage.lipschitz.items()},
        "structure": {
            "fault_model": {
                "alpha": stage.faults.alpha,
                "beta": stage.faults.beta,
                "h": stage.faults.h,
            },
            "evaluated_at": "nominal",
            "summary": summarize(stage.checks),
            "rules": [c.to_dict() for c in stage.checks],
        },
        "seconds": stage.seconds,
    }


def write_model_json(stage: ModelStage, path: str | Path) -> Path:
    """Write ``model.json`` atomically.

    Parameters
    ----------
    stage : ModelStage
        The model stage.
    path : str | Path
        The file written.

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_json(path, model_document(stage))


def load_model_json(path: str | Path) -> dict[str, Any]:
    """Load and validate a ``model.json``.

    Parameters
    ----------
    path : str | Path
        The file.

    Returns
    -------
    dict[str, Any]
        The document.
    """
    data = load_artefact(
        path,
        MODEL_SCHEMA,
        MODEL_SCHEMA_VERSION,
        required=("model", "fuzzy", "exactness", "lipschitz", "structure"),
    )
    from toolbox.errors import SchemaError
    from toolbox.sos.polymatrix import PolyMatrix

    fuzzy = data["fuzzy"]
    try:
        n = len(data["model"]["states"])
        if len(fuzzy["rules"]) != fuzzy["n_rules"]:
            raise SchemaError(
                f"{path}: n_rules = {fuzzy['n_rules']} but {len(fuzzy['rules'])} rules listed"
            )
        for name, mats in fuzzy["matrices"].items():
            if len(mats) != fuzzy["n_rules"]:
                raise SchemaError(
                    f"{path}: matrix {name} has {len(mats)} rules, expected {fuzzy['n_rules']}"
                )
            for m in mats:
                pm = PolyMatrix.from_dict(m)
                if pm.n_vars != n:
                    raise SchemaError(
                        f"{path}: matrix {name} has {pm.n_vars} variables, expected {n}"
                    )
    except (KeyError, TypeError, ValueError) as exc:
        raise SchemaError(f"{path}: malformed 'fuzzy' section ({exc})") from exc
    return data


def _noise_floor(sysm) -> dict | None:
    """h(0), o(0) of a plant with additive noise, else None."""
    if not sysm.has_noise_floor:
        return None
    return {"diffusion": sysm.diffusion_floor.tolist(), "jump": sysm.jump_floor.tolist()}


def _trim_rate(sysm) -> dict | None:
    """ẋ* of a plant shifted to a trim (a moving frame), else None."""
    op = sysm.operating_point
    return None if op is None or op.rate is None else op.to_dict()["rate"]


def _shift_lines(sysm) -> list[str]:
    """The operating point or trim of a shifted plant, and its additive noise, when it has them."""
    lines = []
    op = sysm.operating_point
    if op is not None:
        at = ", ".join(f"{k} = {v:.6g}" for k, v in op.to_dict()["x"].items())
        inputs = ", ".join(f"{k} = {v:.6g}" for k, v in op.to_dict()["u"].items())
        lines.append(f"  shifted to x* ({at}), u* ({inputs}): states, inputs and outputs are "
                     "deviations from it")  # fmt: skip
    if op is not None and op.rate is not None:
        moving = ", ".join(
            f"{k} at {v:g}/{sysm.time_unit}" for k, v in op.to_dict()["rate"].items() if v
        )
        lines.append(f"  trim    moving frame: {moving} (deviations from x*(t) = x* + ẋ*t)")
    if sysm.has_noise_floor:
        lines.append(f"  noise   additive at the origin: h(0) = {sysm.diffusion_floor.tolist()}, "
                     f"o(0) = {sysm.jump_floor.tolist()}; ρ will bound (15) with a noise floor "
                     "c₀ (docs/synthesis.md)")  # fmt: skip
    return lines


def model_summary(stage: ModelStage) -> str:
    """Readable multi-line summary: rules, atoms with bounds, Lipschitz constants, PBH results.

    Parameters
    ----------
    stage : ModelStage
        The model stage.

    Returns
    -------
    str
    """
    fm = stage.fuzzy
    sysm = fm.system
    lines = [
        f"Model '{sysm.name}'  (hash {sysm.hash()[:12]})",
        f"  states  {', '.join(sysm.state_names)}",
        f"  inputs  {', '.join(sysm.input_names)};  f_a: {', '.join(sysm.actuator_fault_names) or '-'};"
        f"  f_s: {', '.join(sysm.sensor_fault_names) or '-'};  λ = {sysm.jump_intensity:g}",
        "  region  "
        + ", ".join(f"{k} ∈ [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in sysm.region.bounds.items()),
        *_shift_lines(sysm),
        "",
        f"Fuzzy model: {fm.mode}"
        + (f" ({fm.reduction})" if fm.mode == "sector" else "")
        + f", {fm.n_rules} rules"
        + "".join(f"; {k}: {v} rules" for k, v in stage.alternative_rules.items()),
        "  premise states: " + (", ".join(sysm.state_names[j] for j in fm.premise_states) or "-"),
    ]
    for g in fm.groups:
        lines.append(f"  group [{g.kind}] {g.n_vertices} vertices, spread {g.spread():.3f}")
        for lab, b in zip(g.labels, g.bounds, strict=False):
            lines.append(
                f"    {lab:28s} ∈ [{b.lower:.6g}, {b.upper:.6g}]"
                f"   sampled [{b.sampled_lower:.6g}, {b.sampled_upper:.6g}]"
            )
        if g.kind == "operating-points":
            lines.append(
                f"    {g.labels[0]} at {g.vertices[:, 0].tolist()} (trapezoids, plateau {g.plateau:g})"
            )
    for name, ch in fm.choices.items():
        picks = [c for c in ch if c.alternatives]
        for c in picks:
            lines.append(
                f"  factor {name}: {c.term} → column {sysm.state_names[c.column]} ({c.reason})"
            )
    lines.append("")
    lines.append("Exactness (max relative error over random points):")
    for k, v in stage.exactness.items():
        if k == "at_nominal":
            lines.append(
                "  at nominal point: " + ", ".join(f"{s} {e:.1%}" for s, e in v.items() if e)
            )
            continue
        lines.append(f"  {k:9s} {v['max_relative_error']:.3e}")
    lines.append("")
    lines.append("Lipschitz constants over the region (upper bound / sampled):")
    for k, v in stage.lipschitz.items():
        up = (
            f"{v.upper:.6g}"
            if np.isfinite(v.upper)
            else f"∞ (depends on unbounded {', '.join(v.unbounded_states)})"
        )
        lines.append(
            f"  {k:4s} {up}   sampled {v.sampled:.6g}" + ("   ← L_poi" if k == "o" else "")
        )
    s = summarize(stage.checks)
    lines.append("")
    lines.append(
        f"Structural checks at the nominal point (PBH), fault models α={stage.faults.alpha}, "
        f"β={stage.faults.beta}, h={stage.faults.h}:"
    )
    lines.append(
        f"  plain plant:      {s['plain_ok']}/{s['rules']} rules stabilisable and detectable"
    )
    for f in s["plain_failures"]:
        lines.append(f"    {f}")
    lines.append(
        f"  augmented (8):    {s['augmented_ok']}/{s['rules']} rules stabilisable and detectable"
    )
    for f in s["augmented_failures"]:
        lines.append(f"    {f}")
    # the default treatment cancels a matched f_a through u: its modes need not be reachable
    ok = sum(1 for c in stage.checks if not blocking_failures([c], matched=True))
    lines.append(
        f"  matched compensation (the default): {ok}/{s['rules']} rules with (A, B) stabilisable "
        "and (Ā, C̄) detectable; fault modes need not be reachable from u (the design "
        "checks every vertex model)"
    )
    return "\n".join(lines)
