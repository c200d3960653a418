"""Large solver calls that Ctrl-C can stop.

Clarabel's solve runs in native code and does not look at Python's signals, so an
interrupt would wait for the whole solve, a minute or more on a large Step II. A large
problem is solved instead in a fresh child process, started at its own entry point
(``python -c`` with a few lines that read the problem from a pipe), never by
``multiprocessing``: a spawned child re-imports the user's main module, so a script
without an ``if __name__ == "__main__":`` guard ran its design again inside the child
and the hand-over broke (and a child forked from a process whose solver threads already
ran can deadlock). The parent waits, where a KeyboardInterrupt lands at once, and then
ends the child; the child ends itself if its parent disappears, so none is left behind.
Small problems, where starting a process (about 0.5 s) would cost more than the solve,
stay in-process, in a worker thread: Clarabel releases the GIL while it solves, so the
main thread keeps waiting where a Ctrl-C lands at once (a Step I below the process
threshold, solved in the main thread, had delayed Ctrl-C by its whole solve). The
interrupted solve then finishes in the background and its answer is dropped."""

from __future__ import annotations

import os
import pickle
import re
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from contextvars import ContextVar
from typing import Any

from .errors import SolverProcessError

__all__ = ["HEARTBEAT_SECONDS", "IN_PROCESS_ENV", "heartbeat", "interruptible", "progress_wanted"]

#: How often a long solve reports that it is still running.
HEARTBEAT_SECONDS = 10.0
#: How often the waiting main thread wakes up (a Ctrl-C lands within this).
_POLL_SECONDS = 0.05

_SINK: ContextVar[tuple[Callable[[str], None], float] | None] = ContextVar(
    "spfs_heartbeat", default=None
)
#: An iteration line of Clarabel's table: iteration, primal and dual cost, gap.
_ITERATION = re.compile(
    r"^\s*(\d+)\s+([+-]?\d\.\d+e[+-]\d+)\s+([+-]?\d\.\d+e[+-]\d+)"
    r"\s+(\d\.\d+e[+-]\d+)"
)


@contextmanager
def heartbeat(report: Callable[[str], None], every: float = HEARTBEAT_SECONDS) -> Iterator[None]:
    """While active, a solve that runs longer than ``every`` seconds calls ``report`` with one
    line every ``every`` seconds: the time elapsed and, where the solver prints its iterations
    (Clarabel in a child process), the iteration, the primal objective and the gap; DSDP's
    table is not read, since turning its monitor on changes where DSDP ends.

    Parameters
    ----------
    report : callable
        Receives the line (``"solving: 40 s, iteration 23, objective 1.234e+03, gap 1.2e-04"``).
    every : float
        Seconds between lines.

    Yields
    ------
    None
    """
    token = _SINK.set((report, float(every)))
    try:
        yield
    finally:
        _SINK.reset(token)


def progress_wanted(separate: bool) -> bool:
    """Whether a solve should print its iterations for the heartbeat: a heartbeat is active
    and the solve runs in a child process, whose output it reads.

    Parameters
    ----------
    separate : bool
        Whether the solve runs in a child process.

    Returns
    -------
    bool
    """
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


#: The child's entry point: it reads the parent's ``sys.path`` and the problem from its standard
#: input first (so the parent's write never waits on the child's imports), then imports what
#: the problem needs. It never imports the user's main module.
_BOOT = (
    "import pickle, struct, sys\n"
    "def _blob():\n"
    "    n, = struct.unpack('<Q', sys.stdin.buffer.read(8))\n"
    "    return sys.stdin.buffer.read(n)\n"
    "path, problem = _blob(), _blob()\n"
    "sys.path[:] = pickle.loads(path)\n"
    "from toolbox.sos.interrupt import _serve\n"
    "_serve(problem, sys.argv[1])\n"
)
#: How often the child checks that its parent is still there.
_ORPHAN_CHECK_SECONDS = 0.5


def _end_if_orphaned(parent: int) -> None:
    """In the child: exit once the parent is gone (killed, or ended by a scheduler's SIGTERM)."""
    while True:
        time.sleep(_ORPHAN_CHECK_SECONDS)
        if os.getppid() != parent:
            os._exit(1)


def _serve(problem: bytes, answer: str) -> None:
    """In the child: solve ``problem`` and write ``("ok", value)`` or ``("error", exc)`` to the
    file ``answer`` (written whole, then renamed, so a half-written answer is never read)."""
    parent = int(os.environ["SPFS_SOLVER_PARENT"])
    threading.Thread(target=_end_if_orphaned, args=(parent,), daemon=True).start()
    try:
        fn, args, progress = pickle.loads(problem)
        if progress is not None:  # the solver's own output, for the parent's heartbeat
            fd = os.open(progress, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 1)
            os.close(fd)
        reply: tuple = ("ok", fn(*args))
    except BaseException as exc:
        reply = ("error", exc)
    try:
        data = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # an answer or an error that does not pickle
        data = pickle.dumps(
            (
                "error",
                SolverProcessError(
                    f"the solver process's answer could not be sent back: {exc!r} ({reply[1]!r})"
                ),
            )
        )
    with open(answer + ".part", "wb") as fh:
        fh.write(data)
    os.replace(answer + ".part", answer)


def _start_ignoring_interrupts(start: Callable[[], Any]) -> Any:
    """``start()``, a child's start, with SIGINT ignored from the child's first instruction.

    An ignored signal stays ignored across exec, and Python then leaves it so:
    a Ctrl-C while the child still imports its modules would otherwise print a
    traceback from the child. Only the main thread may change signal handlers;
    the parent's handler, whatever it was, is put back.
    """
    if threading.current_thread() is not threading.main_thread():
        return start()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return start()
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

    Parameters
    ----------
    fn : Callable[..., Any]
        A module-level function (picklable).
    *args
        Its arguments (picklable).
    separate : bool, optional
        Run it in a child process; else in a worker thread.
    capture : bool, optional
        Capture the child's output for the heartbeat (else it reaches the terminal).

    Returns
    -------
    Any
        ``fn(*args)``.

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
    """``fn(*args)`` in a child started at :data:`_BOOT`; its output goes to ``progress`` if given."""
    problem = pickle.dumps((fn, args, progress), protocol=pickle.HIGHEST_PROTOCOL)
    path = pickle.dumps(list(sys.path))
    with tempfile.TemporaryDirectory(prefix="spfs-answer-") as tmp:
        answer = os.path.join(tmp, "answer.pickle")
        env = {**os.environ, "SPFS_SOLVER_PARENT": str(os.getpid())}
        proc = _start_ignoring_interrupts(
            lambda: subprocess.Popen(
                [sys.executable, "-c", _BOOT, answer], stdin=subprocess.PIPE, env=env
            )
        )
        beat = _Beat(progress)
        try:
            # the problem goes through the pipe once the child exists: a Ctrl-C during a
            # large hand-over raises here at once (with SIGINT ignored it was lost)
            try:
                proc.stdin.write(_framed(path) + _framed(problem))
                proc.stdin.close()
            except BrokenPipeError:  # the child died on its way up; its exit code says how
                pass
            while proc.poll() is None:
                time.sleep(_POLL_SECONDS)
                beat.tick()
        finally:
            if proc.poll() is None:  # interrupted, or the hand-over failed: end the child now
                proc.terminate()
                proc.wait()
            with suppress(OSError):
                proc.stdin.close()
        if not os.path.exists(answer):
            raise SolverProcessError(
                f"the solver process ended without an answer (exit code {proc.returncode}); out "
                f"of memory? Set {IN_PROCESS_ENV}=1 to solve in-process and see"
            )
        with open(answer, "rb") as fh:
            kind, value = pickle.load(fh)
    if kind == "error":
        raise value
    return value


def _framed(blob: bytes) -> bytes:
    """``blob`` with its length in front, as :data:`_BOOT` reads it."""
    return struct.pack("<Q", len(blob)) + blob
