"""Reference model (11) and its extension (12).

``dx_r = [A_r x_r + B_r r]dt``; the extended model adds virtual states of the
fault dimensions, ``x̄_r = [x_r; x_{r,v1}; x_{r,v2}]`` with Hurwitz blocks
``A_{r,v1}, A_{r,v2}``, so that ``x̄_r`` has the dimension of the augmented
state ``x̄`` of (8) and the tracking error is simply ``x̄ − x̄_r``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.errors import ToolboxError

__all__ = ["ReferenceModel", "extended_reference"]


@dataclass(frozen=True)
class ReferenceModel:
    """Constant-matrix extended reference model (12): ``dx̄_r = Ā_r x̄_r + B̄_r r``."""

    A: np.ndarray
    B: np.ndarray

    def derivative(self, xr: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``Ā_r x̄_r + B̄_r r`` (rows of ``xr``, ``r`` may be batched).

        Parameters
        ----------
        xr : ndarray
            Reference states x̄_r, a row each.
        r : ndarray
            Reference inputs r, a row each.

        Returns
        -------
        ndarray
        """
        return np.asarray(xr) @ self.A.T + np.asarray(r) @ self.B.T

    def derivative_sx(self, xr, r):
        """:meth:`derivative` as a CasADi expression of one column ``xr``, ``r``.

        Parameters
        ----------
        xr : ca.SX
            x̄_r, a column.
        r : ca.SX
            r, a column.

        Returns
        -------
        ca.SX
        """
        import casadi as ca

        return ca.mtimes(ca.DM(self.A), xr) + ca.mtimes(ca.DM(self.B), r)


def _hurwitz(M: np.ndarray, name: str) -> None:
    eig = np.linalg.eigvals(M)
    if np.any(eig.real >= 0):
        raise ToolboxError(
            f"{name} must be Hurwitz; its eigenvalues are {np.round(eig, 6).tolist()}"
        )


def extended_reference(A_r, B_r, A_v1, A_v2) -> ReferenceModel:
    """Build Ā_r = diag(A_r, A_{r,v1}, A_{r,v2}) and B̄_r = [B_r; 0; 0] of (12).

    Parameters
    ----------
    A_r, B_r : array_like
        Reference model (11); A_r must be Hurwitz (the paper uses −2I₆, 2I₆).
    A_v1, A_v2 : array_like
        Hurwitz blocks of the virtual states, sized like F_a and F_s (the paper: −I₃).

    Returns
    -------
    ReferenceModel
        Ā_r and B̄_r of (12).
    """
    A_r, B_r, A_v1, A_v2 = (
        np.atleast_2d(np.asarray(m, dtype=float)) for m in (A_r, B_r, A_v1, A_v2)
    )
    for M, nm in ((A_r, "A_r"), (A_v1, "A_r,v1"), (A_v2, "A_r,v2")):
        if M.shape[0] != M.shape[1]:
            raise ToolboxError(f"{nm} must be square, got {M.shape}")
        _hurwitz(M, nm)
    if B_r.shape[0] != A_r.shape[0]:
        raise ToolboxError(f"B_r has {B_r.shape[0]} rows, A_r has {A_r.shape[0]}")
    n1, n2, n3 = A_r.shape[0], A_v1.shape[0], A_v2.shape[0]
    A = np.zeros((n1 + n2 + n3,) * 2)
    A[:n1, :n1] = A_r
    A[n1 : n1 + n2, n1 : n1 + n2] = A_v1
    A[n1 + n2 :, n1 + n2 :] = A_v2
    B = np.vstack([B_r, np.zeros((n2 + n3, B_r.shape[1]))])
    return ReferenceModel(A, B)
