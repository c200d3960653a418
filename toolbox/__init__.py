"""spfs-toolbox: robust H∞ observer-based fault-tolerant tracking control of
stochastic polynomial fuzzy systems, designed by SOS programming and deployed as C.

The pipeline in Python, stage by stage (the paper's order)::

    import toolbox
    from toolbox.models import agv, agv_design_parameters
    from toolbox.models.agv_lane_change import double_lane_change

    plant = agv()                                     # plant (1), CasADi symbolics
    fm = toolbox.fuzzy_model(plant)                   # fuzzy model (2)-(3), exact
    d = toolbox.design(fm, agv_design_parameters())   # Theorem 3, verified
    res = toolbox.simulate(d, double_lane_change(), runs=10, seed=0)
    res.metrics(); res.plot()                         # nothing written unless asked
    import codegen; codegen.generate(d, "out/", dt=1e-3)     # C, checked against Python

Subpackages: :mod:`toolbox.model`, :mod:`toolbox.fuzzy`, :mod:`toolbox.augmented`,
:mod:`toolbox.synthesis`, :mod:`toolbox.simulation` (the stages), :mod:`toolbox.sos`
(the SOS engine, usable on its own), :mod:`toolbox.models` (example plants) and
:mod:`toolbox.app` (the ``spfs`` command line).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from toolbox.errors import (
    USER_ERRORS,
    ConfigError,
    FactorizationError,
    FuzzyModelError,
    InfeasibleDesignError,
    ModelError,
    NonAffineError,
    RegionError,
    SchemaError,
    SolverFailureError,
    SOSError,
    SynthesisError,
    ToolboxError,
    UnboundedAtomError,
    UnverifiedDesignError,
)
from toolbox.version import __version__

#: The pipeline's entry points and the modules they live in, imported on first use
#: (PEP 562): a solver's child process then imports the SOS engine alone, not the
#: simulation, the figures and python-control (about 2 s of a Step II).
_LAZY: dict[str, tuple[str, str]] = {
    "controller_iosys": ("toolbox.augmented.interop", "controller_iosys"),
    "plant_iosys": ("toolbox.augmented.interop", "plant_iosys"),
    "FuzzyModel": ("toolbox.fuzzy.fuzzy_model", "FuzzyModel"),
    "fuzzy_model": ("toolbox.fuzzy.fuzzy_model", "polynomial_fuzzy_model"),
    "load_system": ("toolbox.model.loading", "load_system"),
    "OperatingPoint": ("toolbox.model.operating_point", "OperatingPoint"),
    "deviation_model": ("toolbox.model.operating_point", "deviation_model"),
    "find_operating_point": ("toolbox.model.operating_point", "find_operating_point"),
    "Region": ("toolbox.model.system", "Region"),
    "StochasticSystem": ("toolbox.model.system", "StochasticSystem"),
    "MonteCarloResult": ("toolbox.simulation.monte_carlo", "MonteCarloResult"),
    "simulate": ("toolbox.simulation.monte_carlo", "simulate"),
    "Scenario": ("toolbox.simulation.scenario", "Scenario"),
    "design": ("toolbox.synthesis.design", "design"),
    "DesignParameters": ("toolbox.synthesis.parameters", "DesignParameters"),
    "Design": ("toolbox.synthesis.record", "Design"),
}

if TYPE_CHECKING:
    from toolbox.augmented.interop import controller_iosys, plant_iosys
    from toolbox.fuzzy.fuzzy_model import FuzzyModel
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model as fuzzy_model
    from toolbox.model.loading import load_system
    from toolbox.model.operating_point import OperatingPoint, deviation_model, find_operating_point
    from toolbox.model.system import Region, StochasticSystem
    from toolbox.simulation.monte_carlo import MonteCarloResult, simulate
    from toolbox.simulation.scenario import Scenario
    from toolbox.synthesis.design import design
    from toolbox.synthesis.parameters import DesignParameters
    from toolbox.synthesis.record import Design


#: Subpackages and modules reachable as attributes (``toolbox.synthesis.design``) after a plain
#: ``import toolbox``, as when the package imported them eagerly.
_SUBMODULES = frozenset({"app", "artefacts", "augmented", "fuzzy", "model", "models", "simulation",
                         "sos", "synthesis"})  # fmt: skip


def __getattr__(name: str):
    """An entry point of :data:`_LAZY` or a subpackage, imported on first use."""
    if name in _SUBMODULES:
        return importlib.import_module(f"toolbox.{name}")
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'toolbox' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names, the lazy ones included."""
    return sorted(set(globals()) | set(_LAZY) | _SUBMODULES)


__all__ = [
    "USER_ERRORS",
    "ConfigError",
    "Design",
    "DesignParameters",
    "FactorizationError",
    "FuzzyModel",
    "FuzzyModelError",
    "InfeasibleDesignError",
    "ModelError",
    "MonteCarloResult",
    "NonAffineError",
    "OperatingPoint",
    "Region",
    "RegionError",
    "SOSError",
    "Scenario",
    "SchemaError",
    "SolverFailureError",
    "StochasticSystem",
    "SynthesisError",
    "ToolboxError",
    "UnboundedAtomError",
    "UnverifiedDesignError",
    "__version__",
    "controller_iosys",
    "design",
    "deviation_model",
    "find_operating_point",
    "fuzzy_model",
    "load_system",
    "plant_iosys",
    "simulate",
]
