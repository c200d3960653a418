"""The CasADi kernels of the deployed controller, built from a :class:`~toolbox.synthesis.record.Design`.

One step of the deployment is the Python simulator's Euler step
(:func:`toolbox.simulation.sde.simulate_sde`), in the same order:

1. ``u_k = K₁(x̂_k)(x̂_k − x̄_{r,k}) + K₂x̄_{r,k} + K₃r_k``     controller (14), feedforward
2. ``x̂_{k+1} = x̂_k + Δt·f_obs(x̂_k, u_k, y_k, t_k)``         observer (10), t_k = kΔt
3. ``x̄_{r,k+1} = x̄_{r,k} + Δt·(Ā_r x̄_{r,k} + B̄_r r_k)``      reference model (12)

with the memberships of (3), premises clamped to the modelling region. The
observer sees t_k only through an optional start-up gain blend
(:class:`toolbox.augmented.gains.GainSchedule`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.observer import observer_function
from toolbox.augmented.reference import ReferenceModel
from toolbox.errors import ToolboxError
from toolbox.synthesis.record import Design

__all__ = ["Kernels", "build_kernels", "flop_count", "physical_offsets"]


@dataclass
class Kernels:
    """CasADi functions of one deployment and the sizes the C API needs.

    Attributes
    ----------
    functions : dict of str to ca.Function
        ``membership, control, observer_step, reference_step, step``.
    sizes : dict of str to int
        ``nx, n_aug, nu, ny, nr, rules``.
    dt : float
    schedule : GainSchedule
    reference : ReferenceModel
    physical : dict of str to ndarray or None
        For a design in deviation coordinates, the offsets of the physical API
        (:func:`physical_offsets`); None otherwise.
    contract : dict of str to ndarray
        The C input contract (:func:`input_contract`): ``x_lo, x_hi`` (nx) and ``u_lo, u_hi``
        (nu), ±inf where nothing is declared.
    """

    functions: dict[str, ca.Function]
    sizes: dict[str, int]
    dt: float
    schedule: GainSchedule
    reference: ReferenceModel
    physical: dict[str, np.ndarray] | None = None
    contract: dict[str, np.ndarray] | None = None


def build_kernels(design: Design, dt: float, prefix: str) -> Kernels:
    """Build the kernels of a design for a sample time ``dt``.

    Parameters
    ----------
    design : Design
        The design; its :meth:`~toolbox.synthesis.record.Design.controller` is used.
    dt : float
        Sample time of the deployed loop (s).
    prefix : str
        C name prefix of the kernels.

    Returns
    -------
    Kernels
        The observer, controller, reference and membership functions.
    """
    ctl = design.controller()
    fm, schedule, ref = ctl.fuzzy, ctl.schedule, ctl.reference
    sysm = fm.system
    n, m, p = sysm.n_states, sysm.n_inputs, sysm.n_outputs
    N = ctl.n_aug
    nr = ref.B.shape[1]
    x = ca.SX.sym("x", n)
    xh, xr = ca.SX.sym("xhat", N), ca.SX.sym("xr", N)
    u, y, r = ca.SX.sym("u", m), ca.SX.sym("y", p), ca.SX.sym("r", nr)
    t = ca.SX.sym("t")
    rhs = observer_function(fm, ctl.faults, schedule)
    control = schedule.control_sx(xh, xr, r)
    obs_next = xh + dt * rhs(xh, u, y, t)
    ref_next = xr + dt * (ca.mtimes(ca.DM(ref.A), xr) + ca.mtimes(ca.DM(ref.B), r))
    u_k = control
    step_out = [u_k, ca.substitute(obs_next, u, u_k), ref_next]
    functions = {
        "membership": ca.Function(f"{prefix}membership", [x], [fm.membership_sx(x)], ["x"], ["h"]),
        "control": ca.Function(f"{prefix}control", [xh, xr, r], [control], ["xhat", "xr", "r"],
                               ["u"]),
        "observer_step": ca.Function(
            f"{prefix}observer_step", [xh, u, y, t], [obs_next], ["xhat", "u", "y", "t"],
            ["xhat_next"],
        ),
        "reference_step": ca.Function(
            f"{prefix}reference_step", [xr, r], [ref_next], ["xr", "r"], ["xr_next"]
        ),
        "step": ca.Function(
            f"{prefix}step", [xh, xr, y, r, t], step_out, ["xhat", "xr", "y", "r", "t"],
            ["u", "xhat_next", "xr_next"],
        ),
    }  # fmt: skip
    sizes = {"nx": n, "n_aug": N, "nu": m, "ny": p, "nr": nr, "rules": fm.n_rules}
    return Kernels(
        functions,
        sizes,
        float(dt),
        schedule,
        ref,
        physical_offsets(sysm, ref),
        input_contract(design),
    )


def input_contract(design: Design) -> dict[str, np.ndarray]:
    """Where the deployed loop is covered by the design: the estimate's box and the command's.

    ``x_lo, x_hi``: the region of the fuzzy model (where it is exact) with the scheduling box
    of the gains (where Step II's vertex conditions hold), on each plant state, ±inf where
    neither bounds it; ``u_lo, u_hi``: the model's declared input ranges (``input_bounds``),
    ±inf where none is declared. In the design's own coordinates (deviations for a shifted
    plant), as the C state is. A sample outside them is flagged by the C step, never clipped.

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    dict[str, ndarray]
        ``x_lo, x_hi, u_lo, u_hi``.
    """
    sysm = design.system
    bounds = {**dict(sysm.region.bounds), **design.scheduling_box}
    x = np.array([bounds.get(nm, (-np.inf, np.inf)) for nm in sysm.state_names], dtype=float)
    declared = dict(sysm.input_bounds.bounds)
    u = np.array(
        [declared.get(nm, (-np.inf, np.inf)) for nm in sysm.input_names], dtype=float
    ).reshape(-1, 2)
    return {"x_lo": x[:, 0], "x_hi": x[:, 1], "u_lo": u[:, 0], "u_hi": u[:, 1]}


def physical_offsets(system, reference: ReferenceModel) -> dict[str, np.ndarray] | None:
    """Offsets between physical signals and the deviation coordinates a design works in.

    A plant shifted by :func:`toolbox.model.operating_point.deviation_model` is designed
    for ``δx = x − x*``, ``δu = u − u*``, ``δy = y − y*``. Its reference model (11) runs
    on ``δx_r = x_r − x*``; the physical reference model ``ẋ_r = A_r x_r + B_r r`` with
    the same A_r, B_r then needs ``δr = r + B_r⁻¹A_r x*``. About a trim the offsets move,
    ``x*(t) = x* + ẋ*t``, ``y*(t) = y* + ẏ*t``, and ``δr = r + B_r⁻¹(A_r x*(t) − ẋ*)``.

    Parameters
    ----------
    system : StochasticSystem
        The plant.
    reference : ReferenceModel
        The reference model (11) of the design.

    Returns
    -------
    dict or None
        ``x, u, y, r``: x*, u*, y* and ``B_r⁻¹(A_r x* − ẋ*)`` at t = 0, and their rates
        ``x_rate, y_rate, r_rate`` (zero for an equilibrium); None for a plant without an
        operating point.

    Raises
    ------
    ToolboxError
        When B_r is singular, so that no physical reference input exists.
    """
    op = system.operating_point
    if op is None:
        return None
    n = system.n_states
    A_r, B_r = reference.A[:n, :n], reference.B[:n, :]
    if B_r.shape[0] != B_r.shape[1] or np.linalg.matrix_rank(B_r) < n:
        raise ToolboxError(
            f"codegen: the physical API of a deviation design needs an invertible B_r; "
            f"B_r has shape {B_r.shape} and rank {np.linalg.matrix_rank(B_r)}"
        )
    x = np.asarray(op.x, dtype=float)
    rate = np.zeros(n) if op.rate is None else np.asarray(op.rate, dtype=float)
    y_rate = np.zeros_like(op.y) if op.output_rate is None else np.asarray(op.output_rate)
    return {"x": x, "u": np.asarray(op.u, dtype=float), "y": np.asarray(op.y, dtype=float),
            "r": np.linalg.solve(B_r, A_r @ x - rate), "x_rate": rate,
            "y_rate": np.asarray(y_rate, dtype=float),
            "r_rate": np.linalg.solve(B_r, A_r @ rate)}  # fmt: skip


def flop_count(fn: ca.Function) -> dict[str, int]:
    """Operation counts of an SX function: arithmetic operations and all instructions.

    Parameters
    ----------
    fn : ca.Function
        The function.

    Returns
    -------
    dict[str, int]
        ``{"instructions": …, "flops": …}``, flops the arithmetic operations.
    """
    from casadi import OP_ASSIGN, OP_CONST, OP_INPUT, OP_OUTPUT, OP_PARAMETER

    skip = {OP_ASSIGN, OP_CONST, OP_INPUT, OP_OUTPUT, OP_PARAMETER}
    ops = [fn.instruction_id(k) for k in range(fn.n_instructions())]
    return {"instructions": len(ops), "flops": int(np.sum([op not in skip for op in ops]))}
