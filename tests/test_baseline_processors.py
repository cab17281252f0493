"""Task processors (eqs. 5-10) and desired ZMP (eqs. 11-14) of ocp_dance.baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocp_dance.baseline import (
    compose,
    desired_zmp,
    relative,
    swing_profile,
    task_trajectories,
)
from ocp_dance.interp import fn
from ocp_dance.robots.registry import ExecutionParams
from ocp_dance.tasks.model import MidPoint, Squat, Stand, Step, TaskSequence

P = ExecutionParams(h_h=0.02, h_v=0.01, v_v=0.15, h_w=0.8, h_s=0.05, t_z=0.1, t_p=0.2,
                    theta_s=math.radians(5), dt=0.005)


def params(**kw) -> ExecutionParams:
    d = dict(P.__dict__)
    d.update(kw)
    return ExecutionParams(**d)


def seq_of(tasks, left=(0.0, 0.1, 0.0), right=(0.0, -0.1, 0.0)) -> TaskSequence:
    return TaskSequence("test", 100.0, list(tasks), {"left_sole": list(left), "right_sole": list(right),
                                                    "waist_height": 0.9})


def plain_step(**kw) -> Step:
    d = dict(foot="left", t0=1.0, tf=1.6, r_f=[0.3, 0.22], yaw_f=0.2, psi_f=0.1)
    d.update(kw)
    return Step(**d)


# ------------------------------------------------------------------ swing vertical (eqs. 6-8)


def test_plain_swing_passes_knots_with_zero_end_velocities():
    """Eq. 6 (no impact reduction): passes (t0,0), (t1,h_s), (tf,0); zero velocity at t0, t1, tf."""
    p = params(v_v=10.0)  # (7) cannot hold
    st = plain_step()
    prof = swing_profile(st, [0.0, 0.2, 0.0], p)
    assert not prof.impact_reduction
    t1 = 0.5 * (st.t0 + st.tf)
    assert prof.z(st.t0) == pytest.approx(0.0, abs=1e-12)
    assert prof.z(t1) == pytest.approx(p.h_s, abs=1e-12)
    assert prof.z(st.tf) == pytest.approx(0.0, abs=1e-12)
    for tk in (st.t0, t1, st.tf):
        assert prof.z(tk, 1) == pytest.approx(0.0, abs=1e-9)
    ref = fn((st.t0, 0.0), (t1, p.h_s), (st.tf, 0.0))
    ts = np.linspace(st.t0, st.tf, 101)
    np.testing.assert_allclose(prof.z(ts), ref(ts), atol=1e-12)


@pytest.mark.parametrize("v_v", [0.05, 0.1, 0.15, 0.2, 0.22, 0.24, 0.3, 1.0])
def test_impact_reduction_taken_exactly_when_condition_7_holds(v_v):
    """Eq. 8 is used iff eq. 6 crosses h_v (t1 < t_v < tf) with velocity < -v_v (condition 7)."""
    p = params(v_v=v_v)
    st = plain_step()
    t1 = 0.5 * (st.t0 + st.tf)
    f6 = fn((st.t0, 0.0), (t1, p.h_s), (st.tf, 0.0))
    ts = np.linspace(t1, st.tf, 200001)
    z = f6(ts)
    i = np.nonzero((z[:-1] >= p.h_v) & (z[1:] < p.h_v))[0][0]
    holds = f6(ts[i], 1) < -v_v
    t_vp = st.tf - 2 * p.h_v / v_v
    prof = swing_profile(st, [0.0, 0.2, 0.0], p)
    assert prof.impact_reduction == (holds and t_vp > t1)
    if holds and t_vp <= t1:
        assert prof.notes  # documented fallback recorded


def test_impact_reduction_trajectory_properties():
    """Eq. 8: -v_v at height h_v at t_v'; position and velocity continuous at t_v'; zero at tf."""
    p = params(v_v=0.15)
    st = plain_step()
    prof = swing_profile(st, [0.0, 0.2, 0.0], p)
    assert prof.impact_reduction
    tv = st.tf - 2 * p.h_v / p.v_v
    assert prof.t_vp == pytest.approx(tv)
    assert prof.z(tv) == pytest.approx(p.h_v, abs=1e-12)
    assert prof.z(tv, 1) == pytest.approx(-p.v_v, abs=1e-9)
    eps = 1e-7
    assert prof.z(tv + eps) == pytest.approx(prof.z(tv - eps), abs=1e-6)
    assert prof.z(tv + eps, 1) == pytest.approx(prof.z(tv - eps, 1), abs=1e-5)
    assert prof.z(tv + eps, 1) == pytest.approx(-p.v_v, abs=1e-5)
    assert prof.z(st.tf) == pytest.approx(0.0, abs=1e-12)
    assert prof.z(st.tf, 1) == pytest.approx(0.0, abs=1e-12)
    # constant deceleration on (t_v', tf]
    ts = np.linspace(tv + 1e-3, st.tf, 20)
    np.testing.assert_allclose(prof.z(ts, 2), p.v_v**2 / (2 * p.h_v))
    np.testing.assert_allclose(prof.z(ts), p.v_v**2 / (4 * p.h_v) * (ts - st.tf) ** 2, atol=1e-12)
    # first part passes (t0, 0), (t1, h_s)
    assert prof.z(st.t0) == pytest.approx(0.0, abs=1e-12)
    assert prof.z(0.5 * (st.t0 + st.tf)) == pytest.approx(p.h_s, abs=1e-12)


def test_impact_reduction_fallback_when_tvp_before_t1():
    """t_v' <= t1 (short step, large h_v / v_v): eq. 6 is kept and a note is recorded."""
    p = params(h_v=0.03, v_v=0.1)  # t_v' = tf - 0.6 < t1
    prof = swing_profile(plain_step(), [0.0, 0.2, 0.0], p)
    assert not prof.impact_reduction and prof.notes


# ------------------------------------------------------------------ horizontal (eq. 9), mid-point


@pytest.mark.parametrize("v_v", [0.15, 10.0])
def test_horizontal_reaches_rf_at_th_and_stays(v_v):
    """Eq. 9: p_z(t_h) = h_h on the descent; xy = r_f at t_h and on [t_h, tf]; starts at p_sw(t0)."""
    p = params(v_v=v_v)
    st = plain_step()
    prof = swing_profile(st, [0.0, 0.2, 0.0], p)
    assert prof.t1 < prof.t_h < st.tf
    assert prof.z(prof.t_h) == pytest.approx(p.h_h, abs=1e-9)
    assert prof.z(prof.t_h, 1) < 0
    np.testing.assert_allclose(prof.xy(st.t0), [0.0, 0.2], atol=1e-12)
    ts = np.linspace(prof.t_h, st.tf, 30)
    np.testing.assert_allclose(prof.xy(ts), np.tile(st.r_f, (30, 1)), atol=1e-12)
    np.testing.assert_allclose(prof.xy(prof.t_h, 1), [0.0, 0.0], atol=1e-9)
    assert abs(prof.xy(0.5 * (st.t0 + prof.t_h))[0]) > 0.01  # moving before t_h


def test_mid_point_passes_r1_at_t1():
    """Mid-point: (t1, r1z) replaces (t1, h_s); (t1, r1xy) inserted in eq. 9; orientation R1 at t1."""
    mid = MidPoint(t1=1.25, r1=[0.25, 0.15, 0.3], rpy1=[0.1, -0.4, 0.3])
    st = plain_step(mid=mid)
    prof = swing_profile(st, [0.0, 0.2, 0.0], P)
    np.testing.assert_allclose(prof.position(mid.t1)[0], mid.r1, atol=1e-12)
    np.testing.assert_allclose(prof.rpy(mid.t1), mid.rpy1, atol=1e-12)
    assert prof.t1 == mid.t1 and mid.t1 < prof.t_h < st.tf
    np.testing.assert_allclose(prof.rpy(prof.t_h), [0, 0, st.yaw_f], atol=1e-12)
    np.testing.assert_allclose(prof.rpy(st.tf), [0, 0, st.yaw_f], atol=1e-12)


def test_no_th_fallback_when_swing_stays_below_hh():
    """h_s <= h_h: t_h does not exist; eq. 9 drops (t_h, r_f) and still lands at r_f at tf."""
    p = params(h_s=0.015, h_h=0.02, v_v=10.0)
    st = plain_step()
    prof = swing_profile(st, [0.0, 0.2, 0.0], p)
    assert prof.t_h is None and prof.notes
    np.testing.assert_allclose(prof.xy(st.tf), st.r_f, atol=1e-12)


# ------------------------------------------------------------------ sequence-level


def two_step_seq():
    s1 = Step("left", 1.0, 1.6, [0.3, 0.22], 0.2, 0.1)
    s2 = Step("right", 2.2, 2.9, [0.15, -0.2], -0.1, -0.05,
              mid=MidPoint(2.5, [0.1, -0.2, 0.25], [0.0, -0.3, 0.0]))
    tasks = [Stand(0.0, 1.0), s1, Stand(1.6, 2.2), s2, Stand(2.9, 4.0),
             Squat(3.0, 3.4, 3.9, 0.12)]
    return seq_of(tasks, left=(0.1, 0.3, 0.4), right=(0.2, 0.1, 0.35)), s1, s2


def test_landing_pose_is_support_pose_composed_with_rf_yawf():
    """World landing pose = support sole pose ∘ (r_f, yaw_f), held after tf, sole flat on the floor."""
    seq, s1, s2 = two_step_seq()
    t = np.arange(0.0, 4.0 + 1e-9, 0.005)
    tr = task_trajectories(seq, P, t)
    right0 = np.array(seq.initial["right_sole"])
    land1 = compose(right0, s1.r_f, s1.yaw_f)
    i = np.searchsorted(t, 2.0)
    np.testing.assert_allclose(tr.sole_pos["left"][i], [land1[0], land1[1], 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.sole_rpy["left"][i], [0, 0, land1[2]], atol=1e-12)
    land2 = compose(land1, s2.r_f, s2.yaw_f)  # second STEP's support is the landed left foot
    j = np.searchsorted(t, 3.5)
    np.testing.assert_allclose(tr.sole_pos["right"][j], [land2[0], land2[1], 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.sole_rpy["right"][j], [0, 0, land2[2]], atol=1e-12)
    # exactly at tf as well, and the Sigma_s view of the landing equals (r_f, yaw_f)
    k = np.argmin(abs(t - s2.tf))
    pose = np.array([*tr.sole_pos["right"][k, :2], tr.sole_rpy["right"][k, 2]])
    rel = relative(land1, pose)
    np.testing.assert_allclose(rel, [*s2.r_f, s2.yaw_f], atol=1e-9)
    # support foot does not move during the STEP
    m = (t >= s1.t0) & (t <= s1.tf)
    np.testing.assert_allclose(tr.sole_pos["right"][m, :2], np.tile(right0[:2], (m.sum(), 1)))
    # swing world height: mid-point z at t1
    k1 = np.argmin(abs(t - 2.5))
    assert tr.sole_pos["right"][k1, 2] == pytest.approx(0.25, abs=1e-9)


def test_contact_states_match_task_times():
    """A foot is out of contact exactly strictly inside its own STEP's (t0, tf)."""
    seq, s1, s2 = two_step_seq()
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    tr = task_trajectories(seq, P, t)
    np.testing.assert_array_equal(tr.contact[:, 0], ~((t > s1.t0) & (t < s1.tf)))
    np.testing.assert_array_equal(tr.contact[:, 1], ~((t > s2.t0) & (t < s2.tf)))
    assert [ph.support for ph in tr.phases] == ["both", "right", "both", "left", "both"]


def test_contact_at_a_boundary_sample_a_few_ulp_past_it():
    """A 5 ms grid time that lands on a task boundary is often a few ulp past it
    (0.005 * 1420 = 7.1000000000000005): the lift-off sample still has the foot on the floor."""
    step = plain_step(t0=7.1, tf=7.5)
    seq = seq_of([Stand(0.0, 7.1), step, Stand(7.5, 8.0)])
    t = 0.005 * np.arange(1601)
    i0, i1 = 1420, 1500
    assert t[i0] > 7.1  # the rounding this test is about
    c = task_trajectories(seq, P, t).contact[:, 0]
    assert c[i0] and c[i1] and not c[i0 + 1] and not c[i1 - 1]


def test_squat_waist_height():
    """Eq. 5: h_w outside the SQUAT, h_w - d1 at t1, h_w at t0 and tf."""
    seq, *_ = two_step_seq()
    t = np.array([0.5, 3.0, 3.2, 3.4, 3.9, 3.95])
    z = task_trajectories(seq, P, t).waist_z
    assert z[0] == pytest.approx(P.h_w) and z[1] == pytest.approx(P.h_w)
    assert z[3] == pytest.approx(P.h_w - 0.12)
    assert P.h_w - 0.12 < z[2] < P.h_w
    assert z[4] == pytest.approx(P.h_w) and z[5] == pytest.approx(P.h_w)


def test_waist_yaw_and_initial_horizontal_waist():
    """psi_wt reaches psi_f + support yaw at tf and holds; eq. 10 goes feet midpoint t0 -> tf."""
    seq, s1, s2 = two_step_seq()
    t = np.arange(0.0, 4.0 + 1e-9, 0.005)
    tr = task_trajectories(seq, P, t)
    right0, left0 = np.array(seq.initial["right_sole"]), np.array(seq.initial["left_sole"])
    i = np.argmin(abs(t - s1.tf))
    assert tr.waist_yaw[i] == pytest.approx(s1.psi_f + right0[2])
    assert tr.waist_yaw[np.searchsorted(t, 2.0)] == pytest.approx(s1.psi_f + right0[2])
    land1 = compose(right0, s1.r_f, s1.yaw_f)
    assert tr.waist_yaw[np.argmin(abs(t - s2.tf))] == pytest.approx(s2.psi_f + land1[2])
    np.testing.assert_allclose(tr.waist_xy[0], 0.5 * (left0[:2] + right0[:2]))
    np.testing.assert_allclose(tr.waist_xy[i], 0.5 * (land1[:2] + right0[:2]), atol=1e-12)


# ------------------------------------------------------------------ desired ZMP (eqs. 11-14)

LEFT, RIGHT = (0.0, 0.1, 0.0), (0.0, -0.1, 0.0)
PL, PR, PC = np.array([0.0, 0.1]), np.array([0.0, -0.1]), np.array([0.0, 0.0])


def zmp_case(same_foot: bool, stand_len: float):
    """STEP (support right) | STAND [2, 2+stand_len] | STEP (support right or left)."""
    s1 = Step("left", 1.0, 2.0, [0.0, 0.2], 0.0, 0.0)  # lands back in place
    t0, tf = 2.0, 2.0 + stand_len
    s2 = Step("left" if same_foot else "right", tf, tf + 1.0, [0.0, 0.2] if same_foot else [0.0, -0.2], 0.0, 0.0)
    seq = seq_of([Stand(0.0, 1.0), s1, Stand(t0, tf), s2, Stand(tf + 1.0, tf + 2.0)], LEFT, RIGHT)
    return seq, t0, tf


@pytest.mark.parametrize("same_foot", [False, True])
@pytest.mark.parametrize("stand_len", [0.5, 0.8])  # 0.5 - 0.4 < t_p: no pause; 0.8 - 0.4 >= t_p
def test_desired_zmp_knots(same_foot, stand_len):
    """Eqs. 11-14 at t0, t0+t_z, t0+2t_z, tf-2t_z, tf-t_z, tf, with and without condition (12)."""
    seq, t0, tf = zmp_case(same_foot, stand_len)
    tz = P.t_z
    pause = (tf - t0) - 4 * tz >= P.t_p
    assert pause == (stand_len == 0.8)
    knots_t = np.array([t0, t0 + tz, t0 + 2 * tz, tf - 2 * tz, tf - tz, tf, 0.5 * (t0 + tf)])
    t = np.sort(np.concatenate([np.arange(0, tf + 2.0, 0.01), knots_t]))
    z = desired_zmp(seq, task_trajectories(seq, P, t), P, t)
    at = {k: z[np.argmin(abs(t - k))] for k in knots_t}
    p0 = PR  # support of the first STEP
    pf = PR if same_foot else PL
    np.testing.assert_allclose(at[t0], p0, atol=1e-12)
    np.testing.assert_allclose(at[t0 + tz], p0, atol=1e-12)
    np.testing.assert_allclose(at[tf - tz], pf, atol=1e-12)
    np.testing.assert_allclose(at[tf], pf, atol=1e-12)
    if pause:  # (13) inserted (and replaces the eq. 14 mid point)
        np.testing.assert_allclose(at[t0 + 2 * tz], PC, atol=1e-12)
        np.testing.assert_allclose(at[tf - 2 * tz], PC, atol=1e-12)
        np.testing.assert_allclose(at[0.5 * (t0 + tf)], PC, atol=1e-12)
    elif same_foot:  # eq. 14: f_5 through p_c at mid-time
        np.testing.assert_allclose(at[0.5 * (t0 + tf)], PC, atol=1e-12)
    else:  # eq. 11: f_4 is the straight f_n between the holds
        ref = fn((t0, p0), (t0 + tz, p0), (tf - tz, pf), (tf, pf))
        for k in knots_t:
            np.testing.assert_allclose(at[k], ref(k), atol=1e-12)
    if same_foot and not pause:
        ref = fn((t0, p0), (t0 + tz, p0), (0.5 * (t0 + tf), PC), (tf - tz, p0), (tf, p0))
        m = (t >= t0) & (t <= tf)
        np.testing.assert_allclose(z[m], ref(t[m]), atol=1e-12)


def test_desired_zmp_single_support_is_support_sole_centre():
    """During a STEP the ZMP is at the support sole centre (also with explicit sole tracks)."""
    seq, s1, s2 = two_step_seq()
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    tr = task_trajectories(seq, P, t)
    z = desired_zmp(seq, tr, P, t)
    for st in (s1, s2):
        m = (t >= st.t0) & (t <= st.tf)
        np.testing.assert_allclose(z[m], tr.sole_pos[st.support][m, :2], atol=1e-12)
    z2 = desired_zmp(seq, {s: tr.sole_pos[s] for s in ("left", "right")}, P, t)
    np.testing.assert_allclose(z2, z, atol=1e-12)
    np.testing.assert_allclose(desired_zmp(seq, None, P, t), z, atol=1e-12)


def test_desired_zmp_first_and_last_stand_use_feet_centre():
    """First STAND goes from p_c, last STAND goes to p_c; the ZMP is continuous everywhere."""
    seq, t0, tf = zmp_case(False, 0.5)
    t = np.arange(0.0, tf + 2.0 + 1e-9, 0.002)
    z = desired_zmp(seq, None, P, t)
    np.testing.assert_allclose(z[0], PC, atol=1e-12)  # first STAND (0, 1): long, from p_c
    np.testing.assert_allclose(z[np.argmin(abs(t - 1.0))], PR, atol=1e-12)
    np.testing.assert_allclose(z[-1], PC, atol=1e-12)
    assert np.max(np.abs(np.diff(z, axis=0))) < 0.01
