"""The longest time step the loop can take: Euler on the frozen mean loop.

The simulator and the generated C both advance the loop by explicit Euler steps of Δt
(docs/codegen.md, "Discretisation"). The mean of an Euler–Maruyama step of the loop frozen at a
point is x_{k+1} = (I + Δt(Ã + λÕ))x_k, stable when ``|1 + λ_iΔt| < 1`` for every mode λ_i, that is
``Δt < 2|Re λ_i|/|λ_i|²``. A step above that at any vertex of the design diverges there (a
pendulum's C at a step ten times too long grew without bound), so it is refused before it
runs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import ToolboxError
from toolbox.synthesis.certificate import scheduling_points
from toolbox.synthesis.lower_bound import frozen_loops, frozen_system
from toolbox.synthesis.record import Design

__all__ = ["check_step", "euler_step_limit"]


def euler_step_limit(design: Design) -> tuple[float, complex]:
    """The longest stable Euler step of the loop over the design's vertices, and its mode.

    The loop is frozen at every corner of the scheduling box (the vertex states of Step II),
    with the running observer gains and the start-up ones where the design has them.

    Parameters
    ----------
    design : Design

    Returns
    -------
    limit : float
        ``min_i 2|Re λ_i|/|λ_i|²`` over the modes λ_i of the frozen mean loops (in the model's
        time unit); ``0`` when a frozen loop has a mode with Re λ ≥ 0.
    mode : complex
        The mode that sets it.
    """
    fm, params = design.fuzzy, design.parameters
    points = scheduling_points(fm, design.scheduling)
    rules = augmented_rules(fm, params.leaky_faults, points[:1])
    w = design.certificate_weights(rules)
    schedule = design.schedule()
    phases = (
        [schedule]
        if design.L_start is None
        else [schedule, dataclasses.replace(schedule, L=design.L_start)]
    )
    best, mode = np.inf, complex(0.0)
    for sched in phases:
        for plant, gains in frozen_loops(fm, params.leaky_faults, sched, points):
            lam = np.linalg.eigvals(frozen_system(plant, gains, w)[0])
            size = np.maximum(np.abs(lam), 1e-300)
            limit = np.where(lam.real < 0, 2 * np.abs(lam.real) / size**2, 0.0)
            k = int(np.argmin(limit))
            if limit[k] < best:
                best, mode = float(limit[k]), complex(lam[k])
    return best, mode


def check_step(design: Design, dt: float, what: str) -> None:
    """Refuse a step ``dt`` (in the model's time unit) the loop cannot take
    (:func:`euler_step_limit`).

    Parameters
    ----------
    design : Design
        The design.
    dt : float
        The step, in the model's time unit.
    what : str
        What takes the step, for the message.

    Raises
    ------
    ToolboxError
        Naming the step, the mode that limits it and the longest step that is stable.
    """
    limit, mode = euler_step_limit(design)
    unit = design.system.time_unit
    if not dt < limit:
        raise ToolboxError(
            f"{what}: Δt = {dt:g} {unit} is too long for the loop: its fastest mode λ = "
            f"{mode:.4g} (frozen at a vertex) makes the Euler step diverge (|1 + λΔt| ≥ 1); use "
            f"Δt < {limit:.3g} {unit} (a few times shorter, for accuracy)"
        )
