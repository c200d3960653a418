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
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from tests_paths import AGV_DESIGN, ZOO

from toolbox.app.cli import main
from toolbox.app.config import load_config
from toolbox.app.report import design_report
from toolbox.artefacts import section_digests
from toolbox.errors import ConfigError, DesignCheckError, SchemaError, SynthesisError, ToolboxError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.loading import load_system
from toolbox.models import agv
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.record import (
    LOAD_SAMPLES,
    Design,
    _digested,
    _rebuilt,
    _sampled_again,
    _vertex_lmis_again,
)

DOC = Design.read(AGV_DESIGN)


@pytest.fixture(scope="module")
def agv_fuzzy():
    return polynomial_fuzzy_model(
        agv(), mode=DOC["model"]["mode"], reduction=DOC["model"]["reduction"]
    )


def _redigested(doc: dict) -> dict:
    """The document with its digest recomputed, as a tamperer who read the docs would."""
    doc["digest"]["sections"] = section_digests(_digested(doc))
    return doc


def _flip_K1(doc):
    doc["gains"]["K1"] = (-np.asarray(doc["gains"]["K1"])).tolist()


def _set_rho(doc, value):
    """ρ edited in every record of it: the AGV's is minimised (ρ and ρ_min; a prescribed ρ is
    also asked for, in the parameters and the request)."""
    assert DOC["rho_mode"] == "minimised"
    doc["rho"] = doc["rho_min"] = value


def _prescribe(doc):
    """The parameters made to ask for another ρ than the one certified (asked and recorded)."""
    doc["parameters"]["rho"] = doc["diagnostics"]["requested"]["rho"] = 3e6
    doc["rho_mode"] = "prescribed"


def _tiny_rho(doc):
    _set_rho(doc, 1e-6)


def _rho_below_bound(doc):
    _set_rho(doc, 0.5 * doc["diagnostics"]["lower_bound"]["value"])


def _scale_P1(doc):
    doc["lyapunov"]["P1"] = (10.0 * np.asarray(doc["lyapunov"]["P1"])).tolist()


def _nan_L(doc):
    doc["gains"]["L"][0][0][0] = None  # how a NaN reaches JSON (jsonable writes null)


def _indefinite_P3(doc):
    P3 = np.asarray(doc["lyapunov"]["P3"])
    doc["lyapunov"]["P3"] = (P3 - 2 * np.linalg.eigvalsh(P3).max() * np.eye(len(P3))).tolist()


def _bound_and_rho(doc):  # the bound lowered too: only the inequality itself is left to refuse it
    _set_rho(doc, 1e-6)
    doc["diagnostics"]["lower_bound"]["value"] = 1e-7


TAMPERED = {
    "K1 sign flipped": (_flip_K1, "gains", "vertex LMI Γ [rule"),
    "rho 1e-6": (
        _tiny_rho,
        "rho, rho_min",
        "below the loop's own lower bound",
    ),
    "rho below its bound": (
        _rho_below_bound,
        "rho, rho_min",
        "below the loop's own lower bound",
    ),
    "P1 scaled": (_scale_P1, "lyapunov", "vertex LMI Γ [rule"),
    "NaN observer gain": (_nan_L, "gains", "L not finite"),
    "P3 indefinite": (_indefinite_P3, "lyapunov", "not positive definite"),
    "bound lowered with rho": (
        _bound_and_rho,
        "diagnostics, rho, rho_min",
        "vertex LMI Γ [rule",
    ),
    "rho alone": (lambda doc: doc.__setitem__("rho", 3e6), "rho", "rho_min is"),
    "another rho prescribed": (
        _prescribe,
        "diagnostics, parameters, rho_mode",
        "the parameters prescribe",
    ),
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
    with pytest.raises(DesignCheckError, match=re.escape(numeric)):
        Design.from_dict(_redigested(doc), agv_fuzzy, "agv")


@pytest.fixture(scope="module")
def pendulum_doc(tmp_path_factory):
    """A zoo pendulum design (the loop that runs: a mismatch box, S-procedure multipliers)."""
    out = tmp_path_factory.mktemp("pendulum") / "design.json"
    assert main(["design", f"{ZOO / 'pendulum'}.py:make_system", "--config",
                 str(ZOO / "pendulum.toml"), "--out", str(out)]) == 0  # fmt: skip
    doc = Design.read(out)
    return doc, Design.from_dict(copy.deepcopy(doc), load_system(doc["model"]["source"]),
                                 verify=False).fuzzy  # fmt: skip


def test_the_vertex_lmis_are_evaluated_again_at_the_recorded_multipliers(pendulum_doc):
    doc, fm = pendulum_doc
    assert list(doc["certificates"]["step2_multipliers"]) == ["tau_0"]
    d = Design.from_dict(copy.deepcopy(doc), fm, "pendulum")
    vertex = d.loaded.vertex_lmis
    assert vertex.count == doc["certificates"]["step2"]["memberships"]["lmis"] > 0
    # the same matrices as Step II's own check of −Γ(d), from the record alone
    recorded = doc["certificates"]["step2_worst_vertex_eigenvalue"]
    assert vertex.worst_eigenvalue < 0
    assert vertex.worst_eigenvalue == pytest.approx(recorded, rel=1e-6)
    row = next(line for line in design_report(d).splitlines() if "checked again on load" in line)
    assert f"{vertex.count} vertex LMIs" in row


def _multipliers(doc, value):
    for k, v in doc["certificates"]["step2_multipliers"].items():
        doc["certificates"]["step2_multipliers"][k] = (value * np.asarray(v)).tolist()


def _rho_just_below(doc):  # Γ is active at some vertex: 0.1 % less ρ is not a certificate
    doc["rho"] *= 1 - 1e-3


def _fault_columns(doc):  # the matched compensation's −ΠT_a columns of K₁, off by 1e-6:
    K1 = np.asarray(doc["gains"]["K1"])  # Γ (which assumes they cancel G T_a) still holds
    K1[..., 2:] *= 1 + 1e-6
    doc["gains"]["K1"] = K1.tolist()


def _shared_memberships(doc):  # the loop that runs, claimed away with weaker observer gains
    doc["parameters"]["memberships"] = "shared"
    doc["gains"]["L"] = (0.8 * np.asarray(doc["gains"]["L"])).tolist()


def _shared_everywhere(doc):  # every record of it edited: the channels are still the plant's
    _shared_memberships(doc)
    doc["diagnostics"]["requested"]["memberships"] = "shared"
    doc["diagnostics"]["memberships"] = {"mode": "shared", "covers_running_loop": False}
    doc["certificates"]["step2"]["memberships"]["mode"] = "shared"


def _gain_scheduling_common(doc):  # 4 PDC gain sets under a mode that reads one
    doc["parameters"]["gain_scheduling"] = doc["gains"]["mode"] = "common"


def _rule_dropped(doc):
    for k in ("K1", "K2", "L", "K3"):
        if doc["gains"].get(k) is not None:
            doc["gains"][k] = doc["gains"][k][:-1]


def _verification(**changes):
    def edit(doc):
        doc["verification"].update(changes)

    return edit


def _recorded_max_lowered(doc):  # the design's points reach more than the record says
    doc["verification"]["max_eigenvalue"] *= 10.0


def _no_multipliers(doc):
    doc["certificates"]["step2_multipliers"] = {}


def _nan_multiplier(doc):
    doc["certificates"]["step2_multipliers"]["tau_0"][0][0] = None


PENDULUM_TAMPERED = {
    "rho just below its certificate": (_rho_just_below, DesignCheckError, "vertex LMI Γ [rule"),
    "multipliers zero": (
        lambda doc: _multipliers(doc, 0.0),
        DesignCheckError,
        "vertex LMI Γ [rule",
    ),
    "multipliers removed": (_no_multipliers, DesignCheckError, "holds no multiplier column"),
    "NaN multiplier": (_nan_multiplier, SchemaError, "step2_multipliers.tau_0 is not a finite"),
    "compensation broken": (
        _fault_columns,
        DesignCheckError,
        "matched compensation does not cancel the fault",
    ),
    "memberships shared": (_shared_memberships, DesignCheckError, "the record contradicts itself"),
    "memberships shared everywhere": (
        _shared_everywhere,
        DesignCheckError,
        "records 1 mismatch channels",
    ),
    "noise levels edited": (
        lambda doc: doc["parameters"].__setitem__(
            "noise_levels", {"process": [0.0, 0.0], "measurement": [0.0]}
        ),
        DesignCheckError,
        "the record contradicts itself",
    ),
    "gains mode edited": (
        lambda doc: doc["gains"].__setitem__("mode", "common"),
        DesignCheckError,
        "the record contradicts itself",
    ),
    "gain scheduling common": (_gain_scheduling_common, SchemaError, "gain rules; gains 'common'"),
    "a rule dropped": (_rule_dropped, SchemaError, "gain rules; gains 'pdc'"),
    "samples 0": (_verification(samples=0), SchemaError, "samples ≥ 1"),
    "samples edited": (_verification(samples=1), DesignCheckError, "contradicts itself"),
    "verification above its tolerance": (
        _verification(max_eigenvalue=1.0),
        DesignCheckError,
        "is not ≤ its tolerance",
    ),
    "verification lowered": (
        _recorded_max_lowered,
        DesignCheckError,
        "the record is not the design's",
    ),
    "bound raised to rho": (
        lambda doc: doc["diagnostics"]["lower_bound"].__setitem__("value", doc["rho"]),
        DesignCheckError,
        "is not attained at its point",
    ),
    "bound point moved": (
        lambda doc: doc["diagnostics"]["lower_bound"].__setitem__(
            "point",
            [0.5 * v for v in doc["diagnostics"]["lower_bound"]["point"]]
            if any(doc["diagnostics"]["lower_bound"]["point"])
            else [0.3, 0.0],
        ),
        DesignCheckError,
        "is not attained at its point",
    ),
}


@pytest.mark.parametrize("case", PENDULUM_TAMPERED, ids=list(PENDULUM_TAMPERED))
def test_an_edit_of_the_loop_that_runs_is_refused_by_its_numbers(case, pendulum_doc):
    doc, fm = pendulum_doc
    edit, error, message = PENDULUM_TAMPERED[case]
    doc = copy.deepcopy(doc)
    edit(doc)
    with pytest.raises(error, match=re.escape(message)):
        Design.from_dict(_redigested(doc), fm, "pendulum")


def test_an_unknown_fuzzy_mode_is_named_with_its_key(pendulum_doc):
    doc, fm = pendulum_doc
    doc = copy.deepcopy(doc)
    doc["model"]["mode"] = "polynomial"
    with pytest.raises(SchemaError, match=re.escape("pendulum: model.mode, model.reduction: mode")):
        Design.from_dict(_redigested(doc), fm.system, "pendulum")


def test_only_the_vertex_lmis_refuse_a_rho_just_below_its_certificate(pendulum_doc):
    """ρ lowered by a few 0.01 %: above the lower bound, and the blended (30) still holds at
    every sampled point the load evaluates, but Γ ⪯ 0 fails at a vertex, where it is active."""
    doc, fm = pendulum_doc
    caught = []
    for cut in np.geomspace(1e-4, 1e-2, 11):
        edited = copy.deepcopy(doc)
        edited["rho"] *= 1 - cut
        d = Design.from_dict(_redigested(edited), fm, "pendulum", verify=False)
        above = d.rho > doc["diagnostics"]["lower_bound"]["value"]
        rules, weights, box = _rebuilt(d)
        if above and _sampled_again(d, weights, box, d.step2.lyapunov(d.step1.P2)).holds:
            if not _vertex_lmis_again(d, rules, weights, box, "pendulum").holds:
                caught.append(edited)
    assert caught, "no ρ that only the vertex LMIs refuse"
    with pytest.raises(DesignCheckError, match=re.escape("vertex LMI Γ [rule")):
        Design.from_dict(caught[0], fm, "pendulum")


def test_a_looser_but_true_certificate_is_accepted(agv_fuzzy):
    """The numeric check refuses what is false, not what was changed: twice the certified ρ
    is still a certificate (with a recomputed digest it loads)."""
    doc = copy.deepcopy(DOC)
    _set_rho(doc, 2.0 * doc["rho"])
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
        # between the instants the scenario check probes (0, T/2, T): refused at its step
        "fault NaN later": (dataclasses.replace(
            base, f_s=lambda t: np.array([np.nan if 0.3 <= t < 0.35 else 0.0])),
            r"f_s\(0\.3\d*\) is \[nan\], not finite"),
    }  # fmt: skip


@pytest.mark.parametrize("case", ["x0 NaN", "x0 short", "negative std", "fault raises", "fault NaN",
                                  "desired wrong", "fault NaN later"])  # fmt: skip
def test_a_scenario_that_does_not_fit_the_plant_is_refused_by_name(case, agv_fuzzy):
    """A NaN x0 or fault ran to 'exit 0 with 0 of 2 runs completed'; a negative noise std was
    accepted; a scenario function that raised or gave the wrong shape ended in a traceback."""
    import toolbox

    scenario, message = _bad_scenarios()[case]
    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv", verify=False)
    with pytest.raises(ToolboxError, match=message):
        toolbox.simulate(d, scenario, runs=1, baseline=False)


@pytest.mark.parametrize("route", ["c", "numpy"])
def test_a_signal_that_turns_nan_is_refused_on_every_route(route, agv_fuzzy):
    """The compiled time loop checks its table of shared signals at once, the numpy route
    each step: both name the signal and the time."""
    import toolbox

    scenario, message = _bad_scenarios()["fault NaN later"]
    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv", verify=False)
    with pytest.raises(ToolboxError, match=message):
        toolbox.simulate(d, scenario, runs=1, baseline=False, route=route)


def test_metrics_and_c_name_the_design_they_came_from(agv_fuzzy, tmp_path, capsys):
    """An interrupted `spfs run` after a design change left the new design.json beside the old
    metrics.json and C, and `spfs report` printed both ρ with no warning: metrics.json recorded
    only the model hash. Both now record the design's digest, and the report refuses a pair
    that does not match."""
    from tests_paths import GENERATED

    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv", verify=False)
    assert (
        len(d.digest) == 64
        and d.digest
        == Design.from_dict(
            json.loads(json.dumps(d.to_dict())), agv_fuzzy, "agv", verify=False
        ).digest
    )
    assert f'AGV_FTC_DESIGN_DIGEST "{d.digest}"' in (GENERATED / "agv_ftc.h").read_text()
    (tmp_path / "design.json").write_text(AGV_DESIGN.read_text())
    for recorded, why in ((None, "records no design digest"), ("0" * 64, "digest 000000000000…")):
        metrics = {"schema": "spfs.metrics", "design": {"model_hash": d.model_hash}}
        if recorded:
            metrics["design"]["digest"] = recorded
        (tmp_path / "metrics.json").write_text(json.dumps(metrics))
        assert main(["report", str(tmp_path / "design.json")]) == 2
        err = capsys.readouterr().err
        assert "is not of" in err and why in err, err
    assert not (tmp_path / "report.md").exists()


def _bad_inputs(tmp: Path) -> dict:
    doc = copy.deepcopy(DOC)
    doc["model"]["source"] = "m.txt:make"
    (tmp / "m.txt").write_text("not python")
    (tmp / "src.json").write_text(json.dumps(doc))
    (tmp / "folder").mkdir()
    (tmp / "bounds.toml").write_text("schema_version = 1\n[design.scheduling_bounds]\n"
                                     "Vy = [1.0, -1.0]\n")  # fmt: skip
    (tmp / "alpha.toml").write_text("schema_version = 1\n[faults]\nalpha = [nan, 0.1, 0.1]\n")
    (tmp / "samples.toml").write_text("schema_version = 1\n[design]\nverification_samples = -5\n")
    design, out = str(AGV_DESIGN), str(tmp / "out")
    return {
        "model source not Python": (["simulate", str(tmp / "src.json"), "--out", out],
                                    "m.txt is not a Python file"),
        "directory as design.json": (["simulate", str(tmp / "folder"), "--out", out],
                                     "is a directory, not a JSON file"),
        "directory as design file": (["design", "agv", "--config", str(tmp / "folder"),
                                      "--out", out + "/d.json"], "is a directory; give the design.toml"),
        "seed -1": (["simulate", design, "--seed", "-1", "--runs", "1", "--out", out],
                    "--seed must be a whole number ≥ 0, got -1"),
        "runs 1e9": (["simulate", design, "--runs", "1000000000", "--out", out],
                     "--runs must be at most 100000"),
        "samples 0": (["design", "agv", "--samples", "0", "--out", out + "/d.json"],
                      "verification_samples must be a whole number in"),
        "samples -5 in a file": (["design", "agv", "--config", str(tmp / "samples.toml"),
                                  "--out", out + "/d.json"], "verification_samples must be"),
        "bound lo > hi": (["design", "agv", "--config", str(tmp / "bounds.toml"),
                           "--out", out + "/d.json"], "scheduling_bounds.Vy = [1, -1]: need finite"),
        "alpha NaN": (["design", "agv", "--config", str(tmp / "alpha.toml"), "--out", out + "/d.json"],
                      "alpha.toml: [faults]: faults.alpha (the extrapolation coefficients"),
        "codegen dt 1": (["codegen", design, "--dt", "1.0", "--out", out],
                         "codegen: Δt = 1 s is too long for the loop"),
    }  # fmt: skip


BAD_INPUTS = ["model source not Python", "directory as design.json", "directory as design file",
              "seed -1", "runs 1e9", "samples 0", "samples -5 in a file", "bound lo > hi",
              "alpha NaN", "codegen dt 1"]  # fmt: skip


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_a_bad_input_is_a_clear_error_not_a_traceback_or_a_hang(case, tmp_path, capsys):
    args, message = _bad_inputs(tmp_path)[case]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.json"))


def test_a_design_moved_with_its_files_simulates_from_any_folder(tmp_path, monkeypatch):
    """The model source was resolved against the design.json's folder but the scenario
    reference against the working directory: a design moved with its files then simulated
    only from one folder. Both are written relative to the file and resolved against it."""
    import shutil

    from tests_paths import ROOT

    work = tmp_path / "project"
    work.mkdir()
    for name in ("pendulum.py", "pendulum.toml"):
        shutil.copy(ROOT / "examples" / "zoo" / name, work / name)
    monkeypatch.chdir(work)
    assert main(["design", "pendulum.py:make_system", "--config", "pendulum.toml",
                 "--out", "out/design.json"]) == 0  # fmt: skip
    doc = json.loads((work / "out" / "design.json").read_text())
    assert doc["model"]["source"] == "../pendulum.py:make_system"
    assert doc["simulation"]["scenario"] == "../pendulum.py:make_scenario"
    moved = tmp_path / "elsewhere" / "project"
    moved.parent.mkdir()
    shutil.move(work, moved)
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", str(moved / "out" / "design.json"), "--runs", "1", "--horizon", "2",
                 "--workers", "1", "--no-baseline", "--out", str(tmp_path / "sim")]) == 0  # fmt: skip
    assert (tmp_path / "sim" / "metrics.json").is_file()


def test_a_wrong_argument_of_the_python_api_is_named(agv_fuzzy, tmp_path):
    """Wrong types reached deep code and came back as a raw AttributeError or TypeError."""
    import codegen
    import toolbox
    from toolbox.models.agv_lane_change import double_lane_change

    d = Design.from_dict(copy.deepcopy(DOC), agv_fuzzy, "agv", verify=False)
    calls = [
        (lambda: toolbox.fuzzy_model("agv"), "toolbox.fuzzy_model: system must be a StochasticSystem"),
        (lambda: toolbox.design(agv()), "toolbox.design: fm must be a FuzzyModel, got StochasticSystem"),
        (lambda: toolbox.design(agv_fuzzy, {"rho": 1}), "toolbox.design: params must be"),
        (lambda: toolbox.design(agv_fuzzy, log="print"), "log must be callable"),
        (lambda: toolbox.simulate(DOC, double_lane_change()), "toolbox.simulate: design must be a Design"),
        (lambda: toolbox.simulate(d, "lane change"), "toolbox.simulate: scenario must be a Scenario"),
        (lambda: toolbox.simulate(d, double_lane_change(), runs=2.5), "runs must be a whole number"),
        (lambda: toolbox.simulate(d, double_lane_change(), seed=-3), "seed must be a whole number ≥ 0"),
        (lambda: codegen.generate(DOC, tmp_path, dt=1e-3), "codegen.generate: design must be a Design"),
        (lambda: codegen.generate(d, tmp_path, dt="1ms"), "codegen.generate: dt must be a number"),
        (lambda: codegen.generate(d, tmp_path, dt=-1e-3), "the sample time dt must be positive"),
        (lambda: Design.load(AGV_DESIGN, "agv"), "Design.load: model must be a StochasticSystem"),
    ]  # fmt: skip
    for call, message in calls:
        with pytest.raises(ToolboxError, match=message.replace("(", r"\(")):
            call()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="flock")
def test_a_second_writer_into_the_same_folder_is_told_so_and_writes_nothing(tmp_path, capsys):
    """Two `spfs run` into one folder: the second removed the first's live stage as stale, and
    the loser said "the previous artefacts are as they were" although the other had replaced
    them. A set is now staged and moved under a lock on the folder; a second writer is
    refused with that said, and the first's stage and set are left alone."""
    import fcntl
    import os

    from toolbox.artefacts import staged_set

    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    live = out / ".spfs-stage-live"  # the other writer's stage, in use
    live.mkdir()
    fd = os.open(out, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # the other writer
    try:
        with pytest.raises(ToolboxError, match="another process is writing its results there"):
            with staged_set(out) as stage:
                (stage / "metrics.json").write_text('{"new": 1}')
        assert main(["simulate", str(AGV_DESIGN), "--runs", "1", "--horizon", "0.5",
                     "--workers", "1", "--out", str(out)]) == 2  # fmt: skip
        assert "nothing of this run was written into it" in capsys.readouterr().err
    finally:
        os.close(fd)
    assert (out / "metrics.json").read_text() == "{}" and live.is_dir()
    with staged_set(out) as stage:  # once it is done, the next writer proceeds
        (stage / "metrics.json").write_text('{"new": 1}')
    assert (out / "metrics.json").read_text() == '{"new": 1}'
