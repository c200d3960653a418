"""Interrupts at random moments of `spfs design` and `spfs run`, each followed by a rerun.

Each trial starts a command on a zoo plant, sends a Ctrl-C to its process group (SIGINT) or a
scheduler's SIGTERM to the parent alone at a moment drawn uniformly over the command's own
duration, and checks what a user would check:

- the exit code is 130 (SIGINT) or 143 (SIGTERM), or 0 if the command had finished;
- stderr holds one line about it and no traceback;
- no process of the command is left (workers, solver child);
- no artefact is partial (every JSON present loads), and a rerun into the same folder ends 0.

Run: ``python benchmarks/interrupt_trials.py --trials 30 --out benchmarks/results/interrupts.json``
(about 15 min on 2 cores). The draws are seeded (SeedSequence), so a run can be repeated.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "examples" / "zoo"
sys.path.insert(0, str(ROOT / "tests"))
from processes import alive, descendants  # noqa: E402 - the tests' own, one copy


def _commands(out: Path) -> dict[str, list[str]]:
    model = f"{ZOO / 'pendulum.py'}:make_system"
    config = str(ZOO / "pendulum.toml")
    return {
        "design": ["design", model, "--config", config, "--out", str(out / "design.json")],
        "run": ["run", model, "--config", config, "--out", str(out), "--runs", "2"],
    }


def _run(args: list[str], env: dict) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "toolbox", *args], capture_output=True,
                          text=True, env=env, timeout=900)  # fmt: skip
    return done.returncode, done.stderr, time.perf_counter() - t0


def _artefacts_whole(out: Path) -> bool:
    for path in out.rglob("*.json"):
        try:
            json.loads(path.read_text())
        except (OSError, ValueError):
            return False
    return True


def _complete(command: str, out: Path) -> bool:
    """Whether the command's whole output is there (its work was done before the signal)."""
    wanted = (
        ["design.json"] if command == "design" else ["design.json", "metrics.json", "generated"]
    )
    return all((out / name).exists() for name in wanted)


def trial(command: str, how: str, fraction: float, duration: float, out: Path, env: dict) -> dict:
    """One interrupted command and its rerun."""
    args = _commands(out)[command]
    proc = subprocess.Popen([sys.executable, "-m", "toolbox", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    buf = bytearray()
    reader = threading.Thread(target=lambda: [buf.extend(c) for c in iter(
        lambda: proc.stderr.read1(4096), b"")], daemon=True)  # fmt: skip
    reader.start()
    delay = fraction * duration
    deadline = time.perf_counter() + delay
    below: set[int] = set()
    while time.perf_counter() < deadline and proc.poll() is None:
        below |= descendants(proc.pid)
        time.sleep(0.02)
    below |= descendants(proc.pid)
    finished = proc.poll() is not None
    t0 = time.perf_counter()
    if not finished:
        if how == "SIGINT":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
    proc.wait(timeout=300)
    stopped = time.perf_counter() - t0
    reader.join(timeout=10)
    err = buf.decode(errors="replace")
    time.sleep(0.5)
    left = sorted(c for c in below if alive(c))
    expected = 0 if finished else (130 if how == "SIGINT" else 143)
    if proc.returncode == 0 and _complete(command, out):  # the signal came after the work
        finished, expected = True, 0
    line = "spfs: interrupted" if how == "SIGINT" else "spfs: terminated (SIGTERM)"
    whole = _artefacts_whole(out)
    rerun_rc, rerun_err, _ = _run(args, env)
    ok = (proc.returncode == expected and "Traceback" not in err and not left and whole
          and rerun_rc == 0 and (finished or (err.count(line) == 1 and stopped < 5.0)))  # fmt: skip
    return {"command": command, "signal": how, "at_s": round(delay, 3), "finished_first": finished,
            "exit_code": proc.returncode, "expected": expected, "stopped_in_s": round(stopped, 3),
            "one_line": finished or err.count(line) == 1, "traceback": "Traceback" in err,
            "processes_left": left, "artefacts_whole": whole, "rerun_exit_code": rerun_rc,
            "rerun_error": rerun_err.strip().splitlines()[-1:] if rerun_rc else [],
            "stderr_tail": [] if ok else err.strip().splitlines()[-12:],
            "ok": bool(ok)}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--work", default="/tmp/spfs-interrupts")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "interrupts.json"))
    opts = ap.parse_args()
    env = {**os.environ, "MPLBACKEND": "Agg"}
    work = Path(opts.work)
    rng = np.random.default_rng(np.random.SeedSequence(opts.seed))
    durations = {}
    for command in ("design", "run"):  # each command's own duration, uninterrupted
        out = work / f"clean-{command}"
        rc, err, seconds = _run(_commands(out)[command], env)
        if rc != 0:
            raise SystemExit(f"{command} failed without an interrupt: {err[-2000:]}")
        durations[command] = seconds
    rows = []
    for k in range(opts.trials):
        command = ("design", "run")[k % 2]
        how = ("SIGINT", "SIGTERM")[(k // 2) % 2]
        fraction = float(rng.uniform(0.05, 0.95))
        out = work / f"trial-{k:02d}"
        rows.append(trial(command, how, fraction, durations[command], out, env))
        r = rows[-1]
        print(f"{k:2d} {command:6s} {how:7s} at {r['at_s']:6.2f} s: exit {r['exit_code']} "
              f"(want {r['expected']}), stopped in {r['stopped_in_s']:.2f} s, left "
              f"{r['processes_left']}, rerun {r['rerun_exit_code']} → {'ok' if r['ok'] else 'FAIL'}",
              flush=True)  # fmt: skip
        for line in r["stderr_tail"]:
            print(f"     | {line}", flush=True)
    summary = {"trials": len(rows), "ok": sum(r["ok"] for r in rows),
               "interrupted": sum(not r["finished_first"] for r in rows),
               "durations_s": {k: round(v, 2) for k, v in durations.items()},
               "max_stop_s": max((r["stopped_in_s"] for r in rows if not r["finished_first"]),
                                 default=None), "rows": rows}  # fmt: skip
    Path(opts.out).write_text(json.dumps(summary, indent=1) + "\n")
    print(
        f"{summary['ok']} of {summary['trials']} trials ok ({summary['interrupted']} interrupted)"
    )
    return 0 if summary["ok"] == summary["trials"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
