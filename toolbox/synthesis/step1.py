"""Step I of the two-step design, (31)–(32): the state-feedback part ``K_{j,1} = N_{j,1} P̄₂⁻¹``.

For s = 2 the Lyapunov Hessian ``P̄₂`` is a constant matrix. The conditions are
imposed at every vertex of the rule × scheduling-box family:

* ``P̄₂ ⪰ I`` (normalisation: (31)-(32) are homogeneous in ``(P̄₂, N)``);
* PDC gains: ``Υ_kk ⪯ −εI`` and ``Υ_ij + Υ_ji ⪯ −εI`` (i < j), the relaxation
  of (32); common gains: ``Υ_k ⪯ −εI``;
* ``P̄₂ ⪯ μI`` and ``‖N_{j,1}‖ ≤ t`` as LMIs; ``μ + t`` is minimised, which keeps
  ``P̄₂`` well conditioned (Step II inverts it) and the gains moderate.

With ``performance`` (the default of :func:`toolbox.synthesis.design.design`) the whole
x̄ block of (30) is imposed; it is not homogeneous, so instead of ``P̄₂ ⪰ I`` the
guaranteed cost ``trace X`` with ``X ⪰ P̄₂⁻¹`` is minimised (plus t and a
bound μ on P̄₂).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from toolbox.augmented.vertices import AugmentedRules, plant_gain_conditions
from toolbox.errors import InfeasibleDesignError, SolverFailureError, UnverifiedDesignError
from toolbox.sos import AffinePoly, Fallback, SOSProgram
from toolbox.sos.affine import affine_from_function
from toolbox.synthesis.conditions import step1_matrix, step1_performance_matrix

__all__ = ["Step1Result", "failure_hint", "solve_step1"]


@dataclass
class Step1Result:
    """Outcome of Step I.

    Attributes
    ----------
    P2 : ndarray (N, N)
    N1 : ndarray (l_g, m, N)
        One ``N_{j,1}`` per gain rule (``l_g = 1`` for common gains).
    K1 : ndarray (l_g, m, N)
        ``K_{j,1} = N_{j,1} P̄₂⁻¹``.
    worst_vertex_eigenvalue : float
        Largest eigenvalue over all imposed vertex matrices (≤ −ε when it holds).
    summary : dict
        Solver status, iterations, sizes, certificate check, wall times.
    """

    P2: np.ndarray
    N1: np.ndarray
    K1: np.ndarray
    worst_vertex_eigenvalue: float
    summary: dict


def failure_hint(res) -> str:
    """``", last objective X"`` from a failed solve's last iterate, when it is finite.

    Parameters
    ----------
    res : SOSResult
        The failed solve.

    Returns
    -------
    str
    """
    x = getattr(res, "x", None)
    if x is None or not np.all(np.isfinite(x)):
        return ""
    obj = float(res.data.q @ x) + res.data.q0
    if res.prog.sense == "max":
        obj = -obj
    return f" (last objective {obj:.3g} after {res.iterations} iterations)"


def solve_step1(
    rules: AugmentedRules,
    kappa: float,
    gain_scheduling: str = "pdc",
    margin: float = 1e-6,
    backend: str = "clarabel",
    performance: dict | None = None,
    memberships: str = "independent",
) -> Step1Result:
    """Solve Step I, (32), on all vertices.

    Parameters
    ----------
    rules : AugmentedRules
        Augmented rule matrices at the scheduling corners, shapes ``(l, V, …)``.
    kappa : float
        ``λ((1+L_poi)^s − 1)/(s(s−1))`` plus the decay rate asked of Step I.
    gain_scheduling : {"pdc", "common", "scheduled"}
        See :func:`toolbox.augmented.vertices.vertex_conditions`.
    margin : float
        ε of (32).
    backend : str
        SOS backend.
    performance : dict, optional
        ``Q_half`` (N × r), ``R`` and ``DD`` (N × N): impose the whole x̄ block
        of (30) (:func:`toolbox.synthesis.conditions.step1_performance_matrix`) instead
        of Υ alone.
    memberships : {"independent", "shared"}
        Whether the gains are scheduled on x̂ (every plant vertex meets every
        gain) or share the plant's memberships
        (:func:`toolbox.augmented.vertices.plant_gain_conditions`).

    Returns
    -------
    Step1Result
        P̄₂, the gains K₁ and N₁, the worst vertex eigenvalue and the solve's record.

    Raises
    ------
    InfeasibleDesignError, SolverFailureError, UnverifiedDesignError
    """
    t0 = time.perf_counter()
    n_rules, V, N, m = rules.B.shape
    prog = SOSProgram(["_"])
    P2 = prog.new_symmetric(N, "P2")
    n_gain, conditions = plant_gain_conditions(n_rules, V, gain_scheduling, memberships)
    N1 = [prog.new_poly(degree=0, shape=(m, N), name=f"N{j}") for j in range(n_gain)]
    bound = prog.new_scalar("t")
    eye = AffinePoly.identity(N, 1)
    if performance is None:
        # homogeneous conditions: fix the scale, keep P̄₂ well conditioned
        cost = prog.new_scalar("mu")
        prog.add_psd(P2 - eye, name="P2 ⪰ I", margin=margin)
        prog.add_psd(cost * eye - P2, name="P2 ⪯ μI", margin=margin)
    else:
        # guaranteed cost: X ⪰ P̄₂⁻¹ = Y, minimise trace X
        X = prog.new_symmetric(N, "X")
        prog.add_psd(AffinePoly.block([[X, eye], [eye, P2]]), name="X ⪰ P2⁻¹", margin=margin)
        mu = prog.new_scalar("mu")
        # states the cost does not see (e.g. a sensor-fault chain) would let P̄₂ grow unboundedly
        prog.add_psd(mu * eye - P2, name="P2 ⪯ μI", margin=margin)
        cost = mu
        for k in range(N):
            cost = cost + X[k, k]
    for j, Nj in enumerate(N1):
        norm = AffinePoly.block(
            [[bound * AffinePoly.identity(m, 1), Nj], [Nj.T, bound * AffinePoly.identity(N, 1)]]
        )
        prog.add_psd(norm, name=f"‖N{j}‖ ≤ t", margin=margin)
    vertex_cons = []
    for terms in conditions:
        names = {"P2": P2, **{f"N{g}": N1[g] for _i, _v, g in terms}}

        def fn(vals, terms=terms):
            return sum(
                _vertex(rules, i, v, vals["P2"], vals[f"N{g}"], kappa, performance)
                for i, v, g in terms
            )

        ups = affine_from_function(fn, names, prog.n_dec, prog.n)
        label = "Υ " + " + ".join(f"[rule {i}, corner {v}, gain {g}]" for i, v, g in terms)
        vertex_cons.append(prog.add_psd(-ups, name=label, margin=margin))
    prog.minimize(bound + cost)
    build = time.perf_counter() - t0
    # Clarabel's round-off can leave a Gram slightly indefinite on a large Step I (the
    # 12-state ladder of benchmarks/ladder.py: λmin −2.6e-6 at margin 1e-5, 'AlmostSolved');
    # DSDP solves the same LMIs whole, with its own certificate checked
    again = Fallback("dsdp", when=("uncertified",), keep="trusted",
                     label=lambda r: f"{r.backend}: {r.solver_status}, certificate failed")  # fmt: skip
    res = prog.solve(backend=backend, fallback=again if backend == "clarabel" else None)
    summary = solve_summary(res, prog, build)
    if res.fallback_from is not None:
        summary["fallback_from"] = res.fallback_from
    if res.status == "infeasible":
        raise InfeasibleDesignError(
            "Step I is infeasible: no common P̄₂ and gains make every vertex of the augmented "
            "model decay at the requested rate. Check the structural diagnostics (uncontrollable "
            "fault modes need a leak), lower the Step I decay rate, or shrink the scheduling box.",
            step="I",
        )
    if res.status not in ("optimal", "inaccurate"):
        raise SolverFailureError(
            f"Step I: the solver stopped with '{res.solver_status}'{failure_hint(res)}. If the "
            "objective ran away, the conditions are probably infeasible or feasible only with "
            "unbounded matrices: check that κ (jump term + step1_decay) is below the slowest "
            "fault-mode decay printed above, or change R, h or the leak."
        )
    if not res.certified:
        raise UnverifiedDesignError(
            f"Step I: the solver reported '{res.solver_status}' but the certificate check "
            f"failed: {_failures(res)}"
        )
    P2v = res.value(P2)
    N1v = np.stack([np.atleast_2d(res.value(Nj)) for Nj in N1])
    K1 = N1v @ np.linalg.inv(P2v)
    worst = max(-float(np.linalg.eigvalsh(res.value(c.expr)).min()) for c in vertex_cons)
    return Step1Result(P2=P2v, N1=N1v, K1=K1, worst_vertex_eigenvalue=worst, summary=summary)


def _vertex(rules, i, v, P2, N1, kappa, performance):
    A, B = rules.A[i, v], rules.B[i, v]
    if performance is None:
        return step1_matrix(A, B, P2, N1, kappa)
    return step1_performance_matrix(A, B, P2, N1, kappa, **performance)


def solve_summary(res, prog, build_seconds: float) -> dict:
    """Solver status, iterations, problem size, wall times and the certificate check.

    Parameters
    ----------
    res : SOSResult
        The solve.
    prog : SOSProgram
        Its program.
    build_seconds : float
        Time spent building it.

    Returns
    -------
    dict
    """
    ver = res.verify() if res.status in ("optimal", "inaccurate") else None
    return {
        "status": res.status,
        "solver_status": res.solver_status,
        "iterations": res.iterations,
        "size": prog.size(),
        "build_seconds": round(build_seconds, 3),
        "solve_seconds": round(res.solve_seconds, 3),
        "certificate": ver.summary() if ver else None,
        "infeasibility_certificate": getattr(res, "infeasibility", None),
    }


def _failures(res) -> str:
    """The first failing certificate checks, one per line."""
    return "; ".join(c.describe() for c in res.verify().failures()[:3])
