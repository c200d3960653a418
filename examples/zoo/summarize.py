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


def main(root: str) -> None:
    print("| plant | rules | exactness | design | ρ | lower bound | ρ / bound | tracking RMS | "
          "baseline | ratio | f_a RMSE / RMS | f_s RMSE / RMS |")  # fmt: skip
    print("|---" * 12 + "|")
    for name in PLANTS:
        print(_row(name, Path(root) / name))


if __name__ == "__main__":
    main(sys.argv[1])
