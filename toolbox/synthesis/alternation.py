"""The controller gains chosen again for the certificate: a convergent alternation.

Steps I and II fix the controller gains K₁ before the observer gains L and the
Lyapunov matrix P̄ of (27) are chosen. Once L is fixed (Step II's or Kalman's),
the dissipation matrix Γ of (30) (:func:`toolbox.synthesis.conditions.dissipation_matrix`)
is affine

* in P̄ (whole on [x̄_r; x̄; e]) and ρ when K₁ is fixed: the recertification
  (``lyapunov_structure="full"`` of :func:`toolbox.synthesis.step2.solve_step2`);
* in K₁, L and ρ when P̄ is fixed: P̄B̄K₁ in Θ and the input map u = K₁(x̂ − x̄_r) in the
  Schur block of uᵀRu are linear in K₁, P̄LC̄ and P̄LD₂ are linear in L, no term
  multiplies K₁ by L, and the Itô and jump terms see neither (:func:`controller_step`).
  The issue's alternation chooses K₁ with L fixed (``alternate = "K1"``); ``"K1+L"``
  chooses the observer gains of every phase too, so fixed (Kalman) gains are only its
  start. The observer disk is not imposed on the new L: the design's observer-pole
  report says where its poles are.

Alternating the two, each solve begins at the other's answer, which is feasible for
it, so the certified ρ never increases; it is bounded below by the loop's lower bound
(:mod:`toolbox.synthesis.lower_bound`) and so converges. The loop stops when a
round gains less than :data:`ALTERNATION_TOL` of ρ, or after the rounds asked for.

Every ρ it returns is that of a solved and checked LMI program, and the design is then
verified as any other (the sampled check of the blended inequality). The loop changes:
K₁ is not Step I's any more, so the lower bound is computed again for the new gains.
Under matched compensation only the plant-state columns of K₁ are decisions; its fault
columns −ΠT_a stay (:func:`toolbox.synthesis.compensation.compensated_gains`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from toolbox.augmented.vertices import AugmentedRules
from toolbox.errors import SolverFailureError, SynthesisError
from toolbox.sos import SOSProgram
from toolbox.sos.affine import affine_from_function
from toolbox.synthesis.conditions import Weights
from toolbox.synthesis.mismatch import JacobianBox
from toolbox.synthesis.step1 import Step1Result, failure_hint
from toolbox.synthesis.step2 import Step2Result, _phases, recertify_start, solve_step2
from toolbox.synthesis.vertex_lmis import VertexLMIs

logger = logging.getLogger(__name__)

__all__ = ["ALTERNATION_TOL", "Alternation", "alternate", "controller_step"]

#: A round that lowers ρ by less than this fraction ends the alternation.
ALTERNATION_TOL = 0.01


@dataclass
class Alternation:
    """What the alternation did.

    Attributes
    ----------
    rho : list of float
        The certified ρ before the first round, then after each completed round.
    steps : list of float
        The ρ of every solve: the controller step's (with the last round's P̄), then the
        recertification's, round after round.
    stopped : str
        Why it stopped.
    observer_gains : ndarray or None
        The observer gains of the last certificate, every phase (as ``fixed_L``).
    """

    rho: list[float] = field(default_factory=list)
    steps: list[float] = field(default_factory=list)
    stopped: str = ""
    observer_gains: np.ndarray | None = None

    def to_dict(self) -> dict:
        """The record of :attr:`toolbox.synthesis.design.Design.diagnostics` ``["alternation"]``.

        Returns
        -------
        dict
        """
        return {"rho": [float(r) for r in self.rho], "steps": [float(r) for r in self.steps],
                "rounds": len(self.rho) - 1, "stopped": self.stopped}  # fmt: skip


def controller_step(
    rules: AugmentedRules,
    s1: Step1Result,
    s2: Step2Result,
    weights: Weights,
    fixed_L: np.ndarray,
    gain_scheduling: str,
    margin: float,
    backend: str = "dsdp",
    mismatch: JacobianBox | None = None,
    free_L: bool = False,
) -> tuple[np.ndarray, float, dict]:
    """The controller gains K₁ (and with ``free_L`` the observer gains) of least ρ for the
    fixed P̄ of ``s2``.

    Γ of (30) at every vertex condition (and every observer-gain phase) with P̄, K₂ and K₃
    as data, K₁'s tracked columns, ρ, the S-procedure multipliers of the mismatch channels
    and, with ``free_L``, every phase's L as decisions; the program begins at ``s1.K1``,
    ``fixed_L`` and ``s2.rho``, where it is feasible.

    Parameters
    ----------
    rules : AugmentedRules
    s1, s2 : Step1Result, Step2Result
        The current gains and certificate (``s2`` with its P̄, whole or not).
    weights : Weights
    fixed_L : ndarray (G, N, p) or (S, G, N, p)
        The observer gains, one set per phase.
    gain_scheduling : str
    margin : float
        ε of ``Γ ⪯ −εI``.
    backend : str
        SOS backend; ``"dsdp"`` begins at the current point.
    mismatch : JacobianBox or None
        The loop that runs (plant at x, observer and controller at x̂), as in Step II.
    free_L : bool
        Choose the observer gains of every phase too.

    Returns
    -------
    K1 : ndarray (l_g, m, N)
    rho : float
    summary : dict
        The solve's status, time, the worst vertex eigenvalue of −Γ, the named decisions
        and ``L`` (the new observer gains, shaped as ``fixed_L``; None without ``free_L``).

    Raises
    ------
    SolverFailureError
        When the solver stops without an answer.
    """
    if s2.K2 is not None and np.any(s2.K2) and s2.K3 is None:
        raise SynthesisError(
            "controller_step: a free K₂ is chosen with K₁ by Step II; the "
            "alternation needs K₂ fixed (feedforward 'inversion' or 'none')"
        )
    _rules, _corners, N, m = rules.B.shape
    t = weights.n_tracked
    fixed = np.asarray(s1.K1)[..., t:]  # the fault columns −ΠT_a under matched compensation
    n_gain = s1.K1.shape[0]
    prog = SOSProgram(["_"])
    K1 = [prog.new_poly(degree=0, shape=(m, t), name=f"K1_{g}") for g in range(n_gain)]
    rho = prog.new_scalar("rho")
    phases = list(_phases(fixed_L))
    lmis = VertexLMIs(rules, weights, gain_scheduling, mismatch, len(phases))
    channels = lmis.channels
    tau = [prog.new_poly(degree=0, shape=(len(channels), 1), name=f"tau_{k}")
           for k in range(len(phases))] if channels else []  # fmt: skip
    lyap = s2.lyapunov(s1.P2)
    p = rules.C.shape[2]
    Lv = ([[prog.new_poly(degree=0, shape=(N, p), name=f"L{k}_{g}") for g in range(len(f))]
           for k, f in enumerate(phases)] if free_L else None)  # fmt: skip
    exprs = []
    for k, terms, label in lmis.labelled():
        names = {"rho": rho, **{f"K1_{g}": K1[g] for _i, _v, g in terms}}
        if free_L:
            names.update({f"L{k}_{g}": Lv[k][g] for _i, _v, g in terms})
        if channels:
            names["tau"] = tau[k]

        def fn(vals, terms=terms, phase_L=phases[k], k=k):
            if free_L:
                phase_L = {g: vals[f"L{k}_{g}"] for _i, _v, g in terms}
            K = {}
            for _i, _v, g in terms:
                Kg = vals[f"K1_{g}"]
                K[g] = np.concatenate([Kg, np.broadcast_to(fixed[g], (*Kg.shape[:-1], N - t))], -1)
            return lmis.gamma(terms, K, lyap, vals["rho"][:, 0, 0], L=phase_L, K2=s2.K2,
                              K3=s2.K3, tau=vals["tau"][..., 0] if channels else None)  # fmt: skip

        G = affine_from_function(fn, names, prog.n_dec, prog.n)
        prog.add_psd(-G, name=label.replace("Γ ", "Γ(K₁) ", 1), margin=margin)
        exprs.append(-G)
    prog.minimize(rho)
    start = {f"K1_{g}": s1.K1[g][:, :t] for g in range(n_gain)}
    start["rho"] = s2.rho
    if free_L:
        start.update({f"L{k}_{g}": f[g] for k, f in enumerate(phases) for g in range(len(f))})
    start.update({k: v for k, v in s2.decisions.items() if k.startswith("tau_")})
    warm = {"start": prog.point(start)} if backend == "dsdp" else {}
    res = prog.solve(backend=backend, **warm)
    if res.status not in ("optimal", "inaccurate"):
        raise SolverFailureError(f"the controller step stopped with '{res.solver_status}'"
                                 f"{failure_hint(res)}")  # fmt: skip
    Kv = np.stack([np.atleast_2d(res.value(X)) for X in K1])
    K1v = np.concatenate([Kv, fixed], axis=-1)
    worst = max(-float(np.linalg.eigvalsh(res.value(e)).min()) for e in exprs)
    if free_L:
        L_new = np.stack([np.stack([np.atleast_2d(res.value(X)) for X in row]) for row in Lv])
        fixed_new = L_new if np.ndim(fixed_L) == 4 else L_new[0]
    summary = {"L": fixed_new if free_L else None, "solver_status": res.solver_status,
               "solve_seconds": round(res.solve_seconds, 3), "worst_vertex_eigenvalue": worst,
               "holds": bool(worst < 0),
               "decisions": {v.name: np.atleast_2d(res.value(v.expr)) for v in prog.variables}}  # fmt: skip
    return K1v, float(np.squeeze(res.value(rho))), summary


def alternate(
    rules: AugmentedRules,
    s1: Step1Result,
    s2: Step2Result,
    weights: Weights,
    fixed_L: np.ndarray,
    gain_scheduling: str,
    margin: float,
    rounds: int,
    backend: str = "dsdp",
    mismatch: JacobianBox | None = None,
    free_L: bool = False,
) -> tuple[Step1Result, Step2Result, Alternation]:
    """Alternate :func:`controller_step` and the recertification for at most ``rounds`` rounds.

    Both impose Γ ⪯ −εI of (30) at every vertex condition; the first with P̄ of (27) fixed,
    the second with the gains fixed and P̄ decided whole.

    Parameters
    ----------
    rules, s1, s2, weights, fixed_L, gain_scheduling, margin, backend, mismatch
        As for :func:`controller_step`; ``s2`` is the certificate to improve on.
    rounds : int
        The most rounds (a controller step and a recertification each).
    free_L : bool
        Choose the observer gains again too (``alternate = "K1+L"``).

    Returns
    -------
    s1, s2 : Step1Result, Step2Result
        The last certified gains and certificate (``s1.K1`` replaced; the inputs when no
        round lowered ρ).
    record : Alternation
    """
    record = Alternation(rho=[s2.rho], observer_gains=fixed_L)
    for k in range(rounds):
        try:
            K1, rho_k, info = controller_step(rules, s1, s2, weights, fixed_L, gain_scheduling,
                                              margin, backend, mismatch, free_L)  # fmt: skip
        except SolverFailureError as err:
            record.stopped = f"round {k + 1}: {err}"
            break
        if not info["holds"] or rho_k >= s2.rho:
            record.stopped = (f"round {k + 1}: the controller step did not lower ρ "
                              f"({rho_k:.6g}, holds {info['holds']})")  # fmt: skip
            break
        record.steps.append(rho_k)
        logger.info(f"[design] alternation {k + 1}: {'K₁ and L' if free_L else 'K₁'} for the fixed P̄, "
            f"ρ = {rho_k:.4g} "
            f"({info['solve_seconds']:.1f} s, {info['solver_status']})")  # fmt: skip
        if free_L:
            fixed_L = info["L"]
        n1 = replace(s1, K1=K1, N1=K1[..., : s1.P2.shape[0]] @ s1.P2)  # N₁ = K₁P̄₂ of (31)
        # the last P̄ (whole, or Step II's as a whole P̄), at the controller step's ρ and τ
        start = {**recertify_start(s1, s2), "rho": rho_k,
                 **{n: v for n, v in info["decisions"].items() if n.startswith("tau_")}}  # fmt: skip
        try:
            n2 = solve_step2(rules, n1, weights, 1.0, None, gain_scheduling, margin, backend,
                             fixed_L=fixed_L, mismatch=mismatch, lyapunov_structure="full",
                             feedforward=_feedforward(s2), start=start)  # fmt: skip
        except SolverFailureError as err:
            record.stopped = f"round {k + 1}: the recertification failed ({err})"
            break
        if not n2.feasible or n2.rho > rho_k:
            record.stopped = f"round {k + 1}: the recertification did not certify ρ ≤ {rho_k:.6g}"
            break
        n2.L = (fixed_L[-1] if np.ndim(fixed_L) == 4 else fixed_L) if free_L else s2.L
        n2.summary["alternation_round"] = k + 1
        record.steps.append(n2.rho)
        record.rho.append(n2.rho)
        logger.info(f"[design] alternation {k + 1}: P̄ for these gains, ρ = {n2.rho:.4g} "
            f"({n2.summary['solve_seconds']:.1f} s, {n2.summary['solver_status']})")  # fmt: skip
        gain = 1.0 - n2.rho / s2.rho
        s1, s2 = n1, _kept_record(n2, s2)
        record.observer_gains = fixed_L
        if gain < ALTERNATION_TOL:
            record.stopped = f"round {k + 1} lowered ρ by {gain:.2%} (< {ALTERNATION_TOL:.0%})"
            break
    else:
        record.stopped = f"{rounds} rounds"
    return s1, s2, record


def _feedforward(s2: Step2Result) -> str:
    """The feedforward mode that gives ``s2``'s K₂, K₃ again: model inversion, or none."""
    return "inversion" if s2.K3 is not None else "none"


def _kept_record(new: Step2Result, old: Step2Result) -> Step2Result:
    """The new certificate, with what came before it kept on record."""
    if "recertified_from" in old.summary:
        new.summary["recertified_from"] = old.summary["recertified_from"]
    return new
