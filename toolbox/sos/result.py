"""Results of an SOS solve, and independent verification of the certificates.

A solver's "solved" is never taken on trust. :meth:`SOSResult.verify`
recomputes, from the returned decision values and Gram matrices, each
constraint's coefficient residual and each Gram block's smallest
eigenvalue. The Gram matrix is first projected onto the coefficient-matching
equations at the returned decision values (each Gram entry feeds exactly
one equation, so the projection is exact and cheap). The rule:

    a constraint holds when  λmin(Q) ≥ N · ‖r‖∞  and every residual that no
    Gram entry can absorb is ≤ 1e-9 · (1 + ‖coefficients‖∞),

with N the Gram dimension: then ``Q + E`` with ``|E_ij| ≤ ‖r‖∞`` is an exact
Gram matrix of the polynomial and is PSD (Gershgorin). Equality constraints
hold when their residual is ≤ 1e-9 · (1 + ‖coefficients‖∞).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .svec import svec_pairs

__all__ = ["ConstraintCheck", "SOSResult", "Verification"]

_SQRT2 = math.sqrt(2.0)
_EQ_TOL = 1e-9


@dataclass(frozen=True)
class ConstraintCheck:
    """Verification of one constraint."""

    name: str
    kind: str
    gram_size: int
    blocks: int
    lambda_min: float
    residual: float
    unabsorbed_residual: float
    raw_lambda_min: float
    raw_residual: float
    holds: bool

    def describe(self) -> str:
        """One line for logs.

        Returns
        -------
        str
            The constraint's name, residual, smallest Gram eigenvalue and verdict.
        """
        if self.kind == "equality":
            return f"{self.name}: equality residual {self.residual:.2e} → {'ok' if self.holds else 'FAILS'}"
        return (
            f"{self.name}: Gram {self.gram_size} in {self.blocks} block(s), λmin {self.lambda_min:.3e}, "
            f"residual {self.residual:.2e} (rule λmin ≥ {self.gram_size}·residual) "
            f"→ {'certified' if self.holds else 'NOT certified'}"
        )


@dataclass
class Verification:
    """Verification of every constraint of a result."""

    checks: list[ConstraintCheck] = field(default_factory=list)

    @property
    def holds(self) -> bool:
        """True when every constraint holds."""
        return all(c.holds for c in self.checks)

    @property
    def worst_margin(self) -> float:
        """min over SOS constraints of λmin − N·residual (positive: all certified)."""
        vals = [c.lambda_min - c.gram_size * c.residual for c in self.checks if c.kind == "sos"]
        return min(vals, default=math.inf)

    def failures(self) -> list[ConstraintCheck]:
        """The constraints that do not hold.

        Returns
        -------
        list[ConstraintCheck]
            Their checks, in the program's order.
        """
        return [c for c in self.checks if not c.holds]

    def summary(self) -> dict:
        """Plain-JSON summary.

        Returns
        -------
        dict
            ``holds``, the worst margin and residual, the failures' names.
        """
        sos = [c for c in self.checks if c.kind == "sos"]
        return {
            "constraints": len(self.checks),
            "holds": self.holds,
            "min_lambda": min((c.lambda_min for c in sos), default=None),
            "max_residual": max((c.residual for c in self.checks), default=None),
            "worst_margin": self.worst_margin if sos else None,
            "failures": [c.name for c in self.failures()],
        }


def gram_blocks_from_t(t: np.ndarray, sizes: list[int], margin: float) -> list[np.ndarray]:
    """Unpack scaled-svec Gram variables into symmetric blocks (plus ``margin·I``).

    Parameters
    ----------
    t : ndarray
        The scaled-svec entries of the blocks, concatenated.
    sizes : list[int]
        The order of each block.
    margin : float
        ε, added back on each block's diagonal.

    Returns
    -------
    list[ndarray]
        The symmetric Gram matrices.
    """
    out, off = [], 0
    for m in sizes:
        k = m * (m + 1) // 2
        Q = np.zeros((m, m))
        iu = svec_pairs(m)
        vals = t[off : off + k]
        diag = iu[:, 0] == iu[:, 1]
        Q[iu[:, 0], iu[:, 1]] = np.where(diag, vals, vals / _SQRT2)
        Q[iu[:, 1], iu[:, 0]] = Q[iu[:, 0], iu[:, 1]]
        out.append(Q + margin * np.eye(m))
        off += k
    return out


@dataclass
class SOSResult:
    """Outcome of :meth:`SOSProgram.solve`.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"inaccurate"``, ``"infeasible"``, ``"unbounded"`` or ``"failed"``,
        as reported by the solver (mapped). Whether the answer can be trusted is
        :attr:`certified`, decided by :meth:`verify`.
    solver_status : str
        The solver's own status text.
    objective : float or None
        Objective value (in the program's sense).
    infeasibility : dict or None
        For ``"infeasible"`` from the direct backend: the checked Farkas certificate.
    fallback_from : str or None
        When a :class:`~toolbox.sos.fallback.Fallback` solved again and its answer was kept:
        the first answer's backend and status.
    """

    prog: object
    data: object
    backend: str
    status: str
    solver_status: str
    x: np.ndarray
    objective: float | None
    solve_seconds: float
    iterations: int | None
    infeasibility: dict | None
    _verification: Verification | None = None
    fallback_from: str | None = None

    @property
    def decisions(self) -> np.ndarray:
        """Values of all decision variables."""
        return self.x[: self.data.n_dec]

    def value(self, expr):
        """Value of an expression at the solution.

        A scalar constant in x gives a float, a constant matrix an ndarray, and
        anything that depends on x a :class:`toolbox.sos.polymatrix.PolyMatrix`.

        Parameters
        ----------
        expr : AffinePoly
            An expression of the program's decisions.
        """
        pm = expr.numeric(self.decisions)
        if pm.degree == 0:
            val = pm.coeffs.sum(axis=0)
            return float(val[0, 0]) if val.shape == (1, 1) else val
        return pm

    def gram(self, constraint) -> list[np.ndarray]:
        """Gram blocks of an SOS constraint as returned by the solver (with its margin).

        Parameters
        ----------
        constraint : SOSConstraint
            One of the program's SOS constraints.

        Returns
        -------
        list[ndarray]
            One matrix per Gram block (its basis: ``constraint.blocks``).
        """
        k = self.prog.constraints.index(constraint)
        off = self.data.n_dec + self.data.t_offsets[k]
        return gram_blocks_from_t(
            self.x[off : off + constraint.n_gram], constraint.block_sizes, constraint.margin
        )

    def verify(self) -> Verification:
        """Recompute residuals and Gram eigenvalues; see the module docstring for the rule.

        Returns
        -------
        Verification
            The check of every constraint, computed once.
        """
        if self._verification is not None:
            return self._verification
        checks = []
        d = self.decisions
        for k, con in enumerate(self.prog.constraints):
            checks.append(self._check(k, con, d))
        self._verification = Verification(checks)
        return self._verification

    def _check(self, k: int, con, d: np.ndarray) -> ConstraintCheck:
        T = con.target
        vec = np.concatenate([[1.0], d])[: T.shape[1]]
        vec = np.pad(vec, (0, T.shape[1] - vec.size))
        target = T @ vec if T.shape[0] else np.zeros(0)
        scale = 1.0 + (float(np.max(np.abs(target))) if target.size else 0.0)
        if not np.all(np.isfinite(self.x)):
            return ConstraintCheck(
                con.name, con.kind, 0, 0, -math.inf, math.inf, math.inf, -math.inf, math.inf, False
            )
        if con.kind == "equality":
            res = float(np.max(np.abs(target))) if target.size else 0.0
            return ConstraintCheck(
                con.name,
                "equality",
                0,
                0,
                math.inf,
                res,
                res,
                math.inf,
                res,
                res <= _EQ_TOL * scale,
            )
        off = self.data.n_dec + self.data.t_offsets[k]
        t = self.x[off : off + con.n_gram].copy()
        rhs = target - con.margin_rhs
        raw_r = con.gram @ t - rhs
        raw_l = (
            min(
                float(np.linalg.eigvalsh(Q)[0]) for Q in gram_blocks_from_t(t, con.block_sizes, 0.0)
            )
            + con.margin
        )
        # project t onto the equations: each t entry feeds exactly one equation
        G = con.gram.tocsr()
        norms = np.asarray(G.multiply(G).sum(axis=1)).ravel()
        corr = np.where(norms > 0, raw_r / np.where(norms > 0, norms, 1.0), 0.0)
        t_proj = t - G.T @ corr
        r = G @ t_proj - rhs
        blocks = gram_blocks_from_t(t_proj, con.block_sizes, con.margin)
        lam = min((float(np.linalg.eigvalsh(Q)[0]) for Q in blocks), default=math.inf)
        reach = con.reachable
        absorbed = float(np.max(np.abs(r[reach]))) if reach.any() else 0.0
        unabsorbed = float(np.max(np.abs(r[~reach]))) if (~reach).any() else 0.0
        N = sum(con.block_sizes)
        holds = lam >= N * absorbed and unabsorbed <= _EQ_TOL * scale and lam >= 0.0
        return ConstraintCheck(
            con.name,
            "sos",
            N,
            len(con.blocks),
            lam,
            max(absorbed, unabsorbed),
            unabsorbed,
            raw_l,
            float(np.max(np.abs(raw_r))) if raw_r.size else 0.0,
            bool(holds),
        )

    @property
    def certified(self) -> bool:
        """A solution was returned and every constraint passes :meth:`verify`.

        The check is independent of the solver's own status: an ``"inaccurate"``
        solve whose certificate verifies is a valid certificate (its objective
        may just be slightly suboptimal).
        """
        return self.status in ("optimal", "inaccurate") and self.verify().holds

    @property
    def verdict(self) -> str:
        """``"certified"``, ``"not certified"``, ``"infeasible (certificate checked)"``, ..."""
        if self.status in ("optimal", "inaccurate"):
            word = "certified" if self.verify().holds else "not certified"
            return word if self.status == "optimal" else f"{word} (solver: inaccurate)"
        if self.status == "infeasible":
            if self.infeasibility is None:
                return "infeasible (certificate not checked)"
            return (
                "infeasible (certificate checked)"
                if self.infeasibility["holds"]
                else "infeasible (certificate does NOT check)"
            )
        return self.status

    def summary(self) -> str:
        """Readable summary with the verification of each constraint.

        Returns
        -------
        str
            Several lines: status, objective, one line per constraint.
        """
        lines = [
            f"{self.backend}: {self.status} ({self.solver_status}), {self.verdict}, "
            f"{self.solve_seconds:.3f} s"
        ]
        if self.objective is not None:
            lines.append(f"  objective {self.objective:.10g}")
        if self.status in ("optimal", "inaccurate"):
            lines += ["  " + c.describe() for c in self.verify().checks]
        if self.infeasibility:
            lines.append(f"  Farkas certificate: {self.infeasibility}")
        return "\n".join(lines)
