"""Figures 1–9 of Section IV and a Monte Carlo band, as PNG files.

Figures 1–9 show one run (run 0, as the paper shows one realisation); the
band figure shows the mean and the 5–95% band of the lateral offset over all
runs, proposed against baseline.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from toolbox.simulation.campaign import CampaignResult
from toolbox.simulation.metrics import is_planar_vehicle, lateral_offset

__all__ = ["write_figures"]

_STATES = (  # label, unit, ASCII name for file names
    ("X", "m", "X"),
    ("Y", "m", "Y"),
    ("θ", "rad", "theta"),
    ("Vx", "m/s", "Vx"),
    ("Vy", "m/s", "Vy"),
    ("Vθ", "rad/s", "Vtheta"),
)
_COLORS = {
    "reference": "k",
    "proposed": "tab:blue",
    "baseline": "tab:orange",
    "estimate": "tab:red",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path | None, name: str):
    """Write ``fig`` as ``out/name`` and close it (→ the path), or keep it open (``out=None``)."""
    fig.tight_layout()
    if out is None:
        fig.set_label(name)
        return fig
    path = out / name
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def _path_figure(c: CampaignResult, out: Path | None):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 3.6))
    p, b = c.proposed, c.baseline
    ax.plot(p.xr[0, :, 0], p.xr[0, :, 1], color=_COLORS["reference"], lw=1.2, label="reference")
    ax.plot(p.x[0, :, 0], p.x[0, :, 1], color=_COLORS["proposed"], lw=1, label="proposed")
    if b is not None:
        ax.plot(b.x[0, :, 0], b.x[0, :, 1], color=_COLORS["baseline"], lw=1, label="baseline")
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m)")
    ax.set_title("Fig. 1: double lane change, 2-D path (run 0)")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig1_path.png")


def _state_figure(c: CampaignResult, out: Path | None, number: int, rows: tuple[int, int]):
    """Tracking errors x − x_r of two states: proposed on top, the baseline behind it."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    p, b = c.proposed, c.baseline
    for ax, j in zip(axes, rows, strict=True):
        name, unit, _ = _STATES[j]
        if b is not None:
            ax.plot(c.t, b.x[0, :, j] - b.xr[0, :, j], color=_COLORS["baseline"], lw=0.7,
                    alpha=0.6, label="baseline", zorder=1)  # fmt: skip
        ax.plot(c.t, p.x[0, :, j] - p.xr[0, :, j], color=_COLORS["proposed"], lw=1.0,
                label="proposed", zorder=3)  # fmt: skip
        ax.axhline(0.0, color=_COLORS["reference"], lw=0.6, zorder=2)
        ax.set_ylabel(f"{name} − {name}_r ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t (s)")
    names = " and ".join(_STATES[j][0] for j in rows)
    axes[0].set_title(f"Fig. {number}: tracking errors of {names} (run 0)")
    return _save(fig, out, f"fig{number}_{_STATES[rows[0]][2]}_{_STATES[rows[1]][2]}.png")


def _fault_figure(c: CampaignResult, out: Path | None, k1: int):
    """Every fault signal against its estimate, named and in the units the plant declares."""
    plt = _plt()
    sysm = c.design.system
    p = c.proposed
    n = p.x.shape[-1]
    n_fa = c.f_a.shape[1]
    rows = [(c.f_a[:, j], n + j, name) for j, name in enumerate(sysm.actuator_fault_names)]
    rows += [
        (c.f_s[:, j], n + k1 * n_fa + j, name) for j, name in enumerate(sysm.sensor_fault_names)
    ]
    fig, axes = plt.subplots(
        len(rows), 1, figsize=(9, 2.75 * len(rows)), sharex=True, squeeze=False
    )
    for ax, (true, col, name) in zip(axes[:, 0], rows, strict=True):
        ax.plot(c.t, true, color=_COLORS["reference"], lw=1.2, label=f"{name}")
        ax.plot(
            c.t, p.xhat[0, :, col], color=_COLORS["estimate"], lw=0.9, label=f"estimate of {name}"
        )
        ax.set_ylabel(_label(c, name))
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title("Fig. 5: actuator and sensor faults with their estimates (run 0)")
    return _save(fig, out, "fig5_faults.png")


def _control_figure(c: CampaignResult, out: Path | None):
    """Each input in its own row, each loop in its own column: the baseline's chatter cannot
    hide the proposed input."""
    plt = _plt()
    loops = [("proposed", c.proposed)] + ([("baseline", c.baseline)] if c.baseline else [])
    fig, axes = plt.subplots(2, len(loops), figsize=(5 * len(loops) + 1, 5.5), sharex=True,
                             squeeze=False)  # fmt: skip
    labels = (("δ_f", "rad"), ("δ_b", "-"))
    for col, (name, run) in enumerate(loops):
        for j in range(2):
            ax = axes[j, col]
            ax.plot(c.t, run.u[0, :, j], color=_COLORS[name], lw=0.8)
            ax.set_ylabel(f"{labels[j][0]} ({labels[j][1]})")
            ax.grid(alpha=0.3)
        axes[0, col].set_title(f"{name} (RMS {np.sqrt(np.mean(run.u[0] ** 2)):.3g})")
        axes[-1, col].set_xlabel("t (s)")
    fig.suptitle("Fig. 6: control inputs, steering δ_f and brake/acceleration δ_b (run 0)")
    return _save(fig, out, "fig6_control.png")


def _error_figure(c: CampaignResult, out: Path | None, number: int, rows: tuple[int, int]):
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    p = c.proposed
    for ax, j in zip(axes, rows, strict=True):
        name, unit, _ = _STATES[j]
        ax.plot(c.t, p.x[0, :, j] - p.xhat[0, :, j], color=_COLORS["estimate"], lw=0.8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} − est. {name} ({unit})")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    names = " and ".join(_STATES[j][0] for j in rows)
    axes[0].set_title(f"Fig. {number}: estimation errors of {names} (run 0)")
    return _save(
        fig, out, f"fig{number}_estimation_{_STATES[rows[0]][2]}_{_STATES[rows[1]][2]}.png"
    )


def _band_figure(
    c: CampaignResult, out: Path | None, error=None, label: str = "lateral offset (m)",
    state: str | None = None,
):  # fmt: skip
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    loops = [("proposed", c.proposed)] + ([("baseline", c.baseline)] if c.baseline else [])
    lateral = error is None
    error = error or (lambda r: lateral_offset(r.x, r.xr))
    for name, run in loops:
        lat = error(run)
        ok = np.all(np.isfinite(lat), axis=1)
        lat = lat[ok]
        if not ok.any():  # every run stopped: nothing to draw a band from, say so
            ax.plot([], [], color=_COLORS[name], label=f"{name}: no completed run")
            continue
        lo, hi = np.percentile(lat, [5, 95], axis=0)
        ax.fill_between(c.t, lo, hi, color=_COLORS[name], alpha=0.25, lw=0,
                        label=f"{name}: 5–95% band")  # fmt: skip
        ax.plot(c.t, lat.mean(axis=0), color=_COLORS[name], lw=1.2, label=f"{name}: mean")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(label)
    ax.set_title(
        f"{label[:1].upper()}{label[1:]} over {c.runs} Monte Carlo runs: mean and 5–95% band"
    )
    ax.legend(loc="best", ncol=2)
    ax.grid(alpha=0.3)
    safe = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in state or "")
    return _save(fig, out, "mc_lateral_band.png" if lateral else f"mc_tracking_band_{safe}.png")


def _label(c: CampaignResult, text: str, symbol: str | None = None) -> str:
    """``text (unit)`` with the unit the plant declares for ``symbol`` (default: ``text``)."""
    unit = c.design.system.units.get(symbol or text)
    return f"{text} ({unit})" if unit else text


def _generic_figures(c: CampaignResult, out: Path | None, names: list[str], k1: int):
    """States, faults, inputs, estimation errors and a band, for a plant other than the AGV."""
    plt = _plt()
    p, b = c.proposed, c.baseline
    n = len(names)
    paths = []
    for title, fname, draw in (
        ("states against the reference (run 0)", "fig_states.png", "states"),
        ("estimation errors (run 0)", "fig_estimation.png", "errors"),
    ):
        fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n), sharex=True, squeeze=False)
        for j, ax in enumerate(axes[:, 0]):
            if draw == "states":
                ax.plot(c.t, p.xr[0, :, j], color=_COLORS["reference"], lw=1.2,
                        label="reference")  # fmt: skip
                if b is not None:
                    ax.plot(c.t, b.x[0, :, j], color=_COLORS["baseline"], lw=0.8,
                            alpha=0.6, label="baseline", zorder=1)  # fmt: skip
                ax.plot(c.t, p.x[0, :, j], color=_COLORS["proposed"], lw=1.0,
                        label="proposed", zorder=3)  # fmt: skip
                ax.set_ylabel(_label(c, names[j]))
            else:
                ax.plot(c.t, p.x[0, :, j] - p.xhat[0, :, j], color=_COLORS["estimate"], lw=0.8)
                ax.axhline(0.0, color="k", lw=0.5)
                ax.set_ylabel(_label(c, f"{names[j]} − estimate", names[j]))
            ax.grid(alpha=0.3)
        if draw == "states":
            axes[0, 0].legend(loc="best")
        axes[-1, 0].set_xlabel("t (s)")
        axes[0, 0].set_title(title)
        paths.append(_save(fig, out, fname))
    paths.append(_fault_figure(c, out, k1))
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for j in range(p.u.shape[-1]):
        if b is not None:
            ax.plot(c.t, b.u[0, :, j], color=_COLORS["baseline"], lw=0.6, alpha=0.6,
                    label=f"baseline {c.design.system.input_names[j]}", zorder=1)  # fmt: skip
        ax.plot(c.t, p.u[0, :, j], color=_COLORS["proposed"], lw=0.9,
                label=f"proposed {c.design.system.input_names[j]}", zorder=3)  # fmt: skip
    ax.set_xlabel("t (s)")
    ax.set_ylabel(", ".join(_label(c, v) for v in c.design.system.input_names))
    ax.set_title("control input (run 0)")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out, "fig_control.png"))
    for name in c.scenario.tracked_states(names):  # one band per tracked state
        j = names.index(name)
        paths.append(_band_figure(c, out, lambda r, j=j: r.x[..., j] - r.xr[..., j],
                                  _label(c, f"{name} − reference", name), name))  # fmt: skip
    return paths


def physical_campaign(c: CampaignResult) -> CampaignResult:
    """The campaign's states and inputs in physical coordinates: ``x*(t)`` and ``u*`` added
    back for a plant in deviation coordinates (a trim moves, ``x*(t) = x* + ẋ*t``).

    Parameters
    ----------
    c : CampaignResult
        The campaign.

    Returns
    -------
    CampaignResult
        A copy in physical coordinates (the campaign itself when there is no operating point).
    """
    op = c.design.system.operating_point
    if op is None:
        return c
    star = op.state_at(c.t)  # (T, n)
    n = star.shape[1]

    def shift(run):
        if run is None:
            return None
        moved = {k: getattr(run, k).copy() for k in ("x", "xr")}
        for k in ("x", "xr"):
            moved[k][..., :n] += star
        moved["u"] = run.u + np.asarray(op.u, dtype=float)
        xhat = None if run.xhat is None else run.xhat.copy()
        if xhat is not None:
            xhat[..., :n] += star
        return replace(run, **moved, xhat=xhat)

    return replace(
        c,
        proposed=shift(c.proposed),
        baseline=shift(c.baseline),
        proposed_clean=shift(c.proposed_clean),
        baseline_clean=shift(c.baseline_clean),
    )


def write_figures(c: CampaignResult, out: str | Path | None = None) -> list:
    """Figs. 1–9 and the band for the AGV, a generic set otherwise.

    Parameters
    ----------
    c : CampaignResult
    out : path, optional
        Output directory (created): the figures are written there as PNG and
        closed, and their paths returned. Without it nothing is written, and
        the open matplotlib figures are returned (each labelled with its file name).

    Returns
    -------
    list
        Paths when ``out`` is given, else open figures.
    """
    fault_chain_length = c.design.parameters.faults.k + 1
    names = list(c.design.system.state_names)
    c = physical_campaign(c)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
    if not is_planar_vehicle(names):
        return _generic_figures(c, out, names, fault_chain_length)
    paths = [_path_figure(c, out)]
    for number, rows in ((2, (0, 3)), (3, (1, 4)), (4, (2, 5))):
        paths.append(_state_figure(c, out, number, rows))
    paths.append(_fault_figure(c, out, fault_chain_length))
    paths.append(_control_figure(c, out))
    for number, rows in ((7, (0, 3)), (8, (1, 4)), (9, (2, 5))):
        paths.append(_error_figure(c, out, number, rows))
    paths.append(_band_figure(c, out))
    return paths
