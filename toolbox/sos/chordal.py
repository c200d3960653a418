"""Chordal decomposition of a sparse LMI: ``M ⪰ εI`` as a sum of PSD clique blocks.

For a matrix whose sparsity pattern is chordal with maximal cliques ``C_k``,
``M ⪰ 0`` holds if and only if ``M = Σ_k E_kᵀ Z_k E_k`` with ``Z_k ⪰ 0``
(Agler, Helton, McCullough and Rodman, 1988). One large PSD cone becomes
several small ones plus linear equations. That matters for interior-point
solvers whose KKT system holds one dense block per cone, of size
(n(n+1)/2)² for an n × n cone.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import SOSError
from .polynomial import AffinePoly

__all__ = ["add_chordal_psd", "check_cliques"]


def _pattern(M: AffinePoly) -> np.ndarray:
    """Entries of M that any decision variable or the constant can make nonzero."""
    r, c = M.shape
    pat = np.zeros(r * c, dtype=bool)
    for mat in M.terms.values():
        pat |= np.diff(mat.tocsr().indptr) > 0
    return pat.reshape(r, c)


def check_cliques(M: AffinePoly, cliques: Sequence[np.ndarray]) -> None:
    """Check that the cliques cover every entry M can make nonzero, and the diagonal.

    Parameters
    ----------
    M : AffinePoly
        The symmetric matrix to split.
    cliques : sequence[ndarray]
        Index arrays of the cliques.

    Raises
    ------
    SOSError
        Naming an uncovered entry.
    """
    n = M.shape[0]
    cover = np.eye(n, dtype=bool)
    for C in cliques:
        cover[np.ix_(C, C)] = True
    bad = np.argwhere(_pattern(M) & ~cover)
    if bad.size:
        i, j = bad[0]
        raise SOSError(
            f"chordal decomposition: entry ({i}, {j}) can be nonzero but no clique covers it"
        )


def _running_intersection(cliques: Sequence[np.ndarray]) -> bool:
    seen: set[int] = set()
    for k, C in enumerate(cliques):
        inter = seen & set(int(i) for i in C)
        if k and not any(inter <= set(int(i) for i in D) for D in cliques[:k]):
            return False
        seen |= set(int(i) for i in C)
    return True


def add_chordal_psd(
    prog, M: AffinePoly, cliques: Sequence[np.ndarray], name: str, margin: float = 0.0
):
    """Impose ``M ⪰ margin·I`` through PSD blocks on the given cliques.

    Parameters
    ----------
    prog : SOSProgram
    M : AffinePoly
        Square, constant in the indeterminates.
    cliques : sequence of index arrays
        Maximal cliques of a chordal pattern that covers M's pattern, in an
        order with the running-intersection property.
    name : str
    margin : float

    Returns
    -------
    list of SOSConstraint
        The clique PSD constraints (the equality is also added).
    """
    cliques = [np.asarray(C, dtype=np.int64) for C in cliques]
    check_cliques(M, cliques)
    if not _running_intersection(cliques):
        raise SOSError(f"{name}: the cliques lack the running-intersection property")
    n = M.shape[0]
    total = AffinePoly.zeros((n, n), prog.n)
    cons = []
    for k, C in enumerate(cliques):
        Z = prog.new_symmetric(C.size, f"{name}.Z{k}")
        # Z_k ⪰ margin·I gives ΣE_kᵀZ_kE_k ⪰ margin·I: every index lies in some clique
        cons.append(prog.add_psd(Z, name=f"{name} clique {k}", margin=margin))
        E = np.zeros((C.size, n))
        E[np.arange(C.size), C] = 1.0
        total = total + AffinePoly.constant(E.T, prog.n) @ Z @ AffinePoly.constant(E, prog.n)
    prog.add_equality(M - total, name=f"{name} = ΣZ")
    return cons
