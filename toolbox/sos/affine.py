"""Affine matrix functions of decision variables, read off a numeric implementation.

A design condition is written once, in numpy (``toolbox.synthesis.conditions``). When it
is affine in the decision variables, evaluating it at zero and at every unit
vector gives its exact coefficients, which become an :class:`AffinePoly` for
the SOS program. So the condition the solver sees is, by construction, the one
the tests and the sampled verification evaluate.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import scipy.sparse as sp

from .errors import SOSError
from .polynomial import AffinePoly

__all__ = ["affine_from_function", "variable_values"]


def variable_values(expr: AffinePoly, d: np.ndarray) -> np.ndarray:
    """Values of a constant-in-x decision expression at a batch of decision vectors.

    Parameters
    ----------
    expr : AffinePoly
        A decision variable block as returned by ``SOSProgram.new_symmetric`` and alike.
    d : ndarray (B, n_dec)

    Returns
    -------
    ndarray
        (B, rows, cols) values.
    """
    if expr.degree > 0:
        raise SOSError("variable_values needs an expression that is constant in x")
    (mat,) = expr.terms.values() if expr.terms else (sp.csr_matrix((np.prod(expr.shape), 1)),)
    d = np.atleast_2d(d)
    ones = np.ones((d.shape[0], 1))
    aug = np.hstack([ones, d])[:, : mat.shape[1]]
    if aug.shape[1] < mat.shape[1]:
        aug = np.hstack([aug, np.zeros((d.shape[0], mat.shape[1] - aug.shape[1]))])
    return np.asarray(mat @ aug.T).T.reshape(d.shape[0], *expr.shape)


def affine_from_function(
    fn: Callable[[Mapping[str, np.ndarray]], np.ndarray],
    variables: Mapping[str, AffinePoly],
    n_dec: int,
    nvars: int,
    check: bool = True,
) -> AffinePoly:
    """The affine matrix ``F(d) = F₀ + Σ_k d_k F_k`` computed by ``fn``.

    Parameters
    ----------
    fn : callable
        Maps ``{name: value array with a leading batch axis}`` to ``(B, r, c)``.
    variables : mapping
        The decision blocks ``fn`` depends on.
    n_dec : int
        Number of decision variables of the program.
    nvars : int
        Number of indeterminates of the program (the result is constant in them).
    check : bool
        Verify affinity at a random point (cheap; catches a non-affine ``fn``).

    Returns
    -------
    AffinePoly
        F(d), exactly affine in the decisions.

    Raises
    ------
    SOSError
        When ``fn`` is not affine in the given variables.
    """
    cols = []
    for e in variables.values():
        for m in e.terms.values():
            cols.append(np.unique(m.indices) - 1)
    idx = np.unique(np.concatenate(cols)) if cols else np.zeros(0, dtype=np.int64)
    idx = idx[idx >= 0]
    probes = np.zeros((idx.size + 1 + int(check), n_dec))
    probes[np.arange(1, idx.size + 1), idx] = 1.0
    if check:
        rng = np.random.default_rng(0)
        probes[-1, idx] = rng.standard_normal(idx.size)
    vals = fn({k: variable_values(e, probes) for k, e in variables.items()})
    F0 = vals[0]
    Fk = vals[1 : idx.size + 1] - F0
    if check:
        expect = F0 + np.tensordot(probes[-1, idx], Fk, axes=1)
        scale = 1.0 + np.abs(vals[-1]).max()
        if np.abs(expect - vals[-1]).max() > 1e-9 * scale * max(1, idx.size):
            raise SOSError("affine_from_function: the function is not affine in its variables")
    r, c = F0.shape
    data = np.concatenate([F0.reshape(-1, 1), Fk.reshape(idx.size, -1).T], axis=1)
    data[np.abs(data) < 1e-14 * (1.0 + np.abs(data).max())] = 0.0
    coo = sp.coo_matrix(data)
    col_map = np.concatenate([[0], idx + 1])
    mat = sp.csr_matrix(
        (coo.data, (coo.row, col_map[coo.col])), shape=(r * c, int(col_map.max()) + 1)
    )
    return AffinePoly(nvars, (r, c), {(0,) * nvars: mat})
