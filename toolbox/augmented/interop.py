"""python-control systems of the plant (1) and of the designed observer-based controller.

:func:`plant_iosys` and :func:`controller_iosys` return
:class:`control.NonlinearIOSystem` objects, so ``control.interconnect``,
``control.input_output_response``, ``control.linearize`` (a frozen point of
the loop) and the frequency-domain tools of python-control work on them.

The plant is its mean dynamics: the Wiener term has zero mean and a Poisson
counter of intensity λ adds ``λ·o(x)`` (``E dp = λ dt``), so
``ẋ = f(x) + g(x)u + d_a(x)f_a + λ o(x)`` and ``y = c(x) + d_s(x)f_s``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from toolbox.arguments import checked
from toolbox.augmented.controller import ObserverController
from toolbox.augmented.observer import observer_function
from toolbox.model.system import StochasticSystem

if TYPE_CHECKING:  # python-control imports matplotlib and scipy.signal (3 s): on first use only
    import control

__all__ = ["controller_iosys", "plant_iosys"]


def _call(fn: ca.Function, *args) -> np.ndarray:
    return np.asarray(fn(*args), dtype=float).ravel()


@checked("toolbox.plant_iosys", system="toolbox.load_system(ref) or toolbox.StochasticSystem")
def plant_iosys(system: StochasticSystem, name: str | None = None) -> control.NonlinearIOSystem:
    """The plant (1) as a python-control system: inputs ``[u, f_a, f_s]``, outputs y, states x.

    Parameters
    ----------
    system : StochasticSystem
    name : str, optional
        The system's name in python-control (default: the model's).

    Returns
    -------
    control.NonlinearIOSystem
        Mean dynamics ``ẋ = f + g u + d_a f_a + λ o``; ``y = c + d_s f_s``.
    """
    x, u, fa, fs = system.x, system.u, system.fa, system.fs
    xdot = system.f + ca.mtimes(system.g, u) + system.jump_intensity * system.o
    if fa.numel():
        xdot = xdot + ca.mtimes(system.d_a, fa)
    y = system.c + (ca.mtimes(system.d_s, fs) if fs.numel() else 0)
    w = ca.vertcat(u, fa, fs)
    f_fn = ca.Function("plant_dynamics", [x, w], [xdot])
    h_fn = ca.Function("plant_output", [x, w], [y])
    import control

    return control.nlsys(
        lambda t, xs, ws, params: _call(f_fn, xs, ws),
        lambda t, xs, ws, params: _call(h_fn, xs, ws),
        name=name or system.name,
        states=list(system.state_names),
        inputs=[*system.input_names, *system.actuator_fault_names, *system.sensor_fault_names],
        outputs=[f"y[{k}]" for k in range(system.n_outputs)],
    )


@checked("toolbox.controller_iosys", ctl="a design's controller(): design.controller()")
def controller_iosys(
    ctl: ObserverController, name: str = "controller"
) -> control.NonlinearIOSystem:
    """The observer (10), reference model (12) and controller (14) as one python-control system.

    States ``[x̂ (N), x̄_r (N)]``, inputs ``[y (p), r (n_r)]``, outputs u (m). Time
    enters only through a start-up gain blend, as in the simulator and the C code.

    Parameters
    ----------
    ctl : ObserverController
        :meth:`toolbox.synthesis.record.Design.controller`.
    name : str

    Returns
    -------
    control.NonlinearIOSystem
    """
    sysm = ctl.fuzzy.system
    N, p, m = ctl.n_aug, sysm.n_outputs, sysm.n_inputs
    nr = ctl.reference.B.shape[1]
    xh, xr = ca.SX.sym("xhat", N), ca.SX.sym("xr", N)
    y, r, t = ca.SX.sym("y", p), ca.SX.sym("r", nr), ca.SX.sym("t")
    u = ctl.schedule.control_sx(xh, xr, r)
    obs = observer_function(ctl.fuzzy, ctl.faults, ctl.schedule)(xh, u, y, t)
    dyn = ca.vertcat(obs, ctl.reference.derivative_sx(xr, r))
    z, v = ca.vertcat(xh, xr), ca.vertcat(y, r)
    f_fn = ca.Function("controller_dynamics", [t, z, v], [dyn])
    u_fn = ca.Function("controller_output", [z, v], [u])
    names = list(sysm.state_names) + [f"xbar[{k}]" for k in range(sysm.n_states, N)]
    import control

    return control.nlsys(
        lambda tt, zs, vs, params: _call(f_fn, tt, zs, vs),
        lambda tt, zs, vs, params: _call(u_fn, zs, vs),
        name=name,
        states=[f"{s}_hat" for s in names] + [f"{s}_r" for s in names],
        inputs=[f"y[{k}]" for k in range(p)] + [f"r[{k}]" for k in range(nr)],
        outputs=list(sysm.input_names) if m else [],
    )
