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
* With a noise floor (additive noise, :class:`toolbox.synthesis.conditions.NoiseFloor`)
  ``LV ≤ ρ|ṽ|² − |z|² + c₀`` there, the same argument on ``[0, T]`` gives
  ``P(x̃ leaves Ω(γ*) before T) ≤ (V(x̃₀) + ρW + c₀T) / γ*``: the floor alone uses the
  set up in ``T = γ*/c₀`` (``floor_horizon``).

Where the certificate bounds the input mismatch by declared input ranges
(:mod:`toolbox.synthesis.mismatch`), the command must stay in them too: each
command ``u_k = Σ_g w_g M_{g,k} x̃ + K_{g,3,k} r``, with ``b_k`` the distance
of 0 to the nearer end of its range, gives the bounds
``|M_{g,k} x̃| ≤ b_k − a_k`` for every gain index g (the weights w_g are
convex), and the references it admits are ``|K_{g,3,k} r| ≤ a_k``. Without a
feedforward of r, ``a_k = 0``; with one, ``a_k = b_k/2``, the split that
maximises the product of the two amplitudes (:func:`reference_bound` gives
the largest ``|r_i|`` each component may take alone).

What this does not cover: with ``memberships = "shared"`` the certificate
assumes that plant and observer share memberships (docs/deviations.md); the
statement holds for the loop the certificate describes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from toolbox.errors import ToolboxError

__all__ = ["InputBound", "RegionValidity", "reference_bound", "region_validity"]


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
        For each bounded plant state, the largest ``|x_j|`` inside Ω(γ*).
    disturbance_energy : float
        ``γ*/ρ``: the energy ∫|ṽ|² that keeps ``E V ≤ γ*`` from x̃₀ = 0.
    rho : float
    inputs : dict
        For each bounded command: its range, the reference bound r̄ and the
        part of the range it reserves, and the largest ``|u_k|`` inside Ω(γ*).
    noise_floor : float
        ``c₀`` of the certificate (0 without additive noise).
    """

    level: float
    binding: str
    semi_axes: dict[str, float]
    disturbance_energy: float
    rho: float
    inputs: dict = field(default_factory=dict)
    noise_floor: float = 0.0

    @property
    def floor_horizon(self) -> float | None:
        """``γ*/c₀``: the time in which the noise floor alone uses the set (None without one)."""
        return self.level / self.noise_floor if self.noise_floor > 0 else None

    def exit_probability(self, V0: float, energy: float, horizon: float = 0.0) -> float:
        """``P(x̃ leaves Ω(γ*) before T) ≤ (V(x̃₀) + ρW + c₀T)/γ*`` (Ville), capped at 1.

        Parameters
        ----------
        V0 : float
            ``V(x̃₀) = ½x̃₀ᵀP̄x̃₀`` at the initial state.
        energy : float
            ``W = ∫|ṽ|²dt`` of the disturbance.
        horizon : float
            T, in the plant's time unit; only a noise floor c₀ makes the bound grow with it.

        Returns
        -------
        float
        """
        if self.level <= 0:
            return 1.0
        return float(min(1.0, (V0 + self.rho * energy + self.noise_floor * horizon) / self.level))

    @classmethod
    def from_dict(cls, record: dict, rho: float) -> RegionValidity:
        """Inverse of :meth:`to_dict` (``diagnostics.validity``); ``rho`` is the design's.

        Parameters
        ----------
        record : dict
            ``diagnostics.validity``.
        rho : float
            The design's ρ.

        Returns
        -------
        RegionValidity
        """
        return cls(float(record["level"]), str(record["binding"]), dict(record["semi_axes"]),
                   float(record["disturbance_energy"]), float(rho), dict(record.get("inputs", {})),
                   float(record.get("noise_floor", 0.0)))  # fmt: skip

    def to_dict(self) -> dict:
        """JSON-ready form.

        Returns
        -------
        dict
        """
        return {"level": self.level, "binding": self.binding, "semi_axes": self.semi_axes,
                "disturbance_energy": self.disturbance_energy, "inputs": self.inputs,
                "noise_floor": self.noise_floor, "floor_horizon": self.floor_horizon}  # fmt: skip


@dataclass(frozen=True)
class InputBound:
    """A command the set of validity must keep in range: ``lo ≤ u ≤ hi``.

    Attributes
    ----------
    name : str
    rows : ndarray (G, size)
        ``M_{g,k}``: the command's row on x̃ for each gain index g.
    K3 : ndarray (G, n_r) or None
        Its feedforward row of the reference input r (None: no feedforward).
    lo, hi : float
    """

    name: str
    rows: np.ndarray
    K3: np.ndarray | None
    lo: float
    hi: float

    @property
    def reserve(self) -> float:
        """``a_k``: half the distance of 0 to the nearer end with a feedforward, else 0."""
        if self.K3 is None or not np.any(self.K3):
            return 0.0
        return 0.5 * min(-self.lo, self.hi)


def reference_bound(K3: np.ndarray, reserve: float) -> list[float]:
    """The largest ``|r_i|`` with ``max_g |K_{g,3,k,i}| |r_i| ≤ a_k``, each component alone.

    Parameters
    ----------
    K3 : ndarray (G, n_r)
        The command's feedforward row of r for each gain index.
    reserve : float
        ``a_k``, the part of the command's range the feedforward may take.

    Returns
    -------
    list[float]
        One bound per component of r.
    """
    peak = np.abs(np.asarray(K3, dtype=float)).max(axis=0)
    return [float(reserve / p) if p > 0 else float("inf") for p in peak]


def region_validity(P: np.ndarray, system, box: dict, n_tracked: int, rho: float,
                    keep: np.ndarray | None = None, inputs: list[InputBound] | None = None,
                    noise_floor: float = 0.0) -> RegionValidity:  # fmt: skip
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
    inputs : list of InputBound, optional
        Commands the set must keep in their ranges (module docstring).
    noise_floor : float
        ``c₀`` of a certificate with additive noise (module docstring).

    Returns
    -------
    RegionValidity
        The level γ*, the constraint that binds it and the set's semi-axes per state.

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
    t = n_tracked
    bounds = _bounds(system, box)
    level, binding = np.inf, ""
    for name, (lo, hi) in bounds.items():
        j = system.state_index(name)
        if not lo < 0 < hi:
            return RegionValidity(0.0, f"the origin of the coordinates is outside the bound "
                                  f"{name} ∈ [{lo:g}, {hi:g}]: every level set of V contains it "
                                  "(shift to deviation coordinates, toolbox.deviation_model)",
                                  {}, 0.0, rho, noise_floor=noise_floor)  # fmt: skip
        b = min(-lo, hi)
        for label, c in (
            ("x", _row(size, t + j)),
            ("x̂", _row(size, t + j) - _row(size, 2 * t + j)),
        ):
            ck = c[keep]
            g = b * b / (2.0 * float(ck @ Pinv @ ck))
            if g < level:
                side = f"≤ {hi:g}" if hi <= -lo else f"≥ {lo:g}"
                level, binding = g, f"{label}: {name} {side}"
    for ib in inputs or ():
        if not ib.lo < 0 < ib.hi:
            return RegionValidity(0.0, f"u = 0 is outside the range of {ib.name}, "
                                  f"[{ib.lo:g}, {ib.hi:g}]: every level set of V contains it "
                                  "(shift to deviation coordinates, toolbox.deviation_model)",
                                  {}, 0.0, rho, _input_record(inputs, Pinv, keep, 0.0),
                                  noise_floor)  # fmt: skip
        room = min(-ib.lo, ib.hi) - ib.reserve
        for c in ib.rows:
            ck = c[keep]
            g = room * room / (2.0 * float(ck @ Pinv @ ck)) if np.any(ck) else np.inf
            if g < level:
                level, binding = g, f"u: {ib.name} within [{ib.lo:g}, {ib.hi:g}]"
    if not np.isfinite(level):
        return RegionValidity(float("inf"), "no state is bounded", {}, float("inf"), rho,
                              noise_floor=noise_floor)  # fmt: skip
    axes = {}
    for name in bounds:
        c = _row(size, t + system.state_index(name))[keep]
        axes[name] = float(np.sqrt(2.0 * level * (c @ Pinv @ c)))
    return RegionValidity(float(level), binding, axes, float(level / rho), rho,
                          _input_record(inputs, Pinv, keep, level), noise_floor)  # fmt: skip


def _input_record(inputs, Pinv: np.ndarray, keep: np.ndarray, level: float) -> dict:
    """Per bounded command: its range, the reserve of the reference, the largest ``|u|`` in Ω."""
    out = {}
    for ib in inputs or ():
        reach = max(float(np.sqrt(2.0 * level * (c[keep] @ Pinv @ c[keep]))) for c in ib.rows)
        out[ib.name] = {
            "range": [ib.lo, ib.hi], "max_feedback_in_set": reach,
            "reference_reserve": ib.reserve,
            "reference_bound": None if ib.K3 is None else reference_bound(ib.K3, ib.reserve),
        }  # fmt: skip
    return out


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
