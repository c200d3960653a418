"""A user's plant, first try: smooth functions of every kind, constants that cancel only in
the sum, non-smooth functions refused, and defaults that come from the plant, not the AGV."""

from __future__ import annotations

import dataclasses
import re

import casadi as ca
import numpy as np
import pytest
from conftest import small_pendulum

from toolbox.augmented.vertices import scheduling_box
from toolbox.errors import FactorizationError, ModelError, SynthesisError, ToolboxError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.system import StochasticSystem
from toolbox.synthesis.parameters import MINIMISE, DesignParameters
from toolbox.synthesis.resolve import model_time


def _plant(term, region=(-1.0, 1.0)) -> StochasticSystem:
    """ṗ = q, q̇ = −term(p) − q/2 + u + f_a, y = p + f_s."""
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    return StochasticSystem(
        name="probe", states=ca.vertcat(p, q), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(q, -term(p) - 0.5 * q + u + fa), diffusion=ca.vertcat(0, 0.02 * q),
        jump=ca.vertcat(0, 0.05 * q), output=p + fs, jump_intensity=0.1, region={"p": region},
    )  # fmt: skip


SMOOTH = {
    "sin": ca.sin,
    "tanh": ca.tanh,
    "atan": ca.atan,
    "expm1": ca.expm1,
    "log1p(p²)": lambda p: ca.log1p(p * p),
    "sqrt(1 + p²) − 1": lambda p: ca.sqrt(1 + p * p) - 1,
    "sqrt(p + 2) − sqrt(2)": lambda p: ca.sqrt(p + 2) - ca.sqrt(2),
    "(1 + p²)^1.5 − 1": lambda p: (1 + p * p) ** 1.5 - 1,
    "exp(p) − 1": lambda p: ca.exp(p) - 1,
    "cosh(p) − 1": lambda p: ca.cosh(p) - 1,
    "p/(1 + p²)": lambda p: p / (1 + p * p),
    "erf": ca.erf,
}


@pytest.mark.parametrize("name", list(SMOOTH))
def test_every_smooth_function_gives_an_exact_sector_model(name):
    """Each function, including those whose constant cancels only in the sum (√(1+p²) − 1 was
    refused with 'Shift the state'), gives an exact 2-rule model on the region."""
    fm = polynomial_fuzzy_model(_plant(SMOOTH[name]))
    assert fm.n_rules == 2
    assert fm.exactness()["drift"]["max_relative_error"] < 1e-12


@pytest.mark.parametrize(
    ("name", "term"),
    [("fabs", lambda p: p * ca.fabs(p)), ("sign", ca.sign), ("fmin", lambda p: ca.fmin(p, 0.5)),
     ("fmax", lambda p: ca.fmax(p, -0.5)), ("floor", ca.floor),
     ("if_else", lambda p: ca.if_else(p > 0, p, 0.5 * p))],
)  # fmt: skip
def test_a_non_smooth_function_is_refused_by_name(name, term):
    """fabs and fmin were accepted silently (a design was called verified); sign and floor gave
    an IndexError deep in the factorisation."""
    with pytest.raises(ModelError, match=rf"drift\[1\] uses .*{name}.*not smooth"):
        _plant(term)


def test_a_model_whose_origin_is_not_an_equilibrium_says_so():
    """f(0) ≠ 0 is named as such, with the value, instead of 'shift the state' for one term."""
    with pytest.raises(
        FactorizationError, match=r"f\(x\)\[1\] = -0.5 at x = 0.*not an equilibrium"
    ):
        polynomial_fuzzy_model(_plant(lambda p: ca.cos(p) - 0.5))


def test_defaults_hold_for_any_plant():
    """No AGV value in the defaults: ρ minimised, scalar weights, the box from the region."""
    d = DesignParameters()
    assert d.rho == MINIMISE and d.scheduling_bounds is None
    for key in ("Q_T", "Q_E", "R"):
        assert np.ndim(getattr(d, key)) == 0, key
    # every rate and time comes from the plant's time scale τ, none in the AGV's seconds
    assert d.time_scaled == ["step1_decay", "observer_disk", "reference_A", "reference_B",
                             "virtual_A", "h"]  # fmt: skip
    with pytest.raises(
        SynthesisError, match=r"reference_A = 'plant' is taken from the plant's time"
    ):
        d.matrices(n=2, N=4, m=1, n_fa=1, n_fs=1)
    fm = polynomial_fuzzy_model(small_pendulum())
    resolved, clock = model_time(fm, d)
    tau = clock["time_scale"]["tau"]
    assert resolved.time_scaled == [] and resolved.step1_decay == pytest.approx(0.03 / tau)
    assert resolved.observer_disk == pytest.approx((15.0 / tau, 15.0 / tau))
    assert resolved.faults.h == pytest.approx(0.35 * tau)
    mats = resolved.matrices(n=2, N=4, m=1, n_fa=1, n_fs=1)
    assert mats["Q_T"].shape == (2, 2) and mats["A_r"] == pytest.approx(-0.5 / tau * np.eye(2))


def test_the_scheduling_box_comes_from_the_region_or_an_error_names_the_key():
    """With no premise variable, q̇ = −p − p·p·q leaves rule matrices polynomial in p and q:
    p takes its bound from the region, q must be given, and the error says which key."""
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("fa"), ca.SX.sym("fs")
    plant = StochasticSystem(
        name="t", states=ca.vertcat(p, q), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(q, -p - p * p * q + u + fa), diffusion=ca.vertcat(0, 0.02 * q),
        jump=ca.vertcat(0, 0.05 * q), output=p + fs, jump_intensity=0.1, region={"p": (-1.0, 1.0)},
    )  # fmt: skip
    fm = polynomial_fuzzy_model(plant, premise_states=[])
    with pytest.raises(
        SynthesisError, match=r"depend on \['q'\].*\[design.scheduling_bounds\] q = "
    ):
        scheduling_box(fm, None)
    assert scheduling_box(fm, {"q": (-2.0, 2.0)}) == {"p": (-1.0, 1.0), "q": (-2.0, 2.0)}
    assert scheduling_box(fm, {"p": (-0.5, 0.5), "q": (-2, 2)})["p"] == (-0.5, 0.5)
    with pytest.raises(SynthesisError, match=r"given for \['r'\], on which no rule matrix depends"):
        scheduling_box(fm, {"q": (-2.0, 2.0), "r": (-1, 1)})


def test_an_unbounded_scheduling_variable_names_the_design_file_key(agv_simplex):
    with pytest.raises(SynthesisError, match=r"\[design.scheduling_bounds\] Vy = \[lo, hi\]"):
        scheduling_box(agv_simplex, None)


def test_a_weight_of_the_wrong_size_says_what_it_weighs():
    with pytest.raises(SynthesisError, match=r"Q_T has shape \(6,\), but it weighs 2 entries"):
        DesignParameters(Q_T=[2.0, 2.0, 2.0, 1.0, 1.0, 1.0]).matrices(2, 4, 1, 1, 1)


def test_a_solver_failure_at_one_scale_tries_the_next(monkeypatch):
    """`--scales 1 10 30` stopped at the first scale's NumericalError; now the next is tried,
    and only a failure at every scale is raised (naming each)."""
    from conftest import small_pendulum

    import toolbox.synthesis.step2 as step2_module
    from toolbox.errors import SolverFailureError
    from toolbox.synthesis.design import design

    real, calls = step2_module.solve_posed, []

    def flaky(rules, s1, weights, opts, start=None):
        calls.append(opts.c)
        if opts.c == 1.0:
            raise SolverFailureError("Step II (c = 1): the solver stopped with 'NumericalError'")
        return real(rules, s1, weights, opts, start)

    monkeypatch.setattr(step2_module, "solve_posed", flaky)
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(Q_T=[2.0, 1.0], scales=(1.0, 3.0), verification_samples=2000,
                              observer_disk=(20.0, 20.0), lyapunov_structure="diagonal")  # fmt: skip
    log: list[str] = []
    d = design(fm, params, log=log.append)
    assert calls[:2] == [1.0, 3.0] and d.step2.c == 3.0 and d.check.holds
    assert any("solver failure at c = 1" in line for line in log)
    with pytest.raises(SolverFailureError, match=r"every scale tried; c = 1: .*; c = 3: "):
        monkeypatch.setattr(step2_module, "solve_posed", lambda r, s, w, o, start=None: flaky(
            r, s, w, dataclasses.replace(o, c=1.0)))  # fmt: skip
        design(fm, params, log=lambda *_: None)


def test_metrics_report_every_tracked_state_over_the_design_files_window(tmp_path):
    """Metrics of a user plant tracked only its first state over a fixed window; now every
    state the reference moves (or the scenario's `tracked`), over `[simulation] window`."""
    from toolbox.app.config import load_config
    from toolbox.errors import ConfigError
    from toolbox.simulation.scenario import Scenario

    def scenario(**kw):
        return Scenario(name="s", horizon=2.0, dt=0.01,
                        desired=lambda t: (np.array([np.sin(t), 0.0, 1.0]), np.zeros(3)),
                        f_a=lambda t: np.zeros(1), f_s=lambda t: np.zeros(1), v_std=np.zeros(3),
                        n_std=np.zeros(1), x0=np.zeros(3), xhat0=np.zeros(3), **kw)  # fmt: skip

    assert scenario().tracked_states(["a", "b", "c"]) == ["a"]
    assert scenario(tracked=("a", "c")).tracked_states(["a", "b", "c"]) == ["a", "c"]
    with pytest.raises(ToolboxError, match=r"tracked states \['d'\] are not states"):
        scenario(tracked=("d",)).tracked_states(["a", "b", "c"])
    f = tmp_path / "design.toml"
    f.write_text("[simulation]\nwindow = [5, 20.0]\n")
    assert load_config(f).simulation["window"] == [5.0, 20.0]
    for bad in ("[20, 5]", "[1]", "['a', 2]"):
        f.write_text(f"[simulation]\nwindow = {bad}\n")
        with pytest.raises(ConfigError, match=r"\[simulation\] window: must be \[t0, t1\]"):
            load_config(f)


@pytest.mark.parametrize(
    ("setting", "cause"),
    [({"rho": 0.01}, r'\[design\] rho = "min"'), ({"step1_decay": 50.0}, r"\[design\] step1_decay = 0")],
)  # fmt: skip
def test_step1_infeasibility_names_the_setting_that_restores_it(setting, cause):
    """Step I's message always blamed the structure, the decay rate or the box; the probes now
    relax one setting at a time and name the ones that restore feasibility."""
    from conftest import small_pendulum

    from toolbox.errors import InfeasibleDesignError
    from toolbox.synthesis.design import design

    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(Q_T=[2.0, 1.0], observer_disk=(20.0, 20.0), **setting)
    log: list[str] = []
    with pytest.raises(InfeasibleDesignError, match=rf"It becomes feasible with .*{cause}") as exc:
        design(fm, params, log=log.append)
    assert exc.value.step == "I"
    assert sum("probe" in line for line in log) >= 3
    # every probe may restore it at once: a decay far above the plant's own is named first
    msg = str(exc.value)
    named = re.search(r"The likely cause: step1_decay = 50 per s is ([0-9.]+)/τ", msg)
    assert (named is not None) == ("step1_decay" in setting), msg
    if named:
        assert msg.index("The likely cause") < msg.index("It becomes feasible")


def _ball_and_beam() -> StochasticSystem:
    """A ball on a beam (SI), not linearised, as a new user wrote it: r̈ = 5/7(rω² − g sin θ),
    θ̈ = (τ + f_a − m g r cos θ − bω)/J, on |r| ≤ 0.4, |θ| ≤ 0.3, |ω| ≤ 1.5."""
    r, rd, th, w = (ca.SX.sym(n) for n in ("r", "rd", "theta", "omega"))
    u, fa, fs = ca.SX.sym("tau"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    return StochasticSystem(
        name="ball-and-beam", states=ca.vertcat(r, rd, th, w), inputs=u, actuator_fault=fa,
        sensor_fault=fs,
        drift=ca.vertcat(rd, 5.0 / 7.0 * (r * w**2 - 9.81 * ca.sin(th)), w,
                         (u + fa - 0.11 * 9.81 * r * ca.cos(th) - 0.05 * w) / 0.02),
        diffusion=ca.vertcat(0, 0.02 * rd, 0, 0.02 * w), jump=ca.vertcat(0, 0, 0, 0.05 * w),
        output=ca.vertcat(r, th, w + fs), jump_intensity=0.1,
        region={"r": (-0.4, 0.4), "theta": (-0.3, 0.3), "omega": (-1.5, 1.5)},
    )  # fmt: skip


def test_a_plant_derived_decay_without_a_step1_is_relaxed_and_a_given_one_is_named():
    """The ball and beam has no Step I at its plant-derived decay σ = 0.03/τ: with the defaults
    Step I is solved again at σ/10, the design verifies, and design.json and the report say
    so. The same σ given by the user is kept: Step I fails, and its probes (every plant
    vertex meets every gain, scheduled on x̂) name shared memberships as where the cause lies."""
    from toolbox.app.report import _relaxed_decay
    from toolbox.errors import InfeasibleDesignError
    from toolbox.synthesis.design import design

    fm = polynomial_fuzzy_model(_ball_and_beam())
    log: list[str] = []
    d = design(fm, DesignParameters(verification_samples=2000), log=log.append)
    relaxed = d.diagnostics["step1_decay_relaxed"]
    assert d.check.holds and relaxed["factor"] == 0.1
    assert d.parameters.step1_decay == pytest.approx(0.1 * relaxed["plant_derived"], rel=1e-12)
    assert any("no solution at the plant-derived decay" in line for line in log)
    assert "0.1× the plant-derived decay" in _relaxed_decay(
        d.to_dict()["diagnostics"]["step1_decay_relaxed"]
    )
    log.clear()
    given = DesignParameters(step1_decay=relaxed["plant_derived"], verification_samples=2000)
    with pytest.raises(InfeasibleDesignError, match=r'memberships = "shared" \(locates the cause'):
        design(fm, given, log=log.append)
    assert not any("plant-derived decay" in line for line in log)
    assert any(
        "probe [design] memberships" in line and line.endswith("feasible") and "still" not in line
        for line in log
    ), log


def test_a_term_without_a_finite_slope_at_the_nominal_point_is_named():
    """`ca.sqrt(p)` with p = 0 nominal gave an IndexError deep in the factorisation."""
    with pytest.raises(FactorizationError, match=r"sqrt\(p\)\) has no finite slope at the nominal"):
        polynomial_fuzzy_model(_plant(ca.sqrt, region=(0.0, 1.0)))


def test_units_naming_unknown_symbols_are_refused():
    p = ca.SX.sym("p")
    with pytest.raises(ModelError, match=r"units name unknown symbols \['speed'\]"):
        StochasticSystem(states=p, inputs=ca.SX.sym("u"), drift=-p, diffusion=0, jump=0,
                         output=p, jump_intensity=0.0, region={}, units={"speed": "m/s"})  # fmt: skip


def test_step2_infeasibility_names_the_setting_that_restores_it():
    """Step II's message listed generic hints; its probes now relax one setting at a time
    (ρ minimised): an observer disk no gain can reach is named."""
    from toolbox.errors import InfeasibleDesignError
    from toolbox.synthesis.design import design

    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(Q_T=[2.0, 1.0], observer_disk=(200.0, 1.0))
    log: list[str] = []
    with pytest.raises(InfeasibleDesignError, match=r"It becomes feasible with \[design\] "
                       r"observer_disk = none") as exc:  # fmt: skip
        design(fm, params, log=log.append)
    assert exc.value.step == "II"
    probes = [line for line in log if "probe" in line]
    assert len(probes) >= 3 and sum("still infeasible" in line for line in probes) >= 2, probes
    assert "margin" not in str(exc.value).split("It becomes feasible with")[1]
