"""The Monte Carlo time loop in C against the numpy route: the same numbers, bit for bit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from tests_paths import ROOT

from toolbox.errors import ToolboxError
from toolbox.simulation.baseline import design_baseline
from toolbox.simulation.campaign import closed_loops, run_campaign, time_loop_route
from toolbox.simulation.sde import simulate_sde
from toolbox.simulation.time_loop import TimeLoopRun, split_shared
from toolbox.toolchain import find_gcc

try:
    find_gcc()
except ToolboxError:  # pragma: no cover - gcc is part of the test setup
    pytest.skip("gcc is not available", allow_module_level=True)


@pytest.fixture(scope="module")
def agv_case():
    from toolbox.app.workflow import scenario_for
    from toolbox.models import agv
    from toolbox.synthesis.record import Design

    doc = Design.load(ROOT / "examples" / "agv" / "design.json", agv())
    sc = scenario_for(doc, 1.0)
    base = design_baseline(doc.fuzzy, doc.parameters, log=lambda *_: None)
    fast, baseline, N = closed_loops(doc, sc, base, True, compiled=True)
    plain, _, _ = closed_loops(doc, sc, None, True, compiled=False)
    n = doc.system.n_states
    z0 = np.concatenate([sc.x0, sc.xhat0, np.zeros(N - n), sc.desired(0.0)[0], np.zeros(N - n)])
    zb = np.concatenate([sc.x0, sc.desired(0.0)[0]])
    return doc, sc, fast, plain, baseline, z0, zb


def _numpy(
    loop, z0, sc, steps, every, seed=5, paths=5, noisy=True, box=None, control=None, lam=None
):
    lam = (loop.plant.system.jump_intensity if noisy else 0.0) if lam is None else lam
    return simulate_sde(
        loop.drift, loop.diffusion if noisy else None, loop.jump if noisy else None, z0, sc.dt,
        steps, lam, n_paths=paths, seed=seed, extra_sources=loop.sources, box=box,
        record_every=every, signals=control,
    )  # fmt: skip


def _c(loop, z0, sc, steps, every, seed=5, paths=5, noisy=True, box=None, lam=None, **kw):
    lam = (loop.plant.system.jump_intensity if noisy else 0.0) if lam is None else lam
    run = TimeLoopRun(z0, sc.dt, steps, lam, noisy, noisy, box, every, loop.shared)
    return loop.time_loop().simulate(run, seed, paths, **kw)


def _proposed_u(loop):
    return lambda t, Z, xi: loop.control(*loop.split(Z)[1:], t)


@pytest.mark.parametrize("steps, every", [(600, 4), (601, 3)])
def test_c_time_loop_equals_the_numpy_route_bit_for_bit(agv_case, steps, every):
    """States and recorded inputs, all noise on, across chunk boundaries (250 steps)."""
    _doc, sc, fast, _plain, _b, z0, _zb = agv_case
    ref = _numpy(fast, z0, sc, steps, every, control=_proposed_u(fast))
    got = _c(fast, z0, sc, steps, every)
    assert np.all(np.isfinite(ref.x)) and not ref.events
    assert np.array_equal(got.x, ref.x)
    assert np.array_equal(got.signals, ref.signals, equal_nan=True)
    assert np.array_equal(got.t, ref.t)
    assert not np.array_equal(got.x[0], got.x[1])  # the paths draw their own noise


def test_c_time_loop_equals_the_casadi_route_to_round_off(agv_case):
    """Against the vector fields evaluated by CasADi from Python (no compiled code at all)."""
    _doc, sc, fast, plain, _b, z0, _zb = agv_case
    ref = _numpy(plain, z0, sc, 300, 5, paths=3)
    got = _c(fast, z0, sc, 300, 5, paths=3)
    scale = np.abs(ref.x).max(axis=(0, 1))
    assert np.max(np.abs(got.x - ref.x) / np.maximum(scale, 1e-300)) < 1e-12


def test_baseline_loop_in_c_equals_its_numpy_route(agv_case):
    _doc, sc, _fast, _plain, base, _z0, zb = agv_case
    n = base.n
    control = lambda t, Z, xi: base.control(t, Z[:, :n], Z[:, n:], xi["n"])  # noqa: E731
    ref = _numpy(base, zb, sc, 400, 4, control=control)
    got = _c(base, zb, sc, 400, 4)
    assert np.array_equal(got.x, ref.x)
    assert np.array_equal(got.signals, ref.signals)


def test_noise_free_run_in_c_equals_the_numpy_route(agv_case):
    _doc, sc, fast, _plain, _b, z0, _zb = agv_case
    ref = _numpy(fast, z0, sc, 300, 4, noisy=False, paths=1, control=_proposed_u(fast))
    got = _c(fast, z0, sc, 300, 4, noisy=False, paths=1)
    assert np.array_equal(got.x, ref.x) and np.array_equal(got.signals, ref.signals)


def test_c_result_does_not_depend_on_threads_and_reports_progress(agv_case):
    _doc, sc, fast, _plain, _b, z0, _zb = agv_case
    seen: list[tuple[int, int]] = []
    one = _c(fast, z0, sc, 600, 4, paths=7, workers=1)
    two = _c(fast, z0, sc, 600, 4, paths=7, workers=2, progress=lambda d, t: seen.append((d, t)))
    assert np.array_equal(one.x, two.x) and np.array_equal(one.signals, two.signals)
    done = [d for d, _ in seen]
    assert done == sorted(done) and done[-1] == 600 and all(t == 600 for _, t in seen)


def test_paths_that_leave_the_box_stop_with_the_numpy_routes_events(agv_case):
    _doc, sc, fast, _plain, _b, z0, _zb = agv_case
    lo, hi = np.full(z0.size, -np.inf), np.full(z0.size, np.inf)
    ref0 = _numpy(fast, z0, sc, 400, 4)
    hi[0] = np.median(ref0.x[:, -1, 0])  # about half the paths end beyond this X
    ref = _numpy(fast, z0, sc, 400, 4, box=(lo, hi), control=_proposed_u(fast))
    got = _c(fast, z0, sc, 400, 4, box=(lo, hi))
    assert ref.events and len(ref.events) < 5
    assert got.events == ref.events
    assert np.array_equal(got.x, ref.x, equal_nan=True)


def test_split_shared_gives_the_fields_bit_for_bit(agv_case):
    """The per-path step with the hoisted time-only values reproduces the fields exactly."""
    _doc, _sc, fast, _plain, _b, _z0, _zb = agv_case
    fields = fast.fields_function()
    step, shared = split_shared(fields)
    assert shared.size1_out(0) > 0  # the start-up gain blend depends on t alone
    assert step.n_instructions() < fields.n_instructions()
    rng = np.random.default_rng(1)
    for _ in range(5):
        z, r, fa, fs, v, n, t = (rng.standard_normal(fields.size1_in(i)) for i in range(7))
        t = np.abs(t) * 3.0  # inside the start-up blend window
        base = np.concatenate([r, fa, fs, t])
        sh = np.concatenate([base, np.asarray(shared(base)).ravel()])
        want = [np.asarray(o) for o in fields(z, r, fa, fs, v, n, t)]
        have = [np.asarray(o) for o in step(z, v, n, sh)]
        assert all(np.array_equal(a, b) for a, b in zip(want, have, strict=True))


def test_blended_rule_matrices_equal_the_sum_over_rules(agv_case):
    """FuzzyModel.blend_sx (entries blended over the groups they depend on) against Σ h_i M_i."""
    doc, _sc, fast, _plain, _b, _z0, _zb = agv_case
    from toolbox.augmented.vertices import augmented_sx

    fm = doc.fuzzy
    x = ca.SX.sym("x", fm.system.n_states)
    mats = [augmented_sx(fm, fast.faults, i, x)[0] for i in range(fm.n_rules)]
    plain = sum(
        (fm.membership_sx(x)[i] * mats[i] for i in range(fm.n_rules)), ca.SX.zeros(*mats[0].shape)
    )
    f = ca.Function("f", [x], [fm.blend_sx(x, mats), plain])
    lo = np.array([fm.system.region.bounds.get(s, (-1.0, 1.0))[0] for s in fm.system.state_names])
    hi = np.array([fm.system.region.bounds.get(s, (-1.0, 1.0))[1] for s in fm.system.state_names])
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b = (np.asarray(m) for m in f(rng.uniform(lo, hi)))
        assert np.max(np.abs(a - b)) <= 1e-13 * max(1.0, np.abs(b).max())
    assert f.n_instructions() > 0 and ca.Function("g", [x], [fm.blend_sx(x, mats)]).n_instructions() < \
        ca.Function("h", [x], [plain]).n_instructions()  # fmt: skip


@pytest.mark.parametrize("lam_dt", [0.3, 4.0, 15.0])
def test_poisson_draws_equal_numpys_for_every_jump_rate(agv_case, lam_dt):
    """Many jumps per step: the C sampler (exp(−λΔt) once, below 10) and numpy's agree."""
    _doc, sc, fast, _plain, _b, z0, _zb = agv_case
    lam = lam_dt / sc.dt
    a = _c(fast, z0, sc, 40, 1, lam=lam)
    b = _numpy(fast, z0, sc, 40, 1, lam=lam)
    assert np.array_equal(a.x, b.x, equal_nan=True)
    assert [e.describe() for e in a.events] == [e.describe() for e in b.events]


def test_campaign_routes_give_the_same_runs(agv_case):
    doc, sc, _fast, _plain, _b, _z0, _zb = agv_case
    a = run_campaign(doc, sc, runs=2, seed=3, route="c", record_every=10)
    b = run_campaign(doc, sc, runs=2, seed=3, route="numpy", record_every=10)
    for la, lb in ((a.proposed, b.proposed), (a.proposed_clean, b.proposed_clean)):
        assert np.array_equal(la.x, lb.x) and np.array_equal(la.u, lb.u)
        assert np.array_equal(la.xhat, lb.xhat)


def test_bad_route_and_bad_shared_inputs_are_clear_errors(agv_case):
    doc, sc, fast, plain, _b, z0, _zb = agv_case
    with pytest.raises(ToolboxError, match="route must be one of auto, c, numpy"):
        run_campaign(doc, sc, runs=1, seed=0, route="fortran")
    assert time_loop_route("auto", plain) == "numpy" and time_loop_route("auto", fast) == "c"
    run = TimeLoopRun(z0, sc.dt, 10, 0.0, False, False, None, 1,
                      lambda t: (np.zeros(2), np.zeros(1), np.zeros(1)))  # fmt: skip
    with pytest.raises(ToolboxError, match=r"shared input r\(0\) has 2 entries"):
        fast.time_loop().simulate(run, 0, 1)


def test_bad_counts_are_clear_errors(agv_case):
    _doc, sc, fast, _plain, _b, z0, _zb = agv_case
    for steps, every, dt in ((0, 1, sc.dt), (10, 0, sc.dt), (10, 1, 0.0)):
        run = TimeLoopRun(z0, dt, steps, 0.0, False, False, None, every, fast.shared)
        with pytest.raises(ToolboxError, match="time loop: dt must be positive"):
            fast.time_loop().simulate(run, 0, 1)
