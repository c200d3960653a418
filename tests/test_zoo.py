"""The zoo: six textbook plants, each a model file and a design file, run end to end.

Every design file holds only `[simulation]`, and every certificate covers the loop that
runs, plant at x and observer at x̂. The levitation's model declares its coil's range, which
bounds its input-matrix mismatch. Short horizons here; the table in docs/zoo.md is from full
runs.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from toolbox.app.cli import main
from toolbox.model.loading import load_system

ZOO = Path(__file__).resolve().parents[1] / "examples" / "zoo"
PLANTS = ("pendulum", "vanderpol", "duffing", "tank", "reactor", "levitation")


@pytest.mark.parametrize("plant", PLANTS)
def test_every_zoo_plant_runs_end_to_end(plant, tmp_path, capsys):
    """Model → verified design → Monte Carlo → figures → C equal to Python to 1e-12."""
    out = tmp_path / plant
    args = ["run", f"{ZOO / plant}.py:make_system", "--config", str(ZOO / f"{plant}.toml"),
            "--out", str(out), "--horizon", "3"]  # fmt: skip
    assert main(args) == 0
    text = capsys.readouterr().out
    design = json.loads((out / "design.json").read_text())
    assert (
        design["verification"]["holds"] and design["certificates"]["step2"]["vertex_lmis"]["holds"]
    )
    assert design["diagnostics"]["lower_bound"]["value"] <= design["rho"]
    # every zoo plant sees its constant faults: both fault models stay exact (fault_leak "auto")
    assert (
        design["diagnostics"]["fault_leak"]["used"]
        == [1.0, 1.0]
        == design["parameters"]["fault_leak"]
    )
    memberships = design["diagnostics"]["memberships"]
    assert memberships["covers_running_loop"]
    declared = load_system(f"{ZOO / plant}.py:make_system").input_bounds.to_dict()
    assert memberships["inputs"] == declared  # the levitation's coil range, no other plant's
    validity = design["diagnostics"]["validity"]  # deviation coordinates: the origin is inside
    assert validity["level"] > 0 and validity["semi_axes"], validity
    assert validity["disturbance_energy"] == pytest.approx(validity["level"] / design["rho"])
    assert metrics_left_region_reported(out)
    assert worst_case_within_rho(plant, out)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed_runs"]["proposed"] == metrics["runs"]
    assert set(metrics["left_input_range"]["proposed"]) == set(declared)
    errors = [float(v) for v in re.findall(r"(?:membership|control|observer_step|reference_step) "
                                           r"([0-9.e+-]+)", text)]  # fmt: skip
    assert len(errors) == 4 and max(errors) <= 1e-12, text[-600:]


def worst_case_within_rho(plant: str, out: Path) -> bool:
    """The frozen loop's worst sinusoid, injected into the real loop at the scenario's Δt."""
    from toolbox.app.workflow import scenario_for
    from toolbox.simulation.worst_case import worst_case_test
    from toolbox.synthesis.record import Design

    doc = Design.load(out / "design.json", load_system(f"{ZOO / plant}.py:make_system"))
    res = worst_case_test(doc, horizon=2.0, dt=scenario_for(doc).dt, paths=2)
    return res.holds and res.ratio <= doc.rho


def metrics_left_region_reported(out: Path) -> bool:
    """metrics.json says how many runs left the region (none here) and when."""
    exits = json.loads((out / "metrics.json").read_text())["left_region"]["proposed"]
    return exits["left_region"] == {"runs": 0, "first_time_s": None}


def test_zoo_design_files_hold_only_their_scenario():
    import tomllib

    for plant in PLANTS:
        doc = tomllib.loads((ZOO / f"{plant}.toml").read_text())
        extra = set(doc) - {"schema_version", "simulation"}
        assert extra == set(), (plant, extra)
