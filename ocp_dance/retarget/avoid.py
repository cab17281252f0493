"""Arm self-collision avoidance of a retargeted upper-body trajectory.

A retargeted dancer's arm can pass through the robot's torso, pelvis or legs (the robot's
body is wider than the dancer's). :func:`avoid_arm_collisions` finds the frames where an arm
comes closer than ``margin`` to the rest of the robot and abducts that arm (moves it outward,
about the chest's forward axis) with smooth, local bumps on its shoulder-roll joint.

>>> from ocp_dance.robots import load_robot
>>> robot = load_robot("talos")
>>> upper_q2, report = avoid_arm_collisions(robot, t, upper_q)   # doctest: +SKIP
>>> report.sides["left"].frames_before, report.sides["left"].frames_after  # doctest: +SKIP

Method (per side, all sides handled in the same pass):

1. The legs stay in the standing posture: ``q = robot.standing_q()`` with
   ``q[robot.upper_body_q] = upper_q[k]`` for each checked frame ``k`` (every ``stride``-th
   frame and the last one).
2. The *arm* of a side is every collision geometry whose parent joint is in the subtree of
   that side's shoulder-roll joint (the joint driven by ``{side}_shoulder_roll`` in
   ``robot.upper_body_map``). A frame collides for that side when a pair of
   :class:`~ocp_dance.robots.collision.SelfCollision` with exactly one geometry on the arm
   (torso, pelvis, head, legs, the other arm, the arm's own shoulder link) has a distance
   below ``margin`` (``leg_margin`` when the other geometry is on a leg).
3. For every run of colliding checked frames ``[t_a, t_b]``, a bump of ``step`` [rad] times a
   Tukey window (1 on ``[t_a, t_b]``, raised-cosine tapers over ``pad`` = 0.25 s on either
   side, 0 beyond) is added to the shoulder-roll joint, in the abduction direction
   ``drive.sign * (+1 left, -1 right)``; the joint is clipped to its position limits. The
   changed frames are re-checked and this repeats until no checked frame collides or
   ``max_iter`` iterations. Bumps of successive iterations stack: the longest runs (the
   first ones) get the widest base, the deepest frames the most abduction.
4. If the modified joint then exceeds ``vmax_fraction * v_max``, it is passed to
   :func:`~ocp_dance.retarget.limits.limit_velocity` (with its position limits; capped at 95 %
   of that speed, the change it makes smoothed by a Gaussian of 20 ms so that no velocity kink
   is left) and every checked frame is re-checked once; the report's "after" figures are that
   final check.

Frames more than ``pad`` away from every colliding run are returned bit for bit (unless the
velocity cap of step 4 had to act, which is reported). Only the shoulder-roll joints change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..robots.collision import SelfCollision
from ..robots.registry import SIDES, Robot
from .limits import _runs, limit_velocity

#: Abduction direction of the anatomical shoulder roll that moves a hanging arm outward.
ABDUCTION = {"left": 1.0, "right": -1.0}


@dataclass
class SideReport:
    """Collision avoidance figures of one arm.

    Attributes:
        joint: the shoulder-roll joint name ("" when the robot has none for that side).
        frames_before: indices of the checked frames colliding in the input.
        frames_after: indices of the checked frames still colliding in the output.
        max_abduction: [rad] largest abduction added to the shoulder-roll joint (>= 0).
        min_distance_before, min_distance_after: [m] smallest arm-to-rest distance over the
            checked frames (inf when the arm has no active pair).
        iterations: bump iterations that changed this arm.
        velocity_limited: the speed cap (limit_velocity) changed this joint.
    """

    joint: str = ""
    frames_before: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    frames_after: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    max_abduction: float = 0.0
    min_distance_before: float = float("inf")
    min_distance_after: float = float("inf")
    iterations: int = 0
    velocity_limited: bool = False

    def describe(self, side: str) -> str:
        return (f"{side:<5} {self.joint}: colliding frames {len(self.frames_before)} -> {len(self.frames_after)}, "
                f"min distance {self.min_distance_before * 1e3:.1f} -> {self.min_distance_after * 1e3:.1f} mm, "
                f"max abduction {self.max_abduction:.3f} rad, {self.iterations} iterations"
                + (", velocity-limited" if self.velocity_limited else ""))


@dataclass
class AvoidReport:
    """Report of :func:`avoid_arm_collisions`.

    Attributes:
        sides: {"left": SideReport, "right": SideReport}.
        margin: [m] the clearance asked for.
        checked: indices of the checked frames.
        iterations: bump iterations run (over both sides).
    """

    sides: dict[str, SideReport]
    margin: float
    checked: np.ndarray
    iterations: int

    @property
    def ok(self) -> bool:
        """No checked frame collides in the output."""
        return all(len(s.frames_after) == 0 for s in self.sides.values())

    def describe(self) -> str:
        head = f"arm collision avoidance (margin {self.margin * 1e3:.1f} mm, {len(self.checked)} checked frames)"
        return "\n".join([head] + ["  " + r.describe(s) for s, r in self.sides.items()])


def _tukey(t: np.ndarray, ta: float, tb: float, pad: float) -> np.ndarray:
    """1 on [ta, tb], raised-cosine tapers over ``pad`` on each side, 0 beyond."""
    w = np.zeros(len(t))
    w[(t >= ta) & (t <= tb)] = 1.0
    if pad > 0:
        lo = (t < ta) & (t > ta - pad)
        w[lo] = 0.5 * (1 + np.cos(np.pi * (ta - t[lo]) / pad))
        hi = (t > tb) & (t < tb + pad)
        w[hi] = 0.5 * (1 + np.cos(np.pi * (t[hi] - tb) / pad))
    return w


#: [s] standard deviation of the Gaussian that smooths what the speed cap changed.
CAP_SMOOTH_S = 0.02


def _smooth_cap(col: np.ndarray, dt: float, vmax: float, lo: float, hi: float) -> np.ndarray:
    """``limit_velocity`` of a column, with the change it makes smoothed (Gaussian of
    :data:`CAP_SMOOTH_S`) so that the arm stays smooth: the limiter scales half-oscillations by
    factors that meet with a velocity kink, which the 5 ms differences of the evaluator read as
    an acceleration spike of the whole body (on mct_dance a yaw-friction ratio of 1.06 at one
    sample). Capped a little below ``vmax`` first, and once more without smoothing in the rare
    case the smoothed change still exceeds it."""
    from scipy.ndimage import gaussian_filter1d

    capped = limit_velocity(col, dt, 0.95 * vmax, lo, hi)
    new = np.clip(col + gaussian_filter1d(capped - col, CAP_SMOOTH_S / dt, mode="nearest"), lo, hi)
    if np.any(np.abs(np.diff(new)) > vmax * dt * (1 + 1e-12)):
        new = limit_velocity(new, dt, vmax, lo, hi)
    return new


def _shoulder_roll(robot: Robot, side: str) -> str | None:
    for j, d in robot.upper_body_map.items():
        if d.angle == f"{side}_shoulder_roll":
            return j
    return None


def avoid_arm_collisions(robot: Robot, t: np.ndarray, upper_q: np.ndarray, margin: float = 0.01,
                         leg_margin: float | None = None, stride: int = 2, max_iter: int = 12, step: float = 0.05, pad: float = 0.25,
                         vmax_fraction: float = 0.9,
                         checker: SelfCollision | None = None,
                         body_q: np.ndarray | None = None) -> tuple[np.ndarray, AvoidReport]:
    """Abduct the arms where they come closer than ``margin`` to the rest of the robot.

    Args:
        robot: a registry robot.
        t: (N,) [s] uniformly sampled times.
        upper_q: (N, J) upper-body joint values [rad] in ``robot.upper_body_joints`` order.
        margin: [m] clearance required between an arm and the rest of the robot.
        leg_margin: [m] clearance required between an arm and a leg (default ``margin``): more
            room where the legs of the generated motion may leave the nominal ``body_q``.
        stride: check every ``stride``-th frame (and the last one).
        max_iter: bump iterations at most.
        step: [rad] abduction added per iteration to a colliding run.
        pad: [s] taper of each bump beyond its run.
        vmax_fraction: the speed cap is ``vmax_fraction * v_max`` of the joint.
        checker: a :class:`SelfCollision` of ``robot`` to reuse (built when None).
        body_q: (N, nq) configurations whose base and legs are used per frame (a generated
            motion); None = the standing posture.
    Returns:
        ``(upper_q_out, report)``: (N, J) new array (only the shoulder-roll columns change)
        and an :class:`AvoidReport`.
    Raises:
        ValueError: shapes do not match, ``t`` is not increasing, or ``stride < 1``.
    """
    t = np.asarray(t, float)
    uq = np.array(upper_q, float)
    n, nj = len(t), len(robot.upper_body_joints)
    if t.ndim != 1 or uq.shape != (n, nj):
        raise ValueError(f"t must be (N,) and upper_q (N, {nj}); got {t.shape} and {uq.shape}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if n > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    sc = checker if checker is not None else SelfCollision(robot)
    model, geom = robot.model, sc.geom
    checked = np.unique(np.r_[np.arange(0, n, stride), n - 1]) if n else np.zeros(0, int)

    # --- per side: shoulder-roll column, direction, limits, pair mask
    sides: dict[str, dict] = {}
    for side in SIDES:
        j = _shoulder_roll(robot, side)
        if j is None:
            continue
        jid = model.getJointId(j)
        sub = {k for k in range(model.njoints) if jid in model.supports[k]}
        on = np.array([[geom.geometryObjects[cp.first].parentJoint in sub,
                        geom.geometryObjects[cp.second].parentJoint in sub] for cp in geom.collisionPairs],
                      bool).reshape(-1, 2)
        mask = on[:, 0] != on[:, 1]
        # per pair, the clearance asked for: leg_margin where the other geometry is on a leg
        legs = {k for s_ in SIDES for k in range(model.njoints)
                if model.getJointId(robot.leg_joints[s_][0]) in model.supports[k]}
        other = np.array([geom.geometryObjects[cp.second if a else cp.first].parentJoint
                          for cp, (a, _) in zip(geom.collisionPairs, on)])
        need = np.where(np.isin(other, list(legs)), margin if leg_margin is None else leg_margin, margin)
        iq = model.joints[jid].idx_q
        sides[side] = dict(joint=j, col=robot.upper_body_joints.index(j), pairs=np.flatnonzero(mask), need=need[mask],
                           dir=robot.upper_body_map[j].sign * ABDUCTION[side],
                           lo=float(robot.q_lower[iq - 7]), hi=float(robot.q_upper[iq - 7]),
                           vmax=vmax_fraction * float(robot.v_max[model.joints[jid].idx_v - 6]))

    q0 = robot.standing_q()
    dmin = {s: np.full(n, np.inf) for s in sides}  # per frame (checked ones) arm-to-rest minimum
    slack = {s: np.full(n, np.inf) for s in sides}  # per frame min of distance - clearance asked

    def check(frames: np.ndarray) -> None:
        q = q0.copy()
        for k in frames:
            if body_q is not None:
                q = np.array(body_q[k], float)
            q[robot.upper_body_q] = uq[k]
            near = sc.at(q)
            for s, info in sides.items():
                if len(info["pairs"]):
                    dmin[s][k], slack[s][k] = near.min(info["pairs"])[0], near.min(info["pairs"], info["need"])[0]

    def colliding(s: str) -> np.ndarray:
        return checked[slack[s][checked] < 0]

    check(checked)
    reports = {s: SideReport(joint=info["joint"], frames_before=colliding(s),
                             min_distance_before=float(dmin[s][checked].min()) if len(checked) else np.inf)
               for s, info in sides.items()}
    u_in = uq.copy()

    iters = 0
    for _ in range(max_iter):
        active = {s: colliding(s) for s in sides}
        if not any(len(f) for f in active.values()):
            break
        iters += 1
        changed = np.zeros(n, bool)
        for s, frames in active.items():
            if not len(frames):
                continue
            info = sides[s]
            reports[s].iterations += 1
            mask = np.zeros(len(checked), bool)
            mask[np.searchsorted(checked, frames)] = True
            bump = np.zeros(n)
            for a, b in _runs(mask):
                # smooth union (C1 like each window; a max of two windows that overlap would
                # leave a velocity kink where they cross: on the CMU Charleston, 0.24 rad/s in
                # one sample, read by the evaluator as a 7 cm ZMP spike)
                bump = 1.0 - (1.0 - bump) * (1.0 - _tukey(t, t[checked[a]], t[checked[b - 1]], pad))
            col = uq[:, info["col"]]
            new = np.where(bump > 0, np.clip(col + info["dir"] * step * bump, info["lo"], info["hi"]), col)
            changed |= new != col
            uq[:, info["col"]] = new
        todo = checked[changed[checked]]
        if not len(todo):  # every colliding frame is at its joint limit: nothing more to do
            break
        check(todo)

    # --- speed cap, then one final check
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    recheck = np.zeros(n, bool)
    for s, info in sides.items():
        c = info["col"]
        col = uq[:, c]
        if n > 1 and np.any(col != u_in[:, c]) and np.any(np.abs(np.diff(col)) > info["vmax"] * dt * (1 + 1e-12)):
            new = _smooth_cap(col, dt, info["vmax"], info["lo"], info["hi"])
            recheck |= new != col
            uq[:, c] = new
            reports[s].velocity_limited = True
    if recheck.any():
        check(checked[recheck[checked]])

    for s, info in sides.items():
        c = info["col"]
        r = reports[s]
        r.frames_after = colliding(s)
        r.min_distance_after = float(dmin[s][checked].min()) if len(checked) else np.inf
        r.max_abduction = float(max(0.0, np.max(info["dir"] * (uq[:, c] - u_in[:, c]), initial=0.0)))
    return uq, AvoidReport(sides=reports, margin=float(margin), checked=checked, iterations=iters)


__all__ = ["ABDUCTION", "AvoidReport", "SideReport", "avoid_arm_collisions"]
