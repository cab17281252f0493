"""The baseline generator on Talos: each skill-refinement rule fires on a fault built to
trigger it and removes it; a short synthetic dance runs end to end through `solve`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ocp_dance.baseline.generate import BaselineOptions, generate
from ocp_dance.cli import main
from ocp_dance.motion import Motion
from ocp_dance.robots import load_robot
from ocp_dance.tasks.model import Squat, Stand, Step, TaskSequence


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def one_step(robot, step, end=2.6, extra=()):
    fy = robot.foot_y
    return TaskSequence("test", 200, [Stand(0.0, step.t0), step, Stand(step.tf, end), *extra],
                        {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0], "waist_height": robot.execution.h_w})


def run(robot, seq, **kw):
    opts = BaselineOptions(zmp_max_iter=2, yaw_filter=False, collision_stride=2, **kw)
    return generate(robot, seq, opts=opts).report


def fired(rep):
    return {e["rule"] for e in rep["refinement_log"]}


def test_rule_b_step_beyond_reach(talos):
    """(b): a 1 m step stretches the knee past theta_s; r_f moves toward the start until it is gone."""
    rep = run(talos, one_step(talos, Step("left", 1.0, 1.6, [1.0, 2 * talos.foot_y], 0.0, 0.0)), step_fraction=0.25)
    assert "knee_singular" in rep["faults_before"] or "reach" in rep["faults_before"]
    assert "b" in fired(rep) and rep["faults_after"] == {}
    assert all(e["parameter"] == "r_f" for e in rep["refinement_log"])


def test_rule_a_hip_yaw_range(talos):
    """(a): a waist yaw psi_f of 1.6 rad overruns the hip-yaw range; psi_f is reduced until it fits."""
    rep = run(talos, one_step(talos, Step("left", 1.0, 1.6, [0.0, 2 * talos.foot_y], 0.0, 1.6)), yaw_step=0.3)
    assert any(k.startswith("joint_range:leg_left_1") or k.startswith("joint_range:leg_right_1") for k in rep["faults_before"])
    assert "a" in fired(rep) and rep["faults_after"] == {}


def test_rule_d_collision_during_step(talos):
    """(d): a landing 6 cm from the support foot collides during the step; r_f moves away."""
    rep = run(talos, one_step(talos, Step("left", 1.0, 1.6, [0.0, 0.06], 0.0, 0.0)))
    assert rep["faults_before"].get("self_collision", 0) >= 1
    assert fired(rep) == {"d"} and rep["faults_after"] == {}


def test_rule_c_knees_collide_after_landing(talos):
    """(c): a toe-in landing followed by a squat makes the knees meet after the step; the
    landing yaw turns outward (d fires first for the part of the collision during the step)."""
    st = Step("left", 1.0, 1.6, [0.0, 2 * talos.foot_y], -0.7, 0.0)
    rep = run(talos, one_step(talos, st, end=3.2, extra=[Squat(1.8, 2.4, 3.0, 0.2)]), yaw_step=0.2)
    assert rep["faults_before"].get("self_collision", 0) >= 1
    assert "c" in fired(rep) and rep["faults_after"] == {}


def test_rule_e_knee_velocity(talos):
    """(e): a 0.35 m step in 0.15 s overruns the knee speed; r_f shortens until within limits."""
    rep = run(talos, one_step(talos, Step("left", 1.0, 1.15, [0.35, 2 * talos.foot_y], 0.0, 0.0)), step_fraction=0.25)
    assert any(k.startswith("joint_velocity:leg_left_4") for k in rep["faults_before"])
    assert "e" in fired(rep) and rep["faults_after"] == {}


def test_solve_short_synthetic_dance(tmp_path, capsys):
    """`solve --method baseline` on 6 s of the synthetic dancer writes a valid Motion: the ZMP
    filter converges, no joint-range or self-collision fault remains, the ZMP stays inside
    the support polygon, the feet land where the tasks say."""
    prob = tmp_path / "p.toml"
    prob.write_text('capture = "synthetic"\nseed = 2\nrobot = "talos"\nend_s = 6.0\n[baseline]\nmax_rounds = 6\n')
    out = tmp_path / "out"
    assert main(["solve", str(prob), "--method", "baseline", "--out", str(out)]) == 0
    m = Motion.load(out / "motion.npz")
    assert m.method == "baseline" and m.q.shape[1] == load_robot("talos").model.nq
    assert m.dt == pytest.approx(0.005)
    rep = json.loads((out / "report.json").read_text())
    assert rep["success"] is True and rep["failure"] is None
    assert not any(r["zmp_diverged"] for r in rep["rounds"])  # the divergence guard stays silent
    assert not (out / "best_motion.npz").exists() and not (out / "failed_motion.npz").exists()
    hist = rep["rounds"][-1]["zmp_filter"]
    assert hist[-1][1] < 0.005 < hist[0][1]
    assert not any(k.startswith(("joint_range", "self_collision")) for k in rep["faults_after"])
    ev = rep["evaluation"]
    assert ev["zmp_margin_min_m"] > 0.0
    assert ev["joint_pos_violations"] == 0 and ev["self_collision_min_m"] > 0
    assert ev["support_slip_max_m"] < 1e-6
    assert ev["switch_timing_err_max_s"] <= 0.0051
    # the Motion starts in the standing posture, nearly still (the ZMP filter's anticipation of
    # the first step reaches back into the lead-in: < 0.04 m/s, < 0.04 rad/s)
    stand = load_robot("talos").standing_q()
    assert np.abs(m.q[0, 7:] - stand[7:]).max() < 0.05
    assert np.abs(np.diff(m.q[:100], axis=0)).max() < 2e-4


@pytest.mark.parametrize("text, needle", [
    ('capture = "synthetic"\nrobot = "asimo"\n', "known robots: g1, icub, talos"),
    ('capture = "missing.c3d"\n', "does not exist"),
    ('capture = "synthetic"\n[execution]\nh_w = "high"\n', "execution.h_w"),
    ('capture = "synthetic"\nunits = "furlong"\n', "units"),
    ('capture = "synthetic"\n[baseline]\nzmp_iterations = 3\n', "baseline.zmp_iterations"),
    ('capture = "synthetic"\n[baseline]\nmu = "slippery"\n', "baseline.mu"),
])
def test_bad_problem_file(tmp_path, capsys, text, needle):
    """Bad problem files: exit 2 and one line naming the file and the field."""
    p = tmp_path / "bad.toml"
    p.write_text(text)
    code = main(["solve", str(p), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "o").exists()


def test_solve_real_capture_window_and_evaluate(mocap_dir, tmp_path, capsys):
    """A real capture (3 s of the CMU Charleston, on G1) runs through solve, which either
    succeeds with a balanced Motion or fails (exit 3) and writes none (nothing claims
    success); `evaluate --json` re-computes the report's metrics from the files alone (the
    failed motion's when it failed). Since the stance-width retargeting (3c35185) the window
    fails: the last rounds' filter diverges on one frame of a 0.27 s STEP (3.85-4.12 s) whose
    swing apex decelerates the foot at 60 m/s^2, so that f_z falls to 4 % of m g and the ZMP
    goes metres out; the filter before the guard wrote that motion with exit 0."""
    prob = tmp_path / "p.toml"
    prob.write_text(f'capture = "{mocap_dir / "cmu_93_charleston_a.amc"}"\nrate_hz = 60.0\nrobot = "g1"\n'
                    'start_s = 1.0\nend_s = 4.0\n[baseline]\nmax_rounds = 4\n')
    out = tmp_path / "out"
    code = main(["solve", str(prob), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    rep = json.loads((out / "report.json").read_text())
    assert code in (0, 3) and rep["success"] is (code == 0)
    if code == 0:
        motion = out / "motion.npz"
        assert rep["evaluation"]["zmp_margin_min_m"] > -0.01 and not (out / "failed_motion.npz").exists()
    else:
        motion = out / "failed_motion.npz"
        assert not (out / "motion.npz").exists() and (out / "best_motion.npz").is_file()
        assert len(err) == 1 and err[0].startswith("ocp-dance: error: baseline failed: ") and rep["failure"] in err[0]
    assert main(["evaluate", str(motion), "--json", "--collision-stride", "20"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    for key in ("zmp_margin_min_m", "joint_pos_violations", "support_slip_max_m", "landing_err_max_m"):
        assert metrics[key] == pytest.approx(rep["evaluation"][key], abs=1e-5), key  # tasks.json keeps 6 decimals
    assert rep["recognition"]["STEP"] >= 3
