"""SOS engine benchmark: this engine against a plain cvxpy Gram model and peer packages.

Run (from the repository root)::

    python benchmarks/sos_bench.py --repeats 3 --out benchmarks/results/sos.json

Each problem is built and solved ``repeats`` times by every route that is
installed; the table reports medians of build and solve time, Gram sizes,
the status each route reports and whether it is right. Peers (sospy,
SumOfSquares, drake) are optional: install them with
``pip install sospy sumofsquares drake`` to include them.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import sos_cvxpy_plain as plain  # noqa: E402
import sos_problems as pb  # noqa: E402


def _engine(build, backend="clarabel"):
    def run():
        from toolbox.sos.basis import _half_newton_cached

        _half_newton_cached.cache_clear()  # every repeat pays for its own Newton polytopes
        t0 = time.perf_counter()
        prog, _handle = build()
        t1 = time.perf_counter()
        res = prog.solve(backend=backend)
        t2 = time.perf_counter()
        return {
            "build": t1 - t0,
            "solve": t2 - t1,
            "status": res.verdict,
            "objective": res.objective,
            "gram": prog.size()["largest_gram"],
            "blocks": prog.size()["gram_blocks"],
        }

    return run


def _plain(fn, *args):
    def run():
        t0 = time.perf_counter()
        out = fn(*args)
        t2 = time.perf_counter()
        prob, build = out[0], out[-1]
        stats = prob.solver_stats
        solve = stats.solve_time if stats and stats.solve_time else (t2 - t0 - build)
        obj = prob.value if prob.status in ("optimal", "optimal_inaccurate") else None
        return {
            "build": t2 - t0 - solve,
            "solve": solve,
            "status": prob.status,
            "objective": obj,
            "gram": None,
            "blocks": None,
        }

    return run


def _load_peer(name: str):
    """Import benchmarks/peers/<name>_snippets.py if its package is installed, else None."""
    import importlib.util

    path = HERE / "peers" / f"{name}_snippets.py"
    spec = importlib.util.spec_from_file_location(f"peer_{name}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError:
        return None
    return module


def _peer_status(out: dict) -> str:
    st = out.get("status")
    if isinstance(st, dict):
        return str(st.get("solution_result") or st.get("problem") or st.get("claimed"))
    return str(st)


def _peer(fn, *args, **kwargs):
    def run():
        out = fn(*args, **kwargs)
        return {
            "build": out["build"],
            "solve": out["solve"],
            "status": _peer_status(out),
            "objective": out.get("g"),
            "gram": out.get("gram"),
            "blocks": None,
        }

    return run


def _with_peers(routes: dict, problem: str) -> dict:
    """Add the installed peers' routes for one problem; slow ones run once (value: (run, 1))."""
    drake, sospy, sos = (_load_peer(n) for n in ("drake", "sospy", "sumofsquares"))
    if problem == "dense":
        if drake:
            routes["drake (Clarabel)"] = (_peer(drake.problem1, "clarabel"), 1)
            routes["drake (CSDP)"] = (_peer(drake.problem1, "csdp"), 1)
        if sospy:
            routes["SOSPy (CVXOPT)"] = (_peer(sospy.problem1, "cvxopt"), 1)
        if sos:
            routes["SumOfSquares (CVXOPT)"] = (_peer(sos.problem1, "cvxopt"), 1)
    elif problem == "matrix":
        if drake:
            routes["drake (Clarabel)"] = _peer(drake.problem2, "clarabel")
        if sospy:
            routes["SOSPy (CVXOPT)"] = (_peer(sospy.problem2, "cvxopt"), 1)
    elif problem.startswith("step1-") and drake:
        routes["drake (Clarabel)"] = _peer(drake.problem3, int(problem.split("-")[1]), "clarabel")
    elif problem == "motzkin":
        if drake:
            routes["drake (Clarabel)"] = _peer(drake.motzkin, "clarabel")
            routes["drake (SCS)"] = _peer(drake.motzkin, "scs")
        if sospy:
            routes["SOSPy (CVXOPT)"] = _peer(sospy.motzkin, "cvxopt")
        if sos:
            routes["SumOfSquares (CVXOPT)"] = _peer(sos.motzkin, "cvxopt")
    return routes


def _motzkin_engine():
    from toolbox.sos import SOSProgram

    prog = SOSProgram(["x", "y"])
    x, y = prog.x
    prog.add_sos(x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1)
    return prog, None


def problems():
    coef, gmin, z2 = pb.dense_bound_data()
    M = pb.matrix_sos_data()
    out = [
        (
            "Motzkin polynomial (not SOS)",
            {"expect": "infeasible"},
            _with_peers(
                {
                    "engine": _engine(_motzkin_engine),
                    "engine (dsdp)": _engine(_motzkin_engine, "dsdp"),
                },
                "motzkin",
            ),
        )
    ]
    out.append(
        (
            "dense bound, 4 vars, degree 16",
            {"expect": "certified", "known": gmin, "tolerance": 1e-7 * z2 + 1e-6},
            _with_peers(
                {
                    "engine": _engine(lambda: pb.build_dense_bound(coef)),
                    "engine (dsdp)": _engine(lambda: pb.build_dense_bound(coef), "dsdp"),
                    "cvxpy plain": _plain(plain.dense_bound_cvxpy, coef),
                },
                "dense",
            ),
        )
    )
    out.append(
        (
            "matrix SOS 6×6, degree 4",
            {"expect": "certified"},
            _with_peers(
                {
                    "engine": _engine(lambda: pb.build_matrix_sos_feasibility(M)),
                    "engine (dsdp)": _engine(lambda: pb.build_matrix_sos_feasibility(M), "dsdp"),
                    "cvxpy plain": _plain(plain.matrix_sos_cvxpy, M),
                },
                "matrix",
            ),
        )
    )
    for rules in (4, 16):
        v, B = pb.step1_data(rules)
        out.append(
            (
                f"Step-I dense, 12×12, {rules} rules",
                {"expect": "certified"},
                _with_peers(
                    {
                        "engine": _engine(lambda v=v, B=B: pb.build_step1(v, B)),
                        "engine via cvxpy": _engine(
                            lambda v=v, B=B: pb.build_step1(v, B), "cvxpy-clarabel"
                        ),
                        "cvxpy plain": _plain(plain.step1_cvxpy, v, B),
                    },
                    f"step1-{rules}",
                ),
            )
        )
    for red in ("simplex", "box"):
        v = pb.agv_step1_data(reduction=red, nominal_input=False)
        out.append(
            (
                f"Step-I AGV (8), B̄(x)N(x) degree 2, sector {red}, {len(v)} rules",
                {"expect": "boundary: feasible, no positive definite Gram"},
                {
                    "engine": _engine(lambda v=v: pb.build_agv_step1(v)),
                    "cvxpy plain (basis y⊗{1,Vy,Vθ})": _plain(plain.agv_step1_poly_cvxpy, v),
                },
            )
        )
        v = pb.agv_step1_data(reduction=red, nominal_input=True)
        out.append(
            (
                f"Step-I AGV (8), B̄ at nominal, degree 1, sector {red}, {len(v)} rules",
                {"expect": "certified"},
                {
                    "engine": _engine(lambda v=v: pb.build_agv_step1(v)),
                    "engine via cvxpy": _engine(
                        lambda v=v: pb.build_agv_step1(v), "cvxpy-clarabel"
                    ),
                    "cvxpy plain (basis y⊗{1})": _plain(plain.agv_step1_cvxpy, v),
                },
            )
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results" / "sos.json"))
    ap.add_argument("--only", default=None, help="substring of the problem names to run")
    ap.add_argument(
        "--markdown", default=None, help="only render an existing results JSON as Markdown"
    )
    args = ap.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text())))
        return
    rows = []
    for name, meta, routes in problems():
        if args.only and args.only not in name:
            continue
        for route, run in routes.items():
            run, limit = run if isinstance(run, tuple) else (run, args.repeats)
            reps = []
            for k in range(min(limit, args.repeats)):
                print(f"[{name}] {route}: run {k + 1}/{args.repeats}", file=sys.stderr, flush=True)
                reps.append(run())
            row = {
                "problem": name,
                "route": route,
                "repeats": len(reps),
                "build_s": statistics.median(r["build"] for r in reps),
                "solve_s": statistics.median(r["solve"] for r in reps),
                "status": reps[-1]["status"],
                "objective": reps[-1]["objective"],
                "gram": reps[-1]["gram"],
                "blocks": reps[-1]["blocks"],
                **meta,
            }
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    machine = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": __import__("os").cpu_count(),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps({"machine": machine, "repeats": args.repeats, "rows": rows}, indent=1) + "\n"
    )
    print(f"wrote {args.out}")


def markdown(results: dict) -> str:
    """The results as a Markdown table, with total-time ratios against the engine."""
    rows = results["rows"]
    lines = [
        "| problem | route | runs | build s | solve s | total s | engine speed-up | largest Gram "
        "| status | expected |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    engine_total = {
        r["problem"]: r["build_s"] + r["solve_s"] for r in rows if r["route"] == "engine"
    }
    for r in rows:
        total = r["build_s"] + r["solve_s"]
        ratio = total / engine_total[r["problem"]] if r["problem"] in engine_total else float("nan")
        gram = "" if r["gram"] is None else str(r["gram"])
        lines.append(
            f"| {r['problem']} | {r['route']} | {r.get('repeats', '')} | {r['build_s']:.3f} | "
            f"{r['solve_s']:.3f} | "
            f"{total:.3f} | {ratio:.2f}× | {gram} | {r['status']} | {r.get('expect') or ''} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
