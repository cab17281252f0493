"""The stance-width mapping of the retargeting (``[execution] stance_width``, ocp_dance.scale)."""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace

import numpy as np
import pytest

from ocp_dance import pipeline
from ocp_dance.errors import ProblemDefinitionError
from ocp_dance.problem import load_problem
from ocp_dance.scale import (
    CLEARANCE_TOL, _legs_clearance, dancer_stance_width, lateral_target, robot_sequence, stance_summary,
)
from ocp_dance.tasks.model import MidPoint, Squat, Stand, Step, TaskSequence


def fake_robot(foot_y: float = 0.085):
    """A robot without a model: no legs check (only foot_y, name and h_w are read)."""
    return SimpleNamespace(name="fake", foot_y=foot_y, execution=SimpleNamespace(h_w=0.9))


def dancer(w: float = 0.12, last=None, psi_last: float = 0.0, yaw_last: float = 0.0) -> TaskSequence:
    """Stands at width w, steps in place at w three times, then ``last`` = (foot, r_f, mid)."""
    tasks = [Stand(0.0, 0.5), Step("right", 0.5, 1.0, [0.0, -w], 0.0, 0.0), Stand(1.0, 1.5),
             Step("left", 1.5, 2.0, [0.0, w], 0.0, 0.0), Stand(2.0, 2.5),
             Step("right", 2.5, 3.0, [0.0, -w], 0.0, 0.0), Stand(3.0, 3.5)]
    if last is not None:
        foot, r_f, mid = last
        if foot == "right":  # the left foot steps first, so that the right one may cross it
            tasks += [Step("left", 3.5, 4.0, [0.0, w], 0.0, 0.0), Stand(4.0, 4.5)]
        t0 = tasks[-1].tf
        m = None if mid is None else MidPoint(t0 + 0.3, list(mid), [0.0, 0.0, 0.0])
        tasks += [Step(foot, t0, t0 + 0.6, list(r_f), yaw_last, psi_last, m), Stand(t0 + 0.6, t0 + 1.5)]
    return TaskSequence("test", 120.0, tasks, {"left_sole": [0.0, w / 2, 0.0], "right_sole": [0.0, -w / 2, 0.0],
                                               "waist_height": 0.9})


def lateral(step: Step, psi: float | None = None) -> float:
    """A STEP's landing separation along the pelvis's left axis on Sigma_s (uncrossed > 0)."""
    psi = step.psi_f if psi is None else psi
    return (1.0 if step.foot == "left" else -1.0) * float(np.asarray(step.r_f) @ [-math.sin(psi), math.cos(psi)])


def test_natural_width_maps_to_robot_and_deviations_are_scaled():
    w, scale, robot = 0.12, 0.9, fake_robot(0.085)
    w_r = 0.17
    assert dancer_stance_width(dancer(w)) == pytest.approx(w)
    assert lateral_target(w, w, w_r, scale)[0] == pytest.approx(w_r)
    for s, want in ((0.08, w_r + scale * (0.08 - w)), (0.3, w_r + scale * (0.3 - w))):
        d = dancer(w, ("left", [0.2, s], None))
        out = robot_sequence(d, robot, scale, 1.0, stance_width="robot")
        plain = robot_sequence(d, robot, scale, 1.0, stance_width="scaled")
        for st in out.steps[:-1]:  # the steps at the natural width land at the robot's
            assert abs(lateral(st)) == pytest.approx(w_r)
        last, last_plain = out.steps[-1], plain.steps[-1]
        assert lateral(last) == pytest.approx(want)
        assert last.r_f[0] == pytest.approx(last_plain.r_f[0])  # longitudinal: plain scaling
        assert last.yaw_f == last_plain.yaw_f and last.psi_f == last_plain.psi_f
        rec = out.extra["robot_space"]["stance_width"]
        assert rec["mode"] == "robot" and rec["dancer_width_m"] == pytest.approx(w)
        assert rec["robot_width_m"] == pytest.approx(w_r) and rec["offset_m"] == pytest.approx(w_r - scale * w)
        assert "0.120 m -> robot's 0.170 m" in stance_summary(rec)


def test_lateral_is_taken_in_the_pelvis_frame_and_mid_points_follow():
    w, scale, psi = 0.12, 1.0, 0.4
    d = dancer(w, ("left", [0.3, 0.25], [0.15, 0.2, 0.2]), psi_last=psi)
    out = robot_sequence(d, fake_robot(0.085), scale, 1.0)
    plain = robot_sequence(d, fake_robot(0.085), scale, 1.0, stance_width="scaled")
    off = 0.17 - scale * w
    shift = np.subtract(out.steps[-1].r_f, plain.steps[-1].r_f)
    assert shift == pytest.approx(off * np.array([-math.sin(psi), math.cos(psi)]))
    # the mid-point moves along the pelvis axis at t1 (between the waist yaw 0 at t0 and psi at tf)
    mshift = np.subtract(out.steps[-1].mid.r1[:2], plain.steps[-1].mid.r1[:2])
    assert np.linalg.norm(mshift) == pytest.approx(off)
    assert 0.0 < math.atan2(-mshift[0], mshift[1]) < psi
    assert out.steps[-1].mid.r1[2] == plain.steps[-1].mid.r1[2]


def test_never_narrower_than_plain_scaling():
    d = dancer(0.30, ("left", [0.2, 0.05], None))  # scaled 0.27 m, wider than the robot's 0.17 m
    out = robot_sequence(d, fake_robot(0.085), 0.9, 1.0)
    plain = robot_sequence(d, fake_robot(0.085), 0.9, 1.0, stance_width="scaled")
    assert [s.r_f for s in out.steps] == [s.r_f for s in plain.steps]
    assert out.extra["robot_space"]["stance_width"]["offset_m"] == 0.0


def _kit(robot):
    from ocp_dance.ocp.transcription import default_proxies

    return default_proxies(robot), robot.model.createData()


def test_crossing_step_stays_crossing_but_no_deeper_than_the_legs_allow(g1):
    # G1's legs allow the left foot to cross 65 mm past the right one 0.4 m ahead, not 86 mm
    scale, s = 0.72, -0.12
    out = robot_sequence(dancer(0.2, ("left", [0.4, s], None)), g1, scale, 1.0)
    last = out.steps[-1]
    row = out.extra["robot_space"]["stance_width"]["steps"][-1]
    assert row["crossing"] and row["still_crossing"]
    assert scale * s < lateral(last) < 0.0  # still past the other foot, less deep than scaled
    assert 0.0 < row["crossing_reduction"] < 1.0
    kit = _kit(g1)
    assert _legs_clearance(g1, out, last, kit).min() >= -CLEARANCE_TOL  # the legs clear...
    deeper = copy.deepcopy(out)
    deeper.steps[-1].r_f[1] -= 0.005
    assert _legs_clearance(g1, deeper, deeper.steps[-1], kit).min() < -CLEARANCE_TOL  # ...at the limit


def test_crossing_kept_as_scaled_where_the_legs_allow_it(g1):
    scale, s = 0.72, -0.05
    out = robot_sequence(dancer(0.2, ("left", [0.4, s], None)), g1, scale, 1.0)
    row = out.extra["robot_space"]["stance_width"]["steps"][-1]
    assert row["crossing_reduction"] == 0.0 and lateral(out.steps[-1]) == pytest.approx(scale * s)


def test_crossing_uncrossed_where_the_legs_allow_none(talos):
    # Talos' thighs touch at its standing width: its legs cannot cross the feet 0.3 m apart
    scale, w = 0.85, 0.12
    out = robot_sequence(dancer(w, ("right", [0.3, 0.03], None)), talos, scale, 1.0)
    row = out.extra["robot_space"]["stance_width"]["steps"][-1]
    assert row["crossing"] and not row["still_crossing"] and row["crossing_reduction"] == 1.0
    assert lateral(out.steps[-1]) == pytest.approx(0.17 - scale * w)  # the in-line feet's image


def test_scaled_reproduces_plain_scaling_exactly(talos):
    tasks = [Step("left", 0.2, 0.8, [0.25, 0.05], 0.3, 0.1, MidPoint(0.5, [0.3, -0.02, 0.3], [0.0, -0.2, 0.1])),
             Stand(0.8, 1.2), Step("right", 1.2, 1.7, [0.1, -0.25], -0.2, 0.05), Squat(1.8, 2.1, 2.5, 0.15),
             Stand(1.7, 2.6), Step("right", 2.6, 3.0, [0.2, 0.02], 0.0, 0.0)]
    seq = TaskSequence("test", 60.0, tasks, {"left_sole": [0.3, 0.7, 0.2], "right_sole": [0.2, 0.5, -0.1],
                                             "waist_height": 0.85}, {"v_step": 0.04}, {"markers": "x"})
    for robot in (talos, fake_robot(0.1)):
        out = robot_sequence(seq, robot, 0.93, 1.3, stance_width="scaled")
        assert out.extra["robot_space"]["stance_width"] == {"mode": "scaled"}
        steps_in = [t for t in tasks if isinstance(t, Step)]
        assert len(out.steps) == len(steps_in)
        for a, b in zip(steps_in, out.steps):  # every length times the scale, every time shifted
            assert b.r_f == pytest.approx([0.93 * x for x in a.r_f]) and (b.t0, b.tf) == pytest.approx((a.t0 + 1.3, a.tf + 1.3))
            assert (b.yaw_f, b.psi_f) == (a.yaw_f, a.psi_f)
            if a.mid is not None:
                assert b.mid.r1 == pytest.approx([0.93 * x for x in a.mid.r1]) and b.mid.t1 == pytest.approx(a.mid.t1 + 1.3)
        sq_in, sq = [t for t in tasks if isinstance(t, Squat)][0], out.squats[0]
        assert sq.d1 == pytest.approx(0.93 * sq_in.d1) and sq.t1 == pytest.approx(sq_in.t1 + 1.3)
        L, R = (np.asarray(out.initial[k][:2]) for k in ("left_sole", "right_sole"))
        assert np.linalg.norm(L - R) == pytest.approx(2 * robot.foot_y)
        assert 0.5 * (L + R) == pytest.approx(np.array([0.25, 0.6]))
    with pytest.raises(ValueError, match="stance_width"):
        robot_sequence(seq, talos, 0.93, stance_width="wide")


def _problem(tmp_path, value: str):
    p = tmp_path / "p.toml"
    p.write_text(f'capture = "synthetic"\nrobot = "talos"\n[execution]\nstance_width = {value}\n')
    return load_problem(p)


@pytest.mark.parametrize("value", ['"wide"', "1", "true", '["robot"]'])
def test_option_rejects_bad_values_in_one_line(tmp_path, value):
    with pytest.raises(ProblemDefinitionError) as e:
        pipeline.prepare(_problem(tmp_path, value))
    msg = str(e.value)
    assert "\n" not in msg and "execution.stance_width" in msg and "'robot', 'scaled'" in msg


@pytest.mark.parametrize("value", ['"robot"', '"scaled"'])
def test_option_accepts_robot_and_scaled(tmp_path, monkeypatch, value):
    class Parsed(Exception):
        pass

    def stop(problem):  # prepare loads the capture right after parsing [execution]
        raise Parsed

    monkeypatch.setattr(pipeline, "load_problem_capture", stop)
    with pytest.raises(Parsed):
        pipeline.prepare(_problem(tmp_path, value))
