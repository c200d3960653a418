"""The toolbox's own exception hierarchy.

Every error raised for a user mistake derives from :class:`ToolboxError`, so
callers can catch one class; the SOS engine (:mod:`toolbox.sos`), a library
on its own, raises :class:`SOSError`, re-exported here. :data:`USER_ERRORS`
holds both. Messages say what was wrong, where, and what to
do about it.
"""

from __future__ import annotations

from toolbox.sos.errors import (
    BilinearError,
    InfeasibleConstraintError,
    NonPolynomialError,
    SolverProcessError,
    SOSError,
    UnknownIndeterminateError,
)

__all__ = [
    "USER_ERRORS",
    "BilinearError",
    "ConfigError",
    "FactorizationError",
    "FuzzyModelError",
    "InfeasibleConstraintError",
    "InfeasibleDesignError",
    "ModelError",
    "NonAffineError",
    "NonPolynomialError",
    "RegionError",
    "SOSError",
    "SchemaError",
    "SolverFailureError",
    "SolverProcessError",
    "SynthesisError",
    "ToolboxError",
    "UnboundedAtomError",
    "UnknownIndeterminateError",
    "UnverifiedDesignError",
]


class ToolboxError(Exception):
    """Base class of every error the toolbox raises on purpose."""


class ModelError(ToolboxError):
    """A :class:`~toolbox.model.system.StochasticSystem` is malformed (dimensions, symbols, values)."""


class NonAffineError(ModelError):
    """A model term is not affine in the input or in a fault signal, as plant (1) requires."""


class RegionError(ModelError):
    """The modelling region is empty, inverted, non-finite or misses a state it must bound."""


class FuzzyModelError(ToolboxError):
    """The polynomial fuzzy model (2)-(3) cannot be built from the system as given."""


class FactorizationError(FuzzyModelError):
    """A term cannot be written as A(x)x (it does not vanish at the origin, or an override is wrong)."""


class UnboundedAtomError(FuzzyModelError):
    """A non-polynomial atom is unbounded on the region, or depends on a state with no bounds."""


class ConfigError(ToolboxError):
    """A design file (design.toml) has an unknown key or a bad value; the message names it."""


class SchemaError(ToolboxError):
    """A saved artefact (model.json, design.json, ...) does not match its documented schema."""


class SynthesisError(ToolboxError):
    """The design (Steps I and II of Theorem 3) cannot be set up or did not succeed."""


class InfeasibleDesignError(SynthesisError):
    """The design conditions have no solution for the requested parameters.

    Attributes
    ----------
    step : str
        ``"I"`` or ``"II"``.
    smallest_rho : float or None
        The smallest feasible attenuation level, when it was computed.
    """

    def __init__(self, message: str, step: str = "", smallest_rho: float | None = None):
        super().__init__(message)
        self.step = step
        self.smallest_rho = smallest_rho


class SolverFailureError(SynthesisError):
    """The conic solver stopped without a usable answer (numerical trouble, iteration limit)."""


class UnverifiedDesignError(SynthesisError):
    """A solution was returned but its certificate or the sampled check does not hold."""


#: Every exception the toolbox raises on purpose: catch this tuple.
USER_ERRORS: tuple[type[Exception], ...] = (ToolboxError, SOSError)
