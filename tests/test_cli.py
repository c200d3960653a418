"""The spfs command and model.json."""

from __future__ import annotations

import inspect
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import default_sigint
from processes import alive, descendants
from tests_paths import AGV_DESIGN
from tests_paths import AGV_HINF_TOML as HINF_TOML

from toolbox.app.cli import main
from toolbox.app.model_report import MODEL_SCHEMA, load_model_json
from toolbox.artefacts import atomic_write_json, load_artefact
from toolbox.errors import SchemaError


def test_model_command_writes_valid_json(tmp_path, capsys):
    out = tmp_path / "model.json"
    assert main(["model", "agv", "--reduction", "simplex", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "18 rules" in text and "L_poi" in text and "not reachable from u" in text
    assert "matched compensation (the default): 18/18 rules with (A, B) stabilisable" in text
    data = load_model_json(out)
    assert data["schema"] == MODEL_SCHEMA and data["fuzzy"]["n_rules"] == 18
    assert data["lipschitz"]["o"]["upper"] == pytest.approx(0.1)
    assert data["exactness"]["drift"]["max_relative_error"] <= 1e-9


def test_operating_point_mode_from_cli(capsys):
    assert main(["model", "agv", "--mode", "operating-points"]) == 0
    assert "4 rules" in capsys.readouterr().out


def test_unknown_model_is_a_clean_error(capsys):
    assert main(["model", "boat"]) == 2
    assert "model reference 'boat' is neither a built-in model" in capsys.readouterr().err


def test_python_dash_m_and_agv_pipeline(tmp_path):
    """The pipeline, reusing the committed design (its model hash matches), on a short
    horizon: model.json, metrics.json, the ten figures, and the C code checked against
    Python."""
    shutil.copy(AGV_DESIGN, tmp_path / "design.json")
    res = subprocess.run(
        [sys.executable, "-m", "toolbox", "agv", "--out", str(tmp_path), "--runs", "3",
         "--horizon", "4"],
        capture_output=True,
        text=True,
        check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "reusing" in res.stderr and "100%|" in res.stderr  # tqdm progress bar
    assert "local processes" in res.stderr
    assert "C against Python, max relative error" in res.stdout
    assert (tmp_path / "model.json").exists()
    assert (tmp_path / "generated" / "agv_ftc.c").exists()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["schema"] == "spfs.metrics" and metrics["runs"] == 3
    assert metrics["completed_runs"] == {"proposed": 3, "baseline": 3}
    figures = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert len(figures) == 10 and all(f.endswith(".png") for f in figures)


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
    assert "model reference 'boat' is neither a built-in model" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["design", "agv", "--rho", "1.2", "--min-rho"])  # mutually exclusive
    assert main(["design", "agv", "--observer-disk", "50", "-1"]) == 2
    assert "observer_disk must be (q, r) with q, r > 0" in capsys.readouterr().err
    assert main(["design", "agv", "--observer-disk", "5", "5", "--no-observer-disk"]) == 2
    assert "exclude each other" in capsys.readouterr().err


def test_agv_design_from_scratch(tmp_path, capsys):
    """The paper's route (design_hinf.toml: the paper's 4-rule model, gains scheduled on Vy, Vθ,
    c a decision variable, observer disk (50, 50)): Step I, Step II with minimised ρ, its loop
    certified again with P̄ whole to within 2× of the loop's lower bound, certificates, the
    sampled check at 10⁴ points, and every vertex observer pole inside the disk."""
    from toolbox.augmented.vertices import augmented_rules, corner_states
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
    from toolbox.models.agv import agv
    from toolbox.synthesis.parameters import DesignParameters
    from toolbox.synthesis.record import Design

    out = tmp_path / "design.json"
    assert main(["design", "agv", "--config", str(HINF_TOML), "--out", str(out)]) == 0
    data = Design.read(out)
    assert data["verification"]["holds"] and data["verification"]["samples"] >= 10_000
    assert data["certificates"]["step2"]["vertex_lmis"]["holds"]
    assert data["certificates"]["step1"]["certificate"]["holds"]
    assert np.isfinite(data["rho"]) and data["rho"] > 0
    bound = data["diagnostics"]["lower_bound"]
    assert bound["value"] <= data["rho"] <= 2 * bound["value"], (
        bound
    )  # the tight-certificate target
    assert data["certificates"]["step2"]["recertified_from"]["rho"] > data["rho"]
    assert data["gains"]["mode"] == "scheduled"
    assert np.shape(data["gains"]["K1"]) == (4, 2, 12) and np.shape(data["gains"]["L"]) == (
        4,
        12,
        3,
    )
    fm = polynomial_fuzzy_model(agv(), mode="operating-points")
    corners = np.asarray(data["scheduling"]["corners"])
    rules = augmented_rules(
        fm,
        DesignParameters.from_dict(data["parameters"]).leaky_faults,
        corner_states(fm, data["scheduling"]["variables"], corners),
    )
    L = data["gains"]["L"]
    for i in range(fm.n_rules):
        for c in range(corners.shape[0]):
            eig = np.linalg.eigvals(rules.A[i, c] - L[c] @ rules.C[i, c])
            assert np.all(np.abs(eig + 50.0) < 50.0), (i, c, eig)
    assert data["diagnostics"]["observer_poles"]["max_real"] < 0
    assert "design verified" in capsys.readouterr().out


def test_simulate_command_and_its_input_errors(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "none.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["simulate", str(AGV_DESIGN), "--runs", "0", "--out", str(tmp_path)]) == 2
    assert "--runs must be ≥ 1" in capsys.readouterr().err
    assert main(["simulate", str(AGV_DESIGN), "--workers", "0", "--out", str(tmp_path)]) == 2
    assert "--workers must be ≥ 1" in capsys.readouterr().err
    args = ["simulate", str(AGV_DESIGN), "--runs", "2", "--horizon", "1", "--no-baseline"]
    assert main([*args, "--seed", "7", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "closed loop over 2 runs (seed 7)" in captured.out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["baseline"] is None and metrics["seed"] == 7
    assert metrics["proposed"]["fa_rmse"]["runs"] == 2
    report = tmp_path / "report.md"
    args = ["report", str(AGV_DESIGN), "--metrics", str(tmp_path / "metrics.json")]
    assert main([*args, "--out", str(report)]) == 0
    text = report.read_text()
    doc = json.loads(AGV_DESIGN.read_text())
    assert "# Design report: agv" in text and f"| ρ ({doc['rho_mode']}) | {doc['rho']:.4g}" in text
    assert (
        "| observer gains | Kalman, fixed (q_a 0.0001, q_s 0.1); start-up gains (q_s 0.01) "
        "blended in over [2, 5] s |" in text
    )
    assert "## Closed loop" in text and "![fig1_path](figures/fig1_path.png)" in text
    assert "| fault treatment | matched, leak [1.0, 0.95], compensation residual" in text
    lb = doc["diagnostics"]["lower_bound"]
    assert (
        f"| lower bound of ρ (frozen points) | {lb['value']:.4g}; ρ / bound = {lb['ratio']:.3g};"
        in text
    )
    floor = lb["floor"]
    assert 0 < floor["value"] <= lb["value"]
    assert f"| structural floor of ρ | {floor['value']:.4g}: no observer and controller" in text
    assert main(["report", str(AGV_DESIGN), "--metrics", str(tmp_path / "none.json")]) == 2


def test_codegen_command_and_its_input_errors(tmp_path, capsys):
    assert main(["codegen", str(AGV_DESIGN), "--out", str(tmp_path), "--dt", "-1"]) == 2
    assert "dt must be positive" in capsys.readouterr().err
    assert main(["codegen", str(AGV_DESIGN), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "C against Python" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "agv_ftc.c", "agv_ftc.h", "agv_ftc_kernels.c", "agv_ftc_kernels.h",
    ]  # fmt: skip


def test_version_and_help_texts(capsys):
    from toolbox import __version__

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"spfs {__version__}"
    with pytest.raises(SystemExit):
        main(["model", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "operating points (default sector)" in text and "(default auto)" in text


def test_every_subcommand_states_the_same_defaults(capsys):
    """`spfs model` built box models, `spfs design` operating-point ones and `spfs agv` simplex
    ones; the --gains help named 'scheduled' while the code used another. One source now."""
    from toolbox.app.config import DesignConfig
    from toolbox.fuzzy.fuzzy_model import DEFAULT_MODE, DEFAULT_REDUCTION, polynomial_fuzzy_model
    from toolbox.synthesis.parameters import DesignParameters

    cfg = DesignConfig(path=Path("design.toml"))
    assert (cfg.mode, cfg.reduction) == (DEFAULT_MODE, DEFAULT_REDUCTION)
    assert cfg.parameters == DesignParameters()
    kw = inspect.signature(polynomial_fuzzy_model).parameters
    assert (kw["mode"].default, kw["reduction"].default) == (DEFAULT_MODE, DEFAULT_REDUCTION)
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    d = DesignParameters()
    for phrase in (f"or {DEFAULT_MODE})", f"or {DEFAULT_REDUCTION})", f"or {d.gain_scheduling})",
                   f"or {d.verification_samples})", f"or {d.margin:g})", "or minimised)"):  # fmt: skip
        assert phrase in text, phrase


def test_a_design_json_that_is_not_utf8_is_a_clean_error(tmp_path, capsys):
    bad = tmp_path / "design.json"
    bad.write_bytes(b'{"schema": "spfs.design", "x": "\xff\xfe"}')
    for cmd in (["simulate", str(bad)], ["codegen", str(bad)], ["report", str(bad)]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "not UTF-8" in err and "Traceback" not in err, err


def test_report_checks_the_model_hash(tmp_path, capsys):
    """spfs report loads the plant the design names and refuses another model."""
    from toolbox.artefacts import section_digests
    from toolbox.synthesis.record import _digested

    doc = json.loads(AGV_DESIGN.read_text())
    doc["model"]["hash"] = "0" * 64  # a design written for another model, digest and all
    doc["digest"]["sections"] = section_digests(_digested(doc))
    (tmp_path / "design.json").write_text(json.dumps(doc))
    assert main(["report", str(tmp_path / "design.json")]) == 2
    assert "model hash" in capsys.readouterr().err


def test_runs_are_checked_before_any_worker_starts(tmp_path, capsys):
    assert main(["simulate", str(AGV_DESIGN), "--runs", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--runs must be ≥ 1" in err and "local processes" not in err


def test_codegen_without_gcc_writes_nothing(tmp_path, capsys, monkeypatch):
    """Without gcc the check cannot run: the command says so before writing any file (it
    used to leave four unchecked files)."""
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    out = tmp_path / "c"
    assert main(["codegen", str(AGV_DESIGN), "--out", str(out)]) == 2
    assert "gcc" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_json_artefacts_get_the_mode_of_any_other_file(tmp_path):
    """atomic writes through mkstemp gave 0600 while the figures got 0644 (the umask's)."""
    from toolbox.artefacts import atomic_write_json

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    written = atomic_write_json(tmp_path / "a.json", {"a": 1})
    assert (written.stat().st_mode & 0o777) == (plain.stat().st_mode & 0o777)


def test_report_says_what_certifies_rho(tmp_path, capsys):
    """The Step II row says the solver status, the dense vertex LMI check that certifies ρ and
    the clique Gram verdict, with their numbers (the ρ row used to say 'certified' beside an
    'inaccurate' status on another line)."""
    out = tmp_path / "report.md"
    assert main(["report", str(AGV_DESIGN), "--out", str(out), "--metrics", str(AGV_DESIGN)]) == 2
    capsys.readouterr()
    assert main(["report", str(AGV_DESIGN), "--out", str(out)]) == 0
    text = out.read_text()
    s2 = json.loads(AGV_DESIGN.read_text())["certificates"]["step2"]
    row = next(line for line in text.splitlines() if line.startswith("| Step II"))
    assert s2["solver_status"] in row and f"{s2['vertex_lmis']['count']} vertex LMIs" in row
    gram = s2["certificate"]
    assert ("hold" in row) if gram["holds"] else (f"of {gram['constraints']} miss" in row)
    # the default's gains are all fixed: its ρ is minimised with P̄ whole in place of Step II
    assert "Pte" in json.loads(AGV_DESIGN.read_text())["lyapunov"]
    assert "| Lyapunov matrix of Step II | full: P̄ on [x̄_r; x̄; e] whole" in text
    from toolbox.app.report import _lyapunov_row  # the paper's P̄: c rounded, not 16 digits

    assert _lyapunov_row({"lyapunov": {"c": 3.0984217}}).endswith("c = 3.098")
    # the leaked sensor model (0.95) forgets a constant fault: the report says how fast
    modes = json.loads(AGV_DESIGN.read_text())["diagnostics"]["fault_modes"]
    treatment = next(line for line in text.splitlines() if line.startswith("| fault treatment"))
    memory = 1 / abs(modes["sensor"]["slowest_mode_with_leak"])
    assert (
        f"sensor fault model forgets a constant fault with time constant {memory:.3g}" in treatment
    )
    assert "actuator fault model forgets" not in treatment  # exact: integral action
    q, r = json.loads(AGV_DESIGN.read_text())["parameters"]["observer_disk"]
    assert f"disk q = {q:.4g}, r = {r:.4g} |" in text  # not a raw tuple of 16 digits


@pytest.mark.parametrize("command", [["run", "agv", "--config", str(AGV_DESIGN.parent / "design.toml")],
                                     ["agv"], ["simulate", str(AGV_DESIGN)],
                                     ["codegen", str(AGV_DESIGN)]])  # fmt: skip
def test_a_bad_output_location_is_refused_before_any_work(command, tmp_path, capsys):
    """--out naming a file, or a place under a file, is an error at once (it used to surface
    after minutes of design or Monte Carlo as a raw OSError or FileExistsError)."""
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    for out, message in ((a_file, "is a file"), (a_file / "sub", "cannot be written")):
        assert main([*command, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and "[" not in err.split("spfs: error:")[0], err


def test_a_bad_output_file_is_refused_before_the_design(tmp_path, capsys):
    assert main(["design", "agv", "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert main(["model", "agv", "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "marker", "delay"),
    [(["simulate", str(AGV_DESIGN), "--runs", "8"], "[simulate] jobs:", 2.0),  # jobs running
     (["design", "agv", "--config", str(HINF_TOML)], "Step II (33)-(35)", 1.0)],  # in Step II
)  # fmt: skip
def test_ctrl_c_stops_at_once_with_one_line(args, marker, delay, tmp_path):
    """SIGINT to the process group (a terminal's Ctrl-C) during a Monte Carlo or a solve:
    exit 130 within 5 s, one line and no traceback, no partial artefact (a Monte Carlo took
    ~30 s and printed a traceback; a design waited 90 s for the solver). The signal goes
    ``delay`` after the log line that starts that work (a fixed wait of 15 s outlasted the
    whole design on a fast day: Step II's solve is 6 s)."""
    import os
    import signal

    out = tmp_path / "out"
    proc, err = _started(args, out, marker, delay, session=True)
    assert proc.poll() is None, f"ended before the signal: {err()[-2000:]!r}"
    stopped = _signalled(proc, lambda: os.killpg(proc.pid, signal.SIGINT))
    assert proc.returncode == 130, err()[-2000:]
    assert stopped < 5.0, stopped
    assert err().count("spfs: interrupted") == 1 and "Traceback" not in err(), err()[-2000:]
    assert not (out / "metrics.json").exists() and not (out / "figures").exists()
    assert not (out / "design.json").exists()


def _started(args: list[str], out: Path, marker: str, delay: float, session: bool):
    """``spfs ARGS --out …`` started, ``delay`` s after its stderr shows ``marker``; returns
    the process and a function giving its stderr so far."""
    import threading
    import time

    target = out / "design.json" if args[0] == "design" else out
    proc = subprocess.Popen(
        [sys.executable, "-m", "toolbox", *args, "--out", str(target)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=session,
        preexec_fn=default_sigint,
    )  # fmt: skip
    buf = bytearray()
    reader = threading.Thread(target=lambda: [buf.extend(c) for c in iter(
        lambda: proc.stderr.read1(4096), b"")], daemon=True)  # fmt: skip
    reader.start()
    deadline = time.perf_counter() + 300.0
    while marker.encode() not in buf and proc.poll() is None and time.perf_counter() < deadline:
        time.sleep(0.05)
    time.sleep(delay)
    return proc, lambda: bytes(buf).decode(errors="replace")


def _signalled(proc, send) -> float:
    """Seconds from ``send()`` until ``proc`` has exited (and its stderr is read)."""
    import time

    t0 = time.perf_counter()
    send()
    proc.wait(timeout=120)
    stopped = time.perf_counter() - t0
    time.sleep(0.2)  # the reader drains what was left
    return stopped


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize(
    ("args", "marker", "delay"),
    [(["simulate", str(AGV_DESIGN), "--runs", "8"], "[simulate] jobs:", 2.0),  # workers running
     (["design", "agv", "--config", str(HINF_TOML)], "Step II (33)-(35)", 1.0)],  # solver child
)  # fmt: skip
def test_sigterm_to_the_parent_alone_ends_it_its_workers_and_its_solver(
    args, marker, delay, tmp_path
):
    """A job scheduler's SIGTERM goes to the parent only: it exited 143 with no message and
    left the simulation workers running under PID 1. Now: 143 within 5 s, one line, no
    traceback, and no process of its own left."""
    import os
    import signal
    import time

    out = tmp_path / "out"
    proc, err = _started(args, out, marker, delay, session=False)
    below, deadline = set(), time.perf_counter() + 120.0
    while not below and proc.poll() is None and time.perf_counter() < deadline:
        below = descendants(proc.pid)  # the workers, or the solver child once a solve starts
        time.sleep(0.05)
    time.sleep(0.5)
    assert proc.poll() is None, f"ended before the signal: {err()[-2000:]!r}"
    below |= descendants(proc.pid)
    assert below, "no worker or solver process to end"
    stopped = _signalled(proc, lambda: os.kill(proc.pid, signal.SIGTERM))
    assert proc.returncode == 143, err()[-2000:]
    assert stopped < 5.0, stopped
    assert err().count("spfs: terminated (SIGTERM)") == 1 and "Traceback" not in err(), err()[
        -2000:
    ]
    deadline = time.perf_counter() + 5.0
    while any(alive(c) for c in below) and time.perf_counter() < deadline:
        time.sleep(0.1)
    assert not [c for c in below if alive(c)], "processes left behind"
    assert not (out / "metrics.json").exists() and not (out / "design.json").exists()


def _kill_9_when(script: str, marker: Path) -> None:
    """Run ``script`` in a child and SIGKILL it once it has created ``marker`` (mid-write)."""
    import os
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-c", script])
    for _ in range(200):
        if marker.exists():
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def test_kill_9_while_writing_a_set_leaves_the_previous_set(tmp_path):
    """kill -9 in the middle of a staged write: the previous metrics.json and figures stay
    whole; the next write removes the dead stage."""

    from toolbox.artefacts import staged_set

    out, marker = tmp_path / "out", tmp_path / "writing"
    with staged_set(out) as stage:
        (stage / "figures").mkdir()
        (stage / "figures" / "a.png").write_bytes(b"old figure")
        (stage / "metrics.json").write_text("old metrics")
    script = (
        "import time\nfrom pathlib import Path\nfrom toolbox.artefacts import staged_set\n"
        f"with staged_set({str(out)!r}) as s:\n"
        "    (s / 'figures').mkdir()\n    (s / 'figures' / 'a.png').write_bytes(b'new')\n"
        f"    Path({str(marker)!r}).touch()\n    time.sleep(60)\n"
    )
    _kill_9_when(script, marker)
    assert (out / "figures" / "a.png").read_bytes() == b"old figure"
    assert (out / "metrics.json").read_text() == "old metrics"
    assert list(out.glob(".spfs-stage-*"))  # the dead stage, hidden
    with staged_set(out) as stage:
        (stage / "metrics.json").write_text("new metrics")
    assert not list(out.glob(".spfs-stage-*"))
    assert (out / "metrics.json").read_text() == "new metrics"


def test_a_full_disk_leaves_the_previous_design_and_no_temporary(tmp_path, monkeypatch, capsys):
    """ENOSPC while design.json is written: the old file stays whole, no .tmp is left, and the
    command says why in one line."""
    import errno
    import os

    from toolbox import artefacts

    out = tmp_path / "design.json"
    out.write_text("previous")
    real_fsync = os.fsync

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(artefacts.os, "fsync", full)
    with pytest.raises(OSError):
        artefacts.atomic_write_json(out, {"a": 1})
    assert out.read_text() == "previous" and sorted(p.name for p in tmp_path.iterdir()) == [
        "design.json"]  # fmt: skip
    monkeypatch.setattr(artefacts.os, "fsync", real_fsync)
    monkeypatch.setattr("toolbox.app.cli._cmd_model", lambda args: full(0))
    assert main(["model", "agv"]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err


def test_a_truncated_or_corrupted_design_json_is_a_clean_error(tmp_path, capsys):
    text = AGV_DESIGN.read_text()
    for name, body in (
        ("truncated", text[: len(text) // 2]),
        ("corrupted", text.replace('"K1"', '"K9"')),
    ):
        p = tmp_path / f"{name}.json"
        p.write_text(body)
        assert main(["simulate", str(p), "--out", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert ("not valid JSON" in err or "gains are malformed" in err) and "Traceback" not in err


def test_a_read_only_or_killed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    """EROFS at the final rename, and kill -9 in the middle of a write: design.json stays the
    previous one, whole (a read-only place is simulated: root writes through chmod)."""
    import errno

    from toolbox import artefacts

    target = tmp_path / "design.json"
    target.write_text('{"previous": true}')

    def read_only(src, dst):
        raise OSError(errno.EROFS, "Read-only file system", str(dst))

    monkeypatch.setattr(artefacts.os, "replace", read_only)
    with pytest.raises(OSError, match="Read-only"):
        artefacts.atomic_write_json(target, {"new": True})
    monkeypatch.undo()
    assert json.loads(target.read_text()) == {"previous": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["design.json"]
    marker = tmp_path / "writing"
    script = (
        "import os, time\nfrom pathlib import Path\nfrom toolbox import artefacts\n"
        "def slow(fd):\n"
        f"    Path({str(marker)!r}).touch()\n    time.sleep(60)\n"
        "artefacts.os.fsync = slow\n"
        f"artefacts.atomic_write_json({str(target)!r}, {{'new': True}})\n"
    )
    _kill_9_when(script, marker)
    assert json.loads(target.read_text()) == {"previous": True}
    assert list(tmp_path.glob(".design.json.*.tmp"))  # the dead writer's temporary
    artefacts.atomic_write_json(target, {"new": True}, check=lambda p: json.loads(p.read_text()))
    assert json.loads(target.read_text()) == {"new": True}
    assert not list(tmp_path.glob(".design.json.*.tmp"))  # removed by the next write

    def refuse(p):
        raise ValueError("bad document")

    with pytest.raises(ValueError, match="bad document"):
        artefacts.atomic_write_json(target, {"newer": True}, check=refuse)
    assert json.loads(target.read_text()) == {"new": True}


@pytest.mark.parametrize(
    ("signum", "code", "line"),
    [("SIGINT", 130, "spfs: interrupted"), ("SIGTERM", 143, "spfs: terminated")],
)
def test_an_interrupt_inside_native_code_is_still_an_interrupt(signum, code, line, monkeypatch,
                                                               capsys, ctrl_c_raises):  # fmt: skip
    """Found by benchmarks/interrupt_trials.py: a signal that lands inside a CasADi call came
    out of SWIG as NotImplementedError ("Wrong number or type of arguments"), and one inside a
    C extension's import as ImportError ("initialization failed"): exit 1 with a traceback.
    The CLI remembers the signal, so whatever the native code made of it, it is the signal."""
    import os
    import signal
    import time

    from toolbox.app import cli

    def native(_args):
        try:
            os.kill(os.getpid(), getattr(signal, signum))
            time.sleep(5)
        except KeyboardInterrupt:  # what a SWIG wrapper or an extension's init made of it
            raise NotImplementedError(
                "Wrong number or type of arguments for 'Function_call'"
            ) from None
        return 0

    monkeypatch.setattr(cli, "_cmd_report", native)
    assert cli.main(["report", "design.json"]) == code
    err = capsys.readouterr().err
    assert err.count(line) == 1 and "Traceback" not in err and "NotImplementedError" not in err


def test_a_signal_after_the_command_finished_does_not_change_its_exit_code(tmp_path):
    """Found by benchmarks/interrupt_trials.py: a SIGTERM that arrived while the interpreter
    shut down, after every artefact was written, ended the process with −15 (a Ctrl-C with −2).
    `spfs` (toolbox.app.cli:run) keeps the command's own code."""
    script = ("import atexit, os, signal, sys, time\n"
              "atexit.register(lambda: (os.kill(os.getpid(), signal.SIGTERM), time.sleep(0.5)))\n"
              "sys.argv = ['spfs', 'model', 'agv', '--out', sys.argv[1]]\n"
              "from toolbox.app.cli import run\n"
              "run()\n")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path / "model.json")],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert (tmp_path / "model.json").is_file()
