"""Automatic scaling: Steps I and II in normalised coordinates, the design the same in any units."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import toolbox
from toolbox.augmented.faults import FaultModelSpec
from toolbox.augmented.vertices import augmented_rules
from toolbox.errors import SynthesisError
from toolbox.model.system import StochasticSystem
from toolbox.synthesis.conditions import dissipation_matrix
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import in_model_time, model_time, resolve_design
from toolbox.synthesis.scaling import Similarity, plant_similarity
from toolbox.synthesis.step1 import Step1Result
from toolbox.synthesis.step2 import Step2Result

M, K, K3, C = 300.0, 2.0e4, 2.0e6, 1.5e3  # a quarter-car suspension, SI: kg, N/m, N/m³, N·s/m


def suspension(sx: float = 1.0, su: float = 1.0, st: float = 1.0, declared: bool = True
               ) -> StochasticSystem:  # fmt: skip
    """m ẍ = −kx − k₃x³ − cẋ + u + f_a with x in units of ``sx`` m, u and f_a of ``su`` N, time of
    ``st`` s (declared as the model's ``time_unit`` unless ``declared`` is False). The region
    bounds x only: the velocity's scale comes from the balancing."""
    x, v = ca.SX.sym("x"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("u"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    X, V = sx * x, sx * v / st
    acc = (-K * X - K3 * X**3 - C * V + su * (u + fa)) / M
    return StochasticSystem(
        name="suspension", states=ca.vertcat(x, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v, acc * st**2 / sx), diffusion=ca.vertcat(0, 0.02 * np.sqrt(st) * v),
        jump=ca.vertcat(0, 0.0 * v), output=ca.vertcat(x + fs, v), jump_intensity=0.0,
        region={"x": (-0.1 / sx, 0.1 / sx)}, time_unit=st if declared else "s",
    )  # fmt: skip


def parameters(st: float = 1.0, **kw) -> DesignParameters:
    """The defaults with every rate and time in a time unit of ``st`` s, as ``design()`` has them."""
    return in_model_time(DesignParameters(**kw), st)[0]


UNITS = (0.01, 1000.0, 1e-3)  # centimetres, kilonewtons, milliseconds


def _units(sx, su, st, N_fa, N_fs) -> np.ndarray:
    """SI per unit of each augmented state [x, v, f_a chain, f_s chain]."""
    return np.r_[sx, sx / st, np.full(N_fa, su), np.full(N_fs, sx)]


def test_the_scales_follow_the_units():
    """Writing the plant in cm, kN and ms multiplies every scale by its conversion factor, so the
    normalised vertex models are the same numbers."""
    sims, rules = [], []
    for args in ((1.0, 1.0, 1.0), UNITS):
        fm = toolbox.fuzzy_model(suspension(*args))
        given = parameters(args[2], fault_leak=1.0, faults=FaultModelSpec(h=0.1))  # h in s
        r = augmented_rules(fm, given.leaky_faults, np.zeros((1, 2)))
        sysm = fm.system
        sims.append(plant_similarity(r, sysm.state_names, sysm.region.bounds, 1, 1))
        rules.append(r)
    si, other = sims
    sx, su, st = UNITS
    conv = _units(sx, su, st, rules[0].n_fa, rules[0].n_fs)
    np.testing.assert_allclose(si.x, other.x * conv, rtol=1e-12)
    np.testing.assert_allclose(si.u, other.u * su, rtol=1e-12)
    np.testing.assert_allclose(si.y, other.y * np.r_[sx, sx / st], rtol=1e-12)
    assert si.tau == pytest.approx(other.tau * st, rel=1e-12)
    # the velocity, which nothing bounds: its position's scale times the largest natural frequency
    assert si.x[1] == pytest.approx(0.1 * np.sqrt((K + K3 * 0.1**2) / M), rel=1e-9)
    a, b = si.rules(rules[0]), other.rules(rules[1])
    for key in ("A", "B", "C"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def si_design():
    return toolbox.design(toolbox.fuzzy_model(suspension()), parameters(), log=lambda *_: None)


def test_the_same_plant_in_two_unit_systems_gives_the_same_design(si_design):
    """SI against cm, kN and ms, the model declaring its time unit, both with the defaults: the
    same ρ to solver accuracy, the same state-feedback gains and the same observer gains: the
    least-norm point of Step II is unique (at the min-ρ point they differed by 1.1·max |L|;
    measured now: 4.5·10⁻⁴, docs/synthesis.md). The defaults' rates come from the plant's time
    scale τ, so the ms model that does not declare its unit gets the same design too; with rates
    given in seconds it gets rates of 1/ms and another design."""
    a = si_design
    quiet = {"log": lambda *_: None}
    b = toolbox.design(toolbox.fuzzy_model(suspension(*UNITS)), DesignParameters(), **quiet)
    assert a.check.holds and b.check.holds
    assert b.diagnostics["time_unit"]["seconds_per_unit"] == UNITS[2]
    assert abs(a.rho - b.rho) <= 1e-4 * a.rho
    assert b.diagnostics["requested"] == DesignParameters().to_dict()  # as given
    tau_a, tau_b = (d.diagnostics["time_unit"]["time_scale"]["tau"] for d in (a, b))
    assert tau_b == pytest.approx(tau_a / UNITS[2], rel=1e-9)  # the same τ, in ms
    assert b.parameters.observer_disk == pytest.approx((15.0 / tau_b, 15.0 / tau_b), rel=1e-12)
    assert b.parameters.faults.h == pytest.approx(0.35 * tau_b, rel=1e-12)
    sx, su, st = UNITS
    conv = _units(sx, su, st, 3, 3)
    np.testing.assert_allclose(a.step1.K1, b.step1.K1 * su / conv, rtol=1e-6, atol=1e-9 * su)
    assert a.rho_min == pytest.approx(b.rho_min, rel=1e-4)
    L_b = b.step2.L * conv[None, :, None] / np.r_[sx, sx / st][None, None, :] / st  # in SI
    assert np.abs(a.step2.L - L_b).max() <= 5e-3 * np.abs(a.step2.L).max()
    undeclared = toolbox.fuzzy_model(suspension(*UNITS, declared=False))
    c = toolbox.design(undeclared, DesignParameters(), **quiet)
    assert abs(c.rho - a.rho) <= 1e-4 * a.rho, (c.rho, a.rho)
    seconds = {"step1_decay": 0.1, "observer_disk": (50.0, 50.0), "reference_A": -2.0,
               "reference_B": 2.0, "virtual_A": -1.0}  # fmt: skip
    d_si = toolbox.design(toolbox.fuzzy_model(suspension()), DesignParameters(**seconds), **quiet)
    d_ms = toolbox.design(undeclared, DesignParameters(**seconds), **quiet)
    assert abs(d_ms.rho - d_si.rho) > 1e-2 * d_si.rho, (d_ms.rho, d_si.rho)


def test_the_si_plant_designs_with_the_defaults(si_design):
    """In its own units (``scaling = "none"``) this plant ends with the solver's NumericalError
    in Step II (measured, docs/synthesis.md); with the default scaling it is a verified design
    whose loop, simulated, tracks its set point."""
    from toolbox.simulation.scenario import set_point_scenario

    d = si_design  # parameters() at a time unit of 1 s are the defaults
    assert parameters() == DesignParameters()
    assert d.check.holds and d.diagnostics["scaling"]["states"]["x"] == 0.1
    # a constant force and a bias on the position sensor balance (kx = f_a): the sensor is leaked
    assert d.diagnostics["fault_leak"]["used"] == [1.0, 0.95] == list(d.parameters.leaks)
    sc = set_point_scenario(name="bump", levels=[0.05, 0.0], chain=(0, 1), ramp=(0.5, 1.0),
                            horizon=3.0, dt=1e-3, v_std=[0.0, 0.01], n_std=[1e-4, 1e-3])  # fmt: skip
    res = toolbox.simulate(d, sc, runs=2, seed=0, baseline=False)
    x = res.campaign.proposed.x[:, -500:, 0]
    assert np.all(np.abs(x - 0.05) < 0.005), np.abs(x - 0.05).max()


def test_normalised_dissipation_matrix_is_a_congruence_of_the_plant_units_one():
    """Γ of (30) from the normalised data, gains and certificate equals TᵀΓT of the plant's
    units with T = diag(D_ξ, D_u⁻¹, I): the same dissipation inequality in other coordinates."""
    fm = toolbox.fuzzy_model(suspension())
    setup = resolve_design(fm, DesignParameters())
    sim, work = setup.similarity, setup.posed
    rng = np.random.default_rng(3)
    r, rn = setup.rules, work.rules
    plant = {k: getattr(r, k)[0, 0] for k in "ABCHO"}
    plant_n = {k: getattr(rn, k)[0, 0] for k in "ABCHO"}
    n, N, m, p = r.n, r.n_aug, r.B.shape[-1], r.C.shape[-2]
    d, du, dy, tau = sim.x, sim.u, sim.y, sim.tau
    K1, K2, K3 = rng.normal(size=(m, N)), rng.normal(size=(m, N)), rng.normal(size=(m, n))
    L = rng.normal(size=(N, p))
    gains = {"K1": K1, "K2": K2, "K3": K3, "L": L}
    gains_n = {"K1": K1 * d[None, :] / du[:, None], "K2": K2 * d[None, :] / du[:, None],
               "K3": K3 / du[:, None], "L": tau * L / d[:, None] * dy[None, :]}  # fmt: skip

    def spd(k):
        X = rng.normal(size=(k, k))
        return X @ X.T + k * np.eye(k)

    t = setup.weights.n_tracked
    P1, P3, P2 = spd(t), spd(N), spd(t)
    lyap = {"P1": P1, "P3": P3, "c": 1.3, "Y": np.linalg.inv(P2)}
    V = lambda P, k: P * d[:k, None] * d[None, :k] / tau  # noqa: E731 - V-form, P̃ = DPD/τ
    Y_n = np.linalg.inv(tau * P2 / d[:t, None] / d[None, :t])  # X-form: P̃₂ = τD⁻¹P̄₂D⁻¹
    lyap_n = {"P1": V(P1, t), "P3": V(P3, N), "c": 1.3, "Y": Y_n}
    G = dissipation_matrix(plant, gains, lyap, setup.weights, 7.0)
    Gn = dissipation_matrix(plant_n, gains_n, lyap_n, work.weights, 7.0)
    T = np.r_[d[:t], d[:t], d, 1 / du, np.ones(G.shape[-1] - 2 * t - N - m)]
    np.testing.assert_allclose(
        Gn, T[:, None] * G * T[None, :], rtol=1e-9, atol=1e-9 * np.abs(Gn).max()
    )


def test_a_record_maps_back_to_the_coordinates_step2_solved_in():
    """normalised_step1/2 invert physical_step1/2 (a loaded design's vertex LMIs are checked
    where Step II imposed them), every block of P̄ and every gain included."""
    rng = np.random.default_rng(5)
    n, N, m, p, t, g = 3, 5, 2, 2, 3, 2
    sim = Similarity(x=rng.uniform(0.1, 10, N), u=rng.uniform(0.1, 10, m),
                     y=rng.uniform(0.1, 10, p), tau=0.37, n=n)  # fmt: skip

    def block(*shape):
        return rng.normal(size=shape)

    s1 = Step1Result(P2=block(t, t), N1=block(g, m, t), K1=block(g, m, N),
                     worst_vertex_eigenvalue=-1.0, summary={})  # fmt: skip
    P3, L = block(N, N), block(g, N, p)
    s2 = Step2Result(True, 7.0, 1.3, block(t, t), P3, block(g, m, N), P3 @ L, L, -1.0, {},
                     K3=block(g, m, n), P12=block(t, t), P22=block(t, t), Pte=block(2 * t, N))  # fmt: skip
    back1 = sim.normalised_step1(sim.physical_step1(s1))
    back2 = sim.normalised_step2(sim.physical_step2(s2))
    for k in ("P2", "N1", "K1"):
        np.testing.assert_allclose(getattr(back1, k), getattr(s1, k), rtol=1e-12, atol=0)
    for k in ("P1", "P3", "P12", "P22", "Pte", "K2", "K3", "L", "N4"):
        np.testing.assert_allclose(getattr(back2, k), getattr(s2, k), rtol=1e-12, atol=1e-15)
    # a map that did nothing would pass the round trip: the physical gains differ
    assert not np.allclose(sim.physical_step2(s2).L, s2.L)


def test_a_bad_scaling_value_is_a_clear_error():
    with pytest.raises(SynthesisError, match="scaling must be one of"):
        DesignParameters(scaling="units")


def test_a_time_unit_is_named_or_in_seconds_and_a_bad_one_is_a_clear_error():
    from toolbox.errors import ModelError

    assert suspension(st=1e-3).seconds_per_unit == 1e-3 and suspension().time_unit == "s"
    assert suspension().hash() != suspension(st=1e-3, declared=True).hash()
    for bad in ("fortnight", 0.0, -1.0, True):
        with pytest.raises(ModelError, match="time_unit must be one of"):
            StochasticSystem(
                name="bad", states=ca.SX.sym("x"), inputs=ca.SX.sym("u"), drift=-ca.SX.sym("x"),
                diffusion=0, jump=0, output=ca.SX.sym("x"), jump_intensity=0.0,
                region={"x": (-1, 1)}, time_unit=bad,
            )  # fmt: skip


def test_the_least_norm_observer_gains_do_not_depend_on_the_solver(si_design):
    """DSDP on the whole vertex LMIs and Clarabel on their chordal split, each at 1.1 times its own
    ρ_min, reach the same observer gains (measured: 3.4·10⁻³ of max |L|; at the min-ρ point the
    two solvers' L differed by more than max |L|)."""
    a = si_design
    b = toolbox.design(toolbox.fuzzy_model(suspension()), parameters(backend_step2="clarabel"),
                       log=lambda *_: None)  # fmt: skip
    assert b.check.holds and b.step2.summary["vertex_lmis"]["holds"]
    assert b.step2_certificate["rho"] == pytest.approx(1.1 * b.rho_min, rel=1e-9)
    assert np.abs(a.step2.L - b.step2.L).max() <= 2e-2 * np.abs(a.step2.L).max()


def test_the_baseline_takes_a_designs_rates_in_model_time_without_converting_them_again(
    monkeypatch,
):
    """simulate() hands the baseline the design's parameters, already in the model's time unit
    (here ms): the baseline resolves only what is left at "plant", so its Step-I decay is the
    design's (converting again from seconds would make it 1000× smaller)."""
    import toolbox.simulation.baseline as baseline

    fm = toolbox.fuzzy_model(suspension(*UNITS))
    resolved = model_time(fm, DesignParameters(step1_decay=0.1))[0]  # 0.1 s⁻¹
    assert resolved.step1_decay == pytest.approx(1e-4)  # per ms
    seen = []

    def capture(rules, decay, *args, **kwargs):
        seen.append(decay)
        raise RuntimeError("stop after the decay is known")

    monkeypatch.setattr(baseline, "solve_step1", capture)
    for params in (resolved, DesignParameters()):  # numbers as given, and "plant" from τ
        with pytest.raises(RuntimeError, match="stop after"):
            baseline.design_baseline(fm, params, log=lambda *_: None)
    tau = model_time(fm, DesignParameters())[1]["time_scale"]["tau"]
    assert seen == pytest.approx([1e-4, 0.03 / tau], rel=1e-12)


def cruising_car(position_unit: float = 1.0, force_unit: float = 1.0):
    """A car at 20 m/s: ṗ = v, m v̇ = F + f_a − c_d v² − c_r m g, gusts of force; the position
    only integrates the speed, so the cruise is a trim. ``position_unit`` in metres (1000: km),
    ``force_unit`` in newtons."""
    import casadi as ca

    from toolbox.model.system import StochasticSystem

    sp, sf, m = position_unit, force_unit, 1200.0
    p, v = ca.SX.sym("p"), ca.SX.sym("v")
    u, fa, fs = ca.SX.sym("F"), ca.SX.sym("f_a"), ca.SX.sym("f_s")
    plant = StochasticSystem(
        name="car", states=ca.vertcat(p, v), inputs=u, actuator_fault=fa, sensor_fault=fs,
        drift=ca.vertcat(v / sp, (sf * (u + fa) - 0.4 * v**2 - 0.01 * m * 9.81) / m),
        diffusion=ca.vertcat(0, 60.0 / m + 0.001 * v), jump=ca.vertcat(0, 0),
        output=ca.vertcat(p, v + fs), jump_intensity=0.1, region={"v": (10.0, 35.0)},
        nominal={"v": 20.0},
    )  # fmt: skip
    op = toolbox.find_operating_point(plant, x={"v": 20.0}, moving=("p",))
    return toolbox.deviation_model(plant, op)


def test_the_position_of_a_trim_is_scaled_by_the_speeds_rate_not_by_its_unit():
    """Balancing leaves a state no row depends on at scale 1, so the position's row set τ
    from the unit the position is written in: 0.067 s for a car whose speed settles in 75 s,
    and a design that commanded 750 kN. The position now gets the distance its speed scale
    covers at the speed's own rate: τ is the speed's, and metres or kilometres, newtons or
    kilonewtons give the same normalised problem and the same ρ."""
    quiet = {"log": lambda *_: None}
    a = toolbox.design(toolbox.fuzzy_model(cruising_car()), DesignParameters(), **quiet)
    b = toolbox.design(
        toolbox.fuzzy_model(cruising_car(1000.0, 1000.0)), DesignParameters(), **quiet
    )
    sa, sb = a.diagnostics["scaling"], b.diagnostics["scaling"]
    rate = 2 * 0.4 * 20.0 / 1200.0  # the speed's own rate at the trim, 1/75 s
    assert 0.3 / rate <= sa["time_unit"] <= 3.0 / rate, sa["time_unit"]
    assert sb["time_unit"] == pytest.approx(sa["time_unit"], rel=1e-9)
    assert sb["states"]["p"] == pytest.approx(sa["states"]["p"] / 1000.0, rel=1e-9)
    assert sb["inputs"]["F"] == pytest.approx(sa["inputs"]["F"] / 1000.0, rel=1e-9)
    assert a.check.holds and b.check.holds
    assert abs(a.rho - b.rho) <= 1e-4 * a.rho, (a.rho, b.rho)


def test_an_integrating_state_in_other_units_scales_by_its_conversion_alone():
    """Ẋ = V, V̇ = W, Ẇ = −4V − W/2 with W bounded: X only integrates. Its row must not move
    the balanced scale of V, or X in mm would change V's scale (×0.055, measured before) and
    with it the design; now X's scale follows its unit and nothing else does."""
    from types import SimpleNamespace

    def similarity(per_mm: float):
        A = np.array([[[0.0, per_mm, 0.0], [0.0, 0.0, 1.0], [0.0, -4.0, -0.5]]])[None]
        rules = SimpleNamespace(A=A, B=np.array([[[0.0], [0.0], [1.0]]])[None],
                                C=np.array([[[1.0, 0.0, 0.0]]])[None], n=3, n_aug=3,
                                n_fa=0, n_fs=0)  # fmt: skip
        return plant_similarity(rules, ["X", "V", "W"], {"W": (-2.0, 2.0)}, 0, 0)

    m, mm = similarity(1.0), similarity(1000.0)  # X in metres, then in millimetres
    np.testing.assert_allclose(mm.x, m.x * np.r_[1000.0, 1.0, 1.0], rtol=1e-12)
    assert mm.tau == pytest.approx(m.tau, rel=1e-12)
    assert np.all(np.isfinite(m.x)) and np.all(m.x > 0)
