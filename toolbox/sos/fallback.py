"""When one backend's answer cannot be trusted: which backend solves again, and which answer is kept.

A backend's verdict on a program is one of :data:`VERDICTS`. DSDP gives no certificate of
infeasibility and can stall where Clarabel does not; Clarabel's round-off can leave a large
Gram matrix slightly indefinite where DSDP's answer holds. A :class:`Fallback` names the
verdicts of the first answer on which a second backend solves again (the same program, or
another formulation of it with the same decisions), and how the two answers are compared.
:meth:`toolbox.sos.SOSProgram.solve` applies a sequence of them in order; the answer records
where it came from in :attr:`~toolbox.sos.SOSResult.fallback_from`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

#: What an answer is, as the fallback policy sees it.
VERDICTS = ("trusted", "inaccurate", "uncertified", "infeasible", "failed")
#: How a fallback's answer is kept: always; when it is trusted; when it is trusted and its
#: objective is better (in the program's sense) than the first answer's, or that one is not.
KEEPS = ("always", "trusted", "better")


def verdict(res) -> str:
    """The verdict of one answer.

    Parameters
    ----------
    res : SOSResult
        A solve's answer.

    Returns
    -------
    str
        ``"trusted"`` (solved to the solver's accuracy, certificate checked), ``"inaccurate"``
        (solved short of it, certificate checked), ``"uncertified"`` (an answer whose
        certificate fails), ``"infeasible"`` or ``"failed"`` (no answer: any other status).
    """
    if res.status in ("optimal", "inaccurate"):
        if not res.certified:
            return "uncertified"
        return "trusted" if res.status == "optimal" else "inaccurate"
    return "infeasible" if res.status == "infeasible" else "failed"


@dataclass(frozen=True)
class Fallback:
    """One step of the policy: on a first answer whose verdict is in ``when``, solve again.

    Parameters
    ----------
    backend : str
        The backend that solves again (a name :meth:`SOSProgram.solve` accepts).
    when : tuple of str
        The first answer's verdicts (:data:`VERDICTS`) that call for it.
    keep : str or callable
        ``"always"``, ``"trusted"`` or ``"better"`` (:data:`KEEPS`), or ``keep(first, second)``
        returning True when the second answer replaces the first.
    program : callable, optional
        Builds another formulation of the program (the same decisions, say without a
        clique split) for the second solve; by default the same program is solved again.
    label : str, optional
        How :attr:`SOSResult.fallback_from` names the first answer; by default its backend
        and solver status.
    """

    backend: str
    when: tuple[str, ...]
    keep: str | Callable = "trusted"
    program: Callable | None = None
    label: Callable | None = None

    def __post_init__(self):
        from .errors import SOSError

        bad = [w for w in self.when if w not in VERDICTS]
        if bad:
            raise SOSError(f"Fallback: unknown verdict '{bad[0]}'; known: {', '.join(VERDICTS)}")
        if isinstance(self.keep, str) and self.keep not in KEEPS:
            raise SOSError(f"Fallback: unknown keep '{self.keep}'; known: {', '.join(KEEPS)}")

    def kept(self, first, second) -> bool:
        """Whether the second answer replaces the first.

        Parameters
        ----------
        first, second : SOSResult
            The answer that called for this fallback, and the fallback's own.

        Returns
        -------
        bool
        """
        if callable(self.keep):
            return bool(self.keep(first, second))
        if self.keep == "always":
            return True
        good = verdict(second) in ("trusted", "inaccurate")
        if self.keep == "trusted" or not good:
            return good
        if verdict(first) not in ("trusted", "inaccurate"):
            return True
        if second.objective is None or first.objective is None:
            return first.objective is None
        sign = -1.0 if getattr(first.prog, "sense", "min") == "max" else 1.0
        return sign * second.objective < sign * first.objective


def solve_with_fallbacks(prog, backend: str, fallbacks: Sequence[Fallback], solve: Callable):
    """Solve ``prog`` with ``backend``, then apply each fallback whose verdict matches.

    Parameters
    ----------
    prog : SOSProgram
        The program.
    backend : str
        The first backend.
    fallbacks : sequence of Fallback
        Tried in order, each on the answer kept so far; a kept answer's fallbacks are not
        applied again (a second solve never calls for a third).
    solve : callable
        ``solve(program, backend) -> SOSResult``, one solve with the caller's settings.

    Returns
    -------
    SOSResult
        The answer kept, its :attr:`fallback_from` naming the first answer when it is a
        fallback's.
    """
    first = res = solve(prog, backend)
    for fb in fallbacks:
        if verdict(first) not in fb.when or res is not first:
            continue
        other = solve(prog if fb.program is None else fb.program(), fb.backend)
        if fb.kept(first, other):
            label = fb.label(first) if fb.label is not None else None
            other.fallback_from = label or f"{first.backend}: {first.solver_status}"
            res = other
    return res
