"""The SOS engine's own exceptions: it is a library on its own and raises only these.

:mod:`toolbox.errors` re-exports them, so a toolbox user catches
``(ToolboxError, SOSError)`` or :data:`toolbox.errors.USER_ERRORS`.
"""

from __future__ import annotations

__all__ = [
    "BilinearError",
    "InfeasibleConstraintError",
    "NonPolynomialError",
    "SOSError",
    "SolverProcessError",
    "UnknownIndeterminateError",
]


class SOSError(Exception):
    """An SOS program is malformed: non-polynomial data, unknown indeterminate, bilinear term, ..."""


class SolverProcessError(SOSError):
    """The solver's child process ended without an answer (killed, most often out of memory)."""


class NonPolynomialError(SOSError):
    """An expression given to the SOS engine is not polynomial in the indeterminates."""


class UnknownIndeterminateError(SOSError):
    """An expression uses a symbol that is not an indeterminate of the program."""


class BilinearError(SOSError):
    """A product of two expressions that both contain decision variables."""


class InfeasibleConstraintError(SOSError):
    """A constraint with no decision variables that is false as stated."""
