"""``ocp-dance robot check``: a robot TOML against its model, field by field.

:func:`check_robot` loads the file (the loader's own checks: every key, frame and joint; a file
that does not load is one problem, the loader's line) and then checks what loading alone does
not:

* ``execution.h_w`` against the heights the robot can hold
  (:func:`ocp_dance.robots.feasible.height_ranges`): outside the joint limits or the knee margin
  is an error, single support above 100 % of a leg joint's effort limit an error, above 80 % a
  warning; each says the feasible range;
* the soles against the feet's collision geometry (:func:`ocp_dance.robots.measure_sole`): a
  centre or size more than :data:`SOLE_TOL_M` away is a warning with the measured values;
* the dancer's neutral pose through ``[upper_body_map]`` (every anatomical angle 0 puts each
  driven joint at its offset) inside the joint limits (a warning: the retargeting clamps it);
* self-collision: the pairs kept, the closest pair standing, and an SRDF that disables pairs
  between the two legs (an error: a leg crossing the other must stay checked);
* the URDF's leg effort limits (none may be 0) and velocity limits (all equal is a placeholder:
  a warning).

Each problem is a :class:`Problem` (level, field, text); :func:`summary` gives the robot's lines
(mass, leg length, sole, standing pose, collision pairs) and :func:`standing_figure` draws the
standing pose with its sole rectangles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import OcpDanceError

#: [m] sole centre / size tolerance against the measured geometry
SOLE_TOL_M = 0.005
#: static single support above this fraction of an effort limit is a warning (above 1 an error)
EFFORT_WARN = 0.8


@dataclass(frozen=True)
class Problem:
    """One finding: ``level`` "error" or "warning", the TOML ``field`` and what is wrong."""

    level: str
    field: str
    text: str

    def line(self, source: object) -> str:
        return f"{source}: {self.field}: {self.text}" if self.field else f"{source}: {self.text}"


@dataclass
class CheckResult:
    """What :func:`check_robot` found: the robot (None if the file did not load), the problems,
    and the height analysis (None if not reached)."""

    robot: object | None
    problems: list[Problem]
    ranges: object | None = None
    #: the robot's self-collision checker, built once for the checks and the summary
    collision: object | None = None

    @property
    def ok(self) -> bool:
        return not any(p.level == "error" for p in self.problems)


def check_robot(path: str | Path) -> CheckResult:
    """Check the robot TOML at ``path`` (module docstring)."""
    from ..errors import InputError
    from .feasible import describe_ranges, height_ranges
    from .registry import load_robot

    try:
        robot = load_robot(path, cache=False)
    except (InputError, OcpDanceError) as e:
        return CheckResult(None, [Problem("error", "", str(e))])
    probs: list[Problem] = []
    model = robot.model
    eff = np.asarray(model.effortLimit[6:], float)
    vmax = np.asarray(model.velocityLimit[6:], float)
    leg_cols = {j: model.joints[model.getJointId(j)].idx_v - 6 for s in ("left", "right") for j in robot.leg_joints[s]}
    zero = [j for j, c in leg_cols.items() if not eff[c] > 0]
    if zero:
        probs.append(Problem("error", "urdf", f"leg joints without an effort limit (<limit effort> 0): {', '.join(zero)}"))
    if len(vmax) and np.allclose(vmax, vmax[0]):
        probs.append(Problem("warning", "urdf", f"every joint's velocity limit is {vmax[0]:g} rad/s, a placeholder "
                                                "probably: velocity faults are only as good as these limits"))

    # --- the standing height
    hr = height_ranges(robot, EFFORT_WARN)
    h = robot.execution.h_w
    where = describe_ranges(hr)
    if hr.limits is None or not hr.limits[0] - 1e-6 <= h <= hr.limits[1] + 1e-6:
        why = ("not below the extended-leg waist height" if h >= hr.extended else
               "above the knee margin (knees straighter than theta_s)" if hr.limits and h > hr.limits[1] else
               "outside the joint limits")
        probs.append(Problem("error", "execution.h_w", f"{h:g} m is {why}: {where}"))
        return CheckResult(robot, probs, hr)  # no standing pose to check the rest on
    else:
        s = hr.at(h)
        if s.effort_ratio is not None:
            n, t, lim = s.effort_joint
            if s.effort_ratio > 1.0:
                probs.append(Problem("error", "execution.h_w", f"{h:g} m: single support needs {t:.1f} N m of "
                                                              f"{n}'s {lim:.1f} N m: {where}"))
            elif s.effort_ratio > EFFORT_WARN:
                probs.append(Problem("warning", "execution.h_w", f"{h:g} m: single support uses {s.effort_ratio:.0%} of "
                                                                f"{n}'s {lim:.1f} N m: {where}"))
    try:
        robot.standing_q()  # the standing pose the rest is checked on (cached by the robot)
    except OcpDanceError as e:
        probs.append(Problem("error", "execution.h_w", str(e).split("execution.h_w: ", 1)[-1]))
        return CheckResult(robot, probs, hr)

    # --- the soles against the feet's geometry
    from .soles import measure_sole

    for i, side in enumerate(("left", "right")):
        try:
            m = measure_sole(model, robot.geometry_model, robot.sole_frames[i])
        except ValueError as e:
            probs.append(Problem("warning", f"feet.{side}.frame", f"sole not measurable: {e}"))
            continue
        dc = np.asarray(m.centre) - robot.sole_offsets[i]
        if np.linalg.norm(dc) > SOLE_TOL_M:
            probs.append(Problem("warning", f"feet.{side}.sole_offset",
                                 f"{np.round(robot.sole_offsets[i], 4).tolist()} m is {np.linalg.norm(dc) * 1e3:.1f} mm "
                                 f"from the measured sole centre {np.round(m.centre, 4).tolist()} m"))
        ds = np.asarray(m.size) - robot.sole_size
        if np.max(np.abs(ds)) > SOLE_TOL_M:
            probs.append(Problem("warning", "feet.sole_size", f"{np.round(robot.sole_size, 4).tolist()} m differs from "
                                                              f"the measured {side} sole {np.round(m.size, 4).tolist()} m"))

    # --- the dancer's neutral pose
    for j, d in robot.upper_body_map.items():
        k = model.joints[model.getJointId(j)].idx_q - 7
        lo, hi = robot.q_lower[k], robot.q_upper[k]
        if not lo - 1e-9 <= d.offset <= hi + 1e-9:
            probs.append(Problem("warning", f"upper_body_map.drive.{j}.offset",
                                 f"the dancer's neutral pose puts {j} at {d.offset:g} rad, outside its limits "
                                 f"[{lo:.3f}, {hi:.3f}] (the retargeting clamps it)"))

    # --- self-collision
    from .collision import SelfCollision

    sc = SelfCollision(robot)
    probs += _collision_problems(robot, sc)
    return CheckResult(robot, probs, hr, sc)


def _collision_problems(robot, sc) -> list[Problem]:
    out = []
    if robot.srdf_path is not None:
        import xml.etree.ElementTree as ET

        side_of = robot.leg_sides()
        body_side = {}
        for f in robot.model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint in side_of:
                body_side[f.name] = side_of[f.parentJoint]
        try:
            root = ET.parse(robot.srdf_path).getroot()
        except ET.ParseError as e:
            return [Problem("error", "srdf", f"{robot.srdf_path}: not valid XML ({e})")]
        between = [(e.get("link1"), e.get("link2")) for e in root.iter("disable_collisions")
                   if body_side.get(e.get("link1")) and body_side.get(e.get("link2"))
                   and body_side[e.get("link1")] != body_side[e.get("link2")]]
        if between:
            out.append(Problem("error", "srdf", f"{robot.srdf_path.name} disables {len(between)} pair(s) between the legs "
                                                f"({', '.join(f'{a}-{b}' for a, b in between[:4])}"
                                                f"{', ...' if len(between) > 4 else ''}): they must stay checked; "
                                                "`ocp-dance robot init URDF --srdf FILE` writes a copy without them"))
    if sc.counts.active == 0:
        out.append(Problem("warning", "urdf", "no self-collision pair is checked (no collision geometry?)"))
    return out


def summary(res: CheckResult) -> list[str]:
    """The robot's summary lines (``robot check`` prints them)."""
    from .collision import SelfCollision

    r = res.robot
    if r is None:
        return []
    hr = res.ranges
    q = r.standing_q()
    sc = res.collision if res.collision is not None else SelfCollision(r)
    d, pair = sc.min_distance(q)
    bend = np.degrees(r.knee_margin(q))
    lines = [f"{r.name}: {r.urdf} ({len(r.actuated_joints)} joints; legs {', '.join(r.leg_joints['left'])} / "
             f"{', '.join(r.leg_joints['right'])})",
             f"  mass {r.mass:.2f} kg; leg length {r.leg_length:.3f} m (hip to sole, extended); extended-leg waist "
             f"{r.extended_waist_height:.3f} m",
             f"  sole {r.sole_size[0]:.4f} x {r.sole_size[1]:.4f} m on {r.sole_frames[0]} / {r.sole_frames[1]}; "
             f"feet at y = +/-{r.foot_y:.4f} m",
             f"  standing: h_w {r.execution.h_w:.3f} m, knees bent {bend[0]:.0f} / {bend[1]:.0f} deg; "
             + (f"heights it can hold: {hr.limits[0]:.3f}-{hr.limits[1]:.3f} m (joint limits, knee margin)"
                if hr is not None and hr.limits else "no height inside the limits")
             + (f", single support within {hr.effort_fraction:.0%} of the effort limits from {hr.effort[0]:.3f} m"
                if hr is not None and hr.effort else ""),
             f"  self-collision: {sc.counts.active} of {sc.counts.total} pairs checked (SRDF {sc.counts.srdf_removed}, "
             f"adjacent {sc.counts.adjacent_removed}, touching at standing {sc.counts.standing_removed} left out); "
             f"closest standing {d * 1e3:.1f} mm ({pair[0]} / {pair[1]})",
             f"  upper body: {len(r.upper_body_map)} joints driven by the dancer, {len(r.upper_body_hold)} held"]
    if hr is not None:
        s = hr.at(r.execution.h_w)
        if s.effort_ratio is not None:
            n, t, lim = s.effort_joint
            lines.append(f"  single support at h_w: {s.effort_ratio:.0%} of an effort limit at most ({n}: {t:.1f} of "
                         f"{lim:.1f} N m)")
    return lines
