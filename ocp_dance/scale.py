"""Shared conventions of both generators: dancer-to-robot scale, placement, lead-in/out.

* **Scale** (ARCHITECTURE.md): the dancer's horizontal positions (landings, mid-points) and
  squat depths are multiplied by robot leg length / dancer leg length; yaws are unchanged.
* **Stance width** (``[execution] stance_width``, :func:`adapt_stance_width`): with
  ``"robot"`` (the default) the dancer's natural stance width becomes the robot's (where that
  is the wider) and only the deviations from it are scaled; ``"scaled"`` keeps plain scaling.
* **Placement**: the robot starts in its standing posture centred on the dancer's initial
  feet (their midpoint and mean heading), with its own foot spacing.
* **Lead-in / lead-out**: the motion starts and ends with at least ``lead_s`` [s] of standing
  still; task times are shifted by the lead-in.

Stance width. Humans stand and step with their feet much closer together, relative to their
hips, than a robot's thick legs allow (the Charleston dancer's feet are 4 cm apart in his
pelvis frame, his hip joints 18 cm; Talos' thighs are 12 mm apart at its 17 cm standing
width), so plain scaling asks for steps whose legs pass through each other. The lateral
placement is therefore mapped separately from the rest:

* *Lateral separation* ``s`` of a foot from the support foot: the component of its position
  on Sigma_s along the pelvis's left axis (the waist yaw ``psi_f`` at the landing, the task
  processors' waist yaw at ``t1`` for a mid-point), signed so that an uncrossed foot has
  ``s > 0`` (the left foot left of the right one). The pelvis frame, not the feet's: the hips
  sit in it (what the legs collide by), and it stays defined when the feet turn out (the
  CMU modern dancer's feet point 180 deg apart in first position).
* *Natural width* ``w_d`` of the dancer (:func:`dancer_stance_width`): the median of ``s``
  over the dancer's double-support stances (the start, and each STEP's landing). A median,
  so that the minority of wide, narrow or crossed stances does not move it; stances
  counted, not weighted by their duration, so that a walk's instantaneous double supports
  count and a long final rest does not dominate. The robot's natural width is
  ``w_r = 2 * robot.foot_y``.
* *Map* (:func:`lateral_target`): an uncrossed foot (``s >= 0``) goes to
  ``W + scale * (s - w_d)`` with ``W = max(w_r, scale * w_d)``: the natural width becomes the
  robot's, the deviation from it (narrower, wider) is kept, scaled. That is plain scaling
  plus a constant ``offset = max(0, w_r - scale * w_d)`` (:func:`stance_offset`). Only
  widened, never narrowed: a dancer whose scaled stance is already wider than the robot's
  (mct_dance: 0.248 m scaled against Talos' 0.17 m) leaves the legs room, and narrowing him
  to the robot's width only brought the legs together (on mct_dance the median clearance of
  its STEPs' nominals fell from -16 to -43 mm; on the default dance 3 mm of narrowing made 3
  of its 16 reachable steps collide). A crossed foot (``s < 0``, past the other foot) keeps its crossing,
  scaled, ``scale * s``, but no deeper than the legs allow: along the STEP's nominal (the leg
  IK of its task motion, as :func:`ocp_dance.runs.landing_deviation` measures reachability)
  the legs' proxy spheres must stay ``collision_margin`` apart wherever they do with the
  crossing fully reduced to ``offset``, the image of in-line feet, and no closer than then
  wherever they do not (a STEP that also collides by its turn or the pelvis twist is not
  uncrossed for that); the landing's and the mid-point's crossings are reduced together, by
  bisection.
* The longitudinal component and the yaws are plain-scaled/unchanged. The map applies to
  each STEP relative to its support foot, so the feet's midpoint follows the dancer's (each
  foot is displaced by about half the offset, outwards).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from .mocap.capture import Capture
from .tasks.model import MidPoint, Squat, Stand, Step, TaskSequence

#: ``[execution] stance_width`` values: "robot" (natural width mapped to the robot's),
#: "scaled" (plain scaling of the lateral placement)
STANCE_WIDTH_MODES = ("robot", "scaled")
#: [m] resolution of the crossing-depth bisection
CROSSING_TOL = 1e-3
#: [m] a crossing may come this much closer than the margin (round-off of the leg IK)
CLEARANCE_TOL = 1e-4
#: [s] sampling of a STEP's nominal in the legs check (that of runs.landing_deviation)
CHECK_DT = 0.02


def step_check_times(st: Step) -> np.ndarray:
    """[s] where a STEP's nominal is checked for the legs' clearance (here and in
    :func:`ocp_dance.runs.landing_deviation`): from its t0 to its tf every ~:data:`CHECK_DT`,
    at least 3 samples."""
    return np.linspace(st.t0, st.tf, max(3, int(round((st.tf - st.t0) / CHECK_DT)) + 1))


def dancer_leg_length(capture: Capture, markers, floor_z: float = 0.0) -> float:
    """Dancer's leg length [m]: median height of the hip points above the floor.

    ``markers`` is a :class:`~ocp_dance.mocap.markers.MarkerMap`. With hip joint centres
    (skeletons) this is the hip height; with ASIS markers it is ~3-5 cm more, a bias shared by
    both methods. Falls back to the pelvis points.
    """
    roles = [r for r in ("left_hip", "right_hip") if markers.has(r)] or ["pelvis"]
    z = np.concatenate([markers.points(capture, r)[:, 2] for r in roles]) - floor_z
    z = z[np.isfinite(z)]
    return float(np.median(z))


# --------------------------------------------------------------------------------------------
# Stance width
# --------------------------------------------------------------------------------------------


def _left_axis(yaw: float) -> np.ndarray:
    """(2,) unit vector of the left (y) axis of a frame of heading ``yaw``."""
    return np.array([-math.sin(yaw), math.cos(yaw)])


def _circmean2(a: float, b: float) -> float:
    return math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def _sign(foot: str) -> float:
    """+1 for the left foot (uncrossed left of the right one), -1 for the right."""
    return 1.0 if foot == "left" else -1.0


def _waist_yaws(seq: TaskSequence) -> list[tuple[float, float]]:
    """Per STEP (time order): (support yaw, waist yaw at t0) in the world [rad], as the task
    processors chain them (:func:`ocp_dance.tasks.processors.task_trajectories`: the
    initial waist yaw is the feet's mean yaw, each STEP ends at ``psi_f`` on Sigma_s)."""
    from .tasks.processors import support_phases

    L, R = seq.initial["left_sole"], seq.initial["right_sole"]
    psi = _circmean2(float(L[2]), float(R[2]))
    out = []
    for ph in support_phases(seq):
        if not ph.is_step:
            continue
        st = ph.task
        s_yaw = float(ph.feet[0 if st.support == "left" else 1][2])
        out.append((s_yaw, psi))
        psi = psi + _wrap(st.psi_f + s_yaw - psi)
    return out


def _mid_waist_yaw(st: Step, s_yaw: float, psi0: float) -> float:
    """Waist yaw on Sigma_s at the mid-point time t1 (the processors' f_2 from psi0 at t0
    to psi_f at tf)."""
    from .interp import fn

    psif = psi0 + _wrap(st.psi_f + s_yaw - psi0)
    psi1 = float(np.asarray(fn((st.t0, psi0), (st.tf, psif))(st.mid.t1)).reshape(-1)[0])
    return psi1 - s_yaw


def stance_separations(seq: TaskSequence) -> np.ndarray:
    """(1 + n_steps,) [m] lateral separation of the feet in the dancer's double-support stances:
    at the start (along the feet's mean heading: the sequence has no waist yaw there) and at
    each STEP's landing (the swing foot from the support foot along the pelvis's left axis,
    ``psi_f``), signed so that uncrossed feet are > 0."""
    L = np.asarray(seq.initial["left_sole"], float)
    R = np.asarray(seq.initial["right_sole"], float)
    out = [float((L[:2] - R[:2]) @ _left_axis(_circmean2(L[2], R[2])))]
    for st in seq.steps:
        out.append(_sign(st.foot) * float(np.asarray(st.r_f, float)[:2] @ _left_axis(st.psi_f)))
    return np.array(out)


def dancer_stance_width(seq: TaskSequence) -> float:
    """[m] the dancer's natural stance width: median of :func:`stance_separations`."""
    return float(np.median(stance_separations(seq)))


def stance_offset(w_d: float, w_r: float, scale: float) -> float:
    """[m] what an uncrossed step gains over plain scaling: ``max(0, w_r - scale * w_d)``."""
    return max(0.0, w_r - scale * w_d)


def lateral_target(s: float, w_d: float, w_r: float, scale: float) -> tuple[float, float]:
    """The robot's lateral separation for the dancer's ``s`` [m] (module docstring).

    Args:
        s: dancer's lateral separation of the foot from the support foot (> 0: uncrossed).
        w_d: the dancer's natural width [m]; w_r: the robot's [m]; scale: length scale.

    Returns:
        ``(target, uncrossed)`` [m]: the mapped separation, and the most a crossing may be
        reduced to by the legs check: for an uncrossed foot both are ``scale * s + offset``
        (:func:`stance_offset`); for a crossed one the target is ``scale * s`` and the
        uncrossed value ``offset``, the image of in-line feet.
    """
    off = stance_offset(w_d, w_r, scale)
    if s >= 0.0:
        return scale * s + off, scale * s + off
    return scale * s, off


def _legs_clearance(robot, seq: TaskSequence, st: Step, kit) -> np.ndarray:
    """(N,) [m] smallest distance between the legs' proxy spheres at each sample of the
    nominal of ``st`` (leg IK of the task motion) at :func:`step_check_times`."""
    from .ocp.problem import nominal_body
    from .robots.proxies import sphere_distances

    proxies, data = kit
    t = step_check_times(st)
    if not len(proxies.pairs):
        return np.full(len(t), np.inf)
    # the tasks up to this STEP (later ones do not change its nominal) and every SQUAT
    part = [x for x in seq.tasks if isinstance(x, Squat) or x.t0 <= st.t0 + 1e-9]
    sub = TaskSequence(seq.source, seq.rate_hz, part, seq.initial, dict(seq.thresholds), {})
    Q = nominal_body(robot, sub, t)
    return np.array([float(np.min(sphere_distances(robot, proxies, q, data))) for q in Q])


def adapt_stance_width(dancer: TaskSequence, seq: TaskSequence, robot, scale: float,
                       collision_margin: float = 0.0) -> dict:
    """Map the lateral placement of ``seq``'s STEPs (plain-scaled from ``dancer``, in the
    robot's space) to the robot's stance width, in place (module docstring).

    Args:
        dancer: the recognized sequence (dancer's lengths), STEPs in the same order as ``seq``'s.
        seq: :func:`robot_sequence`'s plain-scaled sequence; its STEPs' ``r_f`` and mid-point
            ``r1`` are changed.
        robot: registry robot (``foot_y``; its model and leg proxies for crossing steps).
        scale: length scale (robot / dancer).
        collision_margin: [m] the legs' proxy spheres must stay this far apart along a
            crossing STEP's nominal (the OCP's ``margins.collision``).

    Returns:
        the record: ``mode``, ``dancer_width_m``, ``robot_width_m``, ``offset_m``
        (:func:`stance_offset`, what an uncrossed step gains), and per STEP ``steps``: ``step``,
        ``foot``, ``tf_s``, ``dancer_lateral_m`` (s), ``lateral_m`` (the robot's), ``shift_m``
        (landing moved on Sigma_s from plain scaling, outwards > 0), ``mid_shift_m`` (or
        None; with ``mid_dancer_lateral_m``, ``mid_lateral_m``), ``crossing`` (the dancer's
        landing or mid-point crossed), for a crossing STEP ``crossing_reduction`` (0: the
        scaled crossing kept, 1: reduced to the in-line image), ``still_crossing`` (the
        robot's foot still past the other) and ``clearance_m`` (the legs' smallest clearance
        along its nominal); None otherwise.
    """
    w_d = dancer_stance_width(dancer)
    w_r = 2.0 * float(robot.foot_y)
    rec = {"mode": "robot", "dancer_width_m": w_d, "robot_width_m": w_r, "offset_m": stance_offset(w_d, w_r, scale),
           "collision_margin_m": float(collision_margin), "steps": []}
    d_steps = sorted(dancer.steps, key=lambda x: x.t0)
    r_steps = sorted(seq.steps, key=lambda x: x.t0)
    if len(d_steps) != len(r_steps):
        raise ValueError(f"expected the same STEPs in both sequences, got {len(d_steps)} and {len(r_steps)}")
    yaws = _waist_yaws(seq)
    kit = None
    for k, (ds, rs) in enumerate(zip(d_steps, r_steps)):
        sg = _sign(rs.foot)
        elems = []  # (which, n on Sigma_s, dancer xy, s, target, uncrossed)
        n = _left_axis(rs.psi_f)
        s = sg * float(np.asarray(ds.r_f, float)[:2] @ n)
        elems.append(("land", n, np.asarray(ds.r_f, float)[:2], s, *lateral_target(s, w_d, w_r, scale)))
        if rs.mid is not None and ds.mid is not None:
            n1 = _left_axis(_mid_waist_yaw(rs, *yaws[k]))
            s1 = sg * float(np.asarray(ds.mid.r1, float)[:2] @ n1)
            elems.append(("mid", n1, np.asarray(ds.mid.r1, float)[:2], s1, *lateral_target(s1, w_d, w_r, scale)))

        def apply(lam: float) -> dict:
            lat = {}
            for which, nn, xy, sd, tgt, unc in elems:
                lat[which] = tgt + lam * (unc - tgt)
                new = scale * xy + sg * (lat[which] - scale * sd) * nn
                if which == "land":
                    rs.r_f = new.tolist()
                else:
                    rs.mid = MidPoint(rs.mid.t1, [*new.tolist(), rs.mid.r1[2]], list(rs.mid.rpy1))
            return lat

        crossing = any(unc > tgt + 1e-12 for *_, tgt, unc in elems)
        lam, clear = 0.0, None
        if crossing and hasattr(robot, "model"):
            if kit is None:
                from .ocp.transcription import default_proxies

                kit = (default_proxies(robot), robot.model.createData())
            # the legs allow a crossing that keeps them apart by the margin wherever the
            # uncrossed step does (and no closer than it where it does not: a step that also
            # collides by its turn or the pelvis twist is not uncrossed for that)
            apply(1.0)
            c1 = _legs_clearance(robot, seq, rs, kit)
            need = np.minimum(collision_margin, c1) - CLEARANCE_TOL

            def allowed(lam_: float) -> tuple[bool, np.ndarray]:
                apply(lam_)
                c = _legs_clearance(robot, seq, rs, kit)
                return bool(np.all(c >= need)), c

            ok, c = allowed(0.0)
            span = max(unc - tgt for *_, tgt, unc in elems)
            near = 1.0 - CROSSING_TOL / span  # the crossing reduced but by the resolution
            if ok:
                clear = float(c.min())
            elif near <= 0.0 or not (res := allowed(near))[0]:
                lam, clear = 1.0, float(c1.min())  # the legs allow no crossing beyond in-line's image
            else:
                lo, hi, c_hi = 0.0, near, res[1]
                while (hi - lo) * span > CROSSING_TOL:
                    mid = 0.5 * (lo + hi)
                    ok, c = allowed(mid)
                    lo, hi, c_hi = (lo, mid, c) if ok else (mid, hi, c_hi)
                lam, clear = hi, float(c_hi.min())
        lat = apply(lam)
        row = {"step": k, "foot": rs.foot, "tf_s": rs.tf, "dancer_lateral_m": elems[0][3], "lateral_m": lat["land"],
               "shift_m": lat["land"] - scale * elems[0][3], "mid_dancer_lateral_m": None, "mid_lateral_m": None,
               "mid_shift_m": None, "crossing": crossing, "crossing_reduction": None, "still_crossing": None,
               "clearance_m": clear}
        if "mid" in lat:
            row.update(mid_dancer_lateral_m=elems[1][3], mid_lateral_m=lat["mid"],
                       mid_shift_m=lat["mid"] - scale * elems[1][3])
        if crossing:
            row["crossing_reduction"] = lam
            row["still_crossing"] = any(lat[which] < 0.0 for which, *_, tgt, unc in elems if unc > tgt + 1e-12)
        rec["steps"].append(row)
    return rec


# --------------------------------------------------------------------------------------------
# Turns within the hips' yaw range and speed
# --------------------------------------------------------------------------------------------

#: [rad] a STEP's feet keep this far inside the hips' yaw ranges (twice the OCP's joint margin)
TURN_RANGE_MARGIN = 0.02
#: [-] fraction of the two hip-yaw speed limits a STEP's turn may use at its peak
TURN_SPEED_FRACTION = 0.9
#: peak over mean speed of a smooth rest-to-rest turn (the minimum-jerk profile's 15/8)
SMOOTH_PEAK = 1.875
#: |z| of the unit joint axis (world, standing) above which a leg joint is the hip yaw
VERTICAL_AXIS = 0.9


def hip_yaws(robot) -> dict | None:
    """Per side, the leg joint that turns the foot about the vertical (the hip yaw): the leg
    joint whose axis is nearest to vertical with the legs straight (the model's neutral
    configuration: in a crouch, a hip yaw after the hip pitch, as on G1, leans with the
    thigh), if within ``VERTICAL_AXIS``. Returns {side: {"joint", "range": (a, b) [rad] of the foot's yaw on the
    pelvis it allows (the position limits, signed by the axis), "speed" [rad/s]}} or None
    (a leg without such a joint)."""
    import pinocchio as pin

    from .robots.stance import joint_axis

    model = robot.model
    q0 = pin.neutral(model)
    out = {}
    for side in ("left", "right"):
        best = None
        for name in robot.leg_joints[side]:
            jid = model.getJointId(name)
            iv, iq = model.joints[jid].idx_v, model.joints[jid].idx_q
            z = float(joint_axis(model, jid, q0, world=True)[2])
            if best is None or abs(z) > abs(best[1]):
                best = (name, z, iq, iv)
        name, z, iq, iv = best
        if abs(z) < VERTICAL_AXIS:
            return None
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        a, b = sorted((math.copysign(1.0, z) * lo, math.copysign(1.0, z) * hi))
        out[side] = {"joint": name, "range": (a, b), "speed": float(model.velocityLimit[iv])}
    return out


def adapt_turns(seq: TaskSequence, robot) -> dict:
    """Keep each STEP's turn within what the hips can do, in place.

    With the legs upright, a foot's yaw on the pelvis is its hip-yaw angle, so the swing
    foot W's yaw on the support foot S's frame Sigma_s is ``q_W - q_S``: it lies in
    ``[a_W - b_S, b_W - a_S]`` (the :func:`hip_yaws` ranges, less ``TURN_RANGE_MARGIN`` on
    each side) and changes only while W swings, by at most ``(v_W + v_S) T`` in a swing of
    duration T, ``TURN_SPEED_FRACTION / SMOOTH_PEAK`` of that for a smooth turn. A dancer's
    turn beyond either (a pivot of 0.66 rad on Sigma_s after one of -0.36, in 0.46 s, asks
    the 0.32 rad/s hips of Romeo for 2.2 rad/s) is reduced to the nearest yaw within them,
    the range yielding to the speed: the mid-point's yaw from the yaw at lift-off over
    ``t1 - t0``, the landing yaw from the mid-point's (or lift-off's) over the rest. Within
    the range some waist yaw lets both hips hold the landing; the waist's own yaw ``psi_f``
    stays a reference (the OCP's cost, inside its joint bounds). The later STEPs keep
    their turns on their own support feet, so the dance turns less in all by what was taken
    away. Landing positions are not changed.

    Returns:
        the record: ``hip_yaw`` (the :func:`hip_yaws` result, or None: no turn adapted),
        and per adapted STEP in ``steps``: ``step``, ``foot``, ``tf_s``, ``dancer_yaw_rad``,
        ``yaw_rad`` (landing yaw on Sigma_s), ``dancer_mid_yaw_rad`` / ``mid_yaw_rad`` (or
        None).
    """
    hips = hip_yaws(robot) if hasattr(robot, "model") else None
    rec = {"hip_yaw": hips, "range_margin_rad": TURN_RANGE_MARGIN, "speed_fraction": TURN_SPEED_FRACTION,
           "n_steps": len(seq.steps), "steps": []}
    if hips is None:
        return rec
    m = TURN_RANGE_MARGIN
    yaw = {s: float(seq.initial[f"{s}_sole"][2]) for s in ("left", "right")}
    for k, st in enumerate(sorted(seq.steps, key=lambda x: x.t0)):
        W, S = hips[st.foot], hips[st.support]
        lo = W["range"][0] - S["range"][1] + 2 * m
        hi = W["range"][1] - S["range"][0] - 2 * m
        rate = TURN_SPEED_FRACTION * (W["speed"] + S["speed"]) / SMOOTH_PEAK

        def reach(y_from: float, y: float, dt: float) -> float:
            d = rate * max(dt, 0.0)
            return float(np.clip(np.clip(y, lo, hi), y_from - d, y_from + d))

        y0 = _wrap(yaw[st.foot] - yaw[st.support])
        y_prev, t_prev, mid0, mid1 = y0, st.t0, None, None
        if st.mid is not None:
            mid0 = y0 + _wrap(st.mid.rpy1[2] - y0)
            mid1 = reach(y0, mid0, st.mid.t1 - st.t0)
            y_prev, t_prev = mid1, st.mid.t1
        yf0 = y_prev + _wrap(st.yaw_f - y_prev)
        yf = reach(y_prev, yf0, st.tf - t_prev)
        if abs(yf - yf0) > 1e-9 or (mid0 is not None and abs(mid1 - mid0) > 1e-9):
            rec["steps"].append({"step": k, "foot": st.foot, "tf_s": st.tf, "dancer_yaw_rad": float(st.yaw_f),
                                 "yaw_rad": yf, "dancer_mid_yaw_rad": mid0, "mid_yaw_rad": mid1})
            st.yaw_f = yf
            if mid1 is not None:
                st.mid = MidPoint(st.mid.t1, list(st.mid.r1), [st.mid.rpy1[0], st.mid.rpy1[1], mid1])
        yaw[st.foot] = yaw[st.support] + st.yaw_f
    return rec


def turns_summary(rec: dict) -> str:
    """One line on an :func:`adapt_turns` record (prepare's summary)."""
    if rec.get("hip_yaw") is None:
        return "turns as danced (no hip-yaw joint found in the legs)"
    h = rec["hip_yaw"]
    rows = rec["steps"]
    txt = (f"turns within the hips' yaw (left {math.degrees(h['left']['range'][0]):.0f}..{math.degrees(h['left']['range'][1]):.0f} deg, "
           f"{h['left']['speed']:.2f} rad/s): ")
    if not rows:
        return txt + f"all {rec['n_steps']} STEPs as danced"
    d = max(abs(r["yaw_rad"] - r["dancer_yaw_rad"]) for r in rows)
    return txt + f"{len(rows)} of {rec['n_steps']} STEPs reduced (landing yaw by up to {math.degrees(d):.1f} deg)"


def stance_summary(rec: dict) -> str:
    """One line on a stance-width record (prepare's summary)."""
    if rec.get("mode") != "robot":
        return "stance width scaled (plain scaling of the lateral placement)"
    rows = rec["steps"]
    sh = [abs(r["shift_m"]) for r in rows] + [abs(r["mid_shift_m"]) for r in rows if r["mid_shift_m"] is not None]
    cross = [r for r in rows if r["crossing"]]
    kept = sum(1 for r in cross if r["crossing_reduction"] == 0.0)
    still = sum(1 for r in cross if r["still_crossing"])
    txt = (f"stance width robot: dancer's {rec['dancer_width_m']:.3f} m -> robot's {rec['robot_width_m']:.3f} m "
           f"(uncrossed steps {rec['offset_m'] * 1e3:+.0f} mm wider than scaled")
    if sh:
        txt += f"; feet moved up to {max(sh) * 1e3:.0f} mm on Sigma_s"
    if cross:
        txt += (f"; {len(cross)} crossing STEP(s): {kept} kept as scaled, {len(cross) - kept} reduced by the legs, "
                f"{still} still crossing")
    return txt + ")"


# --------------------------------------------------------------------------------------------
# The robot's sequence
# --------------------------------------------------------------------------------------------


def robot_sequence(seq: TaskSequence, robot, scale: float, lead_s: float = 1.0, stance_width: str = "robot",
                   collision_margin: float = 0.0) -> TaskSequence:
    """The dancer's task sequence in the robot's space and time base.

    Args:
        seq: recognized sequence (dancer's lengths and times).
        robot: registry robot (its standing foot spacing ``foot_y`` and ``h_w`` are used; with
            ``stance_width="robot"`` also its model and leg proxies for crossing steps).
        scale: length scale (robot / dancer).
        lead_s: [s] standing time added before the first and after the last task.
        stance_width: ``"scaled"`` (every horizontal length scaled) or ``"robot"`` (the
            lateral placement mapped to the robot's stance width, :func:`adapt_stance_width`);
            a problem's ``[execution] stance_width`` (:func:`ocp_dance.pipeline.prepare`).
        collision_margin: [m] legs' clearance a kept crossing must leave ("robot" only).

    Returns:
        a new sequence: times shifted by ``lead_s`` and extended, r_f, r1 and d1 scaled (r_f
        and r1 laterally mapped with "robot"), the initial feet at the dancer's initial feet
        midpoint and heading with the robot's spacing. ``extra["robot_space"]`` records the
        robot, scale, lead-in and the stance-width mapping (``stance_width``: the record of
        :func:`adapt_stance_width`, or ``{"mode": "scaled"}``).
    """
    if stance_width not in STANCE_WIDTH_MODES:
        raise ValueError(f"stance_width: expected one of {', '.join(STANCE_WIDTH_MODES)}, got {stance_width!r}")
    out: list = []
    for t in seq.tasks:
        t = copy.deepcopy(t)
        t.t0 += lead_s
        t.tf += lead_s
        if isinstance(t, Step):
            t.r_f = [scale * x for x in t.r_f]
            if t.mid is not None:
                t.mid = MidPoint(t.mid.t1 + lead_s, [scale * x for x in t.mid.r1], list(t.mid.rpy1))
        elif isinstance(t, Squat):
            t.t1 += lead_s
            t.d1 *= scale
        out.append(t)
    seq_tasks = sorted([t for t in out if not isinstance(t, Squat)], key=lambda x: x.t0)
    # extend the STEP/STAND sequence with the lead-in and lead-out
    if seq_tasks and isinstance(seq_tasks[0], Stand):
        seq_tasks[0].t0 = 0.0
    else:
        out.append(Stand(0.0, lead_s))
    end = max(t.tf for t in out)
    if seq_tasks and isinstance(seq_tasks[-1], Stand):
        seq_tasks[-1].tf = end + lead_s
    else:
        out.append(Stand(end, end + lead_s))
    L = np.asarray(seq.initial["left_sole"], float)
    R = np.asarray(seq.initial["right_sole"], float)
    yaw = math.atan2(math.sin(L[2]) + math.sin(R[2]), math.cos(L[2]) + math.cos(R[2]))
    mid = 0.5 * (L[:2] + R[:2])
    lat = np.array([-math.sin(yaw), math.cos(yaw)]) * robot.foot_y
    initial = {
        "left_sole": [*(mid + lat).tolist(), yaw],
        "right_sole": [*(mid - lat).tolist(), yaw],
        "waist_height": float(robot.execution.h_w),
    }
    extra = dict(seq.extra)
    res = TaskSequence(seq.source, seq.rate_hz, sorted(out, key=lambda x: x.t0), initial, dict(seq.thresholds), extra)
    turns = adapt_turns(res, robot)
    stance = {"mode": "scaled"}
    if stance_width == "robot":
        stance = adapt_stance_width(seq, res, robot, scale, collision_margin)
    extra["robot_space"] = {"robot": robot.name, "scale": scale, "lead_s": lead_s, "stance_width": stance,
                            "turns": turns}
    return res
