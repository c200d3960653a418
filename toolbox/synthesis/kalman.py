"""Observer gains from the steady-state Kalman filter of the augmented model (8), for Step II.

The observer gain of (10) is a decision variable of Step II, chosen for the
smallest ρ; on the AGV that observer does not resolve the sensor fault
(docs/simulation.md). This module computes estimation-oriented gains instead:
for each gain index g, the stationary Kalman gain ``L_g = P C̄ᵀR⁻¹`` of the
augmented model at that index's point, with the model's own diffusion and
jump intensities, the stated process and measurement noise intensities, and
random-walk intensities ``q_a``, ``q_s`` for the fault-model errors. Step II
then certifies ρ for these fixed gains (:func:`toolbox.synthesis.step2.solve_step2`,
``fixed_L``); nothing about the H∞ guarantee is assumed.

A stationary filter assumes it has converged: with a fast sensor-fault prior
it reads a large initial estimation error as a sensor fault (on the AGV a
1-m lateral offset drives the loop out of its region in 0.04 s). Optional
start-up gains, from a slower prior ``startup_q_s``, run first and are
blended into the running gains over ``startup_window``
(:class:`toolbox.augmented.gains.GainSchedule`); Step II certifies both sets with one
Lyapunov function, which certifies every blend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import FuzzyModel

__all__ = ["KalmanNoise", "kalman_gains"]


@dataclass(frozen=True)
class KalmanNoise:
    """Noise intensities of the Kalman design (per unit time).

    Attributes
    ----------
    process : tuple of float
        Intensity of the additive process noise v on each state (n values).
    measurement : tuple of float
        Intensity of the measurement noise n on each output (p values; a
        floor of 1e-12 keeps a noise-free output regular).
    q_a, q_s : float
        Intensities of the actuator and sensor fault-model errors (on every
        sample of the fault chains).
    startup_q_s : float or None
        Sensor-fault intensity of the start-up gains (None: no start-up gains).
    startup_window : (float, float) or None
        Blend window ``[t₀, t₁]`` (s) from the start-up to the running gains.
    """

    process: tuple[float, ...]
    measurement: tuple[float, ...]
    q_a: float = 1e-4
    q_s: float = 1e-2
    startup_q_s: float | None = None
    startup_window: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        named = [(f"process[{k}]", v) for k, v in enumerate(self.process)]
        named += [(f"measurement[{k}]", v) for k, v in enumerate(self.measurement)]
        named += [("q_a", self.q_a), ("q_s", self.q_s)]
        if self.startup_q_s is not None:
            named.append(("startup_q_s", self.startup_q_s))
        bad = [f"{key} = {v!r}" for key, v in named if not (np.isfinite(v) and v >= 0)]
        if bad:
            raise SynthesisError(
                f"kalman_noise: intensities must be finite and ≥ 0, got {', '.join(bad)} "
                "([observer] in design.toml)"
            )
        if (self.startup_q_s is None) != (self.startup_window is None):
            raise SynthesisError(
                "Kalman start-up gains need both startup_q_s and startup_window = [t0, t1] (s); "
                f"got startup_q_s = {self.startup_q_s}, startup_window = {self.startup_window}"
            )
        w = self.startup_window
        if w is not None and not (len(w) == 2 and np.all(np.isfinite(w)) and 0 <= w[0] < w[1]):
            raise SynthesisError(f"startup_window must be [t0, t1] with 0 ≤ t0 < t1 (s), got {w}")

    @property
    def phases(self) -> list[KalmanNoise]:
        """The noise of each gain phase: ``[start-up, running]``, or ``[running]``."""
        if self.startup_q_s is None:
            return [self]
        start = KalmanNoise(self.process, self.measurement, self.q_a, self.startup_q_s)
        return [start, KalmanNoise(self.process, self.measurement, self.q_a, self.q_s)]


def _points(fm: FuzzyModel, mode: str, corners: np.ndarray, corner_states: np.ndarray):
    """(state, rule weights) at which each gain index's filter is designed."""
    nominal = np.asarray(fm.system.nominal, dtype=float)[None]
    if mode == "scheduled":
        return [(corner_states[g : g + 1], fm.membership(corner_states[g : g + 1])[0])
                for g in range(corners.shape[0])]  # fmt: skip
    if mode == "pdc":
        return [(nominal, np.eye(fm.n_rules)[g]) for g in range(fm.n_rules)]
    return [(nominal, fm.membership(nominal)[0])]


def kalman_gains(
    fm: FuzzyModel,
    faults: FaultModelSpec,
    noise: KalmanNoise,
    mode: str,
    corners: np.ndarray,
    corner_states: np.ndarray,
) -> np.ndarray:
    """Stationary Kalman gains ``L_g`` (G, N, p), one per gain index of ``mode``.

    ``"scheduled"``: at each scheduling corner (memberships of that point);
    ``"pdc"``: rule g's own matrices at the nominal point; ``"common"``: the
    blend at the nominal point. Plant noise: ``diag(process) + h hᵀ + λ o oᵀ``
    at the point.

    Parameters
    ----------
    fm : FuzzyModel
        The polynomial fuzzy model (2) of the plant.
    faults : FaultModelSpec
        The design's smoothed fault models (6)-(7), with its leak.
    noise : KalmanNoise
        The noise intensities the filter is for.
    mode : str
        ``"scheduled"``, ``"pdc"`` or ``"common"``.
    corners : ndarray
        (V, q) scheduling corners.
    corner_states : ndarray
        (V, n) plant states at the corners.

    Returns
    -------
    ndarray

    Raises
    ------
    SynthesisError
        On wrong sizes, or when the Riccati equation has no stabilising
        solution (an undetectable mode, or a noise-free output with no noise).
    """
    sysm = fm.system
    n, p = sysm.n_states, sysm.n_outputs
    if len(noise.process) != n or len(noise.measurement) != p:
        raise SynthesisError(
            f"Kalman noise: {len(noise.process)} process and {len(noise.measurement)} "
            f"measurement intensities for {n} states and {p} outputs"
        )
    R = np.diag(np.maximum(np.asarray(noise.measurement, dtype=float), 1e-12))
    gains = []
    for x, w in _points(fm, mode, corners, corner_states):
        rules = augmented_rules(fm, faults, x)
        A = np.einsum("l,l...->...", w, rules.A[:, 0])
        C = np.einsum("l,l...->...", w, rules.C[:, 0])
        h, o = sysm.evaluate("h", x)[0][:, 0], sysm.evaluate("o", x)[0][:, 0]
        Qp = np.diag(noise.process) + np.outer(h, h) + sysm.jump_intensity * np.outer(o, o)
        Q = sla.block_diag(Qp, noise.q_a * np.eye(rules.n_fa), noise.q_s * np.eye(rules.n_fs))
        try:
            P = sla.solve_continuous_are(A.T, C.T, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise SynthesisError(
                f"the Kalman filter of the augmented model at {x[0].tolist()} has no stabilising "
                f"solution ({exc}); check detectability (spfs model) and the noise intensities"
            ) from exc
        gains.append(P @ C.T @ np.linalg.inv(R))
    return np.stack(gains)
