"""avoid_arm_collisions: arm abduction bumps against self-collision (Talos)."""

from __future__ import annotations

import numpy as np
import pytest

from ocp_dance.retarget.avoid import avoid_arm_collisions
from ocp_dance.robots import load_robot
from ocp_dance.robots.collision import SelfCollision

FS = 200.0  # Hz
PAD = 0.25  # s, the bump taper (default of avoid_arm_collisions)


@pytest.fixture(scope="module")
def robot():
    return load_robot("talos")


@pytest.fixture(scope="module")
def checker(robot):
    return SelfCollision(robot)


def roll_joint(robot, side):
    return next(j for j, d in robot.upper_body_map.items() if d.angle == f"{side}_shoulder_roll")


def swing_in(robot, side, depth=0.35):
    """2 s at 200 Hz, standing upper body; over [0.5, 1.5] s the ``side`` shoulder roll is
    driven inward (adduction, toward and past the body) by up to ``depth`` rad with a
    raised-cosine profile, then back. Returns (t, upper_q, column of the roll joint)."""
    j = roll_joint(robot, side)
    d = robot.upper_body_map[j]
    c = robot.upper_body_joints.index(j)
    t = np.arange(int(2 * FS)) / FS
    u = np.tile(robot.standing_q()[robot.upper_body_q], (len(t), 1))
    w = np.where((t >= 0.5) & (t <= 1.5), 0.5 * (1 - np.cos(2 * np.pi * (t - 0.5))), 0.0)
    outward = d.sign * (1.0 if side == "left" else -1.0)
    u[:, c] -= outward * depth * w
    return t, u, c


def joint_limits(robot, name):
    m = robot.model
    jid = m.getJointId(name)
    iq, iv = m.joints[jid].idx_q, m.joints[jid].idx_v
    return robot.q_lower[iq - 7], robot.q_upper[iq - 7], robot.v_max[iv - 6]


@pytest.mark.parametrize("side", ["left", "right"])
def test_swing_into_body_is_fixed(robot, checker, side):
    t, u, c = swing_in(robot, side)
    out, rep = avoid_arm_collisions(robot, t, u, checker=checker)
    r, other = rep.sides[side], rep.sides["right" if side == "left" else "left"]
    assert len(r.frames_before) > 20 and r.min_distance_before < 0.0
    assert len(r.frames_after) == 0 and r.min_distance_after >= rep.margin
    assert rep.ok and r.iterations >= 1 and 0.05 <= r.max_abduction < 0.6
    assert len(other.frames_before) == 0 and other.iterations == 0
    # only the shoulder-roll column changes, outward
    others = np.arange(u.shape[1]) != c
    assert np.array_equal(out[:, others], u[:, others])
    dirn = robot.upper_body_map[roll_joint(robot, side)].sign * (1.0 if side == "left" else -1.0)
    assert np.all(dirn * (out[:, c] - u[:, c]) >= -1e-12)
    # independent full-resolution check with the standing legs: the margin holds everywhere
    sc = SelfCollision(robot)
    q = robot.standing_q()
    worst = np.inf
    for k in range(0, len(t), 5):
        q[robot.upper_body_q] = out[k]
        worst = min(worst, sc.min_distance(q)[0])
    assert worst > 0.0


def test_far_frames_unchanged(robot, checker):
    t, u, c = swing_in(robot, "left")
    out, rep = avoid_arm_collisions(robot, t, u, checker=checker)
    hit = t[rep.sides["left"].frames_before]
    step = 2 / FS  # stride 2
    far = (t < hit.min() - PAD - step) | (t > hit.max() + PAD + step)
    assert far.sum() > 100
    assert np.max(np.abs(out[far] - u[far])) <= 1e-12
    assert np.any(np.abs(out[~far] - u[~far]) > 0.01)


def test_position_and_velocity_limits(robot, checker):
    t, u, c = swing_in(robot, "left", depth=0.6)  # input well below the joint's lower limit
    name = roll_joint(robot, "left")
    lo, hi, vmax = joint_limits(robot, name)
    assert u[:, c].min() < lo
    out, rep = avoid_arm_collisions(robot, t, u, checker=checker)
    y = out[:, c]
    assert np.all((y >= lo - 1e-12) & (y <= hi + 1e-12))
    assert np.max(np.abs(np.diff(y))) * FS <= 0.9 * vmax * (1 + 1e-9)
    assert rep.ok


def test_velocity_cap_acts(robot, checker):
    """A large per-iteration step on a short taper makes the bump too fast: the cap acts."""
    t, u, c = swing_in(robot, "left", depth=0.6)
    _, _, vmax = joint_limits(robot, roll_joint(robot, "left"))
    out, rep = avoid_arm_collisions(robot, t, u, step=0.5, pad=0.02, checker=checker)
    assert rep.sides["left"].velocity_limited
    assert np.max(np.abs(np.diff(out[:, c]))) * FS <= 0.9 * vmax * (1 + 1e-9)


def test_collision_free_unchanged(robot, checker):
    t, u, c = swing_in(robot, "left", depth=-0.4)  # swing outward (abduction): free
    out, rep = avoid_arm_collisions(robot, t, u, checker=checker)
    assert np.array_equal(out, u) and out is not u
    assert rep.ok and rep.iterations == 0
    for r in rep.sides.values():
        assert len(r.frames_before) == 0 and r.max_abduction == 0.0
        assert r.min_distance_before == r.min_distance_after >= rep.margin


def test_bad_shapes(robot):
    t = np.arange(10) / FS
    with pytest.raises(ValueError):
        avoid_arm_collisions(robot, t, np.zeros((10, 3)))
    with pytest.raises(ValueError):
        avoid_arm_collisions(robot, t, np.zeros((10, len(robot.upper_body_joints))), stride=0)


def forward_step_with_hand_before_thigh(robot):
    """2 s: a 35 cm right STEP forward (the task sequence, its leg-IK nominal ``Q``) and an
    upper body ``u`` with the right hand held in front of the right thigh: clear of the
    standing thigh (12 mm), in the way of the thigh swinging forward (-32 mm on the nominal).
    Returns ``(seq, t, Q, u)``."""
    from ocp_dance.ocp.problem import nominal_body
    from ocp_dance.tasks.model import Stand, Step, TaskSequence

    fy = robot.foot_y
    seq = TaskSequence("test", 200, [Stand(0.0, 0.5), Step("right", 0.5, 1.3, [0.35, -2 * fy], 0.0, 0.0),
                                     Stand(1.3, 2.0)],
                       {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0], "waist_height": robot.execution.h_w})
    t = np.arange(0.0, 2.0, 1 / FS)
    u = np.tile(robot.standing_q()[robot.upper_body_q], (len(t), 1))
    ubj = list(robot.upper_body_joints)
    for j, val in (("arm_right_1_joint", 0.5), ("arm_right_2_joint", -0.1), ("arm_right_4_joint", -0.3)):
        u[:, ubj.index(j)] = val
    return seq, t, nominal_body(robot, seq, t), u


def test_nominal_body_is_the_task_motion_and_moves_the_arms_off_a_swinging_thigh(robot, checker):
    """nominal_body puts the soles on the task processors' sole trajectories (checked by
    Pinocchio forward kinematics); a hand held where the standing thigh is clear but the
    forward-swinging thigh is not is found (and abducted) only against the nominal legs."""
    import pinocchio as pin

    from ocp_dance.tasks.processors import task_trajectories

    seq, t, Q, u = forward_step_with_hand_before_thigh(robot)
    tt = task_trajectories(seq, robot.execution, t)
    data = robot.model.createData()
    for k in range(0, len(t), 20):
        pin.framesForwardKinematics(robot.model, data, Q[k])
        for i, side in enumerate(("left", "right")):
            M = data.oMf[robot.model.getFrameId(robot.sole_frames[i])]
            p = M.translation + M.rotation @ np.asarray(robot.sole_offsets[i])
            np.testing.assert_allclose(p, tt.sole_pos[side][k], atol=1e-6)
    _, rep_std = avoid_arm_collisions(robot, t, u, checker=checker)
    out, rep_nom = avoid_arm_collisions(robot, t, u, checker=checker, body_q=Q)
    assert len(rep_std.sides["right"].frames_before) == 0  # the standing legs hide it
    assert len(rep_nom.sides["right"].frames_before) > 0 and rep_nom.sides["right"].min_distance_before < 0
    assert rep_nom.ok and rep_nom.sides["right"].max_abduction > 0
    # independent re-check of the output against the moving legs
    for k in range(0, len(t), 2):
        q = Q[k].copy()
        q[robot.upper_body_q] = out[k]
        assert checker.distances(q).min() >= 0.01 - 1e-9, t[k]


def test_speed_cap_leaves_no_velocity_kink():
    """The speed cap scales half-oscillations by different factors, which meet with a velocity
    kink (an acceleration spike at 5 ms); the avoidance smooths what the cap changed: the
    result is within the cap and no sharper than its input."""
    from ocp_dance.retarget.avoid import _smooth_cap
    from ocp_dance.retarget.limits import limit_velocity

    dt = 0.005
    t = np.arange(0.0, 4.0, dt)
    x = 1.0 + (0.3 + 0.4 * np.sin(np.pi * t / 4) ** 2) * np.sin(2 * np.pi * 1.5 * t)  # growing swings

    def acc(y):
        return np.abs(np.diff(y, 2)).max() / dt ** 2

    raw, smooth = limit_velocity(x, dt, 3.0, 0.0, 2.9), _smooth_cap(x, dt, 3.0, 0.0, 2.9)
    assert acc(raw) > 1.5 * acc(x)  # the kinks this is about
    assert acc(smooth) <= acc(x)
    assert np.abs(np.diff(smooth)).max() / dt <= 3.0 * (1 + 1e-9)


def test_leg_margin_keeps_more_room_to_the_legs_only(robot, checker):
    """leg_margin asks more clearance between an arm and a leg than ``margin`` elsewhere: the
    hand in front of the thigh ends 4 cm from the moving legs, while the arm's standing 12 mm
    to the torso (above ``margin``) is left as it is."""
    _, t, Q, u = forward_step_with_hand_before_thigh(robot)
    ubj = list(robot.upper_body_joints)
    out, rep = avoid_arm_collisions(robot, t, u, leg_margin=0.04, checker=checker, body_q=Q)
    assert rep.ok
    geom = checker.geom
    names = [(geom.geometryObjects[cp.first].name, geom.geometryObjects[cp.second].name) for cp in geom.collisionPairs]
    arm = ("arm_right", "gripper_right")
    arm_leg = np.array([(a.startswith(arm) and b.startswith("leg_")) or (b.startswith(arm) and a.startswith("leg_"))
                        for a, b in names])
    assert arm_leg.any()
    for k in range(0, len(t), 2):
        q = Q[k].copy()
        q[robot.upper_body_q] = out[k]
        assert checker.distances(q)[arm_leg].min() >= 0.04 - 1e-9, t[k]
    # the left arm, far from every leg, is untouched
    c_left = ubj.index("arm_left_2_joint")
    assert np.array_equal(out[:, c_left], u[:, c_left])
