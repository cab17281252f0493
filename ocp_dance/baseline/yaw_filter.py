"""Yaw-moment compensation filter (Nakaoka et al. 2007 §5.6; Tamiya, Inaba, Inoue 1999).

A robot spins on the floor when the vertical (yaw) moment it exerts on the floor exceeds the
friction moment of the sole. The paper keeps that moment bounded in single support by
modifying only the chest-waist yaw joint ("torso yaw"). This module implements it in the
per-frame QP form of Choreonoid's ``YawMomentCompensationFilter`` (see
``/work/shared/design/baseline_notes.md`` §1.3).

* :func:`yaw_moment` - yaw moment on the floor about the support sole centre, from inverse
  dynamics (the free-flyer wrench of ``pin.rnea``, i.e. the total contact wrench).
* the torsional friction limit is the robot's contact model's (``robot.contact.yaw_limit``,
  :class:`ocp_dance.contact.ContactModel`) - torsional friction
  bound of a rectangular sole with uniform pressure.
* :func:`yaw_compensation` - the filter.

Conventions: SI units; world z up, floor z = 0; configurations are Pinocchio's
``[x y z qx qy qz qw, joints]``; ``contact`` (N, 2) booleans ordered [left, right].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import math

import numpy as np
import pinocchio as pin

from ..zmp import finite_difference_derivatives
from ..contact import contact_wrench

SIDES = ("left", "right")

#: qpsolvers' name of each accepted ``qp_solver`` (proxsuite's QP solver is "proxqp").
_QP_NAMES = {"proxsuite": "proxqp"}


# --------------------------------------------------------------------------------------------
# Yaw moment and friction bound
# --------------------------------------------------------------------------------------------


def _support_points(robot, Q: np.ndarray, contact: np.ndarray, data: pin.Data) -> np.ndarray:
    """(N, 3) [m] world reference point of each frame: the support sole centre in single
    support, else the midpoint of the two sole centres."""
    P = np.empty((Q.shape[0], 3))
    for k, q in enumerate(Q):
        c = contact[k]
        if c[0] != c[1]:
            P[k] = robot.sole_placement(q, SIDES[0 if c[0] else 1], data).translation
        else:
            P[k] = 0.5 * (robot.sole_placement(q, "left", data).translation
                          + robot.sole_placement(q, "right", data).translation)
    return P


def _moment_and_force(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                      p: np.ndarray) -> tuple[float, float]:
    """(Mz [N m], fz [N]) of one state about the world point p (3,); see :func:`yaw_moment`."""
    f, n_o = contact_wrench(model, data, q, v, a)  # floor -> robot, world axes, about O
    n_p_z = n_o[2] - (p[0] * f[1] - p[1] * f[0])  # (n_O - p x f)_z: about the vertical through p
    return -float(n_p_z), float(f[2])


def _check(robot, Q, contact) -> tuple[np.ndarray, np.ndarray]:
    Q = np.asarray(Q, float)
    contact = np.asarray(contact, bool)
    if Q.ndim != 2 or Q.shape[1] != robot.model.nq:
        raise ValueError(f"Q must be (N, {robot.model.nq}), got {Q.shape}")
    if contact.shape != (Q.shape[0], 2):
        raise ValueError(f"contact must be ({Q.shape[0]}, 2), got {contact.shape}")
    return Q, contact


def yaw_moment(robot, Q: np.ndarray, dt: float, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw moment the robot exerts on the floor, and the normal force, per frame.

    ``(v, a)`` come from :func:`ocp_dance.zmp.finite_difference_derivatives` (central
    differences on the manifold, one-sided at the ends). ``pin.rnea(q, v, a)`` with gravity
    gives in ``tau[:6]`` the wrench that must act on the unactuated root, i.e. the total
    contact wrench exerted by the floor on the robot, ``(f, n_O)`` once mapped to world axes
    about the world origin. Its moment about the vertical through the reference point ``p``
    is ``(n_O - p x f)_z``.

    Sign convention: ``Mz`` is the moment exerted by the robot **on the floor** (the opposite
    of the floor reaction), positive counter-clockwise seen from above (right-hand about world
    +z). A robot whose upper body accelerates counter-clockwise pushes the floor clockwise:
    ``Mz < 0``. ``fz`` is the vertical contact force (floor on robot, = the robot's push on
    the floor), positive when the robot presses on the floor.

    Reference point ``p``: the support sole centre (``robot.sole_placement``) in single
    support (exactly one of ``contact[k]`` true); otherwise (double support or flight) the
    midpoint of the two sole centres (given for information: the filter does not act there).

    Args:
        robot: :class:`ocp_dance.robots.Robot`.
        Q: (N, nq) configurations sampled every ``dt`` (N >= 3).
        dt: [s] sample period.
        contact: (N, 2) bool, [left, right] sole in contact.

    Returns:
        Mz (N,) [N m], fz (N,) [N].
    """
    Q, contact = _check(robot, Q, contact)
    model = robot.model
    data = model.createData()
    V, A = finite_difference_derivatives(model, Q, dt)
    P = _support_points(robot, Q, contact, data)
    Mz = np.empty(Q.shape[0])
    fz = np.empty(Q.shape[0])
    for k in range(Q.shape[0]):
        Mz[k], fz[k] = _moment_and_force(model, data, Q[k], V[k], A[k], P[k])
    return Mz, fz


# --------------------------------------------------------------------------------------------
# Compensation
# --------------------------------------------------------------------------------------------


@dataclass
class YawReport:
    """Outcome of :func:`yaw_compensation` (moments recomputed from scratch on the output).

    Attributes:
        frames_over_before / frames_over_after: single-support frames with
            ``|Mz| > margin * limit * (1 + 1e-9)`` in the input / output.
        max_ratio_before / max_ratio_after: max over single-support frames of ``|Mz| / limit``
            (``inf`` where the limit is 0 and ``Mz != 0``; 0 when there is no such frame).
        max_deviation: [rad] max |torso-yaw output - input|.
        final_deviation: [rad] |torso-yaw output - input| at the last frame.
        qp_failures: frame indices whose QP was infeasible or failed; those frames took the
            bounded step that minimises the predicted |Mz| (see :func:`yaw_compensation`).
        compensated_frames: frame indices where the moment constraint was active (QP solved).
        ratio_before / ratio_after: (N,) ``|Mz| / limit`` (NaN outside single support).
    """

    frames_over_before: int
    frames_over_after: int
    max_ratio_before: float
    max_ratio_after: float
    max_deviation: float
    final_deviation: float
    qp_failures: list[int] = field(default_factory=list)
    compensated_frames: list[int] = field(default_factory=list)
    ratio_before: np.ndarray | None = None
    ratio_after: np.ndarray | None = None


def _ratios(robot, Q, dt, contact, mu) -> np.ndarray:
    Mz, fz = yaw_moment(robot, Q, dt, contact)
    lim = robot.contact.with_mu(mu).yaw_limit(fz)
    single = contact[:, 0] != contact[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(lim > 0, np.abs(Mz) / np.where(lim > 0, lim, 1.0), np.where(Mz == 0, 0.0, np.inf))
    return np.where(single, r, np.nan)


def _solve_scalar_qp(p: float, c: float, G: np.ndarray, h: np.ndarray, lb: float, ub: float,
                     solver: str) -> float | None:
    """argmin 0.5 p u^2 + c u s.t. G u <= h, lb <= u <= ub with qpsolvers; None on failure."""
    from qpsolvers import Problem, solve_problem

    prob = Problem(np.array([[p]]), np.array([c]), G.reshape(-1, 1), h, lb=np.array([lb]), ub=np.array([ub]))
    try:
        opts = {"eps_abs": 1e-10, "eps_rel": 0.0} if solver == "proxqp" else {}
        sol = solve_problem(prob, solver=solver, **opts)
    except Exception:  # noqa: BLE001 - a solver error is reported as a failed frame
        return None
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return None
    # one variable: the feasible set is an interval; project the solver's answer onto it
    # (removes the solver's residual) and reject answers of infeasible problems
    flo, fhi = lb, ub
    for g, hh in zip(G, h):
        if g > 0:
            fhi = min(fhi, hh / g)
        elif g < 0:
            flo = max(flo, hh / g)
        elif hh < 0:
            return None
    if flo > fhi:
        return None
    u = float(sol.x[0])
    if not flo - 1e-6 * max(1.0, abs(flo)) <= u <= fhi + 1e-6 * max(1.0, abs(fhi)):
        return None
    return float(np.clip(u, flo, fhi))


def yaw_compensation(robot, Q: np.ndarray, dt: float, contact: np.ndarray, mu: float | None = None,
                     margin: float = 0.8, weight_smooth: float = 0.1, recovery_p: float = 100.0,
                     recovery_d: float = 20.0, qp_solver: str = "proxsuite",
                     sqp_iterations: int = 3, accel_max: float = 30.0) -> tuple[np.ndarray, YawReport]:
    """Tamiya-style yaw-moment compensation with the torso-yaw joint only (paper §5.6).

    Only ``Q[:, robot.torso_yaw_q]`` is changed: ``theta_out = theta_in + delta``. The
    deviation ``delta`` (rad) is generated frame by frame by a deviation acceleration ``u_k``
    [rad/s^2] with the central-difference recursion

        delta_0 = delta_1 = 0,   delta_{k+1} = 2 delta_k - delta_{k-1} + u_k dt^2   (k = 1..N-2)

    so that the finite-difference derivatives used by :func:`yaw_moment` on the output are
    exactly ``a_k = a_in,k + u_k`` and ``v_k = v_in,k + (delta_{k+1} - delta_{k-1}) / (2 dt)``
    at interior frames (the end frames use one-sided differences and are not controlled).

    Per frame k (in order), with ``delta_k, delta_{k-1}`` known, the yaw moment and normal
    force of frame k are exactly quadratic in ``u`` (rnea is affine in ``a``, quadratic in
    ``v``, both affine in ``u``); their coefficients come from three ``pin.rnea`` evaluations
    (u = 0, +-s). The linear coefficient ``dMz/du`` is the yaw moment produced by a unit
    torso-yaw acceleration (the torso-yaw column of the joint-space inertia seen through the
    contact wrench, plus the small ``dt/2`` velocity coupling). The QP (one variable) is

        min_u  (u - u_rec)^2 + weight_smooth (u - u_{k-1})^2          [(rad/s^2)^2]
        s.t.   |Mz_k(u)| <= margin * mu * r_yaw * fz_k(u)              (single support only)
               theta_lo <= theta_in,{k+1} + delta_{k+1}(u) <= theta_hi
               |theta_out,{k+1} - theta_out,k| / dt <= v_max

    with the recovery ``u_rec = -recovery_p delta_k - recovery_d ddelta_k`` (``ddelta_k`` the
    backward-difference deviation velocity): ``u - u_rec`` is the compensating acceleration
    change, and the recovery pulls the torso back onto the input trajectory once the
    constraint is inactive. The moment constraint is linearised and the QP re-solved
    ``sqp_iterations`` times around the previous solution (scalar QP, ``qpsolvers.solve_problem``
    with ``qp_solver``). Bounding every backward difference by ``v_max`` bounds every central
    one. The bounds are always feasible (a one-step stop is allowed: no acceleration limit);
    if the input itself leaves ``[q_lower, q_upper]`` or exceeds ``v_max``, the limits are
    widened to include the input (Choreonoid's "input motion" mode).

    If the unconstrained minimiser (clipped to the bounds) already satisfies the moment
    constraint, or the frame is not single support, it is taken without a QP: frames within
    the limit with no recovery active (``delta = ddelta = u_{k-1} = 0``) stay bit-identical.
    A frame whose QP is infeasible (or fails) takes the bounded ``u`` that minimises the
    predicted ``|Mz|`` (the root of the linearised moment clipped to the bounds) and is listed
    in ``report.qp_failures``.

    Args:
        robot: :class:`ocp_dance.robots.Robot` (uses ``torso_yaw_q/v``, limits, ``sole_size``).
        Q: (N, nq) input configurations every ``dt`` [s] (N >= 4).
        dt: [s] sample period.
        contact: (N, 2) bool [left, right].
        mu: friction coefficient (-); default the robot's contact model's (``robot.contact``).
        margin: fraction of the friction limit allowed (-).
        weight_smooth: weight of the acceleration-change smoothing term (-).
        recovery_p: [1/s^2] recovery stiffness; recovery_d: [1/s] recovery damping.
        qp_solver: qpsolvers solver name ("proxsuite" means qpsolvers' "proxqp").
        sqp_iterations: re-linearisations of the moment constraint per frame.
        accel_max: [rad/s^2] bound on the deviation acceleration u. The torso also keeps a
            braking distance to its position limits (it can stop with accel_max / 2), so it
            never has to stop in one frame at a limit (a one-frame stop made ZMP spikes).

    Returns:
        Q_out (N, nq), report (:class:`YawReport`).
    """
    Q, contact = _check(robot, Q, contact)
    mu = robot.contact.mu if mu is None else float(mu)
    N = Q.shape[0]
    if N < 4:
        raise ValueError(f"need at least 4 samples, got {N}")
    solver = _QP_NAMES.get(qp_solver, qp_solver)
    model = robot.model
    data = model.createData()
    iq, iv = robot.torso_yaw_q, robot.torso_yaw_v
    single = contact[:, 0] != contact[:, 1]

    V, A = finite_difference_derivatives(model, Q, dt)
    P = _support_points(robot, Q, contact, data)
    theta = Q[:, iq].copy()
    lo = min(float(robot.q_lower[iq - 7]), float(theta.min()))
    hi = max(float(robot.q_upper[iq - 7]), float(theta.max()))
    vmax = max(float(robot.v_max[iv - 6]), float(np.max(np.abs(np.diff(theta)))) / dt)
    coef = mu * robot.contact.r_yaw * margin

    ratio_before = _ratios(robot, Q, dt, contact, mu)

    delta = np.zeros(N)
    u_prev = 0.0
    failures: list[int] = []
    compensated: list[int] = []
    s = 1.0  # [rad/s^2] probe step; the model is exactly quadratic, s only affects round-off
    for k in range(1, N - 1):
        d_k, d_km = delta[k], delta[k - 1]
        ddelta = (d_k - d_km) / dt
        u_rec = -recovery_p * d_k - recovery_d * ddelta
        # bounds on u from theta_{k+1} = theta_in,{k+1} + 2 d_k - d_km + u dt^2
        base_next = theta[k + 1] + 2 * d_k - d_km
        th_k = theta[k] + d_k
        a_b = 0.5 * accel_max
        v_up = min(vmax, math.sqrt(2 * a_b * max(hi - th_k, 0.0)))
        v_dn = min(vmax, math.sqrt(2 * a_b * max(th_k - lo, 0.0)))
        nlo = max(lo, th_k - v_dn * dt)
        nhi = min(hi, th_k + v_up * dt)
        if nlo > nhi:  # only by round-off: theta_k is within [lo, hi]
            nlo = nhi = float(np.clip(th_k, lo, hi))
        ulo, uhi = (nlo - base_next) / dt**2, (nhi - base_next) / dt**2
        # acceleration bound, unless the position/velocity bounds need more
        ulo, uhi = max(ulo, -accel_max), min(uhi, accel_max)
        if ulo > uhi:
            ulo, uhi = (nlo - base_next) / dt**2, (nhi - base_next) / dt**2
            mid = float(np.clip(0.0, ulo, uhi))
            ulo = uhi = mid
        w = weight_smooth
        u_free = (u_rec + w * u_prev) / (1 + w)
        if d_k == 0.0 and d_km == 0.0 and u_prev == 0.0:
            u_free = 0.0
        u = float(np.clip(u_free, ulo, uhi))
        if single[k]:
            q = Q[k].copy()
            q[iq] = th_k
            v0 = V[k].copy()
            v0[iv] += (d_k - d_km) / dt  # (delta_{k+1} - delta_{k-1}) / (2 dt) at u = 0
            a0 = A[k].copy()

            def mf(uu: float) -> tuple[float, float]:
                v = v0.copy()
                v[iv] += uu * dt / 2
                a = a0.copy()
                a[iv] += uu
                return _moment_and_force(model, data, q, v, a, P[k])

            m0, f0 = mf(0.0)
            mp, fp = mf(s)
            mm, fm = mf(-s)
            m1, f1 = (mp - mm) / (2 * s), (fp - fm) / (2 * s)
            m2, f2 = (mp + mm - 2 * m0) / (2 * s * s), (fp + fm - 2 * f0) / (2 * s * s)

            def model_mf(uu: float) -> tuple[float, float]:
                return m0 + m1 * uu + m2 * uu * uu, f0 + f1 * uu + f2 * uu * uu

            def ok(uu: float) -> bool:
                mz, fz = model_mf(uu)
                return abs(mz) <= coef * max(fz, 0.0) * (1 + 1e-6) + 1e-9

            if not ok(u):
                compensated.append(k)
                u_lin = u
                solved = None
                for _ in range(max(1, sqp_iterations)):
                    mz, fz = model_mf(u_lin)
                    dm, df = m1 + 2 * m2 * u_lin, f1 + 2 * f2 * u_lin
                    # |mz + dm du| <= coef (fz + df du), du = u - u_lin
                    G = np.array([dm - coef * df, -dm - coef * df])
                    h = np.array([coef * fz - mz, coef * fz + mz]) + G * u_lin
                    solved = _solve_scalar_qp(2 * (1 + w), -2 * (u_rec + w * u_prev), G, h, ulo, uhi, solver)
                    if solved is None:
                        break
                    u_lin = solved
                if solved is not None and ok(solved):
                    u = solved
                else:
                    # QP infeasible / failed (or its linearised optimum violates the exact
                    # quadratic model): best bounded step, minimising the predicted |Mz|
                    u = _best_step(m0, m1, m2, ulo, uhi)
                    if solved is None or not ok(u):
                        failures.append(k)
        delta[k + 1] = 2 * d_k - d_km + u * dt**2
        u_prev = u

    Q_out = Q.copy()
    Q_out[:, iq] = theta + delta
    ratio_after = _ratios(robot, Q_out, dt, contact, mu)

    def over(r):  # tolerance 1e-9 (relative): frames held exactly on the bound are not over
        return int(np.sum(r[single] > margin * (1 + 1e-9)))

    def rmax(r):
        return float(np.max(r[single])) if np.any(single) else 0.0

    report = YawReport(
        frames_over_before=over(ratio_before), frames_over_after=over(ratio_after),
        max_ratio_before=rmax(ratio_before), max_ratio_after=rmax(ratio_after),
        max_deviation=float(np.max(np.abs(delta))), final_deviation=float(abs(delta[-1])),
        qp_failures=failures, compensated_frames=compensated,
        ratio_before=ratio_before, ratio_after=ratio_after)
    return Q_out, report


def _best_step(m0: float, m1: float, m2: float, ulo: float, uhi: float) -> float:
    """u in [ulo, uhi] minimising |m0 + m1 u + m2 u^2| (candidates: ends, roots, vertex)."""
    cands = [ulo, uhi]
    if abs(m2) > 1e-15:
        disc = m1 * m1 - 4 * m2 * m0
        if disc >= 0:
            r = np.sqrt(disc)
            cands += [(-m1 + r) / (2 * m2), (-m1 - r) / (2 * m2)]
        cands.append(-m1 / (2 * m2))
    elif abs(m1) > 0:
        cands.append(-m0 / m1)
    cands = [float(np.clip(c, ulo, uhi)) for c in cands]
    return min(cands, key=lambda c: abs(m0 + m1 * c + m2 * c * c))


__all__ = ["YawReport", "yaw_compensation", "yaw_moment"]
