"""A worst-case test of the loop that runs: the peak sinusoid of the frozen loop, injected.

The certificate promises ``E∫|z|² ≤ ρ∫|ṽ|² + V(x̃₀)`` (15) for the closed loop
(8)+(10)+(12)+(14). The campaign's empirical attenuation averages broadband
noise, which no certificate is tight for. Here ṽ is the worst sinusoid of
the loop frozen at the equilibrium x = 0 (:func:`toolbox.synthesis.lower_bound.worst_input`:
the peak frequency and the singular direction of its H∞ norm), injected into
the nonlinear closed loop that is simulated and emitted as C (the observer
and controller scheduled on x̂, the true plant, Wiener and Poisson terms on),
from x̃₀ = 0 so V(x̃₀) = 0. Its energy stays inside the certificate's set of
validity (:mod:`toolbox.synthesis.validity`). The measured
``E∫|z|² / ∫|ṽ|²``, z with the certificate's weights, must not exceed ρ; and
near x = 0 it should approach the frozen norm. With additive noise (a noise floor
c₀, :class:`toolbox.synthesis.conditions.NoiseFloor`) the certificate promises
``E∫₀ᵀ|z|² ≤ ρ∫|ṽ|² + c₀T``: the ratio may exceed ρ by ``c₀T/∫|ṽ|²``.

Injected channels: the process disturbance v, the measurement disturbance n
and the reference input r. The fault-increment channels δ̄_a, δ̄_s of ṽ are held
at zero (the true faults are zero), so the worst input is sought over the
other channels only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import ToolboxError
from toolbox.simulation.campaign import region_box
from toolbox.simulation.loop import ObserverBasedLoop
from toolbox.simulation.sde import simulate_sde
from toolbox.synthesis.lower_bound import frozen_loops, frozen_system, worst_input
from toolbox.synthesis.record import Design

__all__ = ["EULER_INFLATION", "WorstCaseTest", "euler_inflation", "worst_case_test"]

#: How much the Euler step may inflate the frozen loop's gain (relative). A coarser step is
#: halved until it does not for the Python loop, and refused for a given controller (built
#: for its own step). Measured on a ball and beam whose ρ is 1.03× its frozen norm: at its
#: scenario's 1 ms the step inflates the gain by 9.7% (4881 against 4447), and the test
#: measured 4843 against ρ = 4584; at 0.25 ms, +2.2%.
EULER_INFLATION = 0.01


@dataclass(frozen=True)
class WorstCaseTest:
    """The measured gain of the real loop under the frozen loop's worst input.

    Attributes
    ----------
    ratio : float
        ``E∫|z|² / ∫|ṽ|²`` measured (mean over the paths).
    rho : float
        The certified ρ; the test passes when ``ratio ≤ rho``.
    frozen_norm : float
        ``‖G‖²∞`` of the loop frozen at x = 0 over the injected channels.
    frequency : float
        The injected frequency (rad/s).
    energy : float
        ``∫|ṽ|²`` of the injected input.
    half_width : float
        95% half-width of the mean ``E∫|z|²``, divided by the energy.
    stopped : int
        Paths the simulator stopped (left the region or became non-finite).
    dt : float
        The step simulated: the one asked for, halved until the Euler step inflates the
        frozen loop's gain by at most :data:`EULER_INFLATION`.
    euler_inflation : float
        That inflation at ``dt`` (:func:`euler_inflation`; 1 is exact).
    floor_allowance : float
        ``c₀T/∫|ṽ|²``: what a noise floor c₀ adds to ρ over the horizon T (0 without one).
    """

    ratio: float
    rho: float
    frozen_norm: float
    frequency: float
    energy: float
    half_width: float
    stopped: int
    dt: float
    euler_inflation: float
    floor_allowance: float = 0.0

    @property
    def holds(self) -> bool:
        """Measured ratio within the certified ρ (plus the noise floor's allowance), every path
        completed."""
        return self.stopped == 0 and self.ratio <= self.rho + self.floor_allowance

    def to_dict(self) -> dict:
        """JSON-ready form.

        Returns
        -------
        dict
        """
        return {"ratio": self.ratio, "rho": self.rho, "frozen_norm": self.frozen_norm,
                "frequency_rad_s": self.frequency, "energy": self.energy,
                "half_width": self.half_width, "stopped": self.stopped, "holds": self.holds,
                "dt": self.dt, "euler_inflation": self.euler_inflation,
                "floor_allowance": self.floor_allowance}  # fmt: skip


def worst_case_test(design: Design, horizon: float, dt: float, paths: int = 8,
                    seed: int = 0, energy: float | None = None, compiled: bool | None = None,
                    controller: Callable | None = None) -> WorstCaseTest:  # fmt: skip
    """Inject the frozen loop's worst sinusoid into the nonlinear closed loop and measure its gain.

    Parameters
    ----------
    design : Design
    horizon, dt : float
        Simulated time and step (s): the step of the plant's own scenario
        (no default; a step the loop's fastest mode cannot take is refused). Where the Euler
        step would inflate the frozen loop's gain by more than :data:`EULER_INFLATION`, the
        Python loop is simulated at dt/2, dt/4, … until it does not.
    paths : int
        Monte Carlo paths over the Wiener and Poisson terms.
    seed : int
    energy : float, optional
        ``∫|ṽ|²``; default half of what the set of validity admits from x̃₀ = 0
        (``γ*/(2ρ)``, ``diagnostics.validity`` of the design).
    compiled : bool, optional
        Passed to :class:`toolbox.simulation.loop.ObserverBasedLoop`.
    controller : callable, optional
        ``controller(loop)`` → an object with ``drift, diffusion, jump`` and
        ``control(t, Z)`` that replaces the Python observer, controller and
        reference model, e.g. the generated C: ``codegen.c_in_the_loop(design, dt, build)``.

    Returns
    -------
    WorstCaseTest
        The measured gain against ρ, per path.

    Raises
    ------
    ToolboxError
        When the design states no set of validity (the injection would leave
        where the certificate holds), the frozen loop is unstable, or a given
        controller's step is too coarse to measure the gain (it names the step to build for).
    """
    ctl = design.controller()
    fm, sysm, params = ctl.fuzzy, design.system, design.parameters
    n, p = sysm.n_states, sysm.n_outputs
    x0 = np.zeros(n)
    rules = augmented_rules(fm, params.leaky_faults, x0[None])
    w = design.certificate_weights(rules)
    N = rules.n_aug
    n_r = w.Br.shape[1]
    channels = np.r_[np.arange(n), np.arange(N, N + p), np.arange(N + p, N + p + n_r)]
    plant, gains = frozen_loops(fm, params.leaky_faults, ctl.schedule, x0[None])[0]
    norm, freq, a = worst_input(plant, gains, w, channels)
    if a is None:
        raise ToolboxError("worst_case_test: the loop frozen at x = 0 is unstable")
    system = frozen_system(plant, gains, w)  # the mean loop at x = 0, once
    _check_step(system[0], dt)
    dt, inflation = _resolving_step(system, channels, freq, dt, fixed=controller is not None)
    energy = _energy(design) if energy is None else float(energy)
    steps = round(horizon / dt)
    t = np.arange(steps) * dt
    shape = np.real(a[:, None] * np.exp(1j * freq * t)[None, :])  # ṽ(t_k), one column per step
    shape *= np.sqrt(energy / (np.sum(shape**2) * dt))  # ∫|ṽ₁|² = energy
    if w.scale is not None:  # per-unit disturbances (automatic scaling): ṽ = S ṽ₁
        shape = shape * w.scale[:, None]
    signal = _Signal(shape, dt, n, N, p, n_r)
    loop = ObserverBasedLoop(  # the true faults are held at zero
        fm, ctl.faults, ctl.schedule, ctl.reference, signal.r,
        lambda _t: np.zeros(sysm.n_actuator_faults), lambda _t: np.zeros(sysm.n_sensor_faults),
        1.0, 1.0, compiled,
    )  # fmt: skip
    z0 = np.zeros(n + 2 * loop.N)
    if controller is None:
        target, control = loop, lambda tt, Z, xi: loop.control(*loop.split(Z)[1:], tt)
    else:
        target = controller(loop)
        control = lambda tt, Z, xi: target.control(tt, Z)  # noqa: E731
    lam = sysm.jump_intensity
    res = simulate_sde(
        signal.drift(target), target.diffusion, target.jump if lam > 0 else None, z0, dt, steps, lam,
        n_paths=paths, seed=seed, extra_sources=loop.sources, record_every=1, signals=control,
        box=region_box(sysm, z0.size),
    )  # fmt: skip
    t = w.n_tracked  # the certificate's own weights of (15): Q_T, Q_E on [x̄_r; x̄; e], R
    mats = {"Q_T": w.Q[:n, :n], "Q_E": w.Q[2 * t :, 2 * t :], "R": w.R}
    z2 = _z_energy(loop, res, mats, n, dt)  # per path
    ok = np.isfinite(z2)
    mean = float(np.mean(z2[ok])) if ok.any() else float("nan")
    hw = float(1.96 * np.std(z2[ok], ddof=1) / np.sqrt(ok.sum())) if ok.sum() > 1 else 0.0
    allowance = design.noise_floor * steps * dt / energy
    return WorstCaseTest(mean / energy, float(design.rho), float(norm), float(freq), energy,
                         hw / energy, int((~ok).sum()), dt, inflation, allowance)  # fmt: skip


def euler_inflation(A, B, C, D, freq: float, dt: float) -> float:
    """Peak gain² of the Euler-discretised mean loop over the continuous one's near ``freq``.

    The Euler–Maruyama mean obeys x_{k+1} = (I + ΔtA)x_k + ΔtBv_k, whose response at ω is
    G_d = C((e^{jωΔt} − 1)/Δt·I − A)⁻¹B + D: the continuous G(s) at s = (e^{jωΔt} − 1)/Δt,
    which leaves the imaginary axis towards the poles and so raises a resonant peak. Both
    peaks are taken on ω ∈ [0.25, 2]·freq (at freq alone for a peak at DC, where the Euler
    gain is exact).

    Parameters
    ----------
    A
        The mean loop's A.
    B
        Its B.
    C
        Its C.
    D
        Its D.
    freq : float
        ω (rad per time unit).
    dt : float
        The step.

    Returns
    -------
    float
    """
    grid = np.array([0.0]) if freq <= 0 else freq * np.r_[1.0, np.linspace(0.25, 2.0, 176)]
    eye = np.eye(A.shape[0])

    def peak(points) -> float:
        return max(float(np.linalg.svd(C @ np.linalg.solve(s * eye - A, B) + D,
                                       compute_uv=False)[0]) for s in points) ** 2  # fmt: skip

    return peak((np.exp(1j * grid * dt) - 1) / dt if freq > 0 else [0.0]) / peak(1j * grid)


def _resolving_step(system, channels: np.ndarray, freq: float, dt: float, fixed: bool):
    """The largest dt/2ᵏ at which Euler inflates the frozen gain by ≤ :data:`EULER_INFLATION`."""
    A, B, C, D = system
    B, D = B[:, channels], D[:, channels]
    first = step_inflation = euler_inflation(A, B, C, D, freq, dt)
    step = dt
    while step_inflation > 1 + EULER_INFLATION and step > dt / 1024:
        step /= 2
        step_inflation = euler_inflation(A, B, C, D, freq, step)
    if step_inflation > 1 + EULER_INFLATION or (fixed and step < dt):
        what = (f"build the controller for Δt = {step:g} s" if step_inflation <= 1 + EULER_INFLATION
                else f"not even Δt = {step:g} s resolves it")  # fmt: skip
        raise ToolboxError(
            f"worst_case_test: at Δt = {dt:g} s the Euler step inflates the frozen loop's gain "
            f"by {100 * (first - 1):.3g}% (more than {100 * EULER_INFLATION:g}%), so the "
            f"measured ratio would not be the loop's; {what}"
        )
    return step, step_inflation


def _check_step(A: np.ndarray, dt: float) -> None:
    """Euler–Maruyama must be stable on the frozen loop A: |1 + λΔt| < 1 for its modes λ."""
    lam = np.linalg.eigvals(A)
    worst = float(np.max(np.abs(1 + lam * dt)))
    if worst >= 1.0:
        fastest = lam[np.argmax(np.abs(1 + lam * dt))]
        limit = 2 * abs(fastest.real) / abs(fastest) ** 2
        raise ToolboxError(
            f"worst_case_test: Δt = {dt:g} s is too long for the loop's fastest mode "
            f"λ = {fastest:.4g} (|1 + λΔt| = {worst:.3g} ≥ 1, the Euler step diverges); "
            f"use Δt < {limit:.3g} s, the plant's scenario step"
        )


def _energy(design: Design) -> float:
    v = design.validity
    if v is None or v.level <= 0:
        why = v.binding if v is not None else "the design records none"
        raise ToolboxError(
            f"worst_case_test: no set of validity ({why}); give energy= explicitly to test "
            "outside what the certificate covers"
        )
    return 0.5 * v.disturbance_energy


@dataclass
class _Signal:
    """ṽ(t_k) = [v; δ̄_a; δ̄_s; n; r], held over each step, split into the loop's inputs."""

    values: np.ndarray  # (channels, steps)
    dt: float
    n: int
    N: int
    p: int
    n_r: int

    def at(self, t: float) -> np.ndarray:
        k = min(round(t / self.dt), self.values.shape[1] - 1)
        return self.values[:, k]

    def r(self, t: float) -> np.ndarray:
        return self.at(t)[self.N + self.p : self.N + self.p + self.n_r]

    def drift(self, loop):
        def fields(t: float, Z: np.ndarray, _xi: dict) -> np.ndarray:
            vt = self.at(t)
            rows = Z.shape[0]
            xi = {"v": np.tile(vt[: self.n], (rows, 1)),
                  "n": np.tile(vt[self.N : self.N + self.p], (rows, 1))}  # fmt: skip
            return loop.drift(t, Z, xi)

        return fields


def _z_energy(loop, res, mats: dict, n: int, dt: float) -> np.ndarray:
    """``∫|z|²`` per path: ``(x − x_r)ᵀQ_T(x − x_r) + eᵀQ_E e + uᵀRu`` (15), left Riemann sum."""
    X, Xh, Xr = loop.split(res.x[:, :-1])
    xbar = np.zeros_like(Xh)
    xbar[..., :n] = X  # the true faults are zero: so are the fault chain states
    track, e, u = X - Xr[..., :n], xbar - Xh, res.signals[:, :-1]
    z2 = (np.einsum("pti,ij,ptj->pt", track, mats["Q_T"], track)
          + np.einsum("pti,ij,ptj->pt", e, mats["Q_E"], e)
          + np.einsum("pti,ij,ptj->pt", u, mats["R"], u))  # fmt: skip
    return np.sum(z2, axis=1) * dt
