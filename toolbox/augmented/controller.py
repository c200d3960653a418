"""The observer-based controller of a design: observer (10), reference model (12), controller (14).

:class:`ObserverController` gathers what a designed loop runs on: the fuzzy
model, the smoothed fault models, the extended reference model and the gain
schedule. It is built once per design (:meth:`toolbox.synthesis.record.Design.controller`)
and taken by the simulator, the C code generator and the python-control bridge
(:mod:`toolbox.augmented.interop`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.reference import ReferenceModel
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = ["ObserverController"]


@dataclass(frozen=True)
class ObserverController:
    """What the designed loop runs: ``x̂̇`` of (10), ``ẋ̄_r`` of (12) and ``u`` of (14).

    Attributes
    ----------
    fuzzy : FuzzyModel
        The polynomial fuzzy model (2) the observer runs on.
    faults : FaultModelSpec
        The smoothed fault models (6)-(7), with the design's leak.
    reference : ReferenceModel
        The extended reference model (12): ``ẋ̄_r = Ā_r x̄_r + B̄_r r``.
    schedule : GainSchedule
        K₁(x̂), K₂(x̂) and L(t, x̂).
    A_r, B_r : ndarray (n, n)
        The plant-state reference model (11), from which r is computed.
    """

    fuzzy: FuzzyModel
    faults: FaultModelSpec
    reference: ReferenceModel
    schedule: GainSchedule
    A_r: np.ndarray
    B_r: np.ndarray

    @property
    def n_aug(self) -> int:
        """N, the size of the augmented state x̄ = [x, F_a, F_s] of (8)."""
        return int(self.schedule.L.shape[1])
