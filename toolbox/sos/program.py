"""``SOSProgram``: decision variables, SOS and equality constraints, objective.

Constraints are compiled when they are added — basis, blocks and the
coefficient-matching equations — so a malformed constraint fails at the
line that adds it, with its name in the message.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .basis import half_newton_basis, sign_symmetry_blocks, unique_rows
from .errors import InfeasibleConstraintError, SOSError
from .polynomial import AffinePoly, Monomial
from .svec import svec_pairs

__all__ = ["DecisionVariable", "SOSConstraint", "SOSProgram", "monomials_up_to"]

_SQRT2 = math.sqrt(2.0)


def monomials_up_to(
    nvars: int, degree: int, variables: Sequence[int] | None = None, min_degree: int = 0
) -> list[Monomial]:
    """All monomials of total degree in ``[min_degree, degree]`` in the given variables.

    Parameters
    ----------
    nvars : int
        Number of indeterminates x of the program.
    degree : int
        The largest total degree.
    variables : sequence[int], optional
        Indices of the indeterminates the monomials may contain; all by default.
    min_degree : int, optional
        The smallest total degree.

    Returns
    -------
    list of tuple of int
        Exponent tuples, graded lexicographic order.
    """
    variables = list(range(nvars)) if variables is None else list(variables)
    out = []
    for d in range(min_degree, degree + 1):
        for combo in itertools.combinations_with_replacement(variables, d):
            e = [0] * nvars
            for v in combo:
                e[v] += 1
            out.append(tuple(e))
    return out


@dataclass
class DecisionVariable:
    """A named block of decision variables and the expression they form."""

    name: str
    kind: str  # "scalar" | "polynomial" | "symmetric"
    indices: np.ndarray
    expr: AffinePoly


@dataclass
class SOSConstraint:
    """A compiled constraint ``yᵀM(x)y`` SOS (or ``M(x) = 0`` for an equality).

    Attributes
    ----------
    name : str
    kind : str
        ``"sos"`` or ``"equality"``.
    expr : AffinePoly
        M(x).
    margin : float
        The Gram matrix is ``Q' + margin·I`` with ``Q' ⪰ 0``.
    basis : list of (int, Monomial)
        Gram basis ``y_i x^β``.
    blocks : list of ndarray
        Indices into ``basis`` of each diagonal block.
    keys : list
        Equation keys ``(α, i, j)``.
    target : scipy.sparse.csr_matrix (K, ncols)
        Affine coefficient of ``y_i y_j x^α`` in ``yᵀMy`` (column 0 constant).
    gram : scipy.sparse.csr_matrix (K, n_t)
        Coefficients of the scaled svec Gram variables in each equation.
    margin_rhs : ndarray (K,)
        Contribution of ``margin·I`` to each equation.
    """

    name: str
    kind: str
    expr: AffinePoly
    margin: float = 0.0
    basis: list[tuple[int, Monomial]] = field(default_factory=list)
    blocks: list[np.ndarray] = field(default_factory=list)
    keys: list = field(default_factory=list)
    target: sp.csr_matrix | None = None
    gram: sp.csr_matrix | None = None
    margin_rhs: np.ndarray | None = None
    reachable: np.ndarray | None = None

    @property
    def block_sizes(self) -> list[int]:
        """Sizes of the Gram blocks."""
        return [int(b.size) for b in self.blocks]

    @property
    def n_gram(self) -> int:
        """Number of scaled-svec Gram variables."""
        return sum(m * (m + 1) // 2 for m in self.block_sizes)


def _svec_index(row: int, col: int) -> int:
    """Column-major upper-triangle index of (row, col), row ≤ col (Clarabel's svec order)."""
    return col * (col + 1) // 2 + row


def _target_entries(M: AffinePoly):
    """Coefficients of ``y_i y_j x^α`` (i ≤ j) in ``yᵀMy`` as COO triplets.

    Returns ``(keys (E, n+2) int array [α, i, j], cols, vals, ncols)``: entry
    (i, j) and (j, i) of M both add to the key with ``i ≤ j``.
    """
    r = M.shape[0]
    ncols = M.ncols
    key_parts, cols, vals = [], [], []
    for mono, mat in M.terms.items():
        row = np.repeat(np.arange(mat.shape[0]), np.diff(mat.indptr))
        i, j = np.divmod(row, r)
        k = np.empty((row.size, len(mono) + 2), dtype=np.int64)
        k[:, :-2] = mono
        k[:, -2], k[:, -1] = np.minimum(i, j), np.maximum(i, j)
        key_parts.append(k)
        cols.append(mat.indices)
        vals.append(mat.data)
    if not key_parts:
        return np.zeros((0, M.nvars + 2), dtype=np.int64), np.zeros(0, int), np.zeros(0), ncols
    return np.vstack(key_parts), np.concatenate(cols), np.concatenate(vals), ncols


def _gram_entries(con: SOSConstraint, r: int):
    """Keys, svec columns and coefficients of every Gram entry pair, block by block."""
    n = con.expr.nvars
    if not con.basis:
        return (
            np.zeros((0, n + 2), dtype=np.int64),
            np.zeros(0, int),
            np.zeros(0),
            np.zeros(0, bool),
            0,
        )
    yi = np.array([i for i, _ in con.basis], dtype=np.int64)
    ex = np.array([m for _, m in con.basis], dtype=np.int64).reshape(len(con.basis), n)
    keys, cols, vals, diag = [], [], [], []
    offset = 0
    for blk in con.blocks:
        m = blk.size
        pairs = svec_pairs(m)  # (a, b) with a ≤ b, in svec order
        a, b = blk[pairs[:, 0]], blk[pairs[:, 1]]
        k = np.empty((len(pairs), ex.shape[1] + 2), dtype=np.int64)
        k[:, :-2] = ex[a] + ex[b]
        k[:, -2], k[:, -1] = np.minimum(yi[a], yi[b]), np.maximum(yi[a], yi[b])
        keys.append(k)
        on_diag = pairs[:, 0] == pairs[:, 1]
        cols.append(offset + np.arange(len(pairs)))
        vals.append(np.where(on_diag, 1.0, _SQRT2))  # 2·Q_ab = √2·t_ab off the diagonal
        diag.append(on_diag)
        offset += len(pairs)
    if not keys:
        return (
            np.zeros((0, ex.shape[1] + 2), dtype=np.int64),
            np.zeros(0, int),
            np.zeros(0),
            np.zeros(0, bool),
            0,
        )
    return np.vstack(keys), np.concatenate(cols), np.concatenate(vals), np.concatenate(diag), offset


class SOSProgram:
    """A sum-of-squares program in named indeterminates.

    Parameters
    ----------
    indeterminates : sequence of str
        Names of the polynomial variables x.

    Examples
    --------
    Global lower bound of ``x⁴ − 2x² + 3`` (the minimum is 2):

    >>> prog = SOSProgram(["x"])
    >>> (x,) = prog.x
    >>> g = prog.new_scalar("g")
    >>> _ = prog.add_sos(x**4 - 2 * x**2 + 3 - g)
    >>> prog.maximize(g)
    >>> res = prog.solve()
    >>> round(res.value(g), 6), res.status
    (2.0, 'optimal')
    """

    def __init__(self, indeterminates: Sequence[str]) -> None:
        names = [str(n) for n in indeterminates]
        if len(set(names)) != len(names):
            raise SOSError(f"indeterminate names must be distinct: {names}")
        self.names = names
        self.n = len(names)
        self.n_dec = 0
        self.variables: list[DecisionVariable] = []
        self.constraints: list[SOSConstraint] = []
        self.objective: AffinePoly | None = None
        self.sense = "feasibility"
        self.build_seconds = 0.0

    # -- indeterminates and decision variables -----------------------------------------
    @property
    def x(self) -> list[AffinePoly]:
        """The indeterminates as scalar polynomials."""
        return [
            AffinePoly.monomial(tuple(int(k == j) for k in range(self.n))) for j in range(self.n)
        ]

    def var(self, name: str) -> AffinePoly:
        """An indeterminate by name.

        Parameters
        ----------
        name : str
            The indeterminate's name, as given to the program.

        Returns
        -------
        AffinePoly
            The indeterminate as a scalar polynomial.
        """
        if name not in self.names:
            raise SOSError(f"unknown indeterminate '{name}'; the program has {self.names}")
        return self.x[self.names.index(name)]

    def monomials(
        self, degree: int, variables: Sequence[str] | None = None, min_degree: int = 0
    ) -> list[Monomial]:
        """Monomials up to ``degree`` in the named variables (all by default).

        Parameters
        ----------
        degree : int
            The largest total degree.
        variables : sequence[str], optional
            Names of the indeterminates the monomials may contain; all by default.
        min_degree : int, optional
            The smallest total degree.

        Returns
        -------
        list of tuple of int
            Exponent tuples.
        """
        idx = (
            None
            if variables is None
            else [self.names.index(v) for v in self._check_names(variables)]
        )
        return monomials_up_to(self.n, degree, idx, min_degree)

    def _check_names(self, variables: Sequence[str]) -> list[str]:
        bad = [v for v in variables if v not in self.names]
        if bad:
            raise SOSError(f"unknown indeterminate(s) {bad}; the program has {self.names}")
        return list(variables)

    def _new_indices(self, count: int) -> np.ndarray:
        idx = np.arange(self.n_dec, self.n_dec + count)
        self.n_dec += count
        return idx

    def _register(self, name: str, kind: str, idx: np.ndarray, expr: AffinePoly) -> AffinePoly:
        self.variables.append(DecisionVariable(name, kind, idx, expr))
        return expr

    def new_scalar(self, name: str = "t") -> AffinePoly:
        """A scalar decision variable.

        Parameters
        ----------
        name : str, optional
            How the decision is named in results and messages.

        Returns
        -------
        AffinePoly
            The decision, constant in x.
        """
        idx = self._new_indices(1)
        return self._register(name, "scalar", idx, AffinePoly.decision(self.n, (1, 1), idx))

    def new_poly(
        self,
        monomials: Sequence[Monomial] | None = None,
        degree: int | None = None,
        variables: Sequence[str] | None = None,
        shape: tuple[int, int] = (1, 1),
        name: str = "p",
        min_degree: int = 0,
    ) -> AffinePoly:
        """A free polynomial (matrix) decision variable ``Σ_m C_m x^m``.

        Give either ``monomials`` or ``degree`` (with optional ``variables``).

        Parameters
        ----------
        monomials : sequence[Monomial], optional
            The monomials x^m of the polynomial.
        degree : int, optional
            Or every monomial up to this degree (from ``min_degree``).
        variables : sequence[str], optional
            With ``degree``: the names of the indeterminates it may contain.
        shape : tuple[int, int], optional
            A matrix of such polynomials, each with its own coefficients.
        name : str, optional
            How the decision is named in results and messages.
        min_degree : int, optional
            With ``degree``: the smallest total degree.

        Returns
        -------
        AffinePoly
            The polynomial, affine in its new coefficients C_m.
        """
        if monomials is None:
            if degree is None:
                raise SOSError(f"new_poly('{name}'): give monomials or degree")
            monomials = self.monomials(degree, variables, min_degree)
        monos = [tuple(int(e) for e in m) for m in monomials]
        if any(len(m) != self.n for m in monos):
            raise SOSError(f"new_poly('{name}'): monomials must have {self.n} exponents")
        size = shape[0] * shape[1]
        out = AffinePoly.zeros(shape, self.n)
        all_idx = self._new_indices(size * len(monos))
        for k, m in enumerate(monos):
            out = out + AffinePoly.decision(self.n, shape, all_idx[k * size : (k + 1) * size], m)
        return self._register(name, "polynomial", all_idx, out)

    def new_symmetric(self, size: int, name: str = "P") -> AffinePoly:
        """A constant symmetric matrix decision variable (n(n+1)/2 scalars).

        Parameters
        ----------
        size : int
            n, the matrix's order.
        name : str, optional
            How the decision is named in results and messages.

        Returns
        -------
        AffinePoly
            The symmetric matrix, constant in x.
        """
        iu = np.triu_indices(size)
        idx = self._new_indices(len(iu[0]))
        full = -np.ones((size, size), dtype=np.int64)
        full[iu] = idx
        full[(iu[1], iu[0])] = idx
        return self._register(
            name, "symmetric", idx, AffinePoly.decision(self.n, (size, size), full)
        )

    def point(self, values: Mapping[str, np.ndarray | float]) -> np.ndarray:
        """The decision vector at which the named variables take these values (the rest 0).

        A start point for a solver that can use one (the ``dsdp`` backend's ``start``).

        Parameters
        ----------
        values : Mapping[str, ndarray | float]
            ``{variable name: value}``, each value of its variable's shape.

        Returns
        -------
        ndarray
            The decision vector (n_dec,).

        Raises
        ------
        SOSError
            When a name is not a variable of the program, a variable depends on the
            indeterminates, or a value does not have the variable's shape.
        """
        d = np.zeros(self.n_dec)
        known = {v.name: v for v in self.variables}
        for name, value in values.items():
            if name not in known:
                raise SOSError(f"point(): '{name}' is not a variable of the program; it has "
                               f"{sorted(known)}")  # fmt: skip
            var = known[name]
            if var.expr.degree > 0:
                raise SOSError(f"point(): '{name}' depends on the indeterminates")
            arr = np.asarray(value, dtype=float)
            if arr.size != int(np.prod(var.expr.shape)):
                raise SOSError(f"point(): '{name}' has shape {var.expr.shape}, the value "
                               f"{arr.shape}")  # fmt: skip
            mat = var.expr.terms[(0,) * self.n].tocoo()  # entry (row-major) → 1 + decision
            d[mat.col - 1] = arr.ravel()[mat.row]
        return d

    # -- constraints --------------------------------------------------------------------
    def _name(self, name: str | None, kind: str) -> str:
        return name or f"{kind}{len(self.constraints) + 1}"

    def add_sos(self, p: AffinePoly, name: str | None = None, margin: float = 0.0) -> SOSConstraint:
        """Require the scalar polynomial ``p(x)`` to be SOS (Gram ⪰ margin·I).

        Parameters
        ----------
        p : AffinePoly
            A scalar polynomial, affine in the decisions.
        name : str, optional
            How the constraint is named in certificates and messages.
        margin : float, optional
            ε of Gram ⪰ εI: a strictly positive margin makes the certificate robust.

        Returns
        -------
        SOSConstraint
            The constraint; its Gram blocks are read back from the result.
        """
        p = self._as_poly(p)
        if p.shape != (1, 1):
            raise SOSError(f"add_sos expects a scalar; got shape {p.shape} (use add_matrix_sos)")
        return self.add_matrix_sos(p, name=name or self._name(None, "sos"), margin=margin)

    def add_matrix_sos(
        self, M: AffinePoly, name: str | None = None, margin: float = 0.0
    ) -> SOSConstraint:
        """Require ``yᵀM(x)y`` to be SOS in (x, y), i.e. M(x) ⪰ 0 with an SOS certificate.

        The Gram basis is bipartite, ``y_i · m_i(x)`` with ``m_i`` from the Newton
        polytope of ``M_ii``, split into sign-symmetry blocks.

        Parameters
        ----------
        M : AffinePoly
            A symmetric polynomial matrix, affine in the decisions.
        name : str, optional
            How the constraint is named in certificates and messages.
        margin : float, optional
            ε of Gram ⪰ εI.

        Returns
        -------
        SOSConstraint
            The constraint.
        """
        t0 = time.perf_counter()
        M = self._as_poly(M)
        name = name or self._name(None, "sos")
        r, c = M.shape
        if r != c:
            raise SOSError(f"constraint '{name}': matrix SOS needs a square matrix, got {M.shape}")
        if margin < 0 or not math.isfinite(margin):
            raise SOSError(f"constraint '{name}': margin must be finite and ≥ 0, got {margin}")
        basis: list[tuple[int, Monomial]] = []
        for i in range(r):
            support = M.entry_support(i, i)
            basis.extend((i, m) for m in half_newton_basis(support))
        con = SOSConstraint(name=name, kind="sos", expr=M, margin=float(margin), basis=basis)
        self._compile_sos(con)
        self.constraints.append(con)
        self.build_seconds += time.perf_counter() - t0
        return con

    def add_psd(self, M: AffinePoly, name: str | None = None, margin: float = 0.0) -> SOSConstraint:
        """Require a matrix that is constant in x to be positive semidefinite (an LMI).

        Parameters
        ----------
        M : AffinePoly
            A symmetric matrix, constant in x, affine in the decisions.
        name : str, optional
            How the constraint is named in certificates and messages.
        margin : float, optional
            ε of M ⪰ εI.

        Returns
        -------
        SOSConstraint
            The constraint.
        """
        M = self._as_poly(M)
        if M.degree > 0:
            raise SOSError(f"add_psd('{name}'): the matrix depends on x; use add_matrix_sos")
        return self.add_matrix_sos(M, name=name or self._name(None, "psd"), margin=margin)

    def add_equality(self, p: AffinePoly, name: str | None = None) -> SOSConstraint:
        """Require every coefficient of the polynomial matrix ``p(x)`` to vanish.

        Parameters
        ----------
        p : AffinePoly
            A polynomial matrix, affine in the decisions.
        name : str, optional
            How the constraint is named in certificates and messages.

        Returns
        -------
        SOSConstraint
            The constraint.
        """
        t0 = time.perf_counter()
        p = self._as_poly(p)
        name = name or self._name(None, "eq")
        keys, rows = [], []
        for mono, mat in p.terms.items():
            nz = np.flatnonzero(np.diff(mat.indptr))
            keys.extend((mono, int(e)) for e in nz)
            rows.append(
                sp.csr_matrix((mat.data, mat.indices, mat.indptr), shape=(mat.shape[0], p.ncols))[
                    nz
                ]
            )
        target = sp.vstack(rows, format="csr") if rows else sp.csr_matrix((0, p.ncols))
        con = SOSConstraint(
            name=name,
            kind="equality",
            expr=p,
            keys=keys,
            target=target,
            gram=sp.csr_matrix((len(keys), 0)),
            margin_rhs=np.zeros(len(keys)),
            reachable=np.zeros(len(keys), dtype=bool),
        )
        self._check_constant_false(con)
        self.constraints.append(con)
        self.build_seconds += time.perf_counter() - t0
        return con

    def _as_poly(self, p) -> AffinePoly:
        if not isinstance(p, AffinePoly):
            p = AffinePoly.constant(p, self.n)
        if p.nvars != self.n:
            raise SOSError(f"expression has {p.nvars} indeterminates, the program {self.n}")
        return p

    def _compile_sos(self, con: SOSConstraint) -> None:
        M = con.expr
        r = M.shape[0]
        tkeys, tcols, tvals, ncols = _target_entries(M)
        if con.basis:
            eye = np.eye(r, dtype=np.int64)
            pts = np.hstack([eye[tkeys[:, -2]] + eye[tkeys[:, -1]], tkeys[:, :-2]])
            joint = np.array([np.concatenate([eye[i], m]) for i, m in con.basis])
            con.blocks = (
                sign_symmetry_blocks(pts, joint) if len(pts) else [np.arange(len(con.basis))]
            )
        gkeys, gcols, gvals, gdiag, n_t = _gram_entries(con, r)
        allkeys, inverse = unique_rows(np.vstack([tkeys, gkeys]))
        K = allkeys.shape[0]
        t_rows, g_rows = inverse[: len(tkeys)], inverse[len(tkeys) :]
        con.keys = [
            (tuple(int(v) for v in row[:-2]), int(row[-2]), int(row[-1])) for row in allkeys
        ]
        con.target = sp.csr_matrix((tvals, (t_rows, tcols)), shape=(K, ncols))
        con.gram = sp.csr_matrix((gvals, (g_rows, gcols)), shape=(K, n_t))
        con.margin_rhs = np.bincount(g_rows[gdiag], minlength=K).astype(float) * con.margin
        con.reachable = np.diff(con.gram.indptr) > 0
        self._check_constant_false(con)

    def _check_constant_false(self, con: SOSConstraint) -> None:
        """A constraint without decision variables that no Gram matrix can satisfy."""
        T = con.target
        if T.shape[1] > 1 and T[:, 1:].nnz:
            return
        const = T[:, [0]].toarray().ravel() if T.shape[0] else np.zeros(0)
        bad = np.flatnonzero((~con.reachable) & (np.abs(const - con.margin_rhs) > 0))
        if con.kind == "sos" and con.expr.degree == 0 and con.expr.shape == (1, 1):
            val = const[0] if const.size else 0.0
            if val < con.margin:
                raise InfeasibleConstraintError(
                    f"constraint '{con.name}': the constant {val:g} is not ≥ {con.margin:g}, so it is "
                    "not SOS, and it has no decision variables that could change that"
                )
        if bad.size:
            mono, *rest = con.keys[bad[0]]
            raise InfeasibleConstraintError(
                f"constraint '{con.name}' has no decision variables and is false: the coefficient "
                f"{const[bad[0]]:g} of monomial {self.monomial_text(mono)}"
                + (f" (entry {tuple(rest)})" if rest else "")
                + " cannot be produced by any Gram matrix / must be zero"
            )

    def monomial_text(self, mono: Monomial) -> str:
        """Readable monomial, e.g. ``x^2*y``.

        Parameters
        ----------
        mono : Monomial
            An exponent tuple.

        Returns
        -------
        str
            The monomial in the program's variable names.
        """
        parts = [n + (f"^{e}" if e > 1 else "") for n, e in zip(self.names, mono, strict=True) if e]
        return "*".join(parts) or "1"

    # -- S-procedure ------------------------------------------------------------------
    def box_multipliers(self, bounds: dict[str, tuple[float, float]]) -> list[AffinePoly]:
        """``g_k(x) = (x_k − lo)(hi − x_k) ≥ 0`` for each bounded indeterminate.

        Parameters
        ----------
        bounds : dict[str, tuple[float, float]]
            ``{indeterminate name: (lo, hi)}``.

        Returns
        -------
        list[AffinePoly]
            One ``g_k`` per bounded indeterminate, for :meth:`add_sos_on`.
        """
        out = []
        for nm, (lo, hi) in bounds.items():
            v = self.var(nm)
            out.append((v - float(lo)) * (float(hi) - v))
        return out

    def add_sos_on(
        self,
        p: AffinePoly,
        region: Sequence[AffinePoly],
        multiplier_degree: int,
        name: str | None = None,
        margin: float = 0.0,
    ) -> SOSConstraint:
        """Require ``p(x) ≥ 0`` on ``{x : g_k(x) ≥ 0}`` by the S-procedure.

        ``p − Σ_k σ_k g_k`` SOS with SOS multipliers ``σ_k`` of degree
        ``multiplier_degree`` (even) in the variables of p and g.

        Parameters
        ----------
        p : AffinePoly
            A scalar polynomial, affine in the decisions.
        region : sequence[AffinePoly]
            The ``g_k`` that describe the set (each ≥ 0 on it).
        multiplier_degree : int
            The degree of each multiplier σ_k (even).
        name : str, optional
            How the constraint is named in certificates and messages.
        margin : float, optional
            ε of every Gram ⪰ εI.

        Returns
        -------
        SOSConstraint
            The constraint on ``p − Σ_k σ_k g_k``.
        """
        return self.add_matrix_sos_on(self._as_poly(p), region, multiplier_degree, name, margin)

    def add_matrix_sos_on(
        self,
        M: AffinePoly,
        region: Sequence[AffinePoly],
        multiplier_degree: int,
        name: str | None = None,
        margin: float = 0.0,
    ) -> SOSConstraint:
        """Matrix S-procedure: ``M − Σ_k g_k S_k`` matrix-SOS with matrix-SOS multipliers ``S_k``.

        Parameters
        ----------
        M : AffinePoly
            A symmetric polynomial matrix, affine in the decisions.
        region : sequence[AffinePoly]
            The ``g_k`` that describe the set (each ≥ 0 on it).
        multiplier_degree : int
            The degree of each multiplier S_k (even).
        name : str, optional
            How the constraint is named in certificates and messages.
        margin : float, optional
            ε of every Gram ⪰ εI.

        Returns
        -------
        SOSConstraint
            The constraint on ``M − Σ_k g_k S_k``.
        """
        M = self._as_poly(M)
        name = name or self._name(None, "sos_on")
        if multiplier_degree < 0 or multiplier_degree % 2:
            raise SOSError(f"constraint '{name}': multiplier_degree must be even and ≥ 0")
        used = sorted(
            {k for mono in M.terms for k, e in enumerate(mono) if e}
            | {k for g in region for mono in g.terms for k, e in enumerate(mono) if e}
        )
        monos = monomials_up_to(self.n, multiplier_degree, used)
        r = M.shape[0]
        rest = M
        for k, g in enumerate(region):
            S = AffinePoly.zeros((r, r), self.n)
            for m in monos:  # symmetric polynomial matrix multiplier
                S = S + self._sym_coeff(r, m, f"{name}.S{k}")
            self.add_matrix_sos(S, name=f"{name}.S{k}")
            rest = rest - self._as_poly(g) * S
        return self.add_matrix_sos(rest, name=name, margin=margin)

    def _sym_coeff(self, r: int, mono: Monomial, name: str) -> AffinePoly:
        iu = np.triu_indices(r)
        idx = self._new_indices(len(iu[0]))
        full = -np.ones((r, r), dtype=np.int64)
        full[iu] = idx
        full[(iu[1], iu[0])] = idx
        expr = AffinePoly.decision(self.n, (r, r), full, mono)
        self.variables.append(DecisionVariable(name, "symmetric", idx, expr))
        return expr

    # -- objective and solve ---------------------------------------------------------
    def _objective(self, expr: AffinePoly, sense: str) -> None:
        expr = self._as_poly(expr)
        if expr.shape != (1, 1) or expr.degree > 0:
            raise SOSError("the objective must be a scalar that does not depend on x")
        self.objective, self.sense = expr, sense

    def minimize(self, expr: AffinePoly) -> None:
        """Minimise a linear function of the decision variables.

        Parameters
        ----------
        expr : AffinePoly
            A scalar, constant in x, affine in the decisions.
        """
        self._objective(expr, "min")

    def maximize(self, expr: AffinePoly) -> None:
        """Maximise a linear function of the decision variables.

        Parameters
        ----------
        expr : AffinePoly
            A scalar, constant in x, affine in the decisions.
        """
        self._objective(expr, "max")

    def solve(self, backend: str = "clarabel", verbose: bool = False, fallback=None, **settings):
        """Solve and return an :class:`~toolbox.sos.result.SOSResult`.

        Parameters
        ----------
        backend : {"clarabel", "dsdp", "scs", "cvxpy-clarabel", "cvxpy-scs"}
            The direct sparse Clarabel backend, DSDP, SCS, or cvxpy (a cross-check).
        verbose : bool
            Print the solver's log.
        fallback : Fallback or sequence of Fallback, optional
            When the answer's verdict calls for it, solve again with another backend
            (:mod:`toolbox.sos.fallback`); the answer kept records it in ``fallback_from``.
        **settings
            Solver settings of the first backend (Clarabel: ``max_iter``, ``tol_gap_abs``, ...;
            DSDP: ``gap_tol``, ``max_iter``, ``start``, a decision vector to begin at,
            :meth:`point`, and ``working_set``, a :class:`~toolbox.sos.working_set.WorkingSet`
            to solve by constraint generation); a fallback solves with its backend's defaults.

        Returns
        -------
        SOSResult
        """
        from .backends import solve_program
        from .fallback import Fallback, solve_with_fallbacks

        if fallback is None:
            return solve_program(self, backend=backend, verbose=verbose, **settings)
        fallbacks = (fallback,) if isinstance(fallback, Fallback) else tuple(fallback)

        calls = []

        def once(prog, name):
            mine = {} if calls else settings  # the settings are the first backend's
            calls.append(name)
            return solve_program(prog, backend=name, verbose=verbose, **mine)

        return solve_with_fallbacks(self, backend, fallbacks, once)

    def size(self) -> dict:
        """Problem size: decision variables, Gram blocks, equations.

        Returns
        -------
        dict
            ``decisions``, ``gram_blocks``, ``largest_gram``, ``gram_variables``, ``equations``.
        """
        sos = [c for c in self.constraints if c.kind == "sos"]
        return {
            "decisions": self.n_dec,
            "gram_blocks": sum(len(c.blocks) for c in sos),
            "largest_gram": max((max(c.block_sizes, default=0) for c in sos), default=0),
            "gram_variables": sum(c.n_gram for c in sos),
            "equations": sum(len(c.keys) for c in self.constraints),
        }
