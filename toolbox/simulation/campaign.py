"""Monte Carlo campaign: the proposed loop and the baseline on the same noise realisations.

Run j of a campaign with seed s uses ``SeedSequence(s).spawn(runs)[j]`` for
both loops, and both loops draw the same sources in the same order (Wiener,
Poisson, process noise v, measurement noise n), so run j of the proposed loop
and run j of the baseline see identical noise: common random numbers. The
simulator spawns per path, so a run's numbers do not depend on the batch.

A noise-free companion run (no v, n, Wiener or Poisson) of each loop gives
the deterministic part of the response, for the empirical attenuation of
:mod:`toolbox.simulation.metrics`.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np

from toolbox.augmented.reference import extended_reference
from toolbox.errors import ToolboxError
from toolbox.simulation.baseline import BaselineDesign, OutputFeedbackLoop
from toolbox.simulation.loop import ObserverBasedLoop, StochasticPlant
from toolbox.simulation.scenario import Scenario, reference_input
from toolbox.simulation.sde import SimulationResult, simulate_sde
from toolbox.simulation.time_loop import TimeLoopRun
from toolbox.synthesis.record import Design

__all__ = [
    "ROUTES",
    "CampaignResult",
    "LoopRun",
    "closed_loops",
    "region_box",
    "run_campaign",
    "time_loop_route",
]


@dataclass
class LoopRun:
    """Recorded runs of one loop.

    Attributes
    ----------
    x : ndarray (R, T, n)
        Plant states.
    xr : ndarray (R, T, n)
        Reference states x_r.
    u : ndarray (R, T, m)
        Control inputs.
    xhat : ndarray (R, T, N) or None
        Observer estimates of the augmented state (proposed loop only).
    events : list
        Paths stopped by the simulator (non-finite or outside the box).
    """

    x: np.ndarray
    xr: np.ndarray
    u: np.ndarray
    xhat: np.ndarray | None
    events: list


@dataclass
class CampaignResult:
    """Proposed and baseline runs, their noise-free companions, and the true faults."""

    t: np.ndarray
    proposed: LoopRun
    baseline: LoopRun | None
    proposed_clean: LoopRun
    baseline_clean: LoopRun | None
    f_a: np.ndarray
    f_s: np.ndarray
    v: np.ndarray
    n: np.ndarray
    runs: int
    seed: int
    scenario: Scenario
    design: Design


def closed_loops(
    design: Design,
    scenario: Scenario,
    baseline: BaselineDesign | None,
    noisy: bool,
    compiled: bool | None = None,
):
    """The proposed loop (8)+(10)+(12)+(14) of a design, and the baseline's, on a scenario.

    Parameters
    ----------
    design : Design
        The design.
    scenario : Scenario
        The scenario.
    baseline : BaselineDesign | None
        The baseline design, if any.
    noisy : bool
        Whether the noise is drawn (False: the noise-free runs).
    compiled : bool, optional
        Compile the loops' fields to C (None: where it builds).

    Returns
    -------
    (ObserverBasedLoop, OutputFeedbackLoop or None, int)
        The loops and N, the size of x̄. ``compiled`` is passed to
        :class:`toolbox.simulation.loop.ObserverBasedLoop`; ``noisy=False`` gives the
        noise-free companion.
    """
    ctl = design.controller()
    sysm = design.system
    r = reference_input(scenario.desired, ctl.A_r, ctl.B_r)
    v_std = scenario.v_std if noisy else 0.0
    n_std = scenario.n_std if noisy else 0.0
    proposed = ObserverBasedLoop(
        ctl.fuzzy, ctl.faults, ctl.schedule, ctl.reference, r,
        scenario.f_a, scenario.f_s, v_std, n_std, compiled,
    )  # fmt: skip
    base = None
    if baseline is not None:
        plain = extended_reference(ctl.A_r, ctl.B_r, np.zeros((0, 0)), np.zeros((0, 0)))
        plant = StochasticPlant(sysm, scenario.f_a, scenario.f_s, v_std, n_std)
        base = OutputFeedbackLoop(plant, baseline, plain, r)
    return proposed, base, ctl.n_aug


ROUTES = ("auto", "c", "numpy")


def _check_route(route: str) -> None:
    if route not in ROUTES:
        raise ToolboxError(f"route must be one of {', '.join(ROUTES)}; got {route!r}")


def time_loop_route(route: str, loop) -> str:
    """``"c"`` or ``"numpy"``: the route a campaign takes for a loop (``"auto"``: C where it builds).

    Parameters
    ----------
    route : str
        ``"auto"``, ``"c"`` or ``"numpy"``.
    loop
        The loop simulated.

    Returns
    -------
    str

    Raises
    ------
    ToolboxError
        For an unknown route, or ``"c"`` where the time loop cannot be compiled.
    """
    _check_route(route)
    if route == "numpy" or (route == "auto" and not loop.compiled):
        return "numpy"
    try:
        loop.time_loop()
    except ToolboxError:
        if route == "c":
            raise
        return "numpy"
    return "c"


def _simulate(loop, z0, scenario, seeds, noisy, record_every, batch_size, box, progress,
              control, route: str = "auto") -> SimulationResult:  # fmt: skip
    lam = loop.plant.system.jump_intensity if noisy else 0.0
    if time_loop_route(route, loop) == "c":  # the whole time loop in C, the same numbers
        run = TimeLoopRun(z0, scenario.dt, scenario.n_steps, lam, noisy, noisy and lam > 0, box,
                          record_every, loop.shared_unchecked)  # fmt: skip
        return loop.time_loop().simulate(run, list(seeds), len(seeds), progress=progress)
    return simulate_sde(
        loop.drift, loop.diffusion if noisy else None, loop.jump if noisy and lam > 0 else None, z0,
        scenario.dt, scenario.n_steps, lam, n_paths=len(seeds), seed=list(seeds),
        batch_size=batch_size, extra_sources=loop.sources, box=box, record_every=record_every,
        progress=progress, signals=control,
    )  # fmt: skip


def region_box(sysm, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The simulator's box that stops a run whose plant state leaves the modelling region.

    The plant rows come first in a stacked state of ``width`` rows; the others are unbounded.

    Parameters
    ----------
    sysm : StochasticSystem
        The plant (1).
    width : int
        Rows of the stacked state.

    Returns
    -------
    tuple[ndarray, ndarray]
        The lower and upper bounds (width,).
    """
    lo, hi = np.full(width, -np.inf), np.full(width, np.inf)
    for name, (a, b) in sysm.region.bounds.items():
        j = sysm.state_index(name)
        lo[j], hi[j] = a, b
    return lo, hi


def _simulate_loops(design, scenario, baseline, noisy, seeds, record_every, batch_size,
                    progress, offset: int = 0, route: str = "auto"):  # fmt: skip
    """Both loops on the runs of ``seeds`` (SeedSequences); event paths shifted by ``offset``."""
    fm = design.fuzzy
    n = fm.system.n_states
    xd0 = scenario.desired(0.0)[0]
    proposed, base, N = closed_loops(design, scenario, baseline, noisy)
    z0 = np.concatenate([scenario.x0, scenario.xhat0, np.zeros(N - n), xd0, np.zeros(N - n)])
    suffix = "" if noisy else " (noise-free)"
    res = _simulate(
        proposed, z0, scenario, seeds, noisy, record_every, batch_size, region_box(fm.system, z0.size),
        _progress(progress, "proposed" + suffix),
        lambda t, Z, xi, lp=proposed: lp.control(*lp.split(Z)[1:], t), route,
    )  # fmt: skip
    X, Xh, Xr = proposed.split(res.x)
    runs_p = LoopRun(X, Xr[..., :n], res.signals, Xh, _shift(res.events, offset))
    runs_b = None
    if base is not None:
        zb = np.concatenate([scenario.x0, xd0])
        resb = _simulate(
            base, zb, scenario, seeds, noisy, record_every, batch_size, region_box(fm.system, zb.size),
            _progress(progress, "baseline" + suffix),
            lambda t, Z, xi, lp=base: lp.control(t, Z[:, :n], Z[:, n:], xi["n"]), route,
        )  # fmt: skip
        runs_b = LoopRun(resb.x[..., :n], resb.x[..., n:], resb.signals, None,
                         _shift(resb.events, offset))  # fmt: skip
    return res.t, runs_p, runs_b


def _shift(events, offset: int):
    from dataclasses import replace

    return [replace(e, path=e.path + offset) for e in events]


@dataclass(frozen=True)
class _Job:
    """What a worker process needs to rebuild a campaign (all picklable)."""

    doc: dict
    system_source: str
    scenario_factory: str
    scenario_settings: dict
    baseline_gains: np.ndarray | None
    record_every: int
    batch_size: int | None
    route: str = "auto"


def _run_job(job: _Job, seeds: list, offset: int):
    """Worker: rebuild model, scenario and baseline, then simulate these runs."""
    from toolbox.model.loading import load_system, model_file_sha256, resolve_reference

    recorded = job.doc["model"].get("source_sha256")
    if recorded is not None and model_file_sha256(job.system_source) != recorded:
        raise ToolboxError(  # never run a model file the design was not made from
            f"the model file of {job.system_source} changed while the campaign ran; rerun it"
        )
    # the parent's own document, checked there: the digest again, not the certificate
    design = Design.from_dict(job.doc, load_system(job.system_source), verify=False)
    scenario = resolve_reference(job.scenario_factory, "scenario")(**job.scenario_settings)
    baseline = None
    if job.baseline_gains is not None:
        baseline = BaselineDesign(design.schedule(K1=job.baseline_gains), None)
    return _simulate_loops(design, scenario, baseline, True, seeds, job.record_every,
                           job.batch_size, None, offset, job.route)  # fmt: skip


def _merge(parts):
    def cat(attr, runs):
        vals = [getattr(r, attr) for r in runs]
        return None if vals[0] is None else np.concatenate(vals)

    out = []
    for k in (1, 2):
        runs = [part[k] for part in parts]
        if runs[0] is None:
            out.append(None)
            continue
        out.append(LoopRun(cat("x", runs), cat("xr", runs), cat("u", runs), cat("xhat", runs),
                           [e for r in runs for e in r.events]))  # fmt: skip
    return parts[0][0], out[0], out[1]


def run_campaign(
    design: Design,
    scenario: Scenario,
    runs: int,
    seed: int,
    baseline: BaselineDesign | None = None,
    record_every: int = 4,
    batch_size: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    executor: Executor | None = None,
    runs_per_job: int = 10,
    route: str = "auto",
) -> CampaignResult:
    """Simulate ``runs`` noisy runs of the proposed loop (and the baseline) plus noise-free ones.

    Parameters
    ----------
    design : Design
        The design (:func:`toolbox.synthesis.design.design` or :meth:`Design.load`).
    scenario : Scenario
    runs, seed : int
    baseline : BaselineDesign, optional
    record_every : int
        Keep every k-th step.
    batch_size : int, optional
        Runs simulated together; the result does not depend on it.
    progress : callable, optional
        ``progress(label, done_steps, total_steps)`` (in-process runs only).
    executor : concurrent.futures.Executor, optional
        Run the noisy runs as jobs of ``runs_per_job`` runs on it (e.g. a
        ``ProcessPoolExecutor``, or ``distributed.Client.get_executor()``).
        Each job gets its runs' own SeedSequence children, so the result is
        identical to the in-process one. The design must record its model
        source and the scenario its factory.
    route : {"auto", "c", "numpy"}
        ``"c"``: the whole time loop in compiled code on all cores
        (:mod:`toolbox.simulation.time_loop`); ``"numpy"``: the reference,
        :func:`toolbox.simulation.sde.simulate_sde` stepping all paths from
        Python. Both give the same numbers bit for bit; ``"auto"`` takes C
        where gcc and numpy's C random library are there.
    runs_per_job : int, optional
        Noisy runs per job handed to ``executor``.

    Returns
    -------
    CampaignResult
        The runs, recorded.

    Raises
    ------
    ToolboxError
        Bad counts, or a campaign that cannot be rebuilt in another process.
    """
    if runs < 1:
        raise ToolboxError(f"runs must be ≥ 1, got {runs}")
    _check_route(route)
    sysm = design.system
    children = np.random.SeedSequence(seed).spawn(runs)
    if executor is None:
        noisy = _simulate_loops(design, scenario, baseline, True, children, record_every,
                                batch_size, progress, route=route)  # fmt: skip
    else:
        noisy = _run_on(executor, design, scenario, baseline, children, record_every, batch_size,
                        runs_per_job, progress, route)  # fmt: skip
    clean = _simulate_loops(design, scenario, baseline, False, children[:1], record_every,
                            batch_size, progress, route=route)  # fmt: skip
    t = noisy[0]
    v, nn = _noise_energy(scenario, runs, seed, sysm)
    return CampaignResult(
        t=t,
        proposed=noisy[1],
        baseline=noisy[2],
        proposed_clean=clean[1],
        baseline_clean=clean[2],
        f_a=np.stack([scenario.f_a(s) for s in t]),
        f_s=np.stack([scenario.f_s(s) for s in t]),
        v=v,
        n=nn,
        runs=runs,
        seed=seed,
        scenario=scenario,
        design=design,
    )


def _run_on(executor, design, scenario, baseline, children, record_every, batch_size, per_job,
            progress, route):  # fmt: skip
    if not scenario.factory:
        raise ToolboxError(
            f"scenario '{scenario.name}' has no factory, so other processes cannot rebuild it; "
            "set Scenario.factory and Scenario.settings"
        )
    if design.source is None:
        raise ToolboxError(
            "the design records no model source, so other processes cannot rebuild its plant; "
            "set Design.source (e.g. 'path/model.py:make_system') or run in-process (executor=None)"
        )
    job = _Job(
        design.to_dict(), design.source, scenario.factory,
        dict(scenario.settings), None if baseline is None else np.asarray(baseline.schedule.K1),
        record_every, batch_size, route,
    )  # fmt: skip
    starts = range(0, len(children), per_job)
    futures = [executor.submit(_run_job, job, children[a : a + per_job], a) for a in starts]
    if progress is not None:
        progress("jobs", 0, len(futures))  # starts the clock at submission
    parts = []
    try:
        for k, f in enumerate(futures):
            parts.append(f.result())
            if progress is not None:
                progress("jobs", k + 1, len(futures))
    except BrokenProcessPool as exc:
        raise ToolboxError(
            "a simulation worker process died before it answered (its error, if any, is printed "
            "above). With a 'spawn' or 'forkserver' process pool the usual cause is a script "
            "without an 'if __name__ == \"__main__\":' guard, which every worker re-imports; "
            "otherwise memory, or a crash in the worker"
        ) from exc
    return _merge(parts)


def _noise_energy(scenario, runs, seed, sysm):
    """``∫|v|²dt`` and ``∫|n|²dt`` per run, from the same streams the loops drew.

    Sources 2 and 3 of each run are v and n (after Wiener and Poisson, see
    :func:`toolbox.simulation.sde.path_generators`).
    """
    from toolbox.simulation.loop import noise_channels
    from toolbox.simulation.sde import path_generators

    (_, v_scale), (_, n_scale) = (noise_channels(scenario.v_std, sysm.n_states),
                                  noise_channels(scenario.n_std, sysm.n_outputs))  # fmt: skip
    steps = scenario.n_steps
    ev, en = np.zeros(runs), np.zeros(runs)
    for j, g in enumerate(path_generators(seed, runs, 4)):
        v = _draw(g[2], steps, v_scale.size) * v_scale
        nn = _draw(g[3], steps, n_scale.size) * n_scale
        ev[j] = np.sum(v**2) * scenario.dt
        en[j] = np.sum(nn**2) * scenario.dt
    return ev, en


def _draw(gen: np.random.Generator, steps: int, dim: int) -> np.ndarray:
    """The standard normal draws of one source, in the simulator's block order."""
    from toolbox.simulation.sde import _BLOCK

    blocks = -(-steps // _BLOCK)
    return np.concatenate([gen.standard_normal((_BLOCK, dim)) for _ in range(blocks)])[:steps]


def _progress(progress, label):
    if progress is None:
        return None
    return lambda done, total: progress(label, done, total)
