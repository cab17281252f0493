"""Whole-body ZMP (ocp_dance.zmp) against statics, inverse dynamics and the cart-table model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.robots import load_robot
from ocp_dance.robots.leg_ik import SIDES, solve_legs
from ocp_dance.zmp import finite_difference_derivatives, multibody_zmp, zmp_from_accelerations

ROBOTS = ["talos", "g1"]
G = 9.81


def _wiggle(robot, N=120, dt=0.01, amp=0.15):
    """A smooth whole-body motion: root translating and rotating, every joint moving."""
    m = robot.model
    qs = robot.standing_q()
    t = np.arange(N) * dt
    phase = np.arange(m.nv)
    Q = np.array([pin.integrate(m, qs, amp * np.sin(2.0 * tt + phase) * np.r_[0.3, 0.2, 0.1, 1, 1, 1, np.ones(m.nv - 6)])
                  for tt in t])
    return Q, dt


@pytest.mark.parametrize("name", ROBOTS)
def test_static_zmp_is_com_projection(name):
    robot = load_robot(name)
    for q in (robot.standing_q(), _wiggle(robot)[0][37]):
        Z, C = multibody_zmp(robot.model, np.tile(q, (5, 1)), 0.01)
        assert Z.shape == (5, 2) and C.shape == (5, 3)
        np.testing.assert_allclose(Z, C[:, :2], atol=1e-9)
        np.testing.assert_allclose(C[0], pin.centerOfMass(robot.model, robot.model.createData(), q), atol=1e-12)


@pytest.mark.parametrize("name", ROBOTS)
def test_com_outside_feet_gives_zmp_outside(name):
    robot = load_robot(name)
    qs = robot.standing_q()
    feet = {s: robot.sole_placement(qs, s) for s in SIDES}
    base = pin.XYZQUATToSE3(qs[:7])
    base.translation += np.array([robot.sole_size[0], 0.0, -0.05])  # hips pushed forward
    q, info = solve_legs(robot, qs, base, feet)
    assert info["converged"]
    Z, C = multibody_zmp(robot.model, np.tile(q, (3, 1)), 0.01)
    front = max(f.translation[0] for f in feet.values()) + robot.sole_size[0] / 2
    assert C[1, 0] > front                     # the CoM is beyond the toes
    assert Z[1, 0] > front                     # and so is the ZMP (the pose cannot be held)
    np.testing.assert_allclose(Z[1], C[1, :2], atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
def test_moving_zmp_matches_rnea_base_wrench(name):
    robot = load_robot(name)
    m = robot.model
    Q, dt = _wiggle(robot)
    Z, C = multibody_zmp(m, Q, dt)
    V, A = finite_difference_derivatives(m, Q, dt)
    d = m.createData()
    for k in range(len(Q)):
        tau = pin.rnea(m, d, Q[k], V[k], A[k])
        oMb = pin.XYZQUATToSE3(Q[k][:7])            # free-flyer placement = its configuration
        w = oMb.act(pin.Force(tau[:6]))             # total contact wrench, world, about origin
        ref = np.array([-w.angular[1], w.angular[0]]) / w.linear[2]
        np.testing.assert_allclose(Z[k], ref, atol=1e-6)
        np.testing.assert_allclose(zmp_from_accelerations(m, Q[k], V[k], A[k]), ref, atol=1e-9)
    assert np.ptp(Z - C[:, :2], axis=0).min() > 1e-3  # the motion does move the ZMP off the CoM


@pytest.mark.parametrize("name", ROBOTS)
def test_joint_polynomial_motion_matches_exact_state(name):
    """Quadratic joint motion (fixed root): the finite differences are exact."""
    robot = load_robot(name)
    m = robot.model
    qs = robot.standing_q()
    rng = np.random.default_rng(3)
    v0, a0 = np.zeros(m.nv), np.zeros(m.nv)
    v0[6:], a0[6:] = rng.uniform(-0.5, 0.5, m.nv - 6), rng.uniform(-2, 2, m.nv - 6)
    N, dt = 30, 0.01
    t = np.arange(N) * dt
    Q = np.array([pin.integrate(m, qs, v0 * tt + 0.5 * a0 * tt**2) for tt in t])
    Z, _ = multibody_zmp(m, Q, dt)
    for k in range(N):
        ref = zmp_from_accelerations(m, Q[k], v0 + a0 * t[k], a0)
        np.testing.assert_allclose(Z[k], ref, atol=1e-8)


@pytest.mark.parametrize("name", ROBOTS)
def test_cart_table_rigid_translation(name):
    """Rigid translation with horizontal CoM acceleration linear in time: p = c - c_z / g c̈."""
    robot = load_robot(name)
    m = robot.model
    qs = robot.standing_q()
    N, dt = 50, 0.01
    t = np.arange(N) * dt
    acc0, jerk = np.array([1.5, -0.8]), np.array([-4.0, 3.0])     # [m/s^2], [m/s^3]
    Q = np.tile(qs, (N, 1))
    Q[:, 0:2] += np.outer(t**2 / 2, acc0) + np.outer(t**3 / 6, jerk) + np.outer(t, [0.2, 0.1])
    Z, C = multibody_zmp(m, Q, dt)
    cdd = acc0 + np.outer(t, jerk)
    expected = C[:, :2] - C[:, 2:3] / G * cdd
    np.testing.assert_allclose(Z, expected, atol=1e-6)
    np.testing.assert_allclose(C[:, 2], C[0, 2], atol=1e-12)


def test_flight_raises():
    robot = load_robot("talos")
    m = robot.model
    N, dt = 5, 0.01
    t = np.arange(N) * dt
    Q = np.tile(robot.standing_q(), (N, 1))
    Q[:, 2] -= G * t**2 / 2 + 0.5 * t**2      # falling faster than gravity: f_z < 0
    with pytest.raises(ValueError, match="f_z"):
        multibody_zmp(m, Q, dt)


def test_bad_input():
    m = load_robot("talos").model
    with pytest.raises(ValueError):
        multibody_zmp(m, np.zeros((2, m.nq)), 0.01)
    with pytest.raises(ValueError):
        multibody_zmp(m, np.zeros((4, m.nq + 1)), 0.01)
