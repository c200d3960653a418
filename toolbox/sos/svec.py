"""The svec order of a symmetric block: the conic form's coordinates of a PSD cone."""

from __future__ import annotations

import numpy as np

__all__ = ["svec_pairs"]


def svec_pairs(m: int) -> np.ndarray:
    """(row, col) of each svec entry of an m×m block, in svec order; shape (m(m+1)/2, 2).

    Parameters
    ----------
    m : int
        The block's order.

    Returns
    -------
    ndarray
        (m(m+1)/2, 2) row and column indices.
    """
    lr, lc = np.tril_indices(m)  # row-major lower triangle, transposed = column-major upper
    return np.column_stack([lc, lr]).astype(np.int64)
