"""The vertex LMIs of Step II, (33)–(35): ``Γ ⪯ 0`` of (30) at every vertex condition.

One builder of Γ per vertex condition for the programs that impose it (Step II,
:func:`toolbox.synthesis.step2.solve_step2`; the controller step of the alternation,
:func:`toolbox.synthesis.alternation.controller_step`) and for the check of a design
loaded from its record (:meth:`toolbox.synthesis.record.Design.load`), which evaluates
the same matrices at the recorded gains, P̄, ρ and S-procedure multipliers.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from toolbox.augmented.vertices import AugmentedRules, plant_gain_conditions
from toolbox.synthesis.conditions import Weights, dissipation_matrix, on_reference_subspace
from toolbox.synthesis.mismatch import JacobianBox, input_channels

__all__ = ["VertexCheck", "VertexLMIs", "mismatch_channels"]

#: A vertex condition: the (rule i, corner v, gain g) terms whose Γ are summed.
Terms = list[tuple[int, int, int]]


def mismatch_channels(rules: AugmentedRules, mismatch: JacobianBox | None, matched: bool
                      ) -> list:  # fmt: skip
    """The uncertain channels of the loop that runs: the Jacobian box's entries and the input and
    fault-matrix mismatch (:func:`toolbox.synthesis.mismatch.input_channels`); none when plant
    and observer share memberships (``mismatch`` None).

    Parameters
    ----------
    rules : AugmentedRules
        The augmented vertex models (8).
    mismatch : JacobianBox | None
        The Jacobian box, or None (memberships shared).
    matched : bool
        Matched compensation.

    Returns
    -------
    list
    """
    if mismatch is None:
        return []
    return mismatch.channels + input_channels(rules, mismatch.J0.shape[0], matched,
                                              mismatch.input_columns)  # fmt: skip


@dataclass(frozen=True)
class VertexCheck:
    """The vertex LMIs evaluated at given decisions (:meth:`VertexLMIs.check`).

    Attributes
    ----------
    count : int
        Vertex conditions evaluated (every phase).
    worst_eigenvalue : float
        The largest eigenvalue of Γ over them (< 0 where the certificate holds).
    worst : str
        The label of the condition where it is reached.
    """

    count: int
    worst_eigenvalue: float
    worst: str

    @property
    def holds(self) -> bool:
        """Every Γ is negative definite."""
        return bool(self.worst_eigenvalue < 0)


@dataclass(frozen=True)
class VertexLMIs:
    """The vertex conditions of Step II and the Γ of (30) at each.

    Attributes
    ----------
    rules : AugmentedRules
        The augmented rule matrices (8) at the scheduling corners.
    weights : Weights
        The performance data of (15).
    gain_scheduling : str
        ``"pdc"``, ``"common"`` or ``"scheduled"``
        (:func:`toolbox.augmented.vertices.vertex_conditions`).
    mismatch : JacobianBox or None
        The loop that runs (plant at x, observer and controller at x̂): every plant vertex
        meets every gain, with the mismatch channels imposed by the S-procedure. None gives
        plant and observer one point (the shared memberships of the printed (19)).
    n_phases : int
        Observer-gain phases; every condition is imposed for each, with its own multipliers.
    """

    rules: AugmentedRules
    weights: Weights
    gain_scheduling: str
    mismatch: JacobianBox | None = None
    n_phases: int = 1
    channels: list = field(init=False, repr=False)
    conditions: list[Terms] = field(init=False, repr=False)
    n_gain: int = field(init=False)

    def __post_init__(self):
        n_rules, V, N, _m = self.rules.B.shape
        memberships = "shared" if self.mismatch is None else "independent"
        n_gain, conditions = plant_gain_conditions(n_rules, V, self.gain_scheduling, memberships)
        matched = self.weights.n_tracked < N
        object.__setattr__(self, "channels", mismatch_channels(self.rules, self.mismatch, matched))
        object.__setattr__(self, "conditions", conditions)
        object.__setattr__(self, "n_gain", n_gain)

    def labelled(self) -> Iterator[tuple[int, Terms, str]]:
        """``(phase, terms, label)`` of every condition, phase by phase.

        Yields
        ------
        tuple
            ``(phase, terms, label)``.
        """
        for k in range(self.n_phases):
            for terms in self.conditions:
                label = "Γ " + " + ".join(f"[rule {i}, corner {v}, gain {g}]" for i, v, g in terms)
                yield k, terms, label + (f" phase {k}" if self.n_phases > 1 else "")

    def gamma(
        self, terms: Terms, K1, lyap: dict, rho, *, L=None, N4=None, K2=None, K3=None, tau=None
    ) -> np.ndarray:
        """Γ of (30) summed over a condition's terms, on the reference subspace.

        Parameters
        ----------
        terms : list of (i, v, g)
            Plant rule i at corner v with gain g.
        K1 : indexable by g
            ``K_{g,1}`` (m, N), or a batch of them.
        lyap : dict
            The blocks of P̄ (:func:`toolbox.synthesis.conditions.lyapunov_matrix`).
        rho : float or ndarray
        L, N4 : indexable by g, optional
            The observer gains of this phase, or ``N_{g,4} = P̄₃L_g`` (Step II's change of
            variables); one of them.
        K2, K3 : indexable by g, optional
            The feedforward gains of (14); K₂ None is ``K₂ ≡ 0``, K₃ None is no feedforward of r.
        tau : ndarray (..., channels), optional
            The S-procedure multipliers of :attr:`channels` (with a mismatch).

        Returns
        -------
        ndarray
            Γ, batched as the decisions are.
        """
        box = {"channels": self.channels, "tau": tau} if self.channels else None
        out = 0.0
        for i, v, g in terms:
            plant = {k: getattr(self.rules, k)[i, v] for k in ("A", "B", "C", "H", "O")}
            observer_model = None
            if self.mismatch is not None:  # nominal: the plant vertex, with f(x) − f(x̂) = J₀e_x
                observer_model = {"A": plant["A"], "B": plant["B"], "C": plant["C"],
                                  "J": self.mismatch.J0, "Jc": self.mismatch.Jc0}  # fmt: skip
            # P̄₃ L C̄ is affine in P̄₃ when L is fixed
            observer = {"N4": N4[g]} if L is None else {"L": L[g]}
            Kg = K1[g]
            if K2 is None:  # K₂ ≡ 0: no feedforward of x̄_r
                K2g = np.zeros((*lyap["P3"].shape[:-2], Kg.shape[-2], Kg.shape[-1]))
            else:
                K2g = K2[g]
            gains = {"K1": Kg, "K2": K2g, **observer}
            if K3 is not None:
                gains["K3"] = K3[g]
            G = dissipation_matrix(plant, gains, lyap, self.weights, rho, observer_model, box)
            out = out + on_reference_subspace(G, self.weights)
        return out

    def check(self, K1, lyap: dict, rho: float, phases, *, K2=None, K3=None,
              tau: Mapping[int, np.ndarray] | None = None) -> VertexCheck:  # fmt: skip
        """Every vertex LMI at numerical decisions, by the eigenvalues of Γ.

        Parameters
        ----------
        K1 : ndarray (l_g, m, N)
        lyap : dict
            The blocks of P̄.
        rho : float
        phases : sequence of ndarray (l_g, N, p)
            The observer gains of each phase.
        K2, K3 : ndarray (l_g, m, N), (l_g, m, n_r), optional
        tau : mapping phase → ndarray (channels,), optional
            The S-procedure multipliers of each phase (needed with a mismatch).

        Returns
        -------
        VertexCheck
            The worst eigenvalue and where.
        """
        worst, where, count = -np.inf, "", 0
        for k, terms, label in self.labelled():
            t = None if not self.channels else np.asarray(tau[k], dtype=float).reshape(-1)
            G = self.gamma(terms, K1, lyap, rho, L=phases[k], K2=K2, K3=K3, tau=t)
            top = float(np.linalg.eigvalsh(0.5 * (G + G.T)).max())
            count += 1
            if top > worst:
                worst, where = top, label
        return VertexCheck(count, worst, where)
