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
import shutil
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

__all__ = [
    "HEARTBEAT_SECONDS",
    "IN_PROCESS_ENV",
    "heartbeat",
    "interruptible",
    "progress_wanted",
    "solver_session",
]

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
    "from toolbox.sos.interrupt import _serve, _watch_parent\n"
    "_watch_parent()\n"
    "_serve(problem)\n"
)
#: The entry point of a :func:`solver_session`'s child: as :data:`_BOOT`, then one problem
#: after another until its standard input closes.
_BOOT_SESSION = (
    "import pickle, struct, sys\n"
    "def _blob():\n"
    "    head = sys.stdin.buffer.read(8)\n"
    "    if len(head) < 8:\n"
    "        return None\n"
    "    n, = struct.unpack('<Q', head)\n"
    "    return sys.stdin.buffer.read(n)\n"
    "sys.path[:] = pickle.loads(_blob())\n"
    "from toolbox.sos.interrupt import _serve, _watch_parent\n"
    "_watch_parent()\n"
    "while (problem := _blob()) is not None:\n"
    "    _serve(problem)\n"
)
#: How often the child checks that its parent is still there.
_ORPHAN_CHECK_SECONDS = 0.5


def _end_if_orphaned(parent: int) -> None:
    """In the child: exit once the parent is gone (killed, or ended by a scheduler's SIGTERM)."""
    while True:
        time.sleep(_ORPHAN_CHECK_SECONDS)
        if os.getppid() != parent:
            os._exit(1)


def _watch_parent() -> None:
    """In the child: end it once its parent is gone (a thread, started once)."""
    parent = int(os.environ["SPFS_SOLVER_PARENT"])
    threading.Thread(target=_end_if_orphaned, args=(parent,), daemon=True).start()


def _serve(problem: bytes) -> None:
    """In the child: solve ``problem`` and write ``("ok", value)`` or ``("error", exc)`` to the
    file it names (written whole, then renamed, so a half-written answer is never read)."""
    answer, payload = pickle.loads(problem)  # a path and bytes: nothing to import
    saved = None
    try:
        fn, args, progress = pickle.loads(payload)  # what fails to import is answered too
        if progress is not None:  # the solver's own output, for the parent's heartbeat
            saved = os.dup(1)
            fd = os.open(progress, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 1)
            os.close(fd)
        reply: tuple = ("ok", fn(*args))
    except BaseException as exc:
        reply = ("error", exc)
    finally:
        if saved is not None:  # a session's next problem writes where the child began
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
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
    session = _SESSION.get()
    if session is not None:
        return session.solve(fn, args, capture and progress_wanted(separate))
    if not (capture and progress_wanted(separate)):
        return _in_child(fn, args, None)
    with tempfile.TemporaryDirectory(prefix="spfs-solve-") as tmp:
        return _in_child(fn, args, os.path.join(tmp, "progress.txt"))


def _in_child(fn: Callable[..., Any], args: tuple, progress: str | None) -> Any:
    """``fn(*args)`` in a child started at :data:`_BOOT`; its output goes to ``progress`` if given."""
    path = pickle.dumps(list(sys.path))
    with tempfile.TemporaryDirectory(prefix="spfs-answer-") as tmp:
        answer = os.path.join(tmp, "answer.pickle")
        problem = _problem(fn, args, progress, answer)
        proc = _start_child(_BOOT)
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
            raise _no_answer(proc.returncode)
        return _answer(answer)


def _problem(fn: Callable[..., Any], args: tuple, progress: str | None, answer: str) -> bytes:
    """What a child reads: where to answer, and the call, pickled apart (see :func:`_serve`)."""
    call = pickle.dumps((fn, args, progress), protocol=pickle.HIGHEST_PROTOCOL)
    return pickle.dumps((answer, call), protocol=pickle.HIGHEST_PROTOCOL)


def _start_child(boot: str) -> subprocess.Popen:
    """A solver child at its entry point ``boot``, with SIGINT ignored and its parent named."""
    env = {**os.environ, "SPFS_SOLVER_PARENT": str(os.getpid())}
    return _start_ignoring_interrupts(
        lambda: subprocess.Popen([sys.executable, "-c", boot], stdin=subprocess.PIPE, env=env)
    )


def _no_answer(code: int | None) -> SolverProcessError:
    return SolverProcessError(
        f"the solver process ended without an answer (exit code {code}); out of memory? Set "
        f"{IN_PROCESS_ENV}=1 to solve in-process and see"
    )


def _answer(path: str) -> Any:
    """The value in a child's answer file, or its error raised."""
    with open(path, "rb") as fh:
        kind, value = pickle.load(fh)
    if kind == "error":
        raise value
    return value


class _Session:
    """One solver child that serves the solves of a :func:`solver_session`, one at a time."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.tmp: str | None = None
        self.count = 0

    def solve(self, fn: Callable[..., Any], args: tuple, capture: bool) -> Any:
        if self.proc is None or self.proc.poll() is not None:
            self.close()
            self.tmp = tempfile.mkdtemp(prefix="spfs-session-")
            self.proc = _start_child(_BOOT_SESSION)
            self._send(pickle.dumps(list(sys.path)))
        self.count += 1
        answer = os.path.join(self.tmp, f"answer-{self.count}.pickle")
        progress = os.path.join(self.tmp, f"progress-{self.count}.txt") if capture else None
        beat = _Beat(progress)
        try:
            self._send(_problem(fn, args, progress, answer))
            while not os.path.exists(answer) and self.proc.poll() is None:
                time.sleep(_POLL_SECONDS)
                beat.tick()
        except BaseException:  # interrupted: the child is ended with the wait
            self.close(at_once=True)
            raise
        if not os.path.exists(answer):
            code = self.proc.returncode
            self.close()
            raise _no_answer(code)
        try:
            return _answer(answer)
        finally:
            with suppress(OSError):
                os.remove(answer)

    def _send(self, blob: bytes) -> None:
        try:
            self.proc.stdin.write(_framed(blob))
            self.proc.stdin.flush()
        except BrokenPipeError:  # the child died; the wait reports its exit code
            pass

    def close(self, at_once: bool = False) -> None:
        """End the child (it leaves when its input closes; ``at_once``: now, mid-solve) and
        remove the session's files."""
        if self.proc is not None:
            if at_once and self.proc.poll() is None:
                self.proc.terminate()
            with suppress(OSError):
                self.proc.stdin.close()
            try:
                self.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait()
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
        self.proc, self.tmp = None, None


_SESSION: ContextVar[_Session | None] = ContextVar("spfs_solver_session", default=None)


@contextmanager
def solver_session() -> Iterator[None]:
    """Within it, the solves :func:`interruptible` runs in a child process share one child.

    A child's start costs about 0.5 s (the interpreter and the SOS engine's imports); the
    rounds of constraint generation, a dozen or more solves, pay it once. Ctrl-C ends the
    child as it would end a child of its own; a child that dies is reported, and the next solve
    starts another. Nested sessions are one.

    Yields
    ------
    None
    """
    if _SESSION.get() is not None:
        yield
        return
    session = _Session()
    token = _SESSION.set(session)
    try:
        yield
    finally:
        _SESSION.reset(token)
        session.close()


def _framed(blob: bytes) -> bytes:
    """``blob`` with its length in front, as :data:`_BOOT` reads it."""
    return struct.pack("<Q", len(blob)) + blob
