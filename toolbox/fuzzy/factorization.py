"""Write a vector field as a state-dependent matrix times the state: ``f(x) = A(x)x``.

The factorisation behind the plant rules (2) is not unique: ``Vx sin θ`` can be
``(sin θ)·Vx`` or ``(Vx sin θ/θ)·θ``, and the choice decides whether the later
SOS conditions are feasible. The default picks, term by term, the factor
whose contribution to ``A(x₀)`` best matches the Jacobian ``∂f/∂x(x₀)`` at the
nominal operating point; among equally good choices it prefers the lowest
polynomial degree in the non-premise states (rows without an input cannot
compensate polynomial terms), then one that adds no new atom, then a
polynomial factor, then the lowest state index. Users can
steer it per equation (``prefer``) or pass A(x) outright.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.errors import FactorizationError
from toolbox.fuzzy.atoms import AtomTable, Poly, poly_add, poly_to_sx

__all__ = ["FactorChoice", "factor_rows"]

_TIE = 1e-9  # relative Jacobian mismatch below which two choices count as equally good


@dataclass(frozen=True)
class FactorChoice:
    """How one additive term of one component was factored.

    Attributes
    ----------
    row : int
        Component (equation) index.
    term : str
        The term as text.
    column : int
        State index factored out (the column of A(x) that receives the term).
    mismatch : float
        ‖contribution to A(x₀) − term Jacobian at x₀‖ / ‖term Jacobian at x₀‖.
    alternatives : tuple of int
        The other admissible columns.
    reason : str
        Which rule decided: ``"jacobian"``, ``"degree"``, ``"reuse"``,
        ``"polynomial"``, ``"index"``, ``"prefer"`` or ``"only"``.
    """

    row: int
    term: str
    column: int
    mismatch: float
    alternatives: tuple[int, ...]
    reason: str


@dataclass
class _Candidate:
    column: int
    poly: Poly  # the A(x) entry contribution
    new_atom: str | None  # key of a divided atom it would create
    mismatch: float = 0.0


def _term_sx(key, coef, table: AtomTable) -> ca.SX:
    return poly_to_sx({key: coef}, table)


def _eval(expr: ca.SX, table: AtomTable, x0: np.ndarray) -> np.ndarray:
    return np.asarray(ca.Function("e", [table.x], [expr])(x0), dtype=float)


def _vanishes_at_zero(table: AtomTable, atom_idx: int, j: int) -> bool:
    atom = table.atoms[atom_idx]
    x0 = np.zeros(table.x.numel())
    with np.errstate(all="ignore"):
        val = float(_eval(atom.expr, table, x0).ravel()[0])
    return val == 0.0


def _atom_at_zero(table: AtomTable, a: int) -> float:
    with np.errstate(all="ignore"):
        return float(_eval(table.atoms[a].expr, table, np.zeros(table.x.numel())).ravel()[0])


def _shift_constants(row: Poly, table: AtomTable, size: float = 0.0) -> Poly:
    """Split each function term ``c·φ(x)`` with ``φ(0) ≠ 0`` into ``c·(φ(x) − φ(0)) + c·φ(0)``.

    ``√(1 + p²) − 1`` or ``eᵖ − 1`` vanish at 0 only as sums: each term alone has
    no factor x_j. Shifted, every term vanishes and the constants cancel. The
    split is made only when it leaves the row's constant at round-off (relative
    1e-12), which is then dropped: a row that does not vanish at 0 is left as it
    was, for :func:`factor_rows` to report. A polynomial row whose constant is
    round-off of its other coefficients (a plant shifted to its operating point,
    :func:`toolbox.model.operating_point.deviation_model`) loses that constant;
    :meth:`toolbox.fuzzy.fuzzy_model.FuzzyModel.exactness` measures the model
    against the plant either way.
    """
    n = table.x.numel()
    zero = ((0,) * n, ())
    out: Poly = {}
    const, scale = row.get(zero, 0.0), 0.0  # scale: of the function terms' constants
    for key, coef in row.items():
        mono, atoms = key
        if key == zero:
            continue
        if (
            not any(mono)
            and len(atoms) == 1
            and table.atoms[atoms[0][0]].kind in ("function", "inverse")
        ):
            a, power = atoms[0]
            if power != 1:  # φᵏ as one function atom, so that it can be shifted whole
                a = table.function_atom(table.atoms[a].expr ** power)
            value = _atom_at_zero(table, a)
            if value != 0.0 and np.isfinite(value):
                shifted = ((0,) * n, ((table.shifted_atom(a, value), 1),))
                out = poly_add(out, {shifted: coef})
                const += coef * value
                scale += abs(coef * value)
                continue
        out = poly_add(out, {key: coef})
    # round-off: relative to the constants that cancel in the expansion and to ``size``, the
    # row's term_size (a plant shifted to an operating point found to 1e-18 leaves φ(0) ≈ 1e-17
    # in its atoms, against terms of order 1)
    coefs = max((abs(c) for k, c in row.items() if k != zero), default=0.0)
    if scale == 0.0:  # no function term to shift: only a round-off constant may be dropped
        if const != 0.0 and abs(const) <= 1e-12 * size and coefs > 0:
            return {k: c for k, c in row.items() if k != zero}
        return row
    if abs(const) > 1e-12 * max(scale + abs(row.get(zero, 0.0)), size):
        return row
    return out


def _candidates(key, coef, table: AtomTable) -> list[_Candidate]:
    mono, atoms = key
    out = []
    for j, m in enumerate(mono):
        if m:
            reduced = tuple(e - (1 if i == j else 0) for i, e in enumerate(mono))
            out.append(_Candidate(j, {(reduced, atoms): coef}, None))
    for pos, (a, p) in enumerate(atoms):
        atom = table.atoms[a]
        if p != 1 or len(atom.depends) != 1 or atom.kind not in ("function", "state"):
            continue
        j = atom.depends[0]
        if mono[j] or not _vanishes_at_zero(table, a, j):
            continue
        div_key = f"({atom.key})/{table.names[j]}"
        d = table.divided_atom(a, j)
        rest = atoms[:pos] + atoms[pos + 1 :] + ((d, 1),)
        out.append(_Candidate(j, {(mono, tuple(sorted(rest))): coef}, div_key))
    return out


def _no_factor_error(what, r, row: Poly, key, coef, table: AtomTable) -> FactorizationError:
    """Why a term has no factor x_j: the row is not zero at the origin, or the term alone."""
    at_zero = float(_eval(poly_to_sx(row, table), table, np.zeros(table.x.numel())).ravel()[0])
    term = _term_sx(key, coef, table)
    if not any(key[0]) and not key[1] and at_zero == 0.0:  # a constant that nothing shifted cancels
        return FactorizationError(
            f"{what}[{r}]: the constant {coef:g} cancels at x = 0 only against terms that could "
            "not be shifted to vanish there (a function of several states, or a power of one). "
            "Write those terms as functions that vanish at the origin, or give A(x) outright "
            "(overrides={'A': ...})."
        )
    if at_zero != 0.0:
        return FactorizationError(
            f"{what}[{r}] = {at_zero:.6g} at x = 0 (from the term {term}): the origin is not an "
            "equilibrium of the model, and (2) needs f(0) = 0. Write the plant in deviation "
            "coordinates around an operating point (x*, u*) with f(x*, u*) = 0, or move a "
            "constant into an input channel."
        )
    return FactorizationError(
        f"{what}[{r}]: the term {term} has no factor x_j: it does not vanish at x = 0 on its "
        "own, and it depends on several states, so no single state can be divided out. Rewrite "
        "it as a sum of terms that each vanish at the origin, or give A(x) outright "
        "(overrides={'A': ...})."
    )


def _free_degree(poly: Poly, premise: tuple[int, ...]) -> int:
    """Highest degree of a Poly in the non-premise states."""
    return max(
        (sum(e for j, e in enumerate(mono) if j not in premise) for (mono, _a) in poly), default=0
    )


def _scored_candidates(rows, table, x0, sizes, what: str
                       ) -> list[tuple[int, object, float, list[_Candidate]]]:  # fmt: skip
    """Every term's candidate factors, each scored by how far its column's slope is from the
    term's Jacobian at the nominal point x0 (``mismatch``)."""
    pending: list[tuple[int, object, float, list[_Candidate]]] = []
    for r, row in enumerate(rows):
        row = _shift_constants(row, table, 0.0 if sizes is None else sizes[r])
        for key, coef in row.items():
            cands = _candidates(key, coef, table)
            if not cands:
                raise _no_factor_error(what, r, row, key, coef, table)
            term_expr = _term_sx(key, coef, table)
            with np.errstate(all="ignore"):
                jac = _eval(ca.jacobian(term_expr, table.x), table, x0).ravel()
            if not np.all(np.isfinite(jac)):
                raise FactorizationError(
                    f"{what}[{r}]: the term {term_expr} has no finite slope at the nominal point "
                    f"{dict(zip(table.names, np.round(x0, 6).tolist(), strict=True))} (e.g. √x at "
                    "x = 0): A(x)x needs a bounded A there. Move the nominal point (and the "
                    "region) away from the singularity, or write the term in a smooth form"
                )
            jn = float(np.linalg.norm(jac))
            for c in cands:
                val = float(_eval(poly_to_sx(c.poly, table), table, x0).ravel()[0])
                contrib = np.zeros_like(jac)
                contrib[c.column] = val
                c.mismatch = (
                    float(np.linalg.norm(contrib - jac)) / max(jn, 1e-300) if jn else abs(val)
                )
            pending.append((r, key, coef, cands))
    return pending


def factor_rows(
    rows: list[Poly],
    table: AtomTable,
    x0: np.ndarray,
    what: str,
    prefer: Mapping[int, int] | None = None,
    premise: tuple[int, ...] = (),
    sizes: list[float] | None = None,
) -> tuple[dict[tuple[int, int], Poly], list[FactorChoice]]:
    """Factor each component ``rows[k](x)`` as ``Σ_j A_kj(x) x_j``.

    Parameters
    ----------
    rows : list of Poly
        Expanded components of the vector field (see :func:`toolbox.fuzzy.atoms.expand`).
    table : AtomTable
        Atom table; divided atoms created here are added to it.
    x0 : ndarray
        Nominal operating point used for the Jacobian-consistency rule.
    what : str
        Name of the field in error messages (``"f(x)"``, ``"h(x)"``, ...).
    prefer : mapping, optional
        ``{row: column}``: factor that row's terms through this state whenever it
        is admissible.
    premise : tuple of int
        Premise states (they become sector atoms); among equally good choices the
        one whose A(x) entry has the lowest polynomial degree in the *other*
        states wins, since the SOS conditions must handle that degree globally.
    sizes : list of float, optional
        Per row, the size a constant is round-off of (:func:`toolbox.model.system.term_size`:
        the terms that cancel at 0, the row over the region): a constant below 10⁻¹² of it
        is dropped. None: only constants that cancel in the expansion.

    Returns
    -------
    entries : dict
        ``{(row, column): Poly}``, the non-zero entries of A(x).
    choices : list of FactorChoice
        One record per additive term, for reports.

    Raises
    ------
    FactorizationError
        When a term does not vanish at x = 0 and so has no factor ``x_j``.

    Notes
    -----
    Builds the ``A_i(x)x`` structure of the plant rules (2)-(3).
    """
    prefer = dict(prefer or {})
    pending = _scored_candidates(rows, table, x0, sizes, what)

    # decided terms first, so that ties can reuse the atoms those terms force
    def best(cands):
        m = min(c.mismatch for c in cands)
        return [c for c in cands if c.mismatch <= m + _TIE * max(1.0, m)]

    def atoms_of(c: _Candidate) -> set[int]:
        return {i for (_m, atoms) in c.poly for i, _p in atoms}

    # atoms forced by terms with a unique best choice; ties then prefer reusing them
    forced: set[int] = set()
    for _r, _key, _coef, cands in pending:
        top = best(cands)
        if len(top) == 1:
            forced |= atoms_of(top[0])

    entries: dict[tuple[int, int], Poly] = {}
    choices: list[FactorChoice] = []
    for r, key, coef, cands in pending:
        top = best(cands)
        reason = "only" if len(cands) == 1 else "jacobian"
        if r in prefer and any(c.column == prefer[r] for c in cands):
            top = [c for c in cands if c.column == prefer[r]]
            reason = "prefer"
        elif len(top) > 1:
            degree = {id(c): _free_degree(c.poly, premise) for c in top}
            low_deg = min(degree.values())
            lean = [c for c in top if degree[id(c)] == low_deg]
            if len(lean) < len(top):
                top, reason = lean, "degree"
            cost = {id(c): len(atoms_of(c) - forced) for c in top}
            low = min(cost.values())
            reuse = [c for c in top if cost[id(c)] == low]
            if len(top) > 1 and len(reuse) < len(top):
                top, reason = reuse, "reuse"
            poly_first = [c for c in top if c.new_atom is None]
            if len(top) > 1 and poly_first and len(poly_first) < len(top):
                top, reason = poly_first, "polynomial"
            if len(top) > 1:
                top, reason = [min(top, key=lambda c: c.column)], "index"
        chosen = top[0]
        forced |= atoms_of(chosen)
        cell = (r, chosen.column)
        entries[cell] = poly_add(entries.get(cell, {}), chosen.poly)
        if not entries[cell]:
            del entries[cell]
        choices.append(
            FactorChoice(
                row=r,
                term=str(_term_sx(key, coef, table)),
                column=chosen.column,
                mismatch=chosen.mismatch,
                alternatives=tuple(c.column for c in cands if c is not chosen),
                reason=reason,
            )
        )
    return entries, choices
