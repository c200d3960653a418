"""Polynomial matrices whose coefficients are affine in decision variables.

``M(x) = Σ_α x^α (C_α,0 + Σ_k d_k C_α,k)``. Each monomial ``α`` (a tuple of
exponents, hashed) maps to one sparse matrix of shape ``(rows·cols, 1 + n_dec)``:
row ``i·cols + j`` holds entry (i, j); column 0 is the constant part, column
``1 + k`` the coefficient of decision variable ``d_k``. Sums merge dictionaries
and matrix products are sparse Kronecker products, so assembling a constraint
takes time linear in its number of terms.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from numbers import Real

import numpy as np
import scipy.sparse as sp

from .errors import BilinearError, SOSError

__all__ = ["AffinePoly", "Monomial"]

Monomial = tuple[int, ...]


def _pad(mat: sp.csr_matrix, ncols: int) -> sp.csr_matrix:
    if mat.shape[1] == ncols:
        return mat
    return sp.csr_matrix((mat.data, mat.indices, mat.indptr), shape=(mat.shape[0], ncols))


_IND = np.zeros(1, dtype=np.int32)
_PTR = np.array([0, 1], dtype=np.int32)


def _scalar_csr_public(value: float) -> sp.csr_matrix:
    return sp.csr_matrix((np.array([value]), _IND.copy(), _PTR.copy()), shape=(1, 1))


def _scalar_csr_fast(value: float) -> sp.csr_matrix:
    # scipy's constructor validates at ~20 µs a call; scalar polynomials can have thousands of
    # monomials, so build the (always valid) 1×1 structure directly
    m = sp.csr_matrix.__new__(sp.csr_matrix)
    m._shape = (1, 1)
    m.data = np.array([value])
    m.indices = _IND
    m.indptr = _PTR
    m.maxprint = 50
    return m


def _pick_scalar_csr():
    """Use the fast 1×1 constructor only if it behaves exactly like the public one here."""
    try:
        a, b = _scalar_csr_fast(2.5), _scalar_csr_public(2.5)
        ok = (
            a.shape == b.shape
            and a.nnz == 1
            and (a + b).toarray()[0, 0] == 5.0
            and (sp.csr_matrix(np.ones((3, 1))) @ a).toarray().ravel().tolist() == [2.5] * 3
            and a.tocoo().row.tolist() == [0]
            and repr(a) != ""
        )
    except Exception:  # any incompatibility means: use the public path
        ok = False
    return _scalar_csr_fast if ok else _scalar_csr_public


_scalar_csr = _pick_scalar_csr()


def _add_mono(a: Monomial, b: Monomial) -> Monomial:
    return tuple(i + j for i, j in zip(a, b, strict=True))


class AffinePoly:
    """A polynomial matrix with coefficients affine in decision variables.

    Parameters
    ----------
    nvars : int
        Number of indeterminates.
    shape : tuple of int
        (rows, cols).
    terms : mapping
        ``{monomial: sparse (rows·cols, ncols)}``; see the module docstring.
    """

    __slots__ = ("nvars", "shape", "terms")
    __array_priority__ = 100  # so that numpy defers to our operators

    def __init__(
        self,
        nvars: int,
        shape: tuple[int, int],
        terms: Mapping[Monomial, sp.csr_matrix] | None = None,
    ) -> None:
        self.nvars = int(nvars)
        self.shape = (int(shape[0]), int(shape[1]))
        self.terms: dict[Monomial, sp.csr_matrix] = {}
        for mono, mat in (terms or {}).items():
            mat = sp.csr_matrix(mat)
            if mat.shape[0] != self.shape[0] * self.shape[1]:
                raise SOSError(
                    f"coefficient of {mono} has {mat.shape[0]} rows, expected "
                    f"{self.shape[0] * self.shape[1]}"
                )
            if mat.nnz:
                self.terms[tuple(int(e) for e in mono)] = mat

    # -- constructors ---------------------------------------------------------
    @classmethod
    def constant(cls, value, nvars: int) -> AffinePoly:
        """A constant (numeric) matrix.

        Parameters
        ----------
        value : array_like
            A number or a matrix.
        nvars : int
            Number of indeterminates x of the program.

        Returns
        -------
        AffinePoly
            The constant matrix.
        """
        arr = np.atleast_2d(np.asarray(value, dtype=float))
        if not np.all(np.isfinite(arr)):
            raise SOSError("constant data must be finite")
        mat = sp.csr_matrix(arr.reshape(-1, 1))
        return cls(nvars, arr.shape, {(0,) * nvars: mat})

    @classmethod
    def zeros(cls, shape: tuple[int, int], nvars: int) -> AffinePoly:
        """The zero matrix.

        Parameters
        ----------
        shape : tuple[int, int]
            (rows, cols).
        nvars : int
            Number of indeterminates x of the program.

        Returns
        -------
        AffinePoly
            The zero matrix.
        """
        return cls(nvars, shape, {})

    @classmethod
    def identity(cls, n: int, nvars: int) -> AffinePoly:
        """The n×n identity.

        Parameters
        ----------
        n : int
            The order.
        nvars : int
            Number of indeterminates x of the program.

        Returns
        -------
        AffinePoly
            The identity.
        """
        return cls.constant(np.eye(n), nvars)

    @classmethod
    def monomial(cls, exponents: Sequence[int], coef: float = 1.0) -> AffinePoly:
        """The scalar ``coef · x^exponents``.

        Parameters
        ----------
        exponents : sequence[int]
            One exponent per indeterminate.
        coef : float, optional
            The coefficient.

        Returns
        -------
        AffinePoly
            The scalar monomial.
        """
        mono = tuple(int(e) for e in exponents)
        if not np.isfinite(coef):
            raise SOSError(f"monomial coefficient must be finite, got {coef}")
        return cls._trusted(len(mono), (1, 1), {mono: _scalar_csr(float(coef))})

    @classmethod
    def decision(
        cls,
        nvars: int,
        shape: tuple[int, int],
        indices: np.ndarray,
        monomial: Monomial | None = None,
    ) -> AffinePoly:
        """Matrix whose entry e (row-major) is the decision variable ``indices[e]`` (−1: zero).

        Parameters
        ----------
        nvars : int
            Number of indeterminates x of the program.
        shape : tuple[int, int]
            (rows, cols).
        indices : ndarray
            Decision index per entry, row-major; −1 for a zero entry.
        monomial : Monomial, optional
            The monomial the decisions multiply; the constant one by default.

        Returns
        -------
        AffinePoly
            The matrix of decisions.
        """
        idx = np.asarray(indices, dtype=np.int64).ravel()
        rows = np.flatnonzero(idx >= 0)
        ncols = int(idx.max()) + 2 if idx.size and idx.max() >= 0 else 1
        mat = sp.csr_matrix((np.ones(rows.size), (rows, idx[rows] + 1)), shape=(idx.size, ncols))
        return cls(nvars, shape, {monomial or (0,) * nvars: mat})

    @classmethod
    def from_coefficients(cls, coefficients: Mapping[Monomial, float], nvars: int) -> AffinePoly:
        """Scalar polynomial from ``{exponent tuple: coefficient}``.

        Parameters
        ----------
        coefficients : Mapping[Monomial, float]
            ``{exponent tuple: coefficient}``.
        nvars : int
            Number of indeterminates x of the program.

        Returns
        -------
        AffinePoly
            The scalar polynomial, without decisions.
        """
        items = [(tuple(int(e) for e in m), float(v)) for m, v in coefficients.items() if v != 0.0]
        if any(len(m) != nvars for m, _v in items):
            raise SOSError(f"every exponent tuple must have {nvars} entries")
        if not all(np.isfinite(v) for _m, v in items):
            raise SOSError("coefficients must be finite")
        return cls._trusted(nvars, (1, 1), {m: _scalar_csr(v) for m, v in items})

    @classmethod
    def from_matrix_coefficients(
        cls, coefficients: Mapping[Monomial, np.ndarray], nvars: int
    ) -> AffinePoly:
        """Numeric polynomial matrix from ``{exponent tuple: matrix}``.

        Parameters
        ----------
        coefficients : Mapping[Monomial, ndarray]
            ``{exponent tuple: matrix}``, all of one shape.
        nvars : int
            Number of indeterminates x of the program.

        Returns
        -------
        AffinePoly
            The polynomial matrix, without decisions.
        """
        items = list(coefficients.items())
        shape = np.atleast_2d(items[0][1]).shape
        return cls(
            nvars,
            shape,
            {
                tuple(int(e) for e in m): sp.csr_matrix(np.asarray(v, float).reshape(-1, 1))
                for m, v in items
            },
        )

    @classmethod
    def from_numeric(cls, exponents: np.ndarray, coeffs: np.ndarray) -> AffinePoly:
        """From a numeric polynomial matrix ``Σ_k coeffs[k] x^{exponents[k]}`` (e.g. a PolyMatrix).

        Parameters
        ----------
        exponents : ndarray
            (K, nvars) exponents of the monomials.
        coeffs : ndarray
            (K, rows, cols) coefficient matrices.

        Returns
        -------
        AffinePoly
            The polynomial matrix, without decisions.
        """
        exponents = np.asarray(exponents, dtype=np.int64)
        coeffs = np.asarray(coeffs, dtype=float)
        out = cls(exponents.shape[1], coeffs.shape[1:])
        for e, c in zip(exponents, coeffs, strict=True):
            out = out + cls(
                exponents.shape[1], c.shape, {tuple(e): sp.csr_matrix(c.reshape(-1, 1))}
            )
        return out

    # -- properties -----------------------------------------------------------
    @property
    def ncols(self) -> int:
        """1 + the highest decision index referenced."""
        return max((m.shape[1] for m in self.terms.values()), default=1)

    def has_decisions(self) -> bool:
        """True when some coefficient depends on a decision variable.

        Returns
        -------
        bool
        """
        for m in self.terms.values():
            if m.shape[1] > 1 and m[:, 1:].nnz:
                return True
        return False

    @property
    def degree(self) -> int:
        """Highest total degree (0 for the zero matrix)."""
        return max((sum(m) for m in self.terms), default=0)

    def monomials(self) -> list[Monomial]:
        """Monomials with a structurally non-zero coefficient, sorted.

        Returns
        -------
        list[Monomial]
            Exponent tuples, sorted.
        """
        return sorted(self.terms, key=lambda m: (sum(m), m))

    def entry_support(self, i: int, j: int) -> list[Monomial]:
        """Monomials whose coefficient in entry (i, j) is structurally non-zero.

        Parameters
        ----------
        i : int
            Row.
        j : int
            Column.

        Returns
        -------
        list[Monomial]
            Exponent tuples, sorted.
        """
        row = i * self.shape[1] + j
        return [m for m, mat in self.terms.items() if mat.indptr[row + 1] > mat.indptr[row]]

    def _check_compatible(self, other: AffinePoly, op: str) -> None:
        if self.nvars != other.nvars:
            raise SOSError(f"{op}: operands have {self.nvars} and {other.nvars} indeterminates")

    # -- arithmetic -------------------------------------------------------------
    def _coerce(self, other) -> AffinePoly:
        if isinstance(other, AffinePoly):
            return other
        if isinstance(other, Real):
            return AffinePoly.constant(
                np.full(self.shape, float(other)) if self.shape != (1, 1) else [[float(other)]],
                self.nvars,
            )
        return AffinePoly.constant(other, self.nvars)

    def __add__(self, other) -> AffinePoly:
        other = self._coerce(other)
        self._check_compatible(other, "+")
        if self.shape != other.shape:
            raise SOSError(f"cannot add shapes {self.shape} and {other.shape}")
        # coefficient matrices may have fewer columns than the widest: missing ones are zero,
        # so only monomials present on both sides need padding
        terms = dict(self.terms)
        for m, v in other.terms.items():
            terms[m] = _sum((terms[m], v)) if m in terms else v
        return AffinePoly._trusted(self.nvars, self.shape, terms)

    @classmethod
    def _trusted(cls, nvars: int, shape: tuple[int, int], terms: dict) -> AffinePoly:
        """Construct from terms already in canonical form (no copies, no checks)."""
        out = cls.__new__(cls)
        out.nvars, out.shape = nvars, shape
        out.terms = {m: v for m, v in terms.items() if v.nnz}
        return out

    __radd__ = __add__

    def __neg__(self) -> AffinePoly:
        return AffinePoly._trusted(self.nvars, self.shape, {m: -v for m, v in self.terms.items()})

    def __sub__(self, other) -> AffinePoly:
        return self + (-self._coerce(other))

    def __rsub__(self, other) -> AffinePoly:
        return self._coerce(other) + (-self)

    def __mul__(self, other) -> AffinePoly:
        """Scalar multiplication: by a number, or by a 1×1 AffinePoly (either side)."""
        if isinstance(other, Real):
            return AffinePoly(
                self.nvars, self.shape, {m: float(other) * v for m, v in self.terms.items()}
            )
        other = self._coerce(other)
        if other.shape == (1, 1) and self.shape != (1, 1):
            return self._scalar_times(other, self)
        if self.shape == (1, 1):
            return self._scalar_times(self, other)
        raise SOSError(
            f"'*' is scalar multiplication; for shapes {self.shape} and {other.shape} use '@'"
        )

    __rmul__ = __mul__

    def __pow__(self, k: int) -> AffinePoly:
        """Integer power of a scalar polynomial."""
        if self.shape != (1, 1) or int(k) != k or k < 0:
            raise SOSError("'**' takes a scalar polynomial and a non-negative integer exponent")
        out = AffinePoly.constant([[1.0]], self.nvars)
        for _ in range(int(k)):
            out = out * self
        return out

    @staticmethod
    def _scalar_times(s: AffinePoly, m: AffinePoly) -> AffinePoly:
        s._check_compatible(m, "*")
        s_dec, m_dec = s.has_decisions(), m.has_decisions()
        if s_dec and m_dec:
            raise BilinearError("product of two expressions that both contain decision variables")
        acc: dict[Monomial, list[sp.csr_matrix]] = {}
        for ma, a in s.terms.items():
            for mb, b in m.terms.items():
                # an affine scalar times a numeric matrix, or a number times an affine matrix
                val = sp.csr_matrix(b[:, [0]]) @ a if s_dec else float(a[0, 0]) * b
                acc.setdefault(_add_mono(ma, mb), []).append(val)
        out = {k: _sum(v) for k, v in acc.items()}
        return AffinePoly(m.nvars, m.shape, out)

    def __matmul__(self, other) -> AffinePoly:
        other = self._coerce(other)
        self._check_compatible(other, "@")
        r, s = self.shape
        s2, t = other.shape
        if s != s2:
            raise SOSError(f"matrix product of shapes {self.shape} and {other.shape}")
        left_dec, right_dec = self.has_decisions(), other.has_decisions()
        if left_dec and right_dec:
            raise BilinearError(
                "matrix product of two expressions that both contain decision variables "
                "(bilinear); fix one factor first, e.g. as in the two-step design"
            )
        acc: dict[Monomial, list[sp.csr_matrix]] = {}
        if not left_dec:
            eye_t = sp.identity(t, format="csr")
            for ma, a in self.terms.items():
                ka = sp.kron(sp.csr_matrix(a[:, [0]].toarray().reshape(r, s)), eye_t, format="csr")
                for mb, b in other.terms.items():
                    acc.setdefault(_add_mono(ma, mb), []).append(ka @ b)
        else:
            eye_r = sp.identity(r, format="csr")
            for mb, b in other.terms.items():
                kb = sp.kron(
                    eye_r, sp.csr_matrix(b[:, [0]].toarray().reshape(s, t).T), format="csr"
                )
                for ma, a in self.terms.items():
                    acc.setdefault(_add_mono(ma, mb), []).append(kb @ a)
        return AffinePoly(self.nvars, (r, t), {m: _sum(v) for m, v in acc.items()})

    def __rmatmul__(self, other) -> AffinePoly:
        return self._coerce(other) @ self

    # -- structure ------------------------------------------------------------------
    def _permute(self, index: np.ndarray, shape: tuple[int, int]) -> AffinePoly:
        """New matrix whose row e takes old row index[e] (−1 → zero)."""
        index = np.asarray(index)
        sel = sp.csr_matrix(
            (np.ones(int((index >= 0).sum())), (np.flatnonzero(index >= 0), index[index >= 0])),
            shape=(index.size, self.shape[0] * self.shape[1]),
        )
        return AffinePoly(self.nvars, shape, {m: sel @ v for m, v in self.terms.items()})

    @property
    def T(self) -> AffinePoly:
        """Transpose."""
        r, c = self.shape
        i, j = np.meshgrid(np.arange(c), np.arange(r), indexing="ij")  # new (i, j) = old (j, i)
        return self._permute((j * c + i).ravel(), (c, r))

    def sym(self) -> AffinePoly:
        """``M + Mᵀ`` (the paper's ``[·] + (*)``).

        Returns
        -------
        AffinePoly
            The symmetric part times two.
        """
        return self + self.T

    def kron_eye(self, k: int, left: bool = True) -> AffinePoly:
        """``I_k ⊗ M`` (``left=True``) or ``M ⊗ I_k``.

        Parameters
        ----------
        k : int
            The order of the identity.
        left : bool, optional
            ``I_k ⊗ M`` when True, ``M ⊗ I_k`` when False.

        Returns
        -------
        AffinePoly
            The Kronecker product.
        """
        r, c = self.shape
        R, C = r * k, c * k
        index = -np.ones(R * C, dtype=np.int64)
        for p in range(k):
            for i in range(r):
                for j in range(c):
                    if left:
                        row, col = p * r + i, p * c + j
                    else:
                        row, col = i * k + p, j * k + p
                    index[row * C + col] = i * c + j
        return self._permute(index, (R, C))

    def __getitem__(self, key) -> AffinePoly:
        rows, cols = key if isinstance(key, tuple) else (key, slice(None))
        ri = np.arange(self.shape[0])[rows]
        ci = np.arange(self.shape[1])[cols]
        ri, ci = np.atleast_1d(ri), np.atleast_1d(ci)
        index = (ri[:, None] * self.shape[1] + ci[None, :]).ravel()
        return self._permute(index, (ri.size, ci.size))

    @staticmethod
    def block(grid: Sequence[Sequence[AffinePoly | None]]) -> AffinePoly:
        """Block matrix from a grid; ``None`` is a zero block (sizes from its row and column).

        Parameters
        ----------
        grid : sequence[sequence[AffinePoly | None]]
            Rows of blocks; None for a zero block.

        Returns
        -------
        AffinePoly
            The block matrix.
        """
        nv = next(b.nvars for row in grid for b in row if b is not None)
        heights = [next((b.shape[0] for b in row if b is not None), None) for row in grid]
        widths = [
            next((row[j].shape[1] for row in grid if row[j] is not None), None)
            for j in range(len(grid[0]))
        ]
        if None in heights or None in widths:
            raise SOSError("block: every block row and column needs at least one non-None block")
        R, C = sum(heights), sum(widths)
        out = AffinePoly.zeros((R, C), nv)
        r0 = 0
        for bi, row in enumerate(grid):
            c0 = 0
            for bj, blk in enumerate(row):
                if blk is not None:
                    if blk.shape != (heights[bi], widths[bj]):
                        raise SOSError(
                            f"block ({bi}, {bj}) has shape {blk.shape}, "
                            f"expected {(heights[bi], widths[bj])}"
                        )
                    index = -np.ones(R * C, dtype=np.int64)
                    i, j = np.meshgrid(
                        np.arange(blk.shape[0]), np.arange(blk.shape[1]), indexing="ij"
                    )
                    index[((i + r0) * C + (j + c0)).ravel()] = (i * blk.shape[1] + j).ravel()
                    out = out + blk._permute(index, (R, C))
                c0 += widths[bj]
            r0 += heights[bi]
        return out

    def subs(self, values: Mapping[int, float | AffinePoly]) -> AffinePoly:
        """Substitute indeterminates: ``{index: number or scalar numeric AffinePoly}``.

        Parameters
        ----------
        values : Mapping[int, float | AffinePoly]
            ``{indeterminate index: number or scalar numeric AffinePoly}``.

        Returns
        -------
        AffinePoly
            The polynomial with those indeterminates replaced.
        """
        out = AffinePoly.zeros(self.shape, self.nvars)
        for mono, mat in self.terms.items():
            factor = AffinePoly.monomial(tuple(0 if k in values else e for k, e in enumerate(mono)))
            for k, e in enumerate(mono):
                if k in values and e:
                    v = values[k]
                    base = (
                        v
                        if isinstance(v, AffinePoly)
                        else AffinePoly.constant([[float(v)]], self.nvars)
                    )
                    for _ in range(e):
                        factor = factor * base
            out = out + factor * AffinePoly(self.nvars, self.shape, {(0,) * self.nvars: mat})
        return out

    # -- numbers --------------------------------------------------------------------
    def coefficients(self, decision_values: np.ndarray | None = None) -> dict[Monomial, np.ndarray]:
        """Numeric coefficient matrices ``{monomial: (rows, cols)}`` at the given decision values.

        Parameters
        ----------
        decision_values : ndarray, optional
            (n_dec,) decision values; all zero by default.

        Returns
        -------
        dict[Monomial, ndarray]
            ``{monomial: (rows, cols) matrix}``.
        """
        d = np.zeros(0) if decision_values is None else np.asarray(decision_values, dtype=float)
        out = {}
        for m, mat in self.terms.items():
            vec = np.concatenate([[1.0], d])
            if vec.size < mat.shape[1]:
                raise SOSError(f"need {mat.shape[1] - 1} decision values, got {d.size}")
            out[m] = (mat @ vec[: mat.shape[1]]).reshape(self.shape)
        return out

    def numeric(self, decision_values: np.ndarray | None = None):
        """The matrix as a :class:`toolbox.sos.polymatrix.PolyMatrix` at the given decision values.

        Parameters
        ----------
        decision_values : ndarray, optional
            (n_dec,) decision values; all zero by default.

        Returns
        -------
        PolyMatrix
            The numeric polynomial matrix.
        """
        from .polymatrix import PolyMatrix

        coeffs = self.coefficients(decision_values)
        if not coeffs:
            return PolyMatrix.zeros(self.shape, self.nvars)
        monos = sorted(coeffs, key=lambda m: (sum(m), m))
        return PolyMatrix(np.array(monos), np.stack([coeffs[m] for m in monos])).pruned()

    def __repr__(self) -> str:
        return (
            f"AffinePoly(shape={self.shape}, monomials={len(self.terms)}, degree={self.degree}, "
            f"decisions={'yes' if self.has_decisions() else 'no'})"
        )


def _sum(mats: Iterable[sp.csr_matrix]) -> sp.csr_matrix:
    mats = list(mats)
    ncols = max(m.shape[1] for m in mats)
    out = _pad(mats[0], ncols)
    for m in mats[1:]:
        out = out + _pad(m, ncols)
    return out
