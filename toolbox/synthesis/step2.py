"""Step II of the two-step design, (33)–(35): ``P̄₁, P̄₃, K_{j,2}, L_j = P̄₃⁻¹N_{j,4}`` and ρ.

With Step I fixed (``Y = P̄₂⁻¹``, ``K_{j,1}``) and the scale c on the Step-I
block fixed, the dissipation matrix :func:`toolbox.synthesis.conditions.dissipation_matrix`
is affine in ``P̄₁, P̄₃, K_{j,2}, N_{j,4}, ρ``. Its vertex conditions
(``Γ_kk ⪯ −εI``, ``Γ_ij + Γ_ji ⪯ −εI``) are LMIs. ``c`` multiplies ``K_{j,2}``
in ``c·Y·B̄_i K_{j,2}``, so it is searched outside the convex problem
(:func:`toolbox.synthesis.design.search_scale`).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from toolbox.augmented.vertices import AugmentedRules, vertex_conditions
from toolbox.errors import SolverFailureError, SynthesisError
from toolbox.sos import AffinePoly, Fallback, SOSProgram, WorkingSet
from toolbox.sos.affine import affine_from_function
from toolbox.sos.chordal import add_chordal_psd
from toolbox.synthesis.conditions import Weights
from toolbox.synthesis.feedforward import inversion_gains
from toolbox.synthesis.mismatch import JacobianBox
from toolbox.synthesis.parameters import FREE_SCALE
from toolbox.synthesis.step1 import Step1Result, failure_hint, solve_summary
from toolbox.synthesis.vertex_lmis import VertexLMIs, mismatch_channels

__all__ = [
    "Step2Options",
    "Step2Program",
    "Step2Result",
    "build_step2",
    "gamma_cliques",
    "mismatch_channels",
    "recertify_start",
    "solve_posed",
    "solve_step2",
]

#: A recertification (``lyapunov_structure="full"``), or a program solved by constraint
#: generation, whose vertex LMIs hold more entries (Σ size²) than this keeps DSDP's verdict
#: instead of Clarabel's check of it on every LMI at once: it only improves on a certificate in
#: hand, and on the AGV's default design (ρ minimised) Clarabel had not ended its first
#: iteration after 260 s; on the AGV's loop that runs in its frame (219 LMIs) it held 16 GB.
#: The zoo's programs stay below it or are not generated.
RECERTIFY_CHECK_ENTRIES = 20_000
#: ``working_set = "auto"``: a Step II over at least this many vertex LMIs (a minimum of ρ, or
#: the polish or check at a prescribed ρ) is solved by constraint generation over them (DSDP
#: only; docs/benchmarks.md, "Constraint generation": on the AGV's 144 of the default design 12
#: are active at the optimum; on the paper's route, 42 with 30 active, the working set was
#: slower than the whole).
WORKING_SET_MIN_LMIS = 100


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
        """The blocks of P̄ (:func:`toolbox.synthesis.conditions.lyapunov_matrix`), P2 from Step I.

        Parameters
        ----------
        P2 : ndarray
            P̄₂ of Step I.

        Returns
        -------
        dict
        """
        lyap = {"P1": self.P1, "P3": self.P3, "c": self.c, "Y": np.linalg.inv(P2)}
        if self.P22 is not None:
            lyap.update(P12=self.P12, P22=self.P22)
        if self.Pte is not None:
            lyap["Pte"] = self.Pte
        return lyap


@dataclass(frozen=True)
class Step2Options:
    """How Step II is posed (:func:`solve_step2`); vary it with :func:`dataclasses.replace`.

    Attributes
    ----------
    c : float or "free"
        The scale of P̄₂⁻¹ in P̄ = diag(P̄₁, c·P̄₂⁻¹, P̄₃) (27), or a decision.
    rho : float or None
        A prescribed ρ, or None to minimise it.
    gain_scheduling : str
        ``"pdc"``, ``"common"`` or ``"scheduled"``.
    margin : float
        ε of ``Γ ⪯ −εI`` and ``P̄ ⪰ εI``.
    backend : str
        The SOS backend (``"clarabel"``, ``"dsdp"``, ...).
    chordal : bool
        Split each vertex LMI over the cliques of Γ's pattern (Clarabel only).
    p3_floor : float
        ``P̄₃ ⪰ p3_floor·I`` of the smallest-gain selection.
    observer_disk : (q, r) or None
        Place the vertex observers' poles in ``|s + q| < r``.
    feedforward : bool or str
        K₂: ``"none"`` (False, K₂ = 0), ``"free"`` (True) or ``"inversion"`` (K₂, K₃ fixed).
    fixed_L : ndarray or None
        Observer gains (G, N, p) or phases of them (S, G, N, p); None: Step II decides L.
    mismatch : JacobianBox or None
        The loop that runs (plant at x, observer and controller at x̂).
    selection : str
        At a fixed ρ with free L: ``"size"``, ``"h2"`` or ``"least_norm"``.
    lyapunov_structure : str
        ``"diagonal"`` (27), ``"coupled"`` or ``"full"`` (fixed L only).
    working_set : str
        Constraint generation over the vertex conditions (:mod:`toolbox.sos.working_set`):
        ``"auto"`` (:data:`WORKING_SET_MIN_LMIS` vertex LMIs or more),
        ``"on"`` or ``"off"``; DSDP only. The answer is the whole program's either way.
    """

    c: float | str
    rho: float | None
    gain_scheduling: str = "pdc"
    margin: float = 1e-6
    backend: str = "clarabel"
    chordal: bool = True
    p3_floor: float = 0.0
    observer_disk: tuple[float, float] | None = None
    feedforward: bool | str = False
    fixed_L: np.ndarray | None = None  # noqa: N815 - the paper's L
    mismatch: JacobianBox | None = None
    selection: str = "size"
    lyapunov_structure: str = "diagonal"
    working_set: str = "auto"

    def __post_init__(self) -> None:
        if self.working_set not in ("auto", "on", "off"):
            raise SynthesisError(f"Step II: working_set must be 'auto', 'on' or 'off', got "
                                 f"{self.working_set!r}")  # fmt: skip

    @property
    def feedforward_mode(self) -> str:
        """``"none"``, ``"free"`` or ``"inversion"``."""
        return {True: "free", False: "none"}.get(self.feedforward, self.feedforward)

    @property
    def full(self) -> bool:
        """P̄ decided whole on [x̄_r; x̄; e]."""
        return self.lyapunov_structure == "full"

    @property
    def coupled(self) -> bool:
        """The tracking block of P̄ decided whole (``"coupled"`` or ``"full"``)."""
        return self.lyapunov_structure in ("coupled", "full")

    @property
    def split(self) -> bool:
        """The clique split of the vertex LMIs in use: DSDP takes each LMI whole, and the
        coupled P̄ fills Γ's pattern (x̄_r meets e and v̄)."""
        return self.chordal and self.backend != "dsdp" and not self.coupled

    def phases(self) -> list:
        """The fixed observer gains per phase, or ``[None]`` (Step II decides L).

        Returns
        -------
        list
        """
        return [None] if self.fixed_L is None else list(_phases(self.fixed_L))


@dataclass
class Step2Program:
    """Step II's SOS program and the handles of its decisions (:func:`build_step2`).

    Attributes
    ----------
    prog : SOSProgram
    options : Step2Options
    lmis : VertexLMIs
        The vertex conditions and their Γ.
    P1, P3, P12, P22, Pte
        The blocks of P̄ (P12, P22 with the coupled P̄, Pte with the full one, else None).
    K2, N4 : list or None
        A free K₂ and N₄ = P̄₃L per gain index (None when fixed).
    rho, c
        ρ and c when they are decisions, else None.
    tau : list
        The S-procedure multipliers per observer-gain phase.
    inverse : (K2, K3) or None
        The model-inversion feedforward, fixed data.
    vertex_exprs : list
        −Γ of every vertex condition and the observer-disk LMIs, checked at the answer.
    vertex_labels : list of str
        The names of the vertex conditions' constraints (whole, not split over cliques).
    disk_labels : list of str
        The names of the vertex observers' disk LMIs; generated with the vertex conditions,
        while only those count towards :data:`WORKING_SET_MIN_LMIS`.
    gammas : list
        ``(fn, names)`` of the vertex conditions of phase 0 (the H2 selection).
    build_seconds : float
    """

    prog: SOSProgram
    options: Step2Options
    lmis: VertexLMIs
    P1: AffinePoly
    P3: AffinePoly
    K2: list | None
    N4: list | None
    rho: AffinePoly | None
    c: AffinePoly | None
    P12: AffinePoly | None
    P22: AffinePoly | None
    Pte: AffinePoly | None
    tau: list = field(default_factory=list)
    inverse: tuple | None = None
    vertex_exprs: list = field(default_factory=list)
    vertex_labels: list = field(default_factory=list)
    disk_labels: list = field(default_factory=list)
    gammas: list = field(default_factory=list)
    build_seconds: float = 0.0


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
    """Solve Step II, (33)–(35): Γ ⪯ −εI of (30) at every vertex condition, P̄ ⪰ εI.

    At scale ``c`` it minimises ρ (``rho=None``), or at a fixed ρ picks the observer gains
    by ``selection``. What each option imposes, and the measurements behind the defaults,
    are in docs/synthesis.md ("Step II's options").

    Parameters
    ----------
    rules : AugmentedRules
        The augmented rule matrices (8) at the scheduling corners.
    step1 : Step1Result
        P̄₂ and K₁ of Step I (31)–(32).
    weights : Weights
        The performance data of (15).
    c, rho, gain_scheduling, margin, backend, chordal, p3_floor
        The problem: see :class:`Step2Options`.
    observer_disk, feedforward, fixed_L, mismatch, selection, lyapunov_structure
        The problem: see :class:`Step2Options`.
    start : mapping, optional
        Values of named decisions (a :attr:`Step2Result.decisions`) at which the ``"dsdp"``
        backend begins; it changes the solver's path, not the program.

    Returns
    -------
    Step2Result
        Infeasibility is reported here (``feasible`` False), not raised: the caller
        searches over c.

    Raises
    ------
    SynthesisError
        A combination that is not affine in the decisions (``"full"`` with free L, a free
        c with a free K₂).
    SolverFailureError
        When the solver stops without an answer.
    """
    opts = Step2Options(c, rho, gain_scheduling, margin, backend, chordal, p3_floor,
                        observer_disk, feedforward, fixed_L, mismatch, selection,
                        lyapunov_structure)  # fmt: skip
    return solve_posed(rules, step1, weights, opts, start)


def solve_posed(rules: AugmentedRules, step1: Step1Result, weights: Weights, opts: Step2Options,
                start: Mapping[str, np.ndarray | float] | None = None) -> Step2Result:  # fmt: skip
    """Step II as ``opts`` poses it (:func:`solve_step2`): built, solved and read back, with
    DSDP's verdicts checked by Clarabel (an unfinished or failed DSDP solve is solved again
    with the whole LMIs, and the smaller certified ρ is kept).

    Parameters
    ----------
    rules, step1, weights
        As for :func:`solve_step2`.
    opts : Step2Options
    start : mapping, optional
        Where the ``"dsdp"`` backend begins.

    Returns
    -------
    Step2Result
    """
    return _solved(rules, step1, weights, opts, start)


def _solved(rules: AugmentedRules, step1: Step1Result, weights: Weights, opts: Step2Options,
            start: Mapping[str, np.ndarray | float] | None = None) -> Step2Result:  # fmt: skip
    """The body of :func:`solve_posed`."""
    program = build_step2(rules, step1, weights, opts)
    built = {id(program.prog): program}
    settings = (
        {"start": program.prog.point(start)} if start is not None and opts.backend == "dsdp" else {}
    )
    generated = _generates(program)
    if generated:
        settings["working_set"] = WorkingSet(frozenset(program.vertex_labels + program.disk_labels))
    # Clarabel checks DSDP's minima, except on a large recertification or working set (the
    # constant): its check solves every LMI at once, which is what the working set avoids
    entries = sum(e.shape[0] ** 2 for e in program.vertex_exprs)
    checked = not (opts.full or generated) or entries <= RECERTIFY_CHECK_ENTRIES
    fallbacks = ()
    if opts.backend == "dsdp" and (checked or not opts.full):  # a failure is always checked
        fallbacks = _fallbacks(rules, step1, weights, opts, built, minimum=checked)
    res = program.prog.solve(backend=opts.backend, fallback=fallbacks, **settings)
    out = _result(built[id(res.prog)], res, step1)
    if res.fallback_from is not None:
        out.summary["fallback_from"] = res.fallback_from
    elif opts.backend == "dsdp" and opts.rho is None and res.status == "inaccurate" and not checked:
        out.summary["clarabel_check"] = "skipped: above RECERTIFY_CHECK_ENTRIES"
    return out


def _generates(program: Step2Program) -> bool:
    """Whether Step II is solved by constraint generation over its vertex conditions."""
    opts = program.options
    if opts.backend != "dsdp" or opts.working_set == "off" or not program.vertex_labels:
        return False
    return opts.working_set == "on" or len(program.vertex_labels) >= WORKING_SET_MIN_LMIS


def _fallbacks(rules, step1, weights, opts: Step2Options, built: dict,
               minimum: bool = True) -> tuple[Fallback, ...]:  # fmt: skip
    """Step II's policy on a DSDP answer: Clarabel checks its verdicts.

    DSDP gives no certificate of infeasibility, and it can stall where Clarabel does not (seen
    on the ship at step1_decay 0.03): a failed or infeasible answer is solved again by Clarabel.
    A gap DSDP's multipliers do not close, when ρ is minimised: the same whole LMIs (the clique
    split's stacked margins would end above DSDP's point), kept when it certifies a lower ρ;
    not with ``minimum`` False (a large working set, whose point is to avoid the whole LMIs).
    """

    def variant(**changes):
        def make():
            program = build_step2(
                rules, step1, weights, replace(opts, backend="clarabel", **changes)
            )
            built[id(program.prog)] = program
            return program.prog

        return make

    def lower(first, second) -> bool:
        a, b = (_result(built[id(r.prog)], r, step1) for r in (first, second))
        return b.feasible and (not a.feasible or b.rho < a.rho)

    checks = [Fallback("clarabel", when=("infeasible", "failed"), keep="always",
                       program=variant(chordal=True))]  # fmt: skip
    if opts.rho is None and minimum:
        checks.append(Fallback("clarabel", when=("inaccurate", "uncertified"), keep=lower,
                               program=variant(chordal=False),
                               label=lambda r: f"dsdp: {r.solver_status}, ρ {r.objective:.6g}"))  # fmt: skip
    return tuple(checks)


def build_step2(rules: AugmentedRules, step1: Step1Result, weights: Weights,
                opts: Step2Options) -> Step2Program:  # fmt: skip
    """The SOS program of Step II, (33)–(35), for :func:`solve_step2` (not solved).

    Parameters
    ----------
    rules : AugmentedRules
        The augmented vertex models (8).
    step1 : Step1Result
        Step I's answer (31)–(32).
    weights : Weights
        The design's weights of (15).
    opts : Step2Options
        How Step II is posed.

    Returns
    -------
    Step2Program
        The program and its decisions' handles.

    Raises
    ------
    SynthesisError
        A combination that is not affine in the decisions.
    """
    t0 = time.perf_counter()
    if opts.full and opts.fixed_L is None:
        raise SynthesisError("Step II: lyapunov_structure = 'full' needs fixed observer gains "
                             "(P̄L is bilinear with free L); use 'coupled'")  # fmt: skip
    program = _decisions(rules, step1, weights, opts)
    _lyapunov_bounds(program)
    _vertex_constraints(program, rules, step1, weights)
    _objective(program, weights, rules.C.shape[2], rules.B.shape[3])
    program.build_seconds = time.perf_counter() - t0
    return program


def _decisions(rules, step1, weights, opts: Step2Options) -> Step2Program:
    """The decision variables of Step II, in the order the program has always declared them."""
    _n_rules, _V, N, m = rules.B.shape
    p = rules.C.shape[2]
    t = weights.n_tracked  # N, or n under matched compensation
    n_gain = step1.K1.shape[0]
    mode = opts.feedforward_mode
    prog = SOSProgram(["_"])
    P1 = prog.new_symmetric(t, "P1")
    P3 = prog.new_symmetric(N, "P3")
    K2 = ([prog.new_poly(degree=0, shape=(m, t), name=f"K2_{j}") for j in range(n_gain)]
          if mode == "free" else None)  # fmt: skip
    inverse = inversion_gains(rules, weights, opts.gain_scheduling) if mode == "inversion" else None
    if opts.c == FREE_SCALE and mode == "free":
        raise SynthesisError(
            "Step II: the scale c cannot be a decision variable with a free K₂ (c·K₂ is "
            "bilinear); give scales as numbers, or feedforward = 'inversion' or 'none'"
        )
    N4 = ([prog.new_poly(degree=0, shape=(N, p), name=f"N4_{j}") for j in range(n_gain)]
          if opts.fixed_L is None else None)  # fmt: skip
    rho_var = prog.new_scalar("rho") if opts.rho is None else None
    c_var = prog.new_scalar("c") if opts.c == FREE_SCALE and not opts.coupled else None
    P12 = prog.new_poly(degree=0, shape=(t, t), name="P12") if opts.coupled else None
    P22 = prog.new_symmetric(t, "P22") if opts.coupled else None
    Pte = prog.new_poly(degree=0, shape=(2 * t, N), name="Pte") if opts.full else None
    lmis = VertexLMIs(rules, weights, opts.gain_scheduling, opts.mismatch, len(opts.phases()))
    return Step2Program(prog, opts, lmis, P1, P3, K2, N4, rho_var, c_var, P12, P22, Pte,
                        inverse=inverse)  # fmt: skip


def _lyapunov_bounds(s: Step2Program) -> None:
    """P̄ ⪰ εI on its decided blocks (27), and c ≥ ε when c is a decision."""
    prog, margin = s.prog, s.options.margin
    if s.options.full:  # P̄ whole: the tracking block and its coupling to e
        P_t = AffinePoly.block([[s.P1, s.P12], [s.P12.T, s.P22]])
        prog.add_psd(AffinePoly.block([[P_t, s.Pte], [s.Pte.T, s.P3]]), name="P ⪰ εI",
                     margin=margin)  # fmt: skip
    elif s.options.coupled:  # the tracking block of P̄ as a whole, in place of diag(P̄₁, c·P̄₂⁻¹)
        prog.add_psd(AffinePoly.block([[s.P1, s.P12], [s.P12.T, s.P22]]), name="P_t ⪰ εI",
                     margin=margin)  # fmt: skip
    else:
        prog.add_psd(s.P1, name="P1 ⪰ εI", margin=margin)
    prog.add_psd(s.P3, name="P3 ⪰ εI", margin=margin)
    if s.c is not None:  # Γ is affine in c: P̄ = diag(P̄₁, c·P̄₂⁻¹, P̄₃) with P̄₂ from Step I
        prog.add_psd(s.c, name="c ≥ ε", margin=margin)


def _vertex_constraints(s: Step2Program, rules, step1, weights) -> None:
    """Γ ⪯ −εI at every vertex condition and phase (whole, or over Γ's cliques), and the
    observer-disk LMIs of the vertex observers."""
    opts, prog, lmis = s.options, s.prog, s.lmis
    channels, phases = lmis.channels, opts.phases()
    m = rules.B.shape[3]
    cliques = gamma_cliques(weights, m, feedforward_r=opts.feedforward_mode == "inversion",
                            n_channels=len(channels),
                            input_channel=any(ch[0] == "B" for ch in channels))  # fmt: skip
    s.tau = [prog.new_poly(degree=0, shape=(len(channels), 1), name=f"tau_{k}")
             for k in range(len(phases))] if channels else []  # fmt: skip
    Y = np.linalg.inv(step1.P2)
    for k, terms, label in lmis.labelled():
        names = _condition_names(s, terms, k)
        fn = functools.partial(_condition_gamma, s, step1.K1, Y, terms, phases[k])
        G = affine_from_function(fn, names, prog.n_dec, prog.n)
        if opts.selection == "h2" and k == 0:
            s.gammas.append((fn, dict(names)))
        if opts.split:
            add_chordal_psd(prog, -G, cliques, label, opts.margin)
        else:
            prog.add_psd(-G, name=label, margin=opts.margin)
            s.vertex_labels.append(label)
        s.vertex_exprs.append(-G)
        if opts.mismatch is None and len(terms) == 1:  # shared: the vertex observer of this LMI
            _disk_constraints(s, rules, terms)
    if opts.mismatch is not None:  # the vertex observers at x̂, once each (not per plant vertex)
        n_rules, V = rules.B.shape[:2]
        for terms in vertex_conditions(n_rules, V, opts.gain_scheduling)[1]:
            if len(terms) == 1:
                _disk_constraints(s, rules, terms)


def _condition_names(s: Step2Program, terms, k: int) -> dict:
    """The decisions Γ of one vertex condition (phase k) depends on, by name."""
    names = {"P1": s.P1, "P3": s.P3}
    for _i, _v, g in terms:
        if s.N4 is not None:
            names[f"N4_{g}"] = s.N4[g]
        if s.K2 is not None:
            names[f"K2_{g}"] = s.K2[g]
    if s.tau:
        names["tau"] = s.tau[k]
    if s.rho is not None:
        names["rho"] = s.rho
    if s.c is not None:
        names["c"] = s.c
    if s.options.coupled:
        names.update(P12=s.P12, P22=s.P22)
    if s.options.full:
        names["Pte"] = s.Pte
    return names


def _condition_gamma(s: Step2Program, K1, Y, terms, phase_L, vals) -> np.ndarray:
    """Γ of one vertex condition at decision values ``vals`` (batched, as
    :func:`toolbox.sos.affine.affine_from_function` gives them)."""
    opts = s.options
    scale = vals["c"][:, 0, 0] if "c" in vals else (1.0 if opts.coupled else opts.c)
    lyap = {"P1": vals["P1"], "P3": vals["P3"], "c": scale, "Y": Y}
    if opts.coupled:
        lyap.update(P12=vals["P12"], P22=vals["P22"])
    if "Pte" in vals:
        lyap["Pte"] = vals["Pte"]
    r = vals["rho"][:, 0, 0] if "rho" in vals else opts.rho
    if s.inverse is not None:  # model inversion: K₂, K₃ fixed data
        feedforward = {"K2": s.inverse[0], "K3": s.inverse[1]}
    else:
        feedforward = {"K2": None if s.K2 is None else {g: vals[f"K2_{g}"] for *_, g in terms}}
    return s.lmis.gamma(
        terms,
        K1,
        lyap,
        r,
        L=phase_L,
        N4=None if phase_L is not None else {g: vals[f"N4_{g}"] for *_, g in terms},
        tau=vals["tau"][..., 0] if s.lmis.channels else None,
        **feedforward,
    )


def _objective(s: Step2Program, weights: Weights, p: int, m: int) -> None:
    """min ρ; or at a fixed ρ, the observer gains' selection (none with fixed gains)."""
    opts, prog, P3, N4 = s.options, s.prog, s.P3, s.N4
    if s.rho is not None:
        prog.minimize(s.rho)
    elif N4 is None:
        pass  # fixed gains at a fixed ρ: a feasibility problem, solved to an interior point
    elif opts.selection == "h2":
        s.vertex_exprs += _h2_selection(prog, weights, s.gammas, P3, m, opts.margin)
    elif opts.selection == "least_norm":
        _least_norm(prog, P3, N4, opts.rho)
    else:
        # at a fixed ρ: the smallest observer gains. ‖N_{g,4}‖ ≤ κ with P̄₃ ⪰ p₀I bounds
        # ‖L_g‖ ≤ κ/p₀; min-ρ alone leaves L unbounded (it only costs measurement noise)
        N = P3.shape[0]
        kappa = prog.new_scalar("kappa")
        if opts.p3_floor > 0:
            prog.add_psd(P3 - opts.p3_floor * AffinePoly.identity(N, 1), name="P3 ⪰ p0·I")
        for g, X in enumerate(N4):
            bound = AffinePoly.block(
                [[kappa * AffinePoly.identity(p, 1), X.T], [X, kappa * AffinePoly.identity(N, 1)]]
            )
            prog.add_psd(bound, name=f"‖N4_{g}‖ ≤ κ", margin=opts.margin)
        prog.minimize(kappa)


def _result(s: Step2Program, res, step1: Step1Result) -> Step2Result:
    """The solve read back as a :class:`Step2Result`, its vertex LMIs checked on −Γ(d)."""
    opts, prog = s.options, s.prog
    summary = solve_summary(res, prog, s.build_seconds)
    memberships = "shared" if opts.mismatch is None else "independent"
    summary["memberships"] = {"mode": memberships, "lmis": len(s.vertex_exprs),
                              "channels": [list(ch) for ch in s.lmis.channels]}  # fmt: skip
    if res.status == "infeasible":
        summary["c"] = opts.c
        return Step2Result(False, float("inf") if opts.rho is None else opts.rho, opts.c,
                           *([None] * 5), float("nan"), summary)  # fmt: skip
    if res.status not in ("optimal", "inaccurate"):
        # the coupled and the full P̄ have no scale c: another one changes nothing
        where, other = (("c = " + scale_text(opts.c), "another scale (--scales), ")
                        if not opts.coupled else (f"P̄ {opts.lyapunov_structure}", ""))  # fmt: skip
        raise SolverFailureError(
            f"Step II ({where}): the solver stopped with '{res.solver_status}'"
            f"{failure_hint(res)}; try {other}a larger margin or a looser observer disk"
        )
    P3v = res.value(s.P3)
    if s.c is not None:
        c_value = float(np.squeeze(res.value(s.c)))
    else:
        c_value = 1.0 if opts.coupled else float(opts.c)  # coupled: P̄₂₂ replaces c·P̄₂⁻¹
    summary["c"] = c_value
    summary["lyapunov_structure"] = opts.lyapunov_structure
    if s.c is not None:
        summary["c_decision"] = True
    K2v = _feedforward_values(s, res, step1)
    L_run = None if opts.fixed_L is None else opts.phases()[-1]
    N4v = (np.stack([np.atleast_2d(res.value(X)) for X in s.N4]) if s.N4 is not None
           else P3v @ L_run)  # fmt: skip
    worst = max(-float(np.linalg.eigvalsh(res.value(e)).min()) for e in s.vertex_exprs)
    lyap_min = min(min(float(np.linalg.eigvalsh(res.value(X)).min()) for X in _blocks(s)),
                   c_value)  # fmt: skip
    # An LMI's certificate is the matrix itself at the returned decisions; with the
    # chordal split the clique Grams certify Σ E_kᵀZ_kE_k and the equations carry
    # round-off, so the decisive check is on −Γ(d) directly.
    summary["vertex_lmis"] = {
        "count": len(s.vertex_exprs),
        "worst_eigenvalue": worst,
        "min_lyapunov_eigenvalue": lyap_min,
        "holds": bool(worst < 0 and lyap_min > 0),
    }
    summary["certificate"]["holds_on_gram_constraints"] = all(
        c.holds for c in res.verify().checks if c.kind == "sos"
    )
    grams = summary["certificate"]["holds_on_gram_constraints"] or opts.selection == "least_norm"
    return Step2Result(
        feasible=bool(worst < 0 and lyap_min > 0 and grams),
        rho=float(res.value(s.rho)) if s.rho is not None else float(opts.rho),
        c=c_value,
        P1=res.value(s.P1),
        P3=P3v,
        K2=K2v,
        N4=N4v,
        L=np.linalg.solve(P3v, N4v) if opts.fixed_L is None else L_run,
        worst_vertex_eigenvalue=worst,
        summary=summary,
        K3=None if s.inverse is None else s.inverse[1],
        P12=np.atleast_2d(res.value(s.P12)) if opts.coupled else None,
        P22=np.atleast_2d(res.value(s.P22)) if opts.coupled else None,
        Pte=np.atleast_2d(res.value(s.Pte)) if opts.full else None,
        decisions={v.name: np.atleast_2d(res.value(v.expr)) for v in prog.variables},
    )


def _feedforward_values(s: Step2Program, res, step1: Step1Result) -> np.ndarray:
    """K₂ per gain index (l_g, m, N): fixed by inversion, zero, or the decided columns."""
    n_gain, m, N = step1.K1.shape
    if s.inverse is not None:
        return s.inverse[0]
    K2v = np.zeros((n_gain, m, N))  # columns beyond N_t act on virtual states ≡ 0
    if s.K2 is not None:
        K2v[..., : s.P1.shape[0]] = np.stack([np.atleast_2d(res.value(X)) for X in s.K2])
    return K2v


def _blocks(s: Step2Program) -> tuple:
    """The decided blocks of P̄, whose smallest eigenvalue must be positive."""
    if s.options.full:
        P_t = AffinePoly.block([[s.P1, s.P12], [s.P12.T, s.P22]])
        return (AffinePoly.block([[P_t, s.Pte], [s.Pte.T, s.P3]]),)
    if s.options.coupled:
        return (AffinePoly.block([[s.P1, s.P12], [s.P12.T, s.P22]]), s.P3)
    return (s.P1, s.P3)


def recertify_start(s1: Step1Result, s2: Step2Result) -> dict[str, np.ndarray]:
    """A certificate as a point of the recertification (P̄ whole): a feasible start.

    Its P̄ is the whole P̄ with the blocks it fixes: P̄₁₂ = 0 and P̄₂₂ = c·P̄₂⁻¹ for the
    paper's diag(P̄₁, c·P̄₂⁻¹, P̄₃) of (27), and P̄_te = 0 unless it has one (a recertified
    P̄, as the alternation's rounds begin at); ρ and the S-procedure multipliers are its own.

    Parameters
    ----------
    s1 : Step1Result
        Step I's answer (31)–(32).
    s2 : Step2Result
        Step II's answer (33)–(35).

    Returns
    -------
    dict[str, ndarray]
        ``{decision name: value}``, for :meth:`~toolbox.sos.program.SOSProgram.point`.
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
    """``3`` or ``free`` for logs and messages.

    Parameters
    ----------
    c : float | str
        The scale c, or ``"free"``.

    Returns
    -------
    str
    """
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

    Parameters
    ----------
    w : Weights
        The design's weights of (15).
    m : int
        Inputs.
    feedforward_r : bool, optional
        K₃ r in the command (r meets u).
    n_channels : int, optional
        Mismatch channels (their multiplier rows).
    input_channel : bool, optional
        The input mismatch's row.

    Returns
    -------
    list[ndarray]
        Index arrays into Γ's rows.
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


def _disk_constraints(s: Step2Program, rules, terms) -> None:
    """The D-region LMI of the vertex observer of a single-term condition, if a disk is set."""
    opts, prog = s.options, s.prog
    if opts.observer_disk is None or s.N4 is None:
        return
    ((j, w, g),) = terms

    def disk_fn(vals):
        return _disk(rules.A[j, w], rules.C[j, w], vals["P3"], vals[f"N4_{g}"],
                     *opts.observer_disk)  # fmt: skip

    Dm = affine_from_function(disk_fn, {"P3": s.P3, f"N4_{g}": s.N4[g]}, prog.n_dec, prog.n)
    label = f"disk [rule {j}, corner {w}, gain {g}]"
    prog.add_psd(-Dm, name=label, margin=opts.margin)
    s.vertex_exprs.append(-Dm)
    s.disk_labels.append(label)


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
