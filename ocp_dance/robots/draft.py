"""``ocp-dance robot init``: draft a robot TOML from a URDF (and optionally its SRDF).

:func:`draft_robot` writes the whole file the loader (:mod:`ocp_dance.robots.registry`) reads:

1. the structure (:func:`ocp_dance.robots.draft_structure.draft_structure`): legs, knees, ankles,
   sole frames with their measured size and offset, torso yaw, upper body, the dancer's map onto
   it and a standing arm pose inside the limits;
2. the standing height ``h_w``: the paper's HRP-2 rule (0.86 of the leg part of the waist height,
   as the hand-written Talos and G1 files), moved into the heights the robot can hold
   (:func:`ocp_dance.robots.feasible.height_ranges`: inside every joint limit with the knee
   margin ``theta_s``, and single support at or below :data:`EFFORT_FRACTION` of the legs' effort
   limits) with :data:`HEIGHT_MARGIN` to spare when the rule falls outside;
3. the paper's other execution parameters (Table 2) scaled from HRP-2 by dynamic similarity
   (equal Froude number): the heights ``h_s h_h h_v`` by leg length, the landing speed ``v_v``
   and the balance time ``t_p`` by its square root, then ``v_v`` capped by the legs' velocity
   limits (:func:`sole_speed_limit`: the vertical sole speed the leg joints allow at the standing
   pose, of which :data:`SPEED_FRACTION` is left for landing); the shortest swing those limits
   allow is said; ``t_z``, ``theta_s`` and ``dt`` are HRP-2's (controller timing, an angle, the
   output step), each with the reason in a comment;
4. self-collision: the pairs always in contact over a sweep of leg motions (not only at standing)
   are disabled in an SRDF written beside the TOML, the pairs between the two legs never (a given
   SRDF that disables them is copied without those entries).

Every guess is marked ``GUESS`` in the file's comments; what could not be decided is returned and
printed. The draft is loaded back before it is returned: a file that does not load is an error.
"""

from __future__ import annotations

import functools
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..resources import erd_robots_dir

#: the paper's HRP-2 (Nakaoka et al. 2007, Table 2 and §6): extended-leg waist height [m] and h_w [m]
HRP2_EXTENDED_WAIST_M = 0.71
HRP2_H_W_M = 0.61
HRP2 = {"h_s": 0.05, "h_h": 0.006, "h_v": 0.005, "v_v": 0.13, "t_z": 0.025, "t_p": 0.4, "theta_s_deg": 6.0,
        "dt": 0.005}
#: the fraction of the legs' vertical sole speed limit (:func:`sole_speed_limit`) a landing at
#: v_v may use; the rest is left to the other motions of the leg
SPEED_FRACTION = 0.5
#: the peak speed of a minimum-jerk move over a distance d in a time T is this times d / T
MIN_JERK_PEAK = 1.875
#: static single support may use this fraction of a leg joint's effort limit; the rest is left to
#: the motion's accelerations
EFFORT_FRACTION = 0.8
#: [m] how far inside the feasible heights a moved h_w is put
HEIGHT_MARGIN = 0.01
#: leg-motion sweep of the collision pairs: configurations, and the fraction of them a pair must
#: touch in to be disabled
SWEEP_SAMPLES = 120
ALWAYS_FRACTION = 0.98


@dataclass
class Draft:
    """What ``robot init`` drafted.

    Attributes:
        toml: the TOML file's text; srdf: the SRDF's text (None when none is needed).
        name: the robot's name.
        undecided: one line per thing it could not decide (printed; the file then needs a hand).
        notes: one line per choice worth saying (printed).
    """

    toml: str
    srdf: str | None
    name: str
    undecided: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(round(v, 7))
    return str(v)


def _urdf_key(urdf: Path, out: Path) -> str:
    """How the TOML names the URDF: relative to example-robot-data's robots/ folder when it is in
    it (any machine with that package finds it), else relative to the TOML, else absolute."""
    urdf = urdf.resolve()
    for base in (erd_robots_dir(), out.parent.resolve()):
        try:
            return str(urdf.relative_to(base))
        except ValueError:
            continue
    return str(urdf)


def _robot_name(urdf: Path) -> str:
    try:
        name = ET.parse(urdf).getroot().get("name") or urdf.stem
    except ET.ParseError:
        name = urdf.stem
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_").lower() or "robot"


def _comment(lines: list[str], text: str, width: int = 96) -> None:
    words, cur = text.split(), "#"
    for w in words:
        if len(cur) + 1 + len(w) > width:
            lines.append(cur)
            cur = "#  "
        cur += " " + w
    lines.append(cur)


def _render(name: str, urdf_key: str, srdf_key: str | None, st, ex: dict[str, float], why: dict[str, str],
            guesses: list[str], rotor: bool = False, root_link: tuple[str, str] | None = None) -> str:
    L: list[str] = [f"# {name}: drafted by `ocp-dance robot init` from its URDF; check it with `ocp-dance robot check`.",
                    "# Units: m, s, rad (theta_s_deg in degrees). Frames: world z up, floor z = 0. Lines marked",
                    "# GUESS are the draft's own choices: look at them first.", ""]
    L.append(f"name = {_toml_value(name)}")
    L.append(f"urdf = {_toml_value(urdf_key)}")
    if root_link:
        _comment(L, f"GUESS: {root_link[1]}: the loader re-roots the URDF at this link (the same robot, its "
                    "joint angles unchanged; exports give the pose of the URDF's own root link).")
        L.append(f"root_link = {_toml_value(root_link[0])}")
    if st.heading:
        L.append("# GUESS: the URDF's root frame does not face forward (the knees flex toward its "
                 f"{math.degrees(st.heading):+.0f} deg");
        L.append("# direction): the loader turns it by this angle about z, so that x points where the robot faces.")
        L.append(f"root_yaw_deg = {round(math.degrees(st.heading), 3)}")
    if srdf_key:
        L.append("# SRDF written by robot init: the collision pairs disabled (see its comments).")
        L.append(f"srdf = {_toml_value(srdf_key)}")
    if srdf_key and rotor:
        L += ["", "[actuators]", "# armature: the joints' reflected rotor inertia from the SRDF's <rotor_params>.",
              "armature_from_srdf = true"]
    else:
        L += ["", "[actuators]", "# GUESS: no rotor data in the URDF or SRDF: every joint's armature (reflected rotor "
              "inertia,", "# kg m^2) is this default; put the motors' values in [actuators.armature] when known.",
              "armature_default = 0.01"]
    L += ["", "[feet]"]
    _comment(L, "sole_size [m]: [length along the sole frame's x, width along y], measured from the feet's "
                "collision geometry (ocp_dance.robots.measure_sole: the bounding box of the points within 2 mm "
                "of the lowest one).")
    L.append(f"sole_size = {_toml_value([round(float(v), 4) for v in st.sole_size])}")
    for side in ("left", "right"):
        L += ["", f"[feet.{side}]", f"frame = {_toml_value(st.feet[side])}"]
        rpy = st.sole_rpy.get(side)
        if rpy is not None:
            L += ["# GUESS: no frame on the foot is laid along it (x forward, z up); the sole's axes are that frame's",
                  "# turned by these roll, pitch, yaw [rad] (the loader adds the turned frame, named frame + \"#sole\").",
                  f"rpy = {_toml_value([float(v) for v in rpy])}"]
        L.append(f"sole_offset = {_toml_value([round(float(v), 4) for v in st.sole_offset[side]])}   # [m] sole centre in "
                 + ("the turned frame" if rpy is not None else "that frame"))
    L += ["", "[joints]", f"torso_yaw = {_toml_value(st.torso_yaw)}",
          "upper_body = [" + ", ".join(_toml_value(j) for j in st.upper_body) + "]"]
    for side in ("left", "right"):
        L += ["", f"[joints.{side}]", f"leg = {_toml_value(list(st.legs[side]))}", f"knee = {_toml_value(st.knees[side])}",
              f"ankle = {_toml_value(st.ankles[side])}"]
    L += ["", "[standing]", 'foot_y = "neutral"   # the URDF\'s hip spacing', 'feet_x = "com"      # CoM above the soles',
          "", "[standing.upper_body]", "# [rad] GUESS: a mild arm pose inside the limits (hands clear of the hips)."]
    for j, v in st.standing_upper_body.items():
        L.append(f"{j} = {_toml_value(float(v))}")
    L += ["", "[execution]"]
    for k in ("h_w", "h_s", "h_h", "h_v", "v_v", "t_z", "t_p", "theta_s_deg", "dt"):
        _comment(L, why[k])
        L.append(f"{k} = {_toml_value(float(ex[k]))}")
    L += ["", "[upper_body_map]"]
    _comment(L, "q = sign * angle + offset (ocp_dance.robots.ANATOMICAL_ANGLES; offset = the joint's value with the "
                "arm hanging straight, found by forward kinematics). GUESS: each joint's angle from its axis.")
    L.append(f"hold = {_toml_value(list(st.hold))}")
    L += ["", "[upper_body_map.drive]"]
    for j, d in st.drive.items():
        L.append(f"{j} = {{ angle = {_toml_value(d['angle'])}, sign = {int(d['sign'])}, "
                 f"offset = {_toml_value(float(d['offset']))} }}")
    if guesses:
        L += ["", "# What the draft decided from the model (robot init's notes):"]
        for g in guesses:
            _comment(L, "GUESS: " + g)
    return "\n".join(L) + "\n"


def sole_speed_limit(robot, q: np.ndarray, side: str = "left") -> tuple[float, str]:
    """The largest vertical speed [m/s] of the ``side`` sole relative to the root, at
    configuration ``q``, that the leg's joint velocity limits allow, and the joint that sets it:
    the leg joint rates of a unit vertical sole velocity (orientation held) are
    ``J_leg^-1 e_z`` (``J_leg`` the sole frame's 6 x 6 Jacobian on that leg's joints, world
    axes), and the speed is ``min_j v_max_j / |qdot_j|``."""
    model, data = robot.model, robot.model.createData()
    i = ("left", "right").index(side)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, robot.sole_frame_ids[i], pin.LOCAL_WORLD_ALIGNED)
    iv = [model.joints[model.getJointId(j)].idx_v for j in robot.leg_joints[side]]
    qd = np.linalg.lstsq(J[:, iv], np.array([0.0, 0, 1, 0, 0, 0]), rcond=None)[0]
    vmax = np.asarray(model.velocityLimit)[iv]
    ratio = vmax / np.maximum(np.abs(qd), 1e-12)
    k = int(np.argmin(ratio))
    return float(ratio[k]), robot.leg_joints[side][k]


def _execution(robot, hr, notes: list[str], undecided: list[str]) -> tuple[dict[str, float], dict[str, str]]:
    """The execution parameters (module docstring) and a comment for each."""
    model, data = robot.model, robot.model.createData()
    q_ext = hr.samples[0].q
    pin.forwardKinematics(model, data, q_ext)
    hip = float(data.oMi[model.getJointId(robot.leg_joints["left"][0])].translation[2])
    z_ext = hr.extended
    rule = z_ext - (1 - HRP2_H_W_M / HRP2_EXTENDED_WAIST_M) * hip
    lo_lim = hr.limits[0] if hr.limits else None
    lo = max(x for x in (hr.limits[0] if hr.limits else -math.inf, hr.effort[0] if hr.effort else -math.inf))
    hi = hr.knee_margin
    h_w, moved = rule, ""
    if hr.limits is None:
        undecided.append("execution.h_w: no standing height inside the joint limits with the knee margin "
                         f"(theta_s {math.degrees(robot.execution.theta_s):.0f} deg)")
    elif hr.effort is None:
        inside = [s for s in hr.samples if hr.limits[0] - 1e-9 <= s.h <= hr.limits[1] + 1e-9 and s.bend >= 0]
        least = min((s for s in inside if s.effort_ratio is not None), key=lambda s: s.effort_ratio, default=None)
        h_w = min(max(rule, hr.limits[0] + HEIGHT_MARGIN), hi)
        if least is not None:  # where single support needs the least, HEIGHT_MARGIN inside the limits
            a, b = hr.limits[0] + HEIGHT_MARGIN, hr.limits[1] - HEIGHT_MARGIN
            h_w = math.floor(1e3 * (min(max(least.h, a), b) if a <= b else (a + b) / 2)) / 1e3
        at = hr.at(h_w)
        # within the effort limits there, only not with the margin: a decision, said; beyond them: undecided
        within = least is not None and at.effort_ratio is not None and at.effort_ratio <= 1.0
        (notes if within else undecided).append(
                         f"execution.h_w: single support exceeds {EFFORT_FRACTION:.0%} of the effort limit at every "
                         f"height of [{hr.limits[0]:.3f}, {hr.limits[1]:.3f}] m"
                         + (f" ({hr.effort_joint[0]}: {hr.effort_joint[1]:.1f} of {hr.effort_joint[2]:.1f} N m)"
                            if hr.effort_joint else "")
                         + (f"; put at {h_w:.3f} m, where it needs the least ({at.effort_ratio:.0%} of "
                            f"{at.effort_joint[0]}'s {at.effort_joint[2]:.1f} N m)"
                            + ("; inside the limits, with less margin than the motion's accelerations may need: "
                               "watch the torque ratios of `compare`" if within else "; check the URDF's effort limits")
                            if least is not None else ""))
        if least is not None:
            moved = (f" Single support exceeds {EFFORT_FRACTION:.0%} of an effort limit at every height the joint "
                     f"limits allow: h_w is put where it needs the least, {h_w:.3f} m.")
    elif rule < lo + HEIGHT_MARGIN or rule > hi:
        h_w = min(max(rule, lo + HEIGHT_MARGIN), hi)
        moved = (f" The rule's {rule:.3f} m is outside the heights the robot can hold, so it is moved to "
                 f"{h_w:.3f} m.")
    h_w = round(h_w, 3)
    s = hr.at(h_w)
    bend = math.degrees(s.bend)
    L = robot.leg_length
    lr = L / HRP2_EXTENDED_WAIST_M  # leg length ratio to HRP-2
    why = {
        "h_w": (f"h_w [m] GUESS: HRP-2's ratio {HRP2_H_W_M} / {HRP2_EXTENDED_WAIST_M} = "
                f"{HRP2_H_W_M / HRP2_EXTENDED_WAIST_M:.2f} applied to the leg part of the waist height: extended legs "
                f"put the root at {z_ext:.4f} m and the hips at {hip:.4f} m, {z_ext:.4f} - 0.14 * {hip:.4f} = "
                f"{rule:.4f} m.{moved} Feasible: joint limits with the knee margin "
                f"[{lo_lim if lo_lim is not None else float('nan'):.3f}, {hi:.3f}] m"
                + (f" (below, {', '.join(hr.limit_joints)})" if hr.limit_joints else "")
                + (f"; single support within {EFFORT_FRACTION:.0%} of the effort limits from {hr.effort[0]:.3f} m"
                   if hr.effort else "")
                + f". At {h_w:.3f} m the knees bend {bend:.0f} deg (HRP-2 at 0.61 m: ~67 deg)"
                + (f", single support uses {s.effort_ratio:.0%} of {s.effort_joint[0]}'s {s.effort_joint[2]:.0f} N m."
                   if s.effort_ratio is not None else ".")),
        "h_s": (f"h_s [m]: default swing-foot height, HRP-2's {HRP2['h_s']} scaled by leg length: "
                f"{HRP2['h_s']} * {L:.3f} / {HRP2_EXTENDED_WAIST_M} = {HRP2['h_s'] * lr:.4f}."),
        "h_h": (f"h_h, h_v [m], v_v [m/s]: landing impact reduction (§6.5), HRP-2's {HRP2['h_h']}, {HRP2['h_v']} "
                f"m and {HRP2['v_v']} m/s scaled by dynamic similarity (equal Froude number v^2 / (g L)): heights by "
                f"the leg length ratio {lr:.3f}, speeds by its square root {math.sqrt(lr):.3f}. Sole rubber and "
                "servo stiffness also set them on a real robot: revisit with the MuJoCo execution check. "
                f"h_h = {HRP2['h_h']} * {lr:.3f} = {HRP2['h_h'] * lr:.4f}."),
        "h_v": f"h_v [m]: see h_h: {HRP2['h_v']} * {lr:.3f} = {HRP2['h_v'] * lr:.4f}.",
        "v_v": None,  # below, with the speed limits
        "t_z": "t_z [s]: ZMP hold at support changes; controller timing (5 steps of 5 ms), not body size: HRP-2's value.",
        "t_p": (f"t_p [s]: shortest STAND that recentres the ZMP, a balance time: HRP-2's {HRP2['t_p']} s scaled by the "
                f"square root of the leg length ratio (the pendulum time sqrt(z / g)): {HRP2['t_p']} * "
                f"{math.sqrt(lr):.3f} = {HRP2['t_p'] * math.sqrt(lr):.3f}."),
        "theta_s_deg": "theta_s [deg]: knee margin from the singular straight knee; an angle, size-independent.",
        "dt": "dt [s]: generation step = the Motion output step (5 ms contract).",
    }
    ex = dict(HRP2)
    ex["h_w"] = h_w
    ex["h_s"] = round(HRP2["h_s"] * lr, 3)
    ex["h_h"] = round(HRP2["h_h"] * lr, 4)
    ex["h_v"] = round(HRP2["h_v"] * lr, 4)
    ex["t_p"] = round(HRP2["t_p"] * math.sqrt(lr), 2)
    v_froude = HRP2["v_v"] * math.sqrt(lr)
    v_leg, v_joint = min(sole_speed_limit(robot, s.q, side) for side in ("left", "right"))
    v_v = min(v_froude, SPEED_FRACTION * v_leg)
    ex["v_v"] = round(v_v, 3)
    t_swing = 2 * MIN_JERK_PEAK * ex["h_s"] / v_leg  # up h_s and down again, each a minimum-jerk move
    why["v_v"] = (f"v_v [m/s]: see h_h: {HRP2['v_v']} * {math.sqrt(lr):.3f} = {v_froude:.4f}"
                  + (f"; the legs' velocity limits allow a vertical sole speed of {v_leg:.2f} m/s at the standing pose "
                     f"({v_joint} sets it), of which {SPEED_FRACTION:.0%} may go to landing"
                     + (f": capped at {v_v:.4f}." if v_v < v_froude else ", more than v_v.")
                     + f" A swing up to h_s and back takes at least {t_swing:.2f} s at those limits (minimum-jerk "
                     "moves); quicker steps will show as velocity faults."))
    vmax = np.asarray(robot.v_max)
    legv = np.array([robot.model.joints[robot.model.getJointId(j)].idx_v - 6 for s_ in ("left", "right")
                     for j in robot.leg_joints[s_]])
    if len(set(np.round(vmax, 6))) == 1:
        notes.append(f"every joint's URDF velocity limit is {vmax[0]:g} rad/s: a placeholder, probably; the "
                     "evaluator's velocity ratios and v_v's speed cap are only as good as these limits")
    slow = [(robot.actuated_joints[i], vmax[i]) for i in legv if vmax[i] < 2.0]
    if slow:
        notes.append("slow leg joints (URDF velocity limits): " + ", ".join(f"{n} {v:.2f} rad/s" for n, v in slow)
                     + f"; a swing up to h_s and back takes at least {t_swing:.2f} s; steps quicker than that will "
                     "show as velocity faults")
    notes.append(f"h_w {h_w:.3f} m: " + why["h_w"].split("GUESS: ", 1)[1])
    return ex, why


def _leg_pairs(robot, gm: pin.GeometryModel) -> set[tuple[str, str]]:
    """The geometry pairs between the two legs (names, sorted)."""
    side_of = robot.leg_sides()
    out = set()
    for a in gm.geometryObjects:
        for b in gm.geometryObjects:
            sa, sb = side_of.get(a.parentJoint), side_of.get(b.parentJoint)
            if sa and sb and sa != sb and a.name < b.name:
                out.add((a.name, b.name))
    return out


def _collision_srdf(robot, given: Path | None, notes: list[str], undecided: list[str]) -> str | None:
    """The SRDF of the module docstring: ``given`` (or a new one) with the pairs between the legs
    taken out of its ``<disable_collisions>`` and the pairs always in contact over the leg sweep
    put in; None when the given one (or none) serves as it is (the checker itself leaves out the
    adjacent links and the pairs touching at standing)."""
    from .collision import SelfCollision

    gm = robot.geometry_model
    link_of = {go.name: robot.model.frames[go.parentFrame].name for go in gm.geometryObjects}
    leg_links = {tuple(sorted((link_of[a], link_of[b]))) for a, b in _leg_pairs(robot, gm)}
    root = ET.fromstring(given.read_text()) if given is not None else ET.Element("robot", name=robot.name)
    dropped = [e for e in root.findall("disable_collisions")
               if tuple(sorted((e.get("link1", ""), e.get("link2", "")))) in leg_links]
    for e in dropped:
        root.remove(e)
    if dropped:
        notes.append(f"{given.name} disables {len(dropped)} pair(s) between the legs ("
                     + ", ".join(f"{e.get('link1')}-{e.get('link2')}" for e in dropped[:4])
                     + (", ..." if len(dropped) > 4 else "") + "): they stay checked (left out of the SRDF written)")
    sc = SelfCollision(robot, use_srdf=False)
    rng = np.random.default_rng(0)
    q_st = robot.standing_q()
    active = sc.pairs()
    counts = np.zeros(len(active), int)
    legq = np.asarray(robot.leg_q).reshape(-1)
    lo, hi = robot.q_lower[legq - 7], robot.q_upper[legq - 7]
    for _ in range(SWEEP_SAMPLES):
        q = q_st.copy()
        # leg motions: each leg joint anywhere between standing and 40 % of the way to its limits
        u = rng.uniform(-0.4, 0.4, len(legq))
        q[legq] = np.clip(q_st[legq] + np.where(u > 0, u * (hi - q_st[legq]), -u * (lo - q_st[legq])), lo, hi)
        counts += sc.distances(q) <= 0.0
    always = [p for p, c in zip(active, counts) if c >= ALWAYS_FRACTION * SWEEP_SAMPLES]
    have = {tuple(sorted((e.get("link1", ""), e.get("link2", "")))) for e in root.findall("disable_collisions")}
    new, between_legs = [], []
    for a, b in always:
        k = tuple(sorted((link_of[a], link_of[b])))
        if k in leg_links:
            between_legs.append((a, b))
        elif k not in have and k[0] != k[1]:
            have.add(k)
            new.append(k)
    if between_legs:
        undecided.append("collision: geometries of the two legs touch in every leg pose of the sweep ("
                         + ", ".join(f"{a}-{b}" for a, b in between_legs[:3])
                         + "): check the standing foot spacing or the collision meshes")
    if not dropped and not new:
        notes.append(f"collision: {sc.counts.active} pairs checked after the adjacent and touching-at-standing ones "
                     f"(before any SRDF); none always in contact over {SWEEP_SAMPLES} leg poses"
                     + (f"; {given.name} used as it is" if given else ": no SRDF needed"))
        return None
    root.append(ET.Comment(f" ocp-dance robot init: {len(new)} pair(s) always in contact over {SWEEP_SAMPLES} leg "
                           f"poses disabled below; {len(dropped)} pair(s) between the legs taken out "))
    for a, b in new:
        ET.SubElement(root, "disable_collisions", link1=a, link2=b, reason="Always")
    ET.indent(root)
    notes.append(f"collision: {len(new)} link pair(s) always in contact over the leg sweep disabled in the SRDF written"
                 + (f", {len(dropped)} pair(s) between the legs taken out of {given.name}" if dropped else ""))
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def draft_robot(urdf: str | Path, out: str | Path, srdf: str | Path | None = None, name: str | None = None) -> Draft:
    """Draft the robot TOML of ``urdf`` to be written at ``out`` (module docstring).

    Raises:
        InputError: a URDF or SRDF that cannot be read, a model that is not a biped humanoid (no
            two feet, legs that are not six one-dof joints), or a draft that does not load.
    """
    from .draft_structure import RerootNeeded, draft_structure
    from .feasible import height_ranges
    from .registry import (RobotConfigError, _build, build_collision_model, has_collision_geometry, rerooted_urdf,
                           urdf_model)

    urdf, out = Path(urdf), Path(out)
    if not urdf.is_file():
        raise InputError(urdf, "", "no such URDF file")
    srdf_p = Path(srdf) if srdf else None
    if srdf_p is not None and not srdf_p.is_file():
        raise InputError(srdf_p, "", "no such SRDF file")
    def structure(root_link: str | None):
        try:
            xml = rerooted_urdf(urdf, root_link)
            model, continuous = urdf_model(urdf, xml)
        except Exception as e:  # noqa: BLE001 - Pinocchio raises bare RuntimeError/ValueError
            raise InputError(urdf, "", f"Pinocchio cannot load it: {str(e).splitlines()[0]}") from None
        try:
            gm = build_collision_model(model, urdf, xml=xml)
        except ValueError as e:
            raise InputError(urdf, "", f"{e}; robot init finds the feet and measures the soles on the collision "
                                       "geometry") from None
        return draft_structure(model, gm, srdf_p), continuous

    reroot = None  # (link, why): the legs do not start at the URDF's root link
    try:
        try:
            st, continuous = structure(None)
        except RerootNeeded as e:
            reroot = (e.link, e.why)
            st, continuous = structure(e.link)
    except ValueError as e:
        raise InputError(urdf, "", str(e) + (f" (with the URDF re-rooted at {reroot[0]})" if reroot else "")) from None
    name = name or _robot_name(urdf)
    urdf_key = _urdf_key(urdf, out)
    undecided, notes = list(st.undecided), list(continuous)
    if not has_collision_geometry(urdf):
        notes.append("collision geometry: the URDF has no <collision> element; its <visual> meshes serve (the "
                     "loader does the same): the soles are measured and self-collision checked on them (convex hulls)")
    guesses = list(st.notes)
    if reroot:
        guesses.insert(0, f"root_link = {reroot[0]}: {reroot[1]}; the loader re-roots the URDF there (the same links "
                          "and joint angles; exports give the URDF's own root link)")
    srdf_key = _urdf_key(srdf_p, out) if srdf_p else None
    render = functools.partial(_render, root_link=reroot)
    # a first file with a provisional height below any leg: the robot's own quantities come from it
    ex0 = dict(HRP2, h_w=0.01)
    why0 = {k: k for k in ex0}
    rotor = srdf_p is not None and "<rotor_params" in srdf_p.read_text()
    if not rotor:
        notes.append("armature: no <rotor_params> in an SRDF: every joint gets the default 0.01 kg m^2 (a guess: "
                     "put the motors' reflected rotor inertias in [actuators.armature] when known)")
    text = render(name, urdf_key, srdf_key, st, ex0, why0, guesses, rotor)
    try:
        robot = _build(out, text)
        hr = height_ranges(robot, EFFORT_FRACTION)
        ex, why = _execution(robot, hr, notes, undecided)
        robot = _build(out, render(name, urdf_key, srdf_key, st, ex, why, guesses, rotor))
        srdf_text = _collision_srdf(robot, srdf_p, notes, undecided)
        if srdf_text is not None:
            srdf_key = out.with_suffix(".srdf").name
        text = render(name, urdf_key, srdf_key, st, ex, why, guesses, rotor)
    except RobotConfigError as e:
        raise InputError(urdf, "", f"the drafted robot file does not load: {e}") from None
    return Draft(toml=text, srdf=srdf_text, name=name, undecided=undecided, notes=notes + guesses)


def write_draft(d: Draft, out: str | Path, force: bool = False) -> list[Path]:
    """Write the draft's TOML at ``out`` (and its SRDF beside it); refuses to overwrite unless
    ``force``. The written file is loaded back (with its SRDF) to make sure it is what was checked.

    Raises:
        InputError: ``out`` (or the SRDF) exists and ``force`` is not set.
    """
    from .registry import RobotConfigError, _build

    out = Path(out)
    files = [(out, d.toml)] + ([(out.with_suffix(".srdf"), d.srdf)] if d.srdf else [])
    for f, _ in files:
        if f.exists() and not force:
            raise InputError(f, "", "exists; pass --force to overwrite it")
    out.parent.mkdir(parents=True, exist_ok=True)
    for f, text in reversed(files):  # the SRDF before the TOML that names it
        f.write_text(text)
    try:
        _build(out)
    except RobotConfigError as e:  # pragma: no cover - the draft was loaded before
        raise InputError(out, "", f"written but does not load: {e}") from None
    return [f for f, _ in files]
