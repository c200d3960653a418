"""Polynomial matrices over a monomial basis: ``M(x) = Σ_k C_k x^{e_k}``.

The rule matrices ``A_i(x), B_i(x), ...`` of the polynomial fuzzy model (2)
are stored this way: an integer exponent array and a coefficient array. They
evaluate cheaply with numpy and can be rebuilt as CasADi SX for code
generation.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

__all__ = ["PolyMatrix"]


class PolyMatrix:
    """``M(x) = Σ_k coeffs[k] · Π_j x_j^{exponents[k, j]}``.

    Parameters
    ----------
    exponents : ndarray of int, shape (K, n)
        Distinct monomial exponents over the n variables.
    coeffs : ndarray, shape (K, rows, cols)
        Matrix coefficient of each monomial.
    """

    def __init__(self, exponents: np.ndarray, coeffs: np.ndarray) -> None:
        self.exponents = np.asarray(exponents, dtype=np.int64).reshape(len(exponents), -1)
        self.coeffs = np.asarray(coeffs, dtype=float)
        if self.coeffs.ndim != 3 or self.coeffs.shape[0] != self.exponents.shape[0]:
            raise ValueError("coeffs must have shape (K, rows, cols) matching exponents (K, n)")

    @classmethod
    def from_entries(
        cls,
        entries: Mapping[tuple[int, int], Mapping[tuple[int, ...], float]],
        shape: tuple[int, int],
        n_vars: int,
    ) -> PolyMatrix:
        """Build from ``{(row, col): {exponent tuple: coefficient}}``.

        Parameters
        ----------
        entries : Mapping[tuple[int, int], Mapping[tuple[int, ...], float]]
            ``{(row, col): {exponent tuple: coefficient}}``.
        shape : tuple[int, int]
            (rows, cols).
        n_vars : int
            Number of variables.

        Returns
        -------
        PolyMatrix
            The matrix.
        """
        monos = sorted({m for poly in entries.values() for m in poly}, key=lambda m: (sum(m), m))
        if not monos:
            return cls.zeros(shape, n_vars)
        index = {m: k for k, m in enumerate(monos)}
        coeffs = np.zeros((len(monos), *shape))
        for (r, c), poly in entries.items():
            for m, v in poly.items():
                coeffs[index[m], r, c] += v
        return cls(np.array(monos), coeffs).pruned()

    @classmethod
    def zeros(cls, shape: tuple[int, int], n_vars: int) -> PolyMatrix:
        """The zero matrix (one constant monomial with a zero coefficient).

        Parameters
        ----------
        shape : tuple[int, int]
            (rows, cols).
        n_vars : int
            Number of variables.

        Returns
        -------
        PolyMatrix
            The zero matrix.
        """
        return cls(np.zeros((1, n_vars), dtype=np.int64), np.zeros((1, *shape)))

    @classmethod
    def constant(cls, value: np.ndarray, n_vars: int) -> PolyMatrix:
        """A constant matrix.

        Parameters
        ----------
        value : ndarray
            The (rows, cols) matrix.
        n_vars : int
            Number of variables.

        Returns
        -------
        PolyMatrix
            The constant matrix.
        """
        value = np.atleast_2d(np.asarray(value, dtype=float))
        return cls(np.zeros((1, n_vars), dtype=np.int64), value[None])

    def pruned(self) -> PolyMatrix:
        """Drop monomials whose coefficient matrix is exactly zero (keep at least one).

        Returns
        -------
        PolyMatrix
            The same matrix with fewer monomials.
        """
        keep = np.any(self.coeffs != 0.0, axis=(1, 2))
        if not keep.any():
            return PolyMatrix.zeros(self.shape, self.n_vars)
        return PolyMatrix(self.exponents[keep], self.coeffs[keep])

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return (int(self.coeffs.shape[1]), int(self.coeffs.shape[2]))

    @property
    def n_vars(self) -> int:
        """Number of variables n."""
        return int(self.exponents.shape[1])

    @property
    def degree(self) -> int:
        """Highest total degree with a non-zero coefficient."""
        nz = np.any(self.coeffs != 0.0, axis=(1, 2))
        return int(self.exponents[nz].sum(axis=1).max()) if nz.any() else 0

    def variables(self) -> tuple[int, ...]:
        """Indices of the variables that actually appear.

        Returns
        -------
        tuple[int, ...]
            Sorted variable indices.
        """
        nz = np.any(self.coeffs != 0.0, axis=(1, 2))
        return tuple(int(j) for j in np.flatnonzero(self.exponents[nz].sum(axis=0)))

    def monomials(self, xs: np.ndarray) -> np.ndarray:
        """Values of the basis monomials at the rows of ``xs`` (N, n) → (N, K).

        Parameters
        ----------
        xs : ndarray
            (N, n) points.

        Returns
        -------
        ndarray
            (N, K) monomial values.
        """
        xs = np.atleast_2d(np.asarray(xs, dtype=float))
        out = np.ones((xs.shape[0], self.exponents.shape[0]))
        for j in range(self.n_vars):
            e = self.exponents[:, j]
            if np.any(e):
                out *= xs[:, j : j + 1] ** e[None, :]
        return out

    def __call__(self, xs: np.ndarray) -> np.ndarray:
        """Evaluate at the rows of ``xs`` (N, n) → (N, rows, cols); a 1-D ``xs`` gives (rows, cols)."""
        single = np.ndim(xs) == 1
        vals = np.einsum("nk,krc->nrc", self.monomials(xs), self.coeffs)
        return vals[0] if single else vals

    def to_sx(self, x: ca.SX) -> ca.SX:
        """The matrix as a CasADi SX expression of the symbols ``x``.

        Parameters
        ----------
        x : ca.SX
            The n symbols, a column.

        Returns
        -------
        ca.SX
            The (rows, cols) expression.
        """
        out = ca.SX.zeros(*self.shape)
        for k in range(self.exponents.shape[0]):
            mono = ca.SX(1)
            for j, e in enumerate(self.exponents[k]):
                if e:
                    mono = mono * x[j] ** int(e)
            out = out + ca.SX(ca.DM(self.coeffs[k])) * mono
        return out

    def to_dict(self) -> dict:
        """Plain-JSON form: ``{"shape", "exponents", "coeffs"}``.

        Returns
        -------
        dict
            ``{"shape", "exponents", "coeffs"}``, lists of numbers.
        """
        return {
            "shape": list(self.shape),
            "exponents": self.exponents.tolist(),
            "coeffs": self.coeffs.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> PolyMatrix:
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        data : Mapping
            The form :meth:`to_dict` writes.

        Returns
        -------
        PolyMatrix
            The matrix.
        """
        shape = tuple(data["shape"])
        coeffs = np.asarray(data["coeffs"], dtype=float).reshape(-1, *shape)
        return cls(np.asarray(data["exponents"], dtype=np.int64), coeffs)

    def __repr__(self) -> str:
        return f"PolyMatrix(shape={self.shape}, monomials={self.exponents.shape[0]}, degree={self.degree})"
