"""Trajectories of the synthetic dancer (feet, pelvis, upper body) and the whole-body IK pass.

Feet: supporting feet are held exactly still and flat (sole frame at z = 0). A normal swing
uses the paper's interpolation (eq. 2): horizontal ``f_2<(t0, p0), (tf, pf)>``, sole lift
``f_3<(t0, 0), (t_m, h_s), (tf, 0)>`` (eq. 6), yaw ``f_2``; the foot pitches toes-down in
proportion to its lift (``2 rad/m``), which keeps every point of the sole above the floor.
A kick passes a mid-point ``f_3<(t0, p0), (t1, p1, v1), (tf, pf)>`` with a non-zero velocity
v1 at the pose (the foot never stops in the air, so the STEP stays one segment).

Pelvis: the centroid of the four pelvis markers ("waist") follows knots: over the support
foot (share ``alpha``) at lift-off and landing, between the feet in long double supports;
its height is ``h_w`` with a small rise at mid single support (``bob`` < 2 cm) and the
SQUAT shape ``f_3<(t0, h), (t1, h - d1), (tf, h)>`` (eq. 5). Pelvis rotations (yaw, small
roll and pitch) are about that centroid, so they never change the waist height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..interp import Fn
from .body import HumanBody
from .plan import FootPose, Plan

PITCH_PER_LIFT = 2.0  # [rad/m] toes-down pitch of a normal swing foot per metre of lift


@dataclass
class Motion:
    """Everything generated for one plan (noise-free).

    Attributes:
        times: (N,) [s].
        q: (N, nq) configurations of the human model (free-flyer base first).
        markers: (N, M, 3) noise-free marker positions [m], order ``body.marker_names``.
        sole_pos, sole_rot: side -> (N, 3) [m] / (N, 3, 3) designed sole-frame placements.
        ik_err: (N,) worst leg IK residual per frame (norm of the SE(3) log, [m, rad]).
        ik_iters: (N,) Newton iterations per frame.
        foot_low: side -> (N,) lowest z [m] of the heel back / toe tip on the sole.
        waist: (N, 3) designed waist point (pelvis-marker centroid) [m].
    """

    times: np.ndarray
    q: np.ndarray
    markers: np.ndarray
    sole_pos: dict[str, np.ndarray]
    sole_rot: dict[str, np.ndarray]
    ik_err: np.ndarray
    ik_iters: np.ndarray
    foot_low: dict[str, np.ndarray]
    waist: np.ndarray


def _rot_rpy(rpy: np.ndarray) -> np.ndarray:
    """(N, 3) roll-pitch-yaw -> (N, 3, 3) rotations Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy[:, 0], rpy[:, 1], rpy[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((len(r), 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def _unwrap_to(a: float, ref: float) -> float:
    """``a`` shifted by a multiple of 2 pi to lie within pi of ``ref``."""
    return ref + (a - ref + math.pi) % (2 * math.pi) - math.pi


def foot_trajectories(plan: Plan, times: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Designed sole-frame positions (N, 3) [m] and rpy (N, 3) [rad] for both feet."""
    pos: dict[str, np.ndarray] = {}
    rpy: dict[str, np.ndarray] = {}
    for side in ("left", "right"):
        f0 = plan.initial[side]
        P = np.tile([f0.x, f0.y, 0.0], (len(times), 1))
        A = np.tile([0.0, 0.0, f0.yaw], (len(times), 1))
        yaw_prev = f0.yaw
        for sw in (s for s in plan.swings if s.foot == side):
            yaw0 = _unwrap_to(sw.start.yaw, yaw_prev)
            yawf = _unwrap_to(sw.end.yaw, yaw0)
            inside = (times >= sw.t0) & (times <= sw.tf)
            after = times > sw.tf
            tt = times[inside]
            p0 = np.array([sw.start.x, sw.start.y, 0.0])
            pf = np.array([sw.end.x, sw.end.y, 0.0])
            if sw.mid is None:
                tm = 0.5 * (sw.t0 + sw.tf)
                xy = Fn([(sw.t0, p0[:2]), (sw.tf, pf[:2])])(tt)
                z = Fn([(sw.t0, 0.0), (tm, sw.lift), (sw.tf, 0.0)])(tt)
                yaw = Fn([(sw.t0, yaw0), (sw.tf, yawf)])(tt)
                P[inside] = np.column_stack([xy, z])
                A[inside] = np.column_stack([np.zeros_like(z), PITCH_PER_LIFT * z, yaw])
            else:
                t1, p1, rpy1, v1 = sw.mid
                r1 = np.array([rpy1[0], rpy1[1], _unwrap_to(rpy1[2], yaw0)])
                P[inside] = Fn([(sw.t0, p0), (t1, p1, v1), (sw.tf, pf)])(tt)
                A[inside] = Fn([(sw.t0, np.array([0.0, 0.0, yaw0])), (t1, r1), (sw.tf, np.array([0.0, 0.0, yawf]))])(tt)
            P[after] = pf
            A[after] = [0.0, 0.0, yawf]
            yaw_prev = yawf
        pos[side], rpy[side] = P, A
    return pos, rpy


def _feet_at(plan: Plan, t: float) -> dict[str, FootPose]:
    """Landed foot poses at time t (a foot in swing reports its lift-off pose)."""
    feet = dict(plan.initial)
    for sw in plan.swings:
        if sw.tf <= t + 1e-9:
            feet[sw.foot] = sw.end
    return feet


def _heading(plan: Plan, side: str, f: FootPose) -> float:
    return f.yaw - (plan.splay if side == "left" else -plan.splay)


def _mean_heading(plan: Plan, feet: dict[str, FootPose]) -> float:
    a, b = _heading(plan, "left", feet["left"]), _heading(plan, "right", feet["right"])
    return a + 0.5 * (((b - a) + math.pi) % (2 * math.pi) - math.pi)


def _catmull(knots: list[tuple[float, np.ndarray, bool]], scale: float = 0.8) -> Fn:
    """f_n through knots (t, y, hold) with Catmull-Rom velocities (zero where hold)."""
    knots = sorted(knots, key=lambda k: k[0])
    out = []
    for i, (t, y, hold) in enumerate(knots):
        if hold or i == 0 or i == len(knots) - 1:
            v = np.zeros_like(y)
        else:
            t_a, y_a, _ = knots[i - 1]
            t_b, y_b, _ = knots[i + 1]
            v = scale * (y_b - y_a) / (t_b - t_a)
        out.append((t, y, v))
    return Fn(out)


def pelvis_trajectory(plan: Plan, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Waist point (N, 3) [m], pelvis rpy (N, 3) [rad] and waist drop below h_w (N,) [m]."""
    T = plan.duration
    a = plan.alpha
    back = -0.03  # waist above the ankles, which are 3.5 cm behind the feet reference points

    def centre(feet: dict[str, FootPose], support: str | None, share: float, yaw: float, share_long: float = 0.3) -> np.ndarray:
        """Waist (x, y) between the feet, shifted toward ``support`` by ``share`` laterally
        and ``share_long`` along the heading ``yaw``."""
        mid = 0.5 * (feet["left"].xy + feet["right"].xy)
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        if support is not None:
            d = feet[support].xy - mid
            along = float(d @ fwd)
            mid = mid + share * (d - along * fwd) + share_long * along * fwd
        return mid + back * fwd

    xy_knots: list[tuple[float, np.ndarray, bool]] = []
    yaw_knots: list[tuple[float, np.ndarray, bool]] = []
    feet0 = plan.initial
    y0 = _mean_heading(plan, feet0)
    xy_knots.append((0.0, centre(feet0, None, 0.0, y0), True))
    yaw_knots.append((0.0, np.array([y0]), True))
    prev_tf = 0.0
    yaw_prev = y0
    for k, sw in enumerate(plan.swings):
        sup = "right" if sw.foot == "left" else "left"
        before = _feet_at(plan, sw.t0)
        yb = _unwrap_to(_mean_heading(plan, before), yaw_prev)
        # long double support: settle between the feet
        if sw.t0 - prev_tf > 0.7:
            for tk in (prev_tf + 0.3, sw.t0 - 0.3):
                xy_knots.append((tk, centre(before, None, 0.0, yb), True))
        xy_knots.append((sw.t0, centre(before, sup, a, yb), False))
        yaw_knots.append((sw.t0, np.array([yb]), False))
        after = dict(before)
        after[sw.foot] = sw.end
        ya = _unwrap_to(_mean_heading(plan, after), yb) + sw.pelvis_twist
        if sw.mid is not None:
            t1 = sw.mid[0]
            xy_knots.append((t1, centre(before, sup, 0.92, yb, 0.9) - 0.02 * np.array([math.cos(yb), math.sin(yb)]), False))
        xy_knots.append((sw.tf, centre(after, sup, a, ya, 0.2), False))
        yaw_knots.append((sw.tf, np.array([ya]), False))
        prev_tf = sw.tf
        yaw_prev = ya
    feetT = _feet_at(plan, T)
    yT = _unwrap_to(_mean_heading(plan, feetT), yaw_prev)
    if T - prev_tf > 0.5:
        xy_knots.append((min(prev_tf + 0.45, T - 0.05), centre(feetT, None, 0.0, yT), True))
        yaw_knots.append((min(prev_tf + 0.45, T - 0.05), np.array([yT]), True))
    xy_knots.append((T + 1.0, centre(feetT, None, 0.0, yT), True))
    yaw_knots.append((T + 1.0, np.array([yT]), True))
    xy = _catmull(xy_knots)(times)
    yaw = _catmull(yaw_knots)(times)[:, 0]

    # height, roll: knots with zero velocity (f_n), squats = eq. 5
    h_w, bob = plan.waist_height, plan.bob
    hk: list[tuple[float, float]] = [(0.0, h_w)]
    rk: list[tuple[float, float]] = [(0.0, 0.0)]
    for sw in plan.swings:
        tm = sw.mid[0] if sw.mid is not None else 0.5 * (sw.t0 + sw.tf)
        hk += [(sw.t0, h_w), (tm, h_w + bob), (sw.tf, h_w)]
        rk += [(sw.t0, 0.0), (tm, 0.04 * (-1.0 if sw.foot == "left" else 1.0)), (sw.tf, 0.0)]
    for sq in plan.squats:
        hk += [(sq.t0, h_w), (sq.t1, h_w - sq.d1), (sq.tf, h_w)]
    hk.append((T + 1.0, h_w))
    rk.append((T + 1.0, 0.0))
    hk = sorted(dict(hk).items())  # identical times share one knot (same value by design)
    rk = sorted(dict(rk).items())
    h = Fn(hk)(times)
    roll = Fn(rk)(times)
    drop = h_w - h
    pitch = 0.04 + 0.8 * drop
    # hips go back while squatting
    xy = xy - 0.3 * drop[:, None] * np.column_stack([np.cos(yaw), np.sin(yaw)])
    waist = np.column_stack([xy, h])
    return waist, np.column_stack([roll, pitch, yaw]), drop


def _smooth_weights(ind: np.ndarray, rate: float, width_s: float = 0.3) -> np.ndarray:
    """Blend (N, K) mode indicators by two passes of a ``width_s`` moving average."""
    n = max(1, int(round(width_s * rate)))
    k = np.ones(n) / n
    out = ind.astype(float)
    for _ in range(2):
        pad = np.pad(out, ((n, n), (0, 0)), mode="edge")
        out = np.column_stack([np.convolve(pad[:, j], k, mode="same")[n:-n] for j in range(out.shape[1])])
    return out / out.sum(axis=1, keepdims=True)


MODES = ("rest", "swing", "up", "side", "forward")


def upper_body(plan: Plan, times: np.ndarray, pelvis_rpy: np.ndarray, drop: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Joint-space upper-body motion with the beat: joint name -> (N,) angle [rad]."""
    beat = plan.beat
    ph = math.pi * times / beat  # one stride (2 beats) per 2 pi
    pa, pb, pt = (float(x) for x in rng.uniform(-0.4, 0.4, 3))
    amp = float(rng.uniform(0.3, 0.45))
    s1 = np.sin(ph + pa)
    s2 = np.sin(2 * ph + pb)
    ind = np.zeros((len(times), len(MODES)))
    for t0, t1, mode in plan.arm_modes:
        ind[(times >= t0) & (times < t1), MODES.index(mode)] = 1.0
    ind[ind.sum(axis=1) == 0, 0] = 1.0
    w = _smooth_weights(ind, plan.rate_hz)
    out: dict[str, np.ndarray] = {}
    zeros = np.zeros_like(times)

    def blend(per_mode: dict[str, np.ndarray | float]) -> np.ndarray:
        return sum(w[:, MODES.index(m)] * (per_mode[m] + zeros) for m in MODES)

    for side, sg in (("left", 1.0), ("right", -1.0)):
        osc = sg * s1  # arms swing opposite to each other
        out[f"{side}_shoulder_Z"] = blend({"rest": 0.05, "swing": 0.1 + amp * osc, "up": 1.55 + 0.1 * s2,
                                           "side": 0.2 + 0.1 * s2, "forward": 1.05 + 0.15 * s2})
        out[f"{side}_shoulder_X"] = blend({"rest": 0.2, "swing": 0.25 + 0.05 * s2, "up": 0.55 + 0.1 * s2,
                                           "side": 1.25 + 0.15 * sg * s2, "forward": 0.3})
        out[f"{side}_shoulder_Y"] = blend({"rest": 0.0, "swing": 0.1, "up": 0.0, "side": 0.2, "forward": 0.3 + 0.1 * s2})
        out[f"{side}_elbow_Z"] = blend({"rest": 0.35, "swing": 0.6 + 0.25 * osc, "up": 0.4 + 0.1 * s2,
                                        "side": 0.8 + 0.35 * sg * s2, "forward": 0.55 + 0.3 * s2})
        out[f"{side}_elbow_Y"] = blend({"rest": 0.3, "swing": 0.3, "up": 0.6, "side": 0.8, "forward": 0.3})
        out[f"{side}_wrist_Z"] = blend({"rest": 0.0, "swing": 0.1 * osc, "up": 0.1, "side": 0.35 * sg * s2, "forward": 0.2 * s2})
        out[f"{side}_wrist_X"] = blend({"rest": 0.0, "swing": 0.0, "up": 0.1, "side": 0.15 * s2, "forward": 0.0})
        out[f"{side}_clavicle_joint_X"] = blend({"rest": 0.02, "swing": 0.04, "up": 0.15, "side": 0.15 + 0.05 * s2, "forward": 0.08})
    pitch0 = pelvis_rpy[:, 1]
    out["middle_lumbar_Z"] = 0.06 - 0.6 * (pitch0 - 0.04) + 0.02 * s2
    out["middle_lumbar_X"] = 0.04 * np.sin(ph + pt)
    out["middle_thoracic_Z"] = 0.03 + 0.02 * s2
    out["middle_thoracic_X"] = 0.02 * np.sin(ph + pt + 0.5)
    out["middle_thoracic_Y"] = -0.1 * s1 + blend({"rest": 0.0, "swing": 0.0, "up": 0.1, "side": -0.1, "forward": 0.0})
    out["middle_cervical_Z"] = -0.3 * (out["middle_lumbar_Z"] + out["middle_thoracic_Z"]) + 0.04 * np.sin(2 * ph + pb + 1.0)
    out["middle_cervical_X"] = -0.5 * (out["middle_lumbar_X"] + out["middle_thoracic_X"])
    out["middle_cervical_Y"] = -0.5 * out["middle_thoracic_Y"]
    return out


def generate_motion(body: HumanBody, plan: Plan, rng: np.random.Generator) -> Motion:
    """Run the whole-body kinematics: upper body in joint space, both legs by IK per frame."""
    n = int(round(plan.duration * plan.rate_hz)) + 1
    times = np.arange(n) / plan.rate_hz
    sole_pos, sole_rpy = foot_trajectories(plan, times)
    sole_rot = {s: _rot_rpy(sole_rpy[s]) for s in sole_pos}
    waist, prpy, drop = pelvis_trajectory(plan, times)
    Rp = _rot_rpy(prpy)
    ub = upper_body(plan, times, prpy, drop, rng)
    m = body.model
    Q = np.zeros((n, m.nq))
    q = body.neutral()
    for side in ("left", "right"):  # bent-knee warm start
        q[body.idx_q(f"{side}_hip_Z")] = 0.3
        q[body.idx_q(f"{side}_knee_Z")] = 0.6
        q[body.idx_q(f"{side}_ankle_Z")] = -0.3
    ub_idx = [(body.idx_q(j), v) for j, v in ub.items()]
    nl = len(body.links)
    LR = np.empty((n, nl, 3, 3))
    LP = np.empty((n, nl, 3))
    err = np.empty(n)
    iters = np.empty(n, dtype=int)
    low = {s: np.empty(n) for s in ("left", "right")}
    for i in range(n):
        q[:7] = body.base_q(waist[i], Rp[i])
        for iq, v in ub_idx:
            q[iq] = v[i]
        targets = {s: pin.SE3(sole_rot[s][i], sole_pos[s][i]) for s in ("left", "right")}
        q, it, e = body.solve_legs(q, targets, max_iter=60 if i == 0 else 30)
        Q[i] = q
        err[i], iters[i] = e, it
        LR[i], LP[i] = body.link_poses()
        for s in ("left", "right"):
            low[s][i] = body.foot_outline(s)[:, 2].min()
    markers = body.markers_from_links(LR, LP)
    return Motion(times, Q, markers, sole_pos, sole_rot, err, iters, low, waist)
