"""The model → gains → simulation → C workflow of a model file and its design file.

``spfs run MODEL --config design.toml --out DIR`` runs it for any plant; ``spfs agv``
is the same call with the AGV and the design file shipped with the package
(``toolbox/models/agv_design.toml``, linked from ``examples/agv/design.toml``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

from .errors import SchemaError, ToolboxError
from .scenario import Scenario

__all__ = ["AGV_DESIGN_FILE", "reusable_design", "scenario_for"]

#: The AGV design of the paper as a design file.
AGV_DESIGN_FILE = Path(__file__).parent / "models" / "agv_design.toml"


def _factory(ref: str) -> Callable[..., Scenario]:
    from .user_model import load_module

    target, func = ref.rsplit(":", 1)
    module = load_module(target) if target.endswith(".py") else importlib.import_module(target)
    fn = getattr(module, func, None)
    if not callable(fn):
        raise ToolboxError(f"scenario function '{ref}' does not exist")
    return fn


def scenario_for(doc: dict, horizon: float | None = None) -> Scenario:
    """The simulation scenario of a design.

    In order: the design file's ``[simulation] scenario`` and ``settings``
    (recorded in design.json), the built-in AGV lane change, or
    ``make_scenario`` of the model file. ``horizon`` overrides the final time.

    Raises
    ------
    ToolboxError
        When no scenario can be found.
    """
    sim = doc.get("simulation") or {}
    settings = dict(sim.get("settings") or {})
    if horizon is not None:
        settings["horizon"] = horizon
    source = doc["model"].get("source", doc["model"]["name"])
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
            f"{exc}; define make_scenario(**settings) returning a toolbox.scenario.Scenario in "
            "the model file, or name one in [simulation] scenario"
        ) from exc
    scenario = fn(**settings)
    if not isinstance(scenario, Scenario):
        raise ToolboxError(f"{ref} returned {type(scenario).__name__}, not a Scenario")
    if not scenario.factory:
        scenario.factory, scenario.settings = ref, settings
    return scenario


def reusable_design(path: Path, system, log: Callable[[str], None]) -> dict | None:
    """A valid design.json at ``path`` made for ``system`` (same model hash), or None."""
    from .design import load_design_json

    if not path.exists():
        return None
    try:
        doc = load_design_json(path)
    except SchemaError as exc:
        log(f"[run] not reusing {path}: {exc}")
        return None
    if doc["model"]["hash"] != system.hash():
        log(f"[run] not reusing {path}: it was made for another model hash")
        return None
    return doc
