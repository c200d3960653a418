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
import signal
import threading
from collections.abc import Callable
from typing import Any

from .errors import SOSError

__all__ = ["IN_PROCESS_ENV", "interruptible"]

#: Set to 1 to run every solver call in-process and in the calling thread (a debugger, a
#: platform without processes).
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
    worker.start()
    while worker.is_alive():
        worker.join(_POLL_SECONDS)
    if "error" in box:
        raise box["error"]
    return box["value"]


#: How often the waiting main thread wakes up (a Ctrl-C lands within this).
_POLL_SECONDS = 0.05


def interruptible(fn: Callable[..., Any], *args: Any, separate: bool = True) -> Any:
    """``fn(*args)`` in a child process (``separate``) or a worker thread; Ctrl-C stops the
    wait at once (and ends the child).

    ``fn`` must be a module-level function and its arguments and result picklable.

    Raises
    ------
    KeyboardInterrupt
        After ending the child, when the parent is interrupted.
    SOSError
        When the child dies without an answer (killed, out of memory).
    """
    if os.environ.get(IN_PROCESS_ENV) == "1":
        return fn(*args)
    if not separate:
        return _in_thread(fn, args)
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
