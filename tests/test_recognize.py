"""Recognition (paper §4) on hand-built captures with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from builders import two_step_capture
from ocp_dance.interp import fn
from ocp_dance.tasks.model import TaskSequence
from ocp_dance.tasks.recognize import Thresholds, recognize

DT = 1 / 120


def test_fn_passes_points_and_velocities():
    """f_n passes every knot with the given value and velocity (zero when omitted)."""
    f = fn((0.0, 1.0), (0.4, 2.0, 3.0), (1.0, [-1.0])[0:2])
    assert f(0.0) == pytest.approx(1.0)
    assert f(0.4) == pytest.approx(2.0)
    assert f(1.0) == pytest.approx(-1.0)
    assert f(0.0, 1) == pytest.approx(0.0)
    assert f(0.4, 1) == pytest.approx(3.0)
    assert f(1.0, 1) == pytest.approx(0.0)
    # velocity is the derivative of the value (finite differences)
    ts = np.linspace(0.01, 0.99, 50)
    num = (f(ts + 1e-6) - f(ts - 1e-6)) / 2e-6
    assert np.allclose(num, f(ts, 1), atol=1e-5)
    g = fn((0.0, [0, 0, 0]), (1.0, [1, 2, 3]))
    assert np.allclose(g(0.5), [0.5, 1, 1.5])


@pytest.mark.parametrize("noise", [0.0, 0.001])
def test_two_steps_kick_and_squat(noise):
    """Exactly the built tasks are found, with their times, landings, mid-point and depth."""
    cap, truth = two_step_capture(noise=noise, seed=3)
    rec = recognize(cap)
    seq = rec.tasks
    assert len(seq.steps) == 2
    for step, (foot, t0, tf, r_f, yaw_f), has_mid in zip(seq.steps, truth["steps"], truth["mid"]):
        assert step.foot == foot
        assert abs(step.t0 - t0) <= 3 * DT + 1e-9 and abs(step.tf - tf) <= 3 * DT + 1e-9
        assert np.allclose(step.r_f, r_f, atol=0.005)
        assert abs(step.yaw_f - yaw_f) < math.radians(1)
        assert (step.mid is not None) == has_mid
    kick = seq.steps[1]
    assert abs(kick.mid.t1 - 2.55) < 0.08
    assert kick.mid.r1[2] > 0.3
    assert abs(kick.psi_f - truth["psi_f_right"]) < math.radians(2)
    assert len(seq.squats) == 1
    sq = seq.squats[0]
    assert abs(sq.d1 - 0.2) < 0.005 and abs(sq.t1 - 4.1) < 0.03
    # STEP/STAND cover the range without overlap
    s = seq.sequence
    assert s[0].t0 == pytest.approx(0.0) and s[-1].tf == pytest.approx(cap.times[-1])
    assert all(b.t0 >= a.tf - 1e-9 for a, b in zip(s, s[1:]))
    assert not rec.warnings


def test_pause_in_the_air_is_one_step():
    """A kick that holds its pose in the air (speed ~0) stays one STEP, not two."""
    cap, _ = two_step_capture(kick_hold=0.4)
    seq = recognize(cap).tasks
    assert [s.foot for s in seq.steps] == ["left", "right"]
    assert seq.steps[1].tf == pytest.approx(3.3, abs=3 * DT)


def test_thresholds_drop_small_motions():
    """A higher l_step than the left step's length removes it (eq. 1); v_step is honoured."""
    cap, _ = two_step_capture()
    assert len(recognize(cap, Thresholds(l_step=0.35)).tasks.steps) == 1  # left step ~0.30 m
    assert len(recognize(cap, Thresholds(l_squat=0.5)).tasks.squats) == 0
    assert recognize(cap, Thresholds(d_step=0.6)).tasks.counts()["STEP_mid"] == 0


def test_flight_phase_is_warned():
    """Both feet off the floor: processed, with a warning naming the span."""
    cap, _ = two_step_capture()
    m = (cap.times > 5.0) & (cap.times < 5.3)
    lift = np.zeros_like(cap.times)
    lift[m] = 0.1 * np.sin(np.pi * (cap.times[m] - 5.0) / 0.3)
    for k in cap.points:
        cap.points[k] = cap.points[k] + lift[:, None] * [0, 0, 1]
    rec = recognize(cap)
    assert any("flight" in w and "5.0" in w for w in rec.warnings), rec.warnings


def test_json_round_trip(tmp_path):
    """save -> load gives the same tasks; the contract's format tag is checked."""
    cap, _ = two_step_capture()
    seq = recognize(cap).tasks
    p = tmp_path / "t.json"
    seq.save(p)
    back = TaskSequence.load(p)
    assert back.counts() == seq.counts()
    assert back.steps[1].mid.t1 == pytest.approx(seq.steps[1].mid.t1, abs=1e-6)
    d = back.to_dict()
    assert d["format"] == "ocp-dance/tasks@1"
    d["tasks"][0]["tf"] = -1
    with pytest.raises(Exception, match=r"tasks\[0\]"):
        TaskSequence.from_dict(d, "x.json")
