"""Step II by constraint generation over its vertex conditions (``working_set``): the same
minimum ρ as the whole program, certified on every vertex, and "auto" only at scale."""

from __future__ import annotations

import pytest
from conftest import small_pendulum

from toolbox.errors import SynthesisError
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.sos import WorkingSet
from toolbox.synthesis import step2
from toolbox.synthesis.design import design
from toolbox.synthesis.parameters import DesignParameters
from toolbox.synthesis.resolve import resolve_design


@pytest.fixture(scope="module")
def fixed_gains():
    fm = polynomial_fuzzy_model(small_pendulum())
    params = DesignParameters(Q_T=[2.0, 1.0], observer_disk=(20.0, 20.0), verification_samples=500,
                              scaling="none")  # fmt: skip
    d = design(fm, params, log=lambda *_: None)
    setup = resolve_design(fm, d.parameters)
    opts = step2.Step2Options(d.step2.c, None, d.parameters.gain_scheduling, d.parameters.margin,
                              "dsdp", feedforward=d.parameters.feedforward_mode,
                              fixed_L=d.step2.L, lyapunov_structure="full")  # fmt: skip
    return setup, d, opts


def _program(fixed_gains, working_set="auto"):
    from dataclasses import replace

    setup, d, opts = fixed_gains
    return step2.build_step2(setup.rules, d.step1, setup.weights,
                             replace(opts, working_set=working_set))  # fmt: skip


def test_step2_on_a_working_set_certifies_the_whole_programs_minimum(fixed_gains):
    """Step II's program (ρ minimised, the gains fixed) solved whole and over a working set of
    its vertex conditions: the same ρ, and the working set's answer checked on every vertex."""
    program = _program(fixed_gains)
    assert len(program.vertex_labels) == len(program.lmis.conditions) * program.lmis.n_phases
    whole = program.prog.solve(backend="dsdp")
    generated = program.prog.solve(backend="dsdp",
                                   working_set=WorkingSet(frozenset(program.vertex_labels)))  # fmt: skip
    assert "working set" in generated.solver_status, generated.solver_status
    assert generated.certified and whole.certified
    assert generated.value(program.rho) == pytest.approx(whole.value(program.rho), rel=1e-5)


def test_step2_generates_at_scale_or_when_asked(fixed_gains, monkeypatch):
    """ "auto": from WORKING_SET_MIN_LMIS vertex LMIs on, with DSDP, ρ minimised or prescribed
    (the polish at a prescribed ρ is as large as the minimum: on a cart-pole with PDC gains, 1058
    LMIs whole took 100 s)."""
    from dataclasses import replace

    assert not step2._generates(_program(fixed_gains, "auto"))  # a small plant
    assert step2._generates(_program(fixed_gains, "on"))
    monkeypatch.setattr(step2, "WORKING_SET_MIN_LMIS", 1)
    assert step2._generates(_program(fixed_gains, "auto"))
    assert not step2._generates(_program(fixed_gains, "off"))
    setup, d, opts = fixed_gains
    at_rho = replace(opts, rho=2.0 * d.rho)
    assert step2._generates(step2.build_step2(setup.rules, d.step1, setup.weights, at_rho))
    clarabel = replace(at_rho, backend="clarabel")
    assert not step2._generates(step2.build_step2(setup.rules, d.step1, setup.weights, clarabel))


def test_step2_refuses_an_unknown_working_set_mode(fixed_gains):
    from dataclasses import replace

    with pytest.raises(SynthesisError, match="working_set must be 'auto', 'on' or 'off'"):
        replace(fixed_gains[2], working_set="yes")
