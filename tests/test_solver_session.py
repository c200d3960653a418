"""toolbox.sos.interrupt.solver_session: the solves of constraint generation share one child."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from processes import recording_popen

from toolbox.sos import interrupt
from toolbox.sos.errors import SolverProcessError


def _raise(message: str) -> None:
    raise ValueError(message)


def test_the_solves_of_a_session_share_one_child_that_ends_with_it(monkeypatch):
    monkeypatch.delenv(interrupt.IN_PROCESS_ENV, raising=False)
    started = recording_popen(monkeypatch)
    with interrupt.solver_session():
        pids = [interrupt.interruptible(os.getpid) for _ in range(3)]
        with interrupt.solver_session():  # nested: the same session
            pids.append(interrupt.interruptible(os.getpid))
    assert len(set(pids)) == 1 and pids[0] != os.getpid() and len(started) == 1
    assert started[0].wait(timeout=10) == 0  # it left when its input closed
    assert interrupt.interruptible(os.getpid) not in pids  # outside: a child of its own


def test_an_error_in_a_session_is_raised_and_the_child_serves_on(monkeypatch):
    monkeypatch.delenv(interrupt.IN_PROCESS_ENV, raising=False)
    started = recording_popen(monkeypatch)
    with interrupt.solver_session():
        with pytest.raises(ValueError, match="bad round"):
            interrupt.interruptible(_raise, "bad round")
        assert interrupt.interruptible(os.getpid) == started[0].pid
    assert len(started) == 1


def test_a_child_that_dies_in_a_session_is_reported_and_replaced(monkeypatch):
    monkeypatch.delenv(interrupt.IN_PROCESS_ENV, raising=False)
    started = recording_popen(monkeypatch)
    with interrupt.solver_session():
        with pytest.raises(SolverProcessError, match=r"exit code 3"):
            interrupt.interruptible(os._exit, 3)
        assert interrupt.interruptible(os.getpid) == started[1].pid
    assert len(started) == 2


def test_a_ctrl_c_in_a_session_ends_its_child_at_once(monkeypatch, ctrl_c_raises):
    monkeypatch.delenv(interrupt.IN_PROCESS_ENV, raising=False)
    started = recording_popen(monkeypatch)
    threading.Timer(1.5, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), interrupt.solver_session():
        interrupt.interruptible(time.sleep, 60.0)
    assert time.monotonic() - t0 < 10.0
    assert started[0].wait(timeout=10) is not None


def test_a_call_the_child_cannot_import_is_answered_with_its_error(monkeypatch, tmp_path):
    """A function the child cannot unpickle (its module is not on the child's path) comes back
    as that error, in a session and alone, not as a child that died without an answer."""
    import sys

    monkeypatch.delenv(interrupt.IN_PROCESS_ENV, raising=False)
    (tmp_path / "only_here.py").write_text("def f():\n    return 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import only_here

    monkeypatch.setattr(interrupt.sys, "path", [p for p in sys.path if p != str(tmp_path)])
    with pytest.raises(ModuleNotFoundError, match="only_here"):
        interrupt.interruptible(only_here.f)
    with interrupt.solver_session():
        with pytest.raises(ModuleNotFoundError, match="only_here"):
            interrupt.interruptible(only_here.f)
        assert interrupt.interruptible(os.getpid) != os.getpid()
