"""The model → gains → simulation → figures workflow behind ``spfs simulate`` and ``spfs agv``."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .baseline import design_baseline
from .campaign import run_campaign
from .design import fuzzy_model_for, load_design_json
from .design_parameters import DesignParameters
from .errors import ToolboxError
from .figures import write_figures
from .metrics import campaign_metrics, write_metrics_json
from .scenario import Scenario

__all__ = ["ProgressBar", "simulate_design"]


class ProgressBar:
    """A text progress bar on stderr: redrawn in place on a terminal, every 10% otherwise."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last: dict[str, int] = {}
        self._t0: dict[str, float] = {}

    def __call__(self, label: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` steps of the task ``label``."""
        self._t0.setdefault(label, time.perf_counter())
        frac = done / total
        tenth = int(frac * 10)
        if not self.tty and self._last.get(label) == tenth and done < total:
            return
        self._last[label] = tenth
        filled = int(frac * self.width)
        bar = "█" * filled + "░" * (self.width - filled)
        elapsed = time.perf_counter() - self._t0[label]
        eta = f"{elapsed * (1 - frac) / frac:5.1f} s" if elapsed > 0.05 else "    —"
        line = f"[simulate] {label:<23} {bar} {100 * frac:5.1f}%  {elapsed:5.1f} s, ETA {eta}"
        end = "\n" if (done >= total or not self.tty) else "\r"
        print(line, end=end, file=self.stream, flush=True)


def simulate_design(
    design_path: str | Path,
    system,
    scenario: Scenario,
    runs: int,
    seed: int,
    out: str | Path,
    log: Callable[[str], None] = print,
    progress: Callable | None = None,
    baseline: bool = True,
    batch_size: int | None = None,
    executor=None,
) -> dict:
    """Simulate a design on a scenario, write ``metrics.json`` and the figures into ``out``.

    Parameters
    ----------
    design_path : path
        A ``design.json`` (validated on loading).
    system : StochasticSystem
        The model it was made for (its hash is checked).
    scenario : Scenario
    runs, seed : int
        Monte Carlo runs and the root seed (``SeedSequence(seed)``).
    out : path
        Output directory.
    baseline : bool
        Also design and run the baseline (:mod:`toolbox.baseline`).
    executor : concurrent.futures.Executor, optional
        Where the noisy runs go (:func:`toolbox.campaign.run_campaign`); the
        numbers do not depend on it.

    Returns
    -------
    dict
        The metrics written.
    """
    if runs < 1:
        raise ToolboxError(f"--runs must be ≥ 1, got {runs}")
    doc = load_design_json(design_path)
    fm = fuzzy_model_for(doc, system)
    params = DesignParameters.from_dict(doc["parameters"])
    base = None
    if baseline:
        base = design_baseline(fm, params, log=log)
    log(
        f"[simulate] {scenario.name}: {runs} runs + 1 noise-free, {scenario.horizon:g} s at "
        f"Δt = {scenario.dt:g} s, seed {seed}"
    )
    t0 = time.perf_counter()
    per_job = max(1, -(-runs // (2 * (os.cpu_count() or 1))))  # about two jobs per core
    c = run_campaign(
        doc, fm, scenario, runs, seed, baseline=base, batch_size=batch_size, progress=progress,
        executor=executor, runs_per_job=per_job,
    )  # fmt: skip
    for name, run in (("proposed", c.proposed), ("baseline", c.baseline)):
        if run is not None and run.events:
            log(f"[simulate] {name}: {len({e.path for e in run.events})} run(s) stopped, e.g. "
                + run.events[0].describe())  # fmt: skip
    window = (min(10.0, scenario.horizon / 2), scenario.horizon)
    metrics = campaign_metrics(c, doc, window=window)
    metrics["simulation_seconds"] = round(time.perf_counter() - t0, 2)
    metrics["design"] = {"path": Path(design_path).name, "model_hash": doc["model"]["hash"]}
    if base is not None:
        metrics["baseline_design"] = {
            "description": "deterministic SOS tracking design (32) on the plant states, "
            "u = K(x̃)(x̃ − x_r) with x̃ the raw sampled measurement (toolbox.baseline)",
            "K": np.asarray(base.step1.K1).tolist(),
            "worst_vertex_eigenvalue": base.step1.worst_vertex_eigenvalue,
            "status": base.step1.summary["status"],
        }
    out = Path(out)
    path = write_metrics_json(metrics, out / "metrics.json")
    figures = write_figures(c, out / "figures", params.faults.k + 1, doc["model"]["states"])
    log(f"[simulate] wrote {path} and {len(figures)} figures in {out / 'figures'}")
    return metrics
