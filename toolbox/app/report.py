"""``spfs report``: a one-page Markdown summary of a design and, if present, its closed-loop metrics."""

from __future__ import annotations

from pathlib import Path

from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.record import Design

__all__ = ["design_report"]


def _fmt(entry) -> str:
    if not isinstance(entry, dict) or entry.get("mean") is None:
        return "n/a"
    ci = entry.get("ci95")
    return f"{entry['mean']:.4g}" + ("" if ci is None else f" ± {ci:.2g}")


def _observer(params: DesignParameters, gains: dict) -> str:
    """The observer line: Step II's gains, or Kalman gains with their priors and start-up."""
    moved = params.alternations > 0 and params.alternate == "K1+L"
    if params.observer != "kalman":
        return "decisions of Step II (the paper's)" + ("; chosen again by the alternation"
                                                       if moved else "")  # fmt: skip
    k = params.noise
    priors = f"(q_a {k.q_a:g}, q_s {k.q_s:g})"
    text = (f"Kalman {priors} as the alternation's start, then chosen again with K₁ (no "
            "longer Kalman gains)" if moved else f"Kalman, fixed {priors}")  # fmt: skip
    if gains.get("startup") is not None:
        t0, t1 = gains["startup"]
        text += f"; start-up gains (q_s {k.startup_q_s:g}) blended in over [{t0:g}, {t1:g}] s"
    return text


def _certified_by(s2: dict) -> str:
    """What the Step II certificate rests on, in words: the dense vertex LMIs and the Grams."""
    v, g = s2.get("vertex_lmis", {}), s2.get("certificate", {})
    verdict = "hold" if v.get("holds") else "FAIL"
    lmis = (f"{v.get('count')} vertex LMIs checked densely, worst eigenvalue "
            f"{v.get('worst_eigenvalue', float('nan')):.3g}: {verdict}")  # fmt: skip
    if not g:
        return lmis
    grams = "hold" if g.get("holds") else (
        f"{len(g.get('failures', []))} of {g.get('constraints')} miss the residual tolerance "
        f"(max residual {g.get('max_residual', float('nan')):.2g}, min Gram eigenvalue "
        f"{g.get('min_lambda', float('nan')):.2g})"
    )  # fmt: skip
    return f"certified by {lmis}; clique Gram certificates: {grams}"


def _disk(disk) -> str:
    """``q = 50, r = 50`` (the disk |s + q| < r of the observer poles), or ``none``."""
    if disk is None or isinstance(disk, str):
        return "none" if disk is None else disk
    return f"q = {float(disk[0]):.4g}, r = {float(disk[1]):.4g}"


def _relaxed_decay(relaxed: dict | None) -> str:
    """``; at 0.1× the plant-derived decay …`` when Step I had no solution at it."""
    if not relaxed:
        return ""
    return (
        f"; **at {relaxed['factor']:g}× the plant-derived decay** σ = "
        f"{relaxed['plant_derived']:.4g} (no solution there): σ = {relaxed['used']:.4g}"
    )


def _rho_origin(doc: dict) -> str:
    """Where a minimised ρ came from: Step II's minimum, and the recertified loop's."""
    if doc["rho_mode"] != "minimised":
        return ""
    step2 = doc["certificates"]["step2"]
    if step2.get("whole_first"):
        return " (every gain fixed: the loop's minimum with P̄ whole, solved in place of Step II)"
    first = step2.get("recertified_from")
    if first:
        return (f" (the loop recertified with P̄ whole; Step II certified {first['rho']:.4g}, "
                f"its minimum {doc['rho_min']:.4g})")  # fmt: skip
    return f" (Step II's minimum {doc['rho_min']:.4g})"


def _alternation_row(alt: dict | None) -> str:
    """The rounds of gains and P̄ in turn (``diagnostics.alternation``), or nothing."""
    if not alt:
        return ""
    what = "K₁ and L" if alt["gains"] == "K1+L" else "K₁ (L fixed)"
    steps = " → ".join(f"{r:.4g}" for r in alt["rho"])
    return (
        f"\n| alternation | {alt['rounds']} round(s) of {what} for the fixed P̄, then P̄: "
        f"ρ {steps}; stopped: {alt['stopped']} |"
    )


def _lyapunov_row(doc: dict) -> str:
    """Which P̄ the certificate uses (``parameters.lyapunov_structure``)."""
    if "Pte" in doc["lyapunov"]:
        return "full: P̄ on [x̄_r; x̄; e] whole, certifying the loop of fixed gains" + (
            " (recertified)" if doc["certificates"]["step2"].get("recertified_from") else ""
        )
    if "P22" in doc["lyapunov"]:
        return "coupled: diag([[P̄₁, P̄₁₂], [P̄₁₂ᵀ, P̄₂₂]], P̄₃), V couples the reference and the plant"
    return f"diagonal (the paper's (27)): diag(P̄₁, c·P̄₂⁻¹, P̄₃), c = {doc['lyapunov']['c']:.4g}"


def _bound_row(lb: dict | None) -> str:
    """The frozen-point lower bound of ρ and the ratio, or that it was not computed."""
    if not lb:
        return "| lower bound of ρ | not computed (a design made before the bound existed) |"
    pt = ", ".join(f"{v:.3g}" for v in lb["point"])
    row = (f"| lower bound of ρ (frozen points) | {lb['value']:.4g}; ρ / bound = {lb['ratio']:.3g}; "
           f"worst at x = ({pt}), at {lb['frequency_rad_s']:.3g} rad/s, ṽ channel "
           f"{lb['channel']} |")  # fmt: skip
    floor = lb.get("floor")
    if floor is None:
        return row
    if floor["value"] <= 0:
        text = "none: every disturbance shows in the outputs"
    else:
        at = ", ".join(f"{v:.3g}" for v in floor["point"])
        text = (f"{floor['value']:.4g}: no observer and controller does better with these weights "
                f"(disturbances the outputs cannot see, at x = ({at}), "
                f"{floor['frequency_rad_s']:.3g} rad/s)")  # fmt: skip
    return row + f"\n| structural floor of ρ | {text} |"


def _validity_row(v: dict | None, operating_point=None, time_unit: str = "s") -> str:
    """The level set of V in which the certificate holds (:mod:`toolbox.synthesis.validity`).

    With an operating point (a plant in deviation coordinates) the bounds and semi-axes are
    deviations from it, and the row says so with x*."""
    if not v:
        return "| set of validity | not computed (a design made before it existed) |"
    if v["level"] <= 0:
        return f"| set of validity | none: {v['binding']} |"
    axes = ", ".join(f"{k} within ±{a:.3g}" for k, a in v["semi_axes"].items())
    if operating_point is not None:  # the plant was shifted: these are deviations from x*
        at = ", ".join(f"{k} = {x:.4g}" for k, x in zip(operating_point.state_names,
                                                         operating_point.x, strict=True))  # fmt: skip
        axes += f"; deviations from the operating point {at}"
        if operating_point.rate is not None:  # a trim: the frame moves
            moving = ", ".join(f"{k} at {r:.4g}/{time_unit}" for k, r in zip(
                operating_point.state_names, operating_point.rate, strict=True) if r)  # fmt: skip
            axes += f", a frame moving with {moving}"
    commands = "".join(
        f"; command {k} in [{u['range'][0]:.4g}, {u['range'][1]:.4g}]: feedback part up to "
        f"±{u['max_feedback_in_set']:.3g} in the set, ±{u['reference_reserve']:.3g} left to the "
        "reference feedforward" for k, u in (v.get("inputs") or {}).items())  # fmt: skip
    floor = ("" if not v.get("floor_horizon") else
             f"; the noise floor alone uses it in {v['floor_horizon']:.4g} {time_unit}")  # fmt: skip
    return (
        f"| set of validity | V ≤ {v['level']:.4g}, limited by {v['binding']} ({axes}){commands}; "
        f"E V stays below it for ∫‖ṽ‖² ≤ {v['disturbance_energy']:.3g} from x̃₀ = 0{floor} |"
    )


def _noise_floor_row(floor: dict | None) -> str:
    """What ρ bounds when the plant has additive noise (``diagnostics.noise_floor``)."""
    if not floor:
        return ""
    return (f"\n| noise floor | additive noise h(0) = {floor['diffusion']}, o(0) = {floor['jump']}: "
            f"ρ bounds {floor['bound']}, with c₀ = {floor['c0']:.4g} per "
            f"{floor.get('time_unit', 'time unit')} |")  # fmt: skip


def _memberships_row(m: dict | None) -> str:
    """Whether the certificate covers the loop that runs (:mod:`toolbox.synthesis.mismatch`)."""
    if not m:
        return ("| loop certified | plant and observer at one point (a design made before the "
                "mismatch was certified): **not** the loop that runs |")  # fmt: skip
    if not m.get("covers_running_loop"):
        return ("| loop certified | plant and observer at one point (memberships = 'shared'): "
                "**not** the loop that runs, which schedules the observer on x̂ |")  # fmt: skip
    inputs = m.get("inputs") or {}
    field = "f(x) + g(x)u − f(x̂) − g(x̂)u" if inputs else "f(x) − f(x̂)"
    ranges = "".join(f"; {k} ∈ [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in inputs.items())
    return (f"| loop certified | the loop that runs: plant at x, observer and controller at x̂; "
            f"{field} in the Jacobian box of the {m['source']} model{ranges}, "
            f"{len(m['channels'])} uncertain entries |")  # fmt: skip


def _treatment(params: dict, ver: dict, modes: dict | None = None) -> str:
    """``matched, leak [1.0, 0.95], compensation residual 0`` (older designs: the leak), and
    how long each leaked fault model remembers a constant fault."""
    from toolbox.synthesis.resolve import fault_memory

    text = f"{params.get('fault_treatment', 'leak')}, leak {params.get('fault_leak')}"
    if ver.get("compensation_residual") is not None:
        text += f", compensation residual {ver['compensation_residual']:.2g}"
    for kind, mode in (modes or {}).items():
        memory = fault_memory(mode)
        if memory is not None:
            text += (f"; the {kind} fault model forgets a constant fault with time constant "
                     f"{memory:.3g}: **slower {kind} faults are not estimated**")  # fmt: skip
    return text


def _exits_text(exits: dict | None) -> str:
    """`` Left the region: proposed 2 runs (first at 3.1 s) …`` or nothing."""
    if not exits:
        return ""
    parts = []
    for loop, kinds in exits.items():
        for kind, e in (kinds or {}).items():
            if e["runs"]:
                parts.append(f"{loop} {e['runs']} run(s) {kind.replace('_', ' ')} (first at "
                             f"{e['first_time_s']:.3g} s)")  # fmt: skip
    return (" Stopped: " + "; ".join(parts) + ".") if parts else " No run left the region."


def _input_exits_text(exits: dict | None) -> str:
    """`` Outside the input range: proposed u in 1 run(s) (first at 2.1 s).`` or nothing."""
    parts = []
    for loop, per_input in (exits or {}).items():
        for name, e in (per_input or {}).items():
            if e["runs"]:
                parts.append(f"{loop} {name} in {e['runs']} run(s) (first at "
                             f"{e['first_time_s']:.3g} s)")  # fmt: skip
    if parts:
        return " Command outside its declared range: " + "; ".join(parts) + "."
    return " Every command stayed in its declared range." if exits and any(exits.values()) else ""


def _baseline_text(m: dict) -> str:
    """How many baseline runs completed, or why there was no baseline."""
    skipped = (m.get("baseline_design") or {}).get("skipped")
    if skipped:
        return f"no baseline ({skipped})"
    done = m["completed_runs"]["baseline"]
    return "no baseline (not asked for)" if done is None else f"baseline {done}"


def _metrics_section(m: dict, figures: list[Path], base: Path) -> list[str]:
    lines = [
        "## Closed loop",
        "",
        f"{m['runs']} Monte Carlo runs, seed {m['seed']}; completed: proposed "
        f"{m['completed_runs']['proposed']}, {_baseline_text(m)}. "
        f"Mean ± 95% half-width; RMS over t ∈ {m['window_s']} s.{_exits_text(m.get('left_region'))}"
        f"{_input_exits_text(m.get('left_input_range'))}",
        "",
        "| figure | proposed | baseline |",
        "|---|---|---|",
    ]
    p, b = m["proposed"], m.get("baseline") or {}
    for key, val in p.items():
        if key == "state_estimation_rmse":
            continue
        if key == "per_state":  # one row per tracked state and figure
            for state, stats in val.items():
                theirs = (b.get("per_state") or {}).get(state, {})
                lines += [f"| {stat} tracking error of {state} | {_fmt(stats.get(stat))} | "
                          f"{_fmt(theirs.get(stat))} |" for stat in ("rms", "max", "mean")]  # fmt: skip
        elif isinstance(val, dict):
            lines.append(f"| {key} | {_fmt(val)} | {_fmt(b.get(key))} |")
    est = ", ".join(f"{k} {_fmt(v)}" for k, v in p.get("state_estimation_rmse", {}).items())
    a = m["attenuation"]
    lines += [
        "",
        f"State estimation RMSE: {est}.",
        "",
        f"Empirical attenuation {a['empirical']:.4g} against the guaranteed ρ = {a['rho']:.4g} "
        f"({a['definition'].split('. ')[0]}).",
        "",
    ]
    for fig in figures:
        rel = fig.relative_to(base) if fig.is_relative_to(base) else fig
        lines.append(f"![{fig.stem}]({rel.as_posix()})")
    return lines


def _loaded_row(design: Design) -> str:
    """What loading checked again (:attr:`Design.loaded`), or that this design is fresh."""
    chk = design.loaded
    if chk is None:
        return "| checked again on load | no: made in this process, not read from a file |"
    bound = "" if chk.lower_bound is None else f"; ρ ≥ its lower bound {chk.lower_bound:.4g}"
    vertex = chk.vertex_lmis
    return (
        f"| checked again on load | digest intact; P̄ ≻ 0 (smallest eigenvalue "
        f"{chk.min_lyapunov_eigenvalue:.3g}){bound}; Step II's {vertex.count} vertex LMIs "
        f"at the recorded decisions: largest eigenvalue {vertex.worst_eigenvalue:.3g} < 0; "
        f"(30) at the first {chk.samples} of its points: max eigenvalue "
        f"{chk.max_eigenvalue:.3g} (tolerance {chk.tolerance:.2g}) → holds |"
    )


def design_report(design: Design, metrics: dict | None = None, figures: list[Path] | None = None,
                  base: Path | None = None) -> str:  # fmt: skip
    """The report text.

    Parameters
    ----------
    design : Design
    metrics : dict, optional
        A metrics.json of a campaign of this design.
    figures : list of Path, optional
        PNG files to embed, linked relative to ``base``.
    base : Path, optional
        The directory the figure links are relative to.

    Returns
    -------
    str
        Markdown.
    """
    doc = design.to_dict()
    mdl, ver = doc["model"], doc["verification"]
    s1, s2 = doc["certificates"]["step1"], doc["certificates"]["step2"]
    poles = doc["diagnostics"].get("observer_poles", {})
    params = doc["parameters"]
    lines = [
        f"# Design report: {mdl['name']}",
        "",
        f"Model `{mdl.get('source', mdl['name'])}`, hash `{mdl['hash'][:16]}`; "
        f"{mdl['mode']} fuzzy model with {mdl['rules']} rules; states {', '.join(mdl['states'])}.",
        "",
        "## Certificates",
        "",
        "| item | value |",
        "|---|---|",
        f"| ρ ({doc['rho_mode']}) | {doc['rho']:.4g}"
        + _rho_origin(doc)
        + f"; vertex LMIs {'hold' if s2.get('vertex_lmis', {}).get('holds') else 'FAIL'} "
        "(Step II row) |" + _noise_floor_row(doc.get("diagnostics", {}).get("noise_floor")),
        _bound_row(doc.get("diagnostics", {}).get("lower_bound")),
        _memberships_row(doc.get("diagnostics", {}).get("memberships")),
        _validity_row(
            doc.get("diagnostics", {}).get("validity"),
            design.fuzzy.system.operating_point,
            design.fuzzy.system.time_unit,
        ),
        f"| Lyapunov matrix of Step II | {_lyapunov_row(doc)} |"
        + _alternation_row(doc.get("diagnostics", {}).get("alternation")),
        f"| gains | {doc['gains']['mode']}, {len(doc['gains']['K1'])} coefficient sets |",
        f"| observer gains | {_observer(design.parameters, doc['gains'])} |",
        f"| fault treatment | {_treatment(params, ver, doc.get('diagnostics', {}).get('fault_modes'))} |",
        f"| Step I | {s1['status']}, worst vertex eigenvalue "
        f"{doc['certificates']['step1_worst_vertex_eigenvalue']:.3g}, {s1['solve_seconds']:.1f} s"
        + _relaxed_decay(doc.get("diagnostics", {}).get("step1_decay_relaxed"))
        + " |",
        f"| Step II | solver {s2.get('solver_status', s2['status'])} ({s2['status']}), "
        f"{s2['solve_seconds']:.1f} s; {_certified_by(s2)} |",
        f"| sampled check of (30) | max eigenvalue {ver['max_eigenvalue']:.3g} at "
        f"{ver['samples']} points (tolerance {ver['tolerance']:.2g}): "
        f"{'holds' if ver['holds'] else 'FAILS'} |",
        _loaded_row(design),
        f"| observer poles (blended, sampled) | slowest Re {poles.get('max_real', float('nan')):.3g}, "
        f"fastest {poles.get('max_modulus', float('nan')):.3g}, disk {_disk(params.get('observer_disk'))} |",
        f"| total design time | {doc['timings_seconds'].get('total', float('nan')):.1f} s |",
        "",
    ]
    if metrics is not None:
        lines += _metrics_section(metrics, figures or [], base or Path("."))
    return "\n".join(lines) + "\n"
