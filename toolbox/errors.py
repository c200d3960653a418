"""The toolbox's own exception hierarchy.

Every error raised for a user mistake derives from :class:`ToolboxError`, so
callers can catch one class; the SOS engine (:mod:`toolbox.sos`), a library
on its own, raises :class:`SOSError`, re-exported here. :data:`USER_ERRORS`
holds both. Messages say what was wrong, where, and what to
do about it.
"""

from __future__ import annotations

import multiprocessing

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
    "DesignCheckError",
    "FactorizationError",
    "FuzzyModelError",
    "GuardRequiredError",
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
    "refuse_while_reimported",
    "require_type",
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


class DesignCheckError(SchemaError):
    """A design.json does not hold as recorded: it was edited after it was written (its digest
    names the sections), or its certificate fails when it is checked again on load."""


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


class GuardRequiredError(ToolboxError):
    """The toolbox was called while a worker process re-imported the user's main module.

    The toolbox's own solver processes never do that; a process pool the user made with
    the "spawn" or "forkserver" start method does, and a script without an
    ``if __name__ == "__main__":`` guard would then run its whole design again in every
    worker.
    """


def refuse_while_reimported(what: str) -> None:
    """Raise :class:`GuardRequiredError` when called during a spawned worker's start-up.

    Python re-imports the main module in each worker of a "spawn" or "forkserver"
    pool; a script that calls ``what`` at its top level would then call it again there.

    Parameters
    ----------
    what : str
        The function called (named in the message).

    Raises
    ------
    GuardRequiredError
        While :mod:`multiprocessing` starts a worker process.
    """
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise GuardRequiredError(
            f"{what} was called while a worker process started by multiprocessing re-imported "
            "your script (a process pool with the 'spawn' or 'forkserver' start method does "
            "that). Put the script's top-level code under 'if __name__ == \"__main__\":', or "
            "pass no executor: the toolbox's own solver processes need no guard"
        )


def require_type(value, kind: type | tuple[type, ...], what: str, hint: str = "") -> None:
    """Raise :class:`ToolboxError` when ``value`` is not a ``kind``: a wrong argument of the
    Python API is named, with what it should be, instead of failing deep inside.

    Parameters
    ----------
    value : object
    kind : type or tuple of types
    what : str
        The argument, as the message names it (``"toolbox.design: fm"``).
    hint : str
        How to get the right thing.
    """
    if not isinstance(value, kind):
        names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
        raise ToolboxError(
            f"{what} must be a {names}, got {type(value).__name__}" + (f"; {hint}" if hint else "")
        )


#: Every exception the toolbox raises on purpose: catch this tuple.
USER_ERRORS: tuple[type[Exception], ...] = (ToolboxError, SOSError)
