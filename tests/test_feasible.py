"""The standing heights a robot can hold (:mod:`ocp_dance.robots.feasible`): the static single
support torques against Pinocchio's RNEA with the contact force as an external force, the
single-support stance, and G1's intervals against stances solved at their ends."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.robots import load_robot
from ocp_dance.robots.feasible import height_ranges, single_support, static_torques


@pytest.fixture(scope="module")
def g1():
    return load_robot("g1")


def test_single_support_puts_the_com_above_the_sole_and_keeps_the_sole(g1):
    q2 = g1.standing_q()
    q1 = single_support(g1, q2, 0)
    data = g1.model.createData()
    com = pin.centerOfMass(g1.model, data, q1)
    sole = g1.sole_placement(q1, "left")
    assert np.allclose(com[:2], sole.translation[:2], atol=1e-8)
    assert np.allclose(sole.homogeneous, g1.sole_placement(q2, "left").homogeneous, atol=1e-8)
    # the other leg is untouched
    assert np.array_equal(q1[g1.leg_q[1]], q2[g1.leg_q[1]])


def test_static_torques_match_rnea_with_the_sole_force_as_an_external_force(g1):
    q = single_support(g1, g1.standing_q(), 0)
    tau, f = static_torques(g1, q, 0)
    m, data = g1.model, g1.model.createData()
    assert f[2] == pytest.approx(pin.computeTotalMass(m) * 9.81, rel=1e-3)  # the whole weight
    assert np.allclose(f[[0, 1, 3, 4, 5]], 0.0, atol=1e-6)  # CoM above the centre: no moment
    # independent reference: RNEA at rest with the sole's wrench applied to its joint
    pin.framesForwardKinematics(m, data, q)
    fid = g1.sole_frame_ids[0]
    j = m.frames[fid].parentJoint
    centre = g1.sole_placement(q, "left").translation
    w_world = pin.Force(f[:3], f[3:])  # at the sole centre, world axes
    at_joint = pin.SE3(data.oMi[j].rotation, data.oMi[j].translation).actInv(
        pin.SE3(np.eye(3), centre).act(w_world))
    fext = [pin.Force.Zero() for _ in range(m.njoints)]
    fext[j] = at_joint
    full = pin.rnea(m, data, q, np.zeros(m.nv), np.zeros(m.nv), fext)
    assert np.allclose(full[:6], 0.0, atol=1e-6)
    assert np.allclose(full[6:], tau, atol=1e-6)


def test_g1_heights_match_stances_solved_at_their_ends(g1):
    hr = height_ranges(g1, samples=None)
    lo, hi = hr.limits
    assert hi == pytest.approx(hr.knee_margin) and hi < hr.extended
    assert any("ankle_pitch" in j for j in hr.limit_joints)
    assert lo < g1.execution.h_w < hi and hr.effort is not None and hr.effort[0] <= g1.execution.h_w
    # just above the lower end: a stance inside the limits; well below it: the ankles' limits broken
    g1.standing_q(lo + 0.002)
    below = hr.at(lo - 0.02)
    assert below.outside and any("ankle_pitch" in o for o in below.outside)
    # the knee margin: above hi the knees are straighter than theta_s
    assert hr.at(hi + 0.0005).bend < g1.execution.theta_s + 0.03
