"""Feed-forward torques: inverse dynamics with the soles' forces distributed by a QP.

Checked against an independent reference (in single support the torques are unique: the
sole's wrench from the root's Newton-Euler rows, by a 6x6 solve) and in MuJoCo (with the
feed-forward, the servos of a standing robot hardly need to deflect)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
import pinocchio as pin  # noqa: E402

from ocp_dance.robots import load_robot  # noqa: E402
from ocp_dance.robots.leg_ik import solve_legs_trajectory  # noqa: E402
from ocp_dance.sim.feedforward import feedforward_torques  # noqa: E402
from ocp_dance.sim.run import simulate  # noqa: E402

from test_sim_run import motion_of  # noqa: E402


def _over_left_foot(robot):
    """A static posture standing on the left sole, the base above it, the right foot 5 cm up."""
    q0 = robot.standing_q()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    feet = {}
    for i, side in enumerate(("left", "right")):
        M = data.oMf[robot.sole_frame_ids[i]]
        feet[side] = pin.SE3(M.rotation, M.translation + M.rotation @ np.asarray(robot.sole_offsets[i]))
    com = pin.centerOfMass(robot.model, data, q0)
    R0 = pin.Quaternion(q0[3:7]).toRotationMatrix()
    base = pin.SE3(R0, q0[:3] + np.array([0.0, feet["left"].translation[1] - com[1], 0.0]))
    feet["right"] = pin.SE3(feet["right"].rotation, feet["right"].translation + [0, 0, 0.05])
    Q, infos = solve_legs_trajectory(robot, q0, [base], [feet])
    assert infos[0]["converged"]
    return Q[0]


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_single_support_torques_are_the_unique_static_ones(name):
    robot = load_robot(name)
    q = _over_left_foot(robot)
    t = np.arange(0.0, 0.05 + 1e-9, 0.005)
    m = motion_of(robot, t, np.tile(q, (len(t), 1)))
    m.contact[:, 1] = False
    tau, res = feedforward_torques(m, robot)
    # reference: the left sole's wrench w balances gravity on the root: J_b^T w = g_b
    model, data = robot.model, robot.model.createData()
    g = pin.computeGeneralizedGravity(model, data, q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    fid = robot.sole_frame_ids[0]
    J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    w = np.linalg.solve(J[:, :6].T, g[:6])
    ref = g[6:] - J[:, 6:].T @ w
    assert np.all(res < 1e-3 * robot.mass * 9.81)
    assert np.max(np.abs(tau - ref)) < 1e-3 * np.max(np.abs(ref)), np.max(np.abs(tau - ref))


def test_feedforward_takes_the_load_off_the_servos():
    robot = load_robot("talos")
    t = np.arange(0.0, 1.0 + 1e-9, 0.005)
    m = motion_of(robot, t, np.tile(robot.standing_q(), (len(t), 1)))
    with_ff = simulate(m, robot)
    without = simulate(m, robot, feedforward=False)
    assert with_ff.completed and without.completed
    assert with_ff.tracking_err_rms_rad < 0.3 * without.tracking_err_rms_rad, (
        with_ff.tracking_err_rms_rad, without.tracking_err_rms_rad)


def test_evaluator_reports_the_torque_ratio_of_the_unique_static_torques():
    from ocp_dance.evaluate import evaluate

    robot = load_robot("talos")
    q = _over_left_foot(robot)
    t = np.arange(0.0, 0.05 + 1e-9, 0.005)
    m = motion_of(robot, t, np.tile(q, (len(t), 1)))
    m.contact[:, 1] = False
    model, data = robot.model, robot.model.createData()
    g = pin.computeGeneralizedGravity(model, data, q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, robot.sole_frame_ids[0], pin.LOCAL_WORLD_ALIGNED)
    ref = g[6:] - J[:, 6:].T @ np.linalg.solve(J[:, :6].T, g[:6])
    ratio = np.abs(ref) / model.effortLimit[6:]
    met = evaluate(m, robot=robot, collision_stride=0).metrics
    assert met["torque_ratio_max"] == pytest.approx(ratio.max(), rel=1e-3)
    assert met["torque_ratio_joint"] == model.names[1 + int(np.argmax(ratio)) + 1]
    assert met["torque_over_limit_fraction"] == (1.0 if ratio.max() > 1 else 0.0)


def test_double_support_follows_the_planned_split_in_mujoco():
    """A standing Motion whose plan puts 70 % of the weight on the left sole: MuJoCo's measured
    sole forces follow that split (the QP alone, which knows no plan, splits it about evenly)."""
    robot = load_robot("talos")
    t = np.arange(0.0, 1.0 + 1e-9, 0.005)
    m = motion_of(robot, t, np.tile(robot.standing_q(), (len(t), 1)))
    mg = float(sum(I.mass for I in robot.model.inertias)) * 9.81
    share = {}
    for name, ff in (("qp", None), ("plan", np.tile([0.7 * mg, 0.3 * mg], (len(t), 1)))):
        m.foot_force = ff
        rep = simulate(m, robot)
        F = rep.series["sole_force"][50:, :, 2]  # after 0.5 s, in N
        share[name] = float(np.mean(F[:, 0] / F.sum(axis=1)))
    assert abs(share["plan"] - 0.7) < 0.05, share
    assert abs(share["qp"] - 0.5) < 0.1, share
