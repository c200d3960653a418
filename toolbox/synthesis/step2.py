"""Step II of the two-step design, (33)–(35): ``P̄₁, P̄₃, K_{j,2}, L_j = P̄₃⁻¹N_{j,4}`` and ρ.

With Step I fixed (``Y = P̄₂⁻¹``, ``K_{j,1}``) and the scale c on the Step-I
block fixed, the dissipation matrix :func:`toolbox.synthesis.conditions.dissipation_matrix`
is affine in ``P̄₁, P̄₃, K_{j,2}, N_{j,4}, ρ``. Its vertex conditions
(``Γ_kk ⪯ −εI``, ``Γ_ij + Γ_ji ⪯ −εI``) are LMIs. ``c`` multiplies ``K_{j,2}``
in ``c·Y·B̄_i K_{j,2}``, so it is searched outside the convex problem
(:func:`toolbox.synthesis.design.search_scale`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from toolbox.augmented.vertices import AugmentedRules, vertex_conditions
from toolbox.errors import SolverFailureError, SynthesisError
from toolbox.sos import AffinePoly, SOSProgram
from toolbox.sos.affine import affine_from_function
from toolbox.sos.chordal import add_chordal_psd
from toolbox.synthesis.conditions import Weights
from toolbox.synthesis.feedforward import inversion_gains
from toolbox.synthesis.mismatch import JacobianBox
from toolbox.synthesis.parameters import FREE_SCALE
from toolbox.synthesis.step1 import Step1Result, failure_hint, solve_summary
from toolbox.synthesis.vertex_lmis import VertexLMIs, mismatch_channels

__all__ = ["Step2Result", "gamma_cliques", "mismatch_channels", "recertify_start", "solve_step2"]

#: A recertification (``lyapunov_structure="full"``) whose vertex LMIs hold more entries
#: (Σ size²) than this keeps DSDP's verdict instead of Clarabel's check of it: it only improves
#: on a certificate in hand, and on the AGV's default design (ρ minimised) Clarabel had not
#: ended its first iteration after 260 s. The zoo's recertifications stay below it.
RECERTIFY_CHECK_ENTRIES = 20_000


@dataclass
class Step2Result:
    """Outcome of one Step II solve (at a fixed scale c).

    Attributes
    ----------
    feasible : bool
        The solver found a point and its certificate checks out.
    rho : float
        Attenuation level (the minimum found, or the prescribed one).
    c : float
    P1, P3 : ndarray (N, N)
    K2 : ndarray (l_g, m, N)
    K3 : ndarray (l_g, m, n_r) or None
        The feedforward of r (model inversion), None when there is none.
    P12, P22 : ndarray (N_t, N_t) or None
        The coupled tracking block of P̄ (``lyapunov_structure="coupled"``), which then
        replaces c·P̄₂⁻¹; None for the paper's diag(P̄₁, c·P̄₂⁻¹, P̄₃) of (27).
    Pte : ndarray (2N_t, N) or None
        The block of P̄ between the tracking states [x̄_r; x̄] and the error e
        (``lyapunov_structure="full"``, fixed observer gains only); None: P̄ is block
        diagonal between them.
    decisions : dict
        Every named variable of the program at the solution (``P1``, ``rho``, the
        S-procedure multipliers ``tau_k``, ...): a start for a later solve
        (:meth:`toolbox.sos.program.SOSProgram.point`).
    N4, L : ndarray (l_g, N, p)
        ``N_{j,4}`` and ``L_j = P̄₃⁻¹ N_{j,4}``.
    worst_vertex_eigenvalue : float
    summary : dict
    """

    feasible: bool
    rho: float
    c: float
    P1: np.ndarray | None
    P3: np.ndarray | None
    K2: np.ndarray | None
    N4: np.ndarray | None
    L: np.ndarray | None
    worst_vertex_eigenvalue: float
    summary: dict
    K3: np.ndarray | None = None
    P12: np.ndarray | None = None
    P22: np.ndarray | None = None
    Pte: np.ndarray | None = None
    decisions: dict = field(default_factory=dict)

    def lyapunov(self, P2: np.ndarray) -> dict:
        """The blocks of P̄ (:func:`toolbox.synthesis.conditions.lyapunov_matrix`), P2 from Step I."""
        lyap = {"P1": self.P1, "P3": self.P3, "c": self.c, "Y": np.linalg.inv(P2)}
        if self.P22 is not None:
            lyap.update(P12=self.P12, P22=self.P22)
        if self.Pte is not None:
            lyap["Pte"] = self.Pte
        return lyap


def solve_step2(
    rules: AugmentedRules,
    step1: Step1Result,
    weights: Weights,
    c: float | str,
    rho: float | None,
    gain_scheduling: str = "pdc",
    margin: float = 1e-6,
    backend: str = "clarabel",
    chordal: bool = True,
    p3_floor: float = 0.0,
    observer_disk: tuple[float, float] | None = None,
    feedforward: bool | str = False,
    fixed_L: np.ndarray | None = None,
    mismatch: JacobianBox | None = None,
    selection: str = "size",
    lyapunov_structure: str = "diagonal",
    start: Mapping[str, np.ndarray | float] | None = None,
) -> Step2Result:
    """Solve Step II at scale ``c``: minimise ρ (``rho=None``), or, at a fixed ρ, pick the
    observer gains by ``selection``:

    - ``"size"``: the smallest observer gains (``‖N_{g,4}‖ ≤ κ``, κ minimised, with
      ``P̄₃ ⪰ p3_floor·I`` so that ``‖L_g‖ ≤ κ/p3_floor``);
    - ``"h2"``: the smallest guaranteed H2 cost of the estimation error (below);
    - ``"least_norm"``: the least-norm point ``min ‖P̄₃‖²_F + Σ_g ‖N_{g,4}‖²_F``. It is
      strictly convex in (P̄₃, N₄), so the point, and with it every ``L_g = P̄₃⁻¹N_{g,4}``,
      is unique: the min-ρ face is flat in the gains of the channels that do not set ρ,
      and an interior-point solver stops anywhere on it (the same plant in two unit
      systems gave L differing by 1.1·max |L|). Its point lies where the LMIs are
      active, where Clarabel's clique Grams of the chordal split end a round-off below
      zero; the point is kept when the vertex LMIs hold on −Γ(d) itself, the certificate.

    ``lyapunov_structure="coupled"`` decides the whole tracking block of
    ``P̄ = diag([[P̄₁, P̄₁₂], [P̄₁₂ᵀ, P̄₂₂]], P̄₃)`` (``P_t ⪰ εI``) instead of the paper's
    ``diag(P̄₁, c·P̄₂⁻¹, P̄₃)`` of (27): V couples x̄_r and x̄, c is not used (recorded as 1),
    and Γ stays affine because K₁ is fixed and P̄ is block diagonal between the tracking
    states and e. Its Γ pattern is dense (x̄_r meets e and v̄), so the LMIs are whole
    (measured on the AGV's paper route: ρ_min 663.7 against 3319).

    ``lyapunov_structure="full"`` decides P̄ on [x̄_r; x̄; e] whole, the block ``Pte``
    between the tracking states and e included. Γ is then affine in P̄ only when the
    observer gains are fixed (``fixed_L``): P̄L is bilinear otherwise, and it is refused.
    It certifies a loop whose gains are already chosen (:func:`toolbox.synthesis.design`'s
    ``recertify``).

    ``c = "free"`` makes the scale a decision variable (``c ≥ margin``): with
    P̄₂ and K₁ from Step I and K₂ fixed (zero or by inversion), Γ is affine in
    ``c`` because P̄ = diag(P̄₁, c·P̄₂⁻¹, P̄₃) (27) enters (29) linearly, so one
    solve finds the best c instead of a search over a list. With a free K₂ the
    product c·K₂ is bilinear, and ``"free"`` is refused.

    ``observer_disk = (q, r)`` also places the poles of every vertex observer,
    ``Ā_i − L_g C̄_i`` for the single-term conditions (rule i with its own gain
    g at each corner), in the disk ``|s + q| < r`` (a D-region LMI with the
    same P̄₃). It bounds the observer bandwidth and is not part of the H∞
    certificate, which Γ carries alone; the pair terms are left out because
    they only serve the blended H∞ inequality and cost 2.6× the solve time on
    the AGV (measured: 401 s against 152 s, and ρ_min 3339 against 3091).

    ``feedforward="inversion"`` fixes K₂ and K₃ (the feedforward of r) by model
    inversion (:func:`toolbox.synthesis.feedforward.inversion_gains`): Γ carries
    them as data, so ρ is certified for the controller that tracks.
    ``feedforward=False`` (or ``"none"``, the default) fixes ``K_{j,2} = 0``, so the controller
    (14) is ``u = K₁(x̂)(x̂ − x̄_r)``. A free K₂ multiplies x̄_r itself, and with a
    reference that ramps (the AGV's X_r reaches 750 m) any K₂ column on a
    position injects an input that grows with distance. Measured on the AGV:
    min-ρ returns K₂ ≈ K₁ on the plant columns, which makes u ≈ K₁x̂, a
    regulator to the origin that brakes the vehicle to a stop.

    ``fixed_L`` (G, N, p) fixes the observer gains (e.g. Kalman gains,
    :mod:`toolbox.synthesis.kalman`): Γ is then affine in P̄₁, P̄₃, K₂ and ρ alone, the
    disk and the gain bound are not imposed, and Step II minimises ρ for
    those gains (``rho=None``) or, at a given ρ, finds any feasible point.
    With ``fixed_L`` of shape (S, G, N, p), S gain phases (e.g. start-up and
    running gains), every vertex condition is imposed for every
    phase with the same decisions; Γ is affine in L, so any convex blend of
    the phases, even one varying in time, is certified too. The result's L
    is the last phase.

    With ``chordal`` every vertex LMI is split over the cliques of Γ's block
    pattern (:func:`gamma_cliques`), which is exact and much cheaper for
    Clarabel than one large cone. The ``"dsdp"`` backend takes each vertex LMI
    whole (no split, no Gram copies: :mod:`toolbox.sos.lmi`), which is faster
    still and avoids the split's stacked margins (paper's route: ρ 5790 against
    6086, 7 s against 102 s).

    A min-ρ solve that DSDP ends short of its gap tolerance (``DSDP_UNKNOWN``) can
    stop well above the optimum (measured on the zoo's spring: 8.1·10⁴ against
    Clarabel's 4.4·10⁴), and where it stops depends on round-off (the test suspension
    in SI and in cm, kN, ms: 1827.94 and 1829.01). Such a point is a minimum when the
    dual objective of DSDP's own LMI multipliers closes the gap to
    :data:`toolbox.sos.lmi.GAP_ACCEPT` (:func:`toolbox.sos.lmi.duality_gap`; the
    AGV's paper route with the coupled P̄: 663.655 against the dual 663.654). Otherwise
    Clarabel solves the same whole LMIs, not the clique split, whose stacked margins end
    above (1829.14 in both units); it reached 1827.4145 in both, to 2·10⁻⁸. The smaller
    certified ρ is kept.

    ``selection="h2"`` (at a fixed ρ, with free observer gains) picks the gains on the face of
    min-ρ points by their guaranteed H2 cost instead of their size: minimise
    ``trace W`` with ``[[W, C_z], [C_zᵀ, P̄₃]] ⪰ 0`` (``C_zᵀC_z = Q_E``, the
    estimation-error block of Q̃) and, at every vertex condition, the principal
    block of Γ on the estimation error e and the noise and fault-rate channels v̄
    less its Q_E, ``⪯ 0``: ``[[He(P̄₃M) + (Itô, mismatch terms), P̄₃B̃], [·, −ρI]]``,
    M and B̃ the error dynamics and its v̄ input at their weights. Γ ⪯ 0 implies it,
    so the min-ρ point is feasible; it bounds the error covariance of white noise
    v̄ = Sṽ₁ by ρP̄₃⁻¹, hence ``E|C_z e|² ≤ ρ·trace W``. A selection criterion, not part of the certificate,
    which Γ carries alone.

    ``mismatch`` (the Jacobian box of :mod:`toolbox.synthesis.mismatch`)
    certifies the loop that runs: the plant at x, the observer and the
    controller at x̂. The error rows of (19) are then the plant vertex's, with
    the drift and output mismatch ``f(x) − f(x̂) = J e_x`` (J in the box) and
    the input and fault-matrix mismatch as scalar channels
    (:func:`toolbox.synthesis.mismatch.input_channels`), each imposed by the
    S-procedure with one multiplier per channel shared by the LMIs of a gain
    phase (:func:`toolbox.synthesis.conditions.dissipation_matrix`). The gains
    are scheduled on x̂, so every plant vertex meets every gain
    (:func:`toolbox.augmented.vertices.plant_gain_conditions`). None gives
    plant and observer one point (the shared memberships of the printed (19)).

    ``start`` gives values of named decisions (a :attr:`Step2Result.decisions`) at
    which the ``"dsdp"`` backend begins (:func:`toolbox.sos.lmi.dsdp_point`); the
    other backends have no start and ignore it. It changes the solver's path, not
    the program.

    Raises
    ------
    SolverFailureError
        When the solver stops without an answer (infeasibility is reported in
        the result, not raised: the caller searches over c).
    """
    again_args = dict(gain_scheduling=gain_scheduling, margin=margin, backend="clarabel",
                      chordal=True, p3_floor=p3_floor, observer_disk=observer_disk,
                      feedforward=feedforward, fixed_L=fixed_L, mismatch=mismatch,
                      selection=selection, lyapunov_structure=lyapunov_structure)  # fmt: skip
    t0 = time.perf_counter()
    full = lyapunov_structure == "full"
    if full and fixed_L is None:
        raise SynthesisError("Step II: lyapunov_structure = 'full' needs fixed observer gains "
                             "(P̄L is bilinear with free L); use 'coupled'")  # fmt: skip
    coupled = lyapunov_structure in ("coupled", "full")
    # DSDP takes each LMI whole; the coupled P̄ fills Γ's pattern (x_r meets e and v̄)
    chordal = chordal and backend != "dsdp" and not coupled
    n_rules, V, N, m = rules.B.shape
    p = rules.C.shape[2]
    Y = np.linalg.inv(step1.P2)
    t = weights.n_tracked  # N, or n under matched compensation
    prog = SOSProgram(["_"])
    P1 = prog.new_symmetric(t, "P1")
    P3 = prog.new_symmetric(N, "P3")
    n_gain = step1.K1.shape[0]
    mode = {True: "free", False: "none"}.get(feedforward, feedforward)
    K2 = (
        [prog.new_poly(degree=0, shape=(m, t), name=f"K2_{j}") for j in range(n_gain)]
        if mode == "free"
        else None
    )
    inverse = inversion_gains(rules, weights, gain_scheduling) if mode == "inversion" else None
    if c == FREE_SCALE and mode == "free":
        raise SynthesisError(
            "Step II: the scale c cannot be a decision variable with a free K₂ (c·K₂ is "
            "bilinear); give scales as numbers, or feedforward = 'inversion' or 'none'"
        )
    N4 = (
        [prog.new_poly(degree=0, shape=(N, p), name=f"N4_{j}") for j in range(n_gain)]
        if fixed_L is None
        else None
    )
    rho_var = prog.new_scalar("rho") if rho is None else None
    c_var = prog.new_scalar("c") if c == FREE_SCALE and not coupled else None
    P12 = prog.new_poly(degree=0, shape=(t, t), name="P12") if coupled else None
    P22 = prog.new_symmetric(t, "P22") if coupled else None
    Pte = prog.new_poly(degree=0, shape=(2 * t, N), name="Pte") if full else None
    if full:  # P̄ whole: the tracking block and its coupling to e
        P_t = AffinePoly.block([[P1, P12], [P12.T, P22]])
        prog.add_psd(AffinePoly.block([[P_t, Pte], [Pte.T, P3]]), name="P ⪰ εI", margin=margin)
    elif coupled:  # the tracking block of P̄ as a whole, in place of diag(P̄₁, c·P̄₂⁻¹)
        prog.add_psd(AffinePoly.block([[P1, P12], [P12.T, P22]]), name="P_t ⪰ εI", margin=margin)
    else:
        prog.add_psd(P1, name="P1 ⪰ εI", margin=margin)
    prog.add_psd(P3, name="P3 ⪰ εI", margin=margin)
    if c_var is not None:  # Γ is affine in c: P̄ = diag(P̄₁, c·P̄₂⁻¹, P̄₃) with P̄₂ from Step I
        prog.add_psd(c_var, name="c ≥ ε", margin=margin)
    vertex_exprs = []
    gammas = []  # the (fn, names) of each vertex condition, for the H2 selection
    phases = [None] if fixed_L is None else list(_phases(fixed_L))
    lmis = VertexLMIs(rules, weights, gain_scheduling, mismatch, len(phases))
    channels = lmis.channels
    cliques = gamma_cliques(weights, m, feedforward_r=mode == "inversion",
                            n_channels=len(channels),
                            input_channel=any(ch[0] == "B" for ch in channels))  # fmt: skip
    tau = [prog.new_poly(degree=0, shape=(len(channels), 1), name=f"tau_{k}")
           for k in range(len(phases))] if channels else []  # fmt: skip
    for k, terms, label in lmis.labelled():
        phase_L = phases[k]
        names = {"P1": P1, "P3": P3}
        for _i, _v, g in terms:
            if N4 is not None:
                names[f"N4_{g}"] = N4[g]
            if K2 is not None:
                names[f"K2_{g}"] = K2[g]
        if channels:
            names["tau"] = tau[k]
        if rho_var is not None:
            names["rho"] = rho_var
        if c_var is not None:
            names["c"] = c_var
        if coupled:
            names.update(P12=P12, P22=P22)
        if full:
            names["Pte"] = Pte

        def fn(vals, terms=terms, phase_L=phase_L):
            scale = vals["c"][:, 0, 0] if "c" in vals else (1.0 if coupled else c)
            lyap = {"P1": vals["P1"], "P3": vals["P3"], "c": scale, "Y": Y}
            if coupled:
                lyap.update(P12=vals["P12"], P22=vals["P22"])
            if "Pte" in vals:
                lyap["Pte"] = vals["Pte"]
            r = vals["rho"][:, 0, 0] if "rho" in vals else rho
            if inverse is not None:  # model inversion: K₂, K₃ fixed data
                feedforward = {"K2": inverse[0], "K3": inverse[1]}
            else:
                feedforward = {"K2": None if K2 is None else {g: vals[f"K2_{g}"] for *_, g in terms}}
            return lmis.gamma(
                terms, step1.K1, lyap, r, L=phase_L,
                N4=None if phase_L is not None else {g: vals[f"N4_{g}"] for *_, g in terms},
                tau=vals["tau"][..., 0] if channels else None, **feedforward,
            )

        G = affine_from_function(fn, names, prog.n_dec, prog.n)
        if selection == "h2" and k == 0:
            gammas.append((fn, dict(names)))
        if chordal:
            add_chordal_psd(prog, -G, cliques, label, margin)
        else:
            prog.add_psd(-G, name=label, margin=margin)
        vertex_exprs.append(-G)
        if mismatch is None and len(terms) == 1:  # shared: the vertex observer of this LMI
            vertex_exprs += _disk_constraints(prog, rules, terms, N4, P3, observer_disk, margin)
    if mismatch is not None:  # the vertex observers at x̂, once each (not per plant vertex)
        for terms in vertex_conditions(n_rules, V, gain_scheduling)[1]:
            if len(terms) == 1:
                vertex_exprs += _disk_constraints(prog, rules, terms, N4, P3, observer_disk, margin)
    if rho_var is not None:
        prog.minimize(rho_var)
    elif N4 is None:
        pass  # fixed gains at a fixed ρ: a feasibility problem, solved to an interior point
    elif selection == "h2":
        vertex_exprs += _h2_selection(prog, weights, gammas, P3, m, margin)
    elif selection == "least_norm":
        _least_norm(prog, P3, N4, rho)
    else:
        # at a fixed ρ: the smallest observer gains. ‖N_{g,4}‖ ≤ κ with P̄₃ ⪰ p₀I bounds
        # ‖L_g‖ ≤ κ/p₀; min-ρ alone leaves L unbounded (it only costs measurement noise)
        kappa = prog.new_scalar("kappa")
        if p3_floor > 0:
            prog.add_psd(P3 - p3_floor * AffinePoly.identity(N, 1), name="P3 ⪰ p0·I")
        for g, X in enumerate(N4):
            bound = AffinePoly.block(
                [[kappa * AffinePoly.identity(p, 1), X.T], [X, kappa * AffinePoly.identity(N, 1)]]
            )
            prog.add_psd(bound, name=f"‖N4_{g}‖ ≤ κ", margin=margin)
        prog.minimize(kappa)
    build = time.perf_counter() - t0
    warm = {"start": prog.point(start)} if start is not None and backend == "dsdp" else {}
    res = prog.solve(backend=backend, **warm)
    # Clarabel checks DSDP's verdicts, except on a large recertification (see the constant)
    checked = not full or sum(e.shape[0] ** 2 for e in vertex_exprs) <= RECERTIFY_CHECK_ENTRIES
    if backend == "dsdp" and res.status not in ("optimal", "inaccurate") and checked:
        # DSDP gives no certificate of infeasibility, and it can stall where Clarabel does
        # not (seen on the ship at step1_decay 0.03): its verdict is checked by Clarabel
        again = solve_step2(rules, step1, weights, c, rho, **again_args)
        again.summary["fallback_from"] = f"dsdp: {res.solver_status}"
        return again
    summary = solve_summary(res, prog, build)
    memberships = "shared" if mismatch is None else "independent"
    summary["memberships"] = {"mode": memberships, "lmis": len(vertex_exprs),
                              "channels": [list(ch) for ch in channels]}  # fmt: skip
    if res.status == "infeasible":
        summary["c"] = c
        return Step2Result(False, float("inf") if rho is None else rho, c, *([None] * 5),
                           float("nan"), summary)  # fmt: skip
    if res.status not in ("optimal", "inaccurate"):
        # the coupled and the full P̄ have no scale c: another one changes nothing
        where, other = (("c = " + scale_text(c), "another scale (--scales), ") if not coupled
                        else (f"P̄ {lyapunov_structure}", ""))  # fmt: skip
        raise SolverFailureError(
            f"Step II ({where}): the solver stopped with '{res.solver_status}'"
            f"{failure_hint(res)}; try {other}a larger margin or a looser observer disk"
        )
    P3v = res.value(P3)
    if c_var is not None:
        c_value = float(np.squeeze(res.value(c_var)))
    else:
        c_value = 1.0 if coupled else float(c)  # coupled: P̄₂₂ replaces c·P̄₂⁻¹
    summary["c"] = c_value
    summary["lyapunov_structure"] = lyapunov_structure
    if c_var is not None:
        summary["c_decision"] = True
    if inverse is not None:
        K2v = inverse[0]
    elif K2 is None:
        K2v = np.zeros((n_gain, m, N))
    else:
        K2v = np.zeros((n_gain, m, N))  # columns beyond N_t act on virtual states ≡ 0
        K2v[..., :t] = np.stack([np.atleast_2d(res.value(X)) for X in K2])
    L_run = None if fixed_L is None else phases[-1]
    N4v = np.stack([np.atleast_2d(res.value(X)) for X in N4]) if N4 is not None else P3v @ L_run
    worst = max(-float(np.linalg.eigvalsh(res.value(e)).min()) for e in vertex_exprs)
    blocks = (AffinePoly.block([[P1, P12], [P12.T, P22]]), P3) if coupled else (P1, P3)
    if full:
        blocks = (AffinePoly.block([[blocks[0], Pte], [Pte.T, P3]]),)
    lyap_min = min(min(float(np.linalg.eigvalsh(res.value(X)).min()) for X in blocks), c_value)
    # An LMI's certificate is the matrix itself at the returned decisions; with the
    # chordal split the clique Grams certify Σ E_kᵀZ_kE_k and the equations carry
    # round-off, so the decisive check is on −Γ(d) directly.
    summary["vertex_lmis"] = {
        "count": len(vertex_exprs),
        "worst_eigenvalue": worst,
        "min_lyapunov_eigenvalue": lyap_min,
        "holds": bool(worst < 0 and lyap_min > 0),
    }
    summary["certificate"]["holds_on_gram_constraints"] = all(
        c.holds for c in res.verify().checks if c.kind == "sos"
    )
    grams = summary["certificate"]["holds_on_gram_constraints"] or selection == "least_norm"
    out = Step2Result(
        feasible=bool(worst < 0 and lyap_min > 0 and grams),
        rho=float(res.value(rho_var)) if rho_var is not None else float(rho),
        c=c_value,
        P1=res.value(P1),
        P3=P3v,
        K2=K2v,
        N4=N4v,
        L=np.linalg.solve(P3v, N4v) if fixed_L is None else L_run,
        worst_vertex_eigenvalue=worst,
        summary=summary,
        K3=None if inverse is None else inverse[1],
        P12=np.atleast_2d(res.value(P12)) if coupled else None,
        P22=np.atleast_2d(res.value(P22)) if coupled else None,
        Pte=np.atleast_2d(res.value(Pte)) if full else None,
        decisions={v.name: np.atleast_2d(res.value(v.expr)) for v in prog.variables},
    )
    if backend == "dsdp" and rho is None and res.status == "inaccurate" and not checked:
        out.summary["clarabel_check"] = "skipped: a recertification above RECERTIFY_CHECK_ENTRIES"
    elif backend == "dsdp" and rho is None and res.status == "inaccurate":
        # a gap DSDP's multipliers do not close: the same whole LMIs (the clique split's
        # stacked margins would end above DSDP's point)
        again = solve_step2(rules, step1, weights, c, rho, **{**again_args, "chordal": False})
        if again.feasible and (not out.feasible or again.rho < out.rho):
            again.summary["fallback_from"] = f"dsdp: {res.solver_status}, ρ {out.rho:.6g}"
            return again
    return out


def recertify_start(s1: Step1Result, s2: Step2Result) -> dict[str, np.ndarray]:
    """A certificate as a point of the recertification (P̄ whole): a feasible start.

    Its P̄ is the whole P̄ with the blocks it fixes: P̄₁₂ = 0 and P̄₂₂ = c·P̄₂⁻¹ for the
    paper's diag(P̄₁, c·P̄₂⁻¹, P̄₃) of (27), and P̄_te = 0 unless it has one (a recertified
    P̄, as the alternation's rounds begin at); ρ and the S-procedure multipliers are its own.
    """
    t = s2.P1.shape[0]
    start = {k: v for k, v in s2.decisions.items() if k.startswith("tau_")}
    start["rho"] = s2.rho  # also where ρ was data (a polish at a fixed ρ)
    start["P1"], start["P3"] = s2.P1, s2.P3
    start["P12"] = np.zeros((t, t)) if s2.P12 is None else s2.P12
    start["P22"] = s2.c * np.linalg.inv(s1.P2) if s2.P22 is None else s2.P22
    start["Pte"] = np.zeros((2 * t, s2.P3.shape[0])) if s2.Pte is None else s2.Pte
    return start


def scale_text(c: float | str) -> str:
    """``3`` or ``free`` for logs and messages."""
    return c if isinstance(c, str) else f"{c:g}"


def _phases(fixed_L) -> np.ndarray:
    """Fixed observer gains as phases (S, G, N, p)."""
    L = np.asarray(fixed_L, dtype=float)
    if L.ndim == 3:
        return L[None]
    if L.ndim != 4:
        raise SynthesisError(f"fixed_L must be (G, N, p) or (S, G, N, p), got shape {L.shape}")
    return L


def gamma_cliques(
    w: Weights,
    m: int,
    feedforward_r: bool = False,
    n_channels: int = 0,
    input_channel: bool = False,
) -> list[np.ndarray]:
    """Maximal cliques of Γ's pattern on the reference subspace, running-intersection order.

    Blocks ``[x_r, x̄, e, u, v̄, r]``: r meets only x_r; x_r meets x̄ and u; e
    meets x̄, u and v̄ (the error dynamics do not see x̄_r or r). Cliques:
    ``{x_r, r}``, ``{x_r, x̄, u}``, ``{x̄, e, u}``, ``{x̄, e, v̄}``. With a
    feedforward of r (``feedforward_r``), r meets x̄ and u too: the first two
    cliques merge into ``{x_r, x̄, u, r}``. The ``n_channels`` rows of the
    mismatch channels (:mod:`toolbox.synthesis.mismatch`) meet the error rows:
    they join ``{x̄, e, v̄}``. An input channel (``input_channel``) takes u,
    which sees x_r, x̄, e (and r with a feedforward): e joins the clique of x_r.
    """
    start = _gamma_blocks(w, m, n_channels)
    groups = (("xr", "r"), ("xr", "x", "u"), ("x", "e", "u"), ("x", "e", "v"))
    if feedforward_r:
        groups = (("xr", "x", "u", "r"), ("x", "e", "u"), ("x", "e", "v"))
    if input_channel:
        groups = ((("xr", "x", "e", "u", "r"),) if feedforward_r
                  else (("xr", "r"), ("xr", "x", "e", "u"))) + (("x", "e", "v"),)  # fmt: skip
    groups = (*groups[:-1], (*groups[-1], "w"))
    return [np.concatenate([start[k] for k in g]) for g in groups]


def _gamma_blocks(w: Weights, m: int, n_channels: int = 0) -> dict[str, np.ndarray]:
    """Indices of the blocks ``x_r, x̄, e, u, v̄, r, w`` of Γ on the reference subspace."""
    t = w.n_tracked
    nr = t if w.n_reference is None else w.n_reference
    nv, nrc = w.D1.shape[1], w.Br.shape[1]
    sizes = {"xr": nr, "x": t, "e": w.N, "u": m, "v": nv, "r": nrc, "w": n_channels}
    start, off = {}, 0
    for k, n in sizes.items():
        start[k] = np.arange(off, off + n)
        off += n
    return start


def _disk_constraints(prog, rules, terms, N4, P3, observer_disk, margin) -> list:
    """The D-region LMI of the vertex observer of a single-term condition, if a disk is set."""
    if observer_disk is None or N4 is None:
        return []
    ((j, w, g),) = terms

    def disk_fn(vals):
        return _disk(rules.A[j, w], rules.C[j, w], vals["P3"], vals[f"N4_{g}"], *observer_disk)

    Dm = affine_from_function(disk_fn, {"P3": P3, f"N4_{g}": N4[g]}, prog.n_dec, prog.n)
    prog.add_psd(-Dm, name=f"disk [rule {j}, corner {w}, gain {g}]", margin=margin)
    return [-Dm]


def _h2_selection(prog, weights, gammas, P3, m: int, margin: float) -> list:
    """The H2 selection of ``h2=True`` (:func:`solve_step2`): its LMIs, and ``min trace W``.

    ``gammas`` are the ``(fn, names)`` of the vertex conditions: each gives Γ, whose
    principal block on the estimation error and the noise and fault-rate channels,
    less Q_E, is the H2 condition (so Γ ⪯ 0 implies it).
    """
    N = P3.shape[0]
    size = weights.Q.shape[0]  # x̃ = [x̄_r; x̄; e]
    nv = weights.D1.shape[1]  # v̄ = [v; δ̄; n]
    virtual = 0 if weights.n_reference is None else weights.n_tracked - weights.n_reference
    idx = np.r_[size - N : size, size + m : size + m + nv] - virtual  # on_reference_subspace
    QE = np.zeros((idx.size, idx.size))
    QE[:N, :N] = weights.Q[-N:, -N:]
    lam, vec = np.linalg.eigh(QE[:N, :N])
    Cz = (vec * np.sqrt(np.clip(lam, 0.0, None))).T  # C_zᵀC_z = Q_E
    W = prog.new_symmetric(N, "W")
    cost = AffinePoly.block([[W, AffinePoly.constant(Cz, 1)], [AffinePoly.constant(Cz.T, 1), P3]])
    prog.add_psd(cost, name="[[W, C_z], [C_zᵀ, P3]] ⪰ 0")
    out = []
    for k, (fn, names) in enumerate(gammas):

        def block(vals, fn=fn):
            return fn(vals)[..., idx[:, None], idx[None, :]] - QE

        H = affine_from_function(block, names, prog.n_dec, prog.n)
        prog.add_psd(-H, name=f"H2 of condition {k}", margin=margin)
        out.append(-H)
    prog.minimize(sum((W[i, i] for i in range(1, N)), W[0, 0]))  # trace W
    return out


def _least_norm(prog, P3, N4, rho: float) -> None:
    """``min (‖P̄₃‖²_F + Σ_g ‖N_{g,4}‖²_F) / ρ`` (``selection="least_norm"`` of
    :func:`solve_step2`), one epigraph ``[[t_k, vₖᵀ], [vₖ, I]] ⪰ 0`` per column vₖ of P̄₃ and
    of every N_{g,4}: small blocks (one block of all the gains exhausted the memory on the
    AGV). P̄ grows about like ρ, so the division keeps the objective near one for every plant
    (with ρ from the data, not from the min-ρ point, which is not unique)."""
    cols = [P3[:, j] for j in range(P3.shape[1])]
    cols += [X[:, j] for X in N4 for j in range(X.shape[1])]
    total = None
    for k, v in enumerate(cols):
        t = prog.new_scalar(f"t_{k}")
        v = v * (1 / np.sqrt(rho))
        prog.add_psd(AffinePoly.block([[t, v.T], [v, AffinePoly.identity(v.shape[0], t.nvars)]]),
                     name=f"|column {k}|² ≤ t_{k}")  # fmt: skip
        total = t if total is None else total + t
    prog.minimize(total)


def _disk(A, C, P3, N4, q: float, r: float) -> np.ndarray:
    """D-region LMI of the disk ``|s + q| < r`` for ``Ā − L C̄`` with ``P̄₃L = N₄``."""
    PM = P3 @ A - N4 @ C
    top = np.concatenate([-r * P3, q * P3 + PM], axis=-1)
    bottom = np.concatenate([q * P3 + np.swapaxes(PM, -1, -2), -r * P3], axis=-1)
    return np.concatenate([top, bottom], axis=-2)
