"""Step II benchmark: chordal split of every vertex LMI against one PSD cone per vertex.

Run (from the repository root)::

    python benchmarks/synthesis_bench.py --repeats 3 --out benchmarks/results/synthesis.json

Both routes solve the same Step II (same Step I, same scale c, ρ minimised)
side by side in one run; the table gives the medians of the solve time, the
ratio, peak memory of the solve (tracemalloc does not see Clarabel's Rust
allocations, so the resident-set growth is reported), ρ_min and whether the
vertex LMIs are certified. ``--agv`` adds the AGV problem (the paper's 4-rule
model, scheduled gains, c = 3; about 2 min per repeat and route, the dense
route needs about 3 GB).
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "tests"))


def _problem(name: str):
    from toolbox.augmented.vertices import (
        augmented_rules,
        corner_states,
        scheduling_corners,
        scheduling_variables,
    )
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
    from toolbox.fuzzy.lipschitz import lipschitz_constants
    from toolbox.synthesis.certificate import design_weights as _weights
    from toolbox.synthesis.parameters import DesignParameters
    from toolbox.synthesis.step1 import solve_step1
    from toolbox.synthesis.step1_design import step1_performance as _step1_performance

    if name == "pendulum":
        from conftest import small_pendulum

        fm = polynomial_fuzzy_model(small_pendulum())
        # the leaky treatment, as in the recorded results (the split is the same for both)
        params = DesignParameters(
            Q_T=[2.0, 1.0],
            scheduling_bounds={},
            rho="minimise",
            fault_treatment="leak",
            fault_leak=0.95,
            gain_scheduling="pdc",
        )
    else:
        from toolbox.models import agv

        fm = polynomial_fuzzy_model(agv(), mode="operating-points")
        params = DesignParameters(
            rho="minimise", gain_scheduling="scheduled", fault_treatment="leak", fault_leak=0.95
        )
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, params.scheduling_bounds)
    rules = augmented_rules(fm, params.leaky_faults, corner_states(fm, variables, corners))
    L_poi = lipschitz_constants(fm.system)["o"].upper
    kappa = fm.system.jump_intensity * ((1 + L_poi) ** 2 - 1) / 2 + params.step1_decay
    w = _weights(fm, params, rules.n_aug, rules.n_fa, rules.n_fs)
    s1 = solve_step1(
        rules, kappa, params.gain_scheduling, params.margin,
        performance=_step1_performance(w, params.prescribed_rho),
    )  # fmt: skip
    return rules, s1, w, params


def _run(problem, chordal: bool) -> dict:
    from toolbox.synthesis.step2 import solve_step2

    rules, s1, w, params = problem
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    r = solve_step2(rules, s1, w, 3.0, None, params.gain_scheduling, params.margin, chordal=chordal)
    seconds = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "seconds": seconds,
        "solve_seconds": r.summary["solve_seconds"],
        "rho_min": r.rho,
        "certified": bool(r.feasible),
        "peak_rss_growth_mb": (rss1 - rss0) / 1024.0,
    }


def _machine() -> str:
    import os

    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--agv", action="store_true", help="include the AGV Step II")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    names = ["pendulum"] + (["agv"] if args.agv else [])
    rows = []
    for name in names:
        problem = _problem(name)
        runs = {True: [], False: []}
        for _ in range(args.repeats):
            for chordal in (True, False):  # interleaved: same machine state for both routes
                runs[chordal].append(_run(problem, chordal))
        med = {k: statistics.median(x["solve_seconds"] for x in v) for k, v in runs.items()}
        row = {
            "problem": name,
            "repeats": args.repeats,
            "chordal_solve_s": med[True],
            "dense_solve_s": med[False],
            "speedup": med[False] / med[True],
            "rho_min_chordal": runs[True][0]["rho_min"],
            "rho_min_dense": runs[False][0]["rho_min"],
            "certified_chordal": all(x["certified"] for x in runs[True]),
            "certified_dense": all(x["certified"] for x in runs[False]),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        Path(args.out).write_text(
            json.dumps({"machine": _machine(), "rows": rows}, indent=2) + "\n"
        )
    print(
        "\n| problem | chordal solve (median) | one cone per vertex | ratio | ρ_min | certified |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['problem']} | {r['chordal_solve_s']:.2f} s | {r['dense_solve_s']:.2f} s | "
            f"{r['speedup']:.2f}× | {r['rho_min_chordal']:.4g} / {r['rho_min_dense']:.4g} | "
            f"{r['certified_chordal']} / {r['certified_dense']} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
