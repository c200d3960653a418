"""Split model terms into polynomial parts and non-polynomial atoms.

A CasADi SX expression in the states is expanded into a finite sum of terms
``coef · x^m · Π_k a_k(x)^{p_k}``, where ``x^m`` is a monomial of the states
and each ``a_k`` is a *non-polynomial atom*: a transcendental function of the
states (``sin θ``), the inverse of a state monomial (``1/Vx``), the inverse of
another expression, or a *divided atom* ``φ(x_j)/x_j`` created when a term is
factored through a state it only enters non-polynomially (``sin θ = (sin θ/θ)θ``).

This is the first stage of the polynomial fuzzy modelling (2)-(3): the
polynomial parts stay in the rule matrices, the atoms become sector
nonlinearities.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from toolbox.errors import FuzzyModelError
from toolbox.sos import AffinePoly
from toolbox.sos.errors import NonPolynomialError, UnknownIndeterminateError

__all__ = [
    "Atom",
    "AtomTable",
    "Poly",
    "TermKey",
    "affine_poly_from_sx",
    "expand",
    "poly_add",
    "poly_mul",
    "poly_scale",
    "poly_to_sx",
]

#: (monomial exponents over the states, sorted ((atom index, power), ...))
TermKey = tuple[tuple[int, ...], tuple[tuple[int, int], ...]]
#: A polynomial in the states with atom factors: {TermKey: coefficient}
Poly = dict[TermKey, float]

_TAYLOR_ORDER = 6  # terms kept in the series of a divided atom near its removable singularity
_TAYLOR_RADIUS = 1e-3  # |x_j| below which that series is used; its error is ≲ 1e-3^6/6! · |φ⁽⁷⁾|


@dataclass
class Atom:
    """One non-polynomial factor of a model term.

    Attributes
    ----------
    key : str
        Canonical text used to recognise the same atom in different terms.
    expr : casadi.SX
        The atom as a safe SX expression of the states (no 0/0 anywhere).
    depends : tuple of int
        Indices of the states it depends on.
    kind : str
        ``"function"``, ``"inverse"``, ``"state"`` (a premise state treated as an
        atom) or ``"divided"`` (``φ(x_j)/x_j`` with ``φ(0) = 0``).
    base : int or None
        For a divided atom, the index of φ in the table.
    divisor : int or None
        For a divided atom, the state index j.
    """

    key: str
    expr: ca.SX
    depends: tuple[int, ...]
    kind: str
    base: int | None = None
    divisor: int | None = None


@dataclass
class AtomTable:
    """The atoms met so far, with the state symbols they are written in."""

    x: ca.SX
    names: list[str]
    atoms: list[Atom] = field(default_factory=list)
    _index: dict[str, int] = field(default_factory=dict)
    # polynomial denominators up to a constant factor: normalised form → (atom, its factor)
    _denominators: dict[tuple, tuple[int, float]] = field(default_factory=dict)

    def add(self, atom: Atom) -> int:
        """Insert an atom (or find the equal one already there) and return its index.

        Parameters
        ----------
        atom : Atom
            The atom.

        Returns
        -------
        int
            Its index in the table.
        """
        if atom.key in self._index:
            return self._index[atom.key]
        self.atoms.append(atom)
        self._index[atom.key] = len(self.atoms) - 1
        return len(self.atoms) - 1

    def depends(self, expr: ca.SX) -> tuple[int, ...]:
        """State indices an expression depends on.

        Parameters
        ----------
        expr : ca.SX
            An expression of the states.

        Returns
        -------
        tuple[int, ...]
            Sorted state indices.
        """
        return tuple(j for j in range(self.x.numel()) if ca.depends_on(expr, self.x[j]))

    def function_atom(self, expr: ca.SX) -> int:
        """Atom for a transcendental (or otherwise non-polynomial) expression.

        Parameters
        ----------
        expr : ca.SX
            The expression.

        Returns
        -------
        int
            The atom's index.
        """
        return self.add(Atom(key=str(expr), expr=expr, depends=self.depends(expr), kind="function"))

    def inverse_state_atom(self, j: int) -> int:
        """Atom ``1/x_j``.

        Parameters
        ----------
        j : int
            The state's index.

        Returns
        -------
        int
            The atom's index.
        """
        return self.add(
            Atom(key=f"1/{self.names[j]}", expr=1 / self.x[j], depends=(j,), kind="inverse")
        )

    def inverse_atom(self, den: ca.SX) -> int:
        """Atom ``1/den`` for a denominator that is not a state monomial.

        Parameters
        ----------
        den : ca.SX
            The denominator.

        Returns
        -------
        int
            The atom's index.
        """
        return self.add(
            Atom(key=f"1/({den})", expr=1 / den, depends=self.depends(den), kind="inverse")
        )

    def polynomial_inverse_atom(self, den: ca.SX, poly: dict) -> tuple[int, float]:
        """Atom ``1/p`` for a polynomial denominator, shared by every constant multiple of p.

        ``poly`` is den expanded. Returns the atom and the factor k with ``1/den = k·atom``:
        1/(1280(15 + Vx)) and 1/(15 + Vx) are one atom, as 1/(1280Vx) and 1/Vx are.

        Parameters
        ----------
        den : ca.SX
            The denominator.
        poly : Poly
            ``den`` expanded.

        Returns
        -------
        tuple[int, float]
            The atom's index and k.
        """
        if not poly:
            raise FuzzyModelError(f"the denominator {den} is identically zero")
        lead = max(poly, key=lambda key: (sum(key[0]), key[0]))
        c = poly[lead]
        norm = tuple(sorted((key, v / c) for key, v in poly.items()))
        if norm in self._denominators:
            idx, c0 = self._denominators[norm]
            return idx, c0 / c
        idx = self.inverse_atom(den)
        self._denominators[norm] = (idx, c)
        return idx, 1.0

    def state_atom(self, j: int) -> int:
        """The state ``x_j`` itself, used when ``x_j`` is a premise variable.

        Parameters
        ----------
        j : int
            The state's index.

        Returns
        -------
        int
            The atom's index.
        """
        return self.add(Atom(key=self.names[j], expr=self.x[j], depends=(j,), kind="state"))

    def shifted_atom(self, base: int, value: float) -> int:
        """Atom ``φ(x) − φ(0)`` of a function atom φ, which vanishes at x = 0.

        Parameters
        ----------
        base : int
            The index of the function atom φ.
        value : float
            φ(0).

        Returns
        -------
        int
            The atom's index.
        """
        phi = self.atoms[base]
        key = f"({phi.key})-{value!r}"
        return self.add(Atom(key=key, expr=phi.expr - value, depends=phi.depends, kind="function"))

    def divided_atom(self, base: int, j: int) -> int:
        """Atom ``φ(x_j)/x_j`` for a single-variable atom φ with φ(0) = 0.

        Near ``x_j = 0`` it is evaluated by its Taylor series, so the expression
        is finite everywhere (the singularity is removable). Generated code
        computes both branches of ``if_else``, so the quotient's divisor is
        guarded too: no division by zero anywhere, even where the series is used.

        Parameters
        ----------
        base : int
            The index of the atom φ.
        j : int
            The state it is divided by.

        Returns
        -------
        int
            The atom's index.
        """
        phi = self.atoms[base]
        xj = self.x[j]
        coeffs = taylor_coefficients(phi.expr, xj, _TAYLOR_ORDER + 1)
        series = sum(coeffs[k + 1] * xj**k for k in range(_TAYLOR_ORDER))
        near = ca.fabs(xj) < _TAYLOR_RADIUS
        expr = ca.if_else(near, series, phi.expr / ca.if_else(near, 1.0, xj))
        return self.add(
            Atom(
                key=f"({phi.key})/{self.names[j]}",
                expr=expr,
                depends=(j,),
                kind="divided",
                base=base,
                divisor=j,
            )
        )


def taylor_coefficients(expr: ca.SX, var: ca.SX, order: int) -> list[float]:
    """Coefficients ``c_k = expr^(k)(0)/k!`` for k = 0..order of a function of ``var`` alone.

    Parameters
    ----------
    expr : ca.SX
        A function of ``var`` alone.
    var : ca.SX
        The variable.
    order : int
        The highest order.

    Returns
    -------
    list[float]
        c_0, …, c_order.
    """
    out = []
    d = expr
    for k in range(order + 1):
        val = ca.Function("t", [var], [d])(0.0)
        out.append(float(val) / math.factorial(k))
        d = ca.jacobian(d, var)
    return out


# -- algebra on Poly --------------------------------------------------------
def _accumulate(out: Poly, key: TermKey, value: float) -> None:
    s = out.get(key, 0.0) + value
    if s == 0.0:
        out.pop(key, None)  # exact cancellation: keep the term list minimal
    else:
        out[key] = s


def poly_add(a: Poly, b: Poly, scale: float = 1.0) -> Poly:
    """a + scale·b, dropping exact zeros.

    Parameters
    ----------
    a : Poly
        A polynomial with atom factors.
    b : Poly
        Another.
    scale : float, optional
        The factor of b.

    Returns
    -------
    Poly
    """
    out = dict(a)
    for k, v in b.items():
        _accumulate(out, k, scale * v)
    return out


def poly_scale(a: Poly, s: float) -> Poly:
    """s·a.

    Parameters
    ----------
    a : Poly
        A polynomial with atom factors.
    s : float
        The factor.

    Returns
    -------
    Poly
    """
    return {} if s == 0.0 else {k: s * v for k, v in a.items()}


def _merge_atoms(a: tuple[tuple[int, int], ...], b: tuple[tuple[int, int], ...]):
    acc: dict[int, int] = dict(a)
    for i, p in b:
        acc[i] = acc.get(i, 0) + p
    return tuple(sorted((i, p) for i, p in acc.items() if p != 0))


def poly_mul(a: Poly, b: Poly) -> Poly:
    """a·b with monomials and atom powers multiplied out.

    Parameters
    ----------
    a : Poly
        A polynomial with atom factors.
    b : Poly
        Another.

    Returns
    -------
    Poly
    """
    out: Poly = {}
    for (ma, aa), ca_ in a.items():
        for (mb, ab), cb in b.items():
            key = (tuple(i + j for i, j in zip(ma, mb, strict=True)), _merge_atoms(aa, ab))
            _accumulate(out, key, ca_ * cb)
    return out


def _const(n: int, c: float) -> Poly:
    return {} if c == 0.0 else {((0,) * n, ()): float(c)}


# -- expansion ------------------------------------------------------------------
class _Expander:
    def __init__(self, table: AtomTable, where: str) -> None:
        self.table = table
        self.n = table.x.numel()
        self.where = where
        self.index = {table.x[j].element_hash(): j for j in range(self.n)}
        self.memo: dict[int, Poly] = {}

    def run(self, e: ca.SX) -> Poly:
        key = e.element_hash()
        if key not in self.memo:
            self.memo[key] = self._expand(e)
        return self.memo[key]

    def _constant(self, e: ca.SX) -> float:
        val = float(ca.evalf(e))
        if not math.isfinite(val):
            raise FuzzyModelError(f"{self.where}: constant sub-expression {e} is not finite")
        return val

    def _power(self, base: ca.SX, p: float, whole: ca.SX) -> Poly:
        if p == round(p) and p >= 0:
            out = _const(self.n, 1.0)
            b = self.run(base)
            for _ in range(round(p)):
                out = poly_mul(out, b)
            return out
        if p == round(p) and p < 0:
            return self._inverse(base, round(-p))
        return self._atom(whole)

    def _inverse(self, den: ca.SX, power: int = 1) -> Poly:
        d = self.run(den)
        if len(d) == 1:
            (((mono, atoms), coef),) = d.items()
            if not atoms:
                # c·x^m: 1/den = c⁻¹ Π (1/x_j)^{m_j}, so 1/Vx is one atom wherever it appears
                inv = tuple(
                    sorted(
                        (self.table.inverse_state_atom(j), m * power)
                        for j, m in enumerate(mono)
                        if m
                    )
                )
                return {((0,) * self.n, inv): coef ** (-power)}
        if all(not atoms for _mono, atoms in d):  # a polynomial: shared up to a constant
            idx, k = self.table.polynomial_inverse_atom(den, d)
            return {((0,) * self.n, ((idx, power),)): k**power}
        idx = self.table.inverse_atom(den)
        return {((0,) * self.n, ((idx, power),)): 1.0}

    def _atom(self, e: ca.SX) -> Poly:
        return {((0,) * self.n, ((self.table.function_atom(e), 1),)): 1.0}

    def _expand(self, e: ca.SX) -> Poly:
        if e.is_constant():
            return _const(self.n, self._constant(e))
        if e.is_symbolic():
            j = self.index.get(e.element_hash())
            if j is None:
                raise FuzzyModelError(f"{self.where}: symbol '{e.name()}' is not a state")
            mono = [0] * self.n
            mono[j] = 1
            return {(tuple(mono), ()): 1.0}
        if not ca.depends_on(e, self.table.x):
            return _const(self.n, self._constant(e))
        op = e.op()
        if op == ca.OP_ADD:
            return poly_add(self.run(e.dep(0)), self.run(e.dep(1)))
        if op == ca.OP_SUB:
            return poly_add(self.run(e.dep(0)), self.run(e.dep(1)), -1.0)
        if op == ca.OP_NEG:
            return poly_scale(self.run(e.dep(0)), -1.0)
        if op == ca.OP_TWICE:
            return poly_scale(self.run(e.dep(0)), 2.0)
        if op == ca.OP_MUL:
            return poly_mul(self.run(e.dep(0)), self.run(e.dep(1)))
        if op == ca.OP_SQ:
            a = self.run(e.dep(0))
            return poly_mul(a, a)
        if op == ca.OP_DIV:
            return poly_mul(self.run(e.dep(0)), self._inverse(e.dep(1)))
        if op == ca.OP_INV:
            return self._inverse(e.dep(0))
        if op in (ca.OP_POW, ca.OP_CONSTPOW) and not ca.depends_on(e.dep(1), self.table.x):
            return self._power(e.dep(0), self._constant(e.dep(1)), e)
        return self._atom(e)


def expand(expr: ca.SX, table: AtomTable, where: str = "expression") -> Poly:
    """Expand a scalar SX expression of the states into polynomial × atom terms.

    Parameters
    ----------
    expr : casadi.SX
        Scalar expression whose only symbols are the table's states.
    table : AtomTable
        Receives the atoms found; equal atoms in different terms share an index.
    where : str
        Names the expression in error messages.

    Returns
    -------
    Poly
        ``{(monomial, atom powers): coefficient}``. Evaluating :func:`poly_to_sx`
        of the result reproduces ``expr`` exactly (up to rounding).
    """
    if expr.numel() != 1:
        raise FuzzyModelError(f"{where}: expected a scalar expression, got shape {expr.shape}")
    return _Expander(table, where).run(expr)


def poly_to_sx(poly: Poly, table: AtomTable, atom_values: Iterable[ca.SX] | None = None) -> ca.SX:
    """Rebuild an SX expression from a Poly; atoms take ``atom_values`` if given.

    Parameters
    ----------
    poly : Poly
        A polynomial with atom factors.
    table : AtomTable
        The atoms it refers to.
    atom_values : Iterable[ca.SX], optional
        An expression per atom, in place of the atoms' own.

    Returns
    -------
    ca.SX
    """
    values = list(atom_values) if atom_values is not None else [a.expr for a in table.atoms]
    out = ca.SX(0)
    for (mono, atoms), coef in poly.items():
        t = ca.SX(coef)
        for j, m in enumerate(mono):
            if m:
                t = t * table.x[j] ** m
        for i, p in atoms:
            t = t * values[i] ** p
        out = out + t
    return out


def affine_poly_from_sx(expr, symbols) -> AffinePoly:
    """Exact conversion of a polynomial CasADi SX expression (matrix) in ``symbols``.

    The bridge from the symbolic plant to the SOS engine (:class:`toolbox.sos.AffinePoly`).

    Parameters
    ----------
    expr : ca.SX
        A polynomial expression (matrix).
    symbols : ca.SX
        The indeterminates.

    Returns
    -------
    AffinePoly
        The same polynomial for the SOS engine.

    Raises
    ------
    NonPolynomialError
        When an entry contains a non-polynomial operation (sin, division by
        a variable, ...).
    UnknownIndeterminateError
        When an entry uses a symbol that is not among ``symbols``.
    """
    x = ca.vertcat(*symbols) if isinstance(symbols, (list, tuple)) else symbols
    names = [x[k].name() for k in range(x.numel())]
    expr = ca.SX(expr)
    n = x.numel()
    out = AffinePoly.zeros(expr.shape, n)
    for r in range(expr.shape[0]):
        for c in range(expr.shape[1]):
            table = AtomTable(x, names)
            try:
                poly = expand(expr[r, c], table, f"entry ({r}, {c})")
            except FuzzyModelError as exc:
                raise UnknownIndeterminateError(
                    f"entry ({r}, {c}) of {expr[r, c]}: {exc}; the indeterminates are {names}"
                ) from None
            if table.atoms:
                raise NonPolynomialError(
                    f"entry ({r}, {c}) = {expr[r, c]} is not polynomial: it contains "
                    f"{', '.join(a.key for a in table.atoms)}; the SOS engine takes polynomials "
                    "only (use the fuzzy model's sector rules for non-polynomial terms)"
                )
            for (mono, _atoms), coef in poly.items():
                e = np.zeros((expr.shape[0], expr.shape[1]))
                e[r, c] = coef
                out = out + AffinePoly(n, expr.shape, {mono: sp.csr_matrix(e.reshape(-1, 1))})
    return out
