"""Command-line interface: ``spfs`` (also ``python -m toolbox``)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from pathlib import Path

from toolbox.errors import USER_ERRORS, ToolboxError
from toolbox.progress import progress_to
from toolbox.version import __version__

__all__ = ["main"]


def _scale(text: str) -> float | str:
    """``--scales`` entries: a positive number, or ``free``."""
    if text == "free":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"a scale is a positive number or 'free', got {text!r}"
        ) from None


def _load_system(ref: str):
    from toolbox.model.loading import load_system

    return load_system(ref)


def _builtin_design_file(system: str) -> Path | None:
    """A built-in model's own design file (the AGV's), used when no --config is given."""
    from toolbox.app.workflow import AGV_DESIGN_FILE

    return AGV_DESIGN_FILE if system == "agv" else None


def _design_source(doc: dict) -> str:
    return doc["model"].get("source", doc["model"]["name"])


def _output_dir(path, flag: str = "--out") -> Path:
    """An output directory that exists and can be written, checked before any work starts."""
    import tempfile

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ToolboxError(f"{flag} {p} is a file, not a directory: give a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".spfs-write-test-"):
            pass
    except OSError as exc:
        raise ToolboxError(
            f"{flag} {p} cannot be written ({exc.strerror or exc}): choose another place"
        ) from exc
    return p


def _output_file(path, flag: str = "--out") -> Path:
    """An output file whose directory can be written, checked before any work starts."""
    p = Path(path)
    if p.is_dir():
        raise ToolboxError(
            f"{flag} {p} is a directory: give a file name (e.g. {p / 'design.json'})"
        )
    _output_dir(p.parent, flag)
    return p


def _cmd_model(args) -> int:
    if args.out:
        _output_file(args.out)
    from toolbox.app.model_report import build_model_stage, model_summary, write_model_json

    system = _load_system(args.system)
    stage = build_model_stage(system, mode=args.mode, reduction=args.reduction, log=_log)
    print(model_summary(stage))
    if args.out:
        path = write_model_json(stage, args.out)
        print(f"\nwrote {path}")
    return 0


def _cmd_design(args) -> int:
    from dataclasses import replace

    from toolbox.app.config import DesignConfig, load_config
    from toolbox.synthesis.parameters import MINIMISE

    _output_file(args.out)
    system = _load_system(args.system)
    config = args.config or _builtin_design_file(args.system)
    if config:
        cfg = load_config(config)
        params, mode, reduction, simulation = (
            cfg.parameters, cfg.mode, cfg.reduction, cfg.simulation,
        )  # fmt: skip
    else:  # the defaults of an empty design file
        cfg = DesignConfig(path=Path("design.toml"))
        params, mode, reduction, simulation = cfg.parameters, cfg.mode, cfg.reduction, None
    options: dict = {}
    if args.min_rho:
        options["rho"] = MINIMISE
    elif args.rho is not None:
        options["rho"] = args.rho
    for flag, key in (("gains", "gain_scheduling"), ("samples", "verification_samples"),
                      ("margin", "margin"), ("memberships", "memberships"),
                      ("scaling", "scaling")):  # fmt: skip
        if getattr(args, flag) is not None:
            options[key] = getattr(args, flag)
    if args.scales:
        options["scales"] = tuple(args.scales)
    if args.observer_disk is not None and args.no_observer_disk:
        raise ToolboxError("--observer-disk and --no-observer-disk exclude each other")
    if args.observer_disk is not None:
        options["observer_disk"] = tuple(args.observer_disk)
    if args.no_observer_disk:
        options["observer_disk"] = None
    params = replace(params, **options)
    mode = args.mode or mode
    reduction = args.reduction or reduction
    source = args.system if ".py:" not in args.system else _absolute_ref(args.system)
    d = _design_and_write(_fuzzy(system, mode, reduction), source, params, simulation, args.out)
    path = Path(args.out)
    how = "minimised" if params.prescribed_rho is None else "prescribed"
    print(
        f"design verified: ρ = {d.rho:.4g} ({how}), "
        f"sampled check max eigenvalue {d.check.max_eigenvalue:.3e} at {d.check.samples} points, "
        f"{d.timings['total']:.1f} s"
    )
    print(f"wrote {path}")
    return 0


def _fuzzy(system, mode: str, reduction: str):
    from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model

    _log(f"[design] building the {mode} fuzzy model of {system.name} ...")
    return polynomial_fuzzy_model(system, mode=mode, reduction=reduction)


def _design_and_write(fm, source, params, simulation, out):
    """Run the design on a fuzzy model and write design.json; returns the Design."""
    from toolbox.app.workflow import scenario_noise
    from toolbox.model.loading import model_file_sha256
    from toolbox.synthesis.design import design

    d = design(fm, scenario_noise(params, source, simulation), log=_log)
    d.source, d.simulation, d.source_sha256 = source, simulation, model_file_sha256(source)
    d.save(out)
    return d


def _load_design(path):
    """A design.json with the plant it names (its hash checked): the file is read once."""
    from toolbox.errors import SchemaError
    from toolbox.model.loading import model_file_sha256
    from toolbox.synthesis.record import Design

    doc = Design.read(path)
    source = _design_source(doc)
    recorded, now = doc["model"].get("source_sha256"), model_file_sha256(source)
    if now is not None and recorded != now:  # never run a model file the design was not made from
        raise SchemaError(
            f"{path}: the model file {source.rsplit(':', 1)[0]} "
            + ("is not the one the design was made from (its content hash differs)"
               if recorded else "has no recorded content hash in this design")
            + "; redesign with `spfs design` or `spfs run --redesign`"
        )  # fmt: skip
    return Design.from_dict(doc, _load_system(source), where=str(path))


def _absolute_ref(ref: str) -> str:
    target, func = ref.rsplit(":", 1)
    return f"{Path(target).resolve()}:{func}"


def _cmd_simulate(args) -> int:
    from toolbox.app.pipeline import ProgressBars, simulate_and_write
    from toolbox.app.workflow import scenario_for

    _output_dir(args.out)
    d = _load_design(args.design)
    sim = d.simulation or {}
    runs = _positive_runs(args.runs if args.runs is not None else sim.get("runs", 50))
    seed = _seed(args.seed if args.seed is not None else sim.get("seed", 2024))
    with _executor(args.workers, args.scheduler) as executor, ProgressBars() as bars:
        result = simulate_and_write(
            d, args.design, scenario_for(d, args.horizon), runs, seed, args.out, log=_log,
            progress=bars, baseline=not args.no_baseline, executor=executor,
        )  # fmt: skip
    print(_metrics_summary(result.metrics()))
    return 0


def _positive_runs(runs: int) -> int:
    """The Monte Carlo run count, checked before any worker starts."""
    from toolbox.simulation.monte_carlo import MAX_RUNS

    if runs < 1:
        raise ToolboxError(f"--runs must be ≥ 1, got {runs}")
    if runs > MAX_RUNS:
        raise ToolboxError(f"--runs must be at most {MAX_RUNS}, got {runs}")
    return runs


def _seed(seed) -> int:
    """The root seed, checked before any worker starts (SeedSequence takes seeds ≥ 0)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ToolboxError(f"--seed must be a whole number ≥ 0, got {seed!r}")
    return seed


@contextlib.contextmanager
def _executor(workers: int | None, scheduler: str | None):
    """Local processes (default), a Dask cluster (``--scheduler``), or in-process (``--workers 1``)."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError as exc:
            raise ToolboxError(
                "--scheduler needs the dask extra: pip install 'spfs-toolbox[dask]'"
            ) from exc
        with Client(scheduler) as client:
            _log(f"[simulate] runs on the Dask cluster at {scheduler}")
            yield client.get_executor()
        return
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ToolboxError(f"--workers must be ≥ 1, got {workers}")
    if workers == 1:
        yield None
        return
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_signals)
    _log(f"[simulate] runs on {workers} local processes")
    try:
        yield pool
    except BaseException:  # Ctrl-C or an error: stop the workers now, not after their jobs
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _metrics_summary(m: dict) -> str:
    def fmt(entry):
        if entry is None or entry["mean"] is None:
            return "n/a"
        ci = entry["ci95"]
        return f"{entry['mean']:.4g}" + ("" if ci is None else f" ± {ci:.2g}")

    lines = [f"closed loop over {m['runs']} runs (seed {m['seed']}), mean ± 95% half-width:"]
    for loop in ("proposed", "baseline"):
        if m.get(loop):
            stats = [k for k, v in m[loop].items() if isinstance(v, dict) and "mean" in v]
            stats = [k for k in stats if k not in ("fa_rmse", "fs_rmse")]
            lines.append(f"  {loop:<9} " + ", ".join(f"{k} {fmt(m[loop][k])}" for k in stats))
    p = m["proposed"]
    lines.append(f"  faults    fa_rmse {fmt(p['fa_rmse'])}, fs_rmse {fmt(p['fs_rmse'])}")
    a = m["attenuation"]
    emp = "n/a" if a["empirical"] is None else f"{a['empirical']:.4g}"
    lines.append(
        f"  attenuation: empirical {emp} (see metrics.json for its definition), ρ {a['rho']:.4g}"
    )
    return "\n".join(lines)


def _cmd_codegen(args) -> int:
    _output_dir(args.out)
    d = _load_design(args.design)
    dt = args.dt if args.dt is not None else _scenario_step(d)
    print(_codegen(d, args.out, dt, check=not args.no_check))
    return 0


def _scenario_step(design) -> float:
    """The simulation step of the design's scenario: the deployment runs the same Euler step."""
    from toolbox.app.workflow import scenario_for

    try:
        return scenario_for(design).dt
    except ToolboxError as exc:
        raise ToolboxError(f"codegen: {exc}; or give the sample time with --dt") from exc


def _codegen(design, out, dt: float, check: bool = True) -> str:
    """Emit the C deployment, compiled and compared with Python before it is moved into place."""
    import codegen

    _log(f"[codegen] emitting C99 for {design.system.name} (Δt = {dt:g} s) into {out} ...")
    return codegen.generate(design, out, dt=dt, check=check, log=_log).summary()


def _cmd_report(args) -> int:
    import json

    from toolbox.app.report import design_report
    from toolbox.artefacts import atomic_write_text
    from toolbox.errors import SchemaError

    design_path = Path(args.design)
    out = _output_file(args.out) if args.out else design_path.parent / "report.md"
    design = _load_design(design_path)
    metrics_path = Path(args.metrics) if args.metrics else design_path.parent / "metrics.json"
    metrics, figures = None, []
    if metrics_path.exists():
        try:
            metrics = json.loads(metrics_path.read_text())
        except json.JSONDecodeError as exc:
            raise SchemaError(f"{metrics_path}: not valid JSON ({exc})") from exc
        if metrics.get("schema") != "spfs.metrics":
            raise SchemaError(f"{metrics_path}: expected schema 'spfs.metrics'")
        made_by = (metrics.get("design") or {}).get("digest")
        if made_by != design.digest:  # a set from another run: never report them as one
            raise SchemaError(
                f"{metrics_path} is not of {design_path}: "
                + (
                    "it records no design digest (an older toolbox wrote it)"
                    if made_by is None
                    else f"it was simulated with the design of digest {made_by[:12]}…, this one "
                    f"is {design.digest[:12]}…"
                )
                + "; run `spfs simulate` (or `spfs run`) again"
            )
        figures = _figures_of(metrics, metrics_path.parent / "figures")
    elif args.metrics:
        raise ToolboxError(f"metrics file {metrics_path} does not exist")
    text = design_report(design, metrics, figures, base=out.parent)
    atomic_write_text(out, text)
    print(text)
    print(f"wrote {out}")
    return 0


def _figures_of(metrics: dict, folder: Path) -> list[Path]:
    """The figures a metrics.json lists, each checked against its recorded SHA-256."""
    import hashlib

    from toolbox.errors import SchemaError

    listed = metrics.get("figures")
    if listed is None:  # written before figures were listed
        return sorted(folder.glob("*.png"))
    for name, digest in listed.items():
        path = folder / name
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            raise SchemaError(f"{path} is missing or is not the figure metrics.json was written "
                              "with; rerun `spfs simulate`")  # fmt: skip
    return [folder / name for name in listed]


def _cmd_run(args) -> int:
    return _run_workflow(args.system, args.config, args)


def _cmd_agv(args) -> int:
    from toolbox.app.workflow import AGV_DESIGN_FILE

    return _run_workflow("agv", AGV_DESIGN_FILE, args)


def _run_workflow(ref: str, config_path, args) -> int:
    """Model → design (or reuse) → Monte Carlo, figures, metrics → C checked against Python.

    One fuzzy model, one Design: every stage takes the objects the previous one made.
    """
    from toolbox.app.config import load_config
    from toolbox.app.model_report import build_model_stage, model_summary, write_model_json
    from toolbox.app.pipeline import ProgressBars, simulate_and_write
    from toolbox.app.workflow import reusable_design, scenario_for

    out = _output_dir(args.out)
    system = _load_system(ref)
    cfg = load_config(config_path)
    source = ref if ".py:" not in ref else _absolute_ref(ref)
    _log(f"[run] 1/4 model: {system.name} → {cfg.mode} fuzzy model, Lipschitz constants, PBH")
    stage = build_model_stage(system, mode=cfg.mode, reduction=cfg.reduction, log=_log,
                              compare_reductions=False)  # fmt: skip
    print(model_summary(stage))
    print(f"\nwrote {write_model_json(stage, out / 'model.json')}")
    design_path = out / "design.json"
    d = None if args.redesign else reusable_design(design_path, stage.fuzzy, cfg.parameters,
                                                   source, cfg.simulation)  # fmt: skip
    if d is not None:
        _log(f"[run] 2/4 design: reusing {design_path} (same model, fuzzy model and design "
             "parameters; --redesign to redo)")  # fmt: skip
        from toolbox.model.loading import model_file_sha256

        sha = model_file_sha256(source)
        if (d.simulation or {}) != (cfg.simulation or {}) or (d.source, d.source_sha256) != (
            source,
            sha,
        ):  # same design: record this run's simulation settings and model file
            _log(
                f"[run]   simulation settings and model file of this run recorded in {design_path}"
            )
            d.simulation, d.source, d.source_sha256 = cfg.simulation, source, sha
            d.save(design_path)
    else:
        _log(f"[run] 2/4 design: two-step SOS design from {Path(config_path).name} ...")
        d = _design_and_write(stage.fuzzy, source, cfg.parameters, cfg.simulation, design_path)
        print(f"design verified: ρ = {d.rho:.4g}; wrote {design_path}")
    sim = d.simulation or {}
    runs = _positive_runs(args.runs if args.runs is not None else sim.get("runs", 50))
    seed = _seed(args.seed if args.seed is not None else sim.get("seed", 2024))
    scenario = scenario_for(d, args.horizon)
    base = not getattr(args, "no_baseline", False)
    _log(f"[run] 3/4 simulation: {runs} Monte Carlo runs, proposed"
         + (" and baseline ..." if base else " (no baseline) ..."))  # fmt: skip
    with _executor(None, None) as executor, ProgressBars() as bars:
        result = simulate_and_write(
            d, design_path, scenario, runs, seed, out, log=_log, progress=bars, executor=executor,
            baseline=base,
        )  # fmt: skip
    print(_metrics_summary(result.metrics()))
    _log("[run] 4/4 C code: observer, reference model and controller ...")
    print(_codegen(d, out / "generated", scenario.dt))
    return 0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``spfs``.

    Returns
    -------
    argparse.ArgumentParser
    """
    from toolbox.fuzzy.fuzzy_model import DEFAULT_MODE, DEFAULT_REDUCTION
    from toolbox.synthesis.parameters import DesignParameters

    defaults = DesignParameters()  # the one source of the defaults the help states
    p = argparse.ArgumentParser(
        prog="spfs",
        description=(
            "Robust H∞ observer-based fault-tolerant tracking control of stochastic polynomial "
            "fuzzy systems: model → gains → simulation → C."
        ),
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("model", help="derive and check the polynomial fuzzy model of a plant")
    m.add_argument("system", help="built-in model (agv) or path/to/model.py:function")
    m.add_argument(
        "--mode", choices=("sector", "operating-points"), default=DEFAULT_MODE,
        help=f"exact sector model, or the paper's operating points (default {DEFAULT_MODE})",
    )  # fmt: skip
    m.add_argument(
        "--reduction", choices=("auto", "simplex", "box"), default=DEFAULT_REDUCTION,
        help="sector mode: one simplex per group of atoms, 2^p rules (box), or the one with "
        f"fewer rules (auto) (default {DEFAULT_REDUCTION})",
    )  # fmt: skip
    m.add_argument("--out", help="write model.json here")
    m.set_defaults(func=_cmd_model)
    d = sub.add_parser("design", help="two-step SOS design of the observer-based controller")
    d.add_argument("system", help="built-in model (agv) or path/to/model.py:function")
    d.add_argument("--config", help="design file (design.toml, docs/design-toml.md; default: "
                   "the built-in model's own, else every default)")  # fmt: skip
    group = d.add_mutually_exclusive_group()
    group.add_argument(
        "--rho", type=float, help="prescribed ρ (default: the config's, or minimised)"
    )
    group.add_argument("--min-rho", action="store_true", help="minimise ρ instead")
    d.add_argument("--out", default="results/design.json", help="design.json path")
    d.add_argument("--mode", choices=("sector", "operating-points"),
                   help=f"fuzzy model (default: the config's, or {DEFAULT_MODE})")  # fmt: skip
    d.add_argument("--reduction", choices=("auto", "simplex", "box"),
                   help=f"sector reduction (default: the config's, or {DEFAULT_REDUCTION})")  # fmt: skip
    d.add_argument("--gains", choices=("auto", "pdc", "common", "scheduled"),
                   help=f"gains (default: the config's, or {defaults.gain_scheduling})")  # fmt: skip
    d.add_argument("--memberships", choices=("independent", "shared"),
                   help="certify the loop that runs, plant at x and observer at x̂ (default: "
                   f"the config's, or {defaults.memberships}), or give both one point")  # fmt: skip
    d.add_argument("--scaling", choices=("auto", "none"),
                   help="solve Steps I and II in coordinates normalised from the plant (default: "
                   f"the config's, or {defaults.scaling}), or in the plant's own units")  # fmt: skip
    d.add_argument(
        "--scales",
        type=_scale,
        nargs="+",
        help="values of the scale c to try, or 'free': c a decision variable (the default)",
    )
    d.add_argument("--samples", type=int, help="points of the sampled check (default: the "
                   f"config's, or {defaults.verification_samples})")  # fmt: skip
    d.add_argument("--margin", type=float, help="ε: every vertex matrix ⪯ −εI (default: the "
                   f"config's, or {defaults.margin:g})")  # fmt: skip
    d.add_argument(
        "--observer-disk", type=float, nargs=2, metavar=("Q", "R"),
        help="vertex observer poles in the disk |s + Q| < R, in 1/s (default: the config's, or "
        "Q = R = 15/τ from the plant's time scale τ)",
    )  # fmt: skip
    d.add_argument(
        "--no-observer-disk", action="store_true",
        help="leave the observer gain free (min-ρ then makes it ~1e6 on the AGV)",
    )  # fmt: skip
    d.set_defaults(func=_cmd_design)

    s = sub.add_parser("simulate", help="Monte Carlo closed-loop simulation of a design.json")
    s.add_argument("design", help="design.json written by `spfs design`")
    s.add_argument("--runs", type=int, help="Monte Carlo runs (default: the design's, or 50)")
    s.add_argument("--seed", type=int, help="root seed (default: the design's, or 2024)")
    s.add_argument("--out", default="results", help="output directory (default: results/)")
    s.add_argument("--horizon", type=float, help="final time in s (default: the scenario's)")
    s.add_argument("--no-baseline", action="store_true", help="skip the baseline comparison")
    s.add_argument("--workers", type=int,
                   help="local worker processes (default: one per core; 1 runs in-process)")  # fmt: skip
    s.add_argument("--scheduler", help="address of a Dask scheduler (needs the dask extra)")
    s.set_defaults(func=_cmd_simulate)

    g = sub.add_parser(
        "codegen", help="emit standalone C for a design.json, checked against Python"
    )
    g.add_argument("design", help="design.json written by `spfs design`")
    g.add_argument("--out", default="generated", help="output directory (default: generated/)")
    g.add_argument("--dt", type=float,
                   help="sample time in s (default: the step of the design's scenario)")  # fmt: skip
    g.add_argument("--no-check", action="store_true", help="do not compile and compare with Python")
    g.set_defaults(func=_cmd_codegen)

    rp = sub.add_parser("report", help="one-page Markdown summary of a design and its metrics")
    rp.add_argument("design", help="design.json")
    rp.add_argument("--metrics", help="metrics.json (default: next to the design, if present)")
    rp.add_argument("--out", help="report path (default: report.md next to the design)")
    rp.set_defaults(func=_cmd_report)

    w = sub.add_parser("run", help="the whole workflow for a model file and its design file")
    w.add_argument("system", help="built-in model (agv) or path/to/model.py:function")
    w.add_argument("--config", required=True, help="design file (design.toml)")
    a = sub.add_parser("agv", help="the AGV pipeline of the paper (`run` with its design file)")
    for q in (w, a):
        q.add_argument("--out", default="results", help="output directory (default: results/)")
        q.add_argument("--runs", type=int, help="Monte Carlo runs (default: the design file's)")
        q.add_argument("--seed", type=int, help="root seed (default: the design file's)")
        q.add_argument("--horizon", type=float, help="final time in s (default: the scenario's)")
        q.add_argument(
            "--redesign", action="store_true", help="design again even if design.json matches"
        )
        q.add_argument("--no-baseline", action="store_true", help="skip the baseline comparison")
    w.set_defaults(func=_cmd_run)
    a.set_defaults(func=_cmd_agv)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler's stop): handled as a Ctrl-C is, so the same clean-up runs
    (solver child ended, worker processes ended, nothing partial written)."""


#: The signals received while a command runs (the first decides the exit code).
_RECEIVED: list[int] = []


def _on_signal(signum, _frame) -> None:
    _RECEIVED.append(signum)
    raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt


@contextlib.contextmanager
def _signals_as_interrupts():
    """While a command runs, SIGTERM raises :class:`Terminated` and SIGINT KeyboardInterrupt
    in the main thread, and both are remembered: an interrupt that lands inside native code
    (a CasADi call, a C extension's import) can come out as another exception."""
    _RECEIVED.clear()
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, _on_signal)}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not if ignored
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _on_signal)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _worker_signals() -> None:
    """A simulation worker forked from the CLI: SIGTERM ends it at once (the parent's handler,
    inherited by the fork, would raise inside the worker's job), and a Ctrl-C to the process
    group is the parent's to handle (it ends the workers), not a traceback of each worker."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stopped(terminated: bool) -> int:
    how, code = ("terminated (SIGTERM)", 143) if terminated else ("interrupted", 130)
    print(
        f"spfs: {how}; artefacts are written whole or not at all, so nothing is partial",
        file=sys.stderr,
    )
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code.

    Parameters
    ----------
    argv : list[str], optional
        The arguments after ``spfs``; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        0 on success, 2 for a user's mistake, 130/143 when interrupted or terminated.
    """
    with _signals_as_interrupts():
        try:
            args = build_parser().parse_args(argv)
            with progress_to(_log):  # every stage's progress lines, on stderr
                return int(args.func(args) or 0)
        except KeyboardInterrupt as exc:
            return _stopped(isinstance(exc, Terminated))
        except Exception as exc:
            if _RECEIVED:  # the interrupt surfaced as another error inside native code
                return _stopped(_RECEIVED[0] == signal.SIGTERM)
            if isinstance(exc, USER_ERRORS):
                print(f"spfs: error: {exc}", file=sys.stderr)
                return 2
            if isinstance(exc, OSError):  # a full disk, a vanished directory: no traceback
                where = f" ({exc.filename})" if exc.filename else ""
                print(f"spfs: error: {exc.strerror or exc}{where}; the previous artefacts are "
                      "as they were", file=sys.stderr)  # fmt: skip
                return 2
            raise


def run() -> None:
    """The ``spfs`` command (and ``python -m toolbox``): :func:`main`, then exit with its code.

    Once the command has finished, a signal that arrives while the interpreter shuts down
    does not change the code: a Ctrl-C there exited −2 (SIGINT re-raised by Python), a SIGTERM
    −15, after every artefact had been written (found by benchmarks/interrupt_trials.py).
    """
    code = main()
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
    sys.exit(code)
