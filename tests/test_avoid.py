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
