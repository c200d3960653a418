"""The spfs command and model.json."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from toolbox.artefacts import atomic_write_json, load_artefact
from toolbox.cli import main
from toolbox.errors import SchemaError
from toolbox.model_report import MODEL_SCHEMA, load_model_json


def test_model_command_writes_valid_json(tmp_path, capsys):
    out = tmp_path / "model.json"
    assert main(["model", "agv", "--reduction", "simplex", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "18 rules" in text and "L_poi" in text and "not reachable from u" in text
    data = load_model_json(out)
    assert data["schema"] == MODEL_SCHEMA and data["fuzzy"]["n_rules"] == 18
    assert data["lipschitz"]["o"]["upper"] == pytest.approx(0.1)
    assert data["exactness"]["drift"]["max_relative_error"] <= 1e-9


def test_operating_point_mode_from_cli(capsys):
    assert main(["model", "agv", "--mode", "operating-points"]) == 0
    assert "4 rules" in capsys.readouterr().out


def test_unknown_model_is_a_clean_error(capsys):
    assert main(["model", "boat"]) == 2
    assert "unknown model 'boat'" in capsys.readouterr().err


def test_python_dash_m_and_agv_pipeline(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "toolbox", "agv", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert "not implemented yet" in res.stdout
    assert (tmp_path / "model.json").exists()


def test_schema_validation(tmp_path):
    p = tmp_path / "x.json"
    atomic_write_json(p, {"schema": "other", "schema_version": 1})
    with pytest.raises(SchemaError, match=r"expected 'spfs\.model'"):
        load_model_json(p)
    atomic_write_json(p, {"schema": MODEL_SCHEMA, "schema_version": 99})
    with pytest.raises(SchemaError, match="not supported"):
        load_model_json(p)
    p.write_text("{not json")
    with pytest.raises(SchemaError, match="not valid JSON"):
        load_artefact(p, MODEL_SCHEMA, 1)
    with pytest.raises(SchemaError, match="no such file"):
        load_artefact(tmp_path / "missing.json", MODEL_SCHEMA, 1)


def test_atomic_write_leaves_no_temporary(tmp_path):
    atomic_write_json(tmp_path / "a.json", {"v": float("inf"), "w": [1, 2]})
    assert [f.name for f in tmp_path.iterdir()] == ["a.json"]
    assert json.loads((tmp_path / "a.json").read_text()) == {"v": None, "w": [1, 2]}


def test_design_command_rejects_bad_input_cleanly(capsys):
    assert main(["design", "boat"]) == 2
    assert "unknown model 'boat'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["design", "agv", "--rho", "1.2", "--min-rho"])  # mutually exclusive


def test_agv_design_from_scratch(tmp_path, capsys):
    """The full AGV synthesis (the paper's 4-rule model, gains scheduled on Vy, Vθ, one
    scale): Step I, Step II with minimised ρ, certificates and the sampled check at 10⁴
    points."""
    from toolbox.design import load_design_json

    out = tmp_path / "design.json"
    assert main(["design", "agv", "--min-rho", "--scales", "3", "--out", str(out)]) == 0
    data = load_design_json(out)
    assert data["verification"]["holds"] and data["verification"]["samples"] >= 10_000
    assert data["certificates"]["step2"]["vertex_lmis"]["holds"]
    assert data["certificates"]["step1"]["certificate"]["holds"]
    assert np.isfinite(data["rho"]) and data["rho"] > 0
    assert data["gains"]["mode"] == "scheduled"
    assert data["gains"]["K1"].shape == (4, 2, 12) and data["gains"]["L"].shape == (4, 12, 3)
    assert "design verified" in capsys.readouterr().out
