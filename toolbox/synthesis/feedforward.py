"""Tracking feedforward by model inversion: fixed ``K₂`` and ``K₃`` in ``u = K₁(x̂ − x̄_r) + K₂x̄_r + K₃r``.

With ``K₂ = 0`` the controller (14) is ``u = K₁(x̂ − x̄_r)``, which leaves a
static error wherever holding the reference takes a non-zero input (stiffness,
gravity, an unstable mode). The input that keeps the plant on the reference,
``B(x_r)u_ff = ẋ_r − f(x_r)`` in the least-squares sense, is with the
reference model (11) ``ẋ_r = A_r x_r + B_r r`` and the rule matrices

    ``u_ff = B_g⁺(A_r − A_g) x_r + B_g⁺B_r r = K_{g,2} x_r + K_{g,3} r``,

one pair per gain index g, averaged over the vertex models (rule × scheduling
corner) that gain serves. Where the reference is realisable (``ẋ_r − f(x_r)``
in the range of B) the tracking error then has no forcing from the reference;
elsewhere the least-squares residual remains, and the certificate accounts for
it: K₂ and K₃ are fixed data of Γ (:func:`toolbox.synthesis.conditions.dissipation_matrix`),
so Step II certifies ρ for exactly this controller. K₃ is a deviation from (14),
which has no term in r (docs/deviations.md).
"""

from __future__ import annotations

import numpy as np

from toolbox.augmented.vertices import AugmentedRules, vertex_conditions
from toolbox.synthesis.conditions import Weights

__all__ = ["FEEDFORWARD_MODES", "inversion_gains"]

#: ``DesignParameters.feedforward``: no feedforward (K₂ = 0, the paper's default), K₂ a
#: decision of Step II (the paper's free K₂), or K₂, K₃ by model inversion.
FEEDFORWARD_MODES = ("none", "free", "inversion")


def inversion_gains(
    rules: AugmentedRules, weights: Weights, gain_scheduling: str
) -> tuple[np.ndarray, np.ndarray]:
    """``K_{g,2}`` (G, m, N) and ``K_{g,3}`` (G, m, n_r) of the model-inversion feedforward.

    Parameters
    ----------
    rules : AugmentedRules
        The augmented vertex matrices (8), rule × scheduling corner.
    weights : Weights
        For ``Ā_r``, ``B̄_r`` (12) and the size of the tracked block.
    gain_scheduling : {"pdc", "scheduled", "common"}
        Which vertex models each gain index serves (:func:`toolbox.augmented.vertices.vertex_conditions`).

    Returns
    -------
    K2, K3 : ndarray
        ``K₂`` acts on the tracked block of x̄_r (its other columns are 0), ``K₃`` on r.
    """
    n_rules, V, N, m = rules.B.shape
    t = weights.n_tracked
    n_gain, conditions = vertex_conditions(n_rules, V, gain_scheduling)
    served: dict[int, set[tuple[int, int]]] = {g: set() for g in range(n_gain)}
    for terms in conditions:
        for i, v, g in terms:
            if len(terms) == 1:  # the gain's own vertex models (i, v, g)
                served[g].add((i, v))
    K2 = np.zeros((n_gain, m, N))
    K3 = np.zeros((n_gain, m, weights.Br.shape[1]))
    for g, vertices in served.items():
        for i, v in vertices:
            B_pinv = np.linalg.pinv(rules.B[i, v, :t])
            K2[g, :, :t] += B_pinv @ (weights.Ar - rules.A[i, v, :t, :t])
            K3[g] += B_pinv @ weights.Br
        K2[g] /= len(vertices)
        K3[g] /= len(vertices)
    return K2, K3
