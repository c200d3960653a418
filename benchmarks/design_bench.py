"""Whole-design wall time of the AGV routes, Step II with DSDP against Clarabel's chordal form.

Run (from the repository root)::

    python benchmarks/design_bench.py --repeats 3 --clarabel-repeats 1 \\
        --out benchmarks/results/design.json

``--routes paper paper-coupled`` runs some of them only.

Side by side in one run, each design in a fresh process (what ``spfs design``
costs a user, imports included), medians over the repeats:

* the paper's route, ``examples/agv/design_hinf.toml`` (4 rules, scheduled gains,
  observer disk, ρ minimised, the loop then certified again with P̄ whole);
* the same without that recertification (``recertify = false``: Step II's diagonal P̄);
* the paper's route with the coupled Lyapunov matrix in Step II (``lyapunov_structure =
  "coupled"``, the tight-certificate issue's; the same targets bind it), recertified;
* the default design, ``examples/agv/design.toml`` (exact 18-rule sector model,
  Kalman gains with start-up gains, ρ minimised: P̄ whole by constraint generation over its
  144 vertex LMIs); ``default-whole``, the same over every LMI at once (the route before
  constraint generation); ``default-prescribed``, the same file at its former ρ = 2·10⁶;
* the AGV's loop that runs in its moving frame, ``examples/agv/design_frame.toml`` (``frame``:
  the observer at x̂, input ranges declared, the paper's observer route, 27 rules, 108 vertex
  conditions, constraint generation);
* a new user's cart-pole (``benchmarks/cartpole.py``, every default, 32 rules) with PDC gains
  (``cartpole-pdc``: 1024 vertex conditions), with common gains (``cartpole-common``: 32), and
  with PDC gains over every LMI at once (``cartpole-pdc-whole``, the route before constraint
  generation);

each with ``backend_step2 = "dsdp"`` (the default: vertex LMIs whole, DSDP) and
``"clarabel"`` (the former default: chordal split, Clarabel). Reported per run:
wall time, the design's own Step II time, peak resident memory (the largest of
the process and of the solver's child process, where a large solve runs),
ρ and its ratio to the loop's lower bound, whether the design verified. Targets (speed
issue): paper route < 30 s, default < 60 s, same ρ to solver accuracy, every certificate
verified; the scale issue's: the default with ρ minimised < 60 s, < 2 GB, ρ ≤ 9.67·10⁴, and a
verdict on the loop that runs in the frame < 180 s, the cart-pole with PDC gains < 5 min and
< 4 GB with ρ no worse than with common gains.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: route → (design file, parameter overrides). "paper-coupled" is the paper's route with the
#: Lyapunov matrix that couples x_r and x in Step II (the tight-certificate issue), which the
#: speed targets also bind; "paper-step2" the paper's route without its recertification.
ROUTES = {
    "paper": (ROOT / "examples/agv/design_hinf.toml", {}),
    "paper-step2": (ROOT / "examples/agv/design_hinf.toml", {"recertify": False}),
    "paper-coupled": (ROOT / "examples/agv/design_hinf.toml", {"lyapunov_structure": "coupled"}),
    "default": (ROOT / "examples/agv/design.toml", {}),
    "default-whole": (ROOT / "examples/agv/design.toml", {}),
    "default-prescribed": (ROOT / "examples/agv/design.toml", {"rho": 2e6}),
    "frame": (ROOT / "examples/agv/design_frame.toml", {}),
    "cartpole-pdc": (HERE / "cartpole.toml", {"gain_scheduling": "pdc"}),
    "cartpole-pdc-whole": (HERE / "cartpole.toml", {"gain_scheduling": "pdc"}),
    "cartpole-common": (HERE / "cartpole.toml", {"gain_scheduling": "common"}),
}
#: route → the plant, where it is not the built-in ``agv()``.
MODELS = {
    "frame": str(ROOT / "examples/agv/model.py:make_frame_system"),
    **{r: str(HERE / "cartpole.py:make_system") for r in ROUTES if r.startswith("cartpole")},
}
#: route → module constants set in the design's process: "default-whole" and
#: "cartpole-pdc-whole" are those designs solved over every vertex LMI at once, as before
#: constraint generation.
PATCHES = {
    route: {"toolbox.synthesis.step2:WORKING_SET_MIN_LMIS": 10**9}
    for route in ("default-whole", "cartpole-pdc-whole")
}

_CHILD = """
import importlib, json, resource, sys, time
from dataclasses import replace
t0 = time.perf_counter()
for target, value in json.loads(sys.argv[4]).items():
    module, name = target.split(":")
    setattr(importlib.import_module(module), name, value)
from toolbox.app.config import load_config
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.loading import load_system
from toolbox.models import agv
from toolbox.synthesis.design import design
cfg = load_config(sys.argv[1])
plant = load_system(sys.argv[5]) if sys.argv[5] else agv()
fm = polynomial_fuzzy_model(plant, mode=cfg.mode, reduction=cfg.reduction)
params = replace(cfg.parameters, backend_step2=sys.argv[2], **json.loads(sys.argv[3]))
d = design(fm, params, log=lambda *_: None)
print(json.dumps({"wall_s": time.perf_counter() - t0, "step2_s": d.timings["step2"],
                  "solver_status": d.step2.summary["solver_status"],
                  "rho": d.rho, "verified": bool(d.check.holds),
                  "ratio": d.diagnostics["lower_bound"]["ratio"],
                  "vertex_lmis_hold": bool(d.step2.summary["vertex_lmis"]["holds"]),
                  "peak_rss_mb": max(resource.getrusage(w).ru_maxrss for w in
                                     (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024}))
"""


def _run(route: str, backend: str) -> dict:
    path, overrides = ROUTES[route]
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path), backend, json.dumps(overrides),
                          json.dumps(PATCHES.get(route, {})), MODELS.get(route, "")],
                         capture_output=True, text=True, check=True, cwd=ROOT)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs per route with dsdp")
    ap.add_argument("--clarabel-repeats", type=int, default=1, help="runs per route with clarabel")
    ap.add_argument("--routes", nargs="+", choices=list(ROUTES), default=list(ROUTES))
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rows = []
    for route in args.routes:
        for backend, reps in (("dsdp", args.repeats), ("clarabel", args.clarabel_repeats)):
            if reps < 1:
                continue
            runs = []
            for k in range(reps):
                t = time.perf_counter()
                runs.append(_run(route, backend))
                last = runs[-1]
                print(f"{route:13s} {backend:9s} run {k + 1}/{reps}: {last['wall_s']:.1f} s "
                      f"(outer {time.perf_counter() - t:.1f} s), ρ {last['rho']:.6g}",
                      flush=True)  # fmt: skip
            rows.append({"route": route, "backend": backend, "runs": runs,
                         "median_wall_s": statistics.median(r["wall_s"] for r in runs),
                         "median_step2_s": statistics.median(r["step2_s"] for r in runs),
                         "peak_rss_mb": max(r["peak_rss_mb"] for r in runs),
                         "rho": runs[0]["rho"], "ratio": runs[0]["ratio"],
                         "verified": all(r["verified"] and r["vertex_lmis_hold"] for r in runs)})  # fmt: skip
    print(f"\n{'route':13s} {'backend':9s} {'wall (median)':>14s} {'Step II':>9s} {'peak RSS':>9s} "
          f"{'ρ':>12s} {'ρ/bound':>8s} verified")  # fmt: skip
    for r in rows:
        print(f"{r['route']:13s} {r['backend']:9s} {r['median_wall_s']:12.1f} s {r['median_step2_s']:7.1f} s "
              f"{r['peak_rss_mb']:6.0f} MB {r['rho']:12.6g} {r['ratio']:8.3g} {r['verified']}")  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        machine = {"python": platform.python_version(), "cpu": platform.processor(),
                   "cores": os.cpu_count()}  # fmt: skip
        repeats = {"dsdp": args.repeats, "clarabel": args.clarabel_repeats}
        doc = {"machine": machine, "repeats": repeats, "rows": rows}
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
