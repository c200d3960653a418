"""spfs-toolbox: robust H∞ observer-based fault-tolerant tracking control of
stochastic polynomial fuzzy systems, designed by SOS programming and deployed as C."""

from .errors import (
    FactorizationError,
    FuzzyModelError,
    ModelError,
    NonAffineError,
    RegionError,
    SchemaError,
    ToolboxError,
    UnboundedAtomError,
)
from .model import Region, StochasticSystem

__version__ = "0.1.0"

__all__ = [
    "FactorizationError",
    "FuzzyModelError",
    "ModelError",
    "NonAffineError",
    "Region",
    "RegionError",
    "SchemaError",
    "StochasticSystem",
    "ToolboxError",
    "UnboundedAtomError",
    "__version__",
]
