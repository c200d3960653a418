"""Automatic polynomial fuzzy modelling of a stochastic system, eqs. (2)-(3).

:func:`polynomial_fuzzy_model` turns a :class:`~toolbox.model.system.StochasticSystem`
into a :class:`FuzzyModel`: rules ``i = 1..l`` with polynomial matrices
``A_i, B_i, G_i, H_i, O_i, C_i, S_i`` over a monomial basis, and normalised
memberships ``h_i(x)`` usable numerically and as CasADi expressions.

Modes
-----
``"sector"``
    Exact sector nonlinearity. ``reduction="box"`` gives the classical 2^p
    rules for p atoms; ``reduction="simplex"`` encloses the atoms that depend
    on the same states in a simplex (q + 1 rules per group of q atoms).
``"operating-points"``
    The paper's mode: trapezoidal memberships over chosen premise states and
    operating points, local models taken at those points. Not exact; its
    worst-case error is reported by :meth:`FuzzyModel.exactness`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from toolbox.arguments import checked
from toolbox.errors import (
    FactorizationError,
    FuzzyModelError,
    refuse_while_reimported,
)
from toolbox.fuzzy.atoms import AtomTable, Poly, expand, poly_to_sx
from toolbox.fuzzy.factorization import FactorChoice, factor_rows
from toolbox.fuzzy.premises import (
    Coordinate,
    PremiseGroup,
    operating_point_group,
    sector_group,
    simplex_group,
)
from toolbox.model.system import StochasticSystem, term_size
from toolbox.sos.polymatrix import PolyMatrix

__all__ = [
    "DEFAULT_MODE",
    "DEFAULT_REDUCTION",
    "MATRIX_NAMES",
    "FuzzyModel",
    "default_sample_box",
    "polynomial_fuzzy_model",
]

#: The rule matrices of (2): drift A, input B, system fault G, diffusion H, jump O, output C, sensor fault S
MATRIX_NAMES = ("A", "B", "G", "H", "O", "C", "S")

_SAME_DEPTH = 50  # how deep two rules' entries are compared as expressions
_FACTORED = {"A": ("f", "f(x)"), "H": ("h", "h(x)"), "O": ("o", "o(x)"), "C": ("c", "c(x)")}
_DIRECT = {"B": "g", "G": "d_a", "S": "d_s"}


@dataclass
class Rule:
    """One plant rule: the vertex chosen in each premise group."""

    index: int
    vertex: tuple[int, ...]


@dataclass
class FuzzyModel:
    """Polynomial fuzzy model (3) of a stochastic system.

    Attributes
    ----------
    system : StochasticSystem
        The plant it represents.
    mode, reduction : str
        How it was built (see the module docstring).
    table : AtomTable
        The non-polynomial atoms.
    groups : list of PremiseGroup
        Premise groups; rule memberships are products over groups.
    rules : list of Rule
        The l rules.
    matrices : dict
        ``{"A": [A_1, ..., A_l], ...}`` as :class:`PolyMatrix` objects over all states.
    entries : dict
        ``{"A": {(row, col): Poly}}``, the factored matrices with their atoms.
    choices : dict
        ``{"A": [FactorChoice, ...]}``: how each term was factored.
    premise_states : tuple of int
        States the memberships depend on (clamped to the region in memberships).
    """

    system: StochasticSystem
    mode: str
    reduction: str
    table: AtomTable
    groups: list[PremiseGroup]
    rules: list[Rule]
    matrices: dict[str, list[PolyMatrix]]
    entries: dict[str, dict[tuple[int, int], Poly]]
    choices: dict[str, list[FactorChoice]]
    premise_states: tuple[int, ...]
    _membership_fn: ca.Function | None = field(default=None, repr=False)

    @property
    def n_rules(self) -> int:
        """Number of rules l."""
        return len(self.rules)

    def __repr__(self) -> str:
        premises = "; ".join(", ".join(g.labels) for g in self.groups) or "none"
        reduction = f", {self.reduction}" if self.mode == "sector" else ""
        return (f"FuzzyModel({self.system.name!r}, {self.mode}{reduction}: {self.n_rules} rules, "
                f"premises {premises})")  # fmt: skip

    # -- memberships --------------------------------------------------------------
    def clamped_state(self, x: ca.SX) -> ca.SX:
        """The state with each bounded premise state clamped to the region.

        Parameters
        ----------
        x : ca.SX
            The state symbols.

        Returns
        -------
        ca.SX
        """
        parts = []
        for j in range(self.system.n_states):
            name = self.system.state_names[j]
            if j in self.premise_states and name in self.system.region:
                lo, hi = self.system.region[name]
                parts.append(ca.fmin(ca.fmax(x[j], lo), hi))
            else:
                parts.append(x[j])
        return ca.vertcat(*parts)

    def group_weights_sx(self, x: ca.SX) -> list[ca.SX]:
        """The weights of each premise group's vertices at x (premises clamped to the region).

        A rule's membership (3) is the product of its vertices' weights; each
        group's weights sum to 1.

        Parameters
        ----------
        x : ca.SX
            The state symbols.

        Returns
        -------
        list[ca.SX]
            One list of vertex weights per premise group, as an SX column each.
        """
        xc = self.clamped_state(x)
        atoms = ca.substitute([a.expr for a in self.table.atoms], [self.system.x], [xc])
        group_weights = []
        for g in self.groups:
            if g.kind == "operating-points":
                group_weights.append(g.weights_sx([], xc[g.depends[0]]))
            else:
                vals = [self._coord_value(c, atoms) for c in g.coordinates]
                group_weights.append(g.weights_sx(vals))
        return group_weights

    def membership_sx(self, x: ca.SX) -> ca.SX:
        """Memberships ``h_i(x)`` of (3) as an SX column (premises clamped to the region).

        Parameters
        ----------
        x : ca.SX
            The state symbols.

        Returns
        -------
        ca.SX
            (l, 1) memberships.
        """
        return ca.vertcat(*self._products(self.group_weights_sx(x), range(len(self.groups))))

    def _products(self, weights: list[ca.SX], groups) -> list[ca.SX]:
        """``Π_{g ∈ groups} w_g[v_g]`` for each rule's vertex v."""
        out = []
        for rule in self.rules:
            h = ca.SX(1)
            for g in groups:
                h = h * weights[g][rule.vertex[g]]
            out.append(h)
        return out

    def blend_sx(self, x: ca.SX, matrices: list[ca.SX]) -> ca.SX:
        """``Σ_i h_i(x) M_i``: rule matrices blended by the memberships (3), entry by entry.

        An entry that depends on the vertices of only some premise groups is
        blended with the product of those groups' weights alone, because each
        group's weights sum to 1 over a full product of vertices: the same value
        as the plain sum over rules, at a fraction of the operations (an entry
        that all rules share costs none).

        Parameters
        ----------
        x : casadi.SX
            The plant state.
        matrices : list of casadi.SX
            One matrix per rule, in rule order, all of one shape.

        Returns
        -------
        ca.SX
            The blended matrix.
        """
        if len(matrices) != self.n_rules:
            raise FuzzyModelError(f"blend_sx: {len(matrices)} matrices for {self.n_rules} rules")
        weights = self.group_weights_sx(x)
        full = len({r.vertex for r in self.rules}) == math.prod(len(w) for w in weights)
        out = ca.SX.zeros(*matrices[0].shape)
        for r, c in np.ndindex(*matrices[0].shape):
            entries = [M[r, c] for M in matrices]
            groups = self._entry_groups(entries) if full else range(len(weights))
            seen: dict[tuple, ca.SX] = {}
            for rule, h, e in zip(
                self.rules, self._products(weights, groups), entries, strict=True
            ):
                seen.setdefault(tuple(rule.vertex[g] for g in groups), h * e)
            out[r, c] = entries[0] if not groups else ca.sum1(ca.vertcat(*seen.values()))
        return out

    def _entry_groups(self, entries: list[ca.SX]) -> tuple[int, ...]:
        """The premise groups whose vertex changes the entry (rules differing in that group only)."""
        depends = []
        for g in range(len(self.groups)):
            first: dict[tuple, ca.SX] = {}
            for rule, e in zip(self.rules, entries, strict=True):
                key = rule.vertex[:g] + rule.vertex[g + 1 :]
                if not ca.is_equal(first.setdefault(key, e), e, _SAME_DEPTH):
                    depends.append(g)
                    break
        return tuple(depends)

    @staticmethod
    def _coord_value(coord: Coordinate, atoms: list[ca.SX]) -> ca.SX:
        out = ca.SX(1)
        for idx, p in coord:
            out = out * atoms[idx] ** p
        return out

    def membership_function(self) -> ca.Function:
        """CasADi Function ``x ↦ h(x)``.

        Returns
        -------
        ca.Function
        """
        if self._membership_fn is None:
            self._membership_fn = ca.Function(
                "membership", [self.system.x], [self.membership_sx(self.system.x)], ["x"], ["h"]
            )
        return self._membership_fn

    def membership(self, xs: np.ndarray) -> np.ndarray:
        """Memberships at the rows of ``xs`` (N, n) → (N, l).

        Parameters
        ----------
        xs : ndarray
            (N, n) states.

        Returns
        -------
        ndarray
            (N, l) memberships.
        """
        xs = np.atleast_2d(np.asarray(xs, dtype=float))
        return np.asarray(self.membership_function()(xs.T)).reshape(self.n_rules, -1).T

    # -- blended model ------------------------------------------------------------
    def blend(self, name: str, xs: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """``Σ_i h_i(x) M_i(x)`` at the rows of ``xs`` → (N, rows, cols).

        Parameters
        ----------
        name : str
            A rule matrix: ``"A"``, ``"B"``, ``"G"``, ``"C"``, ``"S"``, ``"H"`` or ``"O"``.
        xs : ndarray
            (N, n) states.
        h : ndarray, optional
            (N, l) memberships at ``xs``, when already computed.

        Returns
        -------
        ndarray
            (N, rows, cols).
        """
        xs = np.atleast_2d(np.asarray(xs, dtype=float))
        h = self.membership(xs) if h is None else h
        out = None
        for i, mat in enumerate(self.matrices[name]):
            term = h[:, i, None, None] * mat(xs)
            out = term if out is None else out + term
        return out

    def drift(self, xs, us, fas) -> np.ndarray:
        """Fuzzy drift ``Σ h_i (A_i x + B_i u + G_i f_a)`` (rows of xs, us, fas) → (N, n).

        Parameters
        ----------
        xs : ndarray
            (N, n) states.
        us : ndarray
            (N, m) inputs.
        fas : ndarray
            (N, ·) actuator faults.

        Returns
        -------
        ndarray
            (N, n).
        """
        xs = np.atleast_2d(xs)
        h = self.membership(xs)
        out = np.einsum("nij,nj->ni", self.blend("A", xs, h), xs)
        out += np.einsum("nij,nj->ni", self.blend("B", xs, h), np.atleast_2d(us))
        if self.system.n_actuator_faults:
            out += np.einsum("nij,nj->ni", self.blend("G", xs, h), np.atleast_2d(fas))
        return out

    def output(self, xs, fss) -> np.ndarray:
        """Fuzzy output ``Σ h_i (C_i x + S_i f_s)`` → (N, m).

        Parameters
        ----------
        xs : ndarray
            (N, n) states.
        fss : ndarray
            (N, ·) sensor faults.

        Returns
        -------
        ndarray
            (N, p).
        """
        xs = np.atleast_2d(xs)
        h = self.membership(xs)
        out = np.einsum("nij,nj->ni", self.blend("C", xs, h), xs)
        if self.system.n_sensor_faults:
            out += np.einsum("nij,nj->ni", self.blend("S", xs, h), np.atleast_2d(fss))
        return out

    def diffusion(self, xs) -> np.ndarray:
        """Fuzzy diffusion ``Σ h_i H_i x`` → (N, n).

        Parameters
        ----------
        xs : ndarray
            (N, n) states.

        Returns
        -------
        ndarray
            (N, n).
        """
        xs = np.atleast_2d(xs)
        return np.einsum("nij,nj->ni", self.blend("H", xs), xs)

    def jump(self, xs) -> np.ndarray:
        """Fuzzy jump ``Σ h_i O_i x`` → (N, n).

        Parameters
        ----------
        xs : ndarray
            (N, n) states.

        Returns
        -------
        ndarray
            (N, n).
        """
        xs = np.atleast_2d(xs)
        return np.einsum("nij,nj->ni", self.blend("O", xs), xs)

    # -- checks ---------------------------------------------------------------
    def exactness(
        self,
        n_samples: int = 10_000,
        seed: int = 0,
        sample_box: Mapping[str, tuple[float, float]] | None = None,
    ) -> dict[str, dict]:
        """Compare the fuzzy model (3) with the nonlinear plant (1) at random points.

        States are drawn uniformly in :func:`default_sample_box` (the region on
        bounded states), inputs and faults standard normal.

        Parameters
        ----------
        n_samples : int, optional
            How many points.
        seed : int, optional
            Seed of the points (:class:`numpy.random.SeedSequence`).
        sample_box : Mapping[str, tuple[float, float]], optional
            ``{state: (lo, hi)}`` overriding the sampled range of those states.

        Returns
        -------
        dict
            Per term (``drift``, ``output``, ``diffusion``, ``jump``):
            ``max_relative_error`` (max over points of ``‖Δ‖∞ / ‖F‖∞``, the
            denominator floored at 1e-8 × its median), ``worst_point``,
            and ``per_component`` (``max |Δ_k| / max |F_k|``, the error normalised
            by the size of that component over the samples).
        """
        sys = self.system
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        lo, hi = default_sample_box(sys, sample_box)
        xs = rng.uniform(lo, hi, size=(n_samples, sys.n_states))
        us = rng.standard_normal((n_samples, sys.n_inputs))
        fas = rng.standard_normal((n_samples, sys.n_actuator_faults))
        fss = rng.standard_normal((n_samples, sys.n_sensor_faults))
        true = {
            "drift": _apply(
                sys.evaluate("f", xs, mean=True)[:, :, 0],
                sys.evaluate("g", xs),
                us,
                sys.evaluate("d_a", xs),
                fas,
            ),
            "output": _apply(sys.evaluate("c", xs)[:, :, 0], sys.evaluate("d_s", xs), fss),
            "diffusion": sys.evaluate("h", xs, mean=True)[:, :, 0],
            "jump": sys.evaluate("o", xs, mean=True)[:, :, 0],
        }
        fuzzy = {
            "drift": self.drift(xs, us, fas),
            "output": self.output(xs, fss),
            "diffusion": self.diffusion(xs),
            "jump": self.jump(xs),
        }
        report = {}
        for key, t in true.items():
            delta = np.abs(fuzzy[key] - t)
            mag = np.max(np.abs(t), axis=1)
            floor = 1e-8 * max(float(np.median(mag)), 1e-300)
            rel = np.max(delta, axis=1) / np.maximum(mag, floor)
            worst = int(np.argmax(rel))
            comp_scale = np.max(np.abs(t), axis=0)
            per_comp = np.where(
                comp_scale > 0, np.max(delta, axis=0) / np.where(comp_scale > 0, comp_scale, 1), 0.0
            )
            report[key] = {
                "max_relative_error": float(rel[worst]) if rel.size else 0.0,
                "worst_point": dict(zip(sys.state_names, xs[worst].tolist(), strict=True)),
                "per_component": per_comp.tolist(),
            }
        return report

    def atoms_used(self) -> list[int]:
        """Indices of the atoms that appear in the factored matrices.

        Returns
        -------
        list[int]
            Sorted atom indices.
        """
        used = {
            i
            for ent in self.entries.values()
            for poly in ent.values()
            for (_m, atoms) in poly
            for i, _p in atoms
        }
        return sorted(used)

    def sx_matrix(self, name: str) -> ca.SX:
        """The factored (nonlinear) matrix, e.g. A(x), as SX.

        Parameters
        ----------
        name : str
            ``"A"``, ``"B"``, ``"G"``, ``"C"``, ``"S"``, ``"H"`` or ``"O"``.

        Returns
        -------
        ca.SX
        """
        rows, cols = self._shape(name)
        out = ca.SX.zeros(rows, cols)
        for (r, c), poly in self.entries[name].items():
            out[r, c] = poly_to_sx(poly, self.table)
        return out

    def _shape(self, name: str) -> tuple[int, int]:
        return self.matrices[name][0].shape


def _apply(base, mat1, v1, mat2=None, v2=None):
    out = base + np.einsum("nij,nj->ni", mat1, v1) if mat1.shape[2] else base.copy()
    if mat2 is not None and mat2.shape[2]:
        out += np.einsum("nij,nj->ni", mat2, v2)
    return out


def default_sample_box(
    system: StochasticSystem, sample_box: Mapping[str, tuple[float, float]] | None = None
):
    """Box for sampling checks: the region on bounded states, ``nominal ± 10`` elsewhere.

    ``sample_box`` overrides the range of any state.

    Parameters
    ----------
    system : StochasticSystem
        The plant (1).
    sample_box : Mapping[str, tuple[float, float]], optional
        ``{state: (lo, hi)}`` overriding the range of those states.

    Returns
    -------
    tuple of ndarray
        The lower and upper corners (n,).
    """
    lo = system.nominal - 10.0
    hi = system.nominal + 10.0
    for name, (a, b) in system.region.bounds.items():
        j = system.state_index(name)
        lo[j], hi[j] = a, b
    for name, (a, b) in (sample_box or {}).items():
        j = system.state_index(name)
        lo[j], hi[j] = float(a), float(b)
    return lo, hi


# -- construction ---------------------------------------------------------------
def _expand_matrix(expr: ca.SX, table: AtomTable, what: str) -> dict[tuple[int, int], Poly]:
    out = {}
    for r in range(expr.shape[0]):
        for c in range(expr.shape[1]):
            poly = expand(expr[r, c], table, f"{what}[{r},{c}]")
            if poly:
                out[(r, c)] = poly
    return out


def _override_entries(system, name, matrix, table, field_expr, n_samples=2000):
    mat = ca.SX(matrix)
    n = system.n_states
    if mat.shape != (field_expr.numel(), n):
        raise FactorizationError(
            f"override for {name} has shape {mat.shape}, expected ({field_expr.numel()}, {n})"
        )
    if set(ca.symvar(mat)) - {system.x[j] for j in range(n)}:
        stray = [s.name() for s in ca.symvar(mat) if s.name() not in system.state_names]
        if stray:
            raise FactorizationError(f"override for {name} uses non-state symbols {stray}")
    lo, hi = default_sample_box(system)
    xs = np.random.default_rng(np.random.SeedSequence(1)).uniform(lo, hi, (n_samples, n))
    fn = ca.Function("chk", [system.x], [ca.mtimes(mat, system.x) - field_expr, field_expr])
    diff, ref = (np.asarray(v) for v in fn(xs.T))
    err = float(np.max(np.abs(diff)) / max(float(np.max(np.abs(ref))), 1e-300)) if ref.size else 0.0
    if not np.isfinite(err) or err > 1e-9:
        raise FactorizationError(
            f"override for {name} does not reproduce the model: max |{name}(x)x − field| / max |field| "
            f"= {err:.3g} at sampled points; it must satisfy {name}(x)x = field exactly"
        )
    return _expand_matrix(mat, table, f"override {name}")


def _move_premises(poly: Poly, premise: tuple[int, ...], table: AtomTable) -> Poly:
    out: Poly = {}
    for (mono, atoms), coef in poly.items():
        extra = [(table.state_atom(j), mono[j]) for j in premise if mono[j]]
        if extra:
            mono = tuple(0 if j in premise else m for j, m in enumerate(mono))
            merged = dict(atoms)
            for i, p in extra:
                merged[i] = merged.get(i, 0) + p
            atoms = tuple(sorted(merged.items()))
        key = (mono, atoms)
        out[key] = out.get(key, 0.0) + coef
    return out


def _resolve_prefer(system, prefer) -> dict[str, dict[int, int]]:
    out: dict[str, dict[int, int]] = {}
    for mat, rows in (prefer or {}).items():
        if mat not in _FACTORED:
            raise FuzzyModelError(
                f"prefer: '{mat}' is not a factored matrix; use one of {list(_FACTORED)}"
            )
        out[mat] = {}
        for row, col in rows.items():
            r = system.state_index(row) if isinstance(row, str) else int(row)
            out[mat][r] = system.state_index(col) if isinstance(col, str) else int(col)
    return out


def _factor_all(system, table, prefer, overrides, premise):
    entries: dict[str, dict] = {}
    choices: dict[str, list[FactorChoice]] = {}
    terms = system.mean_terms()  # f + λo(0), h − h(0), o − o(0) with a noise floor
    zero, corners = np.zeros(system.n_states), system.region_corners()
    for name, (term, label) in _FACTORED.items():
        expr = terms[term]
        if name in overrides:
            entries[name] = _override_entries(system, name, overrides[name], table, expr)
            choices[name] = []
            continue
        rows = [expand(expr[k], table, f"{label}[{k}]") for k in range(expr.numel())]
        sizes = [term_size(expr[k], system.x, zero, corners) for k in range(expr.numel())]
        entries[name], choices[name] = factor_rows(
            rows, table, system.nominal, label, prefer.get(name), premise, sizes
        )
    for name, term in _DIRECT.items():
        entries[name] = _expand_matrix(terms[term], table, term)
    return entries, choices


def _shapes(system) -> dict[str, tuple[int, int]]:
    n = system.n_states
    return {
        "A": (n, n),
        "B": (n, system.n_inputs),
        "G": (n, system.n_actuator_faults),
        "H": (n, n),
        "O": (n, n),
        "C": (system.n_outputs, n),
        "S": (system.n_outputs, system.n_sensor_faults),
    }


def _set_partitions(items: list) -> list[list[list]]:
    """All partitions of a short list into non-empty parts."""
    if not items:
        return [[]]
    first, rest = items[0], items[1:]
    out = []
    for part in _set_partitions(rest):
        out.append([[first], *part])
        for k in range(len(part)):
            out.append([*part[:k], [first, *part[k]], *part[k + 1 :]])
    return out


def _best_partition(
    table, coords: list[Coordinate], region, spread_limit: float
) -> list[PremiseGroup]:
    """Split coordinates of the same states into simplex groups: fewest rules with spread ≤ limit."""
    cache: dict[tuple, PremiseGroup] = {}

    def group(part):
        key = tuple(part)
        if key not in cache:
            cache[key] = simplex_group(table, list(part), region)
        return cache[key]

    parts_list = _set_partitions(sorted(coords)) if len(coords) <= 5 else [[[c] for c in coords]]
    best = None
    for parts in parts_list:
        groups = [group(sorted(p)) for p in parts]
        spread = max(g.spread() for g in groups)
        if spread > spread_limit:
            continue
        rules = int(np.prod([g.n_vertices for g in groups]))
        score = (rules, spread)
        if best is None or score < best[0]:
            best = (score, groups)
    if best is None:  # pragma: no cover - singletons are sector groups with spread 1
        return [group([c]) for c in coords]
    return best[1]


def _fewer_rules(table, entries, region, reduction: str, spread_limit: float):
    """``(reduction, (groups, locate))``; ``"auto"`` resolved to the reduction with fewer rules."""
    if reduction != "auto":
        return reduction, _sector_groups(table, entries, region, reduction, spread_limit)
    built = {r: _sector_groups(table, entries, region, r, spread_limit) for r in ("simplex", "box")}
    count = {r: math.prod(g.n_vertices for g in gl) for r, (gl, _loc) in built.items()}
    best = "simplex" if count["simplex"] <= count["box"] else "box"
    return best, built[best]


def _sector_groups(table, entries, region, reduction, spread_limit=1.5):
    used_terms = [
        atoms for ent in entries.values() for poly in ent.values() for (_m, atoms) in poly
    ]
    if reduction == "box":
        coords = sorted({((i, p),) for atoms in used_terms for i, p in atoms})
        groups = [sector_group(table, c, region) for c in coords]
        factor_of = lambda atoms: [((i, p),) for i, p in atoms]  # noqa: E731
        return groups, lambda atoms: _locate(groups, factor_of(atoms))
    # simplex: the coordinates that depend on the same states, split for spread ≤ limit
    dep_of = {i: table.atoms[i].depends for atoms in used_terms for i, _p in atoms}
    keys = sorted(set(dep_of.values()))
    per_group: dict[tuple[int, ...], set] = {k: set() for k in keys}
    for atoms in used_terms:
        for k in keys:
            part = tuple((i, p) for i, p in atoms if dep_of[i] == k)
            if part:
                per_group[k].add(part)
    groups = [
        g for k in keys for g in _best_partition(table, sorted(per_group[k]), region, spread_limit)
    ]

    def factors(atoms):
        out = []
        for k in keys:
            part = tuple((i, p) for i, p in atoms if dep_of[i] == k)
            if part:
                out.append(part)
        return out

    return groups, lambda atoms: _locate(groups, factors(atoms))


def _locate(groups: list[PremiseGroup], factors: list[Coordinate]):
    found = []
    for f in factors:
        for g_idx, g in enumerate(groups):
            if f in g.coordinates:
                found.append((g_idx, g.coordinates.index(f)))
                break
        else:  # pragma: no cover - every factor comes from the groups' own coordinates
            raise FuzzyModelError(f"internal error: atom product {f} belongs to no premise group")
    return found


def _rule_matrices(entries, shapes, rules, n, atom_factor):
    """Rule matrices: each term's atom product replaced by ``atom_factor(rule, atoms)``."""
    out = {}
    for name, ent in entries.items():
        mats = []
        for rule in rules:
            cells: dict[tuple[int, int], dict] = {}
            for cell, poly in ent.items():
                acc = cells.setdefault(cell, {})
                for (mono, atoms), coef in poly.items():
                    acc[mono] = acc.get(mono, 0.0) + coef * atom_factor(rule, atoms)
            mats.append(PolyMatrix.from_entries(cells, shapes[name], n))
        out[name] = mats
    return out


def _sector_factor(groups, locate):
    """Vertex value of a term's atom product: the product of its group coordinates."""

    def factor(rule, atoms):
        val = 1.0
        for g_idx, c_idx in locate(atoms):
            val *= groups[g_idx].vertices[rule.vertex[g_idx], c_idx]
        return val

    return factor


def _operating_point_factor(groups, table, n):
    """Atoms evaluated at the rule's operating point."""
    atom_fn = ca.Function("atoms", [table.x], [ca.vertcat(*[a.expr for a in table.atoms])])
    cache: dict[tuple[int, ...], np.ndarray] = {}

    def factor(rule, atoms):
        if rule.vertex not in cache:
            point = np.zeros(n)
            for g_idx, g in enumerate(groups):
                point[g.depends[0]] = g.vertices[rule.vertex[g_idx], 0]
            cache[rule.vertex] = np.asarray(atom_fn(point)).ravel()
        vals = cache[rule.vertex]
        val = 1.0
        for i, p in atoms:
            val *= vals[i] ** p
        return val

    return factor


#: The fuzzy model every entry point builds unless told otherwise: exact, fewest rules.
DEFAULT_MODE, DEFAULT_REDUCTION = "sector", "auto"
#: The sector reductions; "auto" takes the one with fewer rules (a tie keeps simplex).
REDUCTIONS = ("auto", "simplex", "box")


def _premise_atoms_only(system, table: AtomTable, entries: dict, premise: tuple) -> None:
    """Operating-point mode: every atom of the factored entries depends on premise states only."""
    for ent in entries.values():
        for poly in ent.values():
            for _m, atoms in poly:
                for i, _p in atoms:
                    stray = set(table.atoms[i].depends) - set(premise)
                    if stray:
                        raise FuzzyModelError(
                            f"operating-point mode: atom '{table.atoms[i].key}' depends on "
                            f"{[system.state_names[j] for j in stray]}, which are not premise "
                            "variables; add them to operating_points"
                        )


@checked(
    "toolbox.fuzzy_model",
    system="build the plant with toolbox.StochasticSystem or toolbox.load_system",
)
def polynomial_fuzzy_model(
    system: StochasticSystem,
    *,
    mode: str = DEFAULT_MODE,
    reduction: str = DEFAULT_REDUCTION,
    premise_states: Sequence[str] | None = None,
    operating_points: Mapping[str, Sequence[float]] | None = None,
    plateau: float = 0.0,
    prefer: Mapping[str, Mapping[str | int, str | int]] | None = None,
    overrides: Mapping[str, ca.SX] | None = None,
    simplex_spread_limit: float = 1.5,
) -> FuzzyModel:
    """Derive the polynomial fuzzy model (2)-(3) of a stochastic system.

    Parameters
    ----------
    system : StochasticSystem
        Plant (1).
    mode : {"sector", "operating-points"}
        Exact sector nonlinearity (default), or the paper's operating-point rules.
    reduction : {"auto", "simplex", "box"}
        Sector mode only: one enclosing simplex per group of atoms that depend
        on the same states (usually fewer rules, more extreme vertices), or
        the classical 2^p rules. ``"auto"`` (default) takes the one with fewer
        rules, simplex on a tie: where products of atoms of one state need
        their own simplex groups to keep the spread limit, simplex can give
        more (a cart-pole: 128 rules against the box's 32), and every rule
        multiplies the vertex LMIs of Steps I and II. The model records the
        reduction it used.
    premise_states : sequence of str, optional
        States whose polynomial occurrences in the matrices are moved into the
        premises (bounded by the region). Default: every state of the region.
        Give ``[]`` to keep them as polynomial variables.
    operating_points : mapping, optional
        Operating-point mode: ``{state: [points]}``; default the region's end points.
    plateau : float
        Half-width of the trapezoids' flat tops (operating-point mode).
    prefer : mapping, optional
        Factorisation hints ``{"A": {"Y": "theta"}}``: factor row Y of f(x) through θ.
    overrides : mapping, optional
        Factored matrices given outright, ``{"A": A_of_x}``; checked against the model.
    simplex_spread_limit : float
        Simplex reduction: atoms of the same states are split into as few simplex
        groups as possible (fewest rules) such that no vertex reaches further than
        this many times the atom's range (1 = the exact sector box).

    Returns
    -------
    FuzzyModel

    Raises
    ------
    FuzzyModelError, FactorizationError, UnboundedAtomError
        With the term, the atom or the option at fault named.
    """
    refuse_while_reimported("toolbox.fuzzy_model")
    if mode not in ("sector", "operating-points"):
        raise FuzzyModelError(f"mode must be 'sector' or 'operating-points', got {mode!r}")
    if reduction not in REDUCTIONS:
        raise FuzzyModelError(
            f"reduction must be one of {', '.join(REDUCTIONS)}, got {reduction!r}"
        )
    overrides = dict(overrides or {})
    bad = set(overrides) - set(_FACTORED)
    if bad:
        raise FuzzyModelError(f"overrides: unknown matrices {sorted(bad)}; use {list(_FACTORED)}")
    table = AtomTable(system.x, list(system.state_names))
    region = dict(system.region.bounds)
    if mode == "operating-points":
        ops = (
            dict(operating_points) if operating_points else {k: list(v) for k, v in region.items()}
        )
        premise = tuple(sorted(system.state_index(k) for k in ops))
    else:
        if operating_points:
            raise FuzzyModelError("operating_points are only used with mode='operating-points'")
        names = system.region.names if premise_states is None else tuple(premise_states)
        premise = tuple(sorted(system.state_index(k) for k in names))
    entries, choices = _factor_all(
        system, table, _resolve_prefer(system, prefer), overrides, premise
    )
    entries = {
        k: {cell: _move_premises(p, premise, table) for cell, p in ent.items()}
        for k, ent in entries.items()
    }
    shapes = _shapes(system)
    n = system.n_states
    if mode == "sector":
        reduction, (groups, locate) = _fewer_rules(table, entries, region, reduction,
                                                   simplex_spread_limit)  # fmt: skip
    else:
        _premise_atoms_only(system, table, entries, premise)
        groups = [
            operating_point_group(table, system.state_index(k), pts, plateau)
            for k, pts in sorted(ops.items(), key=lambda kv: system.state_index(kv[0]))
        ]
    vertex_sets = [range(g.n_vertices) for g in groups]
    rules = [Rule(i, tuple(v)) for i, v in enumerate(itertools.product(*vertex_sets))]
    if mode == "sector":
        factor = _sector_factor(groups, locate)
    else:
        factor = _operating_point_factor(groups, table, n)
    matrices = _rule_matrices(entries, shapes, rules, n, factor)
    return FuzzyModel(
        system=system,
        mode=mode,
        reduction=reduction if mode == "sector" else "none",
        table=table,
        groups=groups,
        rules=rules,
        matrices=matrices,
        entries=entries,
        choices=choices,
        premise_states=premise,
    )
