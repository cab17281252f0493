"""Metrics of a :class:`~ocp_dance.motion.Motion`: one implementation for every method.

Everything is computed on the dense output (every sample of ``motion.t``), with Pinocchio
only, from ``motion.q`` and ``motion.contact``; the ``zmp_ref`` stored in the Motion is
compared against but never trusted.

Conventions: SI units (m, s, rad, N, N m); world frame z up, floor z = 0. A *sole pose* is
the world placement of a sole centre (:meth:`Robot.sole_placement`: the sole frame times
the sole offset); its planar pose ``(x, y, yaw)`` takes ``yaw = atan2(R[1, 0], R[0, 0])``
of the sole frame's rotation. Velocities and accelerations come from finite differences on
the configuration manifold (:func:`ocp_dance.zmp.finite_difference_derivatives`).

Metrics (the ``evaluate --json`` keys of ARCHITECTURE.md, plus worst-case locations):

* ``zmp_margin_min_m``: min over samples with at least one foot in contact of the signed
  distance of the multibody ZMP to the support-polygon edge (> 0 inside). The support
  polygon is the convex hull of the sole rectangles (``sole_size`` [length, width] centred on
  the sole centre, oriented by the sole frame's yaw, projected on the floor) of the feet in
  contact per ``motion.contact``. ``zmp_margin_min_t_s`` its time.
* ``joint_pos_violations``: number of (sample, joint) pairs outside
  ``[q_lower - 1e-9, q_upper + 1e-9]``; ``joint_pos_excess_max_rad`` / ``_joint`` / ``_t_s``.
* ``joint_vel_ratio_max``: max over sample intervals and joints of ``|v| / v_max`` with
  ``v = pin.difference(q_k, q_k+1) / dt`` (forward difference; the time reported is the
  interval midpoint).
* ``torque_ratio_max``: max over samples and actuated joints of ``|tau| / effort`` (URDF), tau
  the inverse-dynamics torques with the soles' forces distributed in their friction cones
  (:func:`ocp_dance.sim.feedforward.feedforward_torques`, the feed-forward of the MuJoCo
  execution); ``torque_ratio_joint`` / ``_t_s``; ``torque_over_limit_fraction`` of the samples
  with some joint above its limit.
* ``knee_margin_min_rad``: min over time and knees of ``robot.knee_margin(q) - theta_s``.
* ``self_collision_min_m``: :class:`~ocp_dance.robots.collision.SelfCollision` minimum
  distance every ``collision_stride`` samples, at both samples of every contact switch and at
  the last sample; ``self_collision_pair`` / ``_t_s``.
* ``support_slip_max_m``: per contact interval of each foot, max horizontal displacement of
  the sole centre from its position at the interval start; ``support_tilt_max_rad``: max
  angle between the sole z axis and the vertical while in contact;
  ``support_height_max_m``: max |z| of the sole centre while in contact.
* with tasks, ``landing_err_max_m`` / ``landing_yaw_err_max_rad`` (per STEP in
  ``landing_steps``): the swing sole's planar pose at tf vs the landing pose
  ``S(t0) ∘ (r_f, yaw_f)``, S(t0) the support sole's actual planar pose at t0 (Sigma_s of
  the robot = its support sole centre, x along the sole heading).
  ``switch_timing_err_max_s``: each contact switch of a foot vs the nearest boundary of that
  foot's STEPs of the same kind (lift-off vs t0, touch-down vs tf). The time of a switch is
  the time of its contact sample: the last one before a lift-off, the first one of a
  touch-down (a Motion whose contact is True at t0 and at tf reads 0).
  ``squat_depth_err_max_m``: per SQUAT, ``|(z_root(t0) - z_root(t1)) - d1|``.
* ``yaw_friction_ratio_max``: in single support, ``|n_z| / (mu f_z r_eq)`` where
  ``(f, n)`` is the total contact wrench (free-flyer wrench of ``pin.rnea(q, v, a)``, in
  world axes), ``n_z`` its moment about the vertical line through the support sole centre
  and ``r_eq = (1/A) ∫_sole |r| dA`` (:func:`equivalent_friction_radius`): the largest
  torsional friction moment of a rectangle under uniform pressure is ``mu f_z r_eq``.

A metric that cannot be computed (no tasks, no single support, no contact, ...) is None.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .motion import Motion
from .tasks.model import Squat, Step, TaskSequence
from .zmp import finite_difference_derivatives, zmp_from_momentum_rate
from .contact import contact_wrench, equivalent_friction_radius  # noqa: F401 (re-exported)
from .util import planar_pose, wrap_angle

SIDES = ("left", "right")
LIMIT_TOL = 1e-9  # [rad] tolerance of the joint position limit check

#: The report keys of ARCHITECTURE.md (``evaluate --json``), always present.
REPORT_KEYS = (
    "zmp_margin_min_m", "joint_pos_violations", "joint_vel_ratio_max", "torque_ratio_max", "knee_margin_min_rad",
    "self_collision_min_m", "support_slip_max_m", "support_tilt_max_rad", "landing_err_max_m",
    "landing_yaw_err_max_rad", "switch_timing_err_max_s", "squat_depth_err_max_m",
    "yaw_friction_ratio_max",
)


@dataclass
class Evaluation:
    """Result of :func:`evaluate`.

    Attributes:
        metrics: JSON-ready dict (floats, ints, str, lists, None); the :data:`REPORT_KEYS`
            plus worst-case locations and per-step details.
        series: arrays for plots: ``t`` (N,) [s], ``zmp`` (N, 2) [m] world, ``com`` (N, 3)
            [m], ``zmp_ref`` (N, 2) [m], ``margin`` (N,) [m] (NaN without contact),
            ``polygons`` list of N (M_k, 2) counter-clockwise hull vertices [m] (empty without
            contact), ``sole_xyyaw`` (2, N, 3) [m, m, rad] planar sole poses [left, right],
            ``sole_z`` (2, N) [m], ``sole_tilt`` (2, N) [rad], ``knee_margin`` (N, 2) [rad]
            (minus theta_s), ``vel_ratio`` (N - 1,) max over joints, ``yaw_ratio`` (N,) (NaN
            outside single support), ``contact_force`` (N, 3) [N] world,
            ``collision_t`` / ``collision_d`` (K,) [s, m].
    """

    metrics: dict[str, Any]
    series: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------
# Geometry helpers
# ------------------------------------------------------------------------------------------


def sole_corners(pose: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(4, 2) [m] floor corners of a sole rectangle at planar pose (3,) [x, y, yaw]."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    R = np.array([[c, -s], [s, c]])
    return pose[:2] + local @ R.T


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(M, 2) counter-clockwise convex hull of (K, 2) points (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, np.round(np.asarray(points, float), 12))))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def signed_distance(p: np.ndarray, hull: np.ndarray) -> float:
    """[m] Signed distance of point p (2,) to the boundary of a CCW convex polygon (M, 2).

    Positive inside (distance to the nearest edge line), negative outside (minus the
    Euclidean distance to the polygon).
    """
    p = np.asarray(p, float)
    a = hull
    b = np.roll(hull, -1, axis=0)
    e = b - a
    L = np.linalg.norm(e, axis=1)
    # inward normal of a CCW polygon edge is (-e_y, e_x)
    inside = (e[:, 0] * (p[1] - a[:, 1]) - e[:, 1] * (p[0] - a[:, 0])) / L
    if np.all(inside >= 0):
        return float(inside.min())
    s = np.clip(np.einsum("ij,ij->i", p - a, e) / L**2, 0.0, 1.0)
    closest = a + s[:, None] * e
    return -float(np.linalg.norm(closest - p, axis=1).min())


def _compose(s: np.ndarray, r, yaw: float) -> np.ndarray:
    c, si = math.cos(s[2]), math.sin(s[2])
    return np.array([s[0] + c * r[0] - si * r[1], s[1] + si * r[0] + c * r[1], s[2] + yaw])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[(start, end_inclusive)] of the True runs of a bool array."""
    out, start = [], None
    for k, m in enumerate(mask):
        if m and start is None:
            start = k
        elif not m and start is not None:
            out.append((start, k - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def _f(x) -> float | None:
    """JSON float (None for NaN/inf/None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


_SC_CACHE: dict[int, Any] = {}


def _self_collision(robot):
    from .robots.collision import SelfCollision

    key = id(robot)
    if key not in _SC_CACHE:
        _SC_CACHE[key] = (robot, SelfCollision(robot))
    return _SC_CACHE[key][1]


# ------------------------------------------------------------------------------------------
# Evaluation
# ------------------------------------------------------------------------------------------


def evaluate(motion: Motion, tasks: TaskSequence | None = None, robot=None,
             collision_stride: int = 4) -> Evaluation:
    """Evaluate a Motion on its dense samples.

    Args:
        motion: the Motion (t (N,) uniformly sampled, N >= 3; q (N, nq); contact (N, 2)).
        tasks: the TaskSequence in the Motion's time base (enables landing, switch timing
            and squat metrics), or None.
        robot: a registry Robot (default: the Motion's own, :func:`load_motion_robot`); its
            contact model (``robot.contact``: mu, the yaw-friction radius) is the floor's.
        collision_stride: self-collision every this many samples (plus contact switches and
            the last sample); <= 0 skips the self-collision check (metric None).

    Returns:
        :class:`Evaluation` (see the module docstring for the metrics).

    Raises:
        ValueError: fewer than 3 samples, non-uniform time, or a q of the wrong size.
        ContactMismatch: ``robot``'s contact model is not the one the Motion was planned with.
    """
    from .robots.registry import load_motion_robot

    if robot is None:
        robot = load_motion_robot(motion)
    plan = motion.plan_contact
    if plan is not None:
        plan.check_same(robot.contact, "<motion>", "the evaluator's contact model")
    mu = robot.contact.mu
    model = robot.model
    data = model.createData()
    t = np.asarray(motion.t, float)
    Q = np.asarray(motion.q, float)
    C = np.asarray(motion.contact, bool)
    N = len(t)
    if N < 3:
        raise ValueError(f"need at least 3 samples, got {N}")
    if Q.shape != (N, model.nq):
        raise ValueError(f"q must be ({N}, {model.nq}), got {Q.shape}")
    dt = float(t[1] - t[0])
    if not np.allclose(np.diff(t), dt, rtol=0, atol=1e-6 * max(dt, 1e-9) + 1e-9):
        raise ValueError("motion.t must be uniformly sampled")
    sole_size = np.asarray(motion.sole_size if motion.sole_size is not None else robot.sole_size, float)
    frames = list(motion.sole_frames) if motion.sole_frames else list(robot.sole_frames)
    missing = [f for f in frames if not model.existFrame(f)]
    if missing:
        from .motion import MotionFormatError

        raise MotionFormatError("<motion>", "sole_frames", f"frame(s) {missing} not in the {robot.name} model")
    fids = [model.getFrameId(f) for f in frames]
    offsets = [pin.SE3(np.eye(3), np.asarray(o, float)) for o in np.asarray(motion.sole_offsets, float)]
    m_tot = pin.computeTotalMass(model)
    g = np.asarray(model.gravity.linear, float)
    names = list(robot.actuated_joints)
    metrics: dict[str, Any] = {k: None for k in REPORT_KEYS}
    metrics.update({"robot": robot.name, "method": motion.method, "n_samples": N, "dt_s": dt,
                    "duration_s": float(t[-1] - t[0]), "mu": mu,
                    "contact": robot.contact.as_dict()})

    # ---- kinematics, dynamics per sample
    V, A = finite_difference_derivatives(model, Q, dt)
    sole_xyyaw = np.zeros((2, N, 3))
    sole_z = np.zeros((2, N))
    sole_tilt = np.zeros((2, N))
    zmp = np.full((N, 2), np.nan)
    com = np.zeros((N, 3))
    force = np.zeros((N, 3))
    moment_O = np.zeros((N, 3))
    for k in range(N):
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, Q[k], V[k], A[k])
        com[k] = data.com[0]
        try:
            zmp[k] = zmp_from_momentum_rate(com[k], dh.linear, dh.angular, m_tot, g)
        except ValueError:
            pass  # no positive vertical contact force: ZMP undefined (NaN)
        force[k], moment_O[k] = contact_wrench(model, data, Q[k], V[k], A[k])
        pin.forwardKinematics(model, data, Q[k])
        for i in range(2):
            M = pin.updateFramePlacement(model, data, fids[i]) * offsets[i]
            sole_xyyaw[i, k] = planar_pose(M)
            sole_z[i, k] = M.translation[2]
            sole_tilt[i, k] = math.acos(min(1.0, max(-1.0, M.rotation[2, 2])))

    # ---- ZMP margin
    margin = np.full(N, np.nan)
    polygons: list[np.ndarray] = []
    undefined_in_contact = 0
    for k in range(N):
        feet = [i for i in range(2) if C[k, i]]
        if not feet:
            polygons.append(np.zeros((0, 2)))
            continue
        hull = convex_hull(np.vstack([sole_corners(sole_xyyaw[i, k], sole_size) for i in feet]))
        polygons.append(hull)
        if np.all(np.isfinite(zmp[k])):
            margin[k] = signed_distance(zmp[k], hull)
        else:
            undefined_in_contact += 1  # f_z <= 0 while in contact: no floor can carry it
    if np.any(~np.isnan(margin)):
        k = int(np.nanargmin(margin))
        metrics["zmp_margin_min_m"] = float(margin[k])
        metrics["zmp_margin_min_t_s"] = float(t[k])
    metrics["zmp_undefined_in_contact"] = undefined_in_contact
    zr = np.asarray(motion.zmp_ref, float)
    ok = np.all(np.isfinite(zmp), axis=1) & np.all(np.isfinite(zr), axis=1)
    if ok.any():
        err = np.linalg.norm(zmp[ok] - zr[ok], axis=1)
        metrics["zmp_ref_err_max_m"] = float(err.max())
        metrics["zmp_ref_err_rms_m"] = float(np.sqrt(np.mean(err**2)))

    # ---- joint position limits
    qj = Q[:, 7:]
    excess = np.maximum(qj - robot.q_upper, robot.q_lower - qj)  # > 0 outside
    bad = excess > LIMIT_TOL
    metrics["joint_pos_violations"] = int(bad.sum())
    k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    metrics["joint_pos_excess_max_rad"] = float(max(excess[k, j], 0.0))
    metrics["joint_pos_excess_joint"] = names[j] if bad.any() else None
    metrics["joint_pos_excess_t_s"] = float(t[k]) if bad.any() else None

    # ---- joint velocity limits (forward differences)
    Vf = np.array([pin.difference(model, Q[k], Q[k + 1]) for k in range(N - 1)]) / dt
    vmax = np.asarray(robot.v_max, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(vmax > 0, np.abs(Vf[:, 6:]) / vmax, np.nan)
    if np.any(np.isfinite(ratio)):
        k, j = np.unravel_index(int(np.nanargmax(ratio)), ratio.shape)
        metrics["joint_vel_ratio_max"] = float(ratio[k, j])
        metrics["joint_vel_ratio_joint"] = names[j]
        metrics["joint_vel_ratio_t_s"] = float(0.5 * (t[k] + t[k + 1]))
    vel_ratio = np.nanmax(np.where(np.isfinite(ratio), ratio, -np.inf), axis=1)

    # ---- joint torques (inverse dynamics, the soles' forces in their cones)
    from .sim.feedforward import feedforward_torques

    tau, _ = feedforward_torques(motion, robot)
    eff = np.asarray(model.effortLimit[6:], float)
    tr = np.abs(tau) / np.where(eff > 0, eff, np.inf)
    k, j = np.unravel_index(int(np.argmax(tr)), tr.shape)
    metrics["torque_ratio_max"] = float(tr[k, j])
    metrics["torque_ratio_joint"] = model.names[next(i for i in range(1, model.njoints) if model.joints[i].idx_v == j + 6)]
    metrics["torque_ratio_t_s"] = float(t[k])
    metrics["torque_over_limit_fraction"] = float(np.mean(tr.max(axis=1) > 1.0))

    # ---- knee margin
    km = np.array([robot.knee_margin(q) for q in Q]) - robot.execution.theta_s
    k, j = np.unravel_index(int(np.argmin(km)), km.shape)
    metrics["knee_margin_min_rad"] = float(km[k, j])
    metrics["knee_margin_joint"] = robot.knee_joints[j]
    metrics["knee_margin_t_s"] = float(t[k])

    # ---- self-collision
    col_t: list[float] = []
    col_d: list[float] = []
    if collision_stride and collision_stride > 0:
        idx = set(range(0, N, int(collision_stride))) | {N - 1}
        for i in range(2):
            for kk in np.flatnonzero(C[1:, i] != C[:-1, i]) + 1:
                idx |= {int(kk) - 1, int(kk)}
        sc = _self_collision(robot)
        best = (math.inf, ("", ""), None)
        for kk in sorted(idx):
            d, pair = sc.min_distance(Q[kk])
            col_t.append(float(t[kk]))
            col_d.append(float(d))
            if d < best[0]:
                best = (d, pair, float(t[kk]))
        metrics["self_collision_min_m"] = _f(best[0])
        metrics["self_collision_pair"] = list(best[1]) if best[2] is not None else None
        metrics["self_collision_t_s"] = best[2]
        metrics["self_collision_samples"] = len(idx)

    # ---- support foot: slip, tilt, height
    slip = (-1.0, None, None)
    tilt = (-1.0, None, None)
    height = (-1.0, None, None)
    for i, side in enumerate(SIDES):
        for a, b in _runs(C[:, i]):
            d = np.linalg.norm(sole_xyyaw[i, a:b + 1, :2] - sole_xyyaw[i, a, :2], axis=1)
            kk = int(np.argmax(d))
            if d[kk] > slip[0]:
                slip = (float(d[kk]), side, float(t[a + kk]))
            kk = int(np.argmax(sole_tilt[i, a:b + 1]))
            if sole_tilt[i, a + kk] > tilt[0]:
                tilt = (float(sole_tilt[i, a + kk]), side, float(t[a + kk]))
            hz = np.abs(sole_z[i, a:b + 1])
            kk = int(np.argmax(hz))
            if hz[kk] > height[0]:
                height = (float(hz[kk]), side, float(t[a + kk]))
    for key, (val, side, tt) in (("support_slip_max_m", slip), ("support_tilt_max_rad", tilt),
                                  ("support_height_max_m", height)):
        metrics[key] = val if side is not None else None
        stem = key.rsplit("_max_", 1)[0]
        metrics[f"{stem}_foot"] = side
        metrics[f"{stem}_t_s"] = tt

    # ---- yaw friction in single support
    r_eq = robot.contact.r_yaw
    metrics["friction_radius_m"] = r_eq
    yaw_ratio = np.full(N, np.nan)
    single = C[:, 0] ^ C[:, 1]
    for k in np.flatnonzero(single):
        i = 0 if C[k, 0] else 1
        fz = force[k, 2]
        if fz <= 0:
            continue
        p = sole_xyyaw[i, k, :2]
        nz = moment_O[k, 2] - (p[0] * force[k, 1] - p[1] * force[k, 0])  # about the vertical through p
        yaw_ratio[k] = abs(nz) / (mu * fz * r_eq)
    if np.any(np.isfinite(yaw_ratio)):
        k = int(np.nanargmax(yaw_ratio))
        metrics["yaw_friction_ratio_max"] = float(yaw_ratio[k])
        metrics["yaw_friction_t_s"] = float(t[k])
        metrics["yaw_friction_foot"] = SIDES[0 if C[k, 0] else 1]

    # ---- task metrics
    if tasks is not None:
        _task_metrics(metrics, tasks, t, Q, C, sole_xyyaw)

    series = {
        "t": t, "zmp": zmp, "com": com, "zmp_ref": zr, "margin": margin, "polygons": polygons,
        "sole_xyyaw": sole_xyyaw, "sole_z": sole_z, "sole_tilt": sole_tilt, "knee_margin": km,
        "vel_ratio": vel_ratio, "yaw_ratio": yaw_ratio, "contact_force": force,
        "collision_t": np.asarray(col_t), "collision_d": np.asarray(col_d),
    }
    return Evaluation(metrics, series)


def _task_metrics(metrics: dict, tasks: TaskSequence, t: np.ndarray, Q: np.ndarray, C: np.ndarray,
                  sole_xyyaw: np.ndarray) -> None:
    dt = float(t[1] - t[0])

    def index(tt: float) -> int | None:
        if tt < t[0] - 0.5 * dt or tt > t[-1] + 0.5 * dt:
            return None
        return int(np.clip(round((tt - t[0]) / dt), 0, len(t) - 1))

    # landing
    per_step = []
    for n, step in enumerate(s for s in tasks.tasks if isinstance(s, Step)):
        k0, kf = index(step.t0), index(step.tf)
        if k0 is None or kf is None:
            continue
        sw, su = SIDES.index(step.foot), SIDES.index(step.support)
        target = _compose(sole_xyyaw[su, k0], step.r_f, step.yaw_f)
        actual = sole_xyyaw[sw, kf]
        per_step.append({"step": n, "foot": step.foot, "tf_s": float(t[kf]),
                         "target": target.tolist(), "actual": actual.tolist(),
                         "err_m": float(np.linalg.norm(actual[:2] - target[:2])),
                         "yaw_err_rad": abs(float(wrap_angle(actual[2] - target[2])))})
    metrics["landing_steps"] = per_step
    if per_step:
        w = max(per_step, key=lambda s: s["err_m"])
        metrics["landing_err_max_m"] = w["err_m"]
        metrics["landing_err_step"] = w["step"]
        w = max(per_step, key=lambda s: s["yaw_err_rad"])
        metrics["landing_yaw_err_max_rad"] = w["yaw_err_rad"]
        metrics["landing_yaw_err_step"] = w["step"]

    # contact switch timing
    switches = []
    steps = [s for s in tasks.tasks if isinstance(s, Step)]
    for i, side in enumerate(SIDES):
        lift = [s.t0 for s in steps if s.foot == side]
        land = [s.tf for s in steps if s.foot == side]
        for k in np.flatnonzero(C[1:, i] != C[:-1, i]) + 1:
            is_lift = bool(C[k - 1, i])
            ts = float(t[k - 1] if is_lift else t[k])
            ref = lift if is_lift else land
            if ref:
                tr = min(ref, key=lambda x: abs(x - ts))
                switches.append({"foot": side, "kind": "lift" if is_lift else "touch", "t_s": ts,
                                 "task_t_s": float(tr), "err_s": abs(ts - tr)})
            else:
                switches.append({"foot": side, "kind": "lift" if is_lift else "touch", "t_s": ts,
                                 "task_t_s": None, "err_s": None})
    metrics["contact_switches"] = switches
    metrics["task_switch_count"] = 2 * len(steps)
    errs = [s for s in switches if s["err_s"] is not None]
    if errs:
        w = max(errs, key=lambda s: s["err_s"])
        metrics["switch_timing_err_max_s"] = w["err_s"]
        metrics["switch_timing_err_t_s"] = w["t_s"]
        metrics["switch_timing_err_foot"] = w["foot"]
    metrics["switch_unmatched"] = len(switches) - len(errs)

    # squat depth
    sq = []
    for n, s in enumerate(x for x in tasks.tasks if isinstance(x, Squat)):
        k0, k1 = index(s.t0), index(s.t1)
        if k0 is None or k1 is None:
            continue
        drop = float(Q[k0, 2] - Q[k1, 2])
        sq.append({"squat": n, "d1_m": s.d1, "drop_m": drop, "err_m": abs(drop - s.d1)})
    metrics["squats"] = sq
    if sq:
        w = max(sq, key=lambda s: s["err_m"])
        metrics["squat_depth_err_max_m"] = w["err_m"]
        metrics["squat_depth_err_squat"] = w["squat"]


# ------------------------------------------------------------------------------------------
# File front-end (CLI)
# ------------------------------------------------------------------------------------------


def evaluate_file(path: str | Path, tasks_path: str | Path | None = None, json_out: bool | str | Path = False,
                  collision_stride: int = 4) -> dict[str, Any]:
    """Evaluate a ``motion.npz``; returns the metrics dict.

    Args:
        path: the Motion file.
        tasks_path: TaskSequence JSON (default: ``tasks.json`` beside the Motion, if any).
        json_out: True: also write the metrics as ``evaluation.json`` beside the Motion; a
            path: write them there. The returned dict is JSON-ready either way.
        collision_stride: see :func:`evaluate`.

    Raises:
        MotionFormatError, TaskFormatError, RobotNotFound: bad input (one-line messages).
    """
    p = Path(path)
    motion = Motion.load(p)
    tp = Path(tasks_path) if tasks_path is not None else p.with_name("tasks.json")
    tasks = TaskSequence.load(tp) if (tasks_path is not None or tp.is_file()) else None
    from .robots.registry import load_motion_robot

    robot = load_motion_robot(motion)
    metrics = evaluate(motion, tasks, robot, collision_stride=collision_stride).metrics
    metrics["motion_path"] = str(p)
    metrics["tasks_path"] = str(tp) if tasks is not None else None
    if json_out is not False and json_out is not None:
        out = p.with_name("evaluation.json") if json_out is True else Path(json_out)
        out.write_text(json.dumps(metrics, indent=1) + "\n")
    return metrics


def format_report(metrics: dict[str, Any]) -> list[str]:
    """Short human summary lines of a metrics dict."""

    def v(key: str, fmt: str, scale: float = 1.0, unit: str = "") -> str:
        x = metrics.get(key)
        return "n/a" if x is None else f"{x * scale:{fmt}}{unit}"

    def at(key: str) -> str:
        x = metrics.get(key)
        return "" if x is None else f" at {x:.3f} s"

    lines = [
        f"{metrics.get('method', '?')} on {metrics.get('robot', '?')}: {metrics.get('n_samples')} samples, "
        f"{metrics.get('duration_s', 0):.2f} s",
        f"ZMP margin min      {v('zmp_margin_min_m', '.1f', 1e3, ' mm')}{at('zmp_margin_min_t_s')}",
        f"joint limits        {metrics.get('joint_pos_violations')} violations"
        + (f" (worst {metrics['joint_pos_excess_joint']} +{metrics['joint_pos_excess_max_rad']:.4f} rad)"
           if metrics.get("joint_pos_excess_joint") else ""),
        f"velocity ratio max  {v('joint_vel_ratio_max', '.2f')}"
        + (f" ({metrics['joint_vel_ratio_joint']}{at('joint_vel_ratio_t_s')})" if metrics.get("joint_vel_ratio_joint") else ""),
        f"torque ratio max    {v('torque_ratio_max', '.2f')}"
        + (f" ({metrics['torque_ratio_joint']}{at('torque_ratio_t_s')}; over the limit at "
           f"{100 * metrics['torque_over_limit_fraction']:.1f} % of the samples)" if metrics.get("torque_ratio_joint") else ""),
        f"knee margin min     {v('knee_margin_min_rad', '.1f', 180 / math.pi, ' deg')} (beyond theta_s)",
        f"self-collision min  {v('self_collision_min_m', '.1f', 1e3, ' mm')}"
        + (f" ({' / '.join(metrics['self_collision_pair'])})" if metrics.get("self_collision_pair") else ""),
        f"support slip/tilt   {v('support_slip_max_m', '.1f', 1e3, ' mm')} / {v('support_tilt_max_rad', '.2f', 180 / math.pi, ' deg')}",
        f"yaw friction ratio  {v('yaw_friction_ratio_max', '.2f')} (mu {metrics.get('mu')}, r_eq {v('friction_radius_m', '.1f', 1e3, ' mm')})",
    ]
    if metrics.get("landing_steps") is not None:
        lines += [
            f"landing err max     {v('landing_err_max_m', '.1f', 1e3, ' mm')} / {v('landing_yaw_err_max_rad', '.2f', 180 / math.pi, ' deg')}",
            f"switch timing max   {v('switch_timing_err_max_s', '.3f', 1, ' s')}",
            f"squat depth err     {v('squat_depth_err_max_m', '.1f', 1e3, ' mm')}",
        ]
    return lines
