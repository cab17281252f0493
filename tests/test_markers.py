"""Marker-set presets, role resolution and gap filling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ocp_dance.errors import CaptureError
from ocp_dance.mocap import Capture, MarkerMap, fill_gaps, list_presets, load_capture, resolve_markers
from ocp_dance.mocap.markers import REQUIRED_ROLES, ROLES, preset_roles

PIG = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "LSHO", "LELB", "LWRA", "LWRB", "LFIN",
       "RSHO", "RELB", "RWRA", "RWRB", "RFIN", "LASI", "RASI", "LPSI", "RPSI", "LTHI", "LKNE", "LTIB", "LANK",
       "LHEE", "LTOE", "RTHI", "RKNE", "RTIB", "RANK", "RHEE", "RTOE"]
CMU = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "LSHO", "LELB", "LWRA", "LWRB", "LFIN",
       "RSHO", "RELB", "RWRA", "RWRB", "RFIN", "LFWT", "RFWT", "LBWT", "RBWT", "LKNE", "LANK", "LHEE", "LTOE",
       "LMT5", "RKNE", "RANK", "RHEE", "RTOE", "RMT5"]
LAFAN = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot", "RightToe",
         "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
         "RightShoulder", "RightArm", "RightForeArm", "RightHand"]


def cap_with(names: list[str], n: int = 100, rate: float = 100.0, source: str = "test.c3d") -> Capture:
    """A capture whose tracks are smooth curves, one per name: (n, 3) [m]."""
    t = np.arange(n) / rate
    pts = {k: np.stack([np.sin(t + i), np.cos(0.5 * t + i), 0.5 + 0.1 * i + 0.01 * t**2], axis=1) for i, k in enumerate(names)}
    return Capture(times=t, points=pts, rate_hz=rate, source=source)


def _one_line(err, *must):
    msg = str(err.value)
    assert "\n" not in msg, msg
    for m in must:
        assert m in msg, f"{m!r} not in {msg!r}"
    return msg


def test_presets_listed_and_valid():
    names = list_presets()
    assert names == sorted(["plug_in_gait", "cmu", "mocap_toolbox", "asf", "bandai", "lafan"])
    for p in names:
        roles = preset_roles(p)
        assert set(roles) <= set(ROLES)
        for alts in REQUIRED_ROLES:
            assert any(r in roles for r in alts), (p, alts)
        for side in ("left", "right"):
            for r in ("knee", "hip", "shoulder", "elbow", "wrist", "hand"):
                assert f"{side}_{r}" in roles, (p, side, r)
        assert "head" in roles and "thorax" in roles


@pytest.mark.parametrize("names, preset", [(PIG, "plug_in_gait"), (CMU, "cmu"), (LAFAN, "lafan")])
def test_auto_pick(names, preset):
    cap = cap_with(names)
    mm = resolve_markers(cap)
    assert mm.preset == preset
    assert any(f"preset {preset!r} picked automatically" in n for n in cap.notes)
    for alts in REQUIRED_ROLES:
        assert any(mm.has(r) for r in alts)


def test_lafan_fallback_toe_and_case_insensitive():
    cap = cap_with([n.lower() for n in LAFAN])
    mm = resolve_markers(cap)
    assert mm.preset == "lafan"
    assert mm.names("left_toe") == ["lefttoe"]  # no LeftToe_end: falls back to the toe joint
    assert mm.names("pelvis") == ["hips"]


def test_points_is_nan_aware_mean():
    cap = cap_with(CMU)
    cap.points["LFWT"][:10] = np.nan
    mm = resolve_markers(cap)
    pel = mm.points(cap, "pelvis")
    full = np.mean([cap.points[k] for k in ("LFWT", "RFWT", "LBWT", "RBWT")], axis=0)
    three = np.mean([cap.points[k] for k in ("RFWT", "LBWT", "RBWT")], axis=0)
    assert np.allclose(pel[10:], full[10:]) and np.allclose(pel[:10], three[:10])
    assert pel.shape == (100, 3)
    assert mm.has("left_mt5") and mm.has("neck")
    with pytest.raises(CaptureError) as e:
        MarkerMap("cmu", {}).points(cap, "left_toe")
    _one_line(e, "test.c3d", "left_toe")


def test_explicit_preset_and_unknown_preset():
    cap = cap_with(CMU)
    assert resolve_markers(cap, "cmu").preset == "cmu"
    with pytest.raises(CaptureError) as e:
        resolve_markers(cap, "vicon_full")
    _one_line(e, "test.c3d", "preset", "vicon_full", "plug_in_gait", "mocap_toolbox")
    with pytest.raises(CaptureError) as e:
        resolve_markers(cap, "plug_in_gait")  # no ASIS/PSIS markers
    _one_line(e, "pelvis", "LASI")


def test_no_foot_markers_lists_names():
    cap = cap_with(["LFHD", "RFHD", "C7", "LSHO", "RSHO", "LELB", "RELB"])
    with pytest.raises(CaptureError) as e:
        resolve_markers(cap)
    _one_line(e, "test.c3d", "no foot markers", "LFHD, RFHD, C7, LSHO, RSHO, LELB, RELB")


def test_no_foot_markers_many_names_truncated():
    cap = cap_with([f"M{i:02d}" for i in range(60)])
    with pytest.raises(CaptureError) as e:
        resolve_markers(cap)
    msg = _one_line(e, "M00", "M39", "and 20 more")
    assert "M40" not in msg


def test_all_nan_foot_track():
    cap = cap_with(CMU)
    cap.points["RHEE"][:] = np.nan
    cap.points["RANK"][:] = np.nan
    with pytest.raises(CaptureError) as e:
        resolve_markers(cap)
    _one_line(e, "test.c3d", "all NaN", "right_")
    # with the ankle alive, the heel is dropped and noted
    cap = cap_with(CMU)
    cap.points["RHEE"][:] = np.nan
    mm = resolve_markers(cap)
    assert not mm.has("right_heel") and mm.has("right_ankle")
    assert any("RHEE" in n and "dropped" in n for n in cap.notes)
    with pytest.raises(CaptureError) as e:
        fill_gaps(cap, ["RHEE"])
    _one_line(e, "test.c3d: RHEE:", "all NaN")


# --------------------------------------------------------------------------------------------
# gaps


def test_long_gap_in_needed_marker():
    cap = cap_with(CMU, n=1500, rate=100.0)
    cap.points["LTOE"][1230:1310] = np.nan  # 80 frames = 0.80 s from 12.30 s
    before = {k: v.copy() for k, v in cap.points.items()}
    cap.points["RTOE"][100:103] = np.nan
    with pytest.raises(CaptureError) as e:
        fill_gaps(cap, ["RTOE", "LTOE"], max_gap_s=0.25)
    _one_line(e, "test.c3d: LTOE: gap of 0.80 s at 12.30-13.10 s exceeds 0.25 s")
    assert np.isnan(cap.points["RTOE"][100:103]).all(), "nothing is filled when an error is raised"
    assert np.array_equal(np.isnan(cap.points["LTOE"]), np.isnan(before["LTOE"]))


def test_short_gaps_filled_and_reported():
    cap = cap_with(CMU, n=1000, rate=100.0)
    truth = {k: v.copy() for k, v in cap.points.items()}
    cap.points["LTOE"][200:210] = np.nan      # 0.10 s interior: cubic
    cap.points["LTOE"][500:505, 1] = np.nan   # one coordinate missing counts as missing
    cap.points["LHEE"][0:5] = np.nan          # edge: held
    cap.points["LHEE"][995:] = np.nan         # edge: held
    cap.points["RANK"][300] = np.nan          # neighbours: [299] and [301, ...]
    cap.points["RANK"][302:304] = np.nan      # left side has only 1 valid sample (301) before 300? -> see below
    notes = fill_gaps(cap, ["LTOE", "LHEE", "RANK", "RTOE"], max_gap_s=0.25)
    for k in ("LTOE", "LHEE", "RANK", "RTOE"):
        assert np.isfinite(cap.points[k]).all(), k
    # smooth curves: cubic reconstruction is accurate
    assert np.allclose(cap.points["LTOE"][200:210], truth["LTOE"][200:210], atol=1e-6)
    assert np.allclose(cap.points["LTOE"][500:505], truth["LTOE"][500:505], atol=1e-6)
    assert np.allclose(cap.points["LHEE"][0:5], truth["LHEE"][5])
    assert np.allclose(cap.points["LHEE"][995:], truth["LHEE"][994])
    assert np.allclose(cap.points["RANK"][[300, 302, 303]], truth["RANK"][[300, 302, 303]], atol=1e-5)
    assert len(notes) == 3  # RTOE had no gap
    ltoe = next(n for n in notes if "LTOE" in n)
    assert "2 gap(s)" in ltoe and "15 frame(s)" in ltoe and "longest 0.100 s" in ltoe
    lhee = next(n for n in notes if "LHEE" in n)
    assert "held at an edge" in lhee
    assert all(n in cap.notes for n in notes)


def test_linear_when_few_neighbours():
    cap = cap_with(CMU, n=200, rate=100.0)
    cap.points["LTOE"][0] = np.nan    # edge gap (held)
    cap.points["LTOE"][2:6] = np.nan  # only one valid sample (1) on the left: linear
    p1, p6 = cap.points["LTOE"][1].copy(), cap.points["LTOE"][6].copy()
    notes = fill_gaps(cap, ["LTOE"])
    w = (np.arange(2, 6) - 1) / 5.0
    assert np.allclose(cap.points["LTOE"][2:6], (1 - w)[:, None] * p1 + w[:, None] * p6)
    assert "linear" in notes[0]


def test_unknown_track():
    cap = cap_with(CMU)
    with pytest.raises(CaptureError) as e:
        fill_gaps(cap, ["LTOEX"])
    _one_line(e, "LTOEX", "no such marker")


# --------------------------------------------------------------------------------------------
# real captures: required roles and the markers they map to


@pytest.mark.parametrize(
    "name, kw, preset, toe, ankle",
    [
        ("cmu_135_02_karate.c3d", {}, "cmu", "LTOE", "LANK"),
        ("mct_dance1.mat", {}, "mocap_toolbox", "BigToe_L", "Ankle_L"),
        ("bandai_dance_short.bvh", {}, "bandai", "Toes_L_end", "Foot_L"),
        ("cmu_05_01_walk.amc", {}, "asf", "ltoes", "ltibia"),
        ("cmu_93_charleston_a.amc", {"rate_hz": 60.0}, "asf", "ltoes", "ltibia"),
    ],
)
def test_real_roles(mocap_dir, name, kw, preset, toe, ankle):
    cap = load_capture(Path(mocap_dir) / name, **kw)
    mm = resolve_markers(cap)
    assert mm.preset == preset
    assert mm.names("left_toe") == [toe] and mm.names("left_ankle") == [ankle]
    needed = mm.required_markers()
    assert fill_gaps(cap, needed) == []  # the MANIFEST: no gaps
    # the toe is ahead of / below the ankle on average, the knee above the ankle
    assert np.median(mm.points(cap, "left_knee")[:, 2] - mm.points(cap, "left_ankle")[:, 2]) > 0.25
    assert np.median(mm.points(cap, "left_ankle")[:, 2] - mm.points(cap, "left_toe")[:, 2]) > 0.0
