"""Simulate a design and write its metrics and figures: ``spfs simulate``, ``spfs run``."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from toolbox.progress import reports_progress
from toolbox.simulation.monte_carlo import MonteCarloResult, simulate
from toolbox.simulation.scenario import Scenario
from toolbox.synthesis.record import Design

logger = logging.getLogger(__name__)

__all__ = ["ProgressBars", "simulate_and_write"]


class ProgressBars:
    """``progress(label, done, total)`` drawn as one tqdm bar per label, on stderr.

    On a terminal the bars redraw in place; in a log (not a terminal) each bar
    is drawn about every 10% only, so the log stays short.
    """

    def __init__(self, stream=None, **tqdm_options) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.options = {"leave": True, "file": self.stream, **tqdm_options}
        self._bars: dict[str, tqdm] = {}

    def __enter__(self) -> ProgressBars:
        return self

    def __exit__(self, *exc) -> None:
        """Close the bars still open (an interrupt): the last message then comes after them."""
        for bar in self._bars.values():
            bar.close()

    def __call__(self, label: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` steps of the task ``label``."""
        bar = self._bars.get(label)
        if bar is None:
            pace = (
                {"mininterval": 0.5}
                if self.tty
                else {"mininterval": 0, "miniters": max(1, total // 10)}
            )
            bar = self._bars[label] = tqdm(total=total, desc=f"[simulate] {label}",
                                           unit="job" if label == "jobs" else "step",
                                           **pace, **self.options)  # fmt: skip
        if done < total:
            bar.update(done - bar.n)
        else:  # close() draws the final state once
            bar.n = done
            bar.close()


@reports_progress
def simulate_and_write(
    design: Design,
    design_path: str | Path,
    scenario: Scenario,
    runs: int,
    seed: int,
    out: str | Path,
    log: Callable[[str], None] | None = print,
    progress: Callable | None = None,
    baseline: bool = True,
    executor=None,
) -> MonteCarloResult:
    """:func:`toolbox.simulation.monte_carlo.simulate`, then ``metrics.json`` and figures in ``out``.

    Parameters
    ----------
    design : Design
        The design.
    design_path : str | Path
        Its file, named in ``metrics.json``.
    scenario : Scenario
        The scenario simulated.
    runs : int
        Monte Carlo runs.
    seed : int
        Seed of the runs (:class:`numpy.random.SeedSequence`).
    out : str | Path
        The directory written.
    log : Callable[[str], None], optional
        Receives each progress line; None keeps it quiet.
    progress : Callable, optional
        ``progress(label, done, total)`` for progress bars.
    baseline : bool, optional
        Simulate the baseline design too.
    executor : concurrent.futures.Executor, optional
        Where the runs go; None runs in-process.

    Returns
    -------
    MonteCarloResult
        The campaign's result, already saved.
    """
    window = (design.simulation or {}).get("window")
    result = simulate(design, scenario, runs, seed, baseline=baseline, executor=executor,
                      progress=progress, window=window and tuple(window))  # fmt: skip
    result.metrics()["design"]["path"] = Path(design_path).name
    written = result.save(out)
    logger.info(f"[simulate] wrote {written['metrics']} and {len(written['figures'])} figures in "
        f"{Path(out) / 'figures'}")  # fmt: skip
    return result
