"""Large solver calls that Ctrl-C can stop.

Clarabel's solve runs in native code and does not look at Python's signals, so
an interrupt would wait for the whole solve (90 s on the AGV's Step II). A
large problem is solved instead in a fresh child process ("spawn": a child
forked from a process whose solver threads already ran can deadlock); the
parent waits on a pipe, where a KeyboardInterrupt lands at once, and then ends
the child. Small problems, where starting a process (about 0.5 s) would cost
more than the solve, stay in-process, in a worker thread: Clarabel releases
the GIL while it solves, so the main thread keeps waiting where a Ctrl-C lands
at once (a 7-s Step I below the process threshold delayed Ctrl-C by as much).
The interrupted solve then finishes in the background and its answer is dropped.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

from .errors import SolverProcessError

__all__ = ["HEARTBEAT_SECONDS", "IN_PROCESS_ENV", "heartbeat", "interruptible", "progress_wanted"]

#: How often a long solve reports that it is still running.
HEARTBEAT_SECONDS = 10.0
#: How often the waiting main thread wakes up (a Ctrl-C lands within this).
_POLL_SECONDS = 0.05

_SINK: ContextVar[tuple[Callable[[str], None], float] | None] = ContextVar("spfs_heartbeat",
                                                                          default=None)
#: An iteration line of Clarabel's table: iteration, primal and dual cost, gap.
_ITERATION = re.compile(r"^\s*(\d+)\s+([+-]?\d\.\d+e[+-]\d+)\s+([+-]?\d\.\d+e[+-]\d+)"
                        r"\s+(\d\.\d+e[+-]\d+)")


@contextmanager
def heartbeat(report: Callable[[str], None], every: float = HEARTBEAT_SECONDS) -> Iterator[None]:
    """While active, a solve that runs longer than ``every`` seconds calls ``report`` with one
    line every ``every`` seconds: the time elapsed and, where the solver prints its iterations
    (Clarabel in a child process), the iteration, the primal objective and the gap.

    Parameters
    ----------
    report : callable
        Receives the line (``"solving: 40 s, iteration 23, objective 1.234e+03, gap 1.2e-04"``).
    every : float
        Seconds between lines.
    """
    token = _SINK.set((report, float(every)))
    try:
        yield
    finally:
        _SINK.reset(token)


def progress_wanted(separate: bool) -> bool:
    """Whether a solve should print its iterations for the heartbeat: a heartbeat is active
    and the solve runs in a child process, whose output it reads."""
    return (_SINK.get() is not None and separate
            and os.environ.get(IN_PROCESS_ENV) != "1")  # fmt: skip


class _Beat:
    """The heartbeat of one wait: a line every ``every`` seconds, from a progress file."""

    def __init__(self, progress: str | None = None) -> None:
        self.sink = _SINK.get()
        self.t0 = time.perf_counter()
        self.due = self.sink[1] if self.sink else float("inf")
        self.progress = progress

    def tick(self) -> None:
        elapsed = time.perf_counter() - self.t0
        if self.sink is None or elapsed < self.due:
            return
        self.due += self.sink[1]
        self.sink[0](f"solving: {elapsed:.0f} s" + _last_iteration(self.progress))


def _last_iteration(path: str | None) -> str:
    """``", iteration k, objective …, gap …"`` from the last iteration line of ``path``."""
    if path is None:
        return ""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 8192))
            lines = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return ""
    for line in reversed(lines):
        m = _ITERATION.match(line)
        if m:
            return (f", iteration {m.group(1)}, objective {float(m.group(2)):.6g}, "
                    f"gap {float(m.group(4)):.2g}")  # fmt: skip
    return ""

#: Set to 1 to run every solver call in-process and in the calling thread (a debugger, a
#: platform without processes).
IN_PROCESS_ENV = "SPFS_SOLVE_IN_PROCESS"


def _child(inbox, outbox) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides, and ends us with SIGTERM
    try:
        fn, args, progress = inbox.recv()
        if progress is not None:  # the solver's own output, for the parent's heartbeat
            fd = os.open(progress, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 1)
            os.close(fd)
        outbox.send(("ok", fn(*args)))
    except BaseException as exc:
        outbox.send(("error", exc))
    finally:
        inbox.close()
        outbox.close()


def _start_ignoring_interrupts(proc) -> None:
    """Start the child with SIGINT ignored from its first instruction.

    An ignored signal stays ignored across exec, and Python then leaves it so:
    a Ctrl-C while the child still imports its modules would otherwise print a
    traceback from the child. Only the main thread may change signal handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        proc.start()
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        proc.start()
    finally:
        signal.signal(signal.SIGINT, previous)


def _in_thread(fn: Callable[..., Any], args: tuple) -> Any:
    """``fn(*args)`` in a daemon thread while the main thread waits (interruptibly)."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args)  # only the main thread receives KeyboardInterrupt
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = fn(*args)
        except BaseException as exc:  # handed to the caller below
            box["error"] = exc

    worker = threading.Thread(target=run, name="spfs-solve", daemon=True)
    beat = _Beat()
    worker.start()
    while worker.is_alive():
        worker.join(_POLL_SECONDS)
        beat.tick()
    if "error" in box:
        raise box["error"]
    return box["value"]



def interruptible(fn: Callable[..., Any], *args: Any, separate: bool = True,
                  capture: bool = True) -> Any:  # fmt: skip
    """``fn(*args)`` in a child process (``separate``) or a worker thread; Ctrl-C stops the
    wait at once (and ends the child).

    ``fn`` must be a module-level function and its arguments and result picklable. Under an
    active :func:`heartbeat` a long wait reports every few seconds; with ``capture`` the
    child's standard output (the solver's iteration table) goes to a file the heartbeat
    reads, instead of the terminal.

    Raises
    ------
    KeyboardInterrupt
        After ending the child, when the parent is interrupted.
    SolverProcessError
        When the child dies without an answer (killed, out of memory).
    """
    if os.environ.get(IN_PROCESS_ENV) == "1":
        return fn(*args)
    if not separate:
        return _in_thread(fn, args)
    if not (capture and progress_wanted(separate)):
        return _in_child(fn, args, None)
    with tempfile.TemporaryDirectory(prefix="spfs-solve-") as tmp:
        return _in_child(fn, args, os.path.join(tmp, "progress.txt"))


def _in_child(fn: Callable[..., Any], args: tuple, progress: str | None) -> Any:
    """``fn(*args)`` in a spawned child; the solver's output goes to ``progress`` if given."""
    ctx = multiprocessing.get_context("spawn")
    inbox, to_child = ctx.Pipe(duplex=False)
    receive, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(inbox, send), daemon=True)
    # the problem goes through the pipe, not start(): start() then returns as soon as the
    # child exists, and the time SIGINT is ignored does not grow with the problem (a Ctrl-C
    # while a large problem was handed over was lost)
    _start_ignoring_interrupts(proc)
    send.close()
    inbox.close()
    beat = _Beat(progress)
    try:
        to_child.send((fn, args, progress))
        while not receive.poll(_POLL_SECONDS):
            beat.tick()
        kind, value = receive.recv()
    except KeyboardInterrupt:
        proc.terminate()
        proc.join()
        raise
    except EOFError:
        proc.join()
        raise SolverProcessError(
            f"the solver process ended without an answer (exit code {proc.exitcode}); out of "
            f"memory? Set {IN_PROCESS_ENV}=1 to solve in-process and see"
        ) from None
    finally:
        to_child.close()
        receive.close()
    proc.join()
    if kind == "error":
        raise value
    return value
