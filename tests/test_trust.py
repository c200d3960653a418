"""A design.json is checked again when it is loaded, not believed.

Each tampered artefact here once loaded, simulated, was coded to C and reported as certified
(a flipped K₁, an edited ρ, an edited P̄, a NaN observer gain). Each is refused now, twice:
by its digest, which names the edited section, and, where the digest was recomputed to
match, by the numbers themselves (the certificate checked again).
"""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest
from tests_paths import AGV_DESIGN

from toolbox.app.cli import main
from toolbox.app.config import load_config
from toolbox.app.report import design_report
from toolbox.artefacts import section_digests
from toolbox.errors import ConfigError, DesignCheckError, SchemaError, SynthesisError, ToolboxError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.models import agv
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.record import LOAD_SAMPLES, Design, _digested

DOC = Design.read(AGV_DESIGN)


@pytest.fixture(scope="module")
def agv_fuzzy():
    return polynomial_fuzzy_model(agv(), mode=DOC["model"]["mode"], reduction=DOC["model"]["reduction"])


def _redigested(doc: dict) -> dict:
    """The document with its digest recomputed, as a tamperer who read the docs would."""
    doc["digest"]["sections"] = section_digests(_digested(doc))
    return doc


def _flip_K1(doc):
    doc["gains"]["K1"] = (-np.asarray(doc["gains"]["K1"])).tolist()


def _tiny_rho(doc):
    doc["rho"] = 1e-6


def _rho_below_bound(doc):
    doc["rho"] = 0.5 * doc["diagnostics"]["lower_bound"]["value"]


def _scale_P1(doc):
    doc["lyapunov"]["P1"] = (10.0 * np.asarray(doc["lyapunov"]["P1"])).tolist()


def _nan_L(doc):
    doc["gains"]["L"][0][0][0] = None  # how a NaN reaches JSON (jsonable writes null)


def _indefinite_P3(doc):
    P3 = np.asarray(doc["lyapunov"]["P3"])
    doc["lyapunov"]["P3"] = (P3 - 2 * np.linalg.eigvalsh(P3).max() * np.eye(len(P3))).tolist()


def _bound_and_rho(doc):  # the bound lowered too: only the inequality itself is left to refuse it
    doc["rho"] = 1e-6
    doc["diagnostics"]["lower_bound"]["value"] = 1e-7


TAMPERED = {
    "K1 sign flipped": (_flip_K1, "gains", "(30) fails when checked again"),
    "rho 1e-6": (_tiny_rho, "rho", "below the loop's own lower bound"),
    "rho below its bound": (_rho_below_bound, "rho", "below the loop's own lower bound"),
    "P1 scaled": (_scale_P1, "lyapunov", "(30) fails when checked again"),
    "NaN observer gain": (_nan_L, "gains", "L not finite"),
    "P3 indefinite": (_indefinite_P3, "lyapunov", "not positive definite"),
    "bound lowered with rho": (_bound_and_rho, "diagnostics, rho", "(30) fails when checked again"),
}


def test_the_committed_design_loads_and_records_what_was_checked(agv_fuzzy):
    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv")
    chk = d.loaded
    assert chk is not None and chk.samples == LOAD_SAMPLES
    assert chk.max_eigenvalue <= chk.tolerance and chk.min_lyapunov_eigenvalue > 0
    assert chk.lower_bound == DOC["diagnostics"]["lower_bound"]["value"] <= d.rho
    # the first chunk of the design's own points: no larger than its recorded maximum
    assert chk.max_eigenvalue <= DOC["verification"]["max_eigenvalue"] + 1e-9 * abs(chk.tolerance)
    row = next(line for line in design_report(d).splitlines() if "checked again on load" in line)
    assert "digest intact" in row and f"first {LOAD_SAMPLES}" in row and "→ holds" in row
    fresh = next(line for line in design_report(dataclasses.replace(d, loaded=None)).splitlines()
                 if "checked again on load" in line)  # fmt: skip
    assert "no: made in this process" in fresh


@pytest.mark.parametrize("case", TAMPERED, ids=list(TAMPERED))
def test_a_tampered_design_is_refused_by_its_digest(case, agv_fuzzy):
    edit, sections, _numeric = TAMPERED[case]
    doc = copy.deepcopy(DOC)
    edit(doc)
    with pytest.raises(DesignCheckError, match=rf"{sections} changed after the design was written"):
        Design.from_dict(doc, agv_fuzzy, "agv")


@pytest.mark.parametrize("case", TAMPERED, ids=list(TAMPERED))
def test_a_tampered_design_with_a_recomputed_digest_is_refused_by_its_numbers(case, agv_fuzzy):
    edit, _sections, numeric = TAMPERED[case]
    doc = copy.deepcopy(DOC)
    edit(doc)
    with pytest.raises(DesignCheckError, match=numeric.replace("(", r"\(").replace(")", r"\)")):
        Design.from_dict(_redigested(doc), agv_fuzzy, "agv")


def test_a_looser_but_true_certificate_is_accepted(agv_fuzzy):
    """The numeric check refuses what is false, not what was changed: twice the certified ρ
    is still a certificate (with a recomputed digest it loads)."""
    doc = copy.deepcopy(DOC)
    doc["rho"] *= 2.0
    assert Design.from_dict(_redigested(doc), agv_fuzzy, "agv").loaded is not None


def test_a_design_without_a_digest_or_of_the_old_schema_is_refused(tmp_path):
    doc = copy.deepcopy(DOC)
    del doc["digest"]
    with pytest.raises(DesignCheckError, match="'digest' must be"):
        Design.from_dict(doc, agv(), "agv", verify=False)
    doc = copy.deepcopy(DOC)
    doc["schema_version"] = 1
    (tmp_path / "old.json").write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match="schema_version 1 is not supported"):
        Design.read(tmp_path / "old.json")


@pytest.mark.parametrize("command", ["simulate", "codegen", "report"])
def test_every_command_refuses_a_tampered_design(command, tmp_path, capsys):
    doc = copy.deepcopy(DOC)
    _flip_K1(doc)
    path = tmp_path / "design.json"
    path.write_text(json.dumps(doc))
    args = {"simulate": ["simulate", str(path), "--runs", "1", "--out", str(tmp_path / "sim")],
            "codegen": ["codegen", str(path), "--out", str(tmp_path / "c")],
            "report": ["report", str(path)]}[command]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "gains changed after the design was written" in err and "Traceback" not in err
    written = {q.name for q in tmp_path.rglob("*") if q.is_file()}
    assert written == {"design.json"}, written  # no metrics, figures, C or report of it


@pytest.mark.parametrize(
    ("weights", "message"),
    [({"Q_T": [[1, 2], [2, 1]]}, "Q_T must be positive semidefinite"),
     ({"Q_E": -2}, "Q_E must be positive semidefinite"),
     ({"R": 0}, "R must be positive definite"),
     ({"R": float("inf")}, "R must be finite"),
     ({"Q_T": [[1, 0], [1, 1]]}, "Q_T must be symmetric")],
)  # fmt: skip
def test_weights_the_index_cannot_use_are_refused(weights, message):
    """Q_T = [[1, 2], [2, 1]] or Q_E = −2 gave a "verified" design whose ρ was below its own
    lower bound (ratio 0.75)."""
    with pytest.raises(SynthesisError, match=message.replace("(", r"\(")):
        DesignParameters(**weights)


def test_a_design_file_with_a_negative_weight_names_it(tmp_path):
    cfg = tmp_path / "design.toml"
    cfg.write_text("schema_version = 1\n\n[weights]\nQ_E = -2.0\n")
    with pytest.raises(ConfigError, match="Q_E must be positive semidefinite"):
        load_config(cfg)


def test_a_step_the_loop_cannot_take_is_refused_before_it_runs(agv_fuzzy, tmp_path):
    """`spfs codegen --dt 1.0` emitted C that diverged in closed loop (|θ| reached 10⁷ in 5 s
    on a pendulum); the simulator's Δt was not checked either. The Euler step of the frozen
    mean loop must be stable at every vertex: |1 + λΔt| < 1."""
    import codegen
    import toolbox
    from toolbox.models.agv_lane_change import double_lane_change
    from toolbox.simulation.step import euler_step_limit

    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv")
    limit, mode = euler_step_limit(d)
    assert 0 < limit < 1.0 and mode.real < 0
    assert abs(1 + mode * limit) == pytest.approx(1.0, abs=1e-9)  # the edge of stability
    with pytest.raises(ToolboxError, match=r"codegen: Δt = 1 s is too long for the loop"):
        codegen.generate(d, tmp_path / "c", dt=1.0, check=False)
    assert not (tmp_path / "c").exists()
    with pytest.raises(ToolboxError, match=r"simulate .*: Δt = 0.1 s is too long"):
        toolbox.simulate(d, double_lane_change(horizon=1.0, dt=0.1), runs=1, baseline=False)
    with pytest.raises(ToolboxError, match=r"runs must be a whole number in \[1, 100000\]"):
        toolbox.simulate(d, double_lane_change(horizon=1.0), runs=10**9, baseline=False)


def _bad_scenarios():
    from toolbox.models.agv_lane_change import double_lane_change

    base = double_lane_change(horizon=1.0)

    def raising(t):
        raise RuntimeError("sensor table missing")

    return {
        "x0 NaN": (dataclasses.replace(base, x0=np.full(6, np.nan)), "x0 must be finite"),
        "x0 short": (dataclasses.replace(base, x0=np.zeros(3)), r"x0 has shape \(3,\)"),
        "negative std": (dataclasses.replace(base, v_std=-np.ones(6)),
                         "v_std is a standard deviation"),
        "fault raises": (dataclasses.replace(base, f_a=raising),
                         r"f_a\(0\) raised RuntimeError: sensor table"),
        "fault NaN": (dataclasses.replace(base, f_s=lambda t: np.array([np.nan])),
                      r"f_s\(0\) gives a non-finite"),
        "desired wrong": (dataclasses.replace(base, desired=lambda t: (np.zeros(2), np.zeros(2))),
                          r"desired\(0\) gives x_d"),
    }  # fmt: skip


@pytest.mark.parametrize("case", ["x0 NaN", "x0 short", "negative std", "fault raises", "fault NaN",
                                  "desired wrong"])  # fmt: skip
def test_a_scenario_that_does_not_fit_the_plant_is_refused_by_name(case, agv_fuzzy):
    """A NaN x0 or fault ran to 'exit 0 with 0 of 2 runs completed'; a negative noise std was
    accepted; a scenario function that raised or gave the wrong shape ended in a traceback."""
    import toolbox

    scenario, message = _bad_scenarios()[case]
    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv", verify=False)
    with pytest.raises(ToolboxError, match=message):
        toolbox.simulate(d, scenario, runs=1, baseline=False)
