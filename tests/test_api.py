"""The public Python API: model → gains → simulation → C with no file unless asked."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
from pathlib import Path

import control
import numpy as np
import pytest

import toolbox
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.simulation.loop import ObserverBasedLoop

ROOT = Path(__file__).parents[1]
HAS_GCC = shutil.which("gcc") is not None


def _tour_module():
    spec = importlib.util.spec_from_file_location("tour", ROOT / "examples" / "api" / "tour.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


TOUR = _tour_module()


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


def test_the_tour_runs_and_writes_nothing_unless_asked(tmp_path, monkeypatch):
    """The pendulum tour, in Python only: a verified design, a closed loop, a stable frozen
    loop through python-control, and no file in the working directory."""
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    got = TOUR.tour("pendulum", None, runs=2, horizon=2.0)
    d, m = got["design"], got["metrics"]
    assert isinstance(d, toolbox.Design) and d.check.holds and np.isfinite(d.rho)
    assert d.step2.summary["vertex_lmis"]["holds"]
    assert m["completed_runs"]["proposed"] == 2
    assert np.isfinite(TOUR.tracking_rms(m))
    assert all(hasattr(f, "savefig") for f in got["figures"]) and got["figures"]
    assert np.linalg.eigvals(got["frozen"].A).real.max() < 0
    assert got["deployment"] is None
    assert _files(work) == set(), "the API wrote files nobody asked for"


@pytest.mark.skipif(not HAS_GCC, reason="gcc is not installed")
def test_the_tour_writes_figures_and_checked_c_when_asked(tmp_path):
    got = TOUR.tour("pendulum", str(tmp_path / "out"), runs=2, horizon=1.0)
    dep = got["deployment"]
    assert max(dep.errors.values()) <= 1e-12, dep.errors
    assert {p.name for p in dep.paths} == {
        "pendulum_ftc.h",
        "pendulum_ftc.c",
        "pendulum_ftc_kernels.h",
        "pendulum_ftc_kernels.c",
    }
    assert all(Path(f).exists() for f in got["figures"])
    assert not any(p.name.startswith(".") for p in (tmp_path / "out").iterdir())  # no staging left


@pytest.fixture(scope="module")
def pendulum_design():
    fm = toolbox.fuzzy_model(TOUR.pendulum())
    params = toolbox.DesignParameters(Q_T=[2.0, 1.0], scheduling_bounds={}, rho="minimise",
                                      observer_disk=(20.0, 20.0))  # fmt: skip
    return toolbox.design(fm, params, log=lambda *_: None)


def test_python_control_loop_is_the_simulated_loop(pendulum_design):
    """The interconnected python-control systems have the simulator's drift (noise off, the
    jump's mean λ·o added) at random states, faults and references: one model, two views."""
    d = pendulum_design
    plant, ctl = toolbox.plant_iosys(d.system), toolbox.controller_iosys(d.controller())
    refs = [s for s in ctl.input_labels if s.startswith("r[")]
    loop = control.interconnect([plant, ctl], inplist=["fa", "fs", *refs], outlist=["y[0]"])
    rng = np.random.default_rng(0)
    c = d.controller()
    N, n = c.n_aug, d.system.n_states
    for _ in range(20):
        x = rng.uniform(-0.9, 0.9, n)
        xh, xr = rng.normal(size=N), rng.normal(size=N)
        fa, fs, r = rng.normal(), rng.normal(), rng.normal(size=len(refs))
        sim = ObserverBasedLoop(c.fuzzy, c.faults, c.schedule, c.reference, lambda t, r=r: r,
                                lambda t, fa=fa: np.array([fa]), lambda t, fs=fs: np.array([fs]),
                                compiled=False)  # fmt: skip
        z = np.concatenate([x, xh, xr])
        assert sim.sources == {"v": 0, "n": 0}  # noise off: nothing is drawn
        with pytest.raises(toolbox.ToolboxError, match="noise source v has 2 columns"):
            sim.drift(0.0, z[None], {"v": np.zeros((1, n)), "n": np.zeros((1, 0))})
        want = sim.drift(0.0, z[None], {"v": np.zeros((1, 0)), "n": np.zeros((1, 0))})[0]
        want[:n] += d.system.jump_intensity * d.system.evaluate("o", x[None])[0, :, 0]
        got = loop.dynamics(0.0, z, np.concatenate([[fa, fs], r]))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_design_round_trips_through_its_file(pendulum_design, tmp_path):
    path = pendulum_design.save(tmp_path / "design.json")
    again = toolbox.Design.load(path, pendulum_design.fuzzy)
    assert json.loads(json.dumps(again.to_dict())) == toolbox.Design.read(path)
    for k in ("K1", "K2", "L"):
        np.testing.assert_array_equal(again.gains[k], pendulum_design.gains[k])
    with pytest.raises(toolbox.SchemaError, match="model hash"):
        toolbox.Design.load(path, toolbox.models.agv())


def test_spfs_run_builds_the_fuzzy_model_once(tmp_path, monkeypatch, capsys):
    """One `spfs run` in-process (runs in-process too): one FuzzyModel, designing or reusing."""
    from toolbox.app.cli import main

    built = []
    original = FuzzyModel.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        original(self, *args, **kwargs)

    monkeypatch.setattr(FuzzyModel, "__init__", counting)
    monkeypatch.setattr(os, "cpu_count", lambda: 1)  # _executor(None) → in-process
    model = tmp_path / "model.py"
    model.write_text(
        (ROOT / "examples" / "api" / "tour.py").read_text()
        + "\n\ndef make_system():\n    return pendulum()\n\n"
        "def make_scenario(horizon=1.0):\n    return pendulum_step(horizon)\n"
    )
    config = tmp_path / "design.toml"
    config.write_text("[model]\nmode = 'sector'\n[weights]\nQ_T = [2.0, 1.0]\n[design]\n"
                      "rho = 'min'\ngains = 'pdc'\nobserver_disk = [20.0, 20.0]\n"
                      "[design.scheduling_bounds]\n[simulation]\nruns = 2\n")  # fmt: skip
    args = ["run", f"{model}:make_system", "--config", str(config), "--out", str(tmp_path / "o"),
            "--horizon", "1"]  # fmt: skip
    if not HAS_GCC:
        pytest.skip("gcc is not installed")
    assert main(args) == 0
    assert len(built) == 1, f"the fuzzy model was built {len(built)} times"
    built.clear()
    assert main(args) == 0  # reuses design.json
    assert "reusing" in capsys.readouterr().err
    assert len(built) == 1, f"the fuzzy model was built {len(built)} times on reuse"
