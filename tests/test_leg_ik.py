"""Leg inverse kinematics (ocp_dance.robots.leg_ik) on the registry robots."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.robots import load_robot
from ocp_dance.robots.leg_ik import SIDES, solve_legs, solve_legs_trajectory

ROBOTS = ["talos", "g1"]


def _errors(robot, q, feet):
    pos, rot = [], []
    for s, target in feet.items():
        M = robot.sole_placement(q, s)
        pos.append(np.linalg.norm(M.translation - target.translation))
        rot.append(np.linalg.norm(pin.log3(target.rotation.T @ M.rotation)))
    return max(pos), max(rot)


def _random_legs(robot, rng, spread=0.4):
    """Standing posture with random leg joints (within limits) and a perturbed root."""
    m = robot.model
    qs = robot.standing_q()
    q = qs.copy()
    for i in range(2):
        lq = robot.leg_q[i]
        q[lq] = np.clip(qs[lq] + rng.uniform(-spread, spread, 6), m.lowerPositionLimit[lq], m.upperPositionLimit[lq])
    dv = np.zeros(m.nv)
    dv[:6] = rng.uniform(-0.1, 0.1, 6)
    return pin.integrate(m, q, dv)


@pytest.mark.parametrize("name", ROBOTS)
def test_round_trip_recovers_feet(name):
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    qs = robot.standing_q()
    legs = np.concatenate(list(robot.leg_q))
    for _ in range(20):
        q_true = _random_legs(robot, rng)
        base = pin.XYZQUATToSE3(q_true[:7])
        feet = {s: robot.sole_placement(q_true, s) for s in SIDES}
        q, info = solve_legs(robot, qs, base, feet)
        assert info["converged"], info
        pos, rot = _errors(robot, q, feet)
        assert pos < 1e-6 and rot < 1e-6
        assert max(info["pos_error"].values()) < 1e-9 and max(info["rot_error"].values()) < 1e-9
        assert np.allclose(pin.XYZQUATToSE3(q[:7]).homogeneous, base.homogeneous, atol=1e-12)
        others = np.setdiff1d(np.arange(7, robot.nq), legs)
        assert np.array_equal(q[others], qs[others])  # the rest of q unchanged
        assert max(info["iterations"].values()) <= 50
        assert info["knee_margin"].shape == (2,)


@pytest.mark.parametrize("name", ROBOTS)
def test_out_of_reach_returns_best_iterate(name):
    robot = load_robot(name)
    qs = robot.standing_q()
    base = pin.XYZQUATToSE3(qs[:7])
    feet = {s: robot.sole_placement(qs, s) for s in SIDES}
    feet["left"] = pin.SE3(np.eye(3), feet["left"].translation + np.array([0.0, 0.0, -0.5]))
    q, info = solve_legs(robot, qs, base, feet)  # no exception
    assert not info["converged"]
    assert not info["converged_side"]["left"] and info["converged_side"]["right"]
    pos, _ = _errors(robot, q, {"left": feet["left"]})
    assert pos == pytest.approx(info["pos_error"]["left"], abs=1e-12)  # q is the reported iterate
    start, _ = _errors(robot, qs, {"left": feet["left"]})
    assert pos < start - 0.05                      # best iterate: the leg stretched towards it
    assert not info["knee_ok"][0]                  # the stretched knee is below the margin


def test_joint_limits_reported_not_clipped():
    robot = load_robot("talos")
    qs = robot.standing_q()
    base = pin.XYZQUATToSE3(qs[:7])
    left = robot.sole_placement(qs, "left") * pin.SE3(pin.rpy.rpyToMatrix(0, 0, -0.8), np.zeros(3))
    q, info = solve_legs(robot, qs, base, {"left": left})
    assert info["converged"]
    assert not info["within_limits"]
    names = [v[0] for v in info["limit_violations"]]
    assert robot.leg_joints["left"][0] in names
    j = robot.model.joints[robot.model.getJointId(robot.leg_joints["left"][0])].idx_q
    assert q[j] < robot.model.lowerPositionLimit[j] - 0.1  # not clipped


@pytest.mark.parametrize("name", ROBOTS)
def test_trajectory_warm_start(name):
    robot = load_robot(name)
    qs = robot.standing_q()
    N = 40
    bases, feet = [], []
    f0 = {s: robot.sole_placement(qs, s) for s in SIDES}
    for k in range(N):
        t = k / (N - 1)
        b = pin.XYZQUATToSE3(qs[:7])
        b.translation += np.array([0.02 * np.sin(2 * np.pi * t), 0.03 * np.sin(2 * np.pi * t), -0.05 * t])
        b.rotation = pin.rpy.rpyToMatrix(0.0, 0.05 * t, 0.1 * np.sin(np.pi * t))
        lf = pin.SE3(f0["left"].rotation, f0["left"].translation + np.array([0.05 * t, 0, 0.04 * np.sin(np.pi * t)]))
        bases.append(b)
        feet.append({"left": lf, "right": f0["right"]})
    Q, infos = solve_legs_trajectory(robot, qs, bases, feet)
    assert Q.shape == (N, robot.nq)
    for k in range(N):
        assert infos[k]["converged"]
        pos, rot = _errors(robot, Q[k], feet[k])
        assert pos < 1e-6 and rot < 1e-6
    assert max(max(i["iterations"].values()) for i in infos[1:]) <= 5  # warm started
