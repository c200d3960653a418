"""The scaling ladder: one plant family at n = 2, 4, …, 12 states, designed as a user would.

The family is a chain of k pendulums (n = 2k states) hanging side by side, neighbours coupled by
springs. The first pendulum swings far (sin θ₁ is its nonlinearity, a sector of the fuzzy model);
the others stay near the bottom, where the model keeps their sin θᵢ ≈ θᵢ, so the rule count stays
2 and the ladder measures the growth with the state dimension (every Lyapunov entry, every row
of every vertex block), not with the rules. A torque drives the first pendulum (and, with
``--inputs 2``, the last); every angle is measured, the first with a bias. The observer runs at
x̂ (``memberships = "independent"``, the default), so the certificate covers the loop that runs.

Each size is designed in a child process under ``/usr/bin/time -v`` (peak memory of the whole
process tree) with a time limit; the record holds, per size, the rules, the vertex conditions,
each stage's time, the peak memory and the status, and the fitted growth exponents
``time ∝ n^a`` over the sizes that finished (``benchmarks/results/ladder.json``;
docs/benchmarks.md).

    python benchmarks/ladder.py --sizes 2 4 6 --limit 600
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
G, LEN, MASS, DAMP, SPRING = 9.81, 1.0, 1.0, 0.3, 2.0
#: The LMI margin of every size. At the default 1e-3 Step I of the 6-state chain has no
#: solution (its probes: feasible at margin/100); the ladder measures cost, so one margin that
#: designs every size is fixed here.
MARGIN = 1e-5


def make_chain(k: int = 2, inputs: int = 1, nonlinear: int = 1):
    """The chain of ``k`` pendulums (``n = 2k``) with ``inputs`` torques (1 or 2); the first
    ``nonlinear`` of them swing far (sin θᵢ a sector each: 2^nonlinear rules)."""
    from toolbox.model.system import StochasticSystem

    th = [ca.SX.sym(f"theta{i + 1}") for i in range(k)]
    om = [ca.SX.sym(f"omega{i + 1}") for i in range(k)]
    u = [ca.SX.sym(f"tau{j + 1}") for j in range(inputs)]
    fa, fs = ca.SX.sym("f_a"), ca.SX.sym("f_s")
    drive = [0.0] * k
    drive[0] = u[0] + fa
    if inputs == 2:
        drive[-1] = drive[-1] + u[1]
    drift = []
    for i in range(k):
        gravity = ca.sin(th[i]) if i < nonlinear else th[i]  # the others stay near the bottom
        left = th[i - 1] - th[i] if i > 0 else 0.0
        right = th[i + 1] - th[i] if i < k - 1 else 0.0
        accel = (-G / LEN * gravity - DAMP * om[i] + SPRING * (left + right)
                 + drive[i] / (MASS * LEN**2))  # fmt: skip
        drift += [om[i], accel]
    states = [v for pair in zip(th, om, strict=True) for v in pair]
    noise = [0.0 if j % 2 == 0 else 0.02 * states[j] for j in range(2 * k)]
    units = {**{f"theta{i + 1}": "rad" for i in range(k)},
             **{f"omega{i + 1}": "rad/s" for i in range(k)},
             **{f"tau{j + 1}": "N·m" for j in range(inputs)}, "f_a": "N·m", "f_s": "rad"}  # fmt: skip
    return StochasticSystem(
        name=f"pendulum-chain-{k}", states=ca.vertcat(*states), inputs=ca.vertcat(*u),
        actuator_fault=fa, sensor_fault=fs, drift=ca.vertcat(*drift),
        diffusion=ca.vertcat(*noise), jump=ca.SX.zeros(2 * k), jump_intensity=0.0,
        output=ca.vertcat(th[0] + fs, *th[1:]),
        region={f"theta{i + 1}": (-1.0, 1.0) for i in range(min(nonlinear, k))}, units=units,
    )  # fmt: skip


#: The child: design one size and print its record as one JSON line.
_CHILD = """
import json, sys, time
sys.path.insert(0, {root!r}); sys.path.insert(0, {bench!r})
from ladder import make_chain
import toolbox
from toolbox.augmented.vertices import plant_gain_conditions
t0 = time.perf_counter()
fm = toolbox.fuzzy_model(make_chain({k}, {inputs}, {nonlinear}))
t_model = time.perf_counter() - t0
params = toolbox.DesignParameters(verification_samples=2000, margin={margin})
d = toolbox.design(fm, params, log=lambda line: print(line, file=sys.stderr, flush=True))
corners = len(d.scheduling["corners"])
conditions = len(plant_gain_conditions(fm.n_rules, corners, d.parameters.gain_scheduling,
                                       d.parameters.memberships)[1])
print("RECORD " + json.dumps({{"rules": fm.n_rules, "corners": corners, "conditions": conditions,
    "gains": d.parameters.gain_scheduling, "rho": d.rho, "check": d.check.max_eigenvalue,
    "seconds": {{"model": t_model, **d.timings}}}}))
"""


def run_size(k: int, inputs: int, limit: float, nonlinear: int = 1, tree: Path = ROOT) -> dict:
    """Design the chain of ``k`` pendulums in a child under ``/usr/bin/time -v``, with the
    toolbox of ``tree`` (this one, or a checkout of another commit)."""
    code = _CHILD.format(
        root=str(tree),
        bench=str(ROOT / "benchmarks"),
        k=k,
        inputs=inputs,
        margin=MARGIN,
        nonlinear=nonlinear,
    )
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "stderr"
        t0 = time.perf_counter()
        try:
            with log.open("w") as err:
                out = subprocess.run(["/usr/bin/time", "-v", sys.executable, "-c", code],
                                     stdout=subprocess.PIPE, stderr=err, text=True,
                                     timeout=limit, cwd=tmp, env={**os.environ})  # fmt: skip
            status = "designed" if out.returncode == 0 else f"failed (exit {out.returncode})"
            stdout = out.stdout
        except subprocess.TimeoutExpired:
            status, stdout = f"unfinished after {limit:g} s", ""
        wall = time.perf_counter() - t0
        text = log.read_text()
    peak = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
    record = next((json.loads(line[7:]) for line in stdout.splitlines()
                   if line.startswith("RECORD ")), {})  # fmt: skip
    last = [line for line in text.splitlines() if line.startswith("[design]")][-3:]
    return {"n": 2 * k, "inputs": inputs, "status": status, "wall_seconds": wall,
            "peak_gb": int(peak.group(1)) / 2**20 if peak else None, **record,
            "last_lines": last}  # fmt: skip


def growth(rows: list[dict], key: str) -> float | None:
    """The exponent a of ``key ∝ n^a``, least squares on log-log over the designed sizes."""
    pts = [(r["n"], r["seconds"][key]) for r in rows
           if r["status"] == "designed" and r.get("seconds", {}).get(key, 0) > 0]  # fmt: skip
    if len(pts) < 2:
        return None
    n, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(n, t, 1)[0])


def _commit(tree: Path) -> str:
    """The commit a checkout is at."""
    out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True, check=False)  # fmt: skip
    return out.stdout.strip() or "unknown"


def _line(route: str, row: dict) -> str:
    secs = row.get("seconds", {})
    nan = float("nan")
    return (f"{route:>8} n = {row['n']:2d}: {row['status']}, {row['wall_seconds']:.0f} s wall, peak "
            f"{row['peak_gb'] or nan:.2f} GB, rules {row.get('rules')}, conditions "
            f"{row.get('conditions')}, step1 {secs.get('step1', nan):.1f} s, step2 "
            f"{secs.get('step2', nan):.1f} s")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run the ladder (beside a baseline tree, when given) and write its record."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 6, 8, 10, 12],
                    help="state counts n (even)")  # fmt: skip
    ap.add_argument("--inputs", type=int, default=1, choices=(1, 2))
    ap.add_argument("--nonlinear", type=int, default=1, help="pendulums that swing far")
    ap.add_argument("--limit", type=float, default=600.0, help="seconds per size")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a checkout of another commit, run size by size beside this tree")  # fmt: skip
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "ladder.json")
    args = ap.parse_args(argv)
    trees = {"this": ROOT} if args.baseline is None else {"baseline": args.baseline, "this": ROOT}
    rows: dict[str, list[dict]] = {route: [] for route in trees}
    for n in args.sizes:
        for route, tree in trees.items():
            if rows[route] and not rows[route][-1]["status"].startswith("designed"):
                continue  # larger sizes take longer still
            row = run_size(n // 2, args.inputs, args.limit, args.nonlinear, tree)
            rows[route].append(row)
            print(_line(route, row), flush=True)
    exponents = {route: {k: growth(r, k) for k in ("step1", "step2", "total")}
                 for route, r in rows.items()}  # fmt: skip
    print("growth exponents (time ∝ n^a):", exponents)
    record = {"family": "pendulum chain", "nonlinear": args.nonlinear, "inputs": args.inputs,
              "margin": MARGIN, "limit_seconds": args.limit,
              "baseline": None if args.baseline is None else _commit(args.baseline),
              "routes": rows, "exponents": exponents}  # fmt: skip
    args.out.write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
