"""The polynomial fuzzy observer (10) as one CasADi function.

``dx̂ = Σ_i h_i(x̂)[Ā_i(x̂)x̂ + B̄_i(x̂)u] + L(t, x̂)(y − Σ_i h_i(x̂)C̄_i(x̂)x̂)``

with the augmented matrices (8) built symbolically (:func:`augmented_sx`),
the memberships of the premise states of x̂ clamped to the modelling region
(:meth:`toolbox.fuzzy.fuzzy_model.FuzzyModel.membership_sx`) and the observer gain
``L(x̂) = Σ_g ω_g(x̂)L_g`` (:meth:`toolbox.augmented.gains.GainSchedule.observer_gain_sx`;
it depends on t only through an optional start-up blend). The
same expression drives the simulator (batched over paths) and the C code
generator.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.vertices import augmented_rules
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = ["augmented_sx", "observer_drift_reference", "observer_function"]


def augmented_sx(fm: FuzzyModel, faults: FaultModelSpec, i: int, x: ca.SX):
    """``Ā_i(x), B̄_i(x), C̄_i(x)`` of (8) for rule i as CasADi matrices of the plant state x."""
    sysm = fm.system
    n, m, p = sysm.n_states, sysm.n_inputs, sysm.n_outputs
    n_fa, n_fs = sysm.n_actuator_faults, sysm.n_sensor_faults
    Aa = faults.actuator_matrix(n_fa) if n_fa else np.zeros((0, 0))
    As = faults.sensor_matrix(n_fs) if n_fs else np.zeros((0, 0))
    na, ns = Aa.shape[0], As.shape[0]
    N = n + na + ns

    def rule(key: str, shape: tuple[int, int]) -> ca.SX:
        mats = fm.matrices.get(key)
        return mats[i].to_sx(x) if mats else ca.SX.zeros(*shape)

    A = ca.SX.zeros(N, N)
    A[:n, :n] = rule("A", (n, n))
    if n_fa:
        A[:n, n : n + n_fa] = rule("G", (n, n_fa))  # G T_a: the current fault sample
        A[n : n + na, n : n + na] = ca.DM(Aa)
    if n_fs:
        A[n + na :, n + na :] = ca.DM(As)
    B = ca.SX.zeros(N, m)
    B[:n, :] = rule("B", (n, m))
    C = ca.SX.zeros(p, N)
    C[:, :n] = rule("C", (p, n))
    if n_fs:
        C[:, n + na : n + na + n_fs] = rule("S", (p, n_fs))
    return A, B, C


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
    """
    sysm = fm.system
    n = sysm.n_states
    N = schedule.L.shape[1]
    xh = ca.SX.sym("xhat", N)
    u = ca.SX.sym("u", sysm.n_inputs)
    y = ca.SX.sym("y", sysm.n_outputs)
    t = ca.SX.sym("t")
    xs = xh[:n]
    h = fm.membership_sx(xs)
    drift = ca.SX.zeros(N, 1)
    yhat = ca.SX.zeros(sysm.n_outputs, 1)
    for i in range(fm.n_rules):
        A, B, C = augmented_sx(fm, faults, i, xs)
        drift += h[i] * (ca.mtimes(A, xh) + ca.mtimes(B, u))
        yhat += h[i] * ca.mtimes(C, xh)
    L = schedule.observer_gain_sx(xs, t)
    return ca.Function(
        "observer", [xh, u, y, t], [drift + ca.mtimes(L, y - yhat)], ["xhat", "u", "y", "t"],
        ["dxhat"],
    )  # fmt: skip


def observer_drift_reference(
    fm: FuzzyModel,
    faults: FaultModelSpec,
    schedule: GainSchedule,
    Xh,
    u,
    y,
    t: float | np.ndarray = 0.0,
) -> np.ndarray:
    """The observer (10) in plain numpy, batched over rows: the reference for the CasADi form.

    Built from :func:`toolbox.augmented.vertices.augmented_rules` and
    :meth:`toolbox.fuzzy.fuzzy_model.FuzzyModel.membership`, independently of
    :func:`observer_function`.
    """
    n = fm.system.n_states
    xs = Xh[:, :n]
    h = fm.membership(xs)
    rules = augmented_rules(fm, faults, xs)
    A = np.einsum("pl,lpij->pij", h, rules.A)
    B = np.einsum("pl,lpij->pij", h, rules.B)
    C = np.einsum("pl,lpij->pij", h, rules.C)
    L = schedule.observer_gain(xs, t)
    yhat = np.einsum("pij,pj->pi", C, Xh)
    return (
        np.einsum("pij,pj->pi", A, Xh)
        + np.einsum("pij,pj->pi", B, u)
        + np.einsum("pij,pj->pi", L, y - yhat)
    )
