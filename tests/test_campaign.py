"""Monte Carlo campaigns: batch independence, common random numbers, recorded signals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import small_pendulum

from toolbox.errors import SchemaError, ToolboxError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.simulation.baseline import design_baseline
from toolbox.simulation.campaign import _noise_energy, run_campaign
from toolbox.simulation.scenario import Scenario
from toolbox.simulation.sde import simulate_sde
from toolbox.synthesis.design import design
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.record import Design


@pytest.fixture(scope="module")
def pendulum_case(tmp_path_factory):
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(
        Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise", verification_samples=10_000,
        observer_disk=(20.0, 20.0),
    )  # fmt: skip
    path = tmp_path_factory.mktemp("design") / "design.json"
    design(fm, params, log=lambda *_: None).save(path)
    doc = Design.load(path, fm)
    scenario = Scenario(
        name="pendulum-step",
        horizon=2.0,
        dt=2e-3,
        desired=lambda t: (np.array([0.2, 0.0]), np.zeros(2)),
        f_a=lambda t: np.array([0.1]),
        f_s=lambda t: np.array([0.05 * np.sin(t)]),
        v_std=np.array([0.0, 0.3]),
        n_std=np.array([0.3]),
        x0=np.array([0.3, 0.0]),
        xhat0=np.zeros(2),
    )
    base = design_baseline(fm, replace(params, gain_scheduling="pdc"), log=lambda *_: None)
    return fm, doc, scenario, base


def test_campaign_is_identical_whatever_the_batch(pendulum_case):
    _fm, doc, sc, base = pendulum_case
    a = run_campaign(doc, sc, runs=3, seed=11, baseline=base)
    b = run_campaign(doc, sc, runs=3, seed=11, baseline=base, batch_size=2)
    for la, lb in ((a.proposed, b.proposed), (a.baseline, b.baseline)):
        assert np.array_equal(la.x, lb.x, equal_nan=True)
        assert np.array_equal(la.u, lb.u, equal_nan=True)
    assert np.all(np.isfinite(a.proposed.x)) and np.all(np.isfinite(a.baseline.u))
    assert not np.array_equal(a.proposed.x[0], a.proposed.x[1])  # runs differ


def test_both_loops_see_the_noise_the_replay_reports(pendulum_case):
    """Common random numbers: both loops draw v and n from the same streams; the replay in
    :func:`_noise_energy` must give the energy of the draws the loops really used."""
    _fm, doc, sc, base = pendulum_case
    c = run_campaign(doc, sc, runs=2, seed=4, baseline=base, record_every=1)
    from toolbox.simulation.campaign import closed_loops

    proposed, baseline, _ = closed_loops(doc, sc, base, noisy=True)
    assert proposed.sources == baseline.sources
    draws = simulate_sde(
        lambda t, X, xi: np.zeros_like(X), None, None, np.zeros(1), sc.dt, sc.n_steps,
        n_paths=2, seed=4, extra_sources=proposed.sources, record_every=1,
        signals=lambda t, X, xi: np.hstack([xi["v"], xi["n"]]),
    )  # fmt: skip
    # only the components with noise are drawn: v₂ and n₁ here (v₁ is noise-free)
    assert proposed.sources == {"v": 1, "n": 1}
    v = draws.signals[:, :-1, :1] * sc.v_std[1]
    n = draws.signals[:, :-1, 1:] * sc.n_std
    assert np.allclose(c.v, np.sum(v**2, axis=(1, 2)) * sc.dt, rtol=1e-12)
    assert np.allclose(c.n, np.sum(n**2, axis=(1, 2)) * sc.dt, rtol=1e-12)
    ev, en = _noise_energy(sc, 2, 4, doc.system)
    assert np.array_equal(ev, c.v) and np.array_equal(en, c.n)


def test_recorded_control_is_the_controller_output(pendulum_case):
    _fm, doc, sc, _ = pendulum_case
    c = run_campaign(doc, sc, runs=1, seed=0, baseline=None)
    sched = doc.controller().schedule
    u = sched.control(c.proposed.xhat[0], np.concatenate(
        [c.proposed.xr[0], np.zeros((c.t.size, c.proposed.xhat.shape[-1] - 2))], axis=1))  # fmt: skip
    assert np.allclose(u, c.proposed.u[0], atol=1e-12)


def test_campaign_rejects_a_design_of_another_model(pendulum_case, agv_system):
    _fm, doc, sc, _ = pendulum_case
    with pytest.raises(SchemaError, match="model hash"):
        Design.from_dict(doc.to_dict(), agv_system)
    with pytest.raises(ToolboxError, match="runs must be"):
        run_campaign(doc, sc, runs=0, seed=0)


@pytest.fixture(scope="module")
def agv_short():
    from pathlib import Path

    from toolbox.models import agv
    from toolbox.models.agv_lane_change import double_lane_change

    doc = Design.load(Path(__file__).parents[1] / "examples" / "agv" / "design.json", agv())
    fm = doc.fuzzy
    base = design_baseline(fm, doc.parameters, log=lambda *_: None)
    return doc, fm, double_lane_change(horizon=0.6), base


def _same(a, b):
    for la, lb in ((a.proposed, b.proposed), (a.baseline, b.baseline)):
        for attr in ("x", "xr", "u", "xhat"):
            va, vb = getattr(la, attr), getattr(lb, attr)
            assert (va is None and vb is None) or np.array_equal(va, vb, equal_nan=True), attr
        assert la.events == lb.events


def test_process_pool_gives_the_in_process_result(agv_short):
    """Jobs of 2 runs on 2 worker processes, each rebuilding model, scenario and baseline from
    the design: bitwise the in-process campaign (per-run SeedSequence children)."""
    from concurrent.futures import ProcessPoolExecutor

    doc, _fm, sc, base = agv_short
    ref = run_campaign(doc, sc, runs=5, seed=21, baseline=base, record_every=20)
    with ProcessPoolExecutor(max_workers=2) as pool:
        got = run_campaign(doc, sc, runs=5, seed=21, baseline=base, record_every=20,
                           executor=pool, runs_per_job=2)  # fmt: skip
    _same(ref, got)


def test_dask_cluster_gives_the_in_process_result(agv_short):
    distributed = pytest.importorskip("distributed")
    doc, _fm, sc, base = agv_short
    ref = run_campaign(doc, sc, runs=3, seed=8, baseline=base, record_every=20)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,  # fmt: skip
        distributed.Client(cluster) as client,
    ):
        got = run_campaign(doc, sc, runs=3, seed=8, baseline=base, record_every=20,
                           executor=client.get_executor(), runs_per_job=1)  # fmt: skip
    _same(ref, got)


def test_a_scenario_without_factory_cannot_go_to_other_processes(pendulum_case):
    from concurrent.futures import ThreadPoolExecutor

    _fm, doc, sc, _ = pendulum_case
    with ThreadPoolExecutor(1) as pool, pytest.raises(ToolboxError, match="has no factory"):
        run_campaign(doc, sc, runs=2, seed=0, executor=pool)


def test_figures_and_metrics_survive_a_campaign_where_every_run_stopped(pendulum_case, tmp_path):
    from toolbox.simulation.figures import write_figures
    from toolbox.simulation.metrics import campaign_metrics

    _fm, doc, sc, base = pendulum_case
    c = run_campaign(doc, sc, runs=2, seed=1, baseline=base, record_every=10)
    stopped = replace(c.proposed, x=np.full_like(c.proposed.x, np.nan))
    c = replace(c, proposed=stopped)
    paths = write_figures(c, tmp_path)
    assert all(p.exists() for p in paths)
    m = campaign_metrics(c, window=(0.0, sc.horizon))
    assert m["proposed"]["rms_tracking_error"] == {"mean": None, "ci95": None, "runs": 0}
    assert m["baseline"]["rms_tracking_error"]["runs"] == 2


def test_agv_design_needs_its_startup_gains(agv_short):
    """The committed design's running Kalman gains alone read the initial estimation error as a
    sensor fault and the loop leaves its region within 0.1 s; with the start-up gains blended
    in (the design as committed) every run completes."""
    import copy

    doc, _fm, sc, _ = agv_short
    assert doc.startup == (2.0, 5.0)
    with_startup = run_campaign(doc, sc, runs=2, seed=3, record_every=20)
    assert not with_startup.proposed.events
    running_only = copy.copy(doc)
    running_only.L_start = running_only.startup = None
    running_only.__dict__.pop("_controller", None)  # the copy builds its own controller
    without = run_campaign(running_only, sc, runs=2, seed=3, record_every=20)
    assert {e.path for e in without.proposed.events} == {0, 1}
    assert all(e.kind == "left region" and e.time < 0.1 for e in without.proposed.events)


def test_agv_figures_show_errors_and_keep_the_proposed_loop_visible(agv_short):
    """Fig. 2-4 plot tracking errors (not two absolute traces on top of each other), with the
    proposed line above the baseline; Fig. 6 gives each loop its own panels."""
    from toolbox.simulation.figures import write_figures

    doc, _fm, sc, base = agv_short
    c = run_campaign(doc, sc, runs=1, seed=0, baseline=base, record_every=20)
    figs = {f.get_label(): f for f in write_figures(c)}
    fig2 = figs["fig2_X_Vx.png"]
    ax = fig2.axes[0]
    assert ax.get_ylabel().startswith("X − X_r")
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert lines["proposed"].get_zorder() > lines["baseline"].get_zorder()
    np.testing.assert_allclose(
        lines["proposed"].get_ydata(), c.proposed.x[0, :, 0] - c.proposed.xr[0, :, 0]
    )
    assert len(figs["fig6_control.png"].axes) == 4
    assert "est." in figs["fig8_estimation_Y_Vy.png"].axes[1].get_ylabel()
    import matplotlib.pyplot as plt

    plt.close("all")  # figures returned to the caller stay open


def test_a_baseline_that_cannot_be_designed_does_not_stop_the_proposed_loop(
    pendulum_case, monkeypatch, tmp_path
):
    """The baseline is a comparison: when its SOS design fails, the proposed loop still runs, the
    log says why, and metrics.json records it instead of the baseline's gains."""
    from toolbox.errors import InfeasibleDesignError
    from toolbox.simulation import monte_carlo

    def infeasible(*_a, **_k):
        raise InfeasibleDesignError("Step I is infeasible: no common P̄₂ and gains")

    monkeypatch.setattr(monte_carlo, "design_baseline", infeasible)
    lines = []
    _fm, doc, sc, _base = pendulum_case
    res = monte_carlo.simulate(doc, sc, runs=2, seed=1, log=lines.append)
    assert res.campaign.baseline is None and res.baseline is None
    assert any("the baseline (deterministic state feedback (32)) has no design" in line
               for line in lines), lines  # fmt: skip
    skipped = res.metrics()["baseline_design"]["skipped"]
    assert "Step I is infeasible" in skipped
    assert np.isfinite(res.metrics()["proposed"]["rms_tracking_error"]["mean"])
    res.save(tmp_path / "out")  # metrics.json with the reason passes its schema check
    from toolbox.app.report import design_report

    text = design_report(doc, res.metrics())
    assert "no baseline (the baseline (deterministic state feedback (32)) has no design" in text
    assert "baseline None" not in text
