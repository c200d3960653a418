"""metrics.json: the definitions, recomputed by hand on a short AGV campaign."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from toolbox.models.agv_lane_change import double_lane_change
from toolbox.simulation.campaign import run_campaign
from toolbox.simulation.metrics import campaign_metrics, lateral_offset
from toolbox.synthesis.record import Design

AGV_DESIGN = Path(__file__).parents[1] / "examples" / "agv" / "design.json"


def test_lateral_offset_is_the_cross_track_error():
    xr = np.zeros((1, 3, 6))
    xr[..., 2] = [0.0, np.pi / 2, np.pi / 4]
    x = xr.copy()
    x[0, 0, :2] = [5.0, 0.3]  # heading +X: along-track 5 m, cross-track 0.3 m
    x[0, 1, :2] = [-0.4, 7.0]  # heading +Y: cross-track is −X
    x[0, 2, :2] = [1.0, 1.0]  # along the 45° heading: no cross-track error
    assert np.allclose(lateral_offset(x, xr)[0], [0.3, 0.4, 0.0])


@pytest.fixture(scope="module")
def short_campaign(agv_system):
    doc = Design.load(AGV_DESIGN, agv_system)
    c = run_campaign(doc, double_lane_change(horizon=3.0), runs=4, seed=9, record_every=10)
    return doc, c, campaign_metrics(c, window=(1.0, 3.0))


def test_metrics_match_their_definitions(short_campaign):
    doc, c, m = short_campaign
    p = c.proposed
    mask = (c.t >= 1.0) & (c.t <= 3.0)
    fa = np.sqrt(np.mean((p.xhat[:, mask, 6] - c.f_a[mask, 0]) ** 2, axis=1))
    half = stats.t.ppf(0.975, 3) * fa.std(ddof=1) / 2.0
    assert m["proposed"]["fa_rmse"]["mean"] == pytest.approx(fa.mean(), rel=1e-12)
    assert m["proposed"]["fa_rmse"]["ci95"] == pytest.approx(half, rel=1e-12)
    fs = np.sqrt(np.mean((p.xhat[:, mask, 9] - c.f_s[mask, 0]) ** 2, axis=1))
    assert m["proposed"]["fs_rmse"]["mean"] == pytest.approx(fs.mean(), rel=1e-12)
    pos = np.sqrt(np.mean(np.sum((p.x[:, mask, :2] - p.xr[:, mask, :2]) ** 2, -1), axis=1))
    assert m["proposed"]["rms_position_error_m"]["mean"] == pytest.approx(pos.mean(), rel=1e-12)
    vx = np.sqrt(np.mean((p.xhat[:, mask, 3] - p.x[:, mask, 3]) ** 2, axis=1))
    assert m["proposed"]["state_estimation_rmse"]["Vx"]["mean"] == pytest.approx(vx.mean())
    assert m["baseline"] is None and m["runs"] == 4 and m["seed"] == 9
    assert m["attenuation"]["rho"] == doc.rho
    assert m["attenuation"]["empirical"] > 0 and "Δ" in m["attenuation"]["definition"]
    # the maximum over [0, t_f] is the initial 1 m offset; over the window it is the loop's own
    lat = np.abs(lateral_offset(p.x, p.xr))
    assert m["proposed"]["max_lateral_offset_m"]["mean"] == pytest.approx(1.0, abs=0.01)
    late = np.max(lat[:, mask], axis=1).mean()
    assert m["proposed"]["max_lateral_offset_window_m"]["mean"] == pytest.approx(late, rel=1e-12)
    assert late < 0.9


def test_noise_free_companion_has_no_noise(short_campaign):
    _, c, _ = short_campaign
    clean = c.proposed_clean
    assert clean.x.shape[0] == 1 and np.all(np.isfinite(clean.x))
    assert not np.allclose(c.proposed.x[0], clean.x[0])  # the noisy runs differ from it


def test_metrics_and_figures_are_one_set(short_campaign, tmp_path, monkeypatch, capsys):
    """save() lists every figure with its hash; a failure while writing a new set leaves the
    previous one intact, and no staging directory (metrics.json used to be written first,
    the figures in place)."""
    import hashlib
    import json

    from toolbox.app.cli import main
    from toolbox.simulation import monte_carlo
    from toolbox.simulation.monte_carlo import MonteCarloResult

    _, c, _ = short_campaign
    res = MonteCarloResult(c, None, (1.0, 3.0), 1.0)
    out = tmp_path / "out"
    written = res.save(out)
    listed = json.loads((out / "metrics.json").read_text())["figures"]
    assert sorted(listed) == sorted(p.name for p in written["figures"])
    for p in written["figures"]:
        assert hashlib.sha256(p.read_bytes()).hexdigest() == listed[p.name]
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def broken(campaign, folder):
        folder.mkdir(parents=True)
        (folder / "half.png").write_bytes(b"x")
        raise OSError("disk full")

    monkeypatch.setattr(monte_carlo, "write_figures", broken)
    with pytest.raises(OSError, match="disk full"):
        MonteCarloResult(c, None, (1.0, 3.0), 1.0).save(out)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not list(out.glob(".spfs-stage-*"))
    # a figure replaced behind metrics.json's back is refused by the report
    (out / "design.json").write_text(AGV_DESIGN.read_text())
    written["figures"][0].write_bytes(b"not the figure")
    assert main(["report", str(out / "design.json")]) == 2
    assert "not the figure metrics.json was written with" in capsys.readouterr().err


def test_commands_outside_a_declared_input_range_are_counted_with_their_first_time():
    import casadi as ca

    from toolbox.model.system import StochasticSystem
    from toolbox.simulation.campaign import LoopRun
    from toolbox.simulation.metrics import _input_exits

    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    plant = StochasticSystem(states=x, inputs=u, drift=-x + u, diffusion=0, jump=0, output=x,
                             jump_intensity=0.0, region={}, input_bounds={"u": (-1.0, 2.0)})  # fmt: skip
    t = np.arange(5) * 0.5
    cmd = np.zeros((3, 5, 1))
    cmd[1, 3, 0] = 2.5  # run 1 above at 1.5 s
    cmd[2, 2, 0] = -1.2  # run 2 below at 1.0 s
    cmd[2, 4, 0] = np.nan  # a stopped path is not an exit
    run = LoopRun(x=np.zeros((3, 5, 1)), xr=np.zeros((3, 5, 1)), u=cmd, xhat=None, events=[])
    assert _input_exits(run, t, plant) == {"u": {"range": [-1.0, 2.0], "runs": 2,
                                                 "first_time_s": 1.0}}  # fmt: skip
    plant_free = StochasticSystem(states=x, inputs=u, drift=-x + u, diffusion=0, jump=0,
                                  output=x, jump_intensity=0.0, region={})  # fmt: skip
    assert _input_exits(run, t, plant_free) == {}


def test_the_report_says_whether_a_command_left_its_declared_range():
    from toolbox.app.report import _input_exits_text

    inside = {"proposed": {"u": {"range": [-1, 2], "runs": 0, "first_time_s": None}},
              "baseline": None}  # fmt: skip
    assert _input_exits_text(inside) == " Every command stayed in its declared range."
    out = {"proposed": {"u": {"range": [-1, 2], "runs": 2, "first_time_s": 1.25}}}
    assert _input_exits_text(out) == (" Command outside its declared range: proposed u in 2 "
                                      "run(s) (first at 1.25 s).")  # fmt: skip
    assert _input_exits_text({"proposed": {}, "baseline": None}) == ""  # no range declared
    assert _input_exits_text(None) == ""


def test_the_report_gives_each_tracked_states_figures_not_an_empty_row():
    """metrics.json's per_state (a dict per tracked state) becomes rows, not 'n/a | n/a'."""
    from toolbox.app.report import _metrics_section

    def stat(v):
        return {"mean": v, "ci95": 0.1 * v, "runs": 4}

    def loop(k):
        return {
            "rms_tracking_error": stat(0.5 * k),
            "per_state": {"p": {"rms": stat(0.5 * k), "max": stat(1.0 * k), "mean": stat(0.1 * k)}},
        }

    m = {"runs": 4, "seed": 1, "completed_runs": {"proposed": 4, "baseline": 4}, "window_s": [1, 2],
         "proposed": loop(1), "baseline": loop(4),
         "attenuation": {"empirical": 1.0, "rho": 2.0, "definition": "a ratio. more"}}  # fmt: skip
    lines = _metrics_section(m, [], Path("."))
    assert "| rms tracking error of p | 0.5 ± 0.05 | 2 ± 0.2 |" in lines
    assert "| max tracking error of p | 1 ± 0.1 | 4 ± 0.4 |" in lines
    assert not any("n/a | n/a" in line for line in lines), lines
