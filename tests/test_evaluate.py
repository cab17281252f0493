"""ocp_dance.evaluate on hand-built Talos motions with known answers."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.evaluate import (REPORT_KEYS, convex_hull, equivalent_friction_radius, evaluate,
                                evaluate_file, format_report, signed_distance)
from ocp_dance.motion import Motion
from ocp_dance.robots import load_robot
from ocp_dance.robots.leg_ik import solve_legs
from ocp_dance.tasks.model import Squat, Stand, Step, TaskSequence

DT = 0.005


@pytest.fixture(scope="module")
def robot():
    return load_robot("talos")


def make_motion(robot, Q, contact) -> Motion:
    Q = np.asarray(Q, float)
    n = len(Q)
    contact = np.broadcast_to(np.asarray(contact, bool), (n, 2)).copy()
    return Motion(np.arange(n) * DT, Q, list(robot.actuated_joints), robot.name, contact, np.zeros((n, 2)),
                  robot.urdf, list(robot.sole_frames), robot.sole_offsets, robot.sole_size, "test")


def com_of(robot, q):
    return pin.centerOfMass(robot.model, robot.model.createData(), q)


def feet_box(robot, q, sides):
    """[xmin, xmax, ymin, ymax] of the (yaw-free) sole rectangles of ``sides``."""
    L, W = robot.sole_size
    c = np.array([robot.sole_placement(q, s).translation[:2] for s in sides])
    return c[:, 0].min() - L / 2, c[:, 0].max() + L / 2, c[:, 1].min() - W / 2, c[:, 1].max() + W / 2


def box_signed_distance(p, box):
    xmin, xmax, ymin, ymax = box
    dx = max(xmin - p[0], 0.0, p[0] - xmax)
    dy = max(ymin - p[1], 0.0, p[1] - ymax)
    if dx == 0 and dy == 0:
        return min(p[0] - xmin, xmax - p[0], p[1] - ymin, ymax - p[1])
    return -math.hypot(dx, dy)


def ik(robot, q_guess, base, feet):
    q, info = solve_legs(robot, q_guess, base, feet)
    assert info["converged"], info
    return q


def standing_feet(robot):
    q = robot.standing_q()
    return q, {s: robot.sole_placement(q, s) for s in ("left", "right")}


# ------------------------------------------------------------------------------------------


def test_report_keys_and_static_double_support(robot):
    q = robot.standing_q()
    ev = evaluate(make_motion(robot, np.tile(q, (40, 1)), [True, True]), robot=robot, collision_stride=1000)
    m = ev.metrics
    assert set(REPORT_KEYS) <= set(m)
    json.dumps(m)
    c = com_of(robot, q)
    np.testing.assert_allclose(ev.series["zmp"], np.tile(c[:2], (40, 1)), atol=1e-9)
    expected = box_signed_distance(c[:2], feet_box(robot, q, ["left", "right"]))
    assert expected > 0.05
    assert m["zmp_margin_min_m"] == pytest.approx(expected, abs=1e-9)
    assert m["joint_pos_violations"] == 0
    assert m["joint_vel_ratio_max"] == pytest.approx(0.0, abs=1e-12)
    assert m["support_slip_max_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["support_tilt_max_rad"] == pytest.approx(0.0, abs=1e-9)
    assert m["knee_margin_min_rad"] == pytest.approx(float(np.min(robot.knee_margin(q))) - robot.execution.theta_s)
    assert m["self_collision_min_m"] > 0 and len(m["self_collision_pair"]) == 2
    assert m["yaw_friction_ratio_max"] is None  # never in single support
    for k in ("landing_err_max_m", "switch_timing_err_max_s", "squat_depth_err_max_m"):
        assert m[k] is None
    assert len(format_report(m)) >= 5


def test_static_single_support_margin_against_that_sole(robot):
    q0, feet = standing_feet(robot)
    left = feet["left"]
    right = pin.SE3(feet["right"].rotation, feet["right"].translation + [0, 0, 0.05])
    base = pin.XYZQUATToSE3(q0[:7])
    q = q0
    for _ in range(4):  # move the root until the CoM is above the left sole centre
        q = ik(robot, q, base, {"left": left, "right": right})
        err = com_of(robot, q)[:2] - left.translation[:2]
        base = pin.SE3(base.rotation, base.translation - np.r_[err, 0])
    q = ik(robot, q, base, {"left": left, "right": right})
    c = com_of(robot, q)
    ev = evaluate(make_motion(robot, np.tile(q, (30, 1)), [True, False]), robot=robot, collision_stride=0)
    np.testing.assert_allclose(ev.series["zmp"][15], c[:2], atol=1e-9)
    expected = box_signed_distance(c[:2], feet_box(robot, q, ["left"]))
    assert expected > 0.05  # inside the left sole only
    assert ev.metrics["zmp_margin_min_m"] == pytest.approx(expected, abs=1e-9)
    assert ev.metrics["yaw_friction_ratio_max"] == pytest.approx(0.0, abs=1e-6)


def test_com_outside_the_feet_gives_negative_margin(robot):
    q0, feet = standing_feet(robot)
    base = pin.XYZQUATToSE3(q0[:7])
    base = pin.SE3(base.rotation, base.translation + [0.15, 0, 0])
    q = ik(robot, q0, base, feet)
    c = com_of(robot, q)
    expected = box_signed_distance(c[:2], feet_box(robot, q, ["left", "right"]))
    assert expected < -0.01
    ev = evaluate(make_motion(robot, np.tile(q, (20, 1)), [True, True]), robot=robot, collision_stride=0)
    assert ev.metrics["zmp_margin_min_m"] == pytest.approx(expected, abs=1e-9)


def test_joint_beyond_limit_is_counted(robot):
    q = robot.standing_q()
    Q = np.tile(q, (30, 1))
    j = int(robot.upper_body_q[0])
    Q[10:13, j] = robot.q_upper[j - 7] + 0.1
    m = evaluate(make_motion(robot, Q, [True, True]), robot=robot, collision_stride=0).metrics
    assert m["joint_pos_violations"] == 3
    assert m["joint_pos_excess_max_rad"] == pytest.approx(0.1, abs=1e-12)
    assert m["joint_pos_excess_joint"] == robot.actuated_joints[j - 7]
    assert m["joint_pos_excess_t_s"] == pytest.approx(10 * DT)


def test_sliding_support_foot_gives_the_slip(robot):
    q = robot.standing_q()
    Q = np.tile(q, (40, 1))
    Q[:, 0] += np.linspace(0.0, 0.03, 40)  # the whole robot slides 3 cm along x
    m = evaluate(make_motion(robot, Q, [True, True]), robot=robot, collision_stride=0).metrics
    assert m["support_slip_max_m"] == pytest.approx(0.03, abs=1e-9)
    assert m["support_slip_t_s"] == pytest.approx(39 * DT)


def test_velocity_at_twice_the_limit_reads_two(robot):
    q = robot.standing_q()
    Q = np.tile(q, (40, 1))
    j = int(robot.upper_body_q[0])
    jj = j - 7
    vmax = robot.v_max[robot.model.joints[robot.model.getJointId(robot.actuated_joints[jj])].idx_v - 6]
    direction = 1.0 if robot.q_upper[jj] - q[j] > q[j] - robot.q_lower[jj] else -1.0
    ramp = np.clip(np.arange(40) - 10, 0, 4) * DT * 2 * vmax * direction  # 4 intervals at 2 v_max
    Q[:, j] += ramp
    m = evaluate(make_motion(robot, Q, [True, True]), robot=robot, collision_stride=0).metrics
    assert m["joint_pos_violations"] == 0
    assert m["joint_vel_ratio_max"] == pytest.approx(2.0, rel=1e-9)
    assert m["joint_vel_ratio_joint"] == robot.actuated_joints[jj]


# ------------------------------------------------------------------------------------------
# A right STEP: landing, switch timing (and the same motion rotated about the vertical)

T0, TF, N_STEP = 0.3, 0.7, 201


def _step_motion(robot, landing_offset):
    q0, feet = standing_feet(robot)
    base = pin.XYZQUATToSE3(q0[:7])
    p0 = feet["right"].translation.copy()
    intended = p0 + [0.10, 0, 0]
    p1 = intended + np.r_[landing_offset, 0]
    t = np.arange(N_STEP) * DT
    Q = np.empty((N_STEP, robot.model.nq))
    q = q0
    for k, tk in enumerate(t):
        s = np.clip((tk - T0) / (TF - T0), 0, 1)
        s = s * s * (3 - 2 * s)
        p = p0 + s * (p1 - p0) + [0, 0, 0.05 * math.sin(math.pi * s)]
        q = ik(robot, q, base, {"left": feet["left"], "right": pin.SE3(np.eye(3), p)})
        Q[k] = q
    contact = np.ones((N_STEP, 2), bool)
    contact[(t > T0 + 1e-9) & (t < TF - 1e-9), 1] = False
    lpose = feet["left"].translation
    r_f = [intended[0] - lpose[0], intended[1] - lpose[1]]
    tasks = TaskSequence("test", 200.0, [Stand(0.0, T0), Step("right", T0, TF, r_f, 0.1, 0.0), Stand(TF, t[-1])],
                         {"left_sole": [lpose[0], lpose[1], 0.0], "right_sole": [p0[0], p0[1], 0.0], "waist_height": q0[2]})
    return Q, contact, tasks


@pytest.fixture(scope="module")
def step_case(robot):
    return _step_motion(robot, [0.03, 0.0])


def test_landing_error_and_switch_timing(robot, step_case):
    Q, contact, tasks = step_case
    m = evaluate(make_motion(robot, Q, contact), tasks, robot=robot, collision_stride=0).metrics
    assert m["landing_err_max_m"] == pytest.approx(0.03, abs=1e-8)
    assert m["landing_yaw_err_max_rad"] == pytest.approx(0.1, abs=1e-8)  # task yaw_f 0.1, robot lands at 0
    assert m["landing_steps"][0]["foot"] == "right"
    assert m["switch_timing_err_max_s"] == pytest.approx(0.0, abs=1e-9)
    assert len(m["contact_switches"]) == 2
    assert m["support_slip_max_m"] < 1e-8
    late = contact.copy()
    k0 = round(T0 / DT)
    late[k0 + 1:k0 + 5, 1] = True  # lift-off 4 samples late
    m = evaluate(make_motion(robot, Q, late), tasks, robot=robot, collision_stride=0).metrics
    assert m["switch_timing_err_max_s"] == pytest.approx(4 * DT, abs=1e-9)
    assert m["switch_timing_err_foot"] == "right"


def test_landing_is_relative_to_the_support_foot(robot, step_case):
    """Rotating and shifting the whole motion in the world leaves the landing errors unchanged."""
    Q, contact, tasks = step_case
    W = pin.SE3(pin.rpy.rpyToMatrix(0, 0, 0.5), np.array([0.4, -0.2, 0.0]))
    Qw = Q.copy()
    for k in range(len(Q)):
        Qw[k, :7] = pin.SE3ToXYZQUAT(W * pin.XYZQUATToSE3(Q[k, :7]))
    m = evaluate(make_motion(robot, Qw, contact), tasks, robot=robot, collision_stride=0).metrics
    assert m["landing_err_max_m"] == pytest.approx(0.03, abs=1e-8)
    assert m["landing_yaw_err_max_rad"] == pytest.approx(0.1, abs=1e-8)


def test_evaluate_file_reads_tasks_beside(robot, step_case, tmp_path):
    Q, contact, tasks = step_case
    make_motion(robot, Q, contact).save(tmp_path / "motion.npz")
    tasks.save(tmp_path / "tasks.json")
    m = evaluate_file(tmp_path / "motion.npz", json_out=True, collision_stride=1000)
    assert set(REPORT_KEYS) <= set(m)
    assert m["landing_err_max_m"] == pytest.approx(0.03, abs=1e-5)  # tasks.json rounds to 1e-6
    assert m["self_collision_samples"] >= 5  # stride samples + both samples of each switch
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["landing_err_max_m"] == pytest.approx(m["landing_err_max_m"])
    assert any("landing" in line for line in format_report(m))


def test_squat_depth_error(robot):
    q0, feet = standing_feet(robot)
    base0 = pin.XYZQUATToSE3(q0[:7])
    n = 81
    t = np.arange(n) * DT
    Q = np.empty((n, robot.model.nq))
    q = q0
    for k, tk in enumerate(t):
        s = np.clip((tk - 0.05) / 0.25, 0, 1)
        base = pin.SE3(base0.rotation, base0.translation - [0, 0, 0.05 * s])
        q = ik(robot, q, base, feet)
        Q[k] = q
    tasks = TaskSequence("test", 200.0, [Stand(0.0, t[-1]), Squat(0.05, 0.30, 0.39, 0.04)],
                         {"left_sole": [0, 0.085, 0], "right_sole": [0, -0.085, 0], "waist_height": q0[2]})
    m = evaluate(make_motion(robot, Q, [True, True]), tasks, robot=robot, collision_stride=0).metrics
    assert m["squat_depth_err_max_m"] == pytest.approx(0.01, abs=1e-9)
    assert m["squats"][0]["drop_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["switch_timing_err_max_s"] is None and m["landing_err_max_m"] is None


# ------------------------------------------------------------------------------------------
# Friction


@pytest.mark.parametrize("size", [(0.2043, 0.1241), (0.17, 0.06), (0.1, 0.1)])
def test_equivalent_friction_radius_against_numeric_integration(size):
    from scipy.integrate import dblquad

    L, W = size
    quarter, _ = dblquad(lambda y, x: math.hypot(x, y), 0, L / 2, 0, W / 2, epsabs=1e-12, epsrel=1e-10)
    assert equivalent_friction_radius(L, W) == pytest.approx(4 * quarter / (L * W), rel=1e-8)


def test_yaw_friction_ratio_of_a_spin_about_the_support_sole(robot):
    """Whole robot spinning about the vertical through the left sole centre at alpha rad/s^2.

    The contact yaw moment about that axis is I_axis * alpha (I_axis = centroidal Izz + m d^2,
    invariant under the spin) and f_z = m g: ratio = I_axis alpha / (mu m g r_eq).
    """
    q0 = robot.standing_q()
    p = robot.sole_placement(q0, "left").translation.copy()
    p[2] = 0.0
    alpha, n, mu = 2.0, 40, 0.5
    t = np.arange(n) * DT
    M0 = pin.XYZQUATToSE3(q0[:7])
    Q = np.tile(q0, (n, 1))
    for k, tk in enumerate(t):
        th = 0.5 * alpha * tk**2
        Rz = pin.SE3(pin.rpy.rpyToMatrix(0, 0, th), np.zeros(3))
        W = pin.SE3(np.eye(3), p) * Rz * pin.SE3(np.eye(3), -p)
        Q[k, :7] = pin.SE3ToXYZQUAT(W * M0)
    model = robot.model
    data = model.createData()
    pin.ccrba(model, data, q0, np.zeros(model.nv))
    mass = pin.computeTotalMass(model)
    c = data.com[0]
    I_axis = data.Ig.inertia[2, 2] + mass * ((c[0] - p[0]) ** 2 + (c[1] - p[1]) ** 2)
    g = -model.gravity.linear[2]
    expected = I_axis * alpha / (mu * mass * g * equivalent_friction_radius(*robot.sole_size))
    robot = dataclasses.replace(robot, contact=robot.contact.with_mu(mu))
    ev = evaluate(make_motion(robot, Q, [True, False]), robot=robot, collision_stride=0)
    np.testing.assert_allclose(ev.series["yaw_ratio"], expected, rtol=1e-6)
    assert ev.metrics["yaw_friction_ratio_max"] == pytest.approx(expected, rel=1e-6)
    assert ev.metrics["yaw_friction_foot"] == "left"


def test_polygon_helpers():
    hull = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))
    assert len(hull) == 4
    assert signed_distance([0.5, 0.25], hull) == pytest.approx(0.25)
    assert signed_distance([2.0, 0.5], hull) == pytest.approx(-1.0)
    assert signed_distance([2.0, 2.0], hull) == pytest.approx(-math.sqrt(2))
