"""Closed-loop metrics of a campaign, and ``metrics.json`` (schema ``spfs.metrics`` v1).

Every figure is a mean over the runs that reached the horizon, with the 95%
confidence half-width of the mean (Student t, runs − 1 degrees of freedom)
beside it. RMS figures are taken over the evaluation window (``[simulation]
window`` of the design file; default ``(min(10, T/2), T)`` for a horizon T); maxima
over the whole horizon. A plant other than a planar vehicle reports every tracked
state (:meth:`toolbox.simulation.scenario.Scenario.tracked_states`). ``docs/metrics-json.md`` documents
every field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toolbox.artefacts import atomic_write_json
from toolbox.simulation.campaign import CampaignResult, LoopRun
from toolbox.synthesis.parameters import DesignParameters

__all__ = [
    "ATTENUATION_DEFINITION",
    "METRICS_SCHEMA",
    "METRICS_SCHEMA_VERSION",
    "campaign_metrics",
    "is_planar_vehicle",
    "lateral_offset",
    "write_metrics_json",
]

METRICS_SCHEMA = "spfs.metrics"
METRICS_SCHEMA_VERSION = 1

ATTENUATION_DEFINITION = (
    "incremental energy ratio E∫(Δe_Eᵀ Q_E Δe_E + Δe_Tᵀ Q_T Δe_T + Δuᵀ R Δu)dt / "
    "E∫(vᵀv + nᵀn)dt over [0, t_f], where Δ is the difference between a noisy run and the "
    "noise-free run of the same loop (same reference and faults). (15) puts rᵀr in the "
    "denominator, but r ramps (X_r reaches hundreds of metres), so its energy swamps the ratio; "
    "the difference removes the deterministic response to r and the faults and measures what "
    "(15) is about, the attenuation of the disturbances. The Wiener and Poisson fluctuations "
    "act in the numerator but are not counted in the denominator, so the figure is "
    "conservative. 'ratio_15' gives (15) literally (without deducting V₁), for comparison."
)


def lateral_offset(x: np.ndarray, xr: np.ndarray) -> np.ndarray:
    """Cross-track error ``−sin θ_r (X − X_r) + cos θ_r (Y − Y_r)`` (states X, Y, θ first).

    Parameters
    ----------
    x : ndarray
        (…, n) states, X, Y, θ first.
    xr : ndarray
        (…, n) reference states.

    Returns
    -------
    ndarray
    """
    th = xr[..., 2]
    return -np.sin(th) * (x[..., 0] - xr[..., 0]) + np.cos(th) * (x[..., 1] - xr[..., 1])


def _summary(per_run: np.ndarray) -> dict:
    from scipy import stats  # 0.6 s to import: not on every start of the toolbox

    v = per_run[np.isfinite(per_run)]
    if v.size == 0:
        return {"mean": None, "ci95": None, "runs": 0}
    half = (
        float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
        if v.size > 1
        else None
    )
    return {"mean": float(v.mean()), "ci95": half, "runs": int(v.size)}


def _rms(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """RMS over time (axis 1) inside ``mask``; values (R, T) or (R, T, k) summed over k."""
    sq = values**2 if values.ndim == 2 else np.sum(values**2, axis=-1)
    return np.sqrt(np.mean(sq[:, mask], axis=1))


def is_planar_vehicle(names) -> bool:
    """Whether the first three states are X, Y, θ (the AGV's path metrics apply).

    Parameters
    ----------
    names : list of str
        The state names.

    Returns
    -------
    bool
    """
    return list(names[:3]) == ["X", "Y", "theta"]


def _tracking(run: LoopRun, mask: np.ndarray, names, tracked: list[str]) -> dict:
    if is_planar_vehicle(names):
        pos = run.x[..., :2] - run.xr[..., :2]
        lat = lateral_offset(run.x, run.xr)
        return {
            "max_lateral_offset_m": _summary(np.max(np.abs(lat), axis=1)),
            "max_lateral_offset_window_m": _summary(np.max(np.abs(lat[:, mask]), axis=1)),
            "mean_lateral_offset_m": _summary(np.mean(lat[:, mask], axis=1)),
            "rms_position_error_m": _summary(_rms(pos, mask)),
            "control_rms": _summary(_rms(run.u, mask)),
        }
    cols = [names.index(v) for v in tracked]  # any other plant: every tracked state
    err = run.x[..., cols] - run.xr[..., cols]
    return {
        "tracked_states": list(tracked),
        "max_tracking_error": _summary(np.max(np.linalg.norm(err, axis=-1), axis=1)),
        "rms_tracking_error": _summary(_rms(err, mask)),
        "per_state": {
            v: {
                "rms": _summary(_rms(err[..., k], mask)),
                "max": _summary(np.max(np.abs(err[..., k]), axis=1)),
                "mean": _summary(np.mean(err[:, mask, k], axis=1)),
            }
            for k, v in enumerate(tracked)
        },
        "control_rms": _summary(_rms(run.u, mask)),
    }


def _fault_chain(f: np.ndarray, t: np.ndarray, scenario_fn, k1: int, h: float) -> np.ndarray:
    """True smoothed-fault states ``[f(t), f(t − h), …]`` (f = 0 before t = 0)."""
    cols = [f]
    for i in range(1, k1):
        cols.append(np.stack([scenario_fn(s - i * h) if s - i * h >= 0 else 0 * f[0] for s in t]))
    return np.concatenate(cols, axis=-1)


def _estimation_error(run: LoopRun, true_aug: np.ndarray) -> np.ndarray:
    """``x̄ − x̂̄``: plant states and the true smoothed-fault states against the estimate."""
    truth = np.broadcast_to(true_aug, (*run.x.shape[:2], true_aug.shape[-1]))
    return np.concatenate([run.x, truth], axis=-1) - run.xhat


def _energy(run: LoopRun, clean: LoopRun, true_aug, w: dict, dt: float) -> np.ndarray:
    n = run.x.shape[-1]
    dE = _estimation_error(run, true_aug) - _estimation_error(clean, true_aug)
    dT = (run.x - run.xr) - (clean.x - clean.xr)
    du = run.u - clean.u
    dens = (
        np.einsum("rti,ij,rtj->rt", dE, w["Q_E"], dE)
        + np.einsum("rti,ij,rtj->rt", dT, w["Q_T"][:n, :n], dT)
        + np.einsum("rti,ij,rtj->rt", du, w["R"], du)
    )
    return np.sum(dens, axis=1) * dt


def _literal_ratio(run: LoopRun, true_aug, w, dt, noise_energy, r_energy) -> np.ndarray:
    eE = _estimation_error(run, true_aug)
    eT = run.x - run.xr
    num = (
        np.einsum("rti,ij,rtj->rt", eE, w["Q_E"], eE)
        + np.einsum("rti,ij,rtj->rt", eT, w["Q_T"], eT)
        + np.einsum("rti,ij,rtj->rt", run.u, w["R"], run.u)
    ).sum(axis=1) * dt
    return num / (noise_energy + r_energy)


def campaign_metrics(c: CampaignResult, window: tuple[float, float] = (10.0, 50.0)) -> dict:
    """The metrics of a campaign (proposed against baseline) as a JSON-ready dict.

    Parameters
    ----------
    c : CampaignResult
        The campaign, with the design it ran (for ρ and the weights of (15)).
    window : (float, float)
        Time window of the RMS and mean figures (maxima are over the whole run, and
        ``max_lateral_offset_window_m`` over the window). :func:`toolbox.simulate`
        passes ``(min(10, T/2), T)`` for a horizon T.

    Returns
    -------
    dict
        The document (docs/metrics-json.md).
    """
    params = c.design.parameters
    t = c.t
    mask = (t >= window[0]) & (t <= window[1])
    dt = float(t[1] - t[0])
    p = c.proposed
    n = p.x.shape[-1]
    N = p.xhat.shape[-1]
    k1 = params.faults.k + 1
    n_fa, n_fs = c.f_a.shape[1], c.f_s.shape[1]
    sc = c.scenario
    true_aug = np.concatenate(
        [
            _fault_chain(c.f_a, t, sc.f_a, k1, params.faults.h),
            _fault_chain(c.f_s, t, sc.f_s, k1, params.faults.h),
        ],
        axis=-1,
    )
    w = params.matrices(n, N, p.u.shape[-1], k1 * n_fa, k1 * n_fs)
    names = list(c.design.system.state_names)
    tracked = c.scenario.tracked_states(names)
    proposed = _tracking(p, mask, names, tracked)
    proposed["fa_rmse"] = _summary(_rms(p.xhat[..., n] - c.f_a[None, :, 0], mask))
    proposed["fs_rmse"] = _summary(_rms(p.xhat[..., n + k1 * n_fa] - c.f_s[None, :, 0], mask))
    proposed["state_estimation_rmse"] = {
        name: _summary(_rms(p.xhat[..., i] - p.x[..., i], mask)) for i, name in enumerate(names)
    }
    noise = c.v + c.n
    num = _energy(p, c.proposed_clean, true_aug, w, dt)
    ok = np.isfinite(num)
    r_fn = _reference_energy(c, params)
    out = {
        "schema": METRICS_SCHEMA,
        "schema_version": METRICS_SCHEMA_VERSION,
        "runs": c.runs,
        "seed": c.seed,
        "completed_runs": {
            "proposed": int(c.runs - len({e.path for e in p.events})),
            "baseline": None
            if c.baseline is None
            else int(c.runs - len({e.path for e in c.baseline.events})),
        },
        "left_region": {
            "proposed": _exits(p.events),
            "baseline": None if c.baseline is None else _exits(c.baseline.events),
        },
        "left_input_range": {
            "proposed": _input_exits(p, t, c.design.system),
            "baseline": None
            if c.baseline is None
            else _input_exits(c.baseline, t, c.design.system),
        },
        "window_s": list(window),
        "proposed": proposed,
        "baseline": None if c.baseline is None else _tracking(c.baseline, mask, names, tracked),
        "attenuation": {
            "rho": float(c.design.rho),
            "empirical": float(np.mean(num[ok]) / np.mean(noise[ok])) if ok.any() else None,
            "per_run": _summary(num / noise),
            "ratio_15": _summary(_literal_ratio(p, true_aug, w, dt, noise, r_fn)),
            "definition": ATTENUATION_DEFINITION,
        },
        "scenario": _jsonable(sc.description),
    }
    return out


def _reference_energy(c: CampaignResult, params: DesignParameters) -> float:
    from toolbox.simulation.scenario import reference_input

    n = c.proposed.x.shape[-1]
    mats = params.matrices(n, n, 1, 0, 0)
    r = reference_input(c.scenario.desired, mats["A_r"], mats["B_r"])
    ts = np.arange(0.0, c.scenario.horizon, c.scenario.dt)
    return float(sum(np.sum(r(s) ** 2) for s in ts) * c.scenario.dt)


def _jsonable(d: dict) -> dict:
    return {k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in d.items()}


def write_metrics_json(metrics: dict, path: str | Path) -> Path:
    """Write ``metrics.json`` atomically.

    Parameters
    ----------
    metrics : dict
        The document.
    path : str | Path
        The file.

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_json(path, metrics)


def _input_exits(run: LoopRun, t: np.ndarray, system) -> dict:
    """Per declared input range (``StochasticSystem.input_bounds``): how many runs applied a
    command outside it, and when first. The certificate of an input-bounded mismatch holds
    only inside it (:mod:`toolbox.synthesis.mismatch`); the simulator does not clip."""
    out = {}
    for name, (lo, hi) in system.input_bounds.bounds.items():
        u = run.u[..., system.input_names.index(name)]
        with np.errstate(invalid="ignore"):
            outside = (u < lo) | (u > hi)
        hit = outside.any(axis=1)
        first = [float(t[np.argmax(row)]) for row in outside[hit]]
        out[name] = {"range": [lo, hi], "runs": int(hit.sum()),
                     "first_time_s": min(first) if first else None}  # fmt: skip
    return out


def _exits(events) -> dict:
    """How many runs the simulator stopped outside the region or non-finite, and when."""
    out = {}
    for kind in ("left region", "non-finite"):
        times = [e.time for e in events if e.kind == kind]
        key = kind.replace(" ", "_").replace("-", "_")
        out[key] = {"runs": len({e.path for e in events if e.kind == kind}),
                    "first_time_s": min(times) if times else None}  # fmt: skip
    return out
