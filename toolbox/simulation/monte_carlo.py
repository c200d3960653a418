"""Monte Carlo of a design: :func:`simulate` and the :class:`MonteCarloResult` it returns.

The proposed loop and the baseline run on common random numbers
(:mod:`toolbox.simulation.campaign`). Nothing is written unless asked:
:meth:`MonteCarloResult.metrics` is a dict, :meth:`MonteCarloResult.plot`
gives open figures, :meth:`MonteCarloResult.save` writes ``metrics.json`` and
the PNG figures.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolbox.arguments import checked
from toolbox.artefacts import load_artefact, staged_set
from toolbox.errors import (
    InfeasibleDesignError,
    SolverFailureError,
    ToolboxError,
    UnverifiedDesignError,
    refuse_while_reimported,
)
from toolbox.progress import reports_progress
from toolbox.simulation.baseline import BaselineDesign, design_baseline
from toolbox.simulation.campaign import CampaignResult, run_campaign
from toolbox.simulation.figures import write_figures
from toolbox.simulation.metrics import (
    METRICS_SCHEMA,
    METRICS_SCHEMA_VERSION,
    campaign_metrics,
    write_metrics_json,
)
from toolbox.simulation.scenario import Scenario
from toolbox.simulation.step import check_step
from toolbox.synthesis.record import Design

logger = logging.getLogger(__name__)

#: Upper limits of one campaign: beyond them a run would not end in any useful time.
MAX_RUNS = 100_000
MAX_STEPS = 1e8

__all__ = ["MonteCarloResult", "simulate"]


@dataclass
class MonteCarloResult:
    """The runs of one Monte Carlo campaign, with its metrics and figures on demand.

    Attributes
    ----------
    campaign : CampaignResult
        Recorded states, estimates, inputs and faults of every run.
    baseline : BaselineDesign or None
        The comparison design the baseline loop ran.
    window : (float, float)
        Time window (s) of the RMS figures.
    seconds : float
        Wall time of the simulation.
    baseline_error : str or None
        Why no baseline ran although one was asked for (its design failed), else None.
    """

    campaign: CampaignResult
    baseline: BaselineDesign | None
    window: tuple[float, float]
    seconds: float
    baseline_error: str | None = None

    @property
    def design(self) -> Design:
        """The design that ran."""
        return self.campaign.design

    @functools.cached_property
    def _metrics(self) -> dict:
        m = campaign_metrics(self.campaign, window=self.window)
        m["simulation_seconds"] = round(self.seconds, 2)
        m["design"] = {"model_hash": self.design.model_hash, "digest": self.design.digest}
        if self.baseline is not None:
            m["baseline_design"] = {
                "description": "deterministic SOS tracking design (32) on the plant states, "
                "u = K(x̃)(x̃ − x_r) with x̃ the raw sampled measurement (toolbox.simulation.baseline)",
                "K": np.asarray(self.baseline.step1.K1).tolist(),
                "worst_vertex_eigenvalue": self.baseline.step1.worst_vertex_eigenvalue,
                "status": self.baseline.step1.summary["status"],
            }
        elif self.baseline_error is not None:
            m["baseline_design"] = {"skipped": self.baseline_error}
        return m

    def metrics(self) -> dict:
        """The campaign's metrics, JSON-ready (schema in ``docs/metrics-json.md``).

        Returns
        -------
        dict
        """
        return self._metrics

    def plot(self, out: str | Path | None = None) -> list:
        """The figures: open matplotlib figures, or written as PNG into ``out`` (→ paths).

        Parameters
        ----------
        out : str | Path, optional
            The directory the PNG files go to.

        Returns
        -------
        list
            Paths when ``out`` is given, else open figures.
        """
        return write_figures(self.campaign, out)

    def save(self, out: str | Path) -> dict[str, object]:
        """Write ``metrics.json`` and ``figures/*.png`` into ``out`` as one set; returns their paths.

        The set is written to a staging directory, checked (metrics.json read back
        against its schema, every figure non-empty and listed with its SHA-256 in
        metrics.json) and only then moved into place: an error or an interrupt
        leaves the previous set as it was.

        Parameters
        ----------
        out : str | Path
            The directory.

        Returns
        -------
        dict[str, object]
            ``metrics`` and ``figures`` paths.
        """
        out = Path(out)
        with staged_set(out) as stage:
            figures = self.plot(stage / "figures")
            digests = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in figures}
            if not figures or any(p.stat().st_size == 0 for p in figures):
                raise ToolboxError(f"the figures of {out} came out empty; nothing was replaced")
            write_metrics_json({**self.metrics(), "figures": digests}, stage / "metrics.json")
            load_artefact(stage / "metrics.json", METRICS_SCHEMA, METRICS_SCHEMA_VERSION)
        return {"metrics": out / "metrics.json",
                "figures": [out / "figures" / name for name in digests]}  # fmt: skip


@checked(
    "toolbox.simulate",
    design="toolbox.design(...) or toolbox.Design.load(path, plant)",
    scenario="a toolbox.Scenario, e.g. from the model file's make_scenario()",
)
@reports_progress
def simulate(
    design: Design,
    scenario: Scenario,
    runs: int = 50,
    seed: int = 0,
    baseline: bool = True,
    executor: Executor | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    log: Callable[[str], None] | None = None,
    batch_size: int | None = None,
    window: tuple[float, float] | None = None,
    route: str = "auto",
) -> MonteCarloResult:
    """Monte Carlo simulation of the designed closed loop (and the baseline) on a scenario.

    Parameters
    ----------
    design : Design
    scenario : Scenario
        Reference, faults, noise, initial state, step and horizon.
    runs, seed : int
        Noisy runs, and the root seed: run j uses ``SeedSequence(seed).spawn(runs)[j]``,
        so the numbers do not depend on the batch size or the executor.
    baseline : bool
        Also design and run the baseline (:mod:`toolbox.simulation.baseline`).
    executor : concurrent.futures.Executor, optional
        Where the noisy runs go (processes, a Dask cluster); None runs in-process.
    progress : callable, optional
        ``progress(label, done, total)``.
    log : callable or None
        Receives one line per stage (:mod:`toolbox.progress`); None (the default) keeps it quiet.
    window : (float, float), optional
        RMS window; default ``(min(10, T/2), T)`` for the horizon T.
    route : {"auto", "c", "numpy"}
        The whole time loop in C (``"auto"`` where it compiles) or the numpy
        reference; the same numbers either way (:func:`toolbox.simulation.campaign.run_campaign`).
    batch_size : int, optional
        Noisy runs simulated together (the same numbers whatever it is).

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    ToolboxError
        ``runs < 1``, or a campaign that cannot be rebuilt in another process.
    """
    refuse_while_reimported("toolbox.simulate")
    if (
        isinstance(runs, bool)
        or not isinstance(runs, int | np.integer)
        or not 1 <= runs <= MAX_RUNS
    ):
        raise ToolboxError(f"runs must be a whole number in [1, {MAX_RUNS}], got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ToolboxError(f"seed must be a whole number ≥ 0, got {seed!r}")
    steps = scenario.horizon / scenario.dt
    if not steps <= MAX_STEPS:
        raise ToolboxError(
            f"scenario '{scenario.name}': {scenario.horizon:g} s at Δt = {scenario.dt:g} s is "
            f"{steps:.3g} steps a run, more than {MAX_STEPS:.0e}: shorten the horizon or "
            "lengthen the step"
        )
    sysm = design.system
    scenario.check_for(sysm.n_states, sysm.n_outputs, sysm.n_actuator_faults, sysm.n_sensor_faults)
    check_step(design, scenario.dt, f"simulate (scenario '{scenario.name}')")
    base, why = _baseline(design) if baseline else (None, None)
    logger.info(
        f"[simulate] {scenario.name}: {runs} runs + 1 noise-free, {scenario.horizon:g} s at "
        f"Δt = {scenario.dt:g} s, seed {seed}"
    )
    t0 = time.perf_counter()
    per_job = max(1, -(-runs // (2 * (os.cpu_count() or 1))))  # about two jobs per core
    c = run_campaign(
        design, scenario, runs, seed, baseline=base, batch_size=batch_size, progress=progress,
        executor=executor, runs_per_job=per_job, route=route,
    )  # fmt: skip
    for name, run in (("proposed", c.proposed), ("baseline", c.baseline)):
        if run is not None and run.events:
            logger.info(f"[simulate] {name}: {len({e.path for e in run.events})} run(s) stopped, e.g. "
                + run.events[0].describe())  # fmt: skip
    window = window or (min(10.0, scenario.horizon / 2), scenario.horizon)
    return MonteCarloResult(c, base, window, time.perf_counter() - t0, why)


def _baseline(design: Design) -> tuple[BaselineDesign | None, str | None]:
    """The comparison design, or None and why: its failure does not stop the proposed loop."""
    try:
        return design_baseline(design.fuzzy, design.parameters), None
    except (InfeasibleDesignError, SolverFailureError, UnverifiedDesignError) as exc:
        why = f"the baseline (deterministic state feedback (32)) has no design: {str(exc).rstrip('.')}"
        logger.info(f"[baseline] {why}. The proposed loop runs alone; metrics.json records why")
        return None, why
