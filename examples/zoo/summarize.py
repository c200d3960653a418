"""The zoo table of docs/zoo.md from the output folders of `spfs run` (one per plant).

for p in pendulum vanderpol duffing tank reactor levitation; do
    spfs run examples/zoo/$p.py:make_system --config examples/zoo/$p.toml --out results/zoo/$p
done
python examples/zoo/summarize.py results/zoo
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

PLANTS = ("pendulum", "vanderpol", "duffing", "tank", "reactor", "levitation")


def _row(name: str, out: Path) -> str:
    d = json.loads((out / "design.json").read_text())
    m = json.loads((out / "metrics.json").read_text())
    model = json.loads((out / "model.json").read_text())
    p, b = m["proposed"], m["baseline"]
    lb = d["diagnostics"]["lower_bound"]
    exact = max(v["max_relative_error"] for v in model["exactness"].values())
    rms_p, rms_b = p["rms_tracking_error"]["mean"], b["rms_tracking_error"]["mean"]
    done = m["completed_runs"]
    base = (f"left the region ({done['baseline']}/{m['runs']} runs completed)" if rms_b is None
            else f"{rms_b:.4g}")  # fmt: skip
    ratio = "—" if rms_b is None else f"{rms_b / rms_p:.2f}×"
    sc = m["scenario"]
    fa_rms = sc["fault_step"][0]  # a step: its RMS over the window is about its size
    fs_rms = sc["fault_sine"][0] / np.sqrt(2.0)
    return (f"| {name} | {d['model']['rules']} | {exact:.1e} | {d['timings_seconds']['total']:.1f} s | "
            f"{d['rho']:.4g} | {lb['value']:.4g} | {lb['ratio']:.3g} | {rms_p:.4g} "
            f"({done['proposed']}/{m['runs']}) | {base} | {ratio} | "
            f"{p['fa_rmse']['mean']:.3g} / {fa_rms:.3g} | "
            f"{p['fs_rmse']['mean']:.3g} / {fs_rms:.3g} |")  # fmt: skip


def _trust(name: str, out: Path) -> str:
    """P̄ (full, coupled, or c of the diagonal P̄), the set of validity and the worst-case test (10 s, 8
    paths, the scenario's Δt)."""
    from toolbox.app.workflow import scenario_for
    from toolbox.model.loading import load_system
    from toolbox.simulation.worst_case import worst_case_test
    from toolbox.synthesis.record import Design

    here = Path(__file__).resolve().parent
    doc = Design.load(out / "design.json", load_system(f"{here / name}.py:make_system"))
    v = doc.diagnostics["validity"]
    wc = worst_case_test(doc, horizon=10.0, dt=scenario_for(doc).dt, paths=8)
    mm = doc.diagnostics.get("memberships", {})
    loop = ("plant at x, observer at x̂ (" + f"{len(mm['channels'])} channels)"
            if mm.get("covers_running_loop") else "one point (shared)")  # fmt: skip
    lyap = ("full (recertified)" if doc.step2.Pte is not None else "coupled"
            if doc.step2.P22 is not None else f"diagonal, c = {doc.step2.c:.3g}")  # fmt: skip
    return (f"| {name} | {loop} | {lyap} | V ≤ {v['level']:.3g} ({v['binding']}) | "
            f"{v['disturbance_energy']:.3g} | {wc.ratio:.4g} | {wc.frozen_norm:.4g} | "
            f"{wc.ratio / doc.rho:.3g} | {'yes' if wc.holds else 'NO'} |")  # fmt: skip


def main(root: str) -> None:
    print("| plant | rules | exactness | design | ρ | lower bound | ρ / bound | tracking RMS | "
          "baseline | ratio | f_a RMSE / RMS | f_s RMSE / RMS |")  # fmt: skip
    print("|---" * 12 + "|")
    for name in PLANTS:
        print(_row(name, Path(root) / name))
    print()
    print("| plant | loop certified | P̄ | set of validity | energy admitted | worst-case ratio | "
          "frozen norm at 0 | ratio / ρ | ≤ ρ |")  # fmt: skip
    print("|---" * 9 + "|")
    for name in PLANTS:
        print(_trust(name, Path(root) / name))


if __name__ == "__main__":
    main(sys.argv[1])
