"""Command-line interface: ``spfs`` (also ``python -m toolbox``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import ToolboxError

__all__ = ["main"]

_MODELS = {"agv": "toolbox.models.agv:agv"}
_PENDING = (
    "design inside this pipeline (run `spfs design agv --min-rho` on its own)",
    "simulation and figures",
    "C code generation",
)


def _load_system(name: str):
    if name not in _MODELS:
        raise ToolboxError(f"unknown model '{name}'; built-in models: {', '.join(_MODELS)}")
    module, func = _MODELS[name].split(":")
    import importlib

    return getattr(importlib.import_module(module), func)()


def _cmd_model(args) -> int:
    from .model_report import build_model_stage, model_summary, write_model_json

    system = _load_system(args.system)
    stage = build_model_stage(system, mode=args.mode, reduction=args.reduction, log=_log)
    print(model_summary(stage))
    if args.out:
        path = write_model_json(stage, args.out)
        print(f"\nwrote {path}")
    return 0


def _cmd_design(args) -> int:
    from .design import design, write_design_json
    from .design_parameters import DesignParameters
    from .fuzzy_model import polynomial_fuzzy_model

    system = _load_system(args.system)
    _log(f"[design] building the {args.mode} fuzzy model of {system.name} ...")
    fm = polynomial_fuzzy_model(system, mode=args.mode, reduction=args.reduction)
    options = {"rho": None if args.min_rho else args.rho, "gain_scheduling": args.gains}
    if args.scales:
        options["scales"] = tuple(args.scales)
    if args.samples is not None:
        options["verification_samples"] = args.samples
    if args.margin is not None:
        options["margin"] = args.margin
    if args.observer_disk is not None:
        options["observer_disk"] = tuple(args.observer_disk)
    d = design(fm, DesignParameters(**options), log=_log)
    path = write_design_json(d, args.out)
    print(
        f"design verified: ρ = {d.rho:.4g} ({'minimised' if args.min_rho else 'prescribed'}), "
        f"sampled check max eigenvalue {d.check.max_eigenvalue:.3e} at {d.check.samples} points, "
        f"{d.timings['total']:.1f} s"
    )
    print(f"wrote {path}")
    return 0


def _cmd_agv(args) -> int:
    from .model_report import build_model_stage, model_summary, write_model_json

    out = Path(args.out)
    system = _load_system("agv")
    stage = build_model_stage(system, mode="sector", reduction="simplex", log=_log)
    print(model_summary(stage))
    path = write_model_json(stage, out / "model.json")
    print(f"\nwrote {path}")
    print("\nPipeline stages not implemented yet: " + "; ".join(_PENDING) + ".")
    print(
        "The model stage above ran completely; the remaining stages will follow in later releases."
    )
    return 0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``spfs``."""
    p = argparse.ArgumentParser(
        prog="spfs",
        description=(
            "Robust H∞ observer-based fault-tolerant tracking control of stochastic polynomial "
            "fuzzy systems: model → gains → simulation → C."
        ),
    )
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("model", help="derive and check the polynomial fuzzy model of a plant")
    m.add_argument("system", help=f"built-in model ({', '.join(_MODELS)})")
    m.add_argument("--mode", choices=("sector", "operating-points"), default="sector")
    m.add_argument(
        "--reduction",
        choices=("box", "simplex"),
        default="box",
        help="sector mode: 2^p rules (box, default) or one simplex per group of atoms",
    )
    m.add_argument("--out", help="write model.json here")
    m.set_defaults(func=_cmd_model)
    d = sub.add_parser("design", help="two-step SOS design of the observer-based controller")
    d.add_argument("system", help=f"built-in model ({', '.join(_MODELS)})")
    group = d.add_mutually_exclusive_group()
    group.add_argument("--rho", type=float, default=1.2, help="prescribed ρ (default 1.2)")
    group.add_argument("--min-rho", action="store_true", help="minimise ρ instead")
    d.add_argument("--out", default="results/design.json", help="design.json path")
    d.add_argument("--mode", choices=("sector", "operating-points"), default="operating-points")
    d.add_argument("--reduction", choices=("box", "simplex"), default="simplex")
    d.add_argument("--gains", choices=("pdc", "common", "scheduled"), default="scheduled")
    d.add_argument("--scales", type=float, nargs="+", help="values of the scale c to try")
    d.add_argument("--samples", type=int, help="points of the sampled check (default 10000)")
    d.add_argument("--margin", type=float, help="ε: every vertex matrix ⪯ −εI (default 1e-3)")
    d.add_argument(
        "--observer-disk", type=float, nargs=2, metavar=("Q", "R"),
        help="observer poles in the disk |s + Q| < R (bounds the observer bandwidth)",
    )  # fmt: skip
    d.set_defaults(func=_cmd_design)

    a = sub.add_parser("agv", help="run the AGV pipeline of the paper")
    a.add_argument("--out", default="results", help="output directory (default: results/)")
    a.set_defaults(func=_cmd_agv)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ToolboxError as exc:
        print(f"spfs: error: {exc}", file=sys.stderr)
        return 2
