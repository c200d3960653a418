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

from .errors import SOSError

logger = logging.getLogger(__name__)

__all__ = ["Round", "WorkingSet", "generate"]

#: A condition is violated when its smallest eigenvalue is below its margin by more than this:
#: nothing, since the certificate's check (:meth:`~toolbox.sos.result.SOSResult.verify`)
#: refuses any Gram eigenvalue below zero beyond the round-off of its residual.
VIOLATION_TOL = 0.0
#: A condition is active when its slack, its smallest eigenvalue less its margin, is at most
#: this, in the margin's own units, and it is not violated: the progress lines count them; the
#: active conditions are the ones the optimum rests on, on which an interior-point answer keeps
#: about 10⁻⁵ of slack. (A fraction of the largest slack counted 218 of 219 active beside one
#: large slack.)
ACTIVE_TOL = 1e-3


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
        How many of the most violated members join in the first rounds. It doubles after a
        round that repaired no more than those that joined (the violated count fell by at most
        the number added): near-copies of one condition (PDC pairs) stay violated by hundreds,
        and a fixed few a round would not reach them in :attr:`max_rounds`.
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
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise SOSError(f"WorkingSet.{name} must be a positive integer, got {value!r}")
        object.__setattr__(self, "members", frozenset(self.members))

    def step(self, rounds: Sequence[Round], last: int) -> int:
        """How many violated members may join after these rounds.

        Parameters
        ----------
        rounds : sequence of Round
            The rounds so far, the newest last.
        last : int
            How many may have joined after the round before the newest.

        Returns
        -------
        int
            ``last``, doubled when the newest round repaired no more than joined before it
            (``add`` after the first round).
        """
        if len(rounds) < 2:
            return self.add
        before, now = rounds[-2], rounds[-1]
        joined = now.size - before.size
        return 2 * last if before.violated - now.violated <= joined else last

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
    active: int = 0  # constraints at the answer within ACTIVE_TOL of their margin
    gap: float | None = None  # the solver's relative duality gap, when it reports one

    def describe(self, total: int) -> str:
        """One progress line.

        Parameters
        ----------
        total : int
            How many constraints the program has.

        Returns
        -------
        str
            Size, objective, gap, active and violated conditions, the worst, the time.
        """
        gap = "" if self.gap is None else f", gap {self.gap:.1e}"
        return (f"working set {self.size} of {total} LMIs: objective {self.objective:.7g}{gap}, "
                f"{self.active} active, {self.violated} violated (worst {self.worst:.2e}), "
                f"{self.seconds:.1f} s")  # fmt: skip


def _round(size: int, objective: float, s: np.ndarray, violated: int, answer: tuple) -> Round:
    """The record of one solve from its slacks and the solver's answer."""
    finite = s[np.isfinite(s)]
    gap = getattr(answer[4], "relative", None) if len(answer) > 4 else None
    return Round(size, objective, violated, float(finite.min()) if finite.size else math.nan, answer[3],
                 int(np.sum((finite >= -VIOLATION_TOL) & (finite <= ACTIVE_TOL))), gap)  # fmt: skip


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
        ``solve(indices, start) → (status, raw, d, seconds, gap)``: the program restricted to
        the constraints ``indices``, begun at ``start``; ``gap`` has a ``relative`` duality
        gap, or is None.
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
    d, rounds, step = np.asarray(start, dtype=float), [], ws.add
    for _ in range(ws.max_rounds):
        answer = solve(W, d)
        status, d = answer[0], answer[2]
        if status not in ("optimal", "inaccurate") or not np.all(np.isfinite(d)):
            return answer, W, rounds  # a relaxation infeasible or failed: the caller decides
        s = slack(d)
        outside = np.setdiff1d(np.arange(len(names)), W)
        bad = outside[s[outside] < -VIOLATION_TOL]
        rounds.append(_round(len(W), objective(d), s, int(bad.size), answer))
        logger.info(f"[sos]   {rounds[-1].describe(len(names))}")
        if bad.size == 0:
            return answer, W, rounds
        step = ws.step(rounds, step)
        W = sorted(W + bad[np.argsort(s[bad], kind="stable")][:step].tolist())
    logger.info(f"[sos]   working set: {ws.max_rounds} rounds, still violated; every LMI once more")
    W = list(range(len(names)))
    answer = solve(W, d)
    s = slack(answer[2]) if np.all(np.isfinite(answer[2])) else np.full(len(names), math.nan)
    rounds.append(_round(len(W), objective(answer[2]), s, int(np.sum(s < -VIOLATION_TOL)), answer))
    logger.info(f"[sos]   {rounds[-1].describe(len(names))}")
    return answer, W, rounds
