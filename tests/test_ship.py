"""The second example plant (examples/ship): a Norrbin ship-heading autopilot, end to end, reduced."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from codegen import build_kernels, c_name, generate
from codegen.check import check_kernels
from codegen.harness import CController, build_shared
from toolbox.app.cli import main
from toolbox.app.workflow import scenario_for
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.loading import load_system
from toolbox.simulation.baseline import design_baseline
from toolbox.simulation.campaign import run_campaign
from toolbox.simulation.figures import write_figures
from toolbox.simulation.metrics import campaign_metrics
from toolbox.synthesis.record import Design

SHIP = Path(__file__).parents[1] / "examples" / "ship"
REF = f"{SHIP / 'model.py'}:make_system"


@pytest.fixture(scope="module")
def ship_design(tmp_path_factory):
    out = tmp_path_factory.mktemp("ship") / "design.json"
    args = ["design", REF, "--config", str(SHIP / "design.toml"), "--out", str(out)]
    assert main(args) == 0
    return out, Design.read(out)


def test_ship_fuzzy_model_is_exact_with_its_own_nonlinearity():
    system = load_system(REF)
    fm = polynomial_fuzzy_model(system, mode="sector", reduction="box")
    assert fm.n_rules == 2  # the sector of r² (cubic yaw damping)
    ex = fm.exactness()
    assert (
        max(ex[k]["max_relative_error"] for k in ("drift", "output", "diffusion", "jump")) < 1e-12
    )


def test_ship_design_is_certified(ship_design):
    _, doc = ship_design
    assert doc["verification"]["holds"] and doc["verification"]["samples"] >= 10_000
    assert doc["certificates"]["step2"]["vertex_lmis"]["holds"]
    assert doc["diagnostics"]["observer_poles"]["fraction_in_disk"] == 1.0
    assert doc["model"]["source"].endswith("model.py:make_system")


def test_ship_certificate_is_for_the_loop_that_runs_where_it_holds(ship_design, tmp_path):
    """Issue 19 on the ship: plant at x, observer at x̂, a set of validity, and the frozen
    loop's worst input injected into the nonlinear loop, in Python and through the C."""
    from codegen import c_in_the_loop
    from toolbox.simulation.worst_case import worst_case_test

    path, doc = ship_design
    mm, val = doc["diagnostics"]["memberships"], doc["diagnostics"]["validity"]
    assert mm["mode"] == "independent" and mm["covers_running_loop"] and mm["channels"]
    assert val["level"] > 0 and val["binding"].startswith("x̂: r")
    assert 0 < val["semi_axes"]["r"] <= 0.3
    d = Design.load(path, load_system(doc["model"]["source"]))
    dt = scenario_for(d).dt
    py = worst_case_test(d, horizon=20.0, dt=dt, paths=2, seed=3)
    assert py.stopped == 0 and py.holds and py.ratio <= d.rho
    assert py.ratio > 0.1 * doc["diagnostics"]["lower_bound"]["value"]  # not a vanishing input
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    loop = c_in_the_loop(d, dt, tmp_path)
    c = worst_case_test(d, horizon=20.0, dt=dt, paths=2, seed=3, controller=loop)
    assert c.holds and c.ratio == pytest.approx(py.ratio, rel=1e-9)


def test_ship_closed_loop_and_c_code(ship_design, tmp_path):
    path, doc = ship_design
    system = load_system(doc["model"]["source"])
    d = Design.load(path, system)
    fm = d.fuzzy
    sc = scenario_for(d, 80.0)
    base = design_baseline(fm, d.parameters, log=lambda *_: None)
    c = run_campaign(d, sc, runs=4, seed=3, baseline=base, record_every=10)
    assert not c.proposed.events and not c.baseline.events
    m = campaign_metrics(c, window=(10.0, 80.0))
    assert m["proposed"]["tracked_states"] == ["psi"]
    assert m["proposed"]["per_state"]["psi"]["rms"] == m["proposed"]["rms_tracking_error"]
    assert np.isfinite(m["proposed"]["rms_tracking_error"]["mean"])
    # both faults are estimated: the rudder bias without steady-state error (the exact fault
    # model integrates; the former leak left it far below), the gyro drift to a fraction of it
    n = fm.system.n_states
    late = c.t >= 70.0
    fa_hat = c.proposed.xhat[:, late, n].mean()
    assert abs(fa_hat - c.f_a[late, 0].mean()) < 0.1 * c.f_a[late, 0].mean(), fa_hat
    fs_rms = np.sqrt(np.mean(c.f_s[(c.t >= 10.0), 0] ** 2))
    assert m["proposed"]["fs_rmse"]["mean"] < 0.5 * fs_rms, (m["proposed"]["fs_rmse"], fs_rms)
    assert len(write_figures(c, tmp_path / "fig")) == 5
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    generate(d, tmp_path / "c", dt=1e-3, check=False)
    name = c_name(system)
    k = build_kernels(d, 1e-3, prefix=f"{name}_k_")
    lib = CController(build_shared(tmp_path / "c", name, tmp_path / "b"), name, k.sizes)
    worst = check_kernels(lib, k, d, samples=2000, seed=1)
    assert max(worst.values()) <= 1e-12, worst


def test_spfs_run_does_the_whole_workflow_for_the_ship(tmp_path, capsys):
    args = ["run", REF, "--config", str(SHIP / "design.toml"), "--out", str(tmp_path)]
    assert main([*args, "--runs", "2", "--horizon", "5"]) == 0
    out = capsys.readouterr().out
    assert "design verified" in out and "C against Python" in out
    for f in ("model.json", "design.json", "metrics.json", "generated/ship_ftc.c"):
        assert (tmp_path / f).exists(), f
    doc = Design.read(tmp_path / "design.json")
    assert doc["simulation"]["runs"] == 50  # the design file's, recorded; --runs overrode it
    assert len(list((tmp_path / "figures").glob("*.png"))) == 5


def test_a_runaway_solve_is_explained(tmp_path, capsys):
    """h = 0.1 s with R = 1 drives Step I's objective to ~1e7 until Clarabel gives up: the
    error must say where it stopped and what to check, not just the solver's status."""
    text = (SHIP / "design.toml").read_text()
    text = text.replace("h = 0.25", "h = 0.1 #").replace("R = 0.1 ", "R = 1.0 #")
    bad = tmp_path / "design.toml"
    bad.write_text(text.replace('"model.py:make_scenario"', f'"{SHIP / "model.py"}:make_scenario"'))
    assert main(["design", REF, "--config", str(bad), "--out", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert "last objective" in err or "infeasible" in err, err
    assert not (tmp_path / "d.json").exists()


def test_spfs_run_redesigns_when_the_design_file_changes(tmp_path, capsys):
    """A design.json is reused only for the design parameters it was made with: an edited
    [design] key redesigns and says which; edited [simulation] settings are used (and
    recorded) without a redesign. The old rule reused any design of the same model hash."""
    shutil.copy(SHIP / "model.py", tmp_path / "model.py")
    toml = (SHIP / "design.toml").read_text().replace("runs = 50", "runs = 2")
    config = tmp_path / "design.toml"
    config.write_text(toml)
    out = tmp_path / "out"
    args = ["run", f"{tmp_path / 'model.py'}:make_system", "--config", str(config), "--out",
            str(out), "--horizon", "2"]  # fmt: skip
    assert main(args) == 0
    capsys.readouterr()
    config.write_text(toml.replace("step1_decay = 0.02", "step1_decay = 0.03"))
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "not reusing" in err and "step1_decay (0.02 → 0.03)" in err
    assert Design.read(out / "design.json")["parameters"]["step1_decay"] == 0.03
    config.write_text(toml.replace("step1_decay = 0.02", "step1_decay = 0.03")
                      .replace("runs = 2", "runs = 3"))  # fmt: skip
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "reusing" in err and "not reusing" not in err
    assert Design.read(out / "design.json")["simulation"]["runs"] == 3
    assert json.loads((out / "metrics.json").read_text())["runs"] == 3


def test_codegen_takes_the_sample_time_of_the_design_scenario(ship_design, tmp_path):
    """The ship's scenario steps at 0.01 s: spfs codegen without --dt discretises there (it
    used 1 ms whatever the design); --dt still overrides."""
    path, _ = ship_design
    assert main(["codegen", str(path), "--out", str(tmp_path / "a"), "--no-check"]) == 0
    assert "#define SHIP_FTC_DT 0.01 " in (tmp_path / "a" / "ship_ftc.h").read_text()
    assert main(["codegen", str(path), "--out", str(tmp_path / "b"), "--no-check",
                 "--dt", "0.002"]) == 0  # fmt: skip
    assert "#define SHIP_FTC_DT 0.002 " in (tmp_path / "b" / "ship_ftc.h").read_text()
