"""Closed loop of the true plant, the fuzzy observer (10), the reference model (12) and (14)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_pendulum

from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.reference import extended_reference
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.simulation.loop import ObserverBasedLoop
from toolbox.simulation.sde import simulate_sde
from toolbox.synthesis.design import design
from toolbox.synthesis.parameters import DesignParameters


@pytest.fixture(scope="module")
def loop_parts():
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(
        Q_T=[2.0, 1.0],
        scheduling_bounds={},
        rho="minimise",
        scales=(3.0,),
        verification_samples=1000,
        observer_disk=(20.0, 20.0),
    )
    d = design(fm, params, log=lambda *_: None)
    params = d.parameters  # the leak as design() resolved it
    sched = GainSchedule("pdc", d.step1.K1, d.step2.K2, d.step2.L, fm)
    mats = params.matrices(2, 8, 1, 3, 3)
    ref = extended_reference(mats["A_r"], mats["B_r"], mats["A_v1"], mats["A_v2"])
    return fm, params, sched, ref


def _loop(parts, **kw):
    fm, params, sched, ref = parts
    zero = lambda t: np.zeros(1)  # noqa: E731
    args = dict(r=lambda t: np.zeros(2), f_a=zero, f_s=zero)
    args.update(kw)
    return ObserverBasedLoop(fm, params.leaky_faults, sched, ref, **args)


def _run(loop, n_paths=2, seed=0, batch_size=None, steps=20_000, dt=1e-3):
    z0 = np.zeros(2 + 8 + 8)
    z0[0] = 0.3  # initial angle; the observer starts at zero: initial estimation error 0.3
    return simulate_sde(
        loop.drift, loop.diffusion, loop.jump, z0, dt, steps, 0.1, n_paths=n_paths,
        seed=seed, batch_size=batch_size, extra_sources=loop.sources, record_every=100,
    )  # fmt: skip


def test_noise_free_loop_regulates_and_the_observer_converges(loop_parts):
    loop = _loop(loop_parts)
    res = _run(loop)
    assert not res.events
    X, Xh, _ = loop.split(res.x[:, -1])
    assert np.abs(X).max() < 1e-4  # from 0.3 rad to below 1e-4 in 20 s
    assert np.abs(Xh[:, :2] - X).max() < 1e-4


def test_noisy_loop_is_reproducible_whatever_the_batch(loop_parts):
    loop = _loop(loop_parts, v_std=np.sqrt(0.1) * np.array([0.0, 1.0]), n_std=np.sqrt(0.1))
    a = _run(loop, n_paths=3, seed=5, steps=3000)
    b = _run(loop, n_paths=3, seed=5, steps=3000, batch_size=2)
    assert np.array_equal(a.x, b.x)
    assert np.all(np.isfinite(a.x))


def test_compiled_vector_fields_equal_the_casadi_route(loop_parts):
    import shutil

    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    noise = dict(v_std=np.sqrt(0.1) * np.array([0.0, 1.0]), n_std=np.sqrt(0.1))
    fast, plain = (
        _loop(loop_parts, compiled=True, **noise),
        _loop(loop_parts, compiled=False, **noise),
    )
    assert fast.compiled and not plain.compiled
    rng = np.random.default_rng(3)
    Z = rng.standard_normal((7, 2 + 8 + 8))
    assert fast.sources == plain.sources == {"v": 1, "n": 1}  # v₁ is noise-free: not drawn
    xi = {"v": rng.standard_normal((7, 1)), "n": rng.standard_normal((7, 1))}
    for a, b in (
        (fast.drift(0.3, Z, xi), plain.drift(0.3, Z, xi)),
        (fast.diffusion(0.3, Z), plain.diffusion(0.3, Z)),
        (fast.jump(0.3, Z), plain.jump(0.3, Z)),
    ):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # and whole noisy runs agree to round-off
    a, b = _run(fast, n_paths=3, seed=5, steps=2000), _run(plain, n_paths=3, seed=5, steps=2000)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-9)
