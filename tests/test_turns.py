"""A dancer's turns kept within the hips' yaw range and speed (ocp_dance.scale.adapt_turns),
checked by the leg IK (Pinocchio), not by the rule's own formula."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.scale import adapt_turns, hip_yaws
from ocp_dance.tasks.model import Stand, Step, TaskSequence
from ocp_dance.tasks.processors import support_phases
from ocp_dance.robots.leg_ik import solve_legs


def one_step(yaw_f: float, psi_f: float, swing_s: float = 1.0) -> TaskSequence:
    """The left foot steps 0.2 m beside the right one and lands turned by yaw_f on it."""
    tasks = [Stand(0.0, 0.5), Step("left", 0.5, 0.5 + swing_s, [0.0, 0.2], yaw_f, psi_f), Stand(0.5 + swing_s, 2.5)]
    return TaskSequence("test", 120.0, tasks, {"left_sole": [0.0, 0.1, 0.0], "right_sole": [0.0, -0.1, 0.0],
                                               "waist_height": 0.97})


def landing_ik(robot, seq: TaskSequence) -> dict:
    """The leg IK of the landing stance: both soles where the sequence puts them, the root at
    h_w above their midpoint, turned halfway between them (the waist yaw psi_f is only the
    OCP's reference)."""
    feet = support_phases(seq)[-1].feet  # (left, right) (x, y, yaw) after the STEP
    psi = math.atan2(math.sin(feet[0][2]) + math.sin(feet[1][2]), math.cos(feet[0][2]) + math.cos(feet[1][2]))
    base = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, psi), np.array([*(0.5 * (feet[0][:2] + feet[1][:2])), robot.execution.h_w]))
    targets = {s: pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, float(f[2])), np.array([f[0], f[1], 0.0]))
               for s, f in zip(("left", "right"), feet)}
    _, info = solve_legs(robot, robot.standing_q(), base, targets)
    return info


def test_hip_yaw_joints_are_found(talos, g1):
    h = hip_yaws(talos)
    assert h["left"]["joint"] == "leg_left_1_joint" and h["right"]["joint"] == "leg_right_1_joint"
    assert h["left"]["range"] == pytest.approx((-0.349066, 1.5708), abs=1e-4)
    assert hip_yaws(g1)["left"]["joint"] == "left_hip_yaw_joint"  # after pitch and roll


def test_a_turn_beyond_the_hips_is_reduced_to_what_the_legs_reach(talos):
    """The left foot turned 60 deg inwards on the right one needs 30 deg of internal rotation
    from each of Talos' hips, which allow 20: the leg IK leaves the limits as danced and
    stays within them once adapted; the landing position is kept."""
    seq = one_step(-math.radians(60), -math.radians(30))
    assert not landing_ik(talos, seq)["within_limits"]
    rec = adapt_turns(seq, talos)
    st = seq.steps[0]
    assert len(rec["steps"]) == 1 and rec["steps"][0]["dancer_yaw_rad"] == pytest.approx(-math.radians(60))
    h = rec["hip_yaw"]
    assert st.yaw_f == pytest.approx(h["left"]["range"][0] - h["right"]["range"][1] + 0.04)
    assert st.r_f == [0.0, 0.2]
    info = landing_ik(talos, seq)
    assert info["converged"] and info["within_limits"], info["limit_violations"]


def test_a_turn_faster_than_the_hips_is_slowed(talos):
    """A 1.2 rad pivot in a 0.2 s swing asks 11 rad/s of the two 3.87 rad/s hip yaws at a
    smooth profile's peak: it is cut to what 0.9 of their speed gives."""
    seq = one_step(1.2, 0.6, swing_s=0.2)
    adapt_turns(seq, talos)
    assert seq.steps[0].yaw_f == pytest.approx(0.9 * 2 * 3.87 / 1.875 * 0.2, rel=1e-3)


def test_turns_within_the_hips_are_kept(talos):
    seq = one_step(math.radians(30), math.radians(15))
    rec = adapt_turns(seq, talos)
    assert rec["steps"] == [] and seq.steps[0].yaw_f == pytest.approx(math.radians(30))
