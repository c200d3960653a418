"""Rigorous Lipschitz constants of the model terms over the modelling region.

Theorem 2 needs ``L_poi``, the Lipschitz constant of the jump term ``o(x)``;
the same bound is computed for every term of plant (1). The upper bound is
``sup ‖∂vec(term)/∂x‖₂`` over the region, enclosed by interval arithmetic on
a subdivision of the region: on each cell, ``‖J‖₂ ≤ ‖|J|‖₂`` with ``|J|`` the
entry-wise magnitude bound. A lower estimate from dense sampling is reported
beside it, so the gap is visible.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from toolbox.fuzzy.fuzzy_model import default_sample_box
from toolbox.model.interval import grid_cells, interval_function
from toolbox.model.system import StochasticSystem

__all__ = ["LipschitzBound", "lipschitz_bound", "lipschitz_constants"]

_CELLS = {0: 1, 1: 2048, 2: 128, 3: 24, 4: 10}


@dataclass(frozen=True)
class LipschitzBound:
    """Lipschitz constant of one term over the region.

    Attributes
    ----------
    term : str
        Name of the term (``f``, ``g``, ``d_a``, ``h``, ``o``, ``c``, ``d_s``).
    upper : float
        Rigorous upper bound of ``sup ‖∂vec(term)/∂x‖₂``; ``inf`` if unbounded.
    sampled : float
        Largest ``‖∂vec(term)/∂x‖₂`` seen at sampled points (a lower estimate).
    unbounded_states : tuple of str
        States the Jacobian depends on that the region does not bound (then
        ``upper`` is ``inf``: the constant only exists on a bounded set).
    """

    term: str
    upper: float
    sampled: float
    unbounded_states: tuple[str, ...]

    def to_dict(self) -> dict:
        """Plain-JSON form (``inf`` becomes ``None``).

        Returns
        -------
        dict
        """
        d = asdict(self)
        d["upper"] = None if not np.isfinite(self.upper) else self.upper
        d["unbounded_states"] = list(self.unbounded_states)
        return d


def lipschitz_bound(
    expr: ca.SX,
    x: ca.SX,
    region: dict[str, tuple[float, float]],
    names: list[str],
    sample_lo: np.ndarray,
    sample_hi: np.ndarray,
    term: str = "term",
    n_samples: int = 4000,
    seed: int = 0,
) -> LipschitzBound:
    """Lipschitz bound of a vector or matrix expression ``expr(x)`` over a box region.

    Parameters
    ----------
    expr : casadi.SX
        The term; a matrix is taken column-major (Frobenius norm).
    x : casadi.SX
        State symbols.
    region : dict
        Bounds ``{name: (lo, hi)}``; other states are unbounded.
    names : list of str
        State names, in the order of ``x``.
    sample_lo, sample_hi : ndarray
        Box for the sampled lower estimate.
    term : str, optional
        The term's name, for the record.
    n_samples : int, optional
        Points of the sampled lower bound.
    seed : int, optional
        Seed of the points (:class:`numpy.random.SeedSequence`).

    Returns
    -------
    LipschitzBound
        The rigorous upper bound, the sampled lower bound and where they hold.
    """
    n = x.numel()
    jac = ca.jacobian(ca.vec(expr), x) if expr.numel() else ca.SX(0, n)
    if jac.numel() == 0:
        return LipschitzBound(term, 0.0, 0.0, ())
    deps = [j for j in range(n) if ca.depends_on(jac, x[j])]
    unbounded = tuple(names[j] for j in deps if names[j] not in region)
    fn = ca.Function("J", [x], [ca.densify(jac)])
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    xs = rng.uniform(sample_lo, sample_hi, size=(n_samples, n))
    vals = np.asarray(fn(xs.T)).reshape(jac.shape[0], n_samples, jac.shape[1])
    vals = np.transpose(vals, (1, 0, 2))
    sampled = float(np.max(np.linalg.norm(vals, ord=2, axis=(1, 2))))
    if unbounded:
        return LipschitzBound(term, float("inf"), sampled, unbounded)
    lo = np.zeros(n)
    hi = np.zeros(n)
    for j in deps:
        lo[j], hi[j] = region[names[j]]
    clo, chi = grid_cells(lo, hi, deps, _CELLS.get(len(deps), 6))
    with np.errstate(all="ignore"):
        iv = interval_function(fn, clo, chi)
    mag = np.maximum(np.abs(iv.lo), np.abs(iv.hi))
    if not np.all(np.isfinite(mag)):
        return LipschitzBound(term, float("inf"), sampled, ())
    mats = mag.reshape(-1, jac.shape[1], jac.shape[0]).transpose(0, 2, 1)  # column-major non-zeros
    upper = float(np.max(np.linalg.norm(mats, ord=2, axis=(1, 2)))) * (1 + 1e-12)
    return LipschitzBound(term, upper, sampled, ())


def lipschitz_constants(
    system: StochasticSystem, n_samples: int = 4000, seed: int = 0
) -> dict[str, LipschitzBound]:
    """Lipschitz bounds of every term of plant (1) over the modelling region.

    ``result["o"].upper`` is the ``L_poi`` of Theorem 2 (eq. (24)).

    Parameters
    ----------
    system : StochasticSystem
        The plant (1).
    n_samples : int, optional
        Points of each sampled lower bound.
    seed : int, optional
        Seed of the points (:class:`numpy.random.SeedSequence`).

    Returns
    -------
    dict[str, LipschitzBound]
        ``{term name: bound}``.
    """
    lo, hi = default_sample_box(system)
    region = dict(system.region.bounds)
    return {
        name: lipschitz_bound(
            expr,
            system.x,
            region,
            system.state_names,
            lo,
            hi,
            term=name,
            n_samples=n_samples,
            seed=seed,
        )
        for name, expr in system.terms().items()
    }
