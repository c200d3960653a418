"""Where the certificate holds: the largest level set of V inside the region × scheduling box.

The fuzzy model (2) is exact only inside the modelling region, and the gains
are scheduled over the scheduling box, so the dissipation inequality (20) is
certified only while the plant state x and the estimate x̂ = x − e stay there.
With ``V = ½x̃ᵀP̄x̃`` (27) and the sub-level set ``Ω(γ) = {x̃ : V(x̃) ≤ γ}``:

* ``γ*`` is the largest γ with Ω(γ) inside those bounds. For a bound
  ``|cᵀx̃| ≤ b`` the ellipsoid reaches ``max cᵀx̃ = √(2γ cᵀP̄⁻¹c)``, so
  ``γ* = min b² / (2cᵀP̄⁻¹c)`` over the bounds. Ω(γ) always contains x̃ = 0,
  so γ* = 0 when the origin of the coordinates is outside the region.
* Inside Ω(γ*), ``LV ≤ ρ|ṽ|² − |z|²`` (20). So for an L2 disturbance of
  energy ``W = ∫|ṽ|²dt``, ``V(x̃(t)) − ρ∫₀ᵗ|ṽ|² + ρW`` is a nonnegative
  supermartingale up to the exit time, and Ville's maximal inequality gives
  ``P(x̃ leaves Ω(γ*)) ≤ (V(x̃₀) + ρW) / γ*`` (:meth:`RegionValidity.exit_probability`).
  In particular ``E V ≤ γ*`` for every time when ``V(x̃₀) + ρW ≤ γ*``.

What this does not cover: the certificate itself assumes that plant and
observer share memberships (docs/deviations.md); the statement holds for the
loop the certificate describes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.errors import ToolboxError

__all__ = ["RegionValidity", "region_validity"]


@dataclass(frozen=True)
class RegionValidity:
    """The set in which a design's certificate holds.

    Attributes
    ----------
    level : float
        ``γ*``: the largest level of V whose sub-level set lies inside the
        region × scheduling box, for x and for x̂ (0 when there is none).
    binding : str
        The bound that limits γ* (``"x: Vx ≤ 20"``), or why there is no set.
    semi_axes : dict
        For each bounded plant state, the largest |x_j| inside Ω(γ*).
    disturbance_energy : float
        ``γ*/ρ``: the energy ∫|ṽ|² that keeps ``E V ≤ γ*`` from x̃₀ = 0.
    rho : float
    """

    level: float
    binding: str
    semi_axes: dict[str, float]
    disturbance_energy: float
    rho: float

    def exit_probability(self, V0: float, energy: float) -> float:
        """``P(x̃ leaves Ω(γ*)) ≤ (V(x̃₀) + ρW)/γ*`` (Ville), capped at 1.

        Parameters
        ----------
        V0 : float
            ``V(x̃₀) = ½x̃₀ᵀP̄x̃₀`` at the initial state.
        energy : float
            ``W = ∫|ṽ|²dt`` of the disturbance.
        """
        if self.level <= 0:
            return 1.0
        return float(min(1.0, (V0 + self.rho * energy) / self.level))

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"level": self.level, "binding": self.binding, "semi_axes": self.semi_axes,
                "disturbance_energy": self.disturbance_energy}  # fmt: skip


def region_validity(P: np.ndarray, system, box: dict, n_tracked: int, rho: float,
                    keep: np.ndarray | None = None) -> RegionValidity:  # fmt: skip
    """The largest level set of ``V = ½x̃ᵀP̄x̃`` inside the region × scheduling box.

    Parameters
    ----------
    P : ndarray
        ``P̄`` of (27) on ``x̃ = [x̄_r; x̄; e]`` (blocks of size t, t and N).
    system : StochasticSystem
        Its region bounds the plant states.
    box : dict
        The scheduling box (``name → (lo, hi)``); intersected with the region.
    n_tracked : int
        t, the size of the x̄_r and x̄ blocks.
    rho : float
        The certified ρ.
    keep : ndarray, optional
        The entries of x̃ that can be nonzero (the reference subspace of (12));
        P̄ is restricted to them.

    Raises
    ------
    ToolboxError
        When P̄ is not positive definite on those entries.
    """
    size = P.shape[0]
    keep = np.arange(size) if keep is None else np.asarray(keep)
    Pk = P[np.ix_(keep, keep)]
    if np.linalg.eigvalsh(Pk).min() <= 0:
        raise ToolboxError("region_validity: P̄ is not positive definite, so V has no level sets")
    Pinv = np.linalg.inv(Pk)
    t, n = n_tracked, system.n_states
    bounds = _bounds(system, box)
    level, binding = np.inf, ""
    for name, (lo, hi) in bounds.items():
        j = system.state_index(name)
        if not lo < 0 < hi:
            return RegionValidity(0.0, f"the origin of the coordinates is outside the bound "
                                  f"{name} ∈ [{lo:g}, {hi:g}]: every level set of V contains it "
                                  "(shift to deviation coordinates, toolbox.deviation_model)",
                                  {}, 0.0, rho)  # fmt: skip
        b = min(-lo, hi)
        for label, c in (("x", _row(size, t + j)), ("x̂", _row(size, t + j) - _row(size, 2 * t + j))):
            ck = c[keep]
            g = b * b / (2.0 * float(ck @ Pinv @ ck))
            if g < level:
                side = f"≤ {hi:g}" if hi <= -lo else f"≥ {lo:g}"
                level, binding = g, f"{label}: {name} {side}"
    if not bounds or n == 0:
        return RegionValidity(float("inf"), "no state is bounded", {}, float("inf"), rho)
    axes = {}
    for name in bounds:
        c = _row(size, t + system.state_index(name))[keep]
        axes[name] = float(np.sqrt(2.0 * level * (c @ Pinv @ c)))
    return RegionValidity(float(level), binding, axes, float(level / rho), rho)


def _row(size: int, k: int) -> np.ndarray:
    out = np.zeros(size)
    out[k] = 1.0
    return out


def _bounds(system, box: dict) -> dict[str, tuple[float, float]]:
    """Region and scheduling box, intersected per state."""
    out = dict(system.region.bounds)
    for name, (lo, hi) in box.items():
        a, b = out.get(name, (-np.inf, np.inf))
        out[name] = (max(a, lo), min(b, hi))
    return {k: (float(a), float(b)) for k, (a, b) in out.items()}
