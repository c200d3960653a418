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

The input, fault and sensor-fault matrices stay as rule matrices: their
mismatch ``(B̄_i − B̄_j)u`` is carried by the rule pair (i, j) itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.model.interval import grid_cells, interval_function

__all__ = ["JacobianBox", "jacobian_box", "jacobian_states", "mean_jacobians"]

_CELLS = {0: 1, 1: 512, 2: 64, 3: 16, 4: 8, 5: 5}
_NODES = 8  # Gauss–Legendre nodes of the mean value integral (exact to degree 15)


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
    """

    J0: np.ndarray
    Jc0: np.ndarray
    R: np.ndarray
    Rc: np.ndarray
    source: str
    bounds: dict

    @property
    def channels(self) -> list[tuple[str, int, int, float]]:
        """The scalar uncertainties ``(kind, row, column, radius)``, kind ``"f"`` or ``"c"``."""
        out = [("f", i, j, float(self.R[i, j])) for i, j in zip(*np.nonzero(self.R), strict=True)]
        out += [("c", i, j, float(self.Rc[i, j])) for i, j in zip(*np.nonzero(self.Rc), strict=True)]
        return out

    def to_dict(self) -> dict:
        """JSON-ready summary (the radii, the channels and the box)."""
        return {
            "source": self.source,
            "channels": [
                {"term": k, "row": i, "column": j, "radius": r} for k, i, j, r in self.channels
            ],
            "bounds": {k: list(v) for k, v in self.bounds.items()},
        }


def _fields_sx(fm: FuzzyModel) -> tuple[ca.SX, ca.SX, str]:
    """The drift and the output the mean value theorem is applied to, as SX of x."""
    sysm = fm.system
    x = sysm.x
    if fm.mode == "sector":  # exact in the region: the plant's own f and c
        return sysm.f, sysm.c, "plant"
    A = fm.blend_sx(x, [M.to_sx(x) for M in fm.matrices["A"]])
    C = fm.blend_sx(x, [M.to_sx(x) for M in fm.matrices["C"]])
    return A @ x, C @ x, "fuzzy"


def jacobian_states(fm: FuzzyModel) -> tuple[str, ...]:
    """The states the Jacobians of f and c depend on: the mismatch needs a bound on each."""
    f, c, _source = _fields_sx(fm)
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

    Raises
    ------
    SynthesisError
        When a Jacobian entry depends on a state that neither bounds, or is
        unbounded on the box (a pole): the mismatch has no bound there.
    """
    sysm = fm.system
    f, c, source = _fields_sx(fm)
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
    fn = ca.Function("jacobians", [x], [ca.densify(jac)])
    clo, chi = grid_cells(lo, hi, deps, _CELLS.get(len(deps), 4))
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
    split = n * n

    def unvec(v, rows):
        return v.reshape(n, rows).T  # CasADi vec is column-major

    return JacobianBox(
        J0=unvec(centre[:split], n), Jc0=unvec(centre[split:], p),
        R=unvec(radius[:split], n), Rc=unvec(radius[split:], p),
        source=source, bounds={sysm.state_names[k]: (float(lo[k]), float(hi[k])) for k in deps},
    )  # fmt: skip


def mean_jacobians(fm: FuzzyModel, xs: np.ndarray, xhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``J̄`` of f and of c along the segments from ``xhs`` to ``xs`` (rows), by quadrature.

    Gauss–Legendre with 8 nodes: exact for polynomial fields up to degree 16,
    and ``f(x) − f(x̂) = J̄ (x − x̂)`` to round-off for smooth ones on short
    segments. Returns arrays (S, n, n) and (S, p, n).
    """
    f, c, _source = _fields_sx(fm)
    x = fm.system.x
    n, p = x.numel(), c.shape[0]
    fn = ca.Function("jacobians", [x], [ca.densify(ca.vertcat(ca.vec(ca.jacobian(f, x)),
                                                               ca.vec(ca.jacobian(c, x))))])  # fmt: skip
    nodes, weights = np.polynomial.legendre.leggauss(_NODES)
    s, wq = 0.5 * (nodes + 1.0), 0.5 * weights
    xs, xhs = np.atleast_2d(xs), np.atleast_2d(xhs)
    total = np.zeros((xs.shape[0], n * n + p * n))
    for sk, wk in zip(s, wq, strict=True):
        pts = xhs + sk * (xs - xhs)
        total += wk * np.asarray(fn(pts.T)).T
    J = total[:, : n * n].reshape(-1, n, n).transpose(0, 2, 1)
    Jc = total[:, n * n :].reshape(-1, n, p).transpose(0, 2, 1)
    return J, Jc
