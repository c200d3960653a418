"""The recertification solve (P̄ whole, gains fixed) with DSDP, begun at 0 against at Step II's point.

Run (from the repository root)::

    python benchmarks/recertify_bench.py --repeats 3 --out benchmarks/results/recertify.json

One design of each route (recertification off) gives Step I, Step II and the
program of the recertification; that program is then solved side by side in one
run, alternately, ``--repeats`` times each: DSDP from d = 0 (no start, as before)
and from Step II's certificate (``start``, :func:`toolbox.synthesis.step2.recertify_start`).
The table gives the medians of the solve, ρ, the relative difference of the two ρ,
and whether the vertex LMIs hold at each answer.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

#: route → (design file, model factory "module:function").
ROUTES = {
    "paper": (ROOT / "examples/agv/design_hinf.toml", "toolbox.models:agv"),
    "ship": (ROOT / "examples/ship/design.toml", "examples.ship.model:make_system"),
}


def _captured(route: str):
    """Run the route's design without recertifying; return what the recertification gets."""
    import importlib

    import toolbox.synthesis.design as design_module
    from toolbox.app.config import load_config
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model

    path, factory = ROUTES[route]
    cfg = load_config(path)
    module, name = factory.split(":")
    fm = polynomial_fuzzy_model(getattr(importlib.import_module(module), name)(),
                                mode=cfg.mode, reduction=cfg.reduction)  # fmt: skip
    seen = {}
    original = design_module.recertified

    def capture(posed, s1, s2, fixed_L=None):
        seen.update(setup=posed, s1=s1, s2=s2, params=posed.params, fixed_L=fixed_L)
        return s2

    design_module.recertified = capture
    try:
        design_module.design(fm, replace(cfg.parameters, recertify=True), log=lambda *_: None)
    finally:
        design_module.recertified = original
    return seen


def _solve(seen: dict, warm: bool) -> dict:
    from toolbox.synthesis.step2 import recertify_start, solve_step2

    s, p = seen["setup"], seen["params"]
    gains = seen["s2"].L if seen["fixed_L"] is None else seen["fixed_L"]
    t = time.perf_counter()
    r = solve_step2(s.rules, seen["s1"], s.weights, 1.0, None, p.gain_scheduling, p.margin,
                    "dsdp", observer_disk=None, feedforward=p.feedforward_mode, fixed_L=gains,
                    mismatch=s.mismatch, lyapunov_structure="full",
                    start=recertify_start(seen["s1"], seen["s2"]) if warm else None)  # fmt: skip
    return {"wall_s": time.perf_counter() - t, "solve_s": r.summary["solve_seconds"],
            "rho": r.rho, "holds": bool(r.summary["vertex_lmis"]["holds"]),
            "status": r.summary["solver_status"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--routes", nargs="+", choices=list(ROUTES), default=list(ROUTES))
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rows = []
    for route in args.routes:
        seen = _captured(route)
        runs = {"cold": [], "warm": []}
        for k in range(args.repeats):
            for kind in runs:
                runs[kind].append(_solve(seen, kind == "warm"))
                last = runs[kind][-1]
                print(f"{route:6s} {kind} {k + 1}/{args.repeats}: solve {last['solve_s']:.2f} s, "
                      f"ρ {last['rho']:.8g}, holds {last['holds']}", flush=True)  # fmt: skip
        row = {"route": route, "step2_rho": seen["s2"].rho, "runs": runs}
        for kind, rs in runs.items():
            row[f"{kind}_median_solve_s"] = statistics.median(r["solve_s"] for r in rs)
            row[f"{kind}_rho"] = rs[0]["rho"]
            row[f"{kind}_holds"] = all(r["holds"] for r in rs)
        row["rho_relative_difference"] = abs(row["warm_rho"] - row["cold_rho"]) / row["cold_rho"]
        rows.append(row)
    print(f"\n{'route':6s} {'from 0':>9s} {'from Step II':>13s} {'ρ from 0':>12s} "
          f"{'ρ from II':>12s} {'Δρ/ρ':>8s} holds")  # fmt: skip
    for r in rows:
        print(f"{r['route']:6s} {r['cold_median_solve_s']:7.2f} s {r['warm_median_solve_s']:11.2f} s "
              f"{r['cold_rho']:12.8g} {r['warm_rho']:12.8g} {r['rho_relative_difference']:8.1e} "
              f"{r['cold_holds'] and r['warm_holds']}")  # fmt: skip
    if args.out:
        machine = {"python": platform.python_version(), "cores": os.cpu_count()}
        doc = {"machine": machine, "repeats": args.repeats, "rows": rows}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        tmp.replace(args.out)


if __name__ == "__main__":
    main()
