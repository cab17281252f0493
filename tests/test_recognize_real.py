"""Recognition on the real captures of ../shared/mocap (skipped when they are absent)."""

from __future__ import annotations

import pytest

from ocp_dance.mocap import load_capture
from ocp_dance.tasks.model import TaskSequence
from ocp_dance.tasks.recognize import recognize, sweep

CLIPS = {
    "cmu_93_charleston_a.amc": dict(rate_hz=60.0),  # AMC stores no rate; 60 fps per MANIFEST
    "cmu_05_12_modern_dance.amc": dict(rate_hz=120.0),
    "cmu_05_01_walk.amc": dict(rate_hz=120.0),
    "bandai_dance_short.bvh": {},
    "mct_dance1.mat": {},
    "cmu_135_02_karate.c3d": {},
}


@pytest.mark.parametrize("name", list(CLIPS))
def test_recognition_runs_on_real_capture(mocap_dir, tmp_path, name):
    """Every real clip gives a valid exclusive STEP/STAND sequence over its whole range that
    survives the JSON contract, with steps by both feet."""
    cap = load_capture(mocap_dir / name, **CLIPS[name])
    seq = recognize(cap).tasks
    s = seq.sequence
    assert s[0].t0 == pytest.approx(cap.times[0]) and s[-1].tf == pytest.approx(cap.times[-1])
    assert all(b.t0 >= a.tf - 1e-9 for a, b in zip(s, s[1:]))
    c = seq.counts()
    assert c["STEP_left"] > 0 and c["STEP_right"] > 0
    p = tmp_path / "t.json"
    seq.save(p)
    assert TaskSequence.load(p).counts() == c


@pytest.mark.parametrize("name, n_steps", [("cmu_05_01_walk.amc", 8), ("cmu_93_charleston_a.amc", 11)])
def test_l_step_plateau_on_target_class_clips(mocap_dir, name, n_steps):
    """On the clean target-class clips the STEP count is flat over l_step in [0.02, 0.10] m
    (paper Fig. 9a); the walk is 4.4 m of straight walking, 4 steps per foot."""
    cap = load_capture(mocap_dir / name, **CLIPS[name])
    rows = sweep(cap, "l_step", [0.02, 0.04, 0.06, 0.08, 0.10])
    assert [n for _, n, _ in rows] == [n_steps] * 5


def _decimated(cap, k: int):
    """The capture as if recorded at rate_hz / k (every k-th sample)."""
    from ocp_dance.mocap.capture import Capture

    return Capture(
        times=cap.times[::k] - cap.times[0],
        points={n: p[::k] for n, p in cap.points.items()},
        rate_hz=cap.rate_hz / k,
        source=f"{cap.source} (every {k}th frame)",
        kind=cap.kind,
        rotations={n: r[::k] for n, r in cap.rotations.items()},
    )


@pytest.mark.parametrize("name, k", [("cmu_05_01_walk.amc", 4), ("cmu_93_charleston_a.amc", 2)])
def test_recognition_is_rate_independent(mocap_dir, name, k):
    """The same performance captured at 30 Hz (every k-th frame of the 120/60 Hz file; the
    class spans 30-120 Hz) gives the same STEPs: counts per foot, SQUATs, and every STEP's
    lift-off and landing within 1.5 frames of 30 Hz, and the same landing place within 2 cm (a
    30 Hz frame is 33 ms, in which a touching-down foot still moves about 1 cm)."""
    import numpy as np

    cap = load_capture(mocap_dir / name, **CLIPS[name])
    a, b = recognize(cap).tasks, recognize(_decimated(cap, k)).tasks
    assert b.counts() == a.counts()
    for sa, sb in zip(a.steps, b.steps):
        assert sb.foot == sa.foot
        assert abs(sb.t0 - sa.t0) <= 1.5 / 30 and abs(sb.tf - sa.tf) <= 1.5 / 30, (sa.t0, sa.tf, sb.t0, sb.tf)
        assert np.hypot(*(np.subtract(sb.r_f, sa.r_f))) <= 0.02
