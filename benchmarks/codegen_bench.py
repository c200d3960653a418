"""Speed of one observer + controller step: generated C, the Python reference, a CasADi Function.

Run (from the repository root)::

    python benchmarks/codegen_bench.py --repeats 5 --out benchmarks/results/codegen.json

Side by side in one run, medians over the repeats:

* C: ``agv_ftc_step`` in a loop of 10⁶ calls (``benchmarks/c/step_bench.c``,
  compiled with the deployment flags, ``-O2``);
* Python reference: controller (14) and observer (10) through the toolbox's numeric
  API (``GainSchedule.control``, ``observer_function``) and the reference model, on
  one row, per call;
* CasADi: the ``step`` Function the C is generated from, called from Python.

Also reports the operation count of one step (``codegen.flop_count``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

DT = 1e-3


def _c_ns(repeats: int, calls: int) -> list[float]:
    from codegen.emit import C_FLAGS, KERNEL_FLAGS

    gen = ROOT / "generated"
    with tempfile.TemporaryDirectory() as tmp:
        objs = []
        for src, flags in (
            (gen / "agv_ftc.c", C_FLAGS),
            (gen / "agv_ftc_kernels.c", KERNEL_FLAGS),
            (HERE / "c" / "step_bench.c", C_FLAGS),
        ):
            obj = Path(tmp, src.stem + ".o")
            subprocess.run(["gcc", *flags, "-I", str(gen), "-c", str(src), "-o", str(obj)],
                           check=True)  # fmt: skip
            objs.append(str(obj))
        exe = Path(tmp, "step_bench")
        subprocess.run(["gcc", *objs, "-lm", "-o", str(exe)], check=True)
        out = subprocess.run([str(exe), str(calls), str(repeats)], capture_output=True, text=True,
                             check=True).stdout  # fmt: skip
    return [float(v) for v in out.split()]


def _per_call(fn, calls: int, repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls * 1e9)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--calls", type=int, default=1_000_000, help="C calls per repeat")
    ap.add_argument("--out", default=str(HERE / "results" / "codegen.json"))
    args = ap.parse_args()

    from codegen import build_kernels, flop_count
    from toolbox.augmented.observer import observer_function
    from toolbox.models import agv
    from toolbox.synthesis.record import Design

    doc = Design.load(ROOT / "examples" / "agv" / "design.json", agv())
    fm, params = doc.fuzzy, doc.parameters
    k = build_kernels(doc, DT, prefix="agv_ftc_k_")
    N = k.sizes["n_aug"]
    xh = np.zeros((1, N))
    xh[0, :6] = [0.0, 0.5, 0.0, 15.0, 0.0, 0.0]
    xr = np.zeros((1, N))
    xr[0, 3] = 15.0
    y = xh[:, :3].copy()
    r = np.array([[0.0, 0.0, 0.0, 15.0, 0.0, 0.0]])
    observer = observer_function(fm, params.leaky_faults, k.schedule)

    def python_step():
        u = k.schedule.control(xh, xr)
        xh_next = xh + DT * np.asarray(observer(xh.T, u.T, y.T, 0.0)).T
        xr_next = xr + DT * k.reference.derivative(xr, r)
        return u, xh_next, xr_next

    step = k.functions["step"]
    args_ca = (xh[0], xr[0], y[0], r[0], 0.0)
    c_ns = _c_ns(args.repeats, args.calls)
    py_ns = _per_call(python_step, 2000, args.repeats)
    ca_ns = _per_call(lambda: step(*args_ca), 20_000, args.repeats)
    med = {"c": statistics.median(c_ns), "python": statistics.median(py_ns),
           "casadi": statistics.median(ca_ns)}  # fmt: skip
    ops = flop_count(step)
    result = {
        "machine": {
            "arch": platform.machine(),
            "cores": __import__("os").cpu_count(),
            "python": platform.python_version(),
        },
        "repeats": args.repeats,
        "c_calls_per_repeat": args.calls,
        "ns_per_step": {"c": c_ns, "python_reference": py_ns, "casadi_function": ca_ns},
        "median_ns": med,
        "speedup_c_over_python": med["python"] / med["c"],
        "speedup_c_over_casadi_call": med["casadi"] / med["c"],
        "operations_per_step": ops,
        "gflops_in_c": ops["flops"] / med["c"],
        "targets": {
            "c_under_2us": med["c"] < 2000.0,
            "c_100x_python": med["python"] / med["c"] >= 100,
        },
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{'route':<28}{'median ns/step':>16}{'ratio to C':>12}")
    for name, key in (("generated C", "c"), ("Python reference (numpy)", "python"),
                      ("CasADi Function from Python", "casadi")):  # fmt: skip
        print(f"{name:<28}{med[key]:>16.1f}{med[key] / med['c']:>12.1f}")
    print(f"operations per step: {ops['flops']} arithmetic ({ops['instructions']} instructions); "
          f"{ops['flops'] / med['c']:.2f} Gflop/s in C")  # fmt: skip
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
