"""Upper-body retargeting (paper §6.3): anatomical angles, mapping, range and speed limits."""

from __future__ import annotations

import numpy as np
import pytest

from ocp_dance.mocap import load_capture
from ocp_dance.mocap.capture import Capture
from ocp_dance.mocap.markers import MarkerMap
from ocp_dance.synth import synthesize
from ocp_dance.retarget import dancer_angles, limit_range, limit_velocity, retarget_upper_body
from ocp_dance.robots.registry import load_robot

ROBOTS = ("talos", "g1")


@pytest.fixture(scope="module")
def synth_capture():
    cap, _ = synthesize(seed=1, duration_s=10)
    return cap


@pytest.fixture(scope="module")
def real_capture(mocap_dir):
    return load_capture(mocap_dir / "cmu_93_charleston_a.amc", rate_hz=60)


def _limits(robot, j):
    k = robot.upper_body_joints.index(j)
    iq, iv = robot.upper_body_q[k], robot.upper_body_v[k]
    return robot.q_lower[iq - 7], robot.q_upper[iq - 7], robot.v_max[iv - 6]


def _check_limits(ub, robot):
    dt = float(np.mean(np.diff(ub.t)))
    m, vf = ub.report["margin"], ub.report["v_fraction"]
    for k, j in enumerate(ub.joints):
        lo, hi, vmax = _limits(robot, j)
        q = ub.q[:, k]
        assert np.all(np.isfinite(q)), j
        if ub.report["joints"][j]["source"] == "driven":
            assert q.min() >= lo + m - 1e-12 and q.max() <= hi - m + 1e-12, j
        else:
            assert np.ptp(q) == 0.0 and lo <= q[0] <= hi, j
        assert np.max(np.abs(np.diff(q))) / dt <= vf * vmax * (1 + 1e-9), j


# --------------------------------------------------------------------------------------------
# whole pipeline


@pytest.mark.parametrize("name", ROBOTS)
def test_synthetic_dancer_within_limits_and_close_to_raw(synth_capture, name):
    robot = load_robot(name)
    ub = retarget_upper_body(synth_capture, robot)
    assert ub.q.shape == ub.raw_q.shape == (synth_capture.n_frames, len(robot.upper_body_joints))
    np.testing.assert_array_equal(ub.t, synth_capture.times)
    _check_limits(ub, robot)
    assert ub.report["undetermined"] == []
    m = ub.report["margin"]
    n_free = 0
    for k, j in enumerate(ub.joints):
        r = ub.report["joints"][j]
        if r["source"] != "driven":
            continue
        lo, hi, vmax = _limits(robot, j)
        raw = ub.raw_q[:, k]
        if raw.min() >= lo + m and raw.max() <= hi - m:  # range does not bind
            n_free += 1
            assert r["range_fraction"] == 0.0
            assert r["correlation"] > 0.9, (j, r)
            if r["velocity_fraction"] == 0.0:  # nothing binds: untouched
                np.testing.assert_array_equal(ub.q[:, k], raw)
    assert n_free >= 10


@pytest.mark.parametrize("name", ROBOTS)
def test_real_capture_within_limits(real_capture, name):
    robot = load_robot(name)
    t = np.arange(0.0, real_capture.duration, 0.005)  # the 5 ms generation step
    ub = retarget_upper_body(real_capture, robot, t=t)
    assert ub.q.shape == (len(t), len(robot.upper_body_joints))
    _check_limits(ub, robot)
    for j, r in ub.report["joints"].items():
        assert 0.0 <= r["range_fraction"] <= 1.0 and 0.0 <= r["velocity_fraction"] <= 1.0
        assert np.isfinite(r["correlation"]) and r["max_correction"] >= 0.0


def test_capture_without_arm_markers_holds_arms(synth_capture):
    arm = ("SHO", "UPA", "ELB", "FRM", "WRA", "WRB", "FIN")
    pts = {k: v for k, v in synth_capture.points.items() if not (k[0] in "LR" and k[1:] in arm)}
    cap = Capture(times=synth_capture.times, points=pts, rate_hz=synth_capture.rate_hz, source="no arms")
    robot = load_robot("g1")
    ub = retarget_upper_body(cap, robot, markers="plug_in_gait")
    arm_joints = [j for j, d in robot.upper_body_map.items() if "shoulder" in d.angle or "elbow" in d.angle
                  or "wrist" in d.angle or d.angle.startswith("torso")]
    assert set(arm_joints) <= set(ub.report["undetermined"])
    for j in arm_joints:
        k = ub.joints.index(j)
        assert np.all(ub.q[:, k] == robot.standing_upper_body.get(j, 0.0))
        assert ub.report["joints"][j]["source"] == "undetermined"
    assert any("not determined" in n and "left_shoulder_pitch_joint" in n for n in ub.report["notes"])
    _check_limits(ub, robot)


# --------------------------------------------------------------------------------------------
# anatomical angles on a hand-built marker set


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _pose_capture(poses, n_per=60, rate=120.0):
    """Capture of constant poses, each (u_left, f_left, h_left, bar_left, u_right, f_right) unit
    vectors (upper arm, forearm, hand, wrist bar) in the world = chest frame."""
    rows = {k: [] for k in ("LASI", "RASI", "CLAV", "C7", "STRN", "T10", "LFHD", "RFHD", "LBHD", "RBHD",
                            "LSHO", "RSHO", "LELB", "RELB", "LWRA", "LWRB", "RWRA", "RWRB", "LFIN", "RFIN")}
    fixed = dict(LASI=(0.05, 0.1, 1.0), RASI=(0.05, -0.1, 1.0), CLAV=(0.07, 0, 1.45), C7=(-0.07, 0, 1.45),
                 STRN=(0.07, 0, 1.25), T10=(-0.07, 0, 1.25), LFHD=(0.08, 0.06, 1.65), RFHD=(0.08, -0.06, 1.65),
                 LBHD=(-0.08, 0.06, 1.65), RBHD=(-0.08, -0.06, 1.65), LSHO=(0, 0.2, 1.4), RSHO=(0, -0.2, 1.4))
    for ul, fl, hl, bl, ur, fr in poses:
        for _ in range(n_per):
            for k, v in fixed.items():
                rows[k].append(v)
            for s, u, f, h, b in (("L", ul, fl, hl, bl), ("R", ur, fr, fr, (1, 0, 0))):
                sh = np.array(fixed[s + "SHO"])
                el = sh + 0.3 * np.asarray(u, float)
                wr = el + 0.25 * np.asarray(f, float)
                rows[s + "ELB"].append(el)
                rows[s + "WRA"].append(wr + 0.03 * np.asarray(b, float))
                rows[s + "WRB"].append(wr - 0.03 * np.asarray(b, float))
                rows[s + "FIN"].append(wr + 0.08 * np.asarray(h, float))
    n = len(rows["LASI"])
    rng = np.random.default_rng(0)
    pts = {k: np.asarray(v, float) + 0.0002 * rng.standard_normal((n, 3)) for k, v in rows.items()}
    cap = Capture(times=np.arange(n) / rate, points=pts, rate_hz=rate, source="hand-built")
    roles = dict(left_hip=["LASI"], right_hip=["RASI"], pelvis=["LASI", "RASI"],
                 thorax=["CLAV", "STRN", "C7", "T10"], neck=["C7"], head=["LFHD", "RFHD", "LBHD", "RBHD"])
    for s, side in (("L", "left"), ("R", "right")):
        roles.update({f"{side}_shoulder": [s + "SHO"], f"{side}_elbow": [s + "ELB"],
                      f"{side}_wrist": [s + "WRA", s + "WRB"], f"{side}_hand": [s + "FIN"]})
    return cap, MarkerMap("hand-built", roles)


DOWN, FWD, UP = (0, 0, -1), (1, 0, 0), (0, 0, 1)
S45 = np.sqrt(0.5)
POSES = [
    # 0: arms hanging straight, wrist bar forward (palms facing the thighs)
    (DOWN, DOWN, DOWN, FWD, DOWN, DOWN),
    # 1: arms hanging, left elbow flexed 90 deg forward, hand along the forearm, thumb up
    (DOWN, FWD, FWD, UP, DOWN, DOWN),
    # 2: left arm forward horizontal, elbow straight
    (FWD, FWD, FWD, UP, DOWN, DOWN),
    # 3: both arms abducted 45 deg sideways, elbows straight
    ((0, S45, -S45), (0, S45, -S45), (0, S45, -S45), FWD, (0, -S45, -S45), (0, -S45, -S45)),
    # 4: arms hanging, left elbow 90 deg, hand bent 30 deg about the forearm's lateral axis
    (DOWN, FWD, tuple(_rot_y(-np.pi / 2) @ _rot_y(np.radians(30)) @ np.array([0, 0, -1.0])), UP, DOWN, DOWN),
]


def _at(a, i, n_per=60):
    return float(a[i * n_per + n_per // 2])


def test_dancer_angles_known_poses_yxz():
    cap, mm = _pose_capture(POSES)
    a = dancer_angles(cap, mm, "yxz")
    tol = 0.02
    for k in ("torso_yaw", "torso_pitch", "torso_roll", "neck_yaw", "neck_pitch", "neck_roll"):
        assert np.max(np.abs(a[k])) < tol, k
    # 0: all zero
    for k in ("left_shoulder_pitch", "left_shoulder_roll", "left_elbow", "right_shoulder_pitch",
              "right_shoulder_roll", "right_elbow"):
        assert abs(_at(a[k], 0)) < tol, k
    # 1: elbow 90 deg -> pi/2, everything else 0 (twist, wrist measured here)
    assert _at(a["left_elbow"], 1) == pytest.approx(np.pi / 2, abs=tol)
    for k in ("left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_wrist_pitch",
              "left_wrist_roll", "left_wrist_yaw"):
        assert abs(_at(a[k], 1)) < tol, k
    # 2: arm forward = forward swing: pitch -pi/2 (backward swing > 0, about +y)
    assert _at(a["left_shoulder_pitch"], 2) == pytest.approx(-np.pi / 2, abs=tol)
    assert abs(_at(a["left_shoulder_roll"], 2)) < tol
    assert abs(_at(a["left_elbow"], 2)) < tol
    # 3: abduction 45 deg: +pi/4 on the left, -pi/4 on the right (same rule, about +x)
    assert _at(a["left_shoulder_roll"], 3) == pytest.approx(np.pi / 4, abs=tol)
    assert _at(a["right_shoulder_roll"], 3) == pytest.approx(-np.pi / 4, abs=tol)
    assert abs(_at(a["left_shoulder_pitch"], 3)) < tol and abs(_at(a["right_shoulder_pitch"], 3)) < tol
    # 4: wrist pitch 30 deg about the forearm's lateral axis
    assert _at(a["left_wrist_pitch"], 4) == pytest.approx(np.radians(30), abs=tol)
    assert abs(_at(a["left_wrist_roll"], 4)) < tol


def test_dancer_angles_known_poses_zxz():
    cap, mm = _pose_capture(POSES)
    a = dancer_angles(cap, mm, "zxz")
    tol = 0.02
    # forward horizontal left arm: azimuth -pi/2 then roll +pi/2 (Rz(-pi/2) Rx(pi/2) (0,0,-1) = +x)
    assert _at(a["left_shoulder_azimuth"], 2) == pytest.approx(-np.pi / 2, abs=tol)
    assert _at(a["left_shoulder_roll"], 2) == pytest.approx(np.pi / 2, abs=tol)
    assert _at(a["left_shoulder_roll"], 3) == pytest.approx(np.pi / 4, abs=tol)
    assert _at(a["right_shoulder_roll"], 3) == pytest.approx(-np.pi / 4, abs=tol)
    assert abs(_at(a["left_shoulder_azimuth"], 3)) < tol and abs(_at(a["right_shoulder_azimuth"], 3)) < tol
    assert _at(a["left_elbow"], 1) == pytest.approx(np.pi / 2, abs=tol)
    # arm hanging is z-x-z's singularity: only azimuth + twist is determined (here 0); the
    # azimuth is carried over from the neighbouring well-observed poses and the twist compensates
    assert abs(_at(a["left_shoulder_azimuth"], 1) + _at(a["left_shoulder_yaw"], 1)) < tol


def test_single_point_head_has_no_neck_yaw():
    cap, mm = _pose_capture(POSES[:2])
    mm.roles["head"] = ["LFHD"]
    a = dancer_angles(cap, mm)
    assert "neck_pitch" in a and "neck_roll" in a and "neck_yaw" not in a


# --------------------------------------------------------------------------------------------
# limits


def test_limit_range_partial_scaling():
    t = np.linspace(0, 4, 801)
    x = 1.5 * np.sin(2 * np.pi * 0.5 * t)
    x[(t > 0.2) & (t < 0.6)] = 0.0  # (left untouched below)
    bump = (t > 3.3) & (t < 3.45)
    x[bump] += 0.3
    lo, hi, margin, band = -1.0, 1.0, 0.05, 0.2
    y = limit_range(x, lo, hi, margin, band)
    r_hi, r_lo = hi - margin - band, lo + margin + band
    calm = (x <= r_hi) & (x >= r_lo)
    np.testing.assert_array_equal(y[calm], x[calm])  # in-range samples untouched
    assert y.max() == pytest.approx(hi - margin, abs=1e-12)
    assert y.min() == pytest.approx(lo + margin, abs=1e-12)
    assert np.all(y <= hi - margin) and np.all(y >= lo + margin)
    assert np.max(np.abs(np.diff(y))) <= np.max(np.abs(np.diff(x))) + 1e-12  # continuous, no new jumps
    # each block reaches the limit exactly
    over = np.flatnonzero(np.diff(np.concatenate([[0], (x > r_hi).astype(int), [0]])))
    n_blocks = 0
    for a, b in zip(over[::2], over[1::2]):
        if x[a:b].max() > hi - margin:
            n_blocks += 1
            assert y[a:b].max() == pytest.approx(hi - margin, abs=1e-12)
        else:
            np.testing.assert_array_equal(y[a:b], x[a:b])
    assert n_blocks >= 2
    # a run above the reference level that never crosses the limit is untouched
    z = np.where(np.abs(t - 2) < 0.3, 0.9, 0.0)
    np.testing.assert_array_equal(limit_range(z, lo, hi, margin, band), z)


def _zero_crossings(t, x):
    i = np.flatnonzero(np.sign(x[1:]) != np.sign(x[:-1]))
    return t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])


def test_limit_velocity_keeps_zero_crossings():
    dt = 0.005
    t = np.arange(0, 3.0, dt)
    x = 0.8 * np.sin(2 * np.pi * 2.0 * t + 0.3)  # peak speed 10.05 rad/s
    vmax = 4.0
    y = limit_velocity(x, dt, vmax)
    assert np.max(np.abs(np.diff(y))) / dt <= vmax * (1 + 1e-9)
    zx, zy = _zero_crossings(t, x), _zero_crossings(t, y)
    assert len(zx) == len(zy)
    inner = (zx > 0.5) & (zx < t[-1] - 0.5)  # 2 mean_window_s from the ends (edge effect of the mean)
    assert np.max(np.abs(zx - zy)[inner]) < dt
    assert np.max(np.abs(zx - zy)) < 4 * dt
    # amplitude shrinks to about the speed-feasible one, the oscillation is not erased
    assert 0.25 < np.max(np.abs(y[100:-100])) < 0.8 * 0.6
    # with a range: both bounds hold
    y2 = limit_velocity(1.5 * x, dt, vmax, lo=-0.3, hi=0.5, margin=0.01)
    assert np.all(y2 >= -0.29 - 1e-12) and np.all(y2 <= 0.49 + 1e-12)
    assert np.max(np.abs(np.diff(y2))) / dt <= vmax * (1 + 1e-9)
    # a feasible trajectory is returned unchanged
    slow = 0.2 * np.sin(2 * np.pi * 0.5 * t)
    np.testing.assert_array_equal(limit_velocity(slow, dt, vmax), slow)
