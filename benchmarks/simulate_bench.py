"""Throughput of the full AGV closed loop (plant, observer, controller, reference) in the simulator.

Run (from the repository root)::

    python benchmarks/simulate_bench.py --repeats 3 --out benchmarks/results/simulate.json

Side by side in one run, the committed design ``examples/agv/design.json`` on
the double lane change (Δt = 1 ms, all noise sources on), medians over the
repeats:

* the C time loop (the default of campaigns): 1000 paths × 5000 steps, the
  whole Euler–Maruyama loop with numpy's own generators in compiled code
  (:mod:`toolbox.simulation.time_loop`), on all cores and on one thread;
* vectorised + compiled (the numpy route, the reference): the same paths
  through :func:`toolbox.simulation.sde.simulate_sde` with the stacked vector
  fields as one C function over all paths (:mod:`toolbox.simulation.compiled`);
  its last run and the C route's last run share a seed and are compared;
* vectorised CasADi/numpy (``compiled=False``): the same paths, the vector
  fields as CasADi and numpy calls on (P × n) arrays, 500 steps;
* per-path Python loop: one path at a time through the CasADi/numpy vector
  fields, 20 paths × 500 steps.

Rates are path·steps per second; the ratios are taken against the per-path
loop. Targets: 1000 × 5000 in under 10 s (issue 5); ≥ 5·10⁶ path·steps/s (issue 18).

Also measured, for the same 1000 × 5000: the two parts no time loop can avoid,
the compiled vector fields alone (5000 calls over 1000 paths) and the noise
draws alone (the simulator's per-path, per-source streams). Their sum bounds
the rate of any single-core simulator with this design and these streams.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))


def _setup(compiled: bool):
    from toolbox.app.workflow import scenario_for
    from toolbox.models import agv
    from toolbox.simulation.campaign import closed_loops
    from toolbox.synthesis.record import Design

    doc = Design.load(ROOT / "examples" / "agv" / "design.json", agv())
    fm = doc.fuzzy
    sc = scenario_for(doc, 5.0)
    loop, _, N = closed_loops(doc, sc, None, True, compiled=compiled)
    n = fm.system.n_states
    z0 = np.concatenate([sc.x0, sc.xhat0, np.zeros(N - n), sc.desired(0.0)[0], np.zeros(N - n)])
    return loop, z0, sc, fm.system.jump_intensity


def _rate(setup, paths: int, steps: int, runs: int = 1, workers: int | None = None):
    """(seconds, path·steps/s, last result) of ``runs`` separate simulations of ``paths`` paths.

    ``workers`` set: the whole time loop in C on that many threads; else the numpy route.
    """
    from toolbox.simulation.sde import simulate_sde
    from toolbox.simulation.time_loop import TimeLoopRun

    loop, z0, sc, lam = setup
    t0 = time.perf_counter()
    for k in range(runs):
        if workers is None:
            res = simulate_sde(
                loop.drift, loop.diffusion, loop.jump, z0, sc.dt, steps, lam, n_paths=paths,
                seed=k, extra_sources=loop.sources, record_every=50,
            )  # fmt: skip
        else:
            run = TimeLoopRun(z0, sc.dt, steps, lam, True, True, None, 50, loop.shared_unchecked)
            res = loop.time_loop().simulate(run, k, paths, workers=workers)
        if res.events:
            raise RuntimeError(f"benchmark run stopped early: {res.events[0].describe()}")
    seconds = time.perf_counter() - t0
    return seconds, paths * steps * runs / seconds, res


def _floor(setup, paths: int, steps: int) -> dict[str, float]:
    """Seconds of the vector fields alone and of the noise draws alone, for paths × steps."""
    from toolbox.simulation.sde import _Noise, path_generators

    loop, z0, sc, lam = setup
    Z = np.tile(z0, (paths, 1))
    xi = {name: np.zeros((paths, dim)) for name, dim in loop.sources.items()}
    t0 = time.perf_counter()
    for k in range(steps):
        loop.drift(k * sc.dt, Z, xi)
    fields = time.perf_counter() - t0
    gens = path_generators(0, paths, 2 + len(loop.sources))
    sources = [_Noise([g[0] for g in gens], "normal", 1, 1.0),
               _Noise([g[1] for g in gens], "poisson", 1, lam * sc.dt)]  # fmt: skip
    sources += [_Noise([g[2 + j] for g in gens], "normal", dim, 1.0)
                for j, dim in enumerate(loop.sources.values())]  # fmt: skip
    t0 = time.perf_counter()
    for _ in range(steps):
        for src in sources:
            src.next()
    return {"vector_fields_s": fields, "noise_draws_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--paths", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    fast, plain = _setup(True), _setup(False)
    if not fast[0].compiled:
        print("gcc is not available: the compiled route falls back to CasADi", file=sys.stderr)
    fast[0].time_loop()  # compiled once, outside the timings (cached on disk afterwards)
    cores = os.cpu_count() or 1
    routes = {
        "c_time_loop": (fast, args.paths, args.steps, 1, cores),
        "c_time_loop_one_thread": (fast, args.paths, args.steps, 1, 1),
        "vectorised_compiled": (fast, args.paths, args.steps, 1, None),
        "vectorised_casadi": (plain, args.paths, 500, 1, None),
        "per_path_python_loop": (plain, 1, 500, 20, None),
    }
    samples: dict[str, list[tuple[float, float]]] = {k: [] for k in routes}
    last: dict[str, object] = {}
    floors: list[dict[str, float]] = []
    for _ in range(args.repeats):  # interleaved: every route sees the same machine state
        for key, (setup, paths, steps, runs, workers) in routes.items():
            seconds, rate, last[key] = _rate(setup, paths, steps, runs, workers)
            samples[key].append((seconds, rate))
        floors.append(_floor(fast, args.paths, args.steps))
    loop_rate = statistics.median(r for _, r in samples["per_path_python_loop"])
    rows = {}
    for key, (_, paths, steps, runs, workers) in routes.items():
        rate = statistics.median(r for _, r in samples[key])
        rows[key] = {
            "paths": paths * runs,
            "steps": steps,
            "threads": workers or 1,
            "median_seconds": statistics.median(s for s, _ in samples[key]),
            "path_steps_per_second": rate,
            "ratio_to_per_path_loop": rate / loop_rate,
        }
    c_run, np_run = last["c_time_loop"], last["vectorised_compiled"]
    identity = {  # the same seed on both routes: states and recorded inputs
        "states_bit_identical": bool(np.array_equal(c_run.x, np_run.x)),
        "max_abs_difference": float(np.max(np.abs(c_run.x - np_run.x))),
    }
    full = rows["c_time_loop"]
    floor = {k: statistics.median(f[k] for f in floors) for k in floors[0]}
    floor["sum_s"] = floor["vector_fields_s"] + floor["noise_draws_s"]
    floor["rate_bound_path_steps_per_second"] = args.paths * args.steps / floor["sum_s"]
    result = {
        "benchmark": "simulate",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "repeats": args.repeats,
        "compiled": bool(fast[0].compiled),
        "routes": rows,
        "c_against_numpy_route": identity,
        "floor": floor,
        "target": {
            "run": f"{args.paths} paths × {args.steps} steps",
            "seconds": full["median_seconds"],
            "under_10_s": full["median_seconds"] < 10.0,
            "goal_path_steps_per_second": 5e6,
            "goal_met": full["path_steps_per_second"] >= 5e6,
        },
    }
    print(
        "| route | threads | paths × steps | median time | path·steps/s | ratio to per-path loop |"
    )
    print("|---|---|---|---|---|---|")
    for key, r in rows.items():
        print(f"| {key} | {r['threads']} | {r['paths']} × {r['steps']} | {r['median_seconds']:.2f} s | "
              f"{r['path_steps_per_second']:.3g} | {r['ratio_to_per_path_loop']:.0f}× |")  # fmt: skip
    print(f"C against the numpy route, same seed: bit identical {identity['states_bit_identical']}, "
          f"max |difference| {identity['max_abs_difference']:.3g}")  # fmt: skip
    print(f"floor at {args.paths} × {args.steps}: vector fields alone {floor['vector_fields_s']:.2f} s, "
          f"noise draws alone {floor['noise_draws_s']:.2f} s; sum {floor['sum_s']:.2f} s, a bound "
          f"of {floor['rate_bound_path_steps_per_second']:.3g} path·steps/s")  # fmt: skip
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
