"""Simulate a design and write its metrics and figures: ``spfs simulate``, ``spfs run``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from toolbox.simulation.monte_carlo import MonteCarloResult, simulate
from toolbox.simulation.scenario import Scenario
from toolbox.synthesis.record import Design

__all__ = ["ProgressBars", "simulate_and_write"]


class ProgressBars:
    """``progress(label, done, total)`` drawn as one tqdm bar per label, on stderr."""

    def __init__(self, **tqdm_options) -> None:
        self.options = {"unit": "step", "leave": True, "mininterval": 0.5, **tqdm_options}
        self._bars: dict[str, tqdm] = {}

    def __call__(self, label: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` steps of the task ``label``."""
        bar = self._bars.get(label)
        if bar is None:
            bar = self._bars[label] = tqdm(total=total, desc=f"[simulate] {label}", **self.options)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()


def simulate_and_write(
    design: Design,
    design_path: str | Path,
    scenario: Scenario,
    runs: int,
    seed: int,
    out: str | Path,
    log: Callable[[str], None] = print,
    progress: Callable | None = None,
    baseline: bool = True,
    executor=None,
) -> MonteCarloResult:
    """:func:`toolbox.simulation.monte_carlo.simulate`, then ``metrics.json`` and figures in ``out``."""
    result = simulate(design, scenario, runs, seed, baseline=baseline, executor=executor,
                      progress=progress, log=log)  # fmt: skip
    result.metrics()["design"]["path"] = Path(design_path).name
    written = result.save(out)
    log(f"[simulate] wrote {written['metrics']} and {len(written['figures'])} figures in "
        f"{Path(out) / 'figures'}")  # fmt: skip
    return result
