"""Analytic-free leg inverse kinematics: root placement + sole placements -> leg joints.

Given the world placement of the floating base (the free-flyer root joint) and the desired
world placements of both sole centres (the sole frame placement times the sole offset, as
:meth:`~ocp_dance.robots.registry.Robot.sole_placement` defines them), the six joints of
each leg are solved by damped Newton (Levenberg-Marquardt) on the SE(3) log error

    e = log6(oM_des^-1 * oM_cur)            (6,) [m, rad], expressed in the sole-centre frame

with the sole-centre frame Jacobian in Pinocchio's LOCAL convention restricted to that leg's
velocity columns, ``J_e = Jlog6(oM_des^-1 oM_cur) @ J_local[:, leg_v]``. Each leg is a
separate chain hanging from the root, so both legs are solved independently. The rest of
the configuration (upper body) is left as in ``q_guess``; the root part ``q[0:7]`` is
overwritten by ``base``.

Joint limits are *checked and reported* after convergence, never clipped: a leg that must
leave its limits to reach its target is returned unclipped with ``info["within_limits"]``
False and the offending joints listed. Failure to converge (unreachable target, singular
leg) raises nothing: the best iterate (smallest error norm) is returned with
``info["converged"] = False``.

Conventions: SI units (m, rad); world z up; configurations are Pinocchio's
``[x y z qx qy qz qw, joints]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from .registry import reduced_model

SIDES = ("left", "right")

_LAMBDA0 = 1e-3      # initial LM damping [dimensionless, on J^T J]
_LAMBDA_MIN = 1e-12
_LAMBDA_MAX = 1e8
_LIMIT_EPS = 1e-9    # [rad] tolerance of the joint-limit check
_DIAG = np.diag_indices(6)


class _Chain:
    """One leg's kinematic chain as a Pinocchio model of its own: ``pin.buildReducedModel`` of the
    robot's model keeping the joints that support the sole frame (the root, any joint between it
    and the hip, the leg) and locking all others (the other leg, the upper body: they do not move
    this sole), with one frame added at the sole centre (the sole frame's placement times the
    sole offset, as :meth:`~ocp_dance.robots.registry.Robot.sole_placement`). Its placement and
    LOCAL Jacobian are the full model's sole centre's, without the work on the joints that cannot
    move it."""

    __slots__ = ("model", "fid", "q_of", "leg_q", "leg_v", "euclid")

    def __init__(self, robot, i: int):
        full = robot.model
        sole = full.frames[robot.sole_frame_ids[i]]
        support = set(full.supports[sole.parentJoint])
        lock = [j for j in range(1, full.njoints) if j not in support]
        red = reduced_model(full, lock, pin.neutral(full))
        parent = red.frames[red.getFrameId(sole.name)]
        offset = pin.SE3(np.eye(3), np.asarray(robot.sole_offsets[i], float))
        self.fid = red.addFrame(pin.Frame(f"{sole.name}/centre", parent.parentJoint, red.getFrameId(sole.name),
                                          parent.placement * offset, pin.FrameType.OP_FRAME))
        self.model = red
        q_of = []
        for j in range(1, red.njoints):
            fj = full.joints[full.getJointId(red.names[j])]
            q_of += range(fj.idx_q, fj.idx_q + fj.nq)
        leg_q, leg_v, euclid = [], [], True
        for name in robot.leg_joints[SIDES[i]]:  # in the robot's leg order, like robot.leg_q
            if not red.existJointName(name):
                raise ValueError(f"{robot.name}: leg joint {name} does not move the {SIDES[i]} sole frame")
            rj = red.joints[red.getJointId(name)]
            leg_q += range(rj.idx_q, rj.idx_q + rj.nq)
            leg_v += range(rj.idx_v, rj.idx_v + rj.nv)
            euclid &= rj.nq == rj.nv and rj.shortname()[:11] in ("JointModelR", "JointModelP") \
                and "UB" not in rj.shortname()
        self.q_of = np.asarray(q_of, int)     # chain q <- full q indices
        self.leg_q = np.asarray(leg_q, int)   # the leg's coordinates in the chain's q
        lv = np.asarray(leg_v, int)           # the leg's velocity columns in the chain's v
        contiguous = np.array_equal(lv, np.arange(lv[0], lv[0] + len(lv)))
        self.leg_v = slice(int(lv[0]), int(lv[-1]) + 1) if contiguous else lv
        # revolute / prismatic leg joints: integrating the leg's coordinates is adding to them
        euclid = bool(euclid) and contiguous and np.array_equal(self.leg_q, lv + 1)
        self.euclid = slice(int(self.leg_q[0]), int(self.leg_q[-1]) + 1) if euclid else None


_CHAINS: dict = {}


def _chains(robot) -> tuple[_Chain, _Chain]:
    """The (left, right) :class:`_Chain` of ``robot``'s model, built once per model."""
    model = robot.model
    hit = _CHAINS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    out = (_Chain(robot, 0), _Chain(robot, 1))
    _CHAINS[id(model)] = (model, out)
    return out


def chain_data(robot) -> tuple[pin.Data, pin.Data]:
    """Work data of both legs' chains for :func:`solve_legs` (``data``)."""
    return tuple(c.model.createData() for c in _chains(robot))


def _norm(x: np.ndarray) -> float:
    """``numpy.linalg.norm`` of a real vector (its very arithmetic, ``sqrt(x . x)``), without its
    checks and conversions: the leg IK calls it millions of times on a dance."""
    return math.sqrt(x.dot(x))


try:  # the gufunc numpy.linalg.solve calls, without its wrapping (the same LAPACK call)
    from numpy.linalg import _umath_linalg

    def _solve6(A: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _umath_linalg.solve1(A, b, signature="dd->d")
except (ImportError, AttributeError):  # pragma: no cover - another numpy
    _solve6 = np.linalg.solve


def _sole_error(ch: _Chain, data: pin.Data, target: pin.SE3, q: np.ndarray):
    """The sole centre's error ``log6(target^-1 oMc)`` (6,), its position and orientation residuals
    [m], [rad] (the norms of the translation of ``target^-1 oMc`` and of the error's angular part)
    and the (6, 6) error Jacobian on the leg's joints, for the chain's configuration ``q``."""
    pin.computeJointJacobians(ch.model, data, q)  # also runs the chain's forward kinematics
    dM = target.actInv(pin.updateFramePlacement(ch.model, data, ch.fid))
    Jf = pin.getFrameJacobian(ch.model, data, ch.fid, pin.LOCAL)
    e = pin.log6(dM).vector
    return e, _norm(dM.translation), _norm(e[3:]), pin.Jlog6(dM) @ Jf[:, ch.leg_v]


_LIMITS: dict = {}


def _leg_limits(robot) -> dict[str, list[tuple[str, int, float, float]]]:
    """Per side, (joint name, q index, lower, upper) of each leg joint's coordinates, read from the
    model once per model (reading them per call copies the model's whole limit vectors)."""
    model = robot.model
    hit = _LIMITS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    lo_all, hi_all = model.lowerPositionLimit, model.upperPositionLimit
    out = {}
    for side in SIDES:
        rows = []
        for jname in robot.leg_joints[side]:
            jnt = model.joints[model.getJointId(jname)]
            rows += [(jname, k, lo_all[k], hi_all[k]) for k in range(jnt.idx_q, jnt.idx_q + jnt.nq)]
        out[side] = rows
    _LIMITS[id(model)] = (model, out)
    return out


def solve_legs(
    robot,
    q_guess: np.ndarray,
    base: pin.SE3,
    feet: dict[str, pin.SE3],
    tol: float = 1e-9,
    max_iter: int = 50,
    knee_margin: float | None = None,
    data: tuple[pin.Data, pin.Data] | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Solve the 12 leg joints so that both sole centres reach their world placements.

    Args:
        robot: a :class:`~ocp_dance.robots.registry.Robot` (free-flyer model, ``sole_frame_ids``,
            ``sole_offsets`` (2, 3) [m], ``leg_q`` / ``leg_v`` (2, 6) indices [left, right]).
        q_guess: (nq,) warm start; its leg joints start the iterations, its other
            non-root joints are returned unchanged.
        base: world placement of the root (free-flyer) joint; written into ``q[0:7]``.
        feet: ``{"left": SE3, "right": SE3}`` desired world placements of the sole centres.
            A missing side is left at its ``q_guess`` joints (not solved, not reported).
        tol: convergence threshold on both the position error [m] and the orientation error
            [rad] of each sole centre.
        max_iter: maximum number of Newton iterations per leg (accepted or rejected steps).
        knee_margin: [rad] required knee flexion from the extended knee (default
            ``robot.execution.theta_s``); reported, not enforced.
        data: work data of the legs' chains, :func:`chain_data` (default: fresh ones).

    Returns:
        q: (nq,) configuration; on failure the best iterate found (not clipped).
        info: dict with
            ``converged`` (bool, both legs), ``iterations`` {side: int},
            ``pos_error`` {side: [m]} ``|p_cur - p_des|``, ``rot_error`` {side: [rad]}
            ``|log3(R_des^T R_cur)|``, ``converged_side`` {side: bool},
            ``within_limits`` (bool), ``limit_violations`` [(joint name, value, lower, upper)],
            ``knee_margin`` (2,) [rad] knee flexion from the extended knee [left, right],
            ``knee_ok`` (2,) bool, margin >= ``knee_margin`` (the straight-knee margin).
    """
    chains = _chains(robot)
    datas = chain_data(robot) if data is None else data
    q = np.array(q_guess, dtype=float, copy=True)
    q[0:7] = pin.SE3ToXYZQUAT(base)
    info: dict[str, Any] = {"iterations": {}, "pos_error": {}, "rot_error": {}, "converged_side": {}}
    for side, target in feet.items():
        i = SIDES.index(side)
        ch, cd = chains[i], datas[i]
        lq = np.asarray(robot.leg_q[i], int)
        qc = q[ch.q_of]  # the chain's configuration (a copy)
        e, pos, rot, J = _sole_error(ch, cd, target, qc)
        cost = float(e @ e)
        best = (cost, qc[ch.leg_q].copy(), pos, rot)
        lam = _LAMBDA0
        it = 0
        full = None if ch.euclid is not None else np.zeros(ch.model.nv)
        while it < max_iter and not (pos < tol and rot < tol):
            it += 1
            H = J.T @ J
            g = J.T @ e
            M = H.copy()
            M.flat[::7] += lam * (H.flat[::7] + 1e-9)  # H + lam (diag(H) + 1e-9 I)
            dv = _solve6(M, -g)
            if full is None:
                q_new = qc.copy()
                q_new[ch.euclid] += dv
            else:
                full[ch.leg_v] = dv
                q_new = pin.integrate(ch.model, qc, full)
            e_n, pos_n, rot_n, J_n = _sole_error(ch, cd, target, q_new)
            cost_n = float(e_n @ e_n)
            if cost_n < cost:
                qc, e, pos, rot, J, cost = q_new, e_n, pos_n, rot_n, J_n, cost_n
                lam = max(lam / 10.0, _LAMBDA_MIN)
                if cost < best[0]:
                    best = (cost, qc[ch.leg_q].copy(), pos, rot)
            else:
                lam = min(lam * 10.0, _LAMBDA_MAX)
                if lam >= _LAMBDA_MAX:
                    break  # stalled: no descent direction left (unreachable / singular)
        q[lq] = best[1]
        info["iterations"][side] = it
        info["pos_error"][side] = best[2]
        info["rot_error"][side] = best[3]
        info["converged_side"][side] = bool(best[2] < tol and best[3] < tol)
    info["converged"] = all(info["converged_side"].values())
    viol = []
    for side in feet:
        for jname, k, lo, hi in _leg_limits(robot)[side]:
            if not lo - _LIMIT_EPS <= q[k] <= hi + _LIMIT_EPS:
                viol.append((jname, float(q[k]), float(lo), float(hi)))
    info["within_limits"] = not viol
    info["limit_violations"] = viol
    margin = robot.execution.theta_s if knee_margin is None else float(knee_margin)
    km = robot.knee_margin(q)
    info["knee_margin"] = km
    info["knee_ok"] = km >= margin
    return q, info


def solve_legs_trajectory(
    robot,
    q0: np.ndarray,
    bases: list[pin.SE3],
    feet: list[dict[str, pin.SE3]],
    tol: float = 1e-9,
    max_iter: int = 50,
    knee_margin: float | None = None,
) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """Solve :func:`solve_legs` frame by frame, warm-starting each frame from the previous one.

    Args:
        robot: the robot.
        q0: (nq,) warm start of the first frame and the upper-body pose of every frame, or
            (N, nq) one configuration per frame (its upper body is kept for that frame; its
            legs warm-start only frame 0, later frames start from the previous solution).
        bases: N root placements (world).
        feet: N dicts ``{side: SE3}`` of sole-centre targets (world).
        tol, max_iter, knee_margin: as in :func:`solve_legs`.

    Returns:
        Q: (N, nq) configurations; infos: N info dicts (check ``info["converged"]`` per frame:
        a non-converged frame holds the best iterate and still warm-starts the next one).
    """
    if len(bases) != len(feet):
        raise ValueError(f"bases ({len(bases)}) and feet ({len(feet)}) differ in length")
    q0 = np.asarray(q0, float)
    N = len(bases)
    per_frame = q0.ndim == 2
    if per_frame and q0.shape[0] != N:
        raise ValueError(f"q0 has {q0.shape[0]} frames, expected {N}")
    legs = np.concatenate([np.asarray(robot.leg_q[i], int) for i in range(2)])
    data = chain_data(robot)
    Q = np.empty((N, robot.model.nq))
    infos = []
    prev = q0[0] if per_frame else q0
    for k in range(N):
        guess = (q0[k] if per_frame else q0).copy()
        guess[legs] = prev[legs]
        q, info = solve_legs(robot, guess, bases[k], feet[k], tol, max_iter, knee_margin, data)
        Q[k] = q
        infos.append(info)
        prev = q
    return Q, infos
