"""What checking a design.json again costs: `Design.load` with and without its numerical check.

For the committed AGV design and the zoo pendulum (designed first, into a temporary folder),
side by side in one run, medians over ``--repeats``:

- ``read``: the schema, the digest and the document (`Design.read`);
- ``unchecked``: `Design.from_dict(..., verify=False)` (the fuzzy model given, as a command has it);
- ``vertex_lmis``: Step II's vertex LMIs at the recorded decisions (rules, weights and mismatch
  box built again, then one eigenvalue problem per condition);
- ``sampled``: (30) at the first `LOAD_SAMPLES` points of the design's sampled check;
- ``checked``: `Design.from_dict(...)` with the whole check (what every command pays).

Run: ``python benchmarks/load_check_bench.py --out benchmarks/results/load_check.json``
(about a minute on 2 cores).
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from toolbox.app.cli import main  # noqa: E402
from toolbox.model.loading import load_system  # noqa: E402
from toolbox.synthesis.record import (  # noqa: E402
    LOAD_SAMPLES,
    Design,
    _rebuilt,
    _sampled_again,
    _vertex_lmis_again,
)


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(path: Path, repeats: int) -> dict:
    """The stages of one load of ``path``, in seconds (medians)."""
    doc = Design.read(path)
    fm = Design.from_dict(copy.deepcopy(doc), load_system(doc["model"]["source"]),
                          verify=False).fuzzy  # fmt: skip
    d = Design.from_dict(copy.deepcopy(doc), fm, verify=False)
    lyap = d.step2.lyapunov(d.step1.P2)
    rules, weights, box = _rebuilt(d)
    vertex = _vertex_lmis_again(d, rules, weights, box, str(path))
    return {
        "vertex_conditions": vertex.count,
        "worst_vertex_eigenvalue": vertex.worst_eigenvalue,
        "sampled_points": min(int(d.check.samples), LOAD_SAMPLES),
        "seconds": {
            "read": _median_seconds(lambda: Design.read(path), repeats),
            "unchecked": _median_seconds(
                lambda: Design.from_dict(copy.deepcopy(doc), fm, verify=False), repeats
            ),
            "rebuild": _median_seconds(lambda: _rebuilt(d), repeats),
            "vertex_lmis": _median_seconds(
                lambda: _vertex_lmis_again(d, rules, weights, box, str(path)), repeats
            ),
            "sampled": _median_seconds(lambda: _sampled_again(d, weights, box, lyap), repeats),
            "checked": _median_seconds(lambda: Design.from_dict(copy.deepcopy(doc), fm), repeats),
        },
    }


def run(repeats: int) -> dict:
    """Both designs, measured in one run."""
    with tempfile.TemporaryDirectory() as tmp:
        pendulum = Path(tmp) / "design.json"
        zoo = ROOT / "examples" / "zoo"
        code = main(["design", f"{zoo / 'pendulum.py'}:make_system", "--config",
                     str(zoo / "pendulum.toml"), "--out", str(pendulum)])  # fmt: skip
        if code != 0:
            raise SystemExit(f"the pendulum design failed ({code})")
        return {
            "repeats": repeats,
            "designs": {
                "agv (examples/agv/design.json)": measure(
                    ROOT / "examples/agv/design.json", repeats
                ),
                "pendulum (examples/zoo)": measure(pendulum, repeats),
            },
        }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    result = run(args.repeats)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
