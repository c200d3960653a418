"""The model → gains → simulation → C workflow of a model file and its design file.

``spfs run MODEL --config design.toml --out DIR`` runs it for any plant; ``spfs agv``
is the same call with the AGV and the design file shipped with the package
(``toolbox/models/agv_design.toml``, linked from ``examples/agv/design.toml``).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from toolbox.errors import SchemaError, ToolboxError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.progress import quiet
from toolbox.simulation.scenario import Scenario
from toolbox.synthesis.parameters import SCENARIO_NOISE, DesignParameters
from toolbox.synthesis.record import Design

logger = logging.getLogger(__name__)

__all__ = ["AGV_DESIGN_FILE", "reusable_design", "scenario_for", "scenario_noise"]

#: The AGV design of the paper as a design file.
AGV_DESIGN_FILE = Path(__file__).parents[1] / "models" / "agv_design.toml"


def _factory(ref: str) -> Callable[..., Scenario]:
    from toolbox.model.loading import resolve_reference

    return resolve_reference(ref, "scenario")


def scenario_for(design: Design, horizon: float | None = None) -> Scenario:
    """The simulation scenario of a design.

    In order: the design file's ``[simulation] scenario`` and ``settings``
    (recorded in the design), the built-in AGV lane change, or
    ``make_scenario`` of the model file. ``horizon`` overrides the final time.

    Parameters
    ----------
    design : Design
        The design.
    horizon : float, optional
        The final time (s), replacing the scenario's.

    Returns
    -------
    Scenario

    Raises
    ------
    ToolboxError
        When no scenario can be found.
    """
    return _scenario(design.source or design.system.name, design.simulation, horizon)


def scenario_noise(
    params: DesignParameters, source: str, simulation: dict | None
) -> DesignParameters:
    """``noise_levels = "scenario"`` filled in with the scenario's ``v_std`` and ``n_std``.

    The scenario is the one :func:`scenario_for` gives the design (the design file's
    ``[simulation] scenario``, the AGV's lane change or the model file's
    ``make_scenario``). Without one the parameters are returned as they are, and
    ``design()`` weighs the noise per unit and says so.

    Parameters
    ----------
    params : DesignParameters
        The design parameters.
    source : str
        The model reference (``path.py:function`` or ``agv``).
    simulation : dict | None
        The design file's ``[simulation]`` table.

    Returns
    -------
    DesignParameters
        The parameters with the noise levels filled in.
    """
    if params.noise_levels != SCENARIO_NOISE:
        return params
    try:
        sc = _scenario(source, simulation, None)
    except ToolboxError as exc:
        logger.info(f"[design] noise weights: no scenario to take the noise levels from ({exc})")
        return params
    levels = {"process": np.asarray(sc.v_std, dtype=float).tolist(),
              "measurement": np.asarray(sc.n_std, dtype=float).tolist()}  # fmt: skip
    return replace(params, noise_levels=levels)


def _scenario(source: str, simulation: dict | None, horizon: float | None) -> Scenario:
    sim = simulation or {}
    settings = dict(sim.get("settings") or {})
    if horizon is not None:
        settings["horizon"] = horizon
    if sim.get("scenario"):
        ref = sim["scenario"]
    elif source == "agv":
        ref = "toolbox.models.agv_lane_change:double_lane_change"
    elif ".py:" in source:
        ref = source.rsplit(":", 1)[0] + ":make_scenario"
    else:
        raise ToolboxError(f"no scenario for model '{source}': give [simulation] scenario")
    try:
        fn = _factory(ref)
    except ToolboxError as exc:
        raise ToolboxError(
            f"{exc}; define make_scenario(**settings) returning a toolbox.simulation.scenario."
            "Scenario in the model file, or name one in [simulation] scenario"
        ) from exc
    scenario = fn(**settings)
    if not isinstance(scenario, Scenario):
        raise ToolboxError(f"{ref} returned {type(scenario).__name__}, not a Scenario")
    if not scenario.factory:
        scenario.factory, scenario.settings = ref, settings
    return scenario


def reusable_design(
    path: Path, fuzzy: FuzzyModel, parameters: DesignParameters,
    source: str = "", simulation: dict | None = None,
) -> Design | None:  # fmt: skip
    """The design.json at ``path`` if it is the design these inputs would make, else None.

    It must be valid, made for this plant (model hash) and fuzzy model (mode,
    reduction), with the same design parameters; otherwise the reason is logged. The
    parameters are compared as they were asked for (``diagnostics.requested``), with
    ``noise_levels = "scenario"`` filled in from the scenario of ``source`` and
    ``simulation`` (the model reference and the design file's ``[simulation]``), as
    the design was.

    Parameters
    ----------
    path : Path
        The design.json.
    fuzzy : FuzzyModel
        The fuzzy model (2) the design must be for.
    parameters : DesignParameters
        The design parameters asked for.
    source : str, optional
        The model reference.
    simulation : dict, optional
        The design file's ``[simulation]`` table.

    Returns
    -------
    Design | None
    """
    if not path.exists():
        return None
    try:
        d = Design.load(path, fuzzy)
    except SchemaError as exc:
        logger.info(f"[run] not reusing {path}: {exc}")
        return None
    asked = d.requested  # what was asked for, before design() resolved it
    old = d.parameters if asked is None else DesignParameters.from_dict(asked)
    with quiet():
        changed = _changed(old, scenario_noise(parameters, source, simulation))
    if changed:
        logger.info(f"[run] not reusing {path}: the design file changed {', '.join(changed)}")
        return None
    return d


def _changed(old: DesignParameters, new: DesignParameters) -> list[str]:
    """``key: old → new`` for every design parameter that differs (compared as JSON)."""
    a, b = (json.loads(json.dumps(p.to_dict())) for p in (old, new))
    return [f"{k} ({a.get(k)!r} → {b.get(k)!r})" for k in sorted(set(a) | set(b))
            if a.get(k) != b.get(k)]  # fmt: skip
