"""Constraint generation: an LMI program with many similar constraints solved on a working set.

Robust LMIs with one condition per vertex have far more conditions than are active at the
optimum. The program is solved on a working set of them; every condition is then checked at
the answer by its smallest eigenvalue (one small dense eigenproblem each), the most violated
ones join the set, and the program is solved again from the last answer. When no condition
is violated, the answer satisfies them all; it minimises a relaxation of the program, so it
is the whole program's minimum, not an approximation of it. Its certificate is then checked
on every condition, as any other answer's (:meth:`toolbox.sos.result.SOSResult.verify`).

Measured on the programs this serves in docs/benchmarks.md ("Constraint generation").
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["Round", "WorkingSet", "generate"]

#: A condition is violated when its smallest eigenvalue is below its margin by more than this:
#: nothing, since the certificate's check (:meth:`~toolbox.sos.result.SOSResult.verify`)
#: refuses any Gram eigenvalue below zero beyond the round-off of its residual.
VIOLATION_TOL = 0.0


@dataclass(frozen=True)
class WorkingSet:
    """Which constraints are generated, and how fast the working set grows.

    Parameters
    ----------
    members : frozenset of str
        Names of the constraints to generate over (a robust condition's vertices); every
        other constraint of the program is in the working set from the start.
    initial : int, optional
        How many members the first round holds, spread evenly over their order.
    add : int, optional
        How many of the most violated members join in each round.
    max_rounds : int, optional
        Rounds before the program is solved with every constraint, from the last answer.
    """

    members: frozenset
    initial: int = 4
    add: int = 4
    max_rounds: int = 30

    def __post_init__(self) -> None:
        for name in ("initial", "add", "max_rounds"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"WorkingSet.{name} must be a positive integer, got {value!r}")
        object.__setattr__(self, "members", frozenset(self.members))

    def first(self, names: Sequence[str]) -> list[int]:
        """The constraints of the first round, by index.

        Parameters
        ----------
        names : sequence of str
            The program's constraint names, in order.

        Returns
        -------
        list of int
            Every non-member, and :attr:`initial` members spread evenly over their order.
        """
        member = [k for k, n in enumerate(names) if n in self.members]
        others = [k for k, n in enumerate(names) if n not in self.members]
        if len(member) <= self.initial:
            return sorted(others + member)
        picks = np.linspace(0, len(member) - 1, self.initial).round().astype(int)
        return sorted(others + [member[i] for i in np.unique(picks)])


@dataclass(frozen=True)
class Round:
    """One solve of the working set: its size, the answer's objective and what it violated."""

    size: int
    objective: float
    violated: int
    worst: float  # smallest eigenvalue minus margin over every constraint
    seconds: float


def generate(
    ws: WorkingSet,
    names: Sequence[str],
    solve: Callable[[list[int], np.ndarray], tuple],
    slack: Callable[[np.ndarray], np.ndarray],
    objective: Callable[[np.ndarray], float],
    start: np.ndarray,
) -> tuple[tuple, list[int], list[Round]]:
    """Solve on a growing working set until the answer violates no constraint.

    Parameters
    ----------
    ws : WorkingSet
    names : sequence of str
        The program's constraint names, in order.
    solve : callable
        ``solve(indices, start) → (status, raw, d, seconds, extra)``: the program restricted to
        the constraints ``indices``, begun at ``start``.
    slack : callable
        ``slack(d)``: every constraint's smallest eigenvalue minus its margin.
    objective : callable
        ``objective(d)``: the program's cost at d (for the progress lines).
    start : ndarray
        Where the first round begins.

    Returns
    -------
    tuple
        ``(answer, working_set, rounds)``: the last solve's answer (as ``solve`` returns
        it), the indices it was solved on, and one :class:`Round` per solve. When the rounds
        run out, or a round's status is not a minimum, the last answer is returned as it is.
    """
    W = ws.first(names)
    d, rounds = np.asarray(start, dtype=float), []
    for _ in range(ws.max_rounds):
        answer = solve(W, d)
        status, d = answer[0], answer[2]
        if status not in ("optimal", "inaccurate") or not np.all(np.isfinite(d)):
            return answer, W, rounds  # a relaxation infeasible or failed: the caller decides
        s = slack(d)
        outside = np.setdiff1d(np.arange(len(names)), W)
        bad = outside[s[outside] < -VIOLATION_TOL]
        rounds.append(Round(len(W), objective(d), int(bad.size), float(s.min()), answer[3]))
        logger.info(f"[sos]   working set {len(W)} of {len(names)} LMIs: objective "
                    f"{objective(d):.7g}, {bad.size} violated (worst {s.min():.2e}), "
                    f"{answer[3]:.1f} s")  # fmt: skip
        if bad.size == 0:
            return answer, W, rounds
        W = sorted(W + bad[np.argsort(s[bad], kind="stable")][: ws.add].tolist())
    logger.info(f"[sos]   working set: {ws.max_rounds} rounds, still violated; every LMI once more")
    W = list(range(len(names)))
    answer = solve(W, d)
    worst = float(slack(answer[2]).min()) if np.all(np.isfinite(answer[2])) else math.nan
    rounds.append(Round(len(W), objective(answer[2]), 0, worst, answer[3]))
    return answer, W, rounds
