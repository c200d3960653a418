"""Jump-diffusion simulator: exact Euler–Maruyama moments, seeding, event reporting."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.errors import ToolboxError
from toolbox.simulation.sde import simulate_sde

A, B, C, LAM = -0.8, 0.3, 0.25, 2.0


def _linear(n_paths, seed=1, batch_size=None, dt=0.01, n_steps=100, box=None):
    return simulate_sde(
        drift=lambda t, X, xi: A * X,
        diffusion=lambda t, X: B * X,
        jump=lambda t, X: C * X,
        x0=np.array([1.0]),
        dt=dt,
        n_steps=n_steps,
        jump_intensity=LAM,
        n_paths=n_paths,
        seed=seed,
        batch_size=batch_size,
        box=box,
    )


@pytest.mark.parametrize("dt", [0.01, 0.1])
def test_moments_match_the_exact_euler_maruyama_recursion(dt):
    """dx = ax dt + bx dw + cx dp: each step multiplies x by (1 + aΔt + bΔW + cΔN), so
    E x_K = (1 + aΔt + cλΔt)^K and E x_K² = m₂^K with
    m₂ = (1 + aΔt)² + b²Δt + 2(1 + aΔt)cλΔt + c²(λΔt + (λΔt)²), at any Δt."""
    K = round(1.0 / dt)
    res = _linear(20_000, dt=dt, n_steps=K)
    xK = res.x[:, -1, 0]
    m1 = (1 + A * dt + C * LAM * dt) ** K
    m2 = ((1 + A * dt) ** 2 + B**2 * dt + 2 * (1 + A * dt) * C * LAM * dt
          + C**2 * (LAM * dt + (LAM * dt) ** 2)) ** K  # fmt: skip
    n = xK.size
    se1 = xK.std(ddof=1) / np.sqrt(n)
    se2 = (xK**2).std(ddof=1) / np.sqrt(n)
    assert abs(xK.mean() - m1) < 4 * se1
    assert abs((xK**2).mean() - m2) < 4 * se2


def test_same_seed_same_paths_whatever_the_batch_size():
    whole = _linear(12, seed=7)
    split = _linear(12, seed=7, batch_size=5)
    single = _linear(12, seed=7, batch_size=1)
    assert np.array_equal(whole.x, split.x) and np.array_equal(whole.x, single.x)
    assert not np.array_equal(whole.x, _linear(12, seed=8).x)


def test_first_paths_do_not_depend_on_how_many_paths_run():
    assert np.array_equal(_linear(3, seed=4).x, _linear(10, seed=4).x[:3])


def test_blow_up_is_reported_not_propagated():
    res = simulate_sde(
        drift=lambda t, X, xi: X**2, diffusion=None, jump=None,
        x0=np.array([[0.5], [2.0], [-1.0]]), dt=0.05, n_steps=400, n_paths=3,
    )  # fmt: skip
    bad = {e.path: e for e in res.events}
    assert set(bad) == {0, 1}  # x' = x² from x0 > 0 blows up at t = 1/x0; x0 < 0 decays
    assert all(e.kind == "non-finite" for e in bad.values())
    assert bad[1].time < bad[0].time
    assert res.ok.tolist() == [False, False, True]
    assert np.all(np.isfinite(res.x[2]))


def test_leaving_the_box_is_reported_with_the_state():
    res = _linear(50, box=(np.array([0.0]), np.array([1.2])), n_steps=300)
    assert res.events, "some paths jump above 1.2"
    e = res.events[0]
    assert e.kind == "left region" and e.state[0] > 1.2 and "state 0" in e.describe()
    assert np.isnan(res.x[e.path, -1, 0])


def test_extra_sources_are_seeded_per_path():
    def drift(t, X, xi):
        return xi["v"]

    kw = dict(diffusion=None, jump=None, x0=np.zeros(2), dt=0.1, n_steps=20, n_paths=6, seed=3,
              extra_sources={"v": 2})  # fmt: skip
    a = simulate_sde(drift, batch_size=6, **kw)
    b = simulate_sde(drift, batch_size=4, **kw)
    assert np.array_equal(a.x, b.x)
    assert np.std(a.x[:, -1]) > 0


def test_bad_arguments_are_rejected():
    with pytest.raises(ToolboxError, match="dt"):
        _linear(2, dt=-1.0)
    with pytest.raises(ToolboxError, match="rows"):
        simulate_sde(lambda t, X, xi: X, None, None, np.zeros((3, 1)), 0.1, 10, n_paths=2)


def test_a_seed_sequence_object_gives_the_same_paths_every_time_and_is_not_advanced():
    """A SeedSequence names its first n children: passing it twice gives the same paths and
    leaves it as it was (spawning from the caller's object drew new children each time)."""
    ss = np.random.SeedSequence(42)
    a, b = _linear(3, seed=ss), _linear(3, seed=ss)
    assert np.array_equal(a.x, b.x, equal_nan=True)
    assert ss.n_children_spawned == 0
    assert np.array_equal(a.x, _linear(3, seed=42).x, equal_nan=True)


def test_a_jump_term_without_an_intensity_is_an_error():
    with pytest.raises(ToolboxError, match="jump_intensity is 0"):
        simulate_sde(lambda t, X, xi: -X, None, lambda t, X: 0.1 * X, np.ones(2), 0.1, 5)


@pytest.mark.parametrize("bad", [lambda X: X[:, 0], lambda X: X[:, :1]])
def test_a_callback_of_the_wrong_shape_is_named_not_broadcast(bad):
    """(P,) and (P, 1) for a 2-state system: both refused on the first step, naming the
    callback (a (P, 1) drift used to be broadcast silently to every state)."""
    with pytest.raises(ToolboxError, match=r"drift\(t, X\) returned shape"):
        simulate_sde(lambda t, X, xi: bad(X), None, None, np.ones(2), 0.1, 5, n_paths=3)
    with pytest.raises(ToolboxError, match=r"diffusion\(t, X\) returned shape"):
        simulate_sde(lambda t, X, xi: -X, lambda t, X: bad(X), None, np.ones(2), 0.1, 5, n_paths=3)
