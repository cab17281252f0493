"""The bench's constructions (not its timings, which belong to `ocp-dance bench` itself)."""

from __future__ import annotations

import numpy as np
import pytest

from ocp_dance.bench import TARGETS, doubled, kkt_probe, pinocchio_limit, target_verdicts
from ocp_dance.robots import load_robot
from ocp_dance.tasks.model import Squat, Stand, Step, TaskSequence
from ocp_dance.tasks.processors import support_phases


def dance() -> TaskSequence:
    tasks = [Stand(0.0, 1.0), Step("left", 1.0, 1.5, [0.1, 0.2], 0.2, 0.1), Stand(1.5, 2.0),
             Step("right", 2.0, 2.5, [0.1, -0.2], -0.1, 0.0), Stand(2.5, 4.0), Squat(2.6, 3.0, 3.5, 0.05)]
    return TaskSequence("test", 120.0, tasks, {"left_sole": [0.0, 0.1, 0.0], "right_sole": [0.0, -0.1, 0.0],
                                               "waist_height": 0.97})


def test_doubled_dance_repeats_every_task_and_continues_from_the_first_copy():
    seq = dance()
    t = np.linspace(0.0, 4.0, 801)
    q = np.sin(t)[:, None] * np.ones((1, 3))
    seq2, t2, q2 = doubled(seq, t, q)
    c, c2 = seq.counts(), seq2.counts()
    assert c2["STEP"] == 2 * c["STEP"] and c2["SQUAT"] == 2 * c["SQUAT"]
    assert c2["STAND"] == 2 * c["STAND"] - 1  # the closing and the opening STAND are one
    s2 = seq2.sequence
    assert s2[0].t0 == 0.0 and s2[-1].tf == pytest.approx(8.0)
    assert all(b.t0 == pytest.approx(a.tf) for a, b in zip(s2, s2[1:]))  # exclusive, no gap
    # the first copy is the dance itself; the second one's STEPs are its STEPs, 4 s later
    ph, ph2 = support_phases(seq), support_phases(seq2)
    for a, b in zip(ph, ph2):
        assert np.allclose(a.feet, b.feet)
    for a, b in zip(seq.steps, seq2.steps[len(seq.steps):]):
        assert (b.foot, b.r_f, b.yaw_f, b.psi_f) == (a.foot, a.r_f, a.yaw_f, a.psi_f)
        assert b.t0 == pytest.approx(a.t0 + 4.0) and b.tf == pytest.approx(a.tf + 4.0)
    assert np.all(np.diff(t2) > 0) and t2[-1] == pytest.approx(8.0) and len(t2) == 2 * len(t) - 1
    assert np.allclose(q2[len(t):], q[1:])


def test_pinocchio_limit_times_each_algorithm():
    robot = load_robot("talos")
    lim = pinocchio_limit(robot.model, robot.sole_frames, n_samples=5)
    by = lim["per_knot_by_algorithm_s"]
    assert set(by) == {"centroidal_dynamics_derivatives", "rnea_derivatives", "sole_jacobians", "frame_placements"}
    assert all(v > 0 for v in by.values()) and lim["per_knot_s"] == pytest.approx(sum(by.values()))


def test_kkt_probe_solves_one_stage_problem_with_both_solvers():
    # FATROP must accept the gap-closing stage form it is given (a structure it cannot handle
    # raises), and both solvers must have iterated on the same problem
    kp = kkt_probe(4, 3, 1, 2, n_stages=5, max_iter=5)
    assert (kp["nx"], kp["nu"], kp["n_eq"], kp["n_ineq"], kp["n_stages"]) == (4, 3, 1, 2, 5)
    assert kp["fatrop_iterations"] >= 1 and kp["ipopt_iterations"] >= 1
    assert kp["fatrop_sd_per_stage_iteration_s"] > 0 and kp["ipopt_sd_per_stage_iteration_s"] > 0
    assert kp["blasfeo_kernels"] in ("generic", "optimised")


def test_target_verdicts_compare_each_measured_ratio_with_its_bound():
    v = target_verdicts({"full_ocp_over_baseline": 1.03, "double_over_full": 2.2, "full_over_excerpt_knots": 4.2})
    assert set(v) == {"full_ocp_over_baseline", "double_over_full"}  # not measured: left out
    assert v["full_ocp_over_baseline"] == {"value": 1.03, "target": TARGETS["full_ocp_over_baseline"], "met": False}
    assert v["double_over_full"]["met"]  # at the bound
