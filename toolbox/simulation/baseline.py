"""The baseline of Section IV: a deterministic fuzzy tracking controller fed with the raw measurement.

The paper compares with the sampled-data output-feedback tracking scheme of
its reference [39], designed for the deterministic polynomial fuzzy system and
fed with the measurement "without signal data processing, e.g., noise
reduction or compensation of sensor fault signal", sampled at the simulation
step. Its gains are not printed, so this module is a stand-in designed the
same way as the proposed Step I, but without what the proposed method adds:

* the deterministic fuzzy model (rules × scheduling corners) only: no Wiener or
  Poisson term in the decay condition, no fault model, no observer;
* Step I's LMI (32) with the performance block of (30) on the plant states:
  ``u = K(x̃)(x̃ − x_r)``, with the same weights Q_T, R and decay σ;
* ``x̃`` is the raw sampled measurement: the measured states are replaced by
  y (noise and sensor fault included), the others are taken from the plant.

For the AGV, y holds X, Y, θ only, and a static feedback of positions alone
cannot stabilise the longitudinal channel (Ẋ = Vx, V̇x has no damping term), so
the stand-in is given the three velocities as well, without noise. That
favours the baseline: it is documented in ``docs/simulation.md``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from toolbox.augmented.gains import GainSchedule
from toolbox.augmented.reference import ReferenceModel
from toolbox.augmented.vertices import (
    AugmentedRules,
    augmented_rules,
    corner_states,
    scheduling_box,
    scheduling_corners,
    scheduling_variables,
)
from toolbox.errors import ToolboxError
from toolbox.fuzzy.fuzzy_model import FuzzyModel
from toolbox.progress import quiet, reports_progress
from toolbox.simulation.loop import CompiledFields, StochasticPlant
from toolbox.simulation.time_loop import FIELD_INPUTS, FIELD_OUTPUTS
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import resolve_gain_scheduling, resolve_time_scale
from toolbox.synthesis.step1 import Step1Result, solve_step1

logger = logging.getLogger(__name__)

__all__ = ["BaselineDesign", "OutputFeedbackLoop", "design_baseline", "measured_indices"]


@dataclass
class BaselineDesign:
    """The baseline's gains ``K_g`` (G, m, n) with their schedule and the Step I record."""

    schedule: GainSchedule
    step1: Step1Result


def _plant_rules(rules: AugmentedRules) -> AugmentedRules:
    n = rules.n
    zeros = np.zeros_like(rules.A[..., :n, :n])
    return AugmentedRules(
        rules.A[..., :n, :n], rules.B[..., :n, :], rules.C[..., :n], zeros, zeros, n, 0, 0
    )


@reports_progress
def design_baseline(
    fm: FuzzyModel,
    params: DesignParameters | None = None,
    log: Callable[[str], None] | None = print,
) -> BaselineDesign:
    """Design the baseline tracking gains by SOS on the deterministic fuzzy model.

    The LMI is (32) with the performance block of (30) restricted to the
    plant states (:func:`toolbox.synthesis.conditions.step1_performance_matrix`), with
    κ = σ (``params.step1_decay``): no stochastic compensation term.

    Parameters
    ----------
    fm : FuzzyModel
    params : DesignParameters, optional
        In the model's time unit, as a design has them (``Design.parameters``); rates and
        times left at ``"plant"`` are taken from the plant's time scale, as ``design()`` does.
        Numbers are not converted again from seconds.
    log : callable or None
        Receives each progress line (:mod:`toolbox.progress`); None keeps it quiet.

    Returns
    -------
    BaselineDesign

    Raises
    ------
    InfeasibleDesignError, SolverFailureError, UnverifiedDesignError
        As :func:`toolbox.synthesis.step1.solve_step1`.
    """
    params = params or DesignParameters()
    sysm = fm.system
    with quiet():  # "plant" as design() takes it
        params = resolve_time_scale(fm, params)[0]
        params = resolve_gain_scheduling(fm, params)[0]
    n = sysm.n_states
    variables = scheduling_variables(fm)
    corners = scheduling_corners(variables, scheduling_box(fm, params.scheduling_bounds))
    points = corner_states(fm, variables, corners)
    rules = _plant_rules(
        augmented_rules(fm, params.faults, points)
    )  # the plant block: no fault model
    mats = params.matrices(n, n, sysm.n_inputs, 0, 0)
    lam, vec = np.linalg.eigh(mats["Q_T"])
    performance = {
        "Q_half": vec * np.sqrt(np.clip(lam, 0.0, None)),
        "R": mats["R"],
        "DD": np.zeros((n, n)),
    }
    logger.info("[baseline] deterministic SOS tracking design (32) on the plant states ...")
    s1 = solve_step1(  # the comparison design as it was: memberships shared, not certified
        rules, params.step1_decay, params.gain_scheduling, params.margin, params.backend_step1,
        performance=performance, memberships="shared",
    )  # fmt: skip
    logger.info(
        f"[baseline] {s1.summary['status']}, worst vertex eigenvalue "
        f"{s1.worst_vertex_eigenvalue:.2e}, max |K| {np.abs(s1.K1).max():.3g}"
    )
    zero_l = np.zeros((s1.K1.shape[0], n, sysm.n_outputs))
    schedule = GainSchedule(
        params.gain_scheduling, s1.K1, np.zeros_like(s1.K1), zero_l, fm, variables, corners
    )
    return BaselineDesign(schedule, s1)


def measured_indices(system) -> np.ndarray:
    """The state index each output measures, when ``c(x)`` selects states (as the AGV's does).

    Parameters
    ----------
    system : StochasticSystem
        The plant (1).

    Returns
    -------
    ndarray
        (p,) state indices.

    Raises
    ------
    ToolboxError
        When the output map is not a selection of states.
    """
    import casadi as ca

    J = ca.Function("J", [system.x], [ca.jacobian(system.terms()["c"], system.x)])
    x0 = np.asarray(system.nominal, dtype=float)
    Jn = np.asarray(J(x0))
    Jr = np.asarray(J(x0 + 0.1))
    rows_ok = np.all(np.isin(Jn, (0.0, 1.0))) and np.all(Jn.sum(axis=1) == 1)
    if not (rows_ok and np.array_equal(Jn, Jr)):
        raise ToolboxError(
            f"the baseline needs an output c(x) that selects states; {system.name}'s output "
            "Jacobian is not a selection matrix"
        )
    return np.argmax(Jn, axis=1)


@dataclass
class OutputFeedbackLoop(CompiledFields):
    """Closed loop of the baseline: plant (1), reference model (11), ``u = K(x̃)(x̃ − x_r)``.

    The stacked state is ``[x; x_r]``. The measured states in ``x̃`` are the
    raw sample y of the step (noise and sensor fault included).
    """

    LIBRARY = "spfs_baseline"

    plant: StochasticPlant
    design: BaselineDesign
    reference: ReferenceModel
    r: object
    compiled: bool | None = None

    def __post_init__(self) -> None:
        self.n = self.plant.n
        self.measured = measured_indices(self.plant.system)
        self.compiled = self._init_fields(self.compiled, self.design.schedule)

    def fields_function(self):
        """``(z, r, f_a, f_s, v, n, t) → (drift, h, o, u)`` of ``[x; x_r]`` (see :class:`CompiledFields`)."""
        import casadi as ca

        n, nr = self.n, self.reference.A.shape[0]
        args = self.plant.symbols(n + nr, self.reference.B.shape[1])
        z, r, fa, fs, v, nn, _t = args
        x, xr = z[:n], z[n:]
        measured = list(self.measured)

        def control(y):  # from the raw measurement: the measured rows of x replaced by y
            rows = [y[measured.index(i)] if i in measured else x[i] for i in range(n)]
            return self.design.schedule.control_sx(ca.vertcat(*rows), xr)

        dx, y, h, o = self.plant.fields_sx(x, control, fa, fs, v, nn)
        zero = ca.SX.zeros(nr, 1)
        drift = ca.vertcat(dx, self.reference.derivative_sx(xr, r))
        outs = [drift, ca.vertcat(h, zero), ca.vertcat(o, zero), control(y)]
        return ca.Function("baseline_fields", list(args), outs, list(FIELD_INPUTS), FIELD_OUTPUTS,
                           {"cse": True})  # fmt: skip

    @property
    def sources(self) -> dict[str, int]:
        """The same noise sources as the proposed loop, for common random numbers."""
        return self.plant.sources

    def measured_state(self, t: float, X: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """``x̃``: the plant state with the measured rows replaced by the raw y.

        Parameters
        ----------
        t : float
            Time (s).
        X : ndarray
            (P, n) plant states.
        noise : ndarray
            (P, p) measurement noise.

        Returns
        -------
        ndarray
            (P, n).
        """
        xt = X.copy()
        xt[:, self.measured] = self.plant.output(t, X, noise)
        return xt

    def control(self, t: float, X: np.ndarray, Xr: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """``u = K(x̃)(x̃ − x_r)``.

        Parameters
        ----------
        t : float
            Time (s).
        X : ndarray
            (P, n) plant states.
        Xr : ndarray
            (P, n) reference states.
        noise : ndarray
            (P, p) measurement noise.

        Returns
        -------
        ndarray
            (P, m) inputs.
        """
        return self._control(self.measured_state(t, X, noise), Xr, np.asarray(self.r(t), float))

    def drift(self, t: float, Z: np.ndarray, xi: dict) -> np.ndarray:
        """Drift of ``[x; x_r]``.

        Parameters
        ----------
        t : float
            Time (s).
        Z : ndarray
            (P, ·) stacked states of P paths.
        xi : dict
            The standard normal draws of this step, per source (``v``, ``n``).

        Returns
        -------
        ndarray
            (P, ·).
        """
        if self._batch is not None:
            return self._compiled_drift(t, Z, xi)
        X, Xr = Z[:, : self.n], Z[:, self.n :]
        u = self.control(t, X, Xr, xi["n"])
        dxr = self.reference.derivative(Xr, np.broadcast_to(self.r(t), Xr.shape))
        return np.hstack([self.plant.drift(t, X, u, xi["v"]), dxr])
