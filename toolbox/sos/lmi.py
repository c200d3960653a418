"""The LMI bridge: a program of constant PSD constraints as plain LMIs, solved by DSDP.

A program whose constraints are all constant matrices (degree 0 in the
indeterminates: Steps I and II of the design are such programs) needs no Gram
variables: each constraint ``M(d) ⪰ ε·I`` is an LMI in the decisions d, one
dense block per constraint. Interior-point solvers that work on the Schur
complement of the decisions (DSDP, a dual-scaling method; it ships in the
cvxopt wheel) then solve it in a fraction of the time a primal-dual solver
needs for the Gram form, whose KKT system holds every block's dense scaling
(docs/benchmarks.md, "Measurements behind the choices").

The answer is handed back as the Gram form's point ``x = [d; t]``, with each
Gram block read off ``M(d) − ε·I``, so :meth:`toolbox.sos.result.SOSResult.verify`
checks it exactly as it checks any other backend's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import SOSError
from .interrupt import interruptible, solver_session
from .svec import svec_pairs
from .working_set import WorkingSet, generate

__all__ = ["LMI", "dsdp_point", "lmi_form"]

_SQRT2 = math.sqrt(2.0)
#: DSDP bounds every decision by ``|d_i| ≤ β``; a solution this close to the box is refused.
_BOX, _BOX_WARN = 1e9, 0.5
#: DSDP solves with at least this many matrix entries run in a child process Ctrl-C can stop.
SEPARATE_PROCESS_ENTRIES = 20_000
#: A minimum DSDP ends short of its own tolerance (``DSDP_UNKNOWN``) is accepted when the
#: duality gap of its point and its LMI multipliers is this small, relative to the objective,
#: and the multipliers' residual ``c + Gᵀvec Z`` is small against the cost vector.
GAP_ACCEPT, RESIDUAL_ACCEPT = 1e-5, 1e-4


@dataclass(frozen=True)
class LMI:
    """``F0 + Σ_i d_i F_i ⪰ margin·I`` with ``F`` of shape (r·r, n_dec), column i = vec(F_i)."""

    F0: np.ndarray
    F: sp.csc_matrix
    margin: float
    keep: np.ndarray  # rows of the constraint's matrix kept (the others are identically zero)

    @property
    def size(self) -> int:
        """Dimension r of the block."""
        return self.F0.shape[0]

    def value(self, d: np.ndarray) -> np.ndarray:
        """The matrix at the decisions ``d``.

        Parameters
        ----------
        d : ndarray
            (n_dec,) decision values.

        Returns
        -------
        ndarray
            The symmetric matrix M(d).
        """
        return self.F0 + (self.F @ d).reshape(self.size, self.size)


def _columns(mat, ncols: int) -> sp.csr_matrix:
    mat = sp.csr_matrix(mat)
    if mat.shape[1] < ncols:
        mat = sp.csr_matrix((mat.data, mat.indices, mat.indptr), shape=(mat.shape[0], ncols))
    return mat


def _lmi(con, n_dec: int, zero: tuple) -> LMI:
    """One constant PSD constraint as an LMI on its symmetric part."""
    M = con.expr
    r = M.shape[0]
    mat = _columns(M.terms.get(zero, sp.csr_matrix((r * r, 1))), n_dec + 1)
    perm = np.arange(r * r).reshape(r, r).T.ravel()
    S = ((mat + mat[perm]) * 0.5).tocsr()  # yᵀMy sees sym(M) only
    keep = np.flatnonzero(np.diff(S.indptr)[np.arange(r) * (r + 1)] > 0)
    if keep.size < r:  # a zero diagonal: its row must vanish identically, else M ⪰ 0 is an equation
        rows = np.setdiff1d(np.arange(r), keep)
        idx = (rows[:, None] * r + np.arange(r)[None, :]).ravel()
        if S[idx].nnz:
            raise SOSError(f"constraint '{con.name}': a zero diagonal entry with a non-zero row "
                           "forces an equation, which the dsdp backend does not take")  # fmt: skip
        S = S[(keep[:, None] * r + keep[None, :]).ravel()]
    k = keep.size
    return LMI(S[:, 0].toarray().reshape(k, k), S[:, 1:].tocsc(), float(con.margin), keep)


def lmi_form(prog) -> tuple[list[LMI], np.ndarray]:
    """The LMIs of a program of constant PSD constraints, and its cost vector (minimised).

    Parameters
    ----------
    prog : SOSProgram
        A program whose constraints are all constant PSD matrices.

    Returns
    -------
    tuple[list[LMI], ndarray]
        The LMIs and the cost vector c of ``min cᵀd``.

    Raises
    ------
    SOSError
        When a constraint depends on the indeterminates or is an equality.
    """
    zero = (0,) * prog.n
    lmis = []
    for con in prog.constraints:
        if con.kind != "sos" or con.expr.degree > 0:
            raise SOSError(f"constraint '{con.name}' is not a constant PSD constraint: the dsdp "
                           "backend takes LMI programs only (use clarabel)")  # fmt: skip
        lmis.append(_lmi(con, prog.n_dec, zero))
    c = np.zeros(prog.n_dec)
    obj = None if prog.objective is None else prog.objective.terms.get(zero)
    if obj is not None:
        row = obj.toarray().ravel()
        c[: row.size - 1] = row[1:]
    return lmis, (-c if prog.sense == "max" else c)


def _status(raw: str, d: np.ndarray, r: float) -> str:
    if not np.all(np.isfinite(d)):
        return "failed"
    if raw == "DSDP_INFEASIBLE" or r > 1e-8:  # the penalty r stays positive: infeasible
        return "infeasible"
    if raw == "DSDP_UNBOUNDED":
        return "unbounded"
    if np.abs(d).max(initial=0.0) > _BOX_WARN * _BOX:
        # pressed against DSDP's box: an infimum not attained (e.g. min ρ with free observer
        # gains); the point may still be a valid certificate, which verify() decides
        return "inaccurate"
    return {"DSDP_PDFEASIBLE": "optimal", "DSDP_UNKNOWN": "inaccurate"}.get(raw, "failed")


def dsdp_point(prog, data, verbose: bool = False, gap_tol: float = 1e-6, max_iter: int = 200,
               start: np.ndarray | None = None, working_set: WorkingSet | None = None):  # fmt: skip
    """Solve the LMI form of ``prog`` with DSDP → (status, raw status, x = [d; t], seconds).

    ``data`` is the program's assembled Gram form (:func:`toolbox.sos.backends.assemble`);
    t is each Gram block read off ``M(d) − ε·I`` on the kept rows of its basis.
    DSDP solves ``min cᵀd + γr`` s.t. ``M_k(d) ⪰ ε_k I − rI``, ``|d_i| ≤ β``: a
    positive r means infeasible, a point near the box is refused.

    ``start`` (decisions, :meth:`~toolbox.sos.program.SOSProgram.point`): DSDP has no
    warm start and begins at d = 0, so the program is solved in ``z = d − start``,
    where it begins at the start instead. The answer is the same program's; from a
    (nearly) feasible start DSDP spends fewer iterations (``benchmarks/recertify_bench.py``,
    docs/benchmarks.md). Any
    start is valid, a poor one costs nothing.

    Parameters
    ----------
    prog : SOSProgram
        The program.
    data : Assembled
        Its assembled Gram form.
    verbose : bool, optional
        Print DSDP's iterations.
    gap_tol : float, optional
        DSDP's relative duality-gap tolerance.
    max_iter : int, optional
        DSDP's iteration limit.
    start : ndarray, optional
        A decision vector at which DSDP begins (:meth:`~toolbox.sos.program.SOSProgram.point`).
    working_set : WorkingSet, optional
        Solve by constraint generation over these constraints (:mod:`toolbox.sos.working_set`);
        the answer is the whole program's, and so is its check.

    Returns
    -------
    tuple
        ``(status, raw status, x, seconds)``, x the Gram form's point ``[d; t]``.
    """
    lmis, c = lmi_form(prog)
    d0 = np.zeros(prog.n_dec) if start is None else np.asarray(start, dtype=float)
    if d0.shape != (prog.n_dec,) or not np.all(np.isfinite(d0)):
        raise SOSError(f"dsdp start: a finite vector of the program's {prog.n_dec} decisions, "
                       f"got shape {d0.shape}")  # fmt: skip
    # DSDP's monitor is not only a printer: with it on, the same program ends at another point
    # (the paper's route: ρ 558.6 against 558.3), so a heartbeat never turns it on
    opts = {"DSDP_GapTolerance": float(gap_tol), "DSDP_MaxIts": int(max_iter),
            "DSDP_Monitor": 1 if verbose else 0}  # fmt: skip

    def solve(indices, begin):
        return _dsdp_on([lmis[k] for k in indices], c, begin, opts, verbose)

    if working_set is None:
        status, raw, d, seconds, _ = solve(range(len(lmis)), d0)
    else:
        with solver_session():  # one solver child for every round
            (status, raw, d, _s, _), W, rounds = generate(
                working_set, [con.name for con in prog.constraints], solve,
                lambda d: _slacks(lmis, d), lambda d: float(c @ d), d0,
            )  # fmt: skip
        seconds = sum(r.seconds for r in rounds)
        raw = f"{raw}, working set {len(W)} of {len(lmis)} LMIs in {len(rounds)} rounds"
    finite = np.all(np.isfinite(d))
    x = np.concatenate([d, _gram_values(prog, lmis, d)]) if finite else np.full(data.n_x, np.nan)
    return status, raw, x, seconds


def _slacks(lmis: list[LMI], d: np.ndarray) -> np.ndarray:
    """Each LMI's smallest eigenvalue at d minus its margin (negative: violated)."""
    return np.array([np.linalg.eigvalsh(L.value(d))[0] - L.margin for L in lmis])


def _dsdp_on(lmis: list[LMI], c: np.ndarray, d0: np.ndarray, opts: dict, verbose: bool):
    """DSDP on these LMIs from d₀ → (status, raw status, d, seconds, duality gap)."""
    blocks, entries = [], 0
    for L in lmis:
        k = L.size
        coo = L.F.tocoo()
        col, row = np.divmod(coo.row, k)
        low = row >= col  # DSDP reads the lower triangle of each column-major vec
        # M(start + z) = M(start) + Σ z_i F_i: the constant term moves to the start
        blocks.append((-coo.data[low], coo.row[low], coo.col[low],
                       L.value(d0) - L.margin * np.eye(k)))  # fmt: skip
        entries += k * k
    separate = entries >= SEPARATE_PROCESS_ENTRIES
    raw, z, r, seconds, Z = interruptible(_dsdp_run, c, blocks, d0.size, opts,
                                          separate=separate, capture=not verbose)  # fmt: skip
    d = d0 + z
    status = _status(raw, z, r)
    at_box = bool(np.all(np.isfinite(z)) and np.abs(z).max(initial=0.0) > _BOX_WARN * _BOX)
    gap = duality_gap(c, blocks, z, Z, offset=float(c @ d0))
    if raw == "DSDP_UNKNOWN" and status == "inaccurate" and not at_box and gap and gap.closes:
        status = "optimal"  # short of DSDP's tolerance, a minimum by its own multipliers
    if gap is not None:
        raw = f"{raw}, {gap}"
    if at_box:
        raw = f"{raw}, a decision at DSDP's box |d| ≤ {_BOX:g}"
    return status, f"{raw} (r = {r:.1e})", d, seconds, gap


@dataclass(frozen=True)
class DualityGap:
    """The primal objective of DSDP's point, the dual objective of its LMI multipliers.

    For ``min cᵀz`` s.t. ``mat(G_k z) ⪯ h_k`` and any Z_k ⪰ 0, the Lagrangian gives
    ``cᵀz ≥ −Σ⟨Z_k, h_k⟩ + sᵀz`` with ``s = c + Σ G_kᵀvec Z_k``: with s ≈ 0 the dual
    objective bounds the minimum from below.
    """

    primal: float
    dual: float
    residual: float  # ‖s‖∞ / max(1, ‖c‖∞)
    min_eigenvalue: float  # of the multipliers, relative to their largest entry

    @property
    def relative(self) -> float:
        """``(primal − dual) / max(1, |primal|)``."""
        return (self.primal - self.dual) / max(1.0, abs(self.primal))

    @property
    def closes(self) -> bool:
        """Whether the point is a minimum to :data:`GAP_ACCEPT`."""
        return bool(abs(self.relative) <= GAP_ACCEPT and self.residual <= RESIDUAL_ACCEPT
                    and self.min_eigenvalue >= -RESIDUAL_ACCEPT)  # fmt: skip

    def __str__(self) -> str:
        return (f"duality gap {self.relative:.1e} from its multipliers (dual {self.dual:.8g}, "
                f"residual {self.residual:.1e})")  # fmt: skip


def duality_gap(c: np.ndarray, blocks: list, z: np.ndarray, Z, offset: float = 0.0
                ) -> DualityGap | None:  # fmt: skip
    """The duality gap of a DSDP minimum from its point z and multipliers Z (None without a cost).

    ``blocks`` holds (values, vec rows, columns, h) of the lower triangle of each G_k, as
    DSDP takes them (:func:`dsdp_point`). ``offset`` is added to both objectives: the cost
    ``cᵀd₀`` of a start d₀, when z = d − d₀.

    Parameters
    ----------
    c : ndarray
        The cost vector of z.
    blocks : list
        The LMIs' lower triangles, as DSDP takes them.
    z : ndarray
        DSDP's point.
    Z
        DSDP's dual matrices, one per block.
    offset : float, optional
        Added to both objectives (the cost of a start).

    Returns
    -------
    DualityGap | None
        The gap and both objectives, or None when the program has no cost.
    """
    if Z is None or not np.any(c) or not np.all(np.isfinite(z)):
        return None
    dual, s, scale, low = 0.0, np.array(c, dtype=float), 0.0, 0.0
    for (vals, rows, cols, h), Zk in zip(blocks, Z, strict=True):
        col, row = np.divmod(rows, h.shape[0])
        dual -= float(np.sum(Zk * h))
        np.add.at(s, cols, vals * np.where(row == col, 1.0, 2.0) * Zk[row, col])
        scale = max(scale, float(np.abs(Zk).max(initial=0.0)))
        low = min(low, float(np.linalg.eigvalsh(Zk).min()))
    return DualityGap(float(c @ z) + offset, dual + offset,
                      float(np.abs(s).max()) / max(1.0, float(np.abs(c).max())),
                      low / max(scale, 1e-300))  # fmt: skip


def _gram_values(prog, lmis: list[LMI], d: np.ndarray) -> np.ndarray:
    """Scaled-svec Gram blocks ``M(d) − ε·I`` over each constraint's Gram basis."""
    parts = []
    for con, L in zip(prog.constraints, lmis, strict=True):
        M = np.zeros((con.expr.shape[0],) * 2)
        M[np.ix_(L.keep, L.keep)] = L.value(d)
        rows = np.array([i for i, _m in con.basis], dtype=np.int64)
        for blk in con.blocks:
            pairs = svec_pairs(blk.size)
            a, b = rows[blk[pairs[:, 0]]], rows[blk[pairs[:, 1]]]
            diag = pairs[:, 0] == pairs[:, 1]
            vals = M[a, b] - con.margin * diag
            parts.append(np.where(diag, vals, _SQRT2 * vals))
    return np.concatenate(parts) if parts else np.zeros(0)


# -- the dual (moment) form of a general SOS program ---------------------------------------
#: The dual form is built with a dense null-space basis of the free decisions' equations, and
#: DSDP's Schur complement is dense in y: a form for programs with few coefficient equations
#: (findbound, 625: 1.9 s). A 12×12 matrix SOS with 4 rules (2,100 equations) took 62 s
#: against Clarabel's 0.9 s.
DUAL_MAX_EQUATIONS = 2000


def _smat_columns(m: int) -> tuple[np.ndarray, np.ndarray]:
    """The (row, col) pair of each scaled-svec entry of an m×m block, and its smat factor."""
    pairs = svec_pairs(m)
    return pairs, np.where(pairs[:, 0] == pairs[:, 1], 1.0, 1.0 / _SQRT2)


def _svec(Z: np.ndarray) -> np.ndarray:
    """Scaled svec of a symmetric matrix (off-diagonals × √2), in :func:`svec_pairs` order."""
    pairs = svec_pairs(Z.shape[0])
    return Z[pairs[:, 0], pairs[:, 1]] * np.where(pairs[:, 0] == pairs[:, 1], 1.0, _SQRT2)


def dsdp_dual_point(prog, data, verbose: bool = False, gap_tol: float = 1e-7, max_iter: int = 200):
    """Solve a general SOS program's Gram form through its dual (moment) LMI with DSDP.

    The Gram form is ``min qᵀx  s.t.  A x = b,  x = [d; t]``, d free, t in PSD blocks.
    Its dual is ``max bᵀy  s.t.  A_dᵀy = q_d,  smat(q_t − A_tᵀy) ⪰ 0``: one LMI
    per Gram block in y, with ``y = y₀ + N z`` over the null space of ``A_dᵀ``.
    DSDP's multipliers of those LMIs are the Gram matrices themselves; d follows
    from ``A_d d = b − A_t t`` (exact at a KKT point). → (status, raw, x, seconds).

    Parameters
    ----------
    prog : SOSProgram
        The program.
    data : Assembled
        Its assembled Gram form.
    verbose : bool, optional
        Print DSDP's iterations.
    gap_tol : float, optional
        DSDP's relative duality-gap tolerance.
    max_iter : int, optional
        DSDP's iteration limit.

    Returns
    -------
    tuple
        ``(status, raw status, x, seconds)``, x the Gram form's point.
    """
    A = data.A_eq.tocsc()
    n_eq, n_dec = A.shape[0], data.n_dec
    if n_eq > DUAL_MAX_EQUATIONS:
        raise SOSError(f"the dsdp backend's dual form needs a dense null space of {n_eq} "
                       f"equations (limit {DUAL_MAX_EQUATIONS}); use clarabel")  # fmt: skip
    Ad, At = A[:, :n_dec].toarray(), A[:, n_dec:]
    qd, qt = data.q[:n_dec], data.q[n_dec:]
    if n_dec:
        y0 = np.linalg.lstsq(Ad.T, qd, rcond=None)[0]
        _u, sv, vt = np.linalg.svd(Ad.T, full_matrices=True)
        rank = int(np.sum(sv > 1e-12 * max(sv.max(initial=0.0), 1.0)))
        N = vt[rank:].T
    else:
        y0, N = np.zeros(n_eq), np.eye(n_eq)
    AtN = (At.T @ N) if N.size else np.zeros((At.shape[1], 0))
    s0 = qt - At.T @ y0
    blocks, t_off = [], 0
    for off, m in data.blocks:
        k = m * (m + 1) // 2
        lo = off - n_dec
        pairs, scale = _smat_columns(m)
        hi_, lo_ = pairs.max(axis=1), pairs.min(axis=1)
        rows = lo_ * m + hi_  # the lower-triangle entry in column-major vec: DSDP reads that
        coo = sp.coo_matrix(-(AtN[lo : lo + k] * scale[:, None]))  # mat(Gz) = smat(A_tᵀNz)
        h = np.zeros((m, m))
        h[pairs[:, 0], pairs[:, 1]] = s0[lo : lo + k] * scale
        h[pairs[:, 1], pairs[:, 0]] = h[pairs[:, 0], pairs[:, 1]]
        blocks.append((-coo.data, rows[coo.row], coo.col, h))
        t_off += k
    c = -(N.T @ data.b_eq)
    opts = {"DSDP_GapTolerance": float(gap_tol), "DSDP_MaxIts": int(max_iter),
            "DSDP_Monitor": 1 if verbose else 0}  # fmt: skip
    raw, _z, r, seconds, Z = interruptible(_dsdp_run, c, blocks, N.shape[1], opts,
                                          separate=n_eq >= SEPARATE_PROCESS_ENTRIES,
                                          capture=not verbose)  # fmt: skip
    # only a primal-dual feasible end is an answer here; verify() then checks the Gram point
    status = {"DSDP_PDFEASIBLE": "optimal", "DSDP_UNKNOWN": "inaccurate"}.get(raw, "failed")
    if Z is None or r > 1e-8:
        return "failed", f"{raw} (dual form, r = {r:.1e})", np.full(data.n_x, np.nan), seconds
    t = np.concatenate([_svec(Zk) for Zk in Z]) if Z else np.zeros(0)
    d = np.linalg.lstsq(Ad, data.b_eq - At @ t, rcond=None)[0] if n_dec else np.zeros(0)
    return status, f"{raw} (dual form, r = {r:.1e})", np.concatenate([d, t]), seconds


def _dsdp_run(c: np.ndarray, blocks: list, n: int, opts: dict):
    """One DSDP solve from plain arrays → (status, z, r, seconds, [Z_k]); picklable both ways.

    ``min cᵀz`` s.t. ``mat(G_k z) ⪯ h_k``; ``blocks`` holds (values, rows, cols, h_k) of the
    lower triangle of each G_k. Z_k are the multipliers of the LMIs (symmetrised).
    """
    from cvxopt import dsdp, matrix, spmatrix

    Gs = [spmatrix(v, i.tolist(), j.tolist(), (h.shape[0] ** 2, n)) for v, i, j, h in blocks]
    hs = [matrix(np.asfortranarray(h)) for *_g, h in blocks]
    t0 = time.perf_counter()
    raw, z, r, _zl, zs = dsdp.sdp(matrix(c.reshape(-1, 1)), Gs=Gs, hs=hs, gamma=1e8, beta=_BOX,
                                  options=opts)  # fmt: skip
    # DSDP fills the lower triangle of each multiplier only
    Z = None if zs is None else [np.tril(M) + np.tril(M, -1).T for M in (np.array(M) for M in zs)]
    zv = np.array(z).ravel() if z is not None else np.full(n, np.nan)
    return str(raw), zv, float(r), time.perf_counter() - t0, Z
