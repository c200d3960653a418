"""design.toml and user model files: validation errors that name the key, and the AGV config."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from toolbox.app.cli import main
from toolbox.app.config import load_config
from toolbox.errors import ConfigError, ModelError
from toolbox.model.loading import load_system
from toolbox.models.agv import agv_design_parameters
from toolbox.progress import progress_to
from toolbox.synthesis.record import Design

ROOT = Path(__file__).parents[1]
AGV_TOML = ROOT / "examples" / "agv" / "design.toml"

PENDULUM = """
import casadi as ca
from toolbox.model.system import StochasticSystem


def make_system():
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return StochasticSystem(
        name="user-pendulum", states=ca.vertcat(p, q), inputs=u, actuator_fault=fa,
        sensor_fault=fs, drift=ca.vertcat(q, -2.0 * ca.sin(p) - 0.5 * q + u + fa),
        diffusion=ca.vertcat(0, 0.02 * q), jump=ca.vertcat(0, 0.05 * q), output=p + fs,
        jump_intensity=0.1, region={"p": (-1.0, 1.0)},
    )


def not_a_system():
    return 42


def broken():
    raise RuntimeError("no plant today")
"""


def _toml(tmp_path, text: str) -> Path:
    path = tmp_path / "design.toml"
    path.write_text(text)
    return path


def test_agv_design_files():
    """design_hinf.toml is `spfs design agv --min-rho` (the paper's observer and model); the
    default design file differs from it in exactly the documented deviations."""
    hinf = load_config(AGV_TOML.parent / "design_hinf.toml")
    assert (hinf.mode, hinf.reduction) == ("operating-points", "simplex")
    defaults = agv_design_parameters(gain_scheduling="scheduled", rho="minimise")
    assert hinf.parameters.to_dict() == defaults.to_dict()
    cfg = load_config(AGV_TOML)
    assert (cfg.mode, cfg.reduction) == ("sector", "simplex")
    got, paper = cfg.parameters.to_dict(), hinf.parameters.to_dict()
    changed = {k for k in got if got[k] != paper[k]}
    assert changed == {"gain_scheduling", "observer", "kalman_noise"}
    assert got["gain_scheduling"] == "common" and got["rho"] == "minimise"
    assert cfg.parameters.noise.startup_window == (2.0, 5.0)
    for c in (cfg, hinf):
        assert c.simulation["runs"] == 50
        assert c.simulation["scenario"] == "toolbox.models.agv_lane_change:double_lane_change"


def test_the_committed_agv_design_is_what_its_design_file_makes():
    """examples/agv/design.json is not stale: `spfs run` would reuse it for design.toml (same
    plant, fuzzy model and parameters as asked for), and the shipped copy of the file is it."""
    from toolbox.app.workflow import reusable_design
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
    from toolbox.models import agv

    cfg = load_config(AGV_TOML)
    assert AGV_TOML.read_bytes() == (ROOT / "toolbox" / "models" / "agv_design.toml").read_bytes()
    fm = polynomial_fuzzy_model(agv(), mode=cfg.mode, reduction=cfg.reduction)
    reasons: list[str] = []
    with progress_to(reasons.append):
        d = reusable_design(
            AGV_TOML.parent / "design.json", fm, cfg.parameters, "agv", cfg.simulation
        )
    assert d is not None, reasons
    assert cfg.parameters.prescribed_rho is None  # ρ minimised
    assert d.check.holds and d.parameters.prescribed_rho is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[desgin]\nrho = 2.0\n", r"\[desgin\]: unknown section"),
        ("[design]\nrhoo = 2.0\n", r"\[design\] rhoo: unknown key"),
        ("[design]\nrho = -3.0\n", r"\[design\] rho: must be a positive number"),
        (
            "[design]\ngains = 'fuzzy'\n",
            r"\[design\] gains: must be one of auto, scheduled, pdc, common",
        ),
        ("[design]\nscales = 3\n", r"\[design\] scales: must be list"),
        ("[design]\nobserver_disk = [50, -1]\n", "observer_disk must be"),
        ("[faults]\nleak = 1.5\n", "fault_leak must be 'auto', a number in"),
        ("[faults]\nleak = [1.0, 0.9, 0.8]\n", r"\[faults\] leak: must be a number or \[actuator"),
        ("[faults]\ntreatment = 'cancel'\n", r"\[faults\] treatment: must be one of leak, matched"),
        ("[faults]\nalpha = [0.9, 0.1]\n", "alpha, beta: must have the same length"),
        ("[weights]\nQ_T = [1.0, 2.0]\n[design]\nlyapunov_degree = 4\n", "lyapunov_degree = 4"),
        ("[model]\nmode = 'exact'\n", r"\[model\] mode: must be one of"),
        ("[simulation]\nruns = 0\n", r"\[simulation\] runs: must be ≥ 1"),
        ("schema_version = 7\n", "schema_version: 7 is not supported"),
        ("[design\nrho = 1\n", "not valid TOML"),
        ("[design]\nfeedforward = 1\n", r"\[design\] feedforward: must be bool"),
        ("[design]\nbasis_degree = 2\n", r"\[design\] basis_degree: 2: only 0 is implemented"),
    ],
)
def test_bad_design_files_name_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(_toml(tmp_path, text))


def test_fault_treatment_and_per_fault_leaks_are_read(tmp_path):
    text = "[faults]\ntreatment = 'matched'\nleak = [1.0, 0.95]\n"
    p = load_config(_toml(tmp_path, text)).parameters
    assert p.matched and p.leaks == (1.0, 0.95)


def test_missing_design_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")


def test_user_model_references(tmp_path):
    f = tmp_path / "plant.py"
    f.write_text(PENDULUM)
    assert load_system(f"{f}:make_system").name == "user-pendulum"
    assert load_system("agv").name == "agv"
    for ref, message in (
        (f"{tmp_path / 'none.py'}:make_system", "does not exist"),
        (f"{f}:make_plant", "has no function 'make_plant'"),
        (f"{f}:not_a_system", "returned int, not a StochasticSystem"),
        (f"{f}:broken", "RuntimeError: no plant today"),
        ("boat", "neither a built-in model"),
    ):
        with pytest.raises(ModelError, match=message):
            load_system(ref)


def test_design_a_user_model_from_its_design_file(tmp_path, capsys):
    """`spfs design plant.py:make_system --config design.toml`: the design records its source,
    and `spfs codegen` finds the plant again from it."""
    f = tmp_path / "plant.py"
    f.write_text(PENDULUM)
    toml = _toml(tmp_path, "[model]\nmode = 'sector'\nreduction = 'box'\n"
                 "[weights]\nQ_T = [2.0, 1.0]\n[design]\nrho = 'min'\ngains = 'pdc'\n"
                 "observer_disk = [20.0, 20.0]\n[design.scheduling_bounds]\n")  # fmt: skip
    out = tmp_path / "design.json"
    assert main(["design", f"{f}:make_system", "--config", str(toml), "--out", str(out)]) == 0
    doc = Design.read(out)
    assert doc["model"]["source"] == f"{f.resolve()}:make_system"
    assert doc["gains"]["mode"] == "pdc" and doc["verification"]["holds"]
    assert np.isfinite(doc["rho"])
    assert (
        main(["codegen", str(out), "--out", str(tmp_path / "c"), "--no-check", "--dt", "0.002"])
        == 0
    )
    assert (tmp_path / "c" / "user_pendulum_ftc.h").exists()
    capsys.readouterr()


def test_design_json_records_its_model_file_relative_with_its_hash(tmp_path, capsys):
    """design.json names the model file relative to itself, with its SHA-256: the pair can
    move, and a changed model file is refused before it runs (it used to be executed by
    absolute path, whatever it held)."""
    import shutil

    work = tmp_path / "project"
    work.mkdir()
    f = work / "model.py"
    f.write_text(PENDULUM)
    toml = _toml(work, "[model]\nmode = 'sector'\nreduction = 'box'\n"
                 "[weights]\nQ_T = [2.0, 1.0]\n[design]\nrho = 'min'\ngains = 'pdc'\n"
                 "observer_disk = [20.0, 20.0]\n[design.scheduling_bounds]\n")  # fmt: skip
    out = work / "results" / "design.json"
    assert main(["design", f"{f}:make_system", "--config", str(toml), "--out", str(out)]) == 0
    raw = json.loads(out.read_text())["model"]
    assert raw["source"] == "../model.py:make_system"
    assert raw["source_sha256"] == hashlib.sha256(f.read_bytes()).hexdigest()
    moved = tmp_path / "moved"
    shutil.move(work, moved)  # the project moves: the design still finds its model
    design = moved / "results" / "design.json"
    assert (
        main(["codegen", str(design), "--out", str(tmp_path / "c"), "--no-check", "--dt", "0.002"])
        == 0
    )
    marker = tmp_path / "executed"
    (moved / "model.py").write_text(PENDULUM + f"\nopen({str(marker)!r}, 'w').close()\n")
    capsys.readouterr()
    assert (
        main(["codegen", str(design), "--out", str(tmp_path / "c2"), "--no-check", "--dt", "0.002"])
        == 2
    )
    assert "content hash differs" in capsys.readouterr().err
    assert not marker.exists(), "the changed model file was run"


@pytest.mark.parametrize(
    "text", ["[design]\nobserver_disk = true\n", "[faults]\nalpha = ['a', 'b']\nbeta = [1, 2]\n",
             "[design.scheduling_bounds]\nVy = 2.0\n"],
)  # fmt: skip
def test_values_of_the_wrong_form_are_config_errors(text, tmp_path):
    """Found by the property test: these raised TypeError/ValueError, not ConfigError."""
    with pytest.raises(ConfigError):
        load_config(_toml(tmp_path, text))
