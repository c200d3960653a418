"""Euler–Maruyama simulation of the jump diffusion (1) with exact Poisson increments.

``dx = F(t, x)dt + h(t, x)dw + o(t, x)dp`` with a one-dimensional Wiener
process w and a Poisson counter p of intensity λ, as in the paper. One step:

    x_{k+1} = x_k + F(t_k, x_k)Δt + h(t_k, x_k)ΔW_k + o(t_k, x_k)ΔN_k,
    ΔW_k ~ N(0, Δt),  ΔN_k ~ Poisson(λΔt)  (exact, not Bernoulli).

Paths are simulated together (the vector fields take ``(P, n)`` arrays), but
every path draws from its own generators: ``SeedSequence(seed).spawn(paths)``
gives one child per path, and each path's child spawns one generator per noise
source (Wiener, Poisson, then any extra sources in the order given). Increments
are drawn in fixed blocks of steps, so a path's numbers do not depend on how
many paths share its batch: the same seed gives bitwise the same paths for any
``batch_size``.

A path whose state becomes non-finite, or leaves a given box, is stopped
there (its later samples are NaN) and reported as an :class:`Event` with the
path, time and state, instead of carrying garbage forward.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from toolbox.errors import ToolboxError

__all__ = ["Event", "SimulationResult", "path_generators", "simulate_sde"]

_BLOCK = 256  # steps drawn at once per path and source; fixed, for reproducibility


@dataclass(frozen=True)
class Event:
    """A path stopped by a non-finite state or by leaving the box."""

    path: int
    time: float
    kind: str  # "non-finite" or "left region"
    state: tuple[float, ...]
    detail: str = ""

    def describe(self) -> str:
        """One line for logs.

        Returns
        -------
        str
        """
        return f"path {self.path} at t = {self.time:.4g}: {self.kind} {self.detail}".rstrip()


@dataclass
class SimulationResult:
    """Recorded paths.

    Attributes
    ----------
    t : ndarray (T,)
    x : ndarray (P, T, n)
        States at the recorded times; NaN after a path was stopped.
    events : list of Event
    signals : ndarray (P, T, k) or None
        Values of the ``signals`` callback at the recorded times (e.g. the
        control input, which depends on the noise draw of the step).
    """

    t: np.ndarray
    x: np.ndarray
    events: list[Event] = field(default_factory=list)
    signals: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        """Paths that ran to the end."""
        bad = {e.path for e in self.events}
        return np.array([p not in bad for p in range(self.x.shape[0])])


def path_generators(seed, n_paths: int, n_sources: int, paths: range | None = None):
    """``gens[p][s]``: generator of noise source s on path p (see the module docstring).

    ``seed`` is an int or a SeedSequence (its first ``n_paths`` children are the
    paths, whatever it spawned before: it is copied, never advanced), or a sequence
    of ``n_paths`` SeedSequences used as the paths' own:
    so a campaign can hand runs j..k of ``SeedSequence(s).spawn(runs)`` to a
    worker and get the same numbers as in one process. ``paths`` gives only
    those paths' generators (the same as theirs in the full list).

    Parameters
    ----------
    seed : int, SeedSequence or sequence of SeedSequence
        The root seed, or the paths' own.
    n_paths : int
        Paths.
    n_sources : int
        Noise sources per path.
    paths : range, optional
        The paths wanted (all by default).

    Returns
    -------
    list
        ``gens[p][s]``, :class:`numpy.random.Generator` each.
    """
    paths = range(n_paths) if paths is None else paths
    if isinstance(seed, list | tuple):
        if len(seed) != n_paths or not all(isinstance(c, np.random.SeedSequence) for c in seed):
            raise ToolboxError(
                f"simulate_sde: a seed sequence needs {n_paths} SeedSequences, one per path"
            )
        children = [_fresh(seed[p]) for p in paths]
    else:
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        children = [_child(seq, p) for p in paths]
    return [
        [np.random.Generator(np.random.PCG64(ss)) for ss in child.spawn(n_sources)]
        for child in children
    ]


def _child(seq: np.random.SeedSequence, k: int) -> np.random.SeedSequence:
    """Child k of ``seq``, as the k-th of ``_fresh(seq).spawn(k + 1)``."""
    return np.random.SeedSequence(
        seq.entropy, spawn_key=(*seq.spawn_key, k), pool_size=seq.pool_size
    )


def _fresh(seq: np.random.SeedSequence) -> np.random.SeedSequence:
    """A copy that has spawned nothing: spawn() counts children, so reusing ``seq`` would differ."""
    return np.random.SeedSequence(seq.entropy, spawn_key=seq.spawn_key, pool_size=seq.pool_size)


class _Noise:
    """Per-path block drawer for one source (normal or Poisson)."""

    def __init__(self, gens: list[np.random.Generator], kind: str, dim: int, scale: float):
        self.gens, self.kind, self.dim, self.scale = gens, kind, dim, scale
        self.buf: np.ndarray | None = None
        self.pos = _BLOCK

    def next(self) -> np.ndarray:
        if self.pos == _BLOCK:
            if self.kind == "normal":
                draws = [g.standard_normal((_BLOCK, self.dim)) for g in self.gens]
            else:
                draws = [g.poisson(self.scale, (_BLOCK, self.dim)).astype(float) for g in self.gens]
            self.buf = np.stack(draws, axis=1)  # (BLOCK, P, dim)
            self.pos = 0
        out = self.buf[self.pos]
        self.pos += 1
        return out if self.kind != "normal" else self.scale * out


def simulate_sde(
    drift: Callable,
    diffusion: Callable | None,
    jump: Callable | None,
    x0: np.ndarray,
    dt: float,
    n_steps: int,
    jump_intensity: float = 0.0,
    n_paths: int = 1,
    seed: int | np.random.SeedSequence = 0,
    batch_size: int | None = None,
    extra_sources: Mapping[str, int] | None = None,
    box: tuple[np.ndarray, np.ndarray] | None = None,
    record_every: int = 1,
    progress: Callable[[int, int], None] | None = None,
    signals: Callable | None = None,
) -> SimulationResult:
    """Simulate ``n_paths`` paths of ``dx = F dt + h dw + o dp`` (Euler–Maruyama, exact Poisson).

    Parameters
    ----------
    drift : callable
        ``drift(t, X, xi)`` → (P, n); ``xi`` maps each extra source to its
        standard normal draws of this step, shape (P, dim).
    diffusion, jump : callable or None
        ``h(t, X)`` and ``o(t, X)`` → (P, n).
    x0 : ndarray (n,) or (n_paths, n)
    dt : float
    n_steps : int
    jump_intensity : float
        λ of the Poisson counter.
    n_paths : int
    seed : int, SeedSequence or list of SeedSequence
        See :func:`path_generators`.
    batch_size : int, optional
        Paths simulated together (default all); the result does not depend on it.
    extra_sources : mapping, optional
        Names and dimensions of extra standard normal sources (e.g. additive
        process and measurement noise of a scenario).
    box : (lower, upper), optional
        Stop and report a path whose state leaves this box (NaN bounds are open).
    record_every : int
        Keep every k-th step.
    progress : callable, optional
        ``progress(done_steps, total_steps)`` for a progress bar.
    signals : callable, optional
        ``signals(t, X, xi)`` → (P, k), evaluated at every recorded time with
        the draws of the step that starts there (the last one with the draws
        of the step after the horizon).

    Returns
    -------
    SimulationResult
        The paths' states, the events that stopped any of them.

    Raises
    ------
    ToolboxError
        On bad step size, counts or shapes.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ToolboxError(f"simulate_sde: dt must be positive and finite, got {dt}")
    if n_steps < 1 or n_paths < 1 or record_every < 1:
        raise ToolboxError("simulate_sde: n_steps, n_paths and record_every must be ≥ 1")
    if jump_intensity < 0 or not math.isfinite(jump_intensity):
        raise ToolboxError(f"simulate_sde: jump intensity must be ≥ 0, got {jump_intensity}")
    if jump is not None and jump_intensity == 0:
        raise ToolboxError(
            "simulate_sde: a jump term is given but jump_intensity is 0, so no jump would ever "
            "happen; give the Poisson intensity λ, or jump=None"
        )
    x0 = np.asarray(x0, dtype=float)
    X0 = np.tile(x0, (n_paths, 1)) if x0.ndim == 1 else x0
    if X0.shape[0] != n_paths:
        raise ToolboxError(f"simulate_sde: x0 has {X0.shape[0]} rows for {n_paths} paths")
    extra = dict(extra_sources or {})
    gens = path_generators(seed, n_paths, 2 + len(extra))
    batch = batch_size or n_paths
    n_rec = n_steps // record_every + 1
    t_rec = np.arange(n_rec) * dt * record_every
    out = np.full((n_paths, n_rec, X0.shape[1]), np.nan)
    events: list[Event] = []
    sig: dict = {"fn": signals, "out": None}
    for start in range(0, n_paths, batch):
        idx = np.arange(start, min(start + batch, n_paths))
        _run_batch(
            drift, diffusion, jump, X0[idx], dt, n_steps, jump_intensity,
            [gens[p] for p in idx], extra, box, record_every, out, idx, events, progress, sig,
        )  # fmt: skip
    events.sort(key=lambda e: (e.path, e.time))
    return SimulationResult(t_rec, out, events, sig["out"])


def _record_signals(sig: dict, t: float, X, xi, idx, j: int, n_paths: int, n_rec: int) -> None:
    if sig["fn"] is None:
        return
    with np.errstate(all="ignore"):
        vals = np.asarray(sig["fn"](t, X, xi), dtype=float)
    if sig["out"] is None:
        sig["out"] = np.full((n_paths, n_rec, vals.shape[1]), np.nan)
    sig["out"][idx, j] = vals


def _shaped(name: str, value, shape: tuple[int, int], k: int) -> np.ndarray:
    """A callback's value, its shape checked on the first step: (P, n), never broadcast."""
    if k == 0 and np.shape(value) != shape:
        raise ToolboxError(
            f"simulate_sde: {name}(t, X) returned shape {np.shape(value)} for X of shape "
            f"{shape}; it must return one row per path and one column per state, (P, n)"
        )
    return value


def _run_batch(drift, diffusion, jump, X, dt, n_steps, lam, gens, extra, box, every, out, idx,
               events, progress, sig):  # fmt: skip
    P = X.shape[0]
    wiener = _Noise([g[0] for g in gens], "normal", 1, math.sqrt(dt))
    poisson = _Noise([g[1] for g in gens], "poisson", 1, lam * dt)
    sources = {
        name: _Noise([g[2 + k] for g in gens], "normal", dim, 1.0)
        for k, (name, dim) in enumerate(extra.items())
    }
    alive = np.ones(P, dtype=bool)
    X = X.copy()
    out[idx, 0] = X
    for k in range(n_steps):
        t = k * dt
        dW, dN = wiener.next(), poisson.next()  # drawn for every path: streams stay aligned
        xi = {name: s.next() for name, s in sources.items()}
        if k % every == 0:
            _record_signals(sig, t, X, xi, idx, k // every, out.shape[0], out.shape[1])
        with np.errstate(all="ignore"):  # stopped paths are NaN; blow-ups are reported below
            step = _shaped("drift", drift(t, X, xi), X.shape, k) * dt
            if diffusion is not None:
                step = step + _shaped("diffusion", diffusion(t, X), X.shape, k) * dW
            if jump is not None and lam > 0:
                step = step + _shaped("jump", jump(t, X), X.shape, k) * dN
            Xn = X + step
        bad_finite = alive & ~np.all(np.isfinite(Xn), axis=1)
        bad_box = np.zeros(P, dtype=bool)
        if box is not None:
            lo, hi = box
            with np.errstate(invalid="ignore"):
                outside = (Xn < lo) | (Xn > hi)
            bad_box = alive & ~bad_finite & np.any(outside, axis=1)
        for p in np.flatnonzero(bad_finite | bad_box):
            kind = "non-finite" if bad_finite[p] else "left region"
            detail = ""
            if kind == "left region":
                j = int(np.flatnonzero(outside[p])[0])
                detail = f"(state {j} = {Xn[p, j]:.4g})"
            events.append(Event(int(idx[p]), t + dt, kind, tuple(float(v) for v in Xn[p]), detail))
        alive &= ~(bad_finite | bad_box)
        X = np.where(alive[:, None], Xn, np.nan)
        if (k + 1) % every == 0:
            out[idx, (k + 1) // every] = X
        if progress is not None and (k + 1) % 100 == 0:
            progress(k + 1, n_steps)
    if n_steps % every == 0:
        xi = {name: s.next() for name, s in sources.items()}
        _record_signals(sig, n_steps * dt, X, xi, idx, n_steps // every, out.shape[0], out.shape[1])
