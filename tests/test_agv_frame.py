"""The AGV's loop that runs, certified in its moving frame: examples/agv/design_frame.json."""

from __future__ import annotations

import pytest
from tests_paths import ROOT

from toolbox.app.config import load_config
from toolbox.app.workflow import reusable_design
from toolbox.fuzzy.fuzzy_model import polynomial_fuzzy_model
from toolbox.model.loading import load_system
from toolbox.progress import progress_to

FRAME_TOML = ROOT / "examples" / "agv" / "design_frame.toml"
FRAME_DESIGN = ROOT / "examples" / "agv" / "design_frame.json"
SOURCE = "examples/agv/model.py:make_frame_system"


@pytest.fixture(scope="module")
def frame_design():
    """The committed design, if it is what its design file makes (else None, with the reasons)."""
    cfg = load_config(FRAME_TOML)
    system = load_system(str(ROOT / SOURCE))
    fm = polynomial_fuzzy_model(system, mode=cfg.mode, reduction=cfg.reduction)
    reasons: list[str] = []
    with progress_to(reasons.append):
        d = reusable_design(FRAME_DESIGN, fm, cfg.parameters, str(ROOT / SOURCE), cfg.simulation)
    return d, reasons


def test_the_committed_frame_design_is_what_its_file_makes_and_covers_the_loop_that_runs(
    frame_design,
):
    """Not stale, checked again on load; the observer at x̂ with ρ minimised, a set of validity,
    the noise floor that ρ is measured beyond, and a lower bound below ρ."""
    d, reasons = frame_design
    assert d is not None, reasons
    assert d.check.holds and d.parameters.memberships == "independent"
    assert d.parameters.prescribed_rho is None and d.parameters.observer == "hinf"  # L designed
    assert d.system.operating_point is not None  # the moving frame
    assert d.noise_floor > 0
    v = d.validity
    assert v is not None and v.level > 0 and set(v.semi_axes) >= {"theta", "Vx"}
    assert 0 < v.semi_axes["theta"] < 0.4  # inside the region's θ ± 0.4
    assert d.lower_bound is not None and d.lower_bound < d.rho


def test_its_worst_case_injection_holds_through_the_noise_floor(frame_design):
    """Inside the set the additive noise swamps any injection: the measured ratio exceeds ρ and
    passes only through the floor's allowance c₀T/W (docs/synthesis.md)."""
    from toolbox.simulation.worst_case import worst_case_test

    d, reasons = frame_design
    assert d is not None, reasons
    wc = worst_case_test(d, horizon=2.0, dt=0.001, paths=4)
    assert wc.holds and wc.stopped == 0
    assert wc.floor_allowance > 0 and wc.ratio <= wc.rho + wc.floor_allowance
