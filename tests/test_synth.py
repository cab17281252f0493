"""The synthetic dancer (ocp_dance.synth): determinism, choreography, physics, truth, files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocp_dance.synth import (
    NOISE_SIGMA,
    foot_reference,
    generate,
    synthesize,
    waist_signals,
    write_synthetic,
)
from ocp_dance.synth.body import HumanBody
from ocp_dance.tasks.model import TaskSequence

PIG = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "RBAK", "LASI", "RASI", "LPSI", "RPSI"]
for _s in "LR":
    PIG += [_s + m for m in ("SHO", "UPA", "ELB", "FRM", "WRA", "WRB", "FIN", "THI", "KNE", "TIB", "ANK", "HEE", "TOE")]


@pytest.fixture(scope="module")
def short():
    """Seed 1, 11 s: one full repetition (10 STEPs, a kick, a squat)."""
    return generate(1, duration_s=11.0)


@pytest.fixture(scope="module")
def full():
    """Seeds 1-3 at full length (35 s)."""
    out = {}
    for s in (1, 2, 3):
        out[s] = generate(s)
    return out


def _support_windows(res, side):
    """Frame masks where ``side`` is on the floor (not inside any of its swings)."""
    t = res.motion.times
    on = np.ones(len(t), dtype=bool)
    for st in res.truth.steps:
        if st.foot == side:
            on &= ~((t >= st.t0 - 1e-9) & (t <= st.tf + 1e-9))
    return on


def test_determinism_per_seed():
    a_cap, a_truth = synthesize(7, duration_s=9.0)
    b_cap, b_truth = synthesize(7, duration_s=9.0)
    c_cap, _ = synthesize(8, duration_s=9.0)
    for n in a_cap.names:
        np.testing.assert_array_equal(a_cap.points[n], b_cap.points[n])
    assert a_truth.to_dict() == b_truth.to_dict()
    assert not np.allclose(np.nan_to_num(a_cap.points["LHEE"]), np.nan_to_num(c_cap.points["LHEE"]))


def test_full_length_counts(full):
    # (no wall-time assertion: the synthesis' time is part of `ocp-dance bench`'s prepare_s;
    # a timed unit test failed on this shared machine under load, 21.7 s against 20 s)
    maxturns = []
    for s, res in full.items():
        c = res.truth.counts()
        assert res.plan.n_reps == 4
        assert c["STEP"] >= 40 and c["STEP_mid"] >= 4 and c["SQUAT"] >= 3, c
        assert c["STEP_left"] >= 15 and c["STEP_right"] >= 15
        turns = [abs(st.yaw_f) for st in res.truth.steps]
        assert max(turns) <= math.radians(45.0)
        assert max(turns) >= math.radians(20.0)  # there are real turns
        maxturns.append(max(turns))
        # the capture covers 35 s at 120 Hz
        assert res.capture.n_frames == 4201 and res.capture.duration == pytest.approx(35.0)
        # forward, backward and side steps are present (r_f on Sigma_s)
        rx = np.array([st.r_f[0] for st in res.truth.steps])
        ry = np.array([abs(st.r_f[1]) for st in res.truth.steps])
        assert (rx > 0.2).sum() >= 4 and (rx < -0.15).sum() >= 4 and (ry > 0.3).sum() >= 4
        # kicks: the swing foot rises to >= 0.3 m, well forward
        for st in res.truth.steps:
            if st.mid is not None:
                assert st.mid.r1[2] >= 0.29 and st.mid.r1[0] >= 0.3
        # the same foot steps twice with a STAND between at least once
        feet = [st.foot for st in res.truth.steps]
        assert any(a == b for a, b in zip(feet, feet[1:]))
        # start and end standing >= 1 s
        seq = res.truth.sequence
        assert seq[0].type == "STAND" and seq[0].tf - seq[0].t0 >= 1.0
        assert seq[-1].type == "STAND" and seq[-1].tf - seq[-1].t0 >= 1.0
        assert min(t.tf - t.t0 for t in res.truth.stands) >= 0.15 - 1e-9
    # seeds differ
    r = [full[s].truth.steps[0].r_f for s in (1, 2, 3)]
    assert r[0] != r[1] != r[2]


def test_sequence_covers_range_without_overlap(short):
    tr = short.truth
    seq = tr.sequence
    assert seq[0].t0 == 0.0
    assert seq[-1].tf == pytest.approx(short.capture.duration)
    for a, b in zip(seq, seq[1:]):
        assert b.t0 == pytest.approx(a.tf, abs=1e-9)
        assert a.type != b.type  # STEP and STAND alternate: every pair of steps has a STAND between
    for sq in tr.squats:  # squats happen in double support
        inside = [t for t in tr.stands if t.t0 <= sq.t0 and sq.tf <= t.tf]
        assert inside, sq


def test_supporting_feet_static_and_flat(short):
    clean, cap = short.clean, short.capture
    for side, s in (("left", "L"), ("right", "R")):
        on = _support_windows(short, side)
        # split into contiguous support phases
        idx = np.flatnonzero(on)
        phases = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        for ph in phases:
            for m in ("HEE", "TOE", "ANK"):
                p = clean[s + m][ph]
                assert np.ptp(p, axis=0).max() < 1e-6, (side, m)  # exactly still
                noisy = cap.points[s + m][ph]
                ok = np.isfinite(noisy).all(axis=1)
                assert np.nanmax(np.abs(noisy[ok] - p[ok])) < 6 * NOISE_SIGMA
            # flat on the floor: heel/toe markers at their rest heights
            assert np.allclose(clean[s + "HEE"][ph, 2], 0.035, atol=1e-6)
            assert np.allclose(clean[s + "TOE"][ph, 2], 0.025, atol=1e-6)
        # soles never go through the floor
        assert short.motion.foot_low[side].min() > -1e-6


def test_swing_feet_leave_and_land_with_zero_velocity(short):
    dt = 1.0 / short.capture.rate_hz
    for side, s in (("left", "L"), ("right", "R")):
        ref, _ = foot_reference(short.clean, s)
        v = np.linalg.norm(np.gradient(ref, dt, axis=0), axis=1)
        for st in short.truth.steps:
            if st.foot != side:
                continue
            i0, i_f = round(st.t0 * 120), round(st.tf * 120)
            assert v[i0 - 3 : i0].max() < 1e-6 and v[i_f + 1 : i_f + 4].max() < 1e-6
            assert v[i0 + 3 : i_f - 2].min() > 0.04  # one continuous movement (kicks too)
            lift = ref[i0:i_f + 1, 2].max() - 0.03
            if st.mid is None:
                assert 0.035 <= lift <= 0.09, lift


def test_noise_and_gaps(short):
    cap, clean = short.capture, short.clean
    res = np.concatenate([(cap.points[n] - clean[n])[np.isfinite(cap.points[n]).all(axis=1)] for n in cap.names])
    assert res.std() == pytest.approx(NOISE_SIGMA, rel=0.05)
    assert abs(res.mean()) < 1e-4
    gaps = short.gaps
    assert 3 <= len(gaps) <= 6
    assert any(g[0][1:] in ("HEE", "TOE", "ANK") for g in gaps)
    nan_frames = sum((~np.isfinite(cap.points[n]).all(axis=1)).sum() for n in cap.names)
    assert nan_frames == sum(k for _, _, k in _merge(gaps))
    for _, _, k in gaps:
        assert 2 <= k <= 12
    assert any("seed=1" in n for n in cap.notes) and any("noise" in n for n in cap.notes)
    assert any("gaps" in n for n in cap.notes) and any("synthetic" in n for n in cap.notes)
    assert sorted(cap.names) == sorted(PIG)


def _merge(gaps):
    """Gaps with overlaps on the same marker merged (frames counted once)."""
    by: dict[str, set[int]] = {}
    for n, a, k in gaps:
        by.setdefault(n, set()).update(range(a, a + k))
    return [(n, 0, len(v)) for n, v in by.items()]


def test_ik_accuracy_and_limits(short):
    m = short.motion
    assert m.ik_err.max() < 1e-7  # SE(3) log residual: << 0.1 mm
    body = HumanBody()
    lo, hi = body.limits()
    assert np.all(m.q[:, 7:] >= lo[7:] - 1e-9) and np.all(m.q[:, 7:] <= hi[7:] + 1e-9)
    for side in ("left", "right"):
        knee = m.q[:, body.idx_q(f"{side}_knee_Z")]
        assert knee.min() > math.radians(8)  # knees always bent
    # designed sole placement reproduced by the kinematics (heel/toe markers)
    for side, s in (("left", "L"), ("right", "R")):
        ref, yaw = foot_reference(short.clean, s)
        on = _support_windows(short, side)
        np.testing.assert_allclose(ref[on, :2], m.sole_pos[side][on, :2], atol=1e-6)
        np.testing.assert_allclose(np.cos(yaw[on] - np.arctan2(m.sole_rot[side][on, 1, 0], m.sole_rot[side][on, 0, 0])), 1.0, atol=1e-9)


def test_waist_bob_and_squat_depth(short):
    h, _ = waist_signals(short.clean)
    tr = short.truth
    h0 = tr.initial["waist_height"]
    t = short.motion.times
    in_sq = np.zeros(len(t), dtype=bool)
    for sq in tr.squats:
        i0, i1, i_f = (round(x * 120) for x in (sq.t0, sq.t1, sq.tf))
        assert h[i0] - h[i1] == pytest.approx(sq.d1, abs=2e-3)
        assert h[i_f] == pytest.approx(h[i0], abs=1e-6)
        assert 0.15 <= sq.d1 <= 0.25
        in_sq[i0:i_f + 1] = True
    assert np.abs(h[~in_sq] - h0).max() < 0.02  # small natural bob only


def test_truth_matches_markers(short):
    tr = short.truth
    ref_l, yaw_l = foot_reference(short.clean, "L")
    assert tr.initial["left_sole"][:2] == pytest.approx(list(ref_l[0, :2]))
    assert tr.initial["left_sole"][2] == pytest.approx(float(yaw_l[0]))
    st = tr.steps[0]
    sup = "R" if st.foot == "left" else "L"
    sw = "L" if st.foot == "left" else "R"
    rs, ys = foot_reference(short.clean, sup)
    rw, yw = foot_reference(short.clean, sw)
    i_f = round(st.tf * 120)
    d = rw[i_f, :2] - rs[i_f, :2]
    c, s = math.cos(ys[i_f]), math.sin(ys[i_f])
    assert st.r_f == pytest.approx([c * d[0] + s * d[1], -s * d[0] + c * d[1]], abs=1e-9)
    assert tr.thresholds == {} and tr.extra["synthetic"]["seed"] == 1
    kicks = [x for x in tr.steps if x.mid is not None]
    assert len(kicks) == 1 and kicks[0].t0 < kicks[0].mid.t1 < kicks[0].tf


def test_truth_json_round_trip(tmp_path, short):
    p = tmp_path / "t.json"
    short.truth.save(p)
    back = TaskSequence.load(p)
    assert back.counts() == short.truth.counts()
    assert back.extra["synthetic"]["seed"] == 1
    for a, b in zip(back.steps, short.truth.steps):
        assert a.foot == b.foot and a.r_f == pytest.approx(b.r_f, abs=1e-6)
        assert (a.mid is None) == (b.mid is None)


def test_write_synthetic_c3d(tmp_path):
    import ezc3d

    paths = write_synthetic(tmp_path, seed=2, duration_s=9.0)
    assert paths["c3d"].name == "synth_seed2.c3d" and paths["truth"].name == "synth_seed2_truth.json"
    c = ezc3d.c3d(str(paths["c3d"]))
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    assert sorted(labels) == sorted(PIG)
    assert c["parameters"]["POINT"]["UNITS"]["value"][0] == "mm"
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(120.0)
    cap, _ = synthesize(2, duration_s=9.0)
    j = labels.index("LHEE")
    pts = c["data"]["points"][:3, j, :].T / 1000.0
    ok = np.isfinite(cap.points["LHEE"]).all(axis=1)
    np.testing.assert_allclose(pts[ok], cap.points["LHEE"][ok], atol=1e-5)
    assert TaskSequence.load(paths["truth"]).counts()["STEP"] >= 1
