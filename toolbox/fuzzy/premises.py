"""Premise groups and their memberships: sector, simplex and operating-point rules.

A premise group is a set of *coordinates* ``z(x)`` (products of atoms) with a
vertex set ``V`` and memberships ``λ(x) ≥ 0, Σλ = 1`` such that, in sector
and simplex groups, ``z(x) = Σ_v λ_v(x) V_v`` exactly on the region:

* sector group (one coordinate, two vertices): the sector nonlinearity
  ``z = w₁ z_max + w₂ z_min`` with ``w₁ = (z − z_min)/(z_max − z_min)``;
* simplex group (q coordinates of the same states, q + 1 vertices): an
  enclosing simplex of the curve ``z(x)``, memberships its barycentric
  coordinates — q + 1 rules instead of 2^q;
* operating-point group (one premise state, its operating points):
  trapezoidal memberships, as in the paper's example. Not exact.

The rule memberships ``h_i`` of (3) are products over groups.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.errors import FuzzyModelError, UnboundedAtomError
from toolbox.fuzzy.atoms import AtomTable
from toolbox.model.interval import Interval, _int_power, _mul, grid_cells, interval_function

__all__ = [
    "Coordinate",
    "PremiseGroup",
    "bound_coordinate",
    "operating_point_group",
    "sector_group",
    "simplex_group",
    "trapezoid_weights",
]

#: sub-boxes per axis for rigorous bounds, by number of axes
_CELLS = {0: 1, 1: 4096, 2: 256, 3: 40, 4: 14}
#: sample points per axis for the confirming dense sampling, by number of axes
_SAMPLES = {0: 1, 1: 20001, 2: 401, 3: 61, 4: 21}


#: A coordinate is a product of atom powers, ((atom index, power), ...)
Coordinate = tuple[tuple[int, int], ...]


@dataclass
class CoordinateBound:
    """Rigorous (interval) and sampled range of a coordinate over the region."""

    lower: float
    upper: float
    sampled_lower: float
    sampled_upper: float


def _region_box(table: AtomTable, region: dict[str, tuple[float, float]], deps, what: str):
    lo = np.zeros(len(table.names))
    hi = np.zeros(len(table.names))
    for j in deps:
        name = table.names[j]
        if name not in region:
            raise UnboundedAtomError(
                f"{what} depends on the state '{name}', which has no bounds in the modelling "
                f"region {sorted(region)}; add '{name}': (lower, upper) to the region, or make it "
                "enter polynomially"
            )
        lo[j], hi[j] = region[name]
    return lo, hi


def _divided_enclosure(table: AtomTable, atom, lo: np.ndarray, hi: np.ndarray) -> Interval:
    """Enclose ``q(x) = φ(x_j)/x_j`` on boxes by monotonicity reasoning.

    ``q'(x) = ∫₀¹ s φ''(s x) ds ∈ ½ φ''(hull(0, box))``; where that enclosure has
    one sign, q is monotone on the box and its range is spanned by the values
    at the two ends. Elsewhere the mean value theorem gives
    ``q(x) = φ'(ξ) ∈ φ'(hull(0, box))``.
    """
    base = table.atoms[atom.base]
    xj = table.x[atom.divisor]
    j = atom.divisor
    hlo, hhi = lo.copy(), hi.copy()
    hlo[:, j] = np.minimum(lo[:, j], 0.0)
    hhi[:, j] = np.maximum(hi[:, j], 0.0)
    d1 = ca.jacobian(base.expr, xj)
    slope = interval_function(ca.Function("d2", [table.x], [0.5 * ca.jacobian(d1, xj)]), hlo, hhi)
    mvt = interval_function(ca.Function("d1", [table.x], [d1]), hlo, hhi)
    q = ca.Function("q", [table.x], [atom.expr])
    a = np.asarray(q(lo.T)).ravel()
    b = np.asarray(q(hi.T)).ravel()
    pad = 4 * np.finfo(float).eps * np.maximum(np.abs(a), np.abs(b))  # point values are rounded
    # ±1e-300 absorbs the one-ulp widening of an exact zero of φ'' at x_j = 0
    mono = (slope.lo[:, 0] >= -1e-300) | (slope.hi[:, 0] <= 1e-300)
    out_lo = np.where(mono, np.minimum(a, b) - pad, mvt.lo[:, 0])
    out_hi = np.where(mono, np.maximum(a, b) + pad, mvt.hi[:, 0])
    return Interval(out_lo, out_hi)


def atom_enclosure(table: AtomTable, idx: int, lo: np.ndarray, hi: np.ndarray) -> Interval:
    """Rigorous enclosure of one atom on each box (rows of ``lo``, ``hi``).

    Divided atoms ``φ(x_j)/x_j`` use :func:`_divided_enclosure`; all others
    interval arithmetic over their expression graph.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    idx : int
        The atom's index.
    lo : ndarray
        (M, n) lower corners of the boxes.
    hi : ndarray
        (M, n) upper corners of the boxes.

    Returns
    -------
    Interval
        One interval per box.
    """
    atom = table.atoms[idx]
    if atom.kind == "divided":
        return _divided_enclosure(table, atom, lo, hi)
    iv = interval_function(ca.Function("a", [table.x], [atom.expr]), lo, hi)
    return Interval(iv.lo[:, 0], iv.hi[:, 0])


def coordinate_enclosure(
    table: AtomTable, coord: Coordinate, lo: np.ndarray, hi: np.ndarray
) -> Interval:
    """Enclosure of a coordinate ``Π a_k^{p_k}`` on each box, from its atoms' enclosures.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coord : Coordinate
        A premise coordinate: ((atom index, power), ...).
    lo : ndarray
        (M, n) lower corners of the boxes.
    hi : ndarray
        (M, n) upper corners of the boxes.

    Returns
    -------
    Interval
        One interval per box.
    """
    out = Interval(np.ones(lo.shape[0]))
    for idx, p in coord:
        out = _mul(out, _int_power(atom_enclosure(table, idx, lo, hi), p)).widen()
    return out


def coordinate_sx(table: AtomTable, coord: Coordinate) -> ca.SX:
    """A coordinate as an SX expression.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coord : Coordinate
        A premise coordinate: ((atom index, power), ...).

    Returns
    -------
    ca.SX
    """
    out = ca.SX(1)
    for idx, p in coord:
        out = out * table.atoms[idx].expr ** p
    return out


def coordinate_key(table: AtomTable, coord: Coordinate) -> str:
    """Readable text of a coordinate, e.g. ``Vx·(sin(theta))/theta``.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coord : Coordinate
        A premise coordinate: ((atom index, power), ...).

    Returns
    -------
    str
    """
    parts = [table.atoms[i].key + (f"^{p}" if p != 1 else "") for i, p in coord]
    return "·".join(parts) if parts else "1"


def coordinate_depends(table: AtomTable, coord: Coordinate) -> tuple[int, ...]:
    """States a coordinate depends on.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coord : Coordinate
        A premise coordinate: ((atom index, power), ...).

    Returns
    -------
    tuple[int, ...]
        Sorted state indices.
    """
    return tuple(sorted({j for i, _p in coord for j in table.atoms[i].depends}))


def dense_samples(table: AtomTable, region, deps) -> np.ndarray:
    """A dense grid (with the corners) over the region's box on the states ``deps``.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    region : Region
        The modelling region.
    deps
        The state indices the grid spans.

    Returns
    -------
    ndarray
        (M, n) states.
    """
    lo, hi = _region_box(table, region, deps, "sampling")
    k = _SAMPLES.get(len(deps), 11)
    axes = [np.linspace(lo[j], hi[j], k) for j in deps]
    pts = np.zeros((k ** len(deps), len(table.names)))
    if deps:
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(deps))
        pts[:, list(deps)] = mesh
    return pts


def _evaluate(expr: ca.SX, x: ca.SX, pts: np.ndarray) -> np.ndarray:
    fn = ca.Function("v", [x], [expr])
    return np.asarray(fn(pts.T)).reshape(-1, pts.shape[0]).T


def bound_coordinate(table: AtomTable, coord: Coordinate, region, what: str) -> CoordinateBound:
    """Bound a coordinate over the region rigorously, then confirm by dense sampling.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coord : Coordinate
        A premise coordinate: ((atom index, power), ...).
    region : Region
        The modelling region.
    what : str
        What the coordinate is, for the message.

    Returns
    -------
    CoordinateBound
        The rigorous bounds and the sampled range.

    Raises
    ------
    UnboundedAtomError
        When the coordinate is unbounded (e.g. ``1/Vx`` with 0 in the Vx range)
        or depends on a state the region does not bound.
    """
    deps = coordinate_depends(table, coord)
    lo, hi = _region_box(table, region, deps, what)
    clo, chi = grid_cells(lo, hi, list(deps), _CELLS.get(len(deps), 8))
    with np.errstate(all="ignore"):
        iv = coordinate_enclosure(table, coord, clo, chi)
    lower, upper = float(np.min(iv.lo)), float(np.max(iv.hi))
    if (
        not (np.isfinite(lower) and np.isfinite(upper))
        or np.isnan(iv.lo).any()
        or np.isnan(iv.hi).any()
    ):
        ranges = ", ".join(f"{table.names[j]} ∈ [{lo[j]:g}, {hi[j]:g}]" for j in deps)
        raise UnboundedAtomError(
            f"{what} is unbounded on the modelling region ({ranges}): its interval enclosure "
            f"is [{lower}, {upper}]. A denominator vanishes or a function leaves its domain "
            "there; shrink the region so that it excludes the singularity"
        )
    pts = dense_samples(table, region, deps)
    with np.errstate(all="ignore"):
        vals = _evaluate(coordinate_sx(table, coord), table.x, pts)[:, 0]
    if not np.all(np.isfinite(vals)):
        raise UnboundedAtomError(f"{what} is not finite at some sampled points of the region")
    smin, smax = float(vals.min()), float(vals.max())
    tol = 1e-12 * max(1.0, abs(smin), abs(smax))
    if smin < lower - tol or smax > upper + tol:
        raise FuzzyModelError(
            f"internal check failed: samples of {what} range over [{smin}, {smax}], outside its "
            f"interval enclosure [{lower}, {upper}]; please report this model"
        )
    return CoordinateBound(lower, upper, smin, smax)


@dataclass
class PremiseGroup:
    """Coordinates of some atoms, a vertex set and barycentric memberships.

    Attributes
    ----------
    kind : str
        ``"sector"``, ``"simplex"`` or ``"operating-points"``.
    coordinates : list of Coordinate
        For sector/simplex groups; empty for operating-point groups.
    labels : list of str
        Readable coordinate names (the premise state's name for operating points).
    depends : tuple of int
        States the group's memberships depend on (its premise variables).
    vertices : ndarray, shape (m, q)
        Coordinate values at the vertices (operating points: state values).
    barycentric : ndarray, shape (m, q + 1) or None
        ``λ = T @ [z; 1]`` for sector/simplex groups.
    bounds : list of CoordinateBound
        Interval and sampled range of each coordinate.
    plateau : float
        Half-width of the flat top of trapezoids (operating-point groups).
    """

    kind: str
    coordinates: list[Coordinate]
    labels: list[str]
    depends: tuple[int, ...]
    vertices: np.ndarray
    barycentric: np.ndarray | None
    bounds: list[CoordinateBound]
    plateau: float = 0.0

    @property
    def n_vertices(self) -> int:
        """Number of vertices m (the rules this group contributes as a factor)."""
        return int(self.vertices.shape[0])

    def weights_sx(self, coord_values: list[ca.SX], premise: ca.SX | None = None) -> list[ca.SX]:
        """Memberships of the vertices as SX, from coordinate values (or the premise state).

        Parameters
        ----------
        coord_values : list[ca.SX]
            The group's coordinates as SX.
        premise : ca.SX, optional
            The premise state, for an operating-point group.

        Returns
        -------
        list[ca.SX]
            One weight per vertex.
        """
        if self.kind == "operating-points":
            return trapezoid_weights(premise, self.vertices[:, 0], self.plateau)
        z1 = ca.vertcat(*coord_values, ca.SX(1))
        lam = ca.mtimes(ca.SX(ca.DM(self.barycentric)), z1)
        return [lam[v] for v in range(self.n_vertices)]

    def spread(self) -> float:
        """Largest ratio of the vertex range to the coordinate range (1 for a sector group).

        The price of fewer rules: vertices further out are more extreme plant models.

        Returns
        -------
        float
        """
        if self.kind == "operating-points" or not self.bounds:
            return 1.0
        ratios = []
        for i, b in enumerate(self.bounds):
            width = b.upper - b.lower
            vr = float(self.vertices[:, i].max() - self.vertices[:, i].min())
            ratios.append(vr / width if width > 0 else 1.0)
        return max(ratios)


def sector_group(table: AtomTable, coord: Coordinate, region) -> PremiseGroup:
    """Two-vertex sector group of one coordinate: ``z = w z_max + (1 − w) z_min``.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coord : Coordinate
        A premise coordinate: ((atom index, power), ...).
    region : Region
        The modelling region.

    Returns
    -------
    PremiseGroup
        The group of two vertices.
    """
    label = coordinate_key(table, coord)
    b = bound_coordinate(table, coord, region, f"atom '{label}'")
    width = b.upper - b.lower
    if width <= 0.0:
        return PremiseGroup(
            "sector",
            [coord],
            [label],
            coordinate_depends(table, coord),
            np.array([[b.lower]]),
            np.array([[0.0, 1.0]]),
            [b],
        )
    vertices = np.array([[b.lower], [b.upper]])
    # λ_min = (z_max − z)/(z_max − z_min), λ_max = (z − z_min)/(z_max − z_min)
    bary = np.array([[-1.0 / width, b.upper / width], [1.0 / width, -b.lower / width]])
    return PremiseGroup(
        "sector", [coord], [label], coordinate_depends(table, coord), vertices, bary, [b]
    )


def _max_log_volume(zeta: np.ndarray) -> np.ndarray | None:
    """argmax Σ log a_i  s.t.  ζ a ≤ 1, a > 0 (a tiny smooth concave problem, solved by SLSQP)."""
    from scipy.optimize import minimize

    q = zeta.shape[1]
    if np.any(zeta.max(axis=0) <= 0):
        return None  # a facet could move off to infinity: no bounded simplex at this corner
    a0 = np.full(q, 1.0 / (q * float(zeta.sum(axis=1).max())))
    res = minimize(
        lambda a: -np.sum(np.log(a)),
        a0,
        jac=lambda a: -1.0 / a,
        method="SLSQP",
        bounds=[(1e-12, None)] * q,
        constraints=[{"type": "ineq", "fun": lambda a: 1.0 - zeta @ a, "jac": lambda a: -zeta}],
        options={"maxiter": 500, "ftol": 1e-12},
    )
    a = np.asarray(res.x, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        return None
    a = _round_down(a, _SIGNIFICANT_DIGITS)
    return a / max(1.0, float(np.max(zeta @ a)))  # feasible even if SLSQP stopped early


#: Digits kept of the simplex normal: SLSQP's last bits amplify 1-ulp differences of its
#: inputs (other CPUs, libm), which would make the memberships and the C differ by machine.
_SIGNIFICANT_DIGITS = 9


def _round_down(a: np.ndarray, digits: int) -> np.ndarray:
    """``a > 0`` truncated to ``digits`` significant digits (never up: ζa ≤ 1 stays true)."""
    scale = 10.0 ** (digits - 1 - np.floor(np.log10(a)))
    return np.floor(a * scale) / scale


def simplex_group(table: AtomTable, coords: list[Coordinate], region) -> PremiseGroup:
    """Enclose the curve ``z(x)`` of q coordinates in a simplex (q + 1 vertices).

    The simplex has q facets on the faces of the coordinates' bounding box that
    meet at one corner, and one slanted facet ``Σ a_i ζ_i ≤ 1`` whose normal
    maximises ``Σ log a_i`` (the smallest simplex of that shape) over dense
    samples of the curve. Containment is then made rigorous: the functional
    is bounded by interval arithmetic over the region and ``a`` shrunk if needed.
    Every corner of the box is tried; the one whose vertices reach least far
    beyond the box wins (then the smallest).

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    coords : list[Coordinate]
        The q coordinates.
    region : Region
        The modelling region.

    Returns
    -------
    PremiseGroup
        The group of q + 1 vertices.
    """
    if len(coords) == 1:
        return sector_group(table, coords[0], region)
    labels = [coordinate_key(table, c) for c in coords]
    bounds = [
        bound_coordinate(table, c, region, f"atom '{lab}'")
        for c, lab in zip(coords, labels, strict=True)
    ]
    L = np.array([b.lower for b in bounds])
    U = np.array([b.upper for b in bounds])
    if np.any(U - L <= 0):
        raise FuzzyModelError(
            f"simplex reduction needs non-constant coordinates; {labels} has a constant one"
        )
    deps = tuple(sorted({j for c in coords for j in coordinate_depends(table, c)}))
    pts = dense_samples(table, region, deps)
    z = np.column_stack([_evaluate(coordinate_sx(table, c), table.x, pts)[:, 0] for c in coords])
    lo, hi = _region_box(table, region, deps, "simplex group")
    clo, chi = grid_cells(lo, hi, list(deps), _CELLS.get(len(deps), 8))
    with np.errstate(all="ignore"):
        encl = [coordinate_enclosure(table, c, clo, chi) for c in coords]
    best = None
    for signs in itertools.product((1.0, -1.0), repeat=len(coords)):
        s = np.array(signs)
        corner = np.where(s > 0, L, U)
        zeta = s * (z - corner) / (U - L)
        # a few hundred evenly spread samples shape the simplex (denser ones only make the
        # conic solve ill-conditioned); containment is made rigorous below
        step = max(1, zeta.shape[0] // 400)
        a = _max_log_volume(np.maximum(zeta[::step], 0.0))
        if a is None:
            continue
        # rigorous upper bound of Σ a_i ζ_i over the region, cell by cell
        upper = np.zeros(clo.shape[0])
        for i, iv in enumerate(encl):
            zl = s[i] * (iv.lo - corner[i]) / (U[i] - L[i])
            zh = s[i] * (iv.hi - corner[i]) / (U[i] - L[i])
            upper += a[i] * np.maximum(zl, zh)
        m = float(np.max(upper)) * (1 + 1e-12)
        if m > 1.0:
            a = a / m
        # vertices reach 1/a_i box widths from the corner: prefer the least extreme simplex
        # (its vertex models are closest to the true plant), then the smallest one
        score = (round(float(np.max(1.0 / a)), 9), -float(np.sum(np.log(a))))
        if best is None or score < best[0]:
            best = (score, s, corner, a)
    if best is None:
        raise FuzzyModelError(f"could not build an enclosing simplex for {labels}")
    _, s, corner, a = best
    q = len(coords)
    vertices = np.tile(corner, (q + 1, 1))
    for i in range(q):
        vertices[i + 1, i] = corner[i] + s[i] * (U[i] - L[i]) / a[i]
    # λ_i = a_i ζ_i (i ≥ 1), λ_0 = 1 − Σ λ_i, with ζ_i = s_i (z_i − corner_i)/(U_i − L_i)
    g = a * s / (U - L)
    bary = np.zeros((q + 1, q + 1))
    bary[1:, :q] = np.diag(g)
    bary[1:, q] = -g * corner
    bary[0, :q] = -g
    bary[0, q] = 1.0 + float(np.sum(g * corner))
    return PremiseGroup("simplex", list(coords), labels, deps, vertices, bary, bounds)


def trapezoid_weights(t: ca.SX, points: np.ndarray, plateau: float = 0.0) -> list[ca.SX]:
    """Trapezoidal memberships of sorted operating points, as SX.

    Membership k is 1 on ``[p_k − w, p_k + w]`` and falls linearly to 0 at the
    neighbouring plateaus; the outer ones stay 1 beyond the end points, so
    they sum to 1 everywhere.

    Parameters
    ----------
    t : ca.SX
        The premise variable.
    points : ndarray
        The sorted operating points.
    plateau : float, optional
        Half-width w of each plateau.

    Returns
    -------
    list[ca.SX]
        One membership per point.
    """
    p = np.asarray(points, dtype=float)
    w = float(plateau)
    out = []
    for k in range(p.size):
        terms = [ca.SX(1.0)]
        if k > 0:
            terms.append((t - (p[k - 1] + w)) / ((p[k] - w) - (p[k - 1] + w)))
        if k < p.size - 1:
            terms.append(((p[k + 1] - w) - t) / ((p[k + 1] - w) - (p[k] + w)))
        val = terms[0]
        for term in terms[1:]:
            val = ca.fmin(val, term)
        out.append(ca.fmax(ca.SX(0.0), val))
    return out


def operating_point_group(
    table: AtomTable, state: int, points, plateau: float = 0.0
) -> PremiseGroup:
    """Operating-point premise on one state, with trapezoidal memberships.

    Parameters
    ----------
    table : AtomTable
        The atoms of the fuzzy model.
    state : int
        The premise state's index.
    points : array_like
        The operating points.
    plateau : float, optional
        Half-width of each plateau.

    Returns
    -------
    PremiseGroup
        The group, one vertex per point.
    """
    pts = np.sort(np.asarray(points, dtype=float).ravel())
    if pts.size < 2 or np.any(np.diff(pts) <= 0):
        raise FuzzyModelError(
            f"operating points of '{table.names[state]}' must be at least two distinct values, got {points}"
        )
    if plateau < 0 or 2 * plateau >= float(np.min(np.diff(pts))):
        raise FuzzyModelError(
            f"trapezoid plateau {plateau} must be ≥ 0 and less than half the smallest spacing of {pts}"
        )
    return PremiseGroup(
        "operating-points", [], [table.names[state]], (state,), pts[:, None], None, [], plateau
    )
