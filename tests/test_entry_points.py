"""The quick tour from every way a user runs Python: ``python -c``, standard input, an
interactive shell and a notebook (``python file.py`` is tests/test_docs.py).

None needs an ``if __name__ == "__main__":`` guard: the solver's child process is started at
its own entry point and never imports the user's main module. With "spawn" it re-imported a
script's main module and ran the design again inside the child (BrokenPipeError in the
parent). Each test here checks the tour's promised output, so a solve that failed would show.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest
from docs_blocks import ROOT, blocks, missing, run_python, workdir

TOUR = blocks(ROOT / "README.md")[0]
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


def _check(done: subprocess.CompletedProcess, how: str) -> None:
    assert done.returncode == 0, f"{how} exited {done.returncode}:\n{done.stderr[-3000:]}"
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    lost = missing(TOUR.promised, done.stdout)
    assert not lost, f"{how} did not print {lost}; it printed:\n{done.stdout[-3000:]}"


@needs_gcc
def test_the_tour_runs_through_python_c(tmp_path):
    _check(run_python(["-c", TOUR.code], workdir(tmp_path)), "python -c")


@needs_gcc
def test_the_tour_runs_from_standard_input(tmp_path):
    _check(run_python(["-"], workdir(tmp_path), stdin=TOUR.code), "python - < tour.py")


_INTERACTIVE = """\
import time
from toolbox.sos import interrupt
started = []
real = interrupt.subprocess.Popen
interrupt.subprocess.Popen = lambda *a, **k: started.append(real(*a, **k)) or started[-1]
answer = interrupt.interruptible(time.perf_counter)
print("answer from a child:", len(started) == 1 and answer > 0)
"""


def test_a_solve_in_a_child_process_from_an_interactive_shell(tmp_path):
    """``python -i``: the main module is the interactive console. The mechanism itself (one
    child process, started and answered) is what runs; the tour's design is the same code."""
    done = run_python(["-i"], tmp_path, stdin=_INTERACTIVE)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "answer from a child: True" in done.stdout, (done.stdout, done.stderr[-3000:])
    assert "Traceback" not in done.stderr, done.stderr[-3000:]


@needs_gcc
def test_the_tour_runs_in_a_notebook(tmp_path):
    """The tour as a notebook, one cell per paragraph, executed headless by a Jupyter kernel
    (nbclient, from the test extra): design, simulate and codegen, with the tour's output."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    cells = [c.strip() for c in TOUR.code.split("\n\n") if c.strip()]
    assert len(cells) >= 3 and any("codegen.generate" in c for c in cells)
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells])
    cwd = workdir(tmp_path)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                     resources={"metadata": {"path": str(cwd)}})  # fmt: skip
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        client.execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    printed = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", [])
                      if o.get("output_type") == "stream" and o.get("name") == "stdout")  # fmt: skip
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors
    lost = missing(TOUR.promised, printed)
    assert not lost, f"the notebook did not print {lost}; it printed:\n{printed[-3000:]}"
    assert (cwd / "results" / "c" / "agv_ftc.c").is_file()


_UNGUARDED_POOL = """\
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
import sys
import toolbox

sys.path.insert(0, "examples/zoo")
from pendulum import make_scenario

source = "examples/zoo/pendulum.py:make_system"
fm = toolbox.fuzzy_model(toolbox.load_system(source))
d = toolbox.design(fm, log=lambda line: None)
d.source = source
pool = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))
toolbox.simulate(d, make_scenario(horizon=1.0), runs=2, executor=pool)
"""


def test_a_spawn_pool_of_the_users_own_names_the_guard_it_needs(tmp_path):
    """The one case where a guard cannot be avoided: a process pool the user made with
    "spawn" re-imports the script in every worker. The worker stops at its first toolbox
    call with GuardRequiredError, and the parent's simulate says what the cause is, instead
    of a bare BrokenProcessPool."""
    cwd = workdir(tmp_path)
    (cwd / "script.py").write_text(_UNGUARDED_POOL)
    done = run_python(["script.py"], cwd)
    assert done.returncode == 1, (done.stdout[-2000:], done.stderr[-3000:])
    assert (
        "GuardRequiredError: toolbox.fuzzy_model was called while a worker process" in done.stderr
    )
    parent = [
        ln
        for ln in done.stderr.splitlines()
        if ln.startswith("toolbox.errors.ToolboxError: a simulation worker process died")
    ]
    assert parent, done.stderr[-3000:]  # the workers' own tracebacks may print after it
    assert 'if __name__ == "__main__":' in parent[0], parent[0]
