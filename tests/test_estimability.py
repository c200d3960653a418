"""examples/agv/fs_estimability.py: the AGV's sensor fault is estimable, but only through θ."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "examples" / "agv"))

import fs_estimability as est


def test_a_kalman_filter_with_the_papers_fault_model_class_meets_the_fs_target():
    # untuned unit intensities, one run: the target f_s RMSE ≤ 0.2 is reachable in principle
    assert est.filter_rmse("random walk", 1.0, 1.0, runs=1, seed=1) < 0.2


def test_the_fs_estimate_rests_on_the_noise_free_heading():
    sd_exact, _ = est.steady_state_bound(0.0)
    sd_noisy, _ = est.steady_state_bound(1e-4)  # θ as noisy as X and Y
    assert sd_exact < 0.2 < 0.3 < sd_noisy


def test_a_slow_filter_with_fault_priors_suffices():
    # a slowly varying actuator fault, a faster sensor fault: below the target with poles
    # well inside the observer disk |s + 50| < 50, so bandwidth is not what the design lacks
    sd, fastest = est.steady_state_bound(1e-6, q_s=0.1, q_a=1e-4)
    assert sd < 0.2 and fastest < 50.0
