"""Conic assembly of an SOS program and its solvers.

The program becomes ``min qᵀx s.t. A x + s = b, s ∈ K`` with ``x = [d; t]``: decision
variables d and the scaled-svec entries t of every Gram block. (Eliminating one Gram
entry per equation gives a smaller problem but a much denser KKT system, slower with
Clarabel's factorisations (docs/benchmarks.md, "Measurements behind the choices"), so
the plain form is used.) ``K`` is a zero cone (coefficient matching and equalities), a
non-negative cone (1×1 Gram blocks) and one PSD-triangle cone per larger block. Equation
rows are scaled to unit max-norm, since coefficients of very different magnitude are
normal in control problems.

Backends: ``"clarabel"`` hands these sparse arrays to Clarabel directly,
``"dsdp"`` solves a program of constant PSD constraints as plain LMIs with DSDP
(:mod:`toolbox.sos.lmi`, no Gram variables; the fastest route for Steps I and II),
and any other program through its dual (moment) LMI,
``"scs"`` to SCS (first order: for many large LMIs, where an interior-point
KKT system with one dense block per PSD cone does not fit in memory);
``"cvxpy-clarabel"`` and ``"cvxpy-scs"`` rebuild the same problem in cvxpy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import SOSError
from .interrupt import interruptible, progress_wanted
from .result import SOSResult, gram_blocks_from_t
from .svec import svec_pairs

__all__ = ["Assembled", "assemble", "solve_program"]

_SQRT2 = math.sqrt(2.0)


@dataclass
class Assembled:
    """The conic data of a program (after row scaling)."""

    A_eq: sp.csr_matrix
    b_eq: np.ndarray
    q: np.ndarray
    q0: float
    n_dec: int
    t_offsets: list[int]  # per constraint, offset of its Gram variables in t
    blocks: list[tuple[int, int]]  # (offset into x, size) of each Gram block, in order
    seconds: float

    @property
    def n_x(self) -> int:
        """Number of primal variables."""
        return self.A_eq.shape[1]


def assemble(prog) -> Assembled:
    """Stack every constraint's equations into one sparse system (see module docstring).

    Parameters
    ----------
    prog : SOSProgram
        The program.

    Returns
    -------
    Assembled
        The equations, cones and cost of the Gram form.
    """
    t0 = time.perf_counter()
    n_dec = prog.n_dec
    rows_A, rows_b, t_offsets, blocks = [], [], [], []
    t_total = 0
    for con in prog.constraints:
        t_offsets.append(t_total)
        K = len(con.keys)
        T = con.target
        T = sp.csr_matrix((T.data, T.indices, T.indptr), shape=(K, max(T.shape[1], n_dec + 1)))
        dec = -T[:, 1 : n_dec + 1]
        gram = con.gram
        left = sp.csr_matrix((K, t_total))
        A = sp.hstack([dec, left, gram], format="csr")
        rows_A.append(A)
        rows_b.append(T[:, [0]].toarray().ravel() - con.margin_rhs)
        off = n_dec + t_total
        for m in con.block_sizes:
            blocks.append((off, m))
            off += m * (m + 1) // 2
        t_total += con.n_gram
    n_x = n_dec + t_total
    if rows_A:
        A_eq = sp.vstack(
            [sp.csr_matrix((a.data, a.indices, a.indptr), shape=(a.shape[0], n_x)) for a in rows_A],
            format="csr",
        )
        b_eq = np.concatenate(rows_b)
    else:
        A_eq, b_eq = sp.csr_matrix((0, n_x)), np.zeros(0)
    keep = (np.diff(A_eq.indptr) > 0) | (b_eq != 0)
    A_eq, b_eq = A_eq[keep], b_eq[keep]
    norms = np.asarray(abs(A_eq).max(axis=1).todense()).ravel() if A_eq.shape[0] else np.zeros(0)
    scale = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)
    A_eq = sp.diags(scale) @ A_eq
    b_eq = scale * b_eq
    q = np.zeros(n_x)
    q0 = 0.0
    if prog.objective is not None:
        obj = prog.objective.terms.get((0,) * prog.n)
        if obj is not None:
            row = obj.toarray().ravel()
            q0 = float(row[0])
            q[: row.size - 1] = row[1:]
        if prog.sense == "max":
            q, q0 = -q, -q0
    return Assembled(
        sp.csr_matrix(A_eq), b_eq, q, q0, n_dec, t_offsets, blocks, time.perf_counter() - t0
    )


_CLARABEL_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded",
}


@dataclass
class ConicForm:
    """Clarabel data ``min qᵀy subject to A y + s = b, s ∈ K``, and the map back ``x = R y + r0``."""

    A: sp.csc_matrix
    b: np.ndarray
    q: np.ndarray
    n_zero: int
    R: sp.csr_matrix
    r0: np.ndarray


def full_form(data: Assembled) -> ConicForm:
    """The plain form: x = [d; t], coefficient-matching rows, and ``−t + s = 0`` into the cones.

    Parameters
    ----------
    data : Assembled
        The assembled program.

    Returns
    -------
    ConicForm
        ``min qᵀx s.t. A x + s = b, s ∈ K`` for a conic solver.
    """
    n_x, n_dec = data.n_x, data.n_dec
    n_t = n_x - n_dec
    cone = sp.hstack([sp.csr_matrix((n_t, n_dec)), -sp.eye(n_t, format="csr")], format="csr")
    A = sp.vstack([data.A_eq, cone], format="csc")
    b = np.concatenate([data.b_eq, np.zeros(n_t)])
    return ConicForm(
        A, b, data.q, int(data.A_eq.shape[0]), sp.eye(n_x, format="csr"), np.zeros(n_x)
    )


#: Problems with at least this many rows are solved in a child process Ctrl-C can stop.
SEPARATE_PROCESS_ROWS = 20_000


def _solve_clarabel(prog, data: Assembled, verbose: bool, settings: dict) -> SOSResult:
    import clarabel

    opts = {"verbose": bool(verbose), **settings}
    unknown = [k for k in opts if not hasattr(clarabel.DefaultSettings(), k)]
    if unknown:
        raise SOSError(f"unknown Clarabel setting '{unknown[0]}'")
    form = full_form(data)
    cones = [("zero", int(form.n_zero))] if form.n_zero else []
    cones += [("nonneg", 1) if m == 1 else ("psd", int(m)) for _off, m in data.blocks]
    n_y = form.R.shape[1]
    separate = form.A.shape[0] >= SEPARATE_PROCESS_ROWS
    capture = not verbose and progress_wanted(separate)
    if capture:  # its iteration table feeds the heartbeat, not the terminal
        opts["verbose"] = True
    t0 = time.perf_counter()
    raw, sol_x, sol_z, iterations = interruptible(
        _clarabel_run, sp.csc_matrix((n_y, n_y)), form.q, form.A, form.b, cones, opts,
        separate=separate, capture=capture,
    )  # fmt: skip
    seconds = time.perf_counter() - t0
    status = _CLARABEL_STATUS.get(raw, "failed")
    x = form.R @ sol_x + form.r0
    cert = None
    if status == "infeasible":
        cert = _check_farkas(form.A, form.b, sol_z, form.n_zero, data.blocks)
    return _result(prog, data, "clarabel", status, raw, x, seconds, iterations, cert)


def _clarabel_run(P, q, A, b, cones: list, opts: dict) -> tuple[str, np.ndarray, np.ndarray, int]:
    """One Clarabel solve from plain data → (status name, x, z, iterations), plain data back."""
    import clarabel

    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT,
             "psd": clarabel.PSDTriangleConeT}  # fmt: skip
    settings = clarabel.DefaultSettings()
    for key, val in opts.items():
        setattr(settings, key, val)
    sol = clarabel.DefaultSolver(P, q, A, b, [kinds[k](n) for k, n in cones], settings).solve()
    return (str(sol.status).split(".")[-1], np.asarray(sol.x, dtype=float),
            np.asarray(sol.z, dtype=float), int(sol.iterations))  # fmt: skip


def _scs_order(data: Assembled, n_zero: int) -> tuple[np.ndarray, dict]:
    """Row order and cone dict for SCS: zero rows, then 1×1 blocks, then PSD blocks.

    SCS stores a PSD block as the lower triangle by columns, i.e. the upper
    triangle by rows, while our t follows Clarabel's upper triangle by columns.
    """
    rows_l, rows_s, sizes = [], [], []
    for off, m in data.blocks:
        start = n_zero + off - data.n_dec
        if m == 1:
            rows_l.append(np.array([start]))
            continue
        pairs = svec_pairs(m)
        rows_s.append(start + np.lexsort((pairs[:, 1], pairs[:, 0])))
        sizes.append(int(m))
    order = np.concatenate([np.arange(n_zero), *rows_l, *rows_s]).astype(np.int64)
    return order, {"z": int(n_zero), "l": len(rows_l), "s": sizes}


def _solve_scs(prog, data: Assembled, verbose: bool, settings: dict) -> SOSResult:
    import scs

    form = full_form(data)
    order, cone = _scs_order(data, form.n_zero)
    A = form.A.tocsr()[order].tocsc()
    b = form.b[order]
    opts = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 20000, "verbose": bool(verbose)}
    opts.update(settings)
    t0 = time.perf_counter()
    sol = scs.SCS({"A": A, "b": b, "c": form.q}, cone, **opts).solve()
    seconds = time.perf_counter() - t0
    raw = str(sol["info"]["status"])
    status = {
        "solved": "optimal",
        "solved_inaccurate": "inaccurate",
        "infeasible": "infeasible",
        "infeasible_inaccurate": "infeasible",
        "unbounded": "unbounded",
        "unbounded_inaccurate": "unbounded",
    }.get(raw, "failed")
    x = form.R @ np.asarray(sol["x"], dtype=float) + form.r0
    return _result(prog, data, "scs", status, raw, x, seconds, int(sol["info"]["iter"]))


def _result(prog, data, backend, status, raw, x, seconds, iterations=None, cert=None) -> SOSResult:
    """An :class:`SOSResult`, with the objective in the program's own sense."""
    obj = float(data.q @ x) + data.q0 if status in ("optimal", "inaccurate") else None
    if obj is not None and prog.sense == "max":
        obj = -obj
    return SOSResult(
        prog=prog,
        data=data,
        backend=backend,
        status=status,
        solver_status=raw,
        x=x,
        objective=obj,
        solve_seconds=seconds,
        iterations=iterations,
        infeasibility=cert,
    )


def _check_farkas(A: sp.csc_matrix, b: np.ndarray, z: np.ndarray, n_eq: int, blocks) -> dict:
    """Check Clarabel's primal infeasibility certificate: Aᵀz = 0, bᵀz < 0, z ∈ K*."""
    bz = float(b @ z)
    scale = abs(bz) if bz else 1.0
    if not z.size:
        return {
            "b_dot_z": bz,
            "dual_residual": math.inf,
            "cone_violation": math.inf,
            "holds": False,
        }
    Atz = A.T @ z
    res = float(np.max(np.abs(Atz))) / scale if Atz.size else 0.0
    worst = 0.0
    row = n_eq
    for _off, m in blocks:
        k = m * (m + 1) // 2
        Z = gram_blocks_from_t(z[row : row + k], [m], 0.0)[0]
        worst = min(worst, float(np.linalg.eigvalsh(Z)[0]) / scale)
        row += k
    holds = bz < 0 and res <= 1e-6 and worst >= -1e-6
    return {"b_dot_z": bz, "dual_residual": res, "cone_violation": -worst, "holds": bool(holds)}


def _solve_cvxpy(prog, data: Assembled, solver: str, verbose: bool, settings: dict) -> SOSResult:
    import cvxpy as cp

    x = cp.Variable(data.n_x)
    cons = []
    if data.A_eq.shape[0]:
        cons.append(data.A_eq @ x == data.b_eq)
    for off, m in data.blocks:
        if m == 1:
            cons.append(x[off] >= 0)
            continue
        X = cp.Variable((m, m), symmetric=True)
        pairs = svec_pairs(m)
        S = sp.csr_matrix(
            (
                np.where(pairs[:, 0] == pairs[:, 1], 1.0, _SQRT2),
                (np.arange(len(pairs)), pairs[:, 0] * m + pairs[:, 1]),
            ),
            shape=(len(pairs), m * m),
        )
        cons += [X >> 0, x[off : off + len(pairs)] == S @ cp.vec(X, order="C")]
    problem = cp.Problem(cp.Minimize(data.q @ x), cons)
    t0 = time.perf_counter()
    try:
        problem.solve(solver=solver, verbose=verbose, **settings)
        raw = problem.status
    except cp.error.SolverError as exc:
        raw = f"solver error: {exc}"
    seconds = time.perf_counter() - t0
    status = {
        "optimal": "optimal",
        "optimal_inaccurate": "inaccurate",
        "infeasible": "infeasible",
        "infeasible_inaccurate": "infeasible",
        "unbounded": "unbounded",
        "unbounded_inaccurate": "unbounded",
    }.get(raw, "failed")
    xv = np.asarray(x.value, dtype=float) if x.value is not None else np.full(data.n_x, np.nan)
    return _result(prog, data, f"cvxpy-{solver.lower()}", status, str(raw), xv, seconds)


def solve_program(prog, backend: str = "clarabel", verbose: bool = False, **settings) -> SOSResult:
    """Assemble and solve ``prog`` with the chosen backend.

    Parameters
    ----------
    prog : SOSProgram
        The program.
    backend : str, optional
        ``"clarabel"``, ``"dsdp"``, ``"scs"``, ``"cvxpy-clarabel"`` or ``"cvxpy-scs"``.
    verbose : bool, optional
        Print the solver's log.
    **settings
        The backend's own settings.

    Returns
    -------
    SOSResult
        The answer, its certificate checked on demand.
    """
    if not prog.constraints and prog.objective is None:
        raise SOSError("the program has no constraints and no objective")
    data = assemble(prog)
    if backend == "clarabel":
        return _solve_clarabel(prog, data, verbose, settings)
    if backend == "scs":
        return _solve_scs(prog, data, verbose, settings)
    if backend == "cvxpy-clarabel":
        return _solve_cvxpy(prog, data, "CLARABEL", verbose, settings)
    if backend == "cvxpy-scs":
        return _solve_cvxpy(prog, data, "SCS", verbose, settings)
    if backend == "dsdp":
        return _solve_dsdp(prog, data, verbose, settings)
    raise SOSError(
        f"unknown backend '{backend}'; use clarabel, dsdp, scs, cvxpy-clarabel or cvxpy-scs"
    )


def _solve_dsdp(prog, data: Assembled, verbose: bool, settings: dict) -> SOSResult:
    from .lmi import dsdp_dual_point, dsdp_point

    unknown = sorted(set(settings) - {"gap_tol", "max_iter", "start", "working_set"})
    if unknown:
        raise SOSError(f"unknown dsdp setting '{unknown[0]}'; known: gap_tol, max_iter, start, "
                       "working_set")  # fmt: skip
    lmi_only = all(c.kind == "sos" and c.expr.degree == 0 for c in prog.constraints)
    for key in ("start", "working_set"):
        if key in settings and not lmi_only:
            raise SOSError(
                f"dsdp setting '{key}': it is for LMI programs (constant PSD constraints); "
                "the moment form of an SOS program has no decision point to begin at"
            )
    solve = dsdp_point if lmi_only else dsdp_dual_point  # LMIs whole, else the moment form
    status, raw, x, seconds = solve(prog, data, verbose, **settings)
    return _result(prog, data, "dsdp", status, raw, x, seconds)
