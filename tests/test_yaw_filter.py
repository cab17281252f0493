"""Yaw-moment compensation filter (paper §5.6): moment, friction bound, torso-yaw QP."""

from __future__ import annotations

import numpy as np
import pytest

from ocp_dance.baseline.yaw_filter import yaw_compensation, yaw_moment
from ocp_dance.contact import ContactModel, equivalent_friction_radius
from ocp_dance.robots import load_robot
from ocp_dance.zmp import finite_difference_derivatives

DT = 0.005


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def _qi(robot, name):
    m = robot.model
    return m.joints[m.getJointId(name)].idx_q


def arm_swing(robot, T=2.0, amp=0.3, freq=1.25):
    """(Q (N, nq), t (N,)): standing pose, both shoulder-yaw joints (arm_*_1, vertical axis)
    swung together by amp * sin^2(pi t / T) * sin(2 pi freq t) [rad]: the upper body's yaw
    momentum oscillates, starting and ending at rest."""
    N = int(round(T / DT)) + 1
    t = np.arange(N) * DT
    Q = np.tile(robot.standing_q(), (N, 1))
    swing = amp * np.sin(np.pi * t / T) ** 2 * np.sin(2 * np.pi * freq * t)
    for n in ("arm_left_1_joint", "arm_right_1_joint"):
        Q[:, _qi(robot, n)] += swing
    return Q, t


def test_equivalent_radius_matches_numeric_integration():
    assert equivalent_friction_radius((1.0, 1.0)) == pytest.approx((np.sqrt(2) + np.log(1 + np.sqrt(2))) / 6, rel=1e-12)
    for a, b in ((0.2043, 0.1241), (0.3, 0.05), (0.1, 0.1)):
        n = 1500  # midpoint rule on an n x n grid
        x = (np.arange(n) + 0.5) / n * a - a / 2
        y = (np.arange(n) + 0.5) / n * b - b / 2
        r_num = np.mean(np.hypot(x[:, None], y[None, :]))
        assert equivalent_friction_radius((a, b)) == pytest.approx(r_num, rel=1e-5)
    lim = ContactModel(sole_size=(0.2, 0.1), mu=0.5).yaw_limit(np.array([100.0, -5.0]))
    assert lim[0] == pytest.approx(0.5 * 100 * equivalent_friction_radius((0.2, 0.1)))
    assert lim[1] == 0.0


def test_static_pose_has_no_yaw_moment(talos):
    Q = np.tile(talos.standing_q(), (6, 1))
    Mz, fz = yaw_moment(talos, Q, DT, np.tile([True, False], (6, 1)))
    assert np.max(np.abs(Mz)) < 1e-9
    assert fz == pytest.approx(np.full(6, talos.mass * 9.81), rel=1e-9)


def test_sign_convention(talos):
    # arms accelerating counter-clockwise (joint axes = world +z) push the floor clockwise
    N = 9
    t = np.arange(N) * DT
    Q = np.tile(talos.standing_q(), (N, 1))
    for n in ("arm_left_1_joint", "arm_right_1_joint"):
        Q[:, _qi(talos, n)] += 0.5 * 20.0 * t**2
    Mz, _ = yaw_moment(talos, Q, DT, np.tile([False, True], (N, 1)))
    assert np.all(Mz[1:-1] < -1.0)


def test_compensation_single_support(talos):
    Q, t = arm_swing(talos)
    N = len(t)
    contact = np.tile([True, False], (N, 1))
    mu, margin = 0.1, 0.8
    Q_out, rep = yaw_compensation(talos, Q, DT, contact, mu=mu, margin=margin)

    # the input exceeds the limit; the dense output, recomputed from scratch, does not
    Mz0, fz0 = yaw_moment(talos, Q, DT, contact)
    ratio0 = np.abs(Mz0) / talos.contact.with_mu(mu).yaw_limit(fz0)
    Mz1, fz1 = yaw_moment(talos, Q_out, DT, contact)
    ratio1 = np.abs(Mz1) / talos.contact.with_mu(mu).yaw_limit(fz1)
    assert ratio0.max() > 3 * margin and rep.frames_over_before > 100
    assert ratio1.max() <= margin + 1e-6
    assert rep.max_ratio_before == pytest.approx(ratio0.max())
    assert rep.max_ratio_after == pytest.approx(ratio1.max())
    assert rep.frames_over_after == 0 and rep.qp_failures == []

    # only the torso yaw changed, within its position and velocity limits
    iq, iv = talos.torso_yaw_q, talos.torso_yaw_v
    others = np.delete(np.arange(talos.nq), iq)
    assert np.array_equal(Q_out[:, others], Q[:, others])
    th = Q_out[:, iq]
    assert np.all(th >= talos.q_lower[iq - 7]) and np.all(th <= talos.q_upper[iq - 7])
    V, _ = finite_difference_derivatives(talos.model, Q_out, DT)
    assert np.max(np.abs(V[:, iv])) <= talos.v_max[iv - 6]
    dev = np.abs(th - Q[:, iq])
    assert rep.max_deviation == pytest.approx(dev.max()) and 0.01 < rep.max_deviation < 0.5

    # frames before the first compensation (no return active yet) are bit-identical
    k0 = rep.compensated_frames[0]
    assert k0 > 1 and ratio0[k0] > margin
    assert np.all(ratio0[:k0] <= margin)
    assert np.max(np.abs(Q_out[: k0 + 1] - Q[: k0 + 1])) <= 1e-9
    print(f"\nratio before {ratio0.max():.3f}, after {ratio1.max():.6f}; frames over "
          f"{rep.frames_over_before} -> {rep.frames_over_after}; max torso-yaw deviation "
          f"{rep.max_deviation:.4f} rad, final {rep.final_deviation:.2e} rad; "
          f"max |v| {np.max(np.abs(V[:, iv])):.3f} rad/s")


def test_return_to_input_after_compensation(talos):
    # swing during the first second, then 1.5 s of stillness: the recovery brings the torso back
    Q, t = arm_swing(talos, T=1.0)
    Q = np.vstack([Q, np.tile(Q[-1], (300, 1))])
    contact = np.tile([True, False], (len(Q), 1))
    Q_out, rep = yaw_compensation(talos, Q, DT, contact, mu=0.1)
    assert rep.frames_over_before > 0 and rep.frames_over_after == 0
    assert rep.max_deviation > 0.01
    assert rep.final_deviation < 1e-4


def test_double_support_only_is_unchanged(talos):
    Q, t = arm_swing(talos)
    contact = np.ones((len(t), 2), bool)
    Q_out, rep = yaw_compensation(talos, Q, DT, contact, mu=0.01)
    assert np.array_equal(Q_out, Q)
    assert rep.frames_over_before == rep.frames_over_after == 0 and rep.max_deviation == 0.0
    assert rep.compensated_frames == [] and rep.qp_failures == []


def test_infeasible_frames_are_reported(talos):
    # a torso-yaw velocity limit that makes the compensation impossible
    Q, t = arm_swing(talos)
    contact = np.tile([True, False], (len(t), 1))
    robot = load_robot("talos", cache=False)  # private copy: its limits are edited
    robot.v_max = robot.v_max.copy()
    robot.v_max[robot.torso_yaw_v - 6] = 0.05
    Q_out, rep = yaw_compensation(robot, Q, DT, contact, mu=0.05)
    assert rep.qp_failures and rep.frames_over_after > 0
    assert rep.max_ratio_after < rep.max_ratio_before
    th = np.diff(Q_out[:, robot.torso_yaw_q]) / DT
    assert np.max(np.abs(th)) <= 0.05 + 1e-9


def test_bad_shapes(talos):
    Q = np.tile(talos.standing_q(), (5, 1))
    with pytest.raises(ValueError):
        yaw_moment(talos, Q, DT, np.ones((4, 2), bool))
    with pytest.raises(ValueError):
        yaw_compensation(talos, Q[:, :-1], DT, np.ones((5, 2), bool))
