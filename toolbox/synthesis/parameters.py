"""Every number the two-step design needs, in one place.

Defaults hold for any plant: the weights are scalars sized to the plant,
ρ is minimised, the scheduling box comes from the modelling region. The
paper's (39)–(41) give the fault models, the reference model and the scalar
weights; its AGV-specific values (Q_T = diag(2I₃, I₃), ρ = 1.2, the box of
Vy and Vθ) live in the AGV's design files. The paper leaves out the smoothing
step h, the Lyapunov degree s, the basis degrees and the Step-I decay rate;
their values here are this toolbox's choices (``docs/synthesis.md``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.vertices import MEMBERSHIPS
from toolbox.errors import SynthesisError

__all__ = [
    "AUTO_GAINS",
    "FREE_SCALE",
    "GAIN_CONDITIONS_LIMIT",
    "MINIMISE",
    "PLANT_TIME",
    "SCALINGS",
    "DesignParameters",
]

#: ``scales = ("free",)``: the scale c of (27) is a decision variable of Step II.
FREE_SCALE = "free"


def _valid_scale(c) -> bool:
    if isinstance(c, str):
        return c == FREE_SCALE
    return isinstance(c, int | float) and math.isfinite(c) and c > 0


#: ``DesignParameters(fault_leak=AUTO_LEAK)``: the leak chosen from the plant's detectability.
AUTO_LEAK = "auto"


def _valid_leak(leak) -> bool:
    if isinstance(leak, str):
        return leak == AUTO_LEAK
    v = (
        np.atleast_1d(np.asarray(leak, dtype=float))
        if isinstance(leak, int | float | tuple | list)
        else None
    )
    return v is not None and v.size in (1, 2) and bool(np.all((v > 0) & (v <= 1)))


#: The default of every rate and time of the design: from the plant's own time scale τ
#: (:func:`toolbox.synthesis.resolve.resolve_time_scale`), not in seconds.
PLANT_TIME = "plant"

#: Those defaults per τ (rates ×1/τ, the smoothing step h ×τ). They are the values that
#: served the zoo (docs/zoo.md) at its plants' geometric-mean τ of 0.28 s; in seconds
#: (50 s⁻¹ for the disk, 0.1 s⁻¹ for the decay) a plant 1000× slower made Step I
#: infeasible and one 1000× faster had ρ 3000× larger (docs/synthesis.md).
PLANT_TIME_DEFAULTS = {"step1_decay": 0.03, "observer_disk": 15.0, "reference_A": -0.5,
                       "reference_B": 0.5, "virtual_A": -0.25, "h": 0.35}  # fmt: skip

#: ``DesignParameters(alternate=...)``: the gains the alternation chooses again.
ALTERNATE = ("K1", "K1+L")

#: ``DesignParameters(noise_levels=...)``: the weights of the noise channels of ṽ (15).
SCENARIO_NOISE, UNIT_NOISE = "scenario", "unit"


def _check_noise_levels(levels) -> None:
    if levels in (SCENARIO_NOISE, UNIT_NOISE):
        return
    ok = isinstance(levels, dict) and set(levels) == {"process", "measurement"}
    if ok:
        for v in levels.values():
            arr = np.asarray(v, dtype=float) if isinstance(v, list | tuple) else None
            ok = (
                ok
                and arr is not None
                and arr.ndim == 1
                and bool(np.all(np.isfinite(arr) & (arr >= 0)))
            )
    if not ok:
        raise SynthesisError(
            f"noise_levels must be {SCENARIO_NOISE!r}, {UNIT_NOISE!r} or {{'process': [n standard "
            f"deviations ≥ 0], 'measurement': [p of them]}}, got {levels!r}"
        )


#: ``DesignParameters(gain_scheduling=AUTO_GAINS)``: PDC up to this many vertex conditions of
#: Step II, else common gains. A cart-pole with 32 rules (1024 with the observer at x̂) ran out
#: of 24 GB in Step II; 32 common ones took 1.2 GB.
AUTO_GAINS, GAIN_CONDITIONS_LIMIT = "auto", 256

#: ``DesignParameters(scaling=...)``: normalised coordinates for Steps I and II, or the plant's units.
SCALINGS = ("auto", "none")

#: ``DesignParameters(rho=MINIMISE)``: Step II minimises ρ instead of checking a given one.
MINIMISE = "minimise"


#: The largest sampled check and prescribed ρ a design takes: beyond them it would not end,
#: or ρ would be below the solver's accuracy relative to it.
MAX_SAMPLES = 10_000_000
MAX_RHO = 1e12


def _check_weight(name: str, value, definite: bool) -> None:
    """A weight of (15) as the index needs it: finite, symmetric, positive semidefinite
    (``definite``: positive definite, as R must be for the Schur block ``−R⁻¹``)."""
    want = "positive definite" if definite else "positive semidefinite"
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SynthesisError(
            f"{name} must be a number, a diagonal or a square matrix, got {value!r}"
        ) from None
    if arr.ndim > 2 or (arr.ndim == 2 and arr.shape[0] != arr.shape[1]) or arr.size == 0:
        raise SynthesisError(
            f"{name} must be a scalar (×I), a diagonal or a square matrix, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise SynthesisError(f"{name} must be finite, got {value!r}")
    if arr.ndim == 2:
        scale = max(float(np.abs(arr).max()), 1e-300)
        if np.abs(arr - arr.T).max() > 1e-12 * scale:
            raise SynthesisError(f"{name} must be symmetric, got {arr.tolist()}")
        eig = np.linalg.eigvalsh(arr)
    else:
        eig, scale = np.atleast_1d(arr), 1.0
    low = float(eig.min())
    if (definite and low <= 0) or (not definite and low < -1e-12 * scale):
        raise SynthesisError(
            f"{name} must be {want} (the index (15) weighs |z|² with it), but its smallest "
            f"eigenvalue is {low:.3g}: a weight that is not would let ρ fall below the loop's "
            "own lower bound"
        )


def _diag(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) * np.eye(n)
    if arr.ndim == 1 and arr.size == n:
        return np.diag(arr)
    if arr.shape == (n, n):
        return arr
    raise SynthesisError(
        f"{name} has shape {arr.shape}, but it weighs {n} entries here: give a scalar (×I), "
        f"a length-{n} diagonal or an {n}×{n} matrix"
    )


@dataclass(frozen=True)
class DesignParameters:
    """Parameters of the robust H∞ observer-based fault-tolerant tracking design.

    Attributes
    ----------
    faults : FaultModelSpec
        α, β of (39) (k = 2) and the smoothing step h (s; not in the paper). Default h
        ``"plant"``: 0.35τ (the AGV's files set 0.1 s).
    fault_treatment : {"leak", "matched"}
        How the marginal fault modes (Σα = 1 makes A_a singular) are handled.
        ``"leak"``: the fault states stay in the tracking block of (19) and
        the leak below makes them decay. ``"matched"`` (default): the
        actuator fault is cancelled through the inputs (``G = BΠ``, K₁'s
        fault columns are ``−ΠT_a``), so the fault states are exogenous,
        leave the tracking block and appear only in the estimation error; the
        observer can then keep the exact fault model
        (:mod:`toolbox.synthesis.compensation`). On the AGV it gives a smaller ρ, a
        faster design and an unbiased f̂_a (docs/synthesis.md).
    fault_leak : "auto", float or (float, float)
        α and β are multiplied by this factor (< 1), which moves the
        constant-fault mode to a slow stable pole; a pair gives the actuator
        and the sensor factor. 1 means no leak. Default ``"auto"``, resolved by
        :func:`toolbox.synthesis.design.design` from the plant
        (:func:`~toolbox.synthesis.resolve.resolve_fault_leak`): a fault model is
        kept exact where a constant fault is detectable at every vertex model
        (the PBH test of the augmented (Ā, C̄)), and leaked by 0.95 where it is
        not (a constant bias on an output whose state nothing else sees, like
        the AGV's X); under ``fault_treatment = "leak"`` both are 0.95.
    reference_A, reference_B, virtual_A : float, array or "plant"
        A_r, B_r of (11) and A_{r,v1} = A_{r,v2} of (12), in s⁻¹; scalars mean ×I.
        Paper (40): −2, 2, −1. Default ``"plant"`` (:data:`PLANT_TIME`): −0.5/τ, 0.5/τ,
        −0.25/τ with τ the plant's time scale (:func:`toolbox.synthesis.resolve.resolve_time_scale`).
    Q_T, Q_E, R : float or array
        Weights of (15): a scalar (×I at the plant's size), a diagonal or a
        matrix. Defaults 1, 2, 0.01 (the paper's (41) for the AGV is
        Q_T = diag(2I₃, I₃), Q_E = 2I₁₂, R = 0.01I₂).
    rho : float or "minimise"
        Prescribed attenuation level, or ``"minimise"`` (:data:`MINIMISE`, the
        default) for the smallest ρ Step II certifies. (The paper prescribes
        1.2 for the AGV, which no design reaches: docs/synthesis.md.)
    lyapunov_degree : int
        s of the HPLF (25); only s = 2 (constant P̄) is implemented.
    scheduling_bounds : dict or None
        Box of the non-premise states the rule matrices depend on (the
        scheduling variables, :func:`toolbox.augmented.vertices.scheduling_box`).
        A variable not named here takes its bound from the modelling region;
        one bounded by neither is an error that names it. Default None: all
        from the region.
    gain_scheduling : {"auto", "pdc", "common", "scheduled"}
        One gain per rule (the paper's PDC), one gain for all rules, or one gain
        per scheduling corner interpolated multilinearly, i.e. gains that are
        polynomials in the scheduling states of x̂ (K(x̂) of (13)). ``"auto"``
        (default): PDC when it needs at most :data:`GAIN_CONDITIONS_LIMIT` vertex
        conditions, else common gains (the conditions, and the memory and time
        of a solve, grow with the square of the rules under PDC;
        :func:`toolbox.synthesis.resolve.resolve_gain_scheduling`).
    step1_decay : float or "plant"
        Decay rate σ asked of Step I (s⁻¹), added to the jump term κ. Default
        ``"plant"``: 0.03/τ.
    step1_performance : bool
        Impose the whole x̄-diagonal block of (30) in Step I (Q, R and the
        disturbance term at c = 1), not only Υ of (32).
    step1_rho : float or None
        ρ used for the disturbance term of Step I (default: ``rho``; none when
        ρ is minimised).
    margin : float
        ε of (32)/(35): every vertex matrix ⪯ −εI.
    observer_disk : (q, r), "plant" or None
        Place the poles of every vertex observer in the disk ``|s + q| < r`` (s⁻¹;
        every frozen vertex observer is then also stable under explicit Euler
        with Δt ≤ 1/q). Default ``"plant"``: q = r = 15/τ, τ the plant's time
        scale (the AGV's files set (50, 50)). It bounds the observer
        bandwidth; the gains stay certified for (30). None leaves L free:
        min-ρ then drives it to ~10⁶ on the AGV.
    observer_polish : float or None
        After ρ is minimised, solve Step II again at ρ = (1 + this)·ρ_min (or at
        the prescribed ρ) for the observer gains that :attr:`observer_objective`
        picks; None keeps the min-ρ point.
    observer_objective : {"least_norm", "h2", "none"}
        Which observer gains on the face of min-ρ points. Minimising ρ leaves L
        free wherever ρ is set by channels L does not act on, and the solver's
        point on that face depends on round-off: the same plant in two unit
        systems gave L differing by 1.1·max ``|L|``. ``"least_norm"`` (default): at
        ρ = (1 + ``observer_polish``)·ρ_min, the point of least
        ``‖P̄₃‖²_F + Σ_g ‖N_{g,4}‖²_F``, strictly convex, so its gains are unique
        (two unit systems: 4.5·10⁻⁴ of max ``|L|``); on the zoo it also estimated
        every fault better than the min-ρ point (docs/synthesis.md). ``"h2"``:
        the gains with the smallest guaranteed H2 cost of the estimation error,
        ``ρ·trace(C_z P̄₃⁻¹ C_zᵀ)`` with ``C_zᵀC_z = Q_E``, driven by the noise and
        fault-rate channels of ṽ at their weights; not unique (DSDP and Clarabel
        give different L). ``"none"``: the min-ρ point (the paper's route). Without an
        observer disk, ``"least_norm"`` and ``"none"`` take the smallest gains
        (``‖N_{g,4}‖``): there the min-ρ gain is unbounded (AGV: max ``|L|`` 1.7·10⁶), and so
        is the least-norm point's (:func:`toolbox.synthesis.step2.solve_step2`).
    lyapunov_structure : {"diagonal", "coupled"}
        The Lyapunov matrix of Step II. ``"diagonal"`` (the paper's (27), which the AGV's
        files keep): ``P̄ = diag(P̄₁, c·P̄₂⁻¹, P̄₃)``, with P̄₂ from Step I. ``"coupled"``
        (default): the tracking
        block ``[[P̄₁, P̄₁₂], [P̄₁₂ᵀ, P̄₂₂]]`` on ``[x̄_r; x̄]`` is a decision as a whole, so V
        couples the reference and the plant states (it can be written in the tracking
        error), and c is not needed. Γ stays affine in the decisions, since K₁ is fixed
        and P̄ stays block diagonal between the tracking states and e
        (docs/synthesis.md, the tight-certificate section).
    recertify : bool
        With ρ minimised (default True): once Step II has fixed the gains, certify the same
        loop again with P̄ decided whole on [x̄_r; x̄; e] (``lyapunov_structure="full"`` of
        :func:`toolbox.synthesis.step2.solve_step2`: Γ is affine in P̄ when K₁, K₂ and L are
        fixed) and keep the smaller ρ. The gains, hence the loop, do not change. Not done
        with a free K₂, which Step II would choose again, nor at a prescribed ρ.
    alternations : int
        With ρ minimised, at most this many rounds of the alternation of
        :mod:`toolbox.synthesis.alternation` after the recertification: the gains named by
        :attr:`alternate` chosen again for the fixed P̄, then P̄ for the new gains, while ρ
        falls by more than 1% a round. The loop changes; its lower bound is computed
        again. 0 (default): the gains of Steps I and II are kept.
    alternate : {"K1", "K1+L"}
        What the alternation chooses again: the controller gains K₁ with L fixed (default),
        or K₁ and the observer gains L of every phase (start-up and running) together.
        With ``"K1+L"`` Kalman gains are only the alternation's start.
    observer : {"hinf", "kalman"}
        ``"hinf"`` (default, the paper's): the observer gains are decisions of
        Step II. ``"kalman"``: stationary Kalman gains of the augmented model
        from :attr:`kalman_noise` (:mod:`toolbox.synthesis.kalman`), fixed, with ρ
        certified for them by Step II (a deviation; docs/simulation.md).
    kalman_noise : dict or None
        ``process`` (n intensities), ``measurement`` (p), ``q_a``, ``q_s`` and
        optionally ``startup_q_s``, ``startup_window`` (start-up gains;
        :class:`toolbox.synthesis.kalman.KalmanNoise`); needed for ``"kalman"``.
    feedforward : {"inversion", "none", "free"} or bool
        The feedforward of the controller ``u = K₁(x̂)(x̂ − x̄_r) + K₂(x̂)x̄_r + K₃(x̂)r``.
        ``"inversion"`` (default): K₂, K₃ from the model, the input that holds the
        plant on the reference (:mod:`toolbox.synthesis.feedforward`), certified
        by Step II; it removes the static error that ``"none"`` leaves on stiff or
        unstable plants. ``"none"`` (or False): K₂ = K₃ = 0, the paper's
        ``u = K₁(x̂)(x̂ − x̄_r)``. ``"free"`` (or True): K₂ a decision of Step II, K₃ = 0;
        a free K₂ acts on x̄_r itself, which ramps (see
        :func:`toolbox.synthesis.step2.solve_step2`).
    scales : tuple of float or "free"
        The scale c on the Step-I block of P̄ (27) in Step II: ``("free",)``
        (default) makes c a decision variable, solved once with ρ (Γ is affine
        in c); numbers are tried in turn and the smallest certified ρ wins.
    verification_samples : int
        Points of the sampled check (≥ 10⁴ for a design to be written as valid).
    seed : int
        Seed of the sampled check.
    memberships : {"independent", "shared"}
        ``"independent"`` (default): the certificate covers the loop that runs,
        with the plant scheduled on x and the observer and the controller on
        x̂ (the mismatch terms of (19); :func:`toolbox.augmented.vertices.mismatch_conditions`).
        ``"shared"``: plant and observer at the same point, which covers the
        running loop only when every premise and scheduling variable is known
        exactly; the design and ``spfs report`` then say that it does not.
    scaling : {"auto", "none"}
        ``"auto"`` (default): Steps I and II are solved in normalised coordinates
        of state, input, output and time chosen from the plant, and the results
        mapped back (:mod:`toolbox.synthesis.scaling`); ρ and the certificate are
        the same, the solver sees numbers near 1 whatever the units. The margin ε
        applies in those coordinates. ``"none"``: the plant's own units.
    noise_levels : "scenario", "unit" or dict
        The weights of the noise channels of ṽ in (15): ṽ = Sṽ₁ and ρ bounds the
        energy of ṽ₁. A dict ``{"process": [n], "measurement": [p]}`` gives the
        standard deviations of the process noise v (on ẋ) and the measurement
        noise n (on y): the noise is then counted per unit of its declared level,
        and a noise-free channel (level 0) carries no weight, so the observer may
        trust that output. ``"unit"`` (default): per unit of the plant's scales
        (``scaling = "auto"``) or of its units (``"none"``), the paper's index.
        ``"scenario"``: the design file's scenario's levels (its ``v_std`` and
        ``n_std``), filled in by ``spfs design`` and ``spfs run``; ``design()``
        without them uses ``"unit"`` and says so. The fault-rate and reference
        channels stay per unit. Not the default: with the noise channels small,
        min-ρ leaves the observer gains on a face of the optimum, and the zoo's
        fault estimates got worse on three plants of six (docs/synthesis.md).
    backend_step1, backend_step2 : str
        SOS backends (:func:`toolbox.sos.backends.solve_program`). Step II's default is
        ``"dsdp"``: its vertex LMIs whole, with DSDP (:mod:`toolbox.sos.lmi`);
        measured 7 s against 102 s for Clarabel's chordal form on the AGV's
        paper route, at a lower certified ρ (docs/benchmarks.md).
    """

    faults: FaultModelSpec = field(default_factory=lambda: FaultModelSpec(h=PLANT_TIME))
    fault_treatment: str = "matched"
    fault_leak: float | tuple | str = AUTO_LEAK
    reference_A: float | list | str = PLANT_TIME  # noqa: N815 - the paper's A_r
    reference_B: float | list | str = PLANT_TIME  # noqa: N815
    virtual_A: float | list | str = PLANT_TIME  # noqa: N815
    Q_T: float | list = 1.0
    Q_E: float | list = 2.0
    R: float | list = 0.01
    rho: float | str = MINIMISE
    lyapunov_degree: int = 2
    scheduling_bounds: dict | None = None
    gain_scheduling: str = AUTO_GAINS
    step1_decay: float | str = PLANT_TIME
    step1_performance: bool = True
    step1_rho: float | None = None
    margin: float = 1e-3
    observer_polish: float | None = 0.1
    observer_objective: str = "least_norm"
    lyapunov_structure: str = "coupled"
    recertify: bool = True
    alternations: int = 0
    alternate: str = "K1"
    observer_disk: tuple | str | None = PLANT_TIME
    feedforward: bool | str = "inversion"
    observer: str = "hinf"
    kalman_noise: dict | None = None
    scales: tuple = (FREE_SCALE,)
    verification_samples: int = 10_000
    seed: int = 0
    backend_step1: str = "clarabel"
    backend_step2: str = "dsdp"
    memberships: str = "independent"
    scaling: str = "auto"
    noise_levels: str | dict = UNIT_NOISE

    def __post_init__(self) -> None:
        _check_noise_levels(self.noise_levels)
        for name, definite in (("Q_T", False), ("Q_E", False), ("R", True)):
            _check_weight(name, getattr(self, name), definite)
        self._check_sizes()
        if self.scaling not in SCALINGS:
            raise SynthesisError(
                f"scaling must be one of {list(SCALINGS)}, got {self.scaling!r}: 'auto' solves "
                "Steps I and II in coordinates normalised from the plant"
            )
        if self.memberships not in MEMBERSHIPS:
            raise SynthesisError(
                f"memberships must be one of {list(MEMBERSHIPS)}, got {self.memberships!r}: "
                "'independent' certifies the loop that runs (plant at x, observer at x̂)"
            )
        if self.lyapunov_degree != 2:
            raise SynthesisError(
                f"lyapunov_degree = {self.lyapunov_degree}: only s = 2 (a constant Lyapunov "
                "Hessian) is implemented"
            )
        if self.gain_scheduling not in (AUTO_GAINS, "pdc", "common", "scheduled"):
            raise SynthesisError(
                "gain_scheduling must be 'auto', 'pdc', 'common' or 'scheduled', got "
                f"{self.gain_scheduling!r}"
            )
        if self.observer_objective not in ("least_norm", "h2", "none"):
            raise SynthesisError(
                "observer_objective must be 'least_norm', 'h2' or 'none', got "
                f"{self.observer_objective!r}"
            )
        if self.lyapunov_structure not in ("diagonal", "coupled"):
            raise SynthesisError("lyapunov_structure must be 'diagonal' (the paper's (27)) or "
                                 f"'coupled', got {self.lyapunov_structure!r}")  # fmt: skip
        if not isinstance(self.recertify, bool):
            raise SynthesisError(f"recertify must be true or false, got {self.recertify!r}")
        if (
            isinstance(self.alternations, bool)
            or not isinstance(self.alternations, int)
            or (self.alternations < 0)
        ):
            raise SynthesisError(f"alternations must be a whole number ≥ 0 (rounds of K₁ and P̄ "
                                 f"in turn), got {self.alternations!r}")  # fmt: skip
        if self.alternate not in ALTERNATE:
            raise SynthesisError(f"alternate must be one of {list(ALTERNATE)} (the gains the "
                                 f"alternation chooses again), got {self.alternate!r}")  # fmt: skip
        if self.observer not in ("hinf", "kalman"):
            raise SynthesisError(f"observer must be 'hinf' or 'kalman', got {self.observer!r}")
        if self.observer == "kalman":
            if not isinstance(self.kalman_noise, dict) or not {"process", "measurement"} <= set(
                self.kalman_noise
            ):
                raise SynthesisError(
                    "observer = 'kalman' needs kalman_noise = {process: [n intensities], "
                    "measurement: [p intensities], q_a, q_s}"
                )
            self.noise  # noqa: B018 - validates the values
        if self.feedforward not in (True, False, "none", "free", "inversion"):
            raise SynthesisError(
                "feedforward must be 'inversion', 'none' or 'free' (or a bool: True is 'free'), "
                f"got {self.feedforward!r}"
            )
        if self.fault_treatment not in ("leak", "matched"):
            raise SynthesisError(
                f"fault_treatment must be 'leak' or 'matched', got {self.fault_treatment!r}"
            )
        if not _valid_leak(self.fault_leak):
            raise SynthesisError(
                f"fault_leak must be {AUTO_LEAK!r}, a number in (0, 1] or a pair (actuator, "
                f"sensor) of them, got {self.fault_leak!r}"
            )
        if self.rho != MINIMISE and (
            isinstance(self.rho, str | bool) or self.rho is None
            or not (math.isfinite(self.rho) and self.rho > 0)
        ):  # fmt: skip
            raise SynthesisError(
                f"rho must be a positive finite number or {MINIMISE!r}, got {self.rho!r}"
            )
        for name in ("step1_decay", "margin"):
            v = getattr(self, name)
            if name == "step1_decay" and v == PLANT_TIME:
                continue
            if isinstance(v, str | bool) or not (math.isfinite(v) and v >= 0):
                raise SynthesisError(
                    f"{name} must be finite and ≥ 0 (or {PLANT_TIME!r}), got {v!r}"
                )
        for name in ("reference_A", "reference_B", "virtual_A", "observer_disk"):
            v = getattr(self, name)
            if isinstance(v, str) and v != PLANT_TIME:
                raise SynthesisError(f"{name} must be numbers or {PLANT_TIME!r}, got {v!r}")
        h = self.faults.h
        if h != PLANT_TIME and (isinstance(h, str | bool) or not (math.isfinite(h) and h > 0)):
            raise SynthesisError(
                f"the smoothing step h must be > 0 s (or {PLANT_TIME!r}), got {h!r}"
            )
        if self.observer_disk is not None and self.observer_disk != PLANT_TIME:
            disk = tuple(self.observer_disk)
            if len(disk) != 2 or not all(math.isfinite(v) and v > 0 for v in disk):
                raise SynthesisError(
                    f"observer_disk must be (q, r) with q, r > 0 (the disk |s + q| < r), got "
                    f"{self.observer_disk}"
                )
        if not self.scales or not all(_valid_scale(c) for c in self.scales):
            raise SynthesisError(
                f"scales must be positive numbers or {FREE_SCALE!r} (c a decision variable of "
                f"Step II), got {self.scales}"
            )

    @property
    def feedforward_mode(self) -> str:
        """:attr:`feedforward` as one of ``"none"``, ``"free"``, ``"inversion"``."""
        if isinstance(self.feedforward, bool):
            return "free" if self.feedforward else "none"
        return self.feedforward

    @property
    def prescribed_rho(self) -> float | None:
        """The prescribed ρ, or None when ρ is minimised."""
        return None if self.rho == MINIMISE else float(self.rho)

    @property
    def leaks(self) -> tuple[float, float]:
        """Leak factors ``(actuator, sensor)``; ``"auto"`` must have been resolved by ``design()``."""
        if isinstance(self.fault_leak, str):
            raise SynthesisError(
                "fault_leak = 'auto' is resolved from the plant by design() "
                "(toolbox.synthesis.resolve.resolve_fault_leak): use the design's parameters, or "
                "give the leak as a number"
            )
        v = np.atleast_1d(np.asarray(self.fault_leak, dtype=float))
        return (float(v[0]), float(v[-1]))

    @property
    def leaky_faults(self) -> FaultModelSpec:
        """The fault models actually used: α and β scaled by :attr:`leaks`."""
        f = self.faults
        la, ls = self.leaks
        return FaultModelSpec(
            alpha=tuple(la * a for a in f.alpha), beta=tuple(ls * b for b in f.beta), h=f.h
        )

    @property
    def noise(self):
        """The :class:`toolbox.synthesis.kalman.KalmanNoise` of :attr:`kalman_noise`."""
        from toolbox.synthesis.kalman import KalmanNoise

        k = self.kalman_noise or {}
        unknown = set(k) - {"process", "measurement", "q_a", "q_s", "startup_q_s", "startup_window"}
        if unknown:
            raise SynthesisError(f"unknown kalman_noise key(s) {sorted(unknown)}")
        try:
            extra = {key: float(k[key]) for key in ("q_a", "q_s", "startup_q_s") if key in k}
            lists = {key: tuple(float(v) for v in k[key]) for key in
                     ("process", "measurement", "startup_window") if key in k}  # fmt: skip
        except (TypeError, ValueError) as exc:
            raise SynthesisError(
                f"kalman_noise: q_a, q_s, startup_q_s must be numbers and process, measurement, "
                f"startup_window lists of numbers ({exc})"
            ) from exc
        return KalmanNoise(**lists, **extra)

    @property
    def time_scaled(self) -> list[str]:
        """The rates and times still to be taken from the plant's time scale (:data:`PLANT_TIME`)."""
        names = [k for k in ("step1_decay", "observer_disk", "reference_A", "reference_B",
                             "virtual_A") if isinstance(getattr(self, k), str)]  # fmt: skip
        return names + (["h"] if isinstance(self.faults.h, str) else [])

    @staticmethod
    def _resolved(name: str, value) -> None:
        if isinstance(value, str):
            raise SynthesisError(
                f"{name} = {value!r} is taken from the plant's time scale by design(); use the "
                "design's parameters, toolbox.synthesis.resolve.model_time(fm, params), or a number"
            )

    def _check_sizes(self) -> None:
        """Counts, seeds, bounds and ρ within what a design can use (a hang otherwise)."""
        n = self.verification_samples
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 1 <= n <= MAX_SAMPLES:
            raise SynthesisError(
                f"verification_samples must be a whole number in [1, {MAX_SAMPLES:.0e}], got {n!r}"
            )
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int | np.integer)
            or not (0 <= self.seed < 2**63)
        ):
            raise SynthesisError(f"seed must be a whole number ≥ 0, got {self.seed!r}")
        if self.rho != MINIMISE and isinstance(self.rho, int | float) and self.rho > MAX_RHO:
            raise SynthesisError(
                f"rho = {self.rho:g} is beyond any certificate's accuracy "
                f"(at most {MAX_RHO:.0e}); give a smaller ρ or 'min'"
            )
        for name, bound in (self.scheduling_bounds or {}).items():
            try:
                lo, hi = (float(b) for b in bound)
            except (TypeError, ValueError):
                raise SynthesisError(
                    f"scheduling_bounds.{name} must be [lo, hi], got {bound!r}"
                ) from None
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise SynthesisError(
                    f"scheduling_bounds.{name} = [{lo:g}, {hi:g}]: need finite lo < hi"
                )

    @property
    def matched(self) -> bool:
        """Whether the actuator fault is compensated through the inputs (``"matched"``)."""
        return self.fault_treatment == "matched"

    def matrices(self, n: int, N: int, m: int, n_fa: int, n_fs: int) -> dict[str, np.ndarray]:
        """Weights and reference matrices at the plant's sizes.

        Parameters
        ----------
        n : int
            Plant states.
        N : int
            Size of x̄.
        m : int
            Inputs.
        n_fa : int
            Actuator faults.
        n_fs : int
            Sensor faults.

        Returns
        -------
        dict[str, ndarray]
            ``A_r, B_r, A_v1, A_v2`` and the weights ``Q_T, Q_E, R``.

        Raises
        ------
        SynthesisError
            On a weight of the wrong size, or a rate still at ``"plant"`` (resolve it with
            :func:`toolbox.synthesis.resolve.model_time`).
        """
        weights = {"Q_T": _diag(self.Q_T, n, "Q_T"), "Q_E": _diag(self.Q_E, N, "Q_E"),
                   "R": _diag(self.R, m, "R")}  # fmt: skip
        for name in ("reference_A", "reference_B", "virtual_A"):
            self._resolved(name, getattr(self, name))
        return {
            "A_r": _diag(self.reference_A, n, "reference_A"),
            "B_r": _diag(self.reference_B, n, "reference_B"),
            "A_v1": _diag(self.virtual_A, n_fa, "virtual_A"),
            "A_v2": _diag(self.virtual_A, n_fs, "virtual_A"),
            **weights,
        }

    @classmethod
    def from_dict(cls, data: dict) -> DesignParameters:
        """Inverse of :meth:`to_dict` (e.g. the ``parameters`` of a design.json).

        Parameters
        ----------
        data : dict
            The form :meth:`to_dict` writes.

        Returns
        -------
        DesignParameters

        Raises
        ------
        SynthesisError
            On an unknown key or a bad value.
        """
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise SynthesisError(
                f"unknown design parameter(s) {sorted(unknown)}; known: {sorted(known)}"
            )
        d = dict(data)
        if "rho" in d and d["rho"] is None:  # design.json before the explicit spec
            d["rho"] = MINIMISE
        d.setdefault("memberships", "shared")  # design.json from before the loop that runs
        d.setdefault("scaling", "none")  # design.json from before automatic scaling
        d.setdefault("noise_levels", UNIT_NOISE)  # design.json from before declared noise levels
        d.setdefault("observer_objective", "none")  # design.json from before the least-norm point
        d.setdefault("lyapunov_structure", "diagonal")  # from before the coupled P̄
        d.setdefault("recertify", False)  # from before the recertified loop
        d.setdefault("alternations", 0)  # from before the alternation
        d.setdefault("alternate", "K1")
        if "faults" in d:
            f = d["faults"]
            d["faults"] = FaultModelSpec(
                alpha=tuple(f["alpha"]),
                beta=tuple(f["beta"]),
                h=f["h"] if f["h"] == PLANT_TIME else float(f["h"]),
            )
        if d.get("scheduling_bounds") is not None:
            d["scheduling_bounds"] = {k: tuple(v) for k, v in d["scheduling_bounds"].items()}
        if isinstance(d.get("fault_leak"), list):
            d["fault_leak"] = tuple(d["fault_leak"])
        for key in ("scales", "observer_disk"):
            if d.get(key) is not None and d[key] != PLANT_TIME:
                d[key] = tuple(d[key])
        return cls(**d)

    def to_dict(self) -> dict:
        """JSON-ready form.

        Returns
        -------
        dict
        """
        d = asdict(self)
        d["faults"] = {
            "alpha": list(self.faults.alpha),
            "beta": list(self.faults.beta),
            "h": self.faults.h,
        }
        if self.scheduling_bounds is not None:
            d["scheduling_bounds"] = {k: list(v) for k, v in self.scheduling_bounds.items()}
        d["scales"] = list(self.scales)
        if isinstance(self.fault_leak, tuple | list):
            d["fault_leak"] = list(self.fault_leak)
        return d
