"""Which standing heights ``h_w`` a robot can hold: inside its joint limits, with the paper's
knee margin, and with the whole weight on one leg inside the legs' effort limits.

:func:`height_scan` bends the knees from straight in small steps (the stance solver of
:mod:`ocp_dance.robots.stance`, warm started from the previous step) and, at every root height
reached, records

* the **double-support stance** of the robot's standing rules (soles flat on z = 0 at
  ``+/- foot_y``, root upright, CoM above the soles) and the joints outside their URDF limits;
* the knee flexion from straight (the paper's margin ``theta_s``: a knee straighter than that
  is a fault, so the stance must keep at least it);
* the **single-support stance** on the left sole: the same stance leg geometry with the root
  moved so that the CoM is above that sole's centre (the other leg keeps its double-support
  joints), solved by ``scipy.optimize.least_squares``, and its static joint torques
  ``tau = g(q) - J_sole^T f`` with ``f`` the sole's wrench that balances gravity (the root rows
  of the statics); the largest ``|tau| / effort limit`` of the stance leg's joints.

:func:`height_ranges` reads the scan as intervals: the heights inside the joint limits (with
the knee margin), and the heights where single support stays within a fraction of the effort
limits. ``robot check`` and ``robot init`` say them; the loader names them when ``h_w`` fails.

The right leg is the left one's mirror on the robots this is for; the scan is of the left.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .stance import StanceError

#: [rad] knee-bend step of the scan
STEP_RAD = 0.02
#: [rad] how far the scan bends the knees at most
MAX_BEND_RAD = 2.4


@dataclass(frozen=True)
class HeightSample:
    """One height of the scan.

    Attributes:
        h: [m] root height of the double-support stance.
        bend: [rad] knee flexion from straight (both knees).
        q: (nq,) the double-support stance.
        outside: joints outside their URDF limits in it, with the limit: ``name<lo`` / ``name>hi``.
        effort_ratio: largest ``|tau| / effort limit`` of the left leg's joints holding the
            whole weight (None when the single-support stance was not found).
        effort_joint: the joint of that ratio, and its torque [N m] and limit [N m].
    """

    h: float
    bend: float
    q: np.ndarray
    outside: tuple[str, ...]
    effort_ratio: float | None
    effort_joint: tuple[str, float, float] | None


@dataclass
class HeightRanges:
    """The feasible standing heights of a robot (each interval ``(lo, hi)`` [m], None if empty).

    Attributes:
        extended: [m] root height on extended legs.
        knee_margin: [m] highest height whose knee flexion is at least ``theta_s``.
        limits: heights inside every joint limit with the knee margin.
        limit_joints: the joints that bound ``limits`` from below (what stops a lower stance).
        effort: heights inside ``limits`` where single support stays at or below
            ``effort_fraction`` of the effort limits.
        effort_fraction: that fraction.
        effort_joint: the joint whose effort bounds ``effort`` from below, its torque and
            limit [N m] at the lowest height of ``limits``.
        samples: the scan.
    """

    extended: float
    knee_margin: float
    limits: tuple[float, float] | None
    limit_joints: tuple[str, ...]
    effort: tuple[float, float] | None
    effort_fraction: float
    effort_joint: tuple[str, float, float] | None
    samples: list[HeightSample] = field(repr=False, default_factory=list)

    def at(self, h: float) -> HeightSample:
        """The scan's sample nearest to height ``h`` [m]."""
        return min(self.samples, key=lambda s: abs(s.h - h))


def single_support(robot, q_double: np.ndarray, side: int = 0) -> np.ndarray:
    """The single-support stance on sole ``side`` (0 left) of a double-support stance: the
    stance leg's joints and the root position (root upright, zero yaw) move so that the sole
    stays where it is, flat, and the CoM is above its centre; the other leg keeps its joints.

    Raises:
        StanceError: no such stance (residual above 1e-8).
    """
    from scipy.optimize import least_squares

    model = robot.model
    data = model.createData()
    fid = robot.sole_frame_ids[side]
    off = pin.SE3(np.eye(3), np.asarray(robot.sole_offsets[side], float))
    legq = np.asarray(robot.leg_q[side])
    q = q_double.copy()
    target = robot.sole_placement(q_double, ("left", "right")[side], data)

    def conf(x):
        qq = q.copy()
        qq[0:3] = x[0:3]
        qq[legq] = x[3:]
        return qq

    def residual(x):
        qq = conf(x)
        com = pin.centerOfMass(model, data, qq)
        sole = pin.updateFramePlacement(model, data, fid) * off
        return np.concatenate([pin.log6(target.actInv(sole)).vector, com[:2] - target.translation[:2]])

    x0 = np.concatenate([q[0:3], q[legq]])
    x0[1] += target.translation[1] - pin.centerOfMass(model, data, q)[1]
    sol = least_squares(residual, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=400)
    if np.linalg.norm(sol.fun) > 1e-8:
        raise StanceError(f"no single-support stance (residual {np.linalg.norm(sol.fun):.1e})")
    return conf(sol.x)


def static_torques(robot, q: np.ndarray, side: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques (nv - 6,) [N m] holding configuration ``q`` at rest on sole ``side`` alone,
    and that sole's wrench (6,) [N, N m] at its centre, world axes: the root rows of
    ``g(q) = J^T f`` fix ``f``, then ``tau = g_joints - J_joints^T f``."""
    model = robot.model
    data = model.createData()
    g = pin.computeGeneralizedGravity(model, data, q)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    Jp, Jw = robot.sole_point_jacobians(data, side, np.zeros((1, 3)))
    J = np.vstack([Jp, Jw])  # (6, nv) at the sole centre, world axes
    f = np.linalg.solve(J[:, :6].T, g[:6])
    return g[6:] - J[:, 6:].T @ f, f


def height_scan(robot, step: float = STEP_RAD, max_bend: float = MAX_BEND_RAD) -> list[HeightSample]:
    """The scan of the module docstring, from straight knees to the knee's limit, at most
    ``max_bend`` [rad] of flexion, or until the stance solver fails (legs folded beyond reach)."""
    solver = robot.stance_solver()
    model = robot.model
    k = robot.knee_q[0] - 7
    room = (robot.q_upper[k] if robot.knee_bend > 0 else -robot.q_lower[k]) - robot.knee_bend * robot.knee_straight[0]
    max_bend = min(max_bend, float(room) + step)  # one step past the knee's limit shows it
    names = robot.actuated_joints
    lo, hi = robot.q_lower, robot.q_upper
    eff = np.asarray(model.effortLimit[6:], float)
    leg_cols = [robot.model.joints[robot.model.getJointId(j)].idx_v - 6 for j in robot.leg_joints["left"]]
    x = None
    out = []
    for bend in np.arange(0.0, max_bend + 1e-12, step):
        try:
            x = solver.knee_stance(robot.knee_straight + robot.knee_bend * bend, x)
        except StanceError:
            break
        q = solver.configuration(x)
        a = q[7:]
        outside = tuple([f"{n}<{lo_:.3f}" for n, lo_, v in zip(names, lo, a) if v < lo_ - 1e-9]
                        + [f"{n}>{hi_:.3f}" for n, hi_, v in zip(names, hi, a) if v > hi_ + 1e-9])
        ratio, joint = None, None
        try:
            tau, _ = static_torques(robot, single_support(robot, q, 0), 0)
            r = [(abs(tau[c]) / eff[c], c) for c in leg_cols if eff[c] > 0]
            if r:
                ratio, c = max(r)
                joint = (names[c], float(abs(tau[c])), float(eff[c]))
        except StanceError:
            pass
        out.append(HeightSample(float(x[1]), float(bend), q, outside, ratio, joint))
    return out


def _interval(hs: list[float]) -> tuple[float, float] | None:
    return (min(hs), max(hs)) if hs else None


def height_ranges(robot, effort_fraction: float = 0.8, samples: list[HeightSample] | None = None) -> HeightRanges:
    """The intervals of the module docstring (``effort_fraction`` of the effort limits for the
    static single support: the rest is left to the motion's accelerations)."""
    samples = height_scan(robot) if samples is None else samples
    theta_s = robot.execution.theta_s
    margin_ok = [s for s in samples if s.bend >= theta_s - 1e-9]
    knee_h = max((s.h for s in margin_ok), default=float("nan"))
    # the contiguous run of in-limit stances starting at the knee margin
    run: list[HeightSample] = []
    for s in margin_ok:
        if s.outside:
            if run:
                break
            continue
        run.append(s)
    limits = _interval([s.h for s in run])
    limit_joints: tuple[str, ...] = ()
    if run:
        after = [s for s in margin_ok if s.h < run[-1].h and s.outside]
        if after:
            limit_joints = after[0].outside
    effort_ok = [s for s in run if s.effort_ratio is not None and s.effort_ratio <= effort_fraction]
    effort = _interval([s.h for s in effort_ok])
    bound = None
    if run:
        low = run[-1]  # the lowest in-limit stance: the one the effort limits are hardest at
        bound = low.effort_joint if low.effort_ratio is not None and low.effort_ratio > effort_fraction else None
        if effort is not None and bound is None:
            below = [s for s in run if s.h < effort[0] and s.effort_joint is not None]
            bound = below[0].effort_joint if below else None
    return HeightRanges(extended=samples[0].h if samples else float("nan"), knee_margin=knee_h, limits=limits,
                        limit_joints=limit_joints, effort=effort, effort_fraction=effort_fraction,
                        effort_joint=bound, samples=samples)


def describe_ranges(hr: HeightRanges) -> str:
    """The feasible heights in one clause: ``h_w must be in [a, b] m for the joint limits (c bounds
    it below) and >= d m for single support within 80 % of the effort limits (j: t of l N m)``."""
    if hr.limits is None:
        return "no standing height is inside the joint limits with the knee margin"
    lo, hi = hr.limits
    s = f"the joint limits and the knee margin allow h_w in [{lo:.3f}, {hi:.3f}] m"
    if hr.limit_joints:
        s += f" ({', '.join(hr.limit_joints)} below)"
    if hr.effort is None:
        s += f"; single support needs more than {hr.effort_fraction:.0%} of the effort limits at every such height"
    elif hr.effort[0] > lo + 1e-9:
        s += f"; single support within {hr.effort_fraction:.0%} of the effort limits needs h_w >= {hr.effort[0]:.3f} m"
    if hr.effort_joint is not None:
        n, t, lim = hr.effort_joint
        s += f" ({n}: {t:.1f} N m of {lim:.1f} at the lowest height)"
    return s
