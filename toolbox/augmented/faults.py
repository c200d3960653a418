"""Smoothed fault models (6)-(7) and the augmented system (8).

A fault signal is embedded with its k delayed samples,
``F = [f(t), f(t−h), …, f(t−kh)]``, ``dF = A_f F dt``; ``A_f`` combines the
right-derivative relations (4) with the extrapolation (5).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from toolbox.errors import ToolboxError

__all__ = ["FaultModelSpec", "augment", "smoothed_fault_matrix"]


def smoothed_fault_matrix(coefficients: Sequence[float], h: float, dim: int = 1) -> np.ndarray:
    """System matrix of the smoothed fault model, ``A_a`` of (6) (``A_s`` of (7)).

    Parameters
    ----------
    coefficients : sequence of float
        Extrapolation coefficients ``α_0..α_k`` (``β`` for the sensor fault).
    h : float
        Smoothing step h > 0.
    dim : int
        Dimension of the fault signal (blocks are ``coefficient · I_dim``).

    Returns
    -------
    ndarray, shape (dim(k+1), dim(k+1))
        First block row ``[(−1+α_0)/h, α_1/h, …, α_k/h]``, then the delay chain
        ``(f(t−(i−1)h) − f(t−ih))/h``.

    Notes
    -----
    Each row sums to ``(Σα − 1)/h`` (first) or 0, so ``Σα = 1`` puts an
    eigenvalue at 0: the constant-fault mode is marginal.
    """
    a = np.asarray(coefficients, dtype=float).ravel()
    if a.size < 1 or not np.all(np.isfinite(a)):
        raise ToolboxError(
            f"extrapolation coefficients must be finite and non-empty, got {coefficients}"
        )
    if isinstance(h, str):  # the "plant" default: design() takes it from the time scale
        raise ToolboxError(
            f"smoothing step h = {h!r} is not resolved yet; use the design's "
            "parameters, toolbox.synthesis.resolve.model_time(fm, params), or a number"
        )
    if not (np.isfinite(h) and h > 0):
        raise ToolboxError(f"smoothing step h must be positive and finite, got {h}")
    k = a.size - 1
    base = np.zeros((k + 1, k + 1))
    base[0, :] = a / h
    base[0, 0] += -1.0 / h
    for i in range(1, k + 1):
        base[i, i - 1] = 1.0 / h
        base[i, i] = -1.0 / h
    return np.kron(base, np.eye(dim))


@dataclass(frozen=True)
class FaultModelSpec:
    """Parameters of the smoothed fault models (6)-(7).

    Defaults are the paper's (39) with k = 2; the paper does not state h,
    0.1 s is this toolbox's choice.
    """

    alpha: tuple[float, ...] = (0.8, 0.16, 0.04)
    beta: tuple[float, ...] = (0.7, 0.2, 0.1)
    h: float = 0.1
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for name in ("alpha", "beta"):
            coeffs = getattr(self, name)
            try:
                values = np.asarray(coeffs, dtype=float)
            except (TypeError, ValueError):
                values = None
            if (
                values is None
                or values.ndim != 1
                or values.size == 0
                or not np.all(np.isfinite(values))
            ):
                raise ToolboxError(
                    f"faults.{name} (the extrapolation coefficients of (6)-(7)) "
                    f"must be a non-empty list of finite numbers, got {coeffs!r}"
                )

    @property
    def k(self) -> int:
        """Number of delayed samples k (needs len(alpha) == len(beta))."""
        return len(self.alpha) - 1

    def actuator_matrix(self, dim: int) -> np.ndarray:
        """``A_a`` of (6).

        Parameters
        ----------
        dim : int
            The number of actuator faults.

        Returns
        -------
        ndarray
        """
        return smoothed_fault_matrix(self.alpha, self.h, dim)

    def sensor_matrix(self, dim: int) -> np.ndarray:
        """``A_s`` of (7).

        Parameters
        ----------
        dim : int
            The number of sensor faults.

        Returns
        -------
        ndarray
        """
        return smoothed_fault_matrix(self.beta, self.h, dim)


def augment(A, B, G, C, S, Aa, As):
    """Augmented matrices ``Ā, B̄, C̄`` of (8): the one builder of (8).

    ``Ā = [[A, G T_a, 0], [0, A_a, 0], [0, 0, A_s]]``, ``B̄ = [B; 0; 0]``,
    ``C̄ = [C, 0, S T_s]`` with ``T_a = [I 0 … 0]`` (and ``T_s`` alike).

    The rule matrices ``A, B, G, C, S`` are CasADi SX (functions of the state, for
    the observer and the C code) or numpy arrays with any leading batch
    dimensions (points, rules); the result is of the same kind. One block layout
    serves both: numerically it runs on numpy, much faster over many points than a
    CasADi function of the SX form (docs/benchmarks.md, "Measurements behind the choices").

    Parameters
    ----------
    A
        The rule's A (n, n), SX or batched arrays.
    B
        B (n, m).
    G
        G (n, n_fa).
    C
        C (p, n).
    S
        S (p, n_fs).
    Aa
        A_a of (6).
    As
        A_s of (7).

    Returns
    -------
    tuple
        ``(Ā, B̄, C̄)``, of the kind of the inputs.
    """
    symbolic = any(isinstance(m, ca.SX) for m in (A, B, G, C, S))
    if symbolic:
        A, B, G, C, S = (m if isinstance(m, ca.SX) else ca.SX(ca.DM(np.atleast_2d(m)))
                         for m in (A, B, G, C, S))  # fmt: skip
        batch: tuple[int, ...] = ()
    else:
        A, B, G, C, S = (np.asarray(m, dtype=float) for m in (A, B, G, C, S))
        batch = A.shape[:-2]
    n, m_in, p = A.shape[-1], B.shape[-1], C.shape[-2]
    na, ns = Aa.shape[0], As.shape[0]
    nfa, nfs = G.shape[-1], S.shape[-1]
    N = n + na + ns
    Abar, Bbar, Cbar = (_zeros(symbolic, batch, r, c) for r, c in ((N, N), (N, m_in), (p, N)))
    _put(Abar, slice(0, n), slice(0, n), A)
    _put(Abar, slice(0, n), slice(n, n + nfa), G)  # G T_a: only the current fault sample enters
    _put(Abar, slice(n, n + na), slice(n, n + na), Aa)
    _put(Abar, slice(n + na, N), slice(n + na, N), As)
    _put(Bbar, slice(0, n), slice(0, m_in), B)
    _put(Cbar, slice(0, p), slice(0, n), C)
    _put(Cbar, slice(0, p), slice(n + na, n + na + nfs), S)
    return Abar, Bbar, Cbar


def _zeros(symbolic: bool, batch: tuple[int, ...], rows: int, cols: int):
    return ca.SX.zeros(rows, cols) if symbolic else np.zeros((*batch, rows, cols))


def _put(M, rows: slice, cols: slice, block) -> None:
    """``M[rows, cols] = block`` for an SX matrix or a batched array (empty blocks skipped)."""
    if rows.stop - rows.start == 0 or cols.stop - cols.start == 0:
        return
    if isinstance(M, ca.SX):
        M[rows, cols] = block if isinstance(block, ca.SX) else ca.DM(np.asarray(block))
    else:
        M[..., rows, cols] = block
