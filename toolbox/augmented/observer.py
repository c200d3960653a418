"""The polynomial fuzzy observer (10) as one CasADi function.

``dx̂ = Σ_i h_i(x̂)[Ā_i(x̂)x̂ + B̄_i(x̂)u] + L(t, x̂)(y − Σ_i h_i(x̂)C̄_i(x̂)x̂)``

evaluated as ``Ā(x̂)x̂ + B̄(x̂)u + L(y − C̄(x̂)x̂)`` with the blended matrices
``Ā = Σ_i h_i Ā_i`` (:meth:`toolbox.fuzzy.fuzzy_model.FuzzyModel.blend_sx`: each
entry blended over the premise groups it depends on), the augmented
matrices (8) built symbolically (:func:`augmented_sx`),
the memberships of the premise states of x̂ clamped to the modelling region
(:meth:`toolbox.fuzzy.fuzzy_model.FuzzyModel.membership_sx`) and the observer gain
``L(x̂) = Σ_g ω_g(x̂)L_g`` (:meth:`toolbox.augmented.gains.GainSchedule.observer_gain_sx`;
it depends on t only through an optional start-up blend). The
same expression drives the simulator (batched over paths) and the C code
generator.
"""

from __future__ import annotations

import casadi as ca

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.vertices import augmented_sx
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = ["observer_function"]


def observer_function(
    fm: FuzzyModel, faults: FaultModelSpec, schedule: GainSchedule
) -> ca.Function:
    """``observer(x̂, u, y, t) → dx̂/dt`` of (10), a CasADi function (SX, no loops in its graph).

    Parameters
    ----------
    fm : FuzzyModel
    faults : FaultModelSpec
        The smoothed fault models of the design (with its leak).
    schedule : GainSchedule
        Supplies ``L(t, x̂)``.

    Returns
    -------
    ca.Function
    """
    sysm = fm.system
    n = sysm.n_states
    N = schedule.L.shape[1]
    xh = ca.SX.sym("xhat", N)
    u = ca.SX.sym("u", sysm.n_inputs)
    y = ca.SX.sym("y", sysm.n_outputs)
    t = ca.SX.sym("t")
    xs = xh[:n]
    rules = [augmented_sx(fm, faults, i, xs)[:3] for i in range(fm.n_rules)]
    A, B, C = (fm.blend_sx(xs, [r[k] for r in rules]) for k in range(3))
    drift = ca.mtimes(A, xh) + ca.mtimes(B, u)
    yhat = ca.mtimes(C, xh)
    L = schedule.observer_gain_sx(xs, t)
    return ca.Function(
        "observer", [xh, u, y, t], [drift + ca.mtimes(L, y - yhat)], ["xhat", "u", "y", "t"],
        ["dxhat"],
    )  # fmt: skip
