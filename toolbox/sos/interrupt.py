"""Large solver calls that Ctrl-C can stop.

Clarabel's solve runs in native code and does not look at Python's signals, so
an interrupt would wait for the whole solve (90 s on the AGV's Step II). A
large problem is solved instead in a fresh child process ("spawn": a child
forked from a process whose solver threads already ran can deadlock); the
parent waits on a pipe, where a KeyboardInterrupt lands at once, and then ends
the child. Small problems, where starting a process (about 0.5 s) would cost
more than the solve, stay in-process.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

from .errors import SOSError

__all__ = ["IN_PROCESS_ENV", "interruptible"]

#: Set to 1 to run every solver call in-process (a debugger, a platform without processes).
IN_PROCESS_ENV = "SPFS_SOLVE_IN_PROCESS"


def _child(inbox, outbox) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides, and ends us with SIGTERM
    try:
        fn, args = inbox.recv()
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


def interruptible(fn: Callable[..., Any], *args: Any, separate: bool = True) -> Any:
    """``fn(*args)`` in a child process (``separate``); Ctrl-C ends the child at once.

    ``fn`` must be a module-level function and its arguments and result picklable.

    Raises
    ------
    KeyboardInterrupt
        After ending the child, when the parent is interrupted.
    SOSError
        When the child dies without an answer (killed, out of memory).
    """
    if not separate or os.environ.get(IN_PROCESS_ENV) == "1":
        return fn(*args)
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
    try:
        to_child.send((fn, args))
        kind, value = receive.recv()
    except KeyboardInterrupt:
        proc.terminate()
        proc.join()
        raise
    except EOFError:
        proc.join()
        raise SOSError(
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
