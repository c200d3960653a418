"""The membership mismatch of (19): plant at x, observer and controller at x̂.

The loop that runs schedules the observer and the controller on the estimate
x̂, while the plant follows x. In the error rows of (19) the terms in
``Ā_i(x) − Ā_j(x̂)`` then do not cancel. Their drift part is exactly
``f(x) − f(x̂)``, the difference of the model's own vector field, and by the
mean value theorem along the segment from x̂ to x (the region × scheduling box
is convex),

    f(x) − f(x̂) = J̄ e_x,   J̄ = ∫₀¹ ∂f/∂x (x̂ + s(x − x̂)) ds,

with J̄ inside the interval box of the Jacobian over the region × scheduling
box. The same holds for the output c(x). The box is enclosed rigorously by
interval arithmetic (:mod:`toolbox.model.interval`), as the Lipschitz constants
are. Each entry whose interval has width is one scalar uncertainty
``w = δ r e_j`` with ``|δ| ≤ 1`` entering error row i, imposed in Γ by the
S-procedure with a multiplier τ ≥ 0 (:func:`toolbox.synthesis.conditions.dissipation_matrix`).

The input, fault and sensor-fault matrices enter the observer multiplied by u
and by the fault estimates, not by e: their mismatch ``(B̄(x) − B̄(x̂))u`` is an
input ``w = δ r u_k`` to error row i, with r the full range of the entry over
the vertices (x and x̂ are independent), imposed the same way
(:func:`input_channels`). The nominal error dynamics are the plant vertex's.

Where the model declares the range of every input whose column of g(x)
varies (``StochasticSystem(input_bounds=...)``), the input mismatch is
bounded far more tightly by the same mean value theorem applied to
``F(x, u) = f(x) + g(x)u`` at the observer's input u,

    F(x, u) − F(x̂, u) = J̄_u e_x,   J̄_u = ∫₀¹ ∂F/∂x (x̂ + s(x − x̂), u) ds,

with J̄_u inside the interval box of ``∂F/∂x`` over the region × scheduling
box × input range: the B channels then vanish (the range times ``|u|`` becomes
the slope of g times ``|u|`` times ``|e_x|``), and the certificate holds while the
command stays in its range, which the set of validity keeps
(:mod:`toolbox.synthesis.validity`). Under matched compensation the command
is the feedback part ``u + Πf̂_a``, and ``G = BΠ`` is covered with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.model.interval import grid_cells, interval_function

__all__ = [
    "JacobianBox",
    "bounded_inputs",
    "input_channels",
    "jacobian_box",
    "jacobian_states",
    "mean_jacobians",
    "varying_inputs",
]

_CELLS = {0: 1, 1: 512, 2: 64, 3: 16, 4: 8, 5: 5}
_NODES, _PANELS = 8, 8  # composite Gauss–Legendre of the mean value integral
_KINK_SHRINK = 1e-9  # relative: cells of a piecewise membership kept off its kinks
_KINK_PAD = 1e-6  # relative widening that covers the strips the open cells leave out


@dataclass(frozen=True)
class JacobianBox:
    """Interval box of the Jacobians of the drift f(x) and the output c(x).

    Attributes
    ----------
    J0, Jc0 : ndarray (n, n), (p, n)
        Centres of the boxes of ``∂f/∂x`` and ``∂c/∂x``.
    R, Rc : ndarray (n, n), (p, n)
        Radii (half widths); zero where the entry is constant.
    source : str
        ``"plant"`` (an exact sector model: f and c of the plant) or
        ``"fuzzy"`` (the fuzzy model's own blended field, which the observer runs).
    bounds : dict
        The box of states the enclosure used.
    inputs : dict
        The input ranges whose ``g(x)u`` the box includes (``∂F/∂x`` with
        ``F = f + g u``, module docstring); empty: the box of f alone, and the
        input mismatch goes through :func:`input_channels`.
    input_columns : tuple of int
        Their indices in u.
    """

    J0: np.ndarray
    Jc0: np.ndarray
    R: np.ndarray
    Rc: np.ndarray
    source: str
    bounds: dict
    inputs: dict = field(default_factory=dict)
    input_columns: tuple[int, ...] = ()

    @property
    def channels(self) -> list[tuple[str, int, int, float]]:
        """The scalar uncertainties ``(kind, row, column, radius)``, kind ``"f"`` or ``"c"``."""
        out = [
            ("f", int(i), int(j), float(self.R[i, j]))
            for i, j in zip(*np.nonzero(self.R), strict=True)
        ]
        out += [
            ("c", int(i), int(j), float(self.Rc[i, j]))
            for i, j in zip(*np.nonzero(self.Rc), strict=True)
        ]
        return out  # fmt: skip

    def to_dict(self) -> dict:
        """JSON-ready summary (the radii, the channels and the box).

        Returns
        -------
        dict
        """
        return {
            "source": self.source,
            "channels": [
                {"term": k, "row": i, "column": j, "radius": r} for k, i, j, r in self.channels
            ],
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "inputs": {k: list(v) for k, v in self.inputs.items()},
        }


def _fields_sx(fm: FuzzyModel, inputs: tuple[int, ...] = ()) -> tuple[ca.SX, ca.SX, str]:
    """The drift and the output the mean value theorem is applied to, as SX of x; with
    ``inputs`` (indices) the drift is ``F = f + Σ_k g_k u_k`` over those inputs, of x and u."""
    sysm = fm.system
    x, u = sysm.x, sysm.u
    if fm.mode == "sector":  # exact in the region: the plant's own f and c
        F = sysm.f + sum((sysm.g[:, k] * u[k] for k in inputs), ca.SX.zeros(sysm.n_states))
        return F, sysm.c, "plant"
    A = fm.blend_sx(x, [M.to_sx(x) for M in fm.matrices["A"]])
    C = fm.blend_sx(x, [M.to_sx(x) for M in fm.matrices["C"]])
    F = A @ x
    if inputs:
        B = fm.blend_sx(x, [M.to_sx(x) for M in fm.matrices["B"]])
        F = F + sum((B[:, k] * u[k] for k in inputs), ca.SX.zeros(sysm.n_states))
    return F, C @ x, "fuzzy"


def varying_inputs(fm: FuzzyModel) -> tuple[int, ...]:
    """Indices of the inputs whose column of the input matrix depends on the state.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.

    Returns
    -------
    tuple[int, ...]
    """
    sysm = fm.system
    x = sysm.x
    B = sysm.g if fm.mode == "sector" else fm.blend_sx(x, [M.to_sx(x) for M in fm.matrices["B"]])
    return tuple(k for k in range(sysm.n_inputs) if ca.depends_on(B[:, k], x))


def bounded_inputs(fm: FuzzyModel) -> dict[str, tuple[float, float]]:
    """The declared ranges that cover the input mismatch: every varying input's, or none.

    Returns ``{}`` when no input varies, or when one that varies has no range
    (the input channels of :func:`input_channels` then cover all of them).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.

    Returns
    -------
    dict[str, tuple[float, float]]
    """
    sysm = fm.system
    names = [sysm.input_names[k] for k in varying_inputs(fm)]
    if not names or any(nm not in sysm.input_bounds for nm in names):
        return {}
    return {nm: sysm.input_bounds[nm] for nm in names}


def jacobian_states(fm: FuzzyModel) -> tuple[str, ...]:
    """The states the Jacobians of f (or F = f + gu, :func:`bounded_inputs`) and c depend
    on: the mismatch needs a bound on each.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.

    Returns
    -------
    tuple[str, ...]
        Their names.
    """
    f, c, _source = _fields_sx(fm, _input_indices(fm))
    x = fm.system.x
    jac = ca.vertcat(ca.vec(ca.jacobian(f, x)), ca.vec(ca.jacobian(c, x)))
    return tuple(fm.system.state_names[k] for k in range(x.numel()) if ca.depends_on(jac, x[k]))


def jacobian_box(fm: FuzzyModel, box: dict[str, tuple[float, float]]) -> JacobianBox:
    """Enclose ``∂f/∂x`` and ``∂c/∂x`` over the region × scheduling box.

    Parameters
    ----------
    fm : FuzzyModel
    box : dict
        The scheduling box (:func:`toolbox.augmented.vertices.scheduling_box`);
        the region bounds the other states.

    Returns
    -------
    JacobianBox

    Raises
    ------
    SynthesisError
        When a Jacobian entry depends on a state that neither bounds, or is
        unbounded on the box (a pole): the mismatch has no bound there.
    """
    sysm = fm.system
    inputs = _input_indices(fm)
    f, c, source = _fields_sx(fm, inputs)
    x = sysm.x
    n = sysm.n_states
    jac = ca.vertcat(ca.vec(ca.jacobian(f, x)), ca.vec(ca.jacobian(c, x)))
    bounds = {**dict(sysm.region.bounds), **box}
    deps = [k for k in range(n) if ca.depends_on(jac, x[k])]
    missing = [sysm.state_names[k] for k in deps if sysm.state_names[k] not in bounds]
    if missing:
        example = ", ".join(f"{v} = [lo, hi]" for v in missing)
        raise SynthesisError(
            f"the Jacobian of the model depends on {missing}, which neither the region nor the "
            "scheduling box bounds, so the mismatch f(x) − f(x̂) between plant and observer has "
            f"no bound. Give the range in the design file, [design.scheduling_bounds] {example}, "
            "or add the state to the model's region"
        )
    lo, hi = np.zeros(n), np.zeros(n)
    for k in deps:
        lo[k], hi[k] = bounds[sysm.state_names[k]]
    u_in = sysm.u[list(inputs)] if inputs else ca.SX(0, 1)
    fn = ca.Function("jacobians", [ca.vertcat(x, u_in)], [ca.densify(jac)])
    clo, chi = grid_cells(lo, hi, deps, _CELLS.get(len(deps), 4))
    if source == "fuzzy":
        clo, chi = _open_cells(clo, chi)
    # u enters affinely, once per term: splitting its range would not tighten the
    # enclosure, so the cells split the states only
    ranges = np.array([sysm.input_bounds[sysm.input_names[k]] for k in inputs]).reshape(-1, 2)
    clo = np.hstack([clo, np.repeat(ranges[None, :, 0], clo.shape[0], axis=0)])
    chi = np.hstack([chi, np.repeat(ranges[None, :, 1], chi.shape[0], axis=0)])
    with np.errstate(all="ignore"):
        iv = interval_function(fn, clo, chi)
    jlo, jhi = iv.lo.min(axis=0).ravel(), iv.hi.max(axis=0).ravel()
    if not (np.all(np.isfinite(jlo)) and np.all(np.isfinite(jhi))):
        raise SynthesisError(
            "the Jacobian of the model is unbounded on the region × scheduling box (a pole or a "
            f"singular function inside {bounds}); shrink the region"
        )
    p = c.shape[0]
    centre, radius = 0.5 * (jlo + jhi), 0.5 * (jhi - jlo)
    radius[radius <= 1e-12 * np.maximum(1.0, np.abs(centre))] = 0.0
    if source == "fuzzy":  # cover the Jacobian on the strips the open cells leave out
        radius[radius > 0] += _KINK_PAD * np.maximum(1.0, np.abs(centre) + radius)[radius > 0]
    split = n * n

    def unvec(v, rows):
        return v.reshape(n, rows).T  # CasADi vec is column-major

    return JacobianBox(
        J0=unvec(centre[:split], n), Jc0=unvec(centre[split:], p),
        R=unvec(radius[:split], n), Rc=unvec(radius[split:], p),
        source=source, bounds={sysm.state_names[k]: (float(lo[k]), float(hi[k])) for k in deps},
        inputs={sysm.input_names[k]: tuple(float(b) for b in sysm.input_bounds[sysm.input_names[k]])
                for k in inputs},
        input_columns=tuple(inputs),
    )  # fmt: skip


def _input_indices(fm: FuzzyModel) -> tuple[int, ...]:
    """Indices of the inputs :func:`bounded_inputs` covers."""
    return tuple(fm.system.input_names.index(nm) for nm in bounded_inputs(fm))


def input_channels(rules, n: int, matched: bool,
                   covered: tuple[int, ...] = ()) -> list[tuple[str, int, int, float]]:  # fmt: skip
    """Channels of the input and fault matrices that vary over the vertices.

    ``("B", i, k, r)``: ``(B̄(x) − B̄(x̂))_{ik}`` times the observer's input
    ``u_k`` (under matched compensation its feedback part ``u + Π f̂_a``: the
    compensation enters through ``G = BΠ``); ``("G", i, j, r)``: a fault column
    of ``Ā`` times the estimate x̂_j of fault state j; ``("S", i, j, r)``: a
    sensor-fault column of ``C̄``, through −L. r is the entry's full range over
    the vertices, the largest difference between two points. The inputs in
    ``covered`` (:attr:`JacobianBox.inputs`) have no B channel: their mismatch
    is in the Jacobian box of ``f + gu``.

    Parameters
    ----------
    rules : AugmentedRules
        The augmented vertex models (8).
    n : int
        Plant states.
    matched : bool
        Matched compensation.
    covered : tuple[int, ...], optional
        Inputs whose mismatch the Jacobian box covers already (declared ranges).

    Returns
    -------
    list[tuple[str, int, int, float]]
        ``(matrix, row, column, radius)`` each.

    Raises
    ------
    SynthesisError
        Under matched compensation, when the sensor-fault matrix varies: the
        fault states are then not exogenous to the error dynamics.
    """
    out = []
    B_range = np.ptp(rules.B[:, :, :n, :], axis=(0, 1))
    B_range[:, list(covered)] = 0.0
    out += [
        ("B", int(i), int(k), float(B_range[i, k]))
        for i, k in zip(*np.nonzero(B_range > 0), strict=True)
    ]
    G_range = np.ptp(rules.A[:, :, :n, n:], axis=(0, 1))
    S_range = np.ptp(rules.C[:, :, :, n:], axis=(0, 1))
    if matched:
        if np.any(S_range > 0):
            raise SynthesisError(
                "matched compensation with plant and observer at different points needs a "
                "sensor-fault matrix S that does not depend on the state; use treatment = 'leaky' "
                "or memberships = 'shared'"
            )
        return out  # G = BΠ: its mismatch is the B channel's, on u + Πf̂_a
    out += [
        ("G", int(i), int(n + j), float(G_range[i, j]))
        for i, j in zip(*np.nonzero(G_range > 0), strict=True)
    ]
    out += [
        ("S", int(i), int(n + j), float(S_range[i, j]))
        for i, j in zip(*np.nonzero(S_range > 0), strict=True)
    ]
    return out  # fmt: skip


def _open_cells(clo: np.ndarray, chi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells shrunk by a relative 1e-9 of their width: off the cell boundaries.

    The memberships of an operating-points model are piecewise linear, with
    kinks at the cell boundaries of the region (its operating points). There
    the derivative of CasADi's ``fmin``/``fmax`` is ``(a ≤ b)/((a ≤ b) + (b ≤ a))``,
    which interval arithmetic cannot bound; off the kinks each branch is
    smooth. The mean value integral does not see a set of measure zero, and
    the branch Jacobians are continuous up to the kinks, so the hull over the
    open cells, widened by :data:`_KINK_PAD`, encloses the mean Jacobian.
    """
    gap = _KINK_SHRINK * (chi - clo)
    return clo + gap, chi - gap


def mean_jacobians(fm: FuzzyModel, xs: np.ndarray, xhs: np.ndarray,
                   us: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``J̄`` of f and of c along the segments from ``xhs`` to ``xs`` (rows), by quadrature.

    With ``us`` (input name → one value per row), ``J̄_u`` of
    ``F = f + Σ_k g_k u_k`` over those inputs at those values instead of f's.

    Composite Gauss–Legendre, 8 panels of 8 nodes: exact for polynomial
    fields up to degree 16, and ``f(x) − f(x̂) = J̄ (x − x̂)`` to about 1e-10
    for the smooth fields of the zoo across the whole region. The weights are
    positive and sum to one, so J̄ is a convex combination of Jacobians at
    points of the box: inside the box whatever the quadrature error.
    Returns arrays (S, n, n) and (S, p, n).

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    xs : ndarray
        (S, n) plant states.
    xhs : ndarray
        (S, n) estimates.
    us : dict[str, ndarray], optional
        Input values per row, for the Jacobian of F = f + gu.

    Returns
    -------
    tuple[ndarray, ndarray]
        J̄_f (S, n, n) and J̄_c (S, p, n).
    """
    names = fm.system.input_names
    inputs = tuple(k for k, nm in enumerate(names) if nm in (us or {}))
    f, c, _source = _fields_sx(fm, inputs)
    x = fm.system.x
    u_in = fm.system.u[list(inputs)] if inputs else ca.SX(0, 1)
    n, p = x.numel(), c.shape[0]
    jac = ca.vertcat(ca.vec(ca.jacobian(f, x)), ca.vec(ca.jacobian(c, x)))
    fn = ca.Function("jacobians", [x, u_in], [ca.densify(jac)])
    nodes, weights = np.polynomial.legendre.leggauss(_NODES)
    left = np.arange(_PANELS)[:, None] / _PANELS
    s = (left + 0.5 * (nodes + 1.0) / _PANELS).ravel()
    wq = np.tile(0.5 * weights / _PANELS, _PANELS)
    xs, xhs = np.atleast_2d(xs), np.atleast_2d(xhs)
    uT = np.array([np.broadcast_to(us[names[k]], xs.shape[:1]) for k in inputs]).reshape(
        len(inputs), xs.shape[0]
    )
    total = np.zeros((xs.shape[0], n * n + p * n))
    for sk, wk in zip(s, wq, strict=True):
        pts = xhs + sk * (xs - xhs)
        total += wk * np.asarray(fn(pts.T, uT)).T
    J = total[:, : n * n].reshape(-1, n, n).transpose(0, 2, 1)
    Jc = total[:, n * n :].reshape(-1, n, p).transpose(0, 2, 1)
    return J, Jc
