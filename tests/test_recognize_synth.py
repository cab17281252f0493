"""Acceptance on the synthetic dancer: recognition recovers the ground truth (seeds 1-3)."""

from __future__ import annotations

import math

import pytest

from ocp_dance.synth import synthesize
from ocp_dance.tasks.compare import compare_to_truth
from ocp_dance.tasks.recognize import recognize


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_synthetic_dance_recognized(seed):
    """STEP count exact; t0/tf within 25 ms; landing within 1 cm and 2 deg; mid-points on all
    kicks and nowhere else; every squat with d1 within 1 cm; no spurious SQUAT."""
    cap, truth = synthesize(seed=seed)
    rec = recognize(cap)
    c = compare_to_truth(rec.tasks, truth)
    assert c["n_steps"] == c["n_steps_truth"] == c["n_steps_matched"] >= 40
    assert c["timing_err_max_s"] <= 0.025
    assert c["landing_err_max_m"] <= 0.01
    assert c["landing_yaw_err_max_rad"] <= math.radians(2)
    assert c["n_mid_found"] == c["n_mid_truth"] >= 4 and c["n_mid_spurious"] == 0
    assert c["n_squats"] == c["n_squats_truth"] == c["n_squats_matched"] >= 3
    assert c["squat_d1_err_max_m"] <= 0.01
    assert not rec.warnings


def test_synthetic_l_step_plateau():
    """The STEP count is the same for every l_step in [0.02, 0.10] m (paper Fig. 9a)."""
    from ocp_dance.tasks.recognize import sweep

    cap, truth = synthesize(seed=1)
    rows = sweep(cap, "l_step", [0.02, 0.04, 0.06, 0.08, 0.10])
    assert {n for _, n, _ in rows} == {len(truth.steps)}
