"""Capture readers: the real shared captures, synthetic round trips, and one-line errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ocp_dance.errors import CaptureError
from ocp_dance.mocap import Capture, load_capture, resolve_markers, write_c3d
from ocp_dance.mocap.markers import REQUIRED_ROLES

# --------------------------------------------------------------------------------------------
# real captures (figures from /work/shared/mocap/MANIFEST.md)

# file, load kwargs, rate [Hz], frames, duration [s] (= frames / rate), pelvis median height
# above the floor [m], expected preset, kind
REAL = [
    ("cmu_93_charleston_a.amc", {"rate_hz": 60.0}, 60.0, 506, 8.43, 0.98, "asf", "skeleton"),
    ("cmu_05_12_modern_dance.amc", {}, 120.0, 1354, 11.28, 0.93, "asf", "skeleton"),
    ("cmu_05_01_walk.amc", {}, 120.0, 598, 4.98, 0.93, "asf", "skeleton"),
    ("bandai_dance_short.bvh", {}, 30.0, 1901, 63.37, 0.87, "bandai", "skeleton"),
    ("mct_dance1.mat", {}, 60.0, 1500, 25.00, 0.88, "mocap_toolbox", "markers"),
    ("cmu_135_02_karate.c3d", {}, 120.0, 5202, 43.35, 0.84, "cmu", "markers"),
]

FOOT_ROLES = [f"{s}_{r}" for s in ("left", "right") for r in ("toe", "heel", "ankle", "mt5", "ball")]


def _one_line(err: pytest.ExceptionInfo, *must: str) -> str:
    msg = str(err.value)
    assert "\n" not in msg, msg
    for m in must:
        assert m in msg, f"{m!r} not in {msg!r}"
    return msg


@pytest.fixture(scope="module")
def real_cache():
    return {}


def _load_real(mocap_dir, real_cache, name, kw):
    if name not in real_cache:
        real_cache[name] = load_capture(Path(mocap_dir) / name, **kw)
    return real_cache[name]


@pytest.mark.parametrize("name, kw, rate, frames, duration, pelvis, preset, kind", REAL, ids=[r[0] for r in REAL])
def test_real_capture(mocap_dir, real_cache, name, kw, rate, frames, duration, pelvis, preset, kind):
    cap = _load_real(mocap_dir, real_cache, name, kw)
    assert cap.kind == kind
    assert cap.rate_hz == rate
    assert cap.n_frames == frames
    assert cap.n_frames / cap.rate_hz == pytest.approx(duration, abs=0.006)
    assert cap.times[0] == 0.0
    assert np.allclose(np.diff(cap.times), 1.0 / rate)
    # notes say units, up axis and rate
    joined = " | ".join(cap.notes)
    assert "units:" in joined and "up axis:" in joined and "rate:" in joined
    # the MANIFEST says these captures have no gaps
    assert all(np.isfinite(p).all() for p in cap.points.values())

    mm = resolve_markers(cap)
    assert mm.preset == preset
    assert any(f"preset {preset!r} picked automatically" in n for n in cap.notes)
    for alts in REQUIRED_ROLES:
        assert any(mm.has(r) for r in alts), alts
    # units plausible, z up: pelvis median height above the floor as in the MANIFEST
    feet = np.stack([cap.points[n][:, 2] for r in FOOT_ROLES for n in mm.names(r)], axis=1)
    lowest = feet.min(axis=1)
    floor = np.percentile(lowest, 2)
    assert -0.05 < floor < 0.10, f"feet not near the floor z=0: {floor:.3f} m"
    pz = mm.points(cap, "pelvis")[:, 2]
    assert abs(np.median(pz) - floor - pelvis) < 0.10, np.median(pz) - floor
    assert np.mean(pz > feet.max(axis=1)) > 0.95
    head = mm.points(cap, "head")[:, 2]
    assert np.median(head) > np.median(pz) + 0.3
    if kind == "skeleton":
        R = next(iter(cap.rotations.values()))
        assert R.shape == (frames, 3, 3)
        assert np.allclose(R[0] @ R[0].T, np.eye(3), atol=1e-9)
        assert np.allclose(np.linalg.det(R), 1.0)


def test_amc_default_rate_note(mocap_dir, real_cache):
    cap = _load_real(mocap_dir, real_cache, "cmu_05_01_walk.amc", {})
    assert any("AMC stores no frame rate: assumed 120 Hz; pass --rate" in n for n in cap.notes)
    assert any("cmu_05.asf" in n for n in cap.notes)
    assert any("0.056444 m" in n for n in cap.notes)


def test_c3d_prefix_stripped(mocap_dir, real_cache):
    cap = _load_real(mocap_dir, real_cache, "cmu_135_02_karate.c3d", {})
    assert "LTOE" in cap.points and not any(":" in n for n in cap.names)
    assert len(cap.names) == 41


def test_bvh_end_sites_named(mocap_dir, real_cache):
    cap = _load_real(mocap_dir, real_cache, "bandai_dance_short.bvh", {})
    assert {"Toes_L_end", "Toes_R_end", "Head_end", "Hand_L_end"} <= set(cap.names)
    assert "Toes_L_end" not in cap.rotations and "Toes_L" in cap.rotations
    assert any("cm guessed" in n for n in cap.notes)
    assert any("(x, y, z) -> (z, x, y)" in n for n in cap.notes)
    # joint_Root is a static node at the origin
    assert np.allclose(cap.points["joint_Root"], 0.0)


# --------------------------------------------------------------------------------------------
# synthetic marker capture

CMU_NAMES = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "CLAV", "STRN", "LSHO", "RSHO", "LELB", "RELB",
             "LFWT", "RFWT", "LBWT", "RBWT", "LKNE", "RKNE", "LANK", "RANK", "LHEE", "RHEE", "LTOE", "RTOE"]
_HEIGHT = {"HD": 1.60, "C7": 1.45, "CLAV": 1.42, "STRN": 1.25, "SHO": 1.40, "ELB": 1.10, "WT": 0.95,
           "KNE": 0.50, "ANK": 0.08, "HEE": 0.05, "TOE": 0.04}


def human(n: int = 240, rate: float = 120.0, names: list[str] = CMU_NAMES, source: str = "synthetic") -> Capture:
    """A swaying standing body with CMU marker names: (n, 3) tracks [m], z up."""
    t = np.arange(n) / rate
    pts = {}
    for k, name in enumerate(names):
        h = next(v for key, v in _HEIGHT.items() if key in name)
        side = 0.1 if name.startswith("L") else -0.1 if name.startswith("R") else 0.0
        fwd = 0.12 if "TOE" in name else -0.05 if "HEE" in name else 0.0
        p = np.zeros((n, 3))
        p[:, 0] = fwd + 0.05 * np.sin(2 * np.pi * 0.5 * t) * (h / 1.6)
        p[:, 1] = side + 0.01 * k
        p[:, 2] = h + 0.02 * np.sin(2 * np.pi * t + k) * (h > 0.3)
        pts[name] = p
    return Capture(times=t, points=pts, rate_hz=rate, source=source)


@pytest.mark.parametrize("units", ["mm", "m", "cm"])
def test_c3d_round_trip(tmp_path, units):
    cap = human()
    cap.points["LELB"][10:15] = np.nan
    f = tmp_path / f"rt_{units}.c3d"
    write_c3d(cap, f, units=units)
    back = load_capture(f)
    assert back.names == cap.names
    assert back.rate_hz == 120.0 and back.n_frames == cap.n_frames
    assert np.allclose(back.times, cap.times)
    for name in cap.names:
        a, b = cap.points[name], back.points[name]
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        assert np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], atol=2e-6), name
    assert any(f"units: {units} from POINT:UNITS" in n for n in back.notes)
    assert any("up axis: +Z" in n for n in back.notes)
    assert any("missing samples: 5" in n for n in back.notes)


def test_c3d_prefix_and_y_up_detected(tmp_path):
    cap = human()
    # a y-up file: (x, y, z)_zup -> file (y, z, x) so that z_up = (file_z, file_x, file_y)
    pts = {f"male:{k}": v[:, [1, 2, 0]] for k, v in cap.points.items()}
    f = tmp_path / "yup.c3d"
    write_c3d(Capture(cap.times, pts, cap.rate_hz, "x"), f, units="mm")
    back = load_capture(f)
    assert back.names == cap.names
    assert any("up axis: +Y" in n and "(x, y, z) -> (z, x, y)" in n for n in back.notes)
    for k in cap.names:
        assert np.allclose(back.points[k], cap.points[k], atol=2e-6)


def test_rate_override_note(tmp_path):
    f = tmp_path / "r.c3d"
    write_c3d(human(), f)
    back = load_capture(f, rate_hz=60.0)
    assert back.rate_hz == 60.0
    assert any("60 Hz as given (--rate)" in n and "120 Hz" in n for n in back.notes)


# --------------------------------------------------------------------------------------------
# bad input: one-line CaptureErrors naming the file and the field


def test_empty_file(tmp_path):
    for ext in (".c3d", ".bvh", ".amc", ".mat"):
        f = tmp_path / f"empty{ext}"
        f.write_bytes(b"")
        with pytest.raises(CaptureError) as e:
            load_capture(f)
        _one_line(e, str(f), "empty")


def test_truncated_c3d(tmp_path):
    good = tmp_path / "good.c3d"
    write_c3d(human(), good)
    data = good.read_bytes()
    for cut in (100, 700, len(data) // 2, len(data) - 700):
        bad = tmp_path / f"cut{cut}.c3d"
        bad.write_bytes(data[:cut])
        with pytest.raises(CaptureError) as e:
            load_capture(bad)
        _one_line(e, str(bad))


def test_non_bvh_text(tmp_path):
    f = tmp_path / "notes.bvh"
    f.write_text("hello, these are my notes\nnot a motion\n")
    with pytest.raises(CaptureError) as e:
        load_capture(f)
    _one_line(e, str(f), "HIERARCHY", "not a BVH file")


def test_unknown_format(tmp_path):
    f = tmp_path / "thing.xyz"
    f.write_text("1 2 3\n4 5 6\n")
    with pytest.raises(CaptureError) as e:
        load_capture(f)
    _one_line(e, str(f), "format", ".c3d")


def test_garbage_mat_and_asf_given(tmp_path):
    f = tmp_path / "junk.mat"
    f.write_bytes(b"\x01\x02 not a mat file" * 20)
    with pytest.raises(CaptureError) as e:
        load_capture(f)
    _one_line(e, str(f), "MATLAB")
    asf = tmp_path / "subj.asf"
    asf.write_text(ASF)
    with pytest.raises(CaptureError) as e:
        load_capture(asf)
    _one_line(e, str(asf), "ASF skeleton", ".amc")


def test_content_sniffed_despite_extension(tmp_path):
    f = tmp_path / "clip.dat"
    write_c3d(human(), tmp_path / "clip.c3d")
    (tmp_path / "clip.c3d").rename(f)
    cap = load_capture(f)
    assert cap.n_frames == 240
    assert any("content is C3D" in n for n in cap.notes)


def test_mm_declared_as_m(tmp_path):
    cap = human()
    mm = Capture(cap.times, {k: v * 1000.0 for k, v in cap.points.items()}, cap.rate_hz, "x")
    f = tmp_path / "x.c3d"
    write_c3d(mm, f, units="m")
    with pytest.raises(CaptureError) as e:
        load_capture(f)
    msg = _one_line(e, f"{f}: POINT:UNITS: says 'm' but the markers span", "expected a human 0.3-3 m tall", "(pass --units mm)")
    span = float(re.search(r"span (\d+) m vertically", msg).group(1))
    assert 1400 < span < 1800
    # and it loads once the unit is given
    ok = load_capture(f, units="mm")
    assert np.allclose(ok.points["LTOE"], cap.points["LTOE"], atol=1e-5)


def test_too_short(tmp_path):
    f = tmp_path / "short.c3d"
    write_c3d(human(n=50), f)
    with pytest.raises(CaptureError) as e:
        load_capture(f)
    _one_line(e, str(f), "duration", "0.42 s long", "expected at least 1.0 s")
    assert load_capture(f, min_duration_s=0.4).n_frames == 50


def test_all_nan_tracks(tmp_path):
    cap = human()
    cap.points["LTOE"][:] = np.nan
    f = tmp_path / "nan.c3d"
    write_c3d(cap, f)
    back = load_capture(f)
    assert any("all NaN" in n and "LTOE" in n for n in back.notes)
    with pytest.raises(CaptureError) as e:
        resolve_markers(back)
    _one_line(e, str(f), "LTOE", "all NaN", "left_toe")

    for k in cap.names:
        cap.points[k][:] = np.nan
    g = tmp_path / "allnan.c3d"
    write_c3d(cap, g)
    with pytest.raises(CaptureError) as e:
        load_capture(g)
    _one_line(e, str(g), "all NaN", "LTOE", "RHEE")


# --------------------------------------------------------------------------------------------
# BVH: a hand-written skeleton with a known pose

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Neck
  {
    OFFSET 0 40 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 30 0
    }
  }
  JOINT LeftFoot
  {
    OFFSET 7 -3 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -85 0
    }
  }
}
MOTION
Frames: 5
Frame Time: 0.5
0 90 0 0 0 0   0 0 0   10 -5 0 0 0 0
1 90 2 90 0 0  0 0 0   10 -5 0 0 0 0
0 90 0 90 90 0 90 0 90 10 -5 0 0 0 0
0 90 0 0 0 0   0 0 0   10 -5 0 0 0 0
0 90 0 0 0 0   0 0 0   10 -5 0 0 0 0
"""


def _file_to_zup_m(p):
    """Hand conversion: BVH y-up cm (x, y, z) -> metres, z up (z, x, y)."""
    x, y, z = p
    return np.array([z, x, y]) * 0.01


def test_bvh_fk_known_pose(tmp_path):
    f = tmp_path / "tiny.bvh"
    f.write_text(BVH)
    cap = load_capture(f)
    assert cap.kind == "skeleton" and cap.rate_hz == 2.0 and cap.n_frames == 5
    assert set(cap.names) == {"Hips", "Neck", "Neck_end", "LeftFoot", "LeftFoot_end"}
    assert any("cm guessed" in n for n in cap.notes)
    expect = {
        # frame 0: rest pose; LeftFoot's position channels (10, -5, 0) replace its OFFSET (7, -3, 0)
        0: {"Hips": (0, 90, 0), "Neck": (0, 130, 0), "Neck_end": (0, 160, 0), "LeftFoot": (10, 85, 0), "LeftFoot_end": (10, 0, 0)},
        # frame 1: root at (1, 90, 2), yawed Rz(90): (x, y, z) -> (-y, x, z)
        1: {"Hips": (1, 90, 2), "Neck": (-39, 90, 2), "Neck_end": (-69, 90, 2), "LeftFoot": (6, 100, 2), "LeftFoot_end": (91, 100, 2)},
        # frame 2: root ZXY = Rz(90)·Rx(90); Neck XYZ = Rx(90)·Rz(90)
        2: {"Hips": (0, 90, 0), "Neck": (0, 90, 40), "Neck_end": (0, 60, 40), "LeftFoot": (0, 100, -5), "LeftFoot_end": (0, 100, -90)},
    }
    for frame, joints in expect.items():
        for name, p in joints.items():
            assert np.allclose(cap.points[name][frame], _file_to_zup_m(p), atol=1e-9), (frame, name, cap.points[name][frame])
    # world rotation of the neck at frame 2 = Rz90 Rx90 Rx90 Rz90 in file axes, re-expressed z up
    Rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    Rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
    P = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0.0]])
    assert np.allclose(cap.rotations["Neck"][2], P @ (Rz @ Rx @ Rx @ Rz) @ P.T)
    assert "Neck_end" not in cap.rotations


def test_bvh_units_override_checked(tmp_path):
    f = tmp_path / "tiny.bvh"
    f.write_text(BVH)
    with pytest.raises(CaptureError) as e:
        load_capture(f, units="m")
    _one_line(e, str(f), "units", "160 m vertically", "--units cm")
    cap = load_capture(f, units="cm")
    assert np.allclose(cap.points["Neck_end"][0], [0, 0, 1.6])


def test_bvh_frame_count_mismatch(tmp_path):
    f = tmp_path / "cut.bvh"
    f.write_text(BVH.replace("Frames: 5", "Frames: 6"))
    with pytest.raises(CaptureError) as e:
        load_capture(f)
    _one_line(e, str(f), "MOTION", "truncated")


# --------------------------------------------------------------------------------------------
# ASF/AMC: a tiny skeleton written here

ASF = """# tiny test skeleton
:version 1.10
:name TEST
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
   test
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lhipjoint
     direction 1 0 0
     length 1
     axis 0 0 0  XYZ
  end
  begin
     id 2
     name lfemur
     direction 0 -1 0
     length 8
     axis 0 0 20  XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 3
     name ltibia
     direction 0 -1 0
     length 8
     axis 0 0 0  XYZ
    dof rx
    limits (-10.0 170.0)
  end
  begin
     id 4
     name lowerback
     direction 0 1 0
     length 10
     axis 0 0 0  XYZ
    dof rx ry rz
  end
  begin
     id 5
     name head
     direction 0 1 0
     length 4
     axis 0 0 0  XYZ
  end
:hierarchy
  begin
    root lhipjoint lowerback
    lhipjoint lfemur
    lfemur ltibia
    lowerback head
  end
"""

AMC_FRAMES = [
    # root TX TY TZ RX RY RZ, lfemur rx ry rz, ltibia rx, lowerback rx ry rz
    ([0, 18, 0, 0, 0, 0], [0, 0, 0], [0], [0, 0, 0]),
    ([1, 18, 2, 0, 90, 0], [0, 0, 0], [90], [0, 0, 0]),
    ([0, 18, 0, 0, 0, 0], [30, 0, 0], [0], [0, 0, 0]),
]


def _amc_text(newline: str = "\n") -> str:
    out = ["#!OML:ASF test.asf", ":FULLY-SPECIFIED", ":DEGREES"]
    for i, (root, fem, tib, back) in enumerate(AMC_FRAMES, 1):
        out += [str(i), "root " + " ".join(map(str, root)), "lowerback " + " ".join(map(str, back)),
                "lfemur " + " ".join(map(str, fem)), "ltibia " + " ".join(map(str, tib))]
    return newline.join(out) + newline


def _write_pair(d: Path, newline: str = "\n") -> Path:
    (d / "subj.asf").write_bytes(ASF.replace("\n", newline).encode())
    amc = d / "subj_01_test.amc"
    amc.write_bytes(_amc_text(newline).encode())
    return amc


U = 0.0254 / 0.45  # metres per ASF unit


def _y_up_units_to_zup_m(p):
    x, y, z = p
    return np.array([z, x, y]) * U


@pytest.mark.parametrize("newline", ["\n", "\r\n"], ids=["LF", "CRLF"])
def test_asf_amc_fk(tmp_path, newline):
    amc = _write_pair(tmp_path, newline)
    cap = load_capture(amc, rate_hz=2.0)
    assert cap.kind == "skeleton" and cap.n_frames == 3 and cap.rate_hz == 2.0
    assert set(cap.names) == {"root", "lhipjoint", "lfemur", "ltibia", "lowerback", "head"}
    assert any("subj.asf" in n for n in cap.notes)
    expect = {
        0: {"root": (0, 18, 0), "lhipjoint": (1, 18, 0), "lfemur": (1, 10, 0), "ltibia": (1, 2, 0), "head": (0, 32, 0)},
        # root Ry(90): (x, y, z) -> (z, y, -x); tibia Rx(90) bends the shank: dir (0,-1,0) -> (0,0,-1) -> (-1,0,0)
        1: {"root": (1, 18, 2), "lhipjoint": (1, 18, 1), "lfemur": (1, 10, 1), "ltibia": (-7, 10, 1), "head": (1, 32, 2)},
    }
    for frame, bones in expect.items():
        for name, p in bones.items():
            assert np.allclose(cap.points[name][frame], _y_up_units_to_zup_m(p), atol=1e-9), (frame, name)
    # frame 2: lfemur rx 30 with axis (0, 0, 20): R = C Rx(30) C^-1, C = Rz(20)
    def rz(a):
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def rx(a):
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    R = rz(20) @ rx(30) @ rz(-20)
    knee = np.array([1, 18, 0]) + 8 * R @ np.array([0, -1, 0])
    ankle = knee + 8 * R @ np.array([0, -1, 0])
    assert np.allclose(cap.points["lfemur"][2], _y_up_units_to_zup_m(knee), atol=1e-9)
    assert np.allclose(cap.points["ltibia"][2], _y_up_units_to_zup_m(ankle), atol=1e-9)
    P = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0.0]])
    assert np.allclose(cap.rotations["ltibia"][2], P @ R @ P.T)


def test_amc_default_rate_and_no_skeleton(tmp_path):
    amc = _write_pair(tmp_path)
    cap = load_capture(amc, min_duration_s=0.0)
    assert cap.rate_hz == 120.0
    assert any("AMC stores no frame rate: assumed 120 Hz; pass --rate" in n for n in cap.notes)
    lonely = tmp_path / "other_take.amc"
    lonely.write_text(_amc_text())
    with pytest.raises(CaptureError) as e:
        load_capture(lonely, rate_hz=2.0)
    _one_line(e, str(lonely), "skeleton", "other_take", "subj.asf")
    # an explicit skeleton works
    assert load_capture(lonely, rate_hz=2.0, skeleton=tmp_path / "subj.asf").n_frames == 3


def test_amc_bad_dof_count(tmp_path):
    amc = _write_pair(tmp_path)
    amc.write_text(_amc_text().replace("ltibia 90", "ltibia 90 1"))
    with pytest.raises(CaptureError) as e:
        load_capture(amc, rate_hz=2.0)
    _one_line(e, str(amc), "ltibia", "1 dofs")


# --------------------------------------------------------------------------------------------
# MoCap Toolbox .mat


def test_mat_round_trip(tmp_path):
    import scipy.io

    t = np.arange(120) / 60.0
    names = ["Head_FL", "Hip_FL", "Hip_FR", "Hip_BL", "Hip_BR", "Ankle_L", "Ankle_R", "BigToe_L", "BigToe_R"]
    heights = [1.6, 0.9, 0.9, 0.92, 0.92, 0.07, 0.07, 0.02, 0.02]
    data = np.zeros((120, 3 * len(names)))
    for j, h in enumerate(heights):
        data[:, 3 * j] = 100.0 * j + 10 * np.sin(t)
        data[:, 3 * j + 1] = 50.0
        data[:, 3 * j + 2] = 1000.0 * h
    s = {"type": "MoCap data", "nFrames": 120, "freq": 60, "markerName": np.array(names, dtype=object), "data": data}
    f = tmp_path / "m.mat"
    scipy.io.savemat(f, {"take": s})
    back = load_capture(f, min_duration_s=0.5)
    assert back.names == names and back.rate_hz == 60.0
    assert np.allclose(back.points["Head_FL"][:, 2], 1.6)
    assert any("mm (the MoCap Toolbox convention" in n for n in back.notes)
    mm = resolve_markers(back)
    assert mm.preset == "mocap_toolbox"
