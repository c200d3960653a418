"""Sum-of-squares programming engine: fast sparse assembly, direct Clarabel backend,
independently verified certificates."""

from .basis import half_newton_basis, sign_symmetry_blocks
from .fallback import Fallback
from .polynomial import AffinePoly
from .program import SOSConstraint, SOSProgram, monomials_up_to
from .result import SOSResult, Verification
from .working_set import WorkingSet

__all__ = [
    "AffinePoly",
    "Fallback",
    "SOSConstraint",
    "SOSProgram",
    "SOSResult",
    "Verification",
    "WorkingSet",
    "half_newton_basis",
    "monomials_up_to",
    "sign_symmetry_blocks",
]
