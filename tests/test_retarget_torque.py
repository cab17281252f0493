"""Upper-body torque limiting of the retargeted trajectory (ocp_dance.retarget.torque)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.retarget.torque import limit_upper_body_torque, upper_body_parts
from ocp_dance.robots import load_robot


def test_parts_are_the_torso_and_its_branches():
    talos = load_robot("talos")
    names = {k: [talos.upper_body_joints[c] for c in v] for k, v in upper_body_parts(talos).items()}
    assert names["torso"] == ["torso_1_joint", "torso_2_joint"]
    assert names["arm_left_1_joint"][:2] == ["arm_left_1_joint", "arm_left_2_joint"]
    assert len(names["arm_left_1_joint"]) == 8 and names["head_1_joint"] == ["head_1_joint", "head_2_joint"]
    g1 = load_robot("g1")
    parts = upper_body_parts(g1)
    assert [g1.upper_body_joints[c] for c in parts["torso"]] == ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]
    assert sorted(sum(parts.values(), [])) == list(range(len(g1.upper_body_joints)))


def _raise_arms(robot, t, angle):
    """The standing upper body with both shoulder rolls raised to ``angle`` [rad] (sideways)
    over the first half of ``t`` by a smootherstep, then held."""
    uq = np.tile(robot.standing_q()[np.asarray(robot.upper_body_q)], (len(t), 1))
    s = np.clip(t / (t[-1] / 2), 0, 1)
    s = s ** 3 * (10 - 15 * s + 6 * s ** 2)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        c = list(robot.upper_body_joints).index(f"arm_{side}_2_joint")
        uq[:, c] += sign * angle * s
    return uq


def test_raised_arms_come_down_to_the_limits_and_a_feasible_motion_is_kept():
    robot = load_robot("talos")
    t = np.arange(0.0, 2.0 + 1e-9, 0.005)
    uq = _raise_arms(robot, t, 1.4)
    model, data = robot.model, robot.model.createData()
    q = robot.standing_q()
    eff = model.effortLimit[np.asarray(robot.upper_body_v)]

    def gravity_ratio(u):  # static torques by another Pinocchio algorithm
        q[np.asarray(robot.upper_body_q)] = u
        return np.max(np.abs(pin.computeGeneralizedGravity(model, data, q)[np.asarray(robot.upper_body_v)]) / eff)

    assert gravity_ratio(uq[-1]) > 1.15  # arms held out sideways: over the shoulder roll's 22 N m
    out, rep = limit_upper_body_torque(robot, t, uq, margin=0.3)
    assert rep.ratio_before > 1.15 and rep.ratio_after <= 0.7 + 1e-6
    assert gravity_ratio(out[-1]) <= 0.7 + 1e-6
    assert rep.parts["arm_left_1_joint"]["min_factor"] < 0.8
    # smooth: the factor's change adds no acceleration spike beyond the raise's own
    acc = np.abs(np.diff(out, 2, axis=0)).max() / 0.005 ** 2
    acc0 = np.abs(np.diff(uq, 2, axis=0)).max() / 0.005 ** 2
    assert acc < 2.0 * acc0
    # a small raise is inside the limits: returned unchanged
    small = _raise_arms(robot, t, 0.2)
    kept, rep2 = limit_upper_body_torque(robot, t, small, margin=0.3)
    assert rep2.rounds == 0 and np.array_equal(kept, small)


@pytest.mark.parametrize("margin", [0.0, 0.5])
def test_margin_sets_the_ceiling(margin):
    robot = load_robot("talos")
    t = np.arange(0.0, 1.0 + 1e-9, 0.005)
    _, rep = limit_upper_body_torque(robot, t, _raise_arms(robot, t, 1.4), margin=margin)
    assert rep.ratio_after <= 1.0 - margin + 1e-6
