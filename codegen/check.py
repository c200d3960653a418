"""Compare the compiled C kernels with the Python reference at random points of the region."""

from __future__ import annotations

import numpy as np

from codegen.harness import CController
from codegen.kernels import Kernels
from toolbox.augmented.observer import observer_function
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.synthesis.record import Design
from toolbox.synthesis.verification import sample_points

__all__ = ["check_kernels", "check_points"]


def check_points(fm: FuzzyModel, bounds: dict, count: int, rng: np.random.Generator) -> np.ndarray:
    """Plant states inside the region and the scheduling box; a tenth put on its boundary.

    Parameters
    ----------
    fm : FuzzyModel
        The fuzzy model (2) of the plant.
    bounds : dict
        The scheduling box ``{state: (lo, hi)}``.
    count : int
        How many points.
    rng : np.random.Generator
        The seeded generator the points are drawn from.

    Returns
    -------
    ndarray
        (count, n) plant states.
    """
    xs = sample_points(fm, bounds, count, rng)
    box = {**fm.system.region.bounds, **bounds}
    names = list(box)
    for k in range(count // 10):
        name = names[k % len(names)]
        xs[k, fm.system.state_index(name)] = box[name][(k // len(names)) % 2]
    return xs


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def _check_times(schedule, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Times of the observer check: spread over and around a start-up window, else 0."""
    if schedule.startup is None:
        return np.zeros(samples)
    t0, t1 = schedule.startup
    return rng.uniform(0.0, t1 + (t1 - t0), samples)


def check_kernels(
    c: CController, k: Kernels, design: Design, samples: int = 2000, seed: int = 0
) -> dict[str, float]:
    """Largest relative error ``‖C − Python‖∞ / ‖Python‖∞`` of each kernel over the samples.

    The references: :meth:`toolbox.fuzzy.fuzzy_model.FuzzyModel.membership`,
    :meth:`toolbox.augmented.gains.GainSchedule.control`, ``x̂ + Δt·``
    :func:`toolbox.augmented.observer.observer_function` (evaluated by CasADi) and
    ``x̄_r + Δt·`` :meth:`toolbox.augmented.reference.ReferenceModel.derivative`.
    A kernel that returns an error code counts as an infinite error.

    Parameters
    ----------
    c : CController
        The compiled deployment.
    k : Kernels
        Its kernels, as CasADi functions.
    design : Design
        The design they were generated from.
    samples : int, optional
        How many points are compared.
    seed : int, optional
        Seed of the points (:class:`numpy.random.SeedSequence`).

    Returns
    -------
    dict[str, float]
        ``{kernel name: largest relative error}``.
    """
    fm, params = design.fuzzy, design.parameters
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    n, N = k.sizes["nx"], k.sizes["n_aug"]
    xs = check_points(fm, design.scheduling_box, samples, rng)
    Xh = np.hstack([xs, 0.2 * rng.standard_normal((samples, N - n))])
    Xr = Xh + rng.standard_normal(Xh.shape)
    U = rng.standard_normal((samples, k.sizes["nu"]))
    Y = xs[:, : k.sizes["ny"]] + rng.standard_normal((samples, k.sizes["ny"]))
    R = 10 * rng.standard_normal((samples, k.sizes["nr"]))
    T = _check_times(k.schedule, samples, rng)
    refs = {
        "membership": fm.membership(xs),
        "control": k.schedule.control(Xh, Xr, R),
        "observer_step": Xh
        + k.dt
        * np.asarray(
            observer_function(fm, params.leaky_faults, k.schedule)(Xh.T, U.T, Y.T, T[None, :])
        ).T,
        "reference_step": Xr + k.dt * k.reference.derivative(Xr, R),
    }
    worst = dict.fromkeys(refs, 0.0)
    for j in range(samples):
        for key, (status, got) in (
            ("membership", c.membership(xs[j])),
            ("control", c.control(Xh[j], Xr[j], R[j])),
            ("observer_step", c.observer_step(Xh[j], U[j], Y[j], T[j])),
            ("reference_step", c.reference_step(Xr[j], R[j])),
        ):
            err = _rel(got, refs[key][j]) if status == 0 else float("inf")
            worst[key] = max(worst[key], err)
    if k.physical is not None:
        worst["step_physical"] = _check_physical(c, k, design, Xh, Xr, Y, R, rng)
    return worst


def _check_physical(c: CController, k: Kernels, design: Design, Xh, Xr, Y, R, rng) -> float:
    """``step_physical`` against the Python loop fed ``y − y*`` and ``r + B_r⁻¹A_r x*``.

    The Python side: ``u = u* + control(x̂, x̄_r, δr)``, ``x̂ + Δt·f_obs(x̂, u − u*, y − y*, t)``,
    ``x̄_r + Δt·derivative(x̄_r, δr)``, with t = steps·Δt as the C state counts it.
    """
    off = k.physical
    start = k.schedule.startup
    t_max = (
        0.0 if start is None else 2.0 * start[1] - start[0]
    )  # as _check_times: over and around it
    if np.any(off["x_rate"]):  # a trim: the offsets move, so check them away from t = 0
        t_max = max(t_max, 10.0)
    steps = rng.integers(0, int(t_max / k.dt) + 1, len(Y))
    T = steps * k.dt
    y_star = off["y"] + T[:, None] * off["y_rate"]
    r_star = off["r"] + T[:, None] * off["r_rate"]
    y_phys, r_phys = Y + y_star, R - r_star
    dy, dr = y_phys - y_star, r_phys + r_star
    du = k.schedule.control(Xh, Xr, dr)
    f_obs = observer_function(design.fuzzy, design.parameters.leaky_faults, k.schedule)
    want_xh = Xh + k.dt * np.asarray(f_obs(Xh.T, du.T, dy.T, T[None, :])).T
    want_xr = Xr + k.dt * k.reference.derivative(Xr, dr)
    worst = 0.0
    for j in range(len(Y)):
        _st, state = c.new_state(np.zeros(k.sizes["nx"]), np.zeros(k.sizes["nx"]))
        state.xhat[:], state.xr[:], state.steps = Xh[j].tolist(), Xr[j].tolist(), int(steps[j])
        status, u = c.step_physical(state, y_phys[j], r_phys[j])
        if status < 0:  # > 0: a warning (a point outside the covered box), the step was taken
            return float("inf")
        got = (u, np.array(state.xhat), np.array(state.xr))
        for a, b in zip(got, (off["u"] + du[j], want_xh[j], want_xr[j]), strict=True):
            worst = max(worst, _rel(a, b))
    return worst
