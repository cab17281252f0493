"""The OCP's cost terms and constraint groups, each a small object on a stage context.

* A **stage context** holds the symbolic quantities of one knot (:func:`knot_context`: the
  configuration, the momentum rate, the soles' placements, velocities and stabilised
  accelerations, the corner forces, the joint torques...) or of one interval
  (:func:`interval_context`: the C2 interpolant's end state and its midpoint's ZMP), built
  once from the :class:`~ocp_dance.ocp.layout.Layout`'s named blocks.
* A :class:`Residual` is a named function of a context; the transcription stacks every
  residual the groups use into its per-knot / per-interval functions (:data:`KNOT_RESIDUALS`,
  :data:`INTERVAL_RESIDUALS` in this order, then any other a group brings, with the ones
  whose curvature the Lagrangian's Hessian leaves out last).
* A :class:`Group` is a constraint group: name, meaning with units, its source (residuals,
  the knot's decision values ``"x"`` for rows linear in them, or ``"collision"``) and a
  ``where`` function that says, on a :class:`Schedule`, at which knots / intervals which
  rows of its source apply and their bounds (appending to :class:`Rows`).
* A :class:`BoundGroup` is a group of simple bounds on x; a :class:`CostTerm` a weighted
  least-squares term (its weight from :class:`~ocp_dance.ocp.problem.Weights`, applied where
  its mask says).

Adding a constraint group is one :class:`Group` (with its :class:`Residual` if it needs a new
quantity) in :data:`CONSTRAINTS` (or passed to :func:`~ocp_dance.ocp.transcription.transcribe`
as ``groups``): the functions, g, its bounds, the exact Jacobian and Hessian, the group's name
in ``Nlp.g_groups`` and the solver's per-group re-check follow from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Callable

import casadi as ca
import numpy as np

from ..tasks.model import FEET
from .layout import FEET_RAYS
from .problem import EMPHASIS, DanceProblem
from .twin import quat_to_rot

__all__ = ["BAUMGARTE_W", "BOUNDS", "BoundGroup", "CONSTRAINTS", "COSTS", "COST_TERMS", "CostTerm", "GRAVITY",
           "GROUPS", "Group", "INTERVAL_RESIDUALS", "KNOT_RESIDUALS", "Residual", "Rows", "Schedule",
           "c2_displacement", "knee_flexion_min", "landing_side", "load_ramp_bounds", "plan_mu", "pyramid_rays"]

GRAVITY = 9.81
#: [rad/s] natural frequency of the contact drift stabilisation of ``support_acceleration``.
BAUMGARTE_W = 10.0


# ============================================================================ geometry helpers
def _vee(M):
    return ca.vertcat(M[2, 1], M[0, 2], M[1, 0])


def _rot_err(R_ref, R):
    """(3,) [rad] small-angle orientation error ``vee(R_ref^T R - R^T R_ref) / 2``."""
    E = ca.mtimes(R_ref.T, R)
    return 0.5 * _vee(E - E.T)


def _rz(yaw):
    c, s = ca.cos(yaw), ca.sin(yaw)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def _config_error(qa, qb):
    """(nv,) error between two configurations (free-flyer first, then 1-dof joints): base
    position difference (world), vec part of conj(quat_a) (x) quat_b, joint differences (zero
    iff qa == qb)."""
    pa, pb = qa[0:3], qb[0:3]
    xa, xb = qa[3:7], qb[3:7]
    # conj(a) (x) b, vector part: aw*bv - bw*av - av x bv
    av, aw, bv, bw = xa[0:3], xa[3], xb[0:3], xb[3]
    vec = aw * bv - bw * av - ca.cross(av, bv)
    return ca.vertcat(pb - pa, vec, qb[7:] - qa[7:])


def knee_flexion_min(robot, M, extra: float = 0.0) -> np.ndarray:
    """(2,) [rad] the smallest knee flexion the OCP allows, per [left, right] knee:
    ``max(theta_s, (margins.knee_bend + extra) * standing flexion) + margins.joint``."""
    q0 = robot.standing_q()
    flex = robot.knee_bend * (q0[robot.knee_q] - robot.knee_straight)
    return np.maximum(robot.execution.theta_s, min(M.knee_bend + extra, 0.9) * flex) + M.joint


def plan_mu(robot, margins) -> float:
    """[-] the friction coefficient the plan's corner forces use: ``margins.friction`` times the
    contact model's ``mu`` (the one source for the transcription and the re-check)."""
    return float(margins.friction) * float(robot.contact.mu)


def pyramid_rays(mu: float) -> np.ndarray:
    """(3, 4) edge rays ``(+-mu', +-mu', 1)``, ``mu' = mu / sqrt(2)``, of the friction pyramid
    ``|f_x|, |f_y| <= mu' f_z`` inscribed in the Coulomb cone of coefficient mu (world axes;
    the soles are flat in contact)."""
    m = mu / math.sqrt(2.0)
    return np.array([[m, m, -m, -m], [m, -m, m, -m], [1.0, 1.0, 1.0, 1.0]])


def c2_displacement(v0, a0, a1, h, s, root_da=None):
    """Tangent displacement ``v0 s + a0 s^2/2 + j s^3 / 6`` of the C2 interpolant after s in
    [0, h] (numpy or CasADi), with the jerk ``j = (a1 - a0) / h`` on the 1-dof joints and, when
    ``root_da`` (6,) is given, ``j = root_da / h`` on the first 6 (free-flyer) rows: on SE(3)
    the acceleration of ``integrate(q_k, d(s))`` at s = h is not d''(h), so the root's
    acceleration increment over the interval is a variable of its own (block ``j``), fixed by
    the interval's end-acceleration gap."""
    j = (a1 - a0) / h
    if root_da is not None:
        if isinstance(j, np.ndarray):
            j = np.concatenate([np.asarray(root_da, float) / h, j[6:]])
        else:
            j = ca.vertcat(root_da / h, j[6:])
    return v0 * s + a0 * (s ** 2 / 2) + j * (s ** 3 / 6)


def sole_corners(robot, M):
    """((4, 3) force application points: the sole rectangle shrunk by ``margins.cop``, (4, 3)
    the full sole's corners), both in the sole-centre frame."""
    L, Wd = robot.sole_size
    cx, cy = L / 2 - M.cop, Wd / 2 - M.cop
    full_x, full_y = L / 2, Wd / 2
    return (np.array([[cx, cy, 0], [cx, -cy, 0], [-cx, -cy, 0], [-cx, cy, 0]]),
            np.array([[full_x, full_y, 0], [full_x, -full_y, 0], [-full_x, -full_y, 0], [-full_x, full_y, 0]]))


# ============================================================================ stage contexts
@dataclass
class Static:
    """What the stage contexts need besides the symbols: the twin and its maps, the robot, the
    margins, the layouts, the leg proxies, the free joints."""

    twin: object
    robot: object
    margins: object
    layout: object          # knot decision values (Layout)
    params: object          # knot parameters (Layout)
    tv_free: np.ndarray
    tq_drv: np.ndarray
    tv_drv: np.ndarray
    free_joints: tuple
    proxies: object
    Pv: ca.DM = None         # (nv_t, nv) free rows of the twin's tangent
    Pd: ca.DM = None         # (nv_t, nd) driven rows
    mg: float = 0.0
    corners: np.ndarray = None
    floor_corners: np.ndarray = None

    def __post_init__(self):
        nv_t, nv, nd = self.twin.nv, len(self.tv_free), len(self.tv_drv)
        Pv = np.zeros((nv_t, nv))
        Pv[self.tv_free, np.arange(nv)] = 1.0
        Pd = np.zeros((nv_t, nd))
        Pd[self.tv_drv, np.arange(nd)] = 1.0
        self.Pv, self.Pd = ca.DM(Pv), ca.DM(Pd)
        self.mg = self.twin.mass * GRAVITY
        self.corners, self.floor_corners = sole_corners(self.robot, self.margins)


def _free_joint_torques(st: Static, q, v_t, a_t, corner_forces):
    """(n_free_joints,) torques of the free non-root joints over ``(1 - margins.torque)`` times
    their URDF effort limits: the twin's inverse dynamics (Pinocchio's ``rnea(q, v, a)[6:]``)
    minus the torques of the corner forces on the joints that support each foot,
    ``z_j . ((p_c - o_j) x f_c)`` (joint world axis z_j, origin o_j)."""
    twin, robot = st.twin, st.robot
    tm = twin.model
    tau_all = twin._joint_torques(q, v_t, a_t)
    oR, op = twin._forward_kinematics(q)
    foot_joint = [tm.frames[tm.getFrameId(f)].parentJoint for f in robot.sole_frames]
    rows = []
    for j in range(2, tm.njoints):
        name = tm.names[j]
        if name not in st.free_joints:
            continue
        zj = ca.mtimes(oR[j], ca.DM(twin._joints[j].axis))
        tj = tau_all[j - 2]
        for i in range(2):
            if j in tm.supports[foot_joint[i]]:
                for pc, fc in corner_forces[i]:
                    tj = tj - st.mg * ca.dot(zj, ca.cross(pc - op[j], fc))
        eff = float(robot.model.effortLimit[robot.model.joints[robot.model.getJointId(name)].idx_v])
        rows.append(tj / ((1.0 - st.margins.torque) * eff))
    return ca.vertcat(*rows)


def knot_context(st: Static, z, par) -> SimpleNamespace:
    """The symbolic quantities of one knot (decision values z, parameters par)."""
    robot, twin, M = st.robot, st.twin, st.margins
    zb, pb = st.layout.split(z), st.params.split(par)
    dq, v, a, fs, sp = zb["dq"], zb["v"], zb["a"], zb["f"], zb["s"]
    qn = pb["qn"]
    pref = ca.reshape(pb["pref"], 3, 2)
    Rref = ca.reshape(pb["Rref"], 9, 2)
    v_t = ca.mtimes(st.Pv, v) + ca.mtimes(st.Pd, pb["vd"])
    a_t = ca.mtimes(st.Pv, a) + ca.mtimes(st.Pd, pb["ad"])
    q = twin.integrate_fn(qn, ca.mtimes(st.Pv, dq))
    com, _hm, hdot = twin.com_h_hdot_fn(q, v_t, a_t)
    eps = ca.SX.sym("eps")
    q_eps = twin.integrate_fn(q, eps * v_t + eps ** 2 / 2 * a_t)  # the motion through q_k

    c = SimpleNamespace(z=z, par=par, dq=dq, v=v, a=a, fs=fs, sp=sp, qn=qn, q=q, v_t=v_t, a_t=a_t, com=com,
                        hdot=hdot, wz=pb["wz"][0], wyaw=pb["wyaw"][0], wterm=pb["wterm"], masks=pb["masks"],
                        sref=pb["sref"])
    c.sole_sup, c.sole_swing, c.sole_vel, c.sole_acc, c.corner_z, c.sole_z, c.cop_mom, c.yawf = \
        [], [], [], [], [], [], [], []
    c.corner_forces = ([], [])  # per foot: (world point, force [in m g]) of each corner
    mu_f = robot.contact.mu
    rays = ca.DM(pyramid_rays(plan_mu(robot, M)))
    # largest torsional friction moment of the sole (the contact model's): mu f_z r_yaw
    r_eq = robot.contact.r_yaw
    F_tot = ca.SX.zeros(3)
    Mom = ca.SX.zeros(3)
    for i, side in enumerate(FEET):
        place = twin.frame_placement(robot.sole_frames[i])
        off = ca.DM(robot.sole_offsets[i])
        pf, Rf = place(q)
        pc = pf + ca.mtimes(Rf, off)
        s_xy, s_yaw = sp[3 * i:3 * i + 2], sp[3 * i + 2]
        Rs = _rz(s_yaw)
        ps = ca.vertcat(s_xy, 0)
        c.sole_sup.append(ca.vertcat(pc - ps, _rot_err(Rs, Rf)))
        Rr = ca.reshape(Rref[:, i], 3, 3)
        c.sole_swing.append(ca.vertcat(pc - pref[:, i], _rot_err(Rr, Rf)))
        c.sole_z.append(pc[2])
        pe, Re = place(q_eps)
        pce = pe + ca.mtimes(Re, off)
        lin = ca.jacobian(pce, eps)
        dR = ca.reshape(ca.jacobian(ca.reshape(Re, 9, 1), eps), 3, 3)
        om = _vee(ca.mtimes(dR, Re.T))
        c.sole_vel.append(ca.substitute(ca.vertcat(lin, om), eps, 0))
        wb = BAUMGARTE_W
        # Baumgarte on e = sole_sup itself (position in world axes, orientation error in the
        # stance frame; Rs constant in contact): e'' + 2 w e' + w^2 e with e', e'' the exact
        # time derivatives of e along the knot's motion. (World-axis angular rates against the
        # stance-frame error would turn the roll/pitch damping negative for a stance yaw
        # beyond ±90 deg: the soles of a dancer facing backwards tilted exponentially.)
        e_eps = ca.vertcat(pce - ps, _rot_err(Rs, Re))
        de = ca.jacobian(e_eps, eps)
        dde = ca.jacobian(de, eps)
        c.sole_acc.append(ca.substitute(dde + 2 * wb * de, eps, 0) + wb ** 2 * c.sole_sup[-1])
        c.corner_z.append(ca.vertcat(*[(pc + ca.mtimes(Rf, ca.DM(cc)))[2] for cc in st.floor_corners]))
        mom_c = ca.SX.zeros(3)
        fz_foot = 0
        for j in range(4):
            r0 = FEET_RAYS * i + 4 * j
            fc = ca.mtimes(rays, fs[r0: r0 + 4])
            rc = ca.mtimes(Rs, ca.DM(st.corners[j]))  # corner about the stance sole centre
            c.corner_forces[i].append((ps + rc, fc))
            F_tot += fc
            Mom += ca.cross(ps + rc - com, fc)
            mom_c += ca.cross(rc, fc)
            fz_foot += fc[2]
        c.cop_mom.append(mom_c[0:2])
        # yaw moment about the vertical through the sole centre (world z; soles flat in contact)
        lim = M.yaw_friction * mu_f * r_eq * fz_foot
        c.yawf.append(ca.vertcat(lim - mom_c[2], lim + mom_c[2]))
    # dynamics [in m g]: hdot_lin = m g F + m g_vec ; hdot_ang = m g * sum (p - c) x F
    c.dyn = ca.vertcat(hdot[0:3] / st.mg - F_tot - ca.DM([0, 0, -1.0]), hdot[3:6] / st.mg - Mom)
    c.tau = _free_joint_torques(st, q, v_t, a_t, c.corner_forces)
    c.Rb = quat_to_rot(q[3:7])
    c.Rw = _rz(c.wyaw)
    names = [twin.model.names[j] for j in range(2, twin.model.njoints)]
    c.torso_i = 7 + names.index(robot.torso_yaw_joint)
    return c


def collision_distances(st: Static, q):
    """(n_pairs,) [m] distances between every pair of the legs' proxy spheres (minus radii)."""
    proxies, twin = st.proxies, st.twin
    all_pairs = np.asarray(proxies.pairs, dtype=int).reshape(-1, 2)
    centers = {}
    coll = []
    for p_i, p_j in all_pairs:
        for idx in (p_i, p_j):
            if idx not in centers:
                sph = proxies.spheres[idx]
                Rj, pj = twin.joint_placement_expr(twin.model.getJointId(sph.joint), q)
                centers[idx] = pj + ca.mtimes(Rj, ca.DM(np.asarray(sph.center, float)))
        dvec = centers[p_i] - centers[p_j]
        coll.append(ca.sqrt(ca.sumsqr(dvec) + 1e-12) - proxies.spheres[p_i].radius - proxies.spheres[p_j].radius)
    return ca.vertcat(*coll) if coll else ca.SX(0, 1)


def interval_context(st: Static, z, z1, qn0, qn1, hs, pm) -> SimpleNamespace:
    """The symbolic quantities of the interval [t_k, t_k+1] (decision values z, z1 of its two
    knots, their nominal configurations, its length hs, the driven joints' q, v, a at its
    midpoint pm)."""
    robot, twin, M = st.robot, st.twin, st.margins
    L = st.layout
    nq_t = twin.nq
    nd = len(st.tv_drv)
    Pv, Pd = st.Pv, st.Pd
    b0, b1 = L.split(z), L.split(z1)
    qa = twin.integrate_fn(qn0, ca.mtimes(Pv, b0["dq"]))
    qb = twin.integrate_fn(qn1, ca.mtimes(Pv, b1["dq"]))
    v0, a0, v1, a1 = b0["v"], b0["a"], b1["v"], b1["a"]
    jr = b0["j"]  # the root's acceleration increment h jerk on this interval
    q_pred = twin.integrate_fn(qa, ca.mtimes(Pv, c2_displacement(v0, a0, a1, hs, hs, jr)))
    ce = _config_error(q_pred, qb)
    c = SimpleNamespace(z=z, z1=z1, v0=v0, a0=a0, v1=v1, a1=a1)
    c.err = ca.vertcat(*[ce[int(r)] for r in st.tv_free])
    c.hold = b1["s"] - b0["s"]
    # velocity at the interval's end: d'(h) for the 1-dof joints; for the free-flyer the local
    # twist of q(s) = integrate(q_k, d(s)) at s = h, (R^T p', vee(R^T R')), which is not d'(h) on
    # SE(3) (d'(h) would leave a kink of O(h |w| |v|) at every knot: a 5 ms finite difference
    # reads it as an acceleration spike, up to 8 cm of ZMP on a fast turn)
    s_in = ca.SX.sym("s_in")
    # and likewise its acceleration, the time derivative of that twist (Pinocchio's free-flyer
    # a), which the root's jerk variable matches to a_k+1: C2 on SE(3) (with the 1-dof joints'
    # d''(h) alone, the root's acceleration jumped at every knot by up to 0.5 m/s^2 and rad/s^2
    # on a dance, 1-3 cm of ZMP between the knots where the dynamics are enforced)
    q_s = twin.integrate_fn(qa, ca.mtimes(Pv, c2_displacement(v0, a0, a1, hs, s_in, jr)))
    R_s = quat_to_rot(q_s[3:7])
    dR_s = ca.reshape(ca.jacobian(ca.reshape(R_s, 9, 1), s_in), 3, 3)
    tw_s = ca.vertcat(ca.mtimes(R_s.T, ca.jacobian(q_s[0:3], s_in)), _vee(ca.mtimes(R_s.T, dR_s)))
    tw_end = ca.substitute(tw_s, s_in, hs)
    c.acc_end = ca.substitute(ca.jacobian(tw_s, s_in), s_in, hs)
    c.vel_end = ca.vertcat(tw_end, (v0 + hs * (a0 + a1) / 2)[6:])
    # the ZMP at the interval's midpoint, from the interpolant's own state there (driven joints:
    # the spline's q, v, a, parameters ``pm``), in the support sole shrunk by margins.cop (rows
    # used on single-support intervals): the dynamics hold at the knots only, and between them
    # the ZMP of a fast dance drifts from the knots' CoP by up to 2 cm (measured on mct_dance)
    sm = hs / 2
    jj = (a1 - a0) / hs
    Pqd = np.zeros((nq_t, nd))
    Pqd[st.tq_drv, np.arange(nd)] = 1.0
    Pqd = ca.DM(Pqd)
    q_m = twin.integrate_fn(qa, ca.mtimes(Pv, c2_displacement(v0, a0, a1, hs, sm, jr)))
    q_m = q_m + ca.mtimes(Pqd, pm[0:nd] - ca.mtimes(Pqd.T, q_m))
    v_m = (ca.mtimes(Pv, ca.vertcat(ca.substitute(tw_s, s_in, sm), (v0 + a0 * sm + jj * sm ** 2 / 2)[6:])) +
           ca.mtimes(Pd, pm[nd:2 * nd]))
    a_m = (ca.mtimes(Pv, ca.vertcat(ca.substitute(ca.jacobian(tw_s, s_in), s_in, sm), (a0 + jj * sm)[6:])) +
           ca.mtimes(Pd, pm[2 * nd:3 * nd]))
    com_m, _hm_m, hd_m = twin.com_h_hdot_fn(q_m, v_m, a_m)
    f_m = hd_m[0:3] / st.mg + ca.DM([0, 0, 1.0])  # contact force [in m g]
    cx, cy = st.corners[0, 0], st.corners[0, 1]
    mu_f, r_eq = robot.contact.mu, robot.contact.r_yaw
    c.zmp_mid, c.yaw_mid = [], []
    for i in range(2):
        sxy, syaw = b0["s"][3 * i:3 * i + 2], b0["s"][3 * i + 2]
        n_s = hd_m[3:6] / st.mg + ca.cross(com_m - ca.vertcat(sxy, 0), f_m)  # moment about the sole centre
        rx, ry = -n_s[1], n_s[0]  # f_z (zmp - sole centre), world axes
        cs, sn = ca.cos(syaw), ca.sin(syaw)
        u, w = cs * rx + sn * ry, -sn * rx + cs * ry
        c.zmp_mid.append(ca.vertcat(cx * f_m[2] - u, cx * f_m[2] + u, cy * f_m[2] - w, cy * f_m[2] + w))
        lim_m = M.yaw_friction * mu_f * r_eq * f_m[2]
        c.yaw_mid.append(ca.vertcat(lim_m - n_s[2], lim_m + n_s[2]))
    return c


# ============================================================================ residuals
@dataclass(frozen=True)
class Residual:
    """A named function of a stage context (``stage`` "knot" or "interval") whose rows
    constraint groups select. ``curvature=False``: the Lagrangian's Hessian leaves its second
    derivatives out (an inexact Hessian, the constraints unchanged; each such residual below
    says what measurement chose it)."""

    name: str
    stage: str
    fn: Callable = field(compare=False)
    curvature: bool = True


_KR = lambda name, fn, curvature=True: Residual(name, "knot", fn, curvature)  # noqa: E731
# the centroidal dynamics keep their curvature in the Hessian. Without it (more than half of the
# per-knot Hessian's instructions, 128k of 276k on Talos, and blocks that couple every free q, v
# and a row, which MUMPS fills) the default dance's 9 s excerpt solved in 13.4 s and 30
# iterations instead of 21.7 s and 33, at the same cost, but on the shared captures the
# iterations grew on the Charleston (72 -> 99), the modern dance's plan needed a second
# execution round (a different optimum, 5.1 mm of stabilized slip) and mct_dance's second
# window did not converge in 300 iterations (96 with it); measured one solve per problem.
DYN = _KR("dyn", lambda c: c.dyn)
SOLE_ERR = (_KR("sole_err_l", lambda c: c.sole_sup[0]), _KR("sole_err_r", lambda c: c.sole_sup[1]))
SOLE_VEL = (_KR("sole_vel_l", lambda c: c.sole_vel[0]), _KR("sole_vel_r", lambda c: c.sole_vel[1]))
SOLE_ACC = (_KR("sole_acc_l", lambda c: c.sole_acc[0]), _KR("sole_acc_r", lambda c: c.sole_acc[1]))
CORNER_Z = (_KR("corner_z_l", lambda c: c.corner_z[0]), _KR("corner_z_r", lambda c: c.corner_z[1]))
SOLE_Z = _KR("sole_z", lambda c: ca.vertcat(*c.sole_z))
ROOT_Z = _KR("root_z", lambda c: c.q[2])
YAW = (_KR("yaw_l", lambda c: c.yawf[0]), _KR("yaw_r", lambda c: c.yawf[1]))
# the Hessian leaves out the joint_torque_limits rows' curvature: inequalities that bind only
# on the heaviest moments of a dance (their multipliers are zero elsewhere), and the second
# derivatives of whole-body inverse dynamics would dominate the per-knot Hessian
TAU = _KR("tau", lambda c: c.tau, curvature=False)
#: the knot function's residual outputs, in this order (any other a group brings follows them)
KNOT_RESIDUALS = (DYN, *SOLE_ERR, *SOLE_VEL, *SOLE_ACC, *CORNER_Z, SOLE_Z, ROOT_Z, *YAW, TAU)

_IR = lambda name, fn, curvature=True: Residual(name, "interval", fn, curvature)  # noqa: E731
INTEGRATION = _IR("integration", lambda c: ca.vertcat(c.err, c.v1 - c.vel_end, c.a1[0:6] - c.acc_end))
HOLD = _IR("stance_hold", lambda c: c.hold)
# the Hessian leaves out the midpoint rows' curvature: inequalities that bind only where the
# ZMP nears a sole edge between the knots (their multipliers are zero elsewhere), and their
# second derivatives (whole-body dynamics over two knots) made an iteration 4.6x dearer and
# the compile 3x longer, measured on a 1.5-s window
ZMP_MID = _IR("zmp_mid", lambda c: ca.vertcat(*c.zmp_mid), curvature=False)
YAW_MID = _IR("yaw_mid", lambda c: ca.vertcat(*c.yaw_mid), curvature=False)
INTERVAL_RESIDUALS = (INTEGRATION, HOLD, ZMP_MID, YAW_MID)


# ============================================================================ schedule and rows
@dataclass
class Schedule:
    """What a group's ``where`` sees: the problem and its contact schedule at the knots.

    Attributes:
        P: the DanceProblem; K knots at ``t`` [s], ``h`` (K-1,) interval lengths, ``mid_t``
            the intervals' midpoints.
        contact: (K, 2) kinematic contact (soles fixed); ``inside`` (K-1, 2) contact on each
            interval; ``fcontact`` (K, 2) the feet that may carry force at a knot (in contact
            on both adjacent intervals); ``single`` [(interval, support foot)] single-support
            intervals.
        emph: (K,) emphasis counts; ``layout``: the knot Layout; ``nv`` free tangent size.
        coll_pairs: screened (knot, pair) indices; twin maps and ``q_nom`` (nq_t, K).
        sizes: {residual name: its rows}.
    """

    P: DanceProblem
    t: np.ndarray
    h: np.ndarray
    mid_t: np.ndarray
    contact: np.ndarray
    inside: np.ndarray
    fcontact: np.ndarray
    single: list
    emph: np.ndarray
    layout: object
    nv: int
    coll_pairs: tuple
    twin: object
    q_idx: np.ndarray
    v_idx: np.ndarray
    tq_free: np.ndarray
    tv_free: np.ndarray
    q_nom: np.ndarray
    sizes: dict

    @property
    def K(self) -> int:
        return len(self.t)

    @property
    def robot(self):
        return self.P.robot

    @property
    def M(self):
        return self.P.margins

    @property
    def refs(self):
        return self.P.refs


class Rows:
    """The rows of one group: each row is ``sum coef * source[src][r, k] + const`` within
    [lb, ub] (``src`` indexes the group's sources; k a knot, an interval or, for
    ``"collision"``, a knot)."""

    def __init__(self):
        self.terms: list = []   # per row: [(src, k, r, coef)]
        self.const: list = []
        self.lb: list = []
        self.ub: list = []

    def pick(self, k: int, rows, lb=0.0, ub=0.0, src: int = 0):
        """Rows ``rows`` of source ``src`` at k, as they are, each within [lb, ub] (scalars
        or one per row)."""
        rows = list(rows)
        lb = np.broadcast_to(np.asarray(lb, float), (len(rows),))
        ub = np.broadcast_to(np.asarray(ub, float), (len(rows),))
        for r, lo, hi in zip(rows, lb, ub):
            self.combo([(src, k, int(r), 1.0)], 0.0, float(lo), float(hi))

    def combo(self, terms, const: float, lb: float, ub: float):
        """One row ``sum coef * source[src][r, k] + const`` for terms [(src, k, r, coef)]."""
        self.terms.append(list(terms))
        self.const.append(float(const))
        self.lb.append(float(lb))
        self.ub.append(float(ub))

    def __len__(self) -> int:
        return len(self.terms)


@dataclass(frozen=True)
class Group:
    """A constraint group: ``name``, ``doc`` (meaning and units), ``sources`` (Residuals of one
    stage, or ``("x",)``: the knot's decision values, or ``("collision",)``: the legs' sphere
    distances) and ``where(schedule, rows)`` filling :class:`Rows`."""

    name: str
    doc: str
    sources: tuple
    where: Callable = field(compare=False)

    @property
    def stage(self) -> str:
        s = self.sources[0]
        return s.stage if isinstance(s, Residual) else s


@dataclass(frozen=True)
class BoundGroup:
    """A group of simple bounds: ``where(schedule)`` returns (indices of x, lb, ub) or None."""

    name: str
    doc: str
    where: Callable = field(compare=False)


# ============================================================================ the schedule's helpers
def load_ramp_bounds(problem: DanceProblem, fcontact: np.ndarray, i: int) -> list[tuple[int, float, float]]:
    """[(knot, lower, upper) [m g]] bounds of foot ``i``'s normal force (group ``load_ramp``).

    For each run of knots where the foot carries force (``fcontact``), bounded by force-free
    knots at ``t_s`` (its landing) and ``t_e`` (its lift-off), let
    ``r = min((t_k - t_s) / T_s, (t_e - t_k) / T_e, 1)`` with each ``T`` the smaller of
    ``margins.load_ramp_s`` and the double support the ramp lies in (from the landing to the other
    foot's lift-off, from the other foot's landing to this lift-off). The force is at most
    ``load_ramp_max r`` (where ``r < 1``) and, in a double support (both feet carry force), at
    least ``load_min r``: the weight moves across a double support, and a foot standing on the
    floor keeps enough load to hold what the other leg pushes on it. The two feet's upper ramps
    always leave ``load_ramp_max`` for the whole weight, their lower bounds ask at most
    ``2 load_min`` of it. No ramp at the window's ends (a junction or a rest).
    """
    M = problem.margins
    up_on = M.load_ramp_s > 0 and math.isfinite(M.load_ramp_max)
    lo_on = M.load_min > 0
    if not (up_on or lo_on):
        return []
    t = problem.knots
    K = len(t)
    fc = fcontact[:, i]
    other = fcontact[:, 1 - i]
    T0 = M.load_ramp_s if M.load_ramp_s > 0 else 0.0
    out = []
    k = 0
    while k < K:
        if not fc[k]:
            k += 1
            continue
        ka = k
        while k < K and fc[k]:
            k += 1
        kb = k - 1  # the run ka..kb carries force
        ts = t[ka - 1] if ka > 0 else None
        te = t[kb + 1] if kb + 1 < K else None
        T_s = T_e = T0
        if ts is not None:
            # the other foot's force-free knot after ts: its lift-off ends this double support
            j = next((m for m in range(ka, K) if not other[m]), None)
            if j is not None:
                T_s = min(T_s, t[j] - ts)
        if te is not None:
            j = next((m for m in range(kb, -1, -1) if not other[m]), None)
            if j is not None:
                T_e = min(T_e, te - t[j])
        for m in range(ka, kb + 1):
            r = 1.0
            if ts is not None and T_s > 0:
                r = min(r, (t[m] - ts) / T_s)
            if te is not None and T_e > 0:
                r = min(r, (te - t[m]) / T_e)
            hi = float(M.load_ramp_max * r) if up_on and r < 1.0 else np.inf
            lo = float(M.load_min * r) if lo_on and other[m] else -np.inf
            if np.isfinite(hi) or np.isfinite(lo):
                out.append((m, lo, hi))
    return out


def landing_side(problem: DanceProblem, k: int, side: str) -> set:
    """{k} if knot k is the landing knot of a STEP of ``side`` (its pose is the group
    ``landing_pose`` there, not ``support_pose``), else the empty set."""
    st = problem.landing_knots.get(k)
    return {k} if st is not None and st.foot == side else set()


def inside_contact(problem: DanceProblem, t: float, side: str) -> bool:
    """Whether ``side`` is in contact at time t [s]: False strictly inside one of its STEPs."""
    return not any(st.foot == side and st.t0 < t < st.tf for st in problem.tasks.steps)


# ============================================================================ constraint groups
def _integration(S, rows):
    for k in range(S.K - 1):
        rows.pick(k, range(S.sizes["integration"]))


def _stance_hold(S, rows):
    # every interval and foot, except into the first knot strictly inside a swing
    for k in range(S.K - 1):
        for i in range(2):
            if S.contact[k, i] and not S.contact[k + 1, i]:
                continue  # lift-off: s jumps to the landing pose
            rows.pick(k, range(3 * i, 3 * i + 3))


def _zmp_midpoint(S, rows):
    for k, i in S.single:
        rows.pick(k, range(4 * i, 4 * i + 4), 0.0, np.inf)


def _yaw_midpoint(S, rows):
    for k, i in S.single:
        rows.pick(k, range(2 * i, 2 * i + 2), 0.0, np.inf)


def _dynamics(S, rows):
    for k in range(S.K):
        rows.pick(k, range(S.sizes["dyn"]))


def _contact_knots(S):
    """Per foot: (first_pose, first_vel, acc) knots of the support groups: pose and velocity
    at the first knot of each contact run (at a landing knot the groups landing_*), the
    stabilised sole acceleration at every contact knot; nothing that the first knot's bounds
    already fix (a fixed initial state, a rest start) or that the last knot's fix (a fixed
    final state)."""
    P, K = S.P, S.K
    first_pose, first_vel, acc_k = ([], []), ([], []), ([], [])
    for i, side in enumerate(FEET):
        for k in range(K):
            if not S.contact[k, i]:
                continue
            if (k > 0 or (P.initial is None and not P.rest_start)) and not (k == K - 1 and P.final is not None):
                # (at a rest start, v = a = 0 and the first knot's support_pose already give
                # e = e' = e'' = 0: the Baumgarte row would repeat them; at a fixed last knot
                # the row is a constant)
                acc_k[i].append(k)
            if k > 0 and S.contact[k - 1, i]:
                continue
            if k in landing_side(P, k, side):
                continue  # landing_pose / landing_velocity below
            if P.initial is None:
                first_pose[i].append(k)
                if not (k == 0 and P.rest_start):
                    first_vel[i].append(k)
    return first_pose, first_vel, acc_k


def _support(which: int):
    def where(S, rows):
        ks = _contact_knots(S)[which]
        for i in range(2):
            for k in ks[i]:
                rows.pick(k, range(6), src=i)
    return where


def _landings(S):
    """[(knot, foot index)] of the STEP landings the landing groups constrain."""
    P, K = S.P, S.K
    out = []
    for k, st in sorted(P.landing_knots.items()):
        if (k == 0 and P.initial is not None) or (k == K - 1 and P.final is not None):
            continue  # fixed by the initial / final state
        out.append((k, FEET.index(st.foot)))
    return out


def _landing(S, rows):
    for k, i in _landings(S):
        rows.pick(k, range(6), src=i)


def _landing_approach(S, rows):
    # the paper's horizontal impact reduction (eq. 9) as rows: at the last swing knot before a
    # landing the sole is already above its landing spot, at its landing yaw; it comes down
    # vertically (a foot that lands while it still slides or turns skids on the floor)
    M, P = S.M, S.P
    if not (math.isfinite(M.approach_xy) or math.isfinite(M.approach_yaw)):
        return
    tol = np.array([M.approach_xy, M.approach_xy, M.approach_yaw])
    for k, st in sorted(P.landing_knots.items()):
        i = FEET.index(st.foot)
        kb = k - 1
        if kb < 0 or S.contact[kb, i] or (kb == 0 and P.initial is not None):
            continue
        rows.pick(kb, (0, 1, 5), -tol, tol, src=i)


def _load_ramp(S, rows):
    # a foot's normal force rises from zero after its landing and falls to zero before its
    # lift-off over a time, not within one knot interval (a plan that keeps the ZMP under the
    # leaving foot to the last knot of a double support and then moves it across leaves
    # execution a load step it cannot follow: the leaving foot is still loaded when it lifts
    # and the new support, barely loaded, skids); a foot's normal force [m g] is the sum of
    # its ray weights (every ray's z is 1)
    f0 = S.layout.start("f")
    for i in range(2):
        for k, lo_, hi_ in load_ramp_bounds(S.P, S.fcontact, i):
            rows.combo([(0, k, f0 + FEET_RAYS * i + r, 1.0) for r in range(FEET_RAYS)], 0.0, lo_, hi_)


def _squat_depth(S, rows):
    # the root drops from a SQUAT's t0 to its t1 by the reference's drop (the task model's,
    # eq. 5: the dancer's scaled d1), within margins.squat_depth, at the nearest knots (the
    # waist is at rest there in the reference, so a knot 20 ms off changes the drop by well
    # under a millimetre)
    M, tk = S.M, S.t
    if not math.isfinite(M.squat_depth):
        return
    for sqt in S.P.tasks.squats:
        if sqt.t0 < tk[0] - 1e-9 or sqt.t1 > tk[-1] + 1e-9:
            continue
        k0, k1 = int(np.argmin(abs(tk - sqt.t0))), int(np.argmin(abs(tk - sqt.t1)))
        if k1 <= k0:
            continue
        drop_ref = float(S.refs.waist_z[k0] - S.refs.waist_z[k1])
        rows.combo([(0, k0, 0, 1.0), (0, k1, 0, -1.0)], -drop_ref, -M.squat_depth, M.squat_depth)


def _yaw_friction(S, rows):
    for i in range(2):
        for k in range(S.K):
            if S.fcontact[k, i]:
                rows.pick(k, (0, 1), 0.0, np.inf, src=i)


def _torque(S, rows):
    for k in range(S.K):
        rows.pick(k, range(S.sizes["tau"]), -1.0, 1.0)


def _swing_above_floor(S, rows):
    for i in range(2):
        for k in range(S.K):
            if not S.contact[k, i]:
                rows.pick(k, range(4), 0.0, np.inf, src=i)


def _swing_clearance(S, rows):
    M, refs = S.M, S.refs
    mids = set(S.P.mid_knots)
    for k in range(S.K):
        for i in range(2):
            if S.contact[k, i]:
                continue
            lo = min(M.swing_height + EMPHASIS["swing_height"] * S.emph[k], 0.9) * float(refs.sole_pos[i][k, 2])
            if k in mids:
                lo = max(lo, M.mid_clearance)
            if lo > 0:
                rows.pick(k, (i,), lo, np.inf)


def _self_collision(S, rows):
    for k, p_ in S.coll_pairs:
        rows.pick(k, (p_,), S.M.collision, np.inf)


#: The constraint groups, in the order of their rows in g.
CONSTRAINTS = (
    Group("integration", "C2 manifold integration gaps of q [m, rad], v [m/s, rad/s] and the root's a "
          "[m/s^2, rad/s^2]", (INTEGRATION,), _integration),
    Group("stance_hold", "stance pose s held from knot to knot except across a lift-off [m, rad]", (HOLD,),
          _stance_hold),
    Group("zmp_midpoint", "ZMP of the interpolant at each single-support interval's midpoint inside the support "
          "sole shrunk by margins.cop: f_z (c_x, c_y) - |R^T f_z (zmp - sole centre)| >= 0 [m g m]", (ZMP_MID,),
          _zmp_midpoint),
    Group("yaw_friction_midpoint", "yaw moment of the interpolant's state at each single-support interval's "
          "midpoint about the support sole centre within yaw_friction mu f_z r_eq (>= 0) [m g m]", (YAW_MID,),
          _yaw_midpoint),
    Group("centroidal_dynamics", "sum of corner forces and their moments about the CoM minus the momentum rate "
          "[in m g, m g m]", (DYN,), _dynamics),
    Group("support_pose", "support soles at their stance pose s at the first knot of a contact [m, rad]",
          SOLE_ERR, _support(0)),
    Group("support_velocity", "support soles at rest at the first knot of a contact [m/s, rad/s]", SOLE_VEL,
          _support(1)),
    Group("support_acceleration", "support soles' acceleration + 2 w velocity + w^2 pose error = 0 at every "
          f"contact knot (w = BAUMGARTE_W = {BAUMGARTE_W}) [m/s^2, rad/s^2]", SOLE_ACC, _support(2)),
    Group("landing_pose", "swing sole at its landing pose s at a STEP's tf [m, rad]", SOLE_ERR, _landing),
    Group("landing_velocity", "swing sole velocity zero at touch-down [m/s, rad/s]", SOLE_VEL, _landing),
    Group("landing_approach", "at the last swing knot before a landing, the sole within margins.approach_xy [m] "
          "and approach_yaw [rad] of its landing pose (horizontal impact reduction, eq. 9)", SOLE_ERR,
          _landing_approach),
    Group("load_ramp", "a foot's normal force at most load_ramp_max m g, and in double support at least load_min "
          "m g, times the fraction of min(load_ramp_s, the double support) elapsed since its force-free landing "
          "knot / left until its force-free lift-off knot (capped at 1) [m g]", ("x",), _load_ramp),
    Group("squat_depth", "root drop from each SQUAT's t0 to its t1 (nearest knots) within margins.squat_depth of "
          "the reference waist's drop there [m]", (ROOT_Z,), _squat_depth),
    Group("yaw_friction", "per loaded foot |yaw moment about the sole centre| <= yaw_friction mu f_z r_eq (>= 0) "
          "[m g m]", YAW, _yaw_friction),
    Group("joint_torque_limits", "free joints' torques (inverse dynamics minus the corner forces' torques) within "
          "1 - margins.torque of the URDF effort limits, at every knot: tau / ((1 - margin) effort) in [-1, 1] [-]",
          (TAU,), _torque),
    Group("swing_above_floor", "swing sole corners at z >= 0 [m]", CORNER_Z, _swing_above_floor),
    Group("swing_clearance", "swing sole centre at z >= margins.swing_height x the reference path's height, and "
          ">= margins.mid_clearance at t1 [m]", (SOLE_Z,), _swing_clearance),
    Group("self_collision", "leg proxy sphere distances >= margins.collision on the screened (knot, pair) set [m]",
          ("collision",), _self_collision),
)


# ============================================================================ bounds
def _free_rows(S):
    fq = S.q_idx[S.tq_free[7:]] - 7  # indices into robot.q_lower (over q[7:]) of the free joints
    fv = S.v_idx[S.tv_free[6:]] - 6
    return fq, fv


def _joint_position_limits(S):
    fq, _ = _free_rows(S)
    qn_free = S.q_nom[S.tq_free[7:]]  # (nj, K)
    r, M, ks = S.robot, S.M, range(S.K)
    return (S.layout.index("dq", range(6, S.nv), ks),
            np.concatenate([r.q_lower[fq] + M.joint - qn_free[:, k] for k in ks]),
            np.concatenate([r.q_upper[fq] - M.joint - qn_free[:, k] for k in ks]))


def _knee_margin(S):
    robot, nz = S.robot, S.layout.size
    free_q_full = list(S.q_idx[S.tq_free])
    idx, lo, hi = [], [], []
    for k in range(S.K):
        flex_min = knee_flexion_min(robot, S.M, EMPHASIS["knee_bend"] * S.emph[k])
        for side, kq in enumerate(robot.knee_q):
            r_ = free_q_full.index(kq) - 1  # q row -> dq row (the quaternion has 4 q, 3 v)
            idx.append(k * nz + S.layout.start("dq") + r_)
            qnk = S.q_nom[S.tq_free[r_ + 1], k]
            if robot.knee_bend > 0:
                lo.append(robot.knee_straight[side] + flex_min[side] - qnk)
                hi.append(np.inf)
            else:
                lo.append(-np.inf)
                hi.append(robot.knee_straight[side] - flex_min[side] - qnk)
    return np.array(idx, int), np.array(lo), np.array(hi)


def _joint_velocity_limits(S):
    _, fv = _free_rows(S)
    vm = np.tile(S.robot.v_max[fv] * (1.0 - S.M.velocity), S.K)
    return S.layout.index("v", range(6, S.nv), range(S.K)), -vm, vm


def _force_rows(S, loaded: bool):
    nz, f0 = S.layout.size, S.layout.start("f")
    return np.array([k * nz + f0 + FEET_RAYS * i + r for k in range(S.K) for i in range(2)
                     if bool(S.fcontact[k, i]) == loaded for r in range(FEET_RAYS)], int)


def _friction_cone(S):
    return _force_rows(S, True), 0.0, np.inf


def _no_contact_force(S):
    idx = _force_rows(S, False)
    return (idx, 0.0, 0.0) if len(idx) else None


def _state_rows(S, k):
    L = S.layout
    return np.concatenate([L.index("dq", range(S.nv), [k]), L.index("v", range(S.nv), [k]),
                           L.index("a", range(S.nv), [k]), L.index("s", range(6), [k])])


def _state_values(S, state, k):
    """(dq, v, a, s) values at knot k of a fixed state (the twin's free rows)."""
    import pinocchio as pin

    dq = pin.difference(S.twin.model, S.q_nom[:, k], state.q[S.q_idx])[S.tv_free]
    return np.concatenate([dq, state.v[S.v_idx][S.tv_free], state.a[S.v_idx][S.tv_free],
                           np.asarray(state.stance, float).reshape(-1)])


def _initial_state(S):
    if S.P.initial is None:
        return None
    val = _state_values(S, S.P.initial, 0)
    return _state_rows(S, 0), val, val


def _initial_stance(S):
    if S.P.initial is not None:
        return None
    s0 = S.refs.stance[0].reshape(-1)
    return S.layout.index("s", range(6), [0]), s0, s0


def _rest_start(S):
    if S.P.initial is not None or not S.P.rest_start:
        return None
    return np.concatenate([S.layout.index("v", range(S.nv), [0]), S.layout.index("a", range(S.nv), [0])]), 0.0, 0.0


def _last_jerk(S):
    return S.layout.index("j", range(6), [S.K - 1]), 0.0, 0.0


def _final_state(S):
    if S.P.final is None:
        return None
    val = _state_values(S, S.P.final, S.K - 1)
    return _state_rows(S, S.K - 1), val, val


def _landing_fixed(S):
    P = S.P
    if P.landing != "fixed" or not P.landing_knots:
        return None
    nz, s0 = S.layout.size, S.layout.start("s")
    idx, val = [], []
    for k, st in P.landing_knots.items():
        i = FEET.index(st.foot)
        idx += [k * nz + s0 + 3 * i + r for r in range(3)]
        val += list(S.refs.stance[k, i])
    return np.array(idx, int), np.array(val), np.array(val)


def _rest_end(S):
    # root and torso only: with both soles held (the Baumgarte rows up to the last knot) the
    # legs come to rest with them, and bounding the leg rows too would repeat, in the soles'
    # 12 directions, what the contact rows already fix (IPOPT then stalls, its multipliers
    # unbounded: measured on the one-step problem and the dance's last window)
    if not S.P.rest_end:
        return None
    robot = S.robot
    legs = set(robot.leg_joints[FEET[0]]) | set(robot.leg_joints[FEET[1]])
    tm = S.twin.model
    body = [r for r, tv in enumerate(S.tv_free)
            if not any(tm.names[j] in legs and tm.joints[j].idx_v <= tv < tm.joints[j].idx_v + tm.joints[j].nv
                       for j in range(1, tm.njoints))]
    K = S.K
    return np.concatenate([S.layout.index("v", body, [K - 1]), S.layout.index("a", body, [K - 1])]), 0.0, 0.0


#: The bound groups (simple bounds on x), in the order they are applied.
BOUNDS = (
    BoundGroup("joint_position_limits", "URDF position limits (bounds) [rad]", _joint_position_limits),
    BoundGroup("knee_margin", "knee flexion >= max(theta_s, margins.knee_bend x standing flexion) + margins.joint "
               "(bounds; the margin covers the interpolant between knots) [rad]", _knee_margin),
    BoundGroup("joint_velocity_limits", "URDF velocity limits times 1 - margins.velocity (bounds) [rad/s]",
               _joint_velocity_limits),
    BoundGroup("friction_cone", "corner forces in the inscribed friction pyramid: ray weights >= 0 (bounds) [m g]",
               _friction_cone),
    BoundGroup("no_contact_force", "zero force on a swinging foot (bounds) [m g]", _no_contact_force),
    BoundGroup("initial_state", "first knot's q, v, a at the previous window's (bounds)", _initial_state),
    BoundGroup("initial_stance", "first knot's stance poses at the plan's (bounds) [m, rad]", _initial_stance),
    BoundGroup("rest_start", "zero velocity and acceleration at the first knot (bounds: a C2 start from a held "
               "pose)", _rest_start),
    BoundGroup("last_jerk", "root acceleration increment (block j) of the last knot, which no interval uses, at "
               "zero (bounds)", _last_jerk),
    BoundGroup("final_state", "last knot's q, v, a and stance poses at the next window's (bounds; a seam between "
               "windows solved apart)", _final_state),
    BoundGroup("landing_fixed", "landing poses at the dancer's when problem.landing == 'fixed' (bounds) [m, rad]",
               _landing_fixed),
    BoundGroup("rest_end", "zero root and torso velocity and acceleration at the last knot (bounds: a C2 stop into "
               "a held pose; the held soles stop the legs)", _rest_end),
)


# ============================================================================ costs
@dataclass(frozen=True)
class CostTerm:
    """A weighted least-squares cost term: ``weight * dt_k * |residual(context)|^2`` at every
    knot (trapezoid time weights; ``per_step``: the weight alone, a per-STEP term), with
    ``mask`` the index of a (left, right) pair of the knot's masks (0 swing, 2 force
    contact, 4 landing): the residual's first half is the left foot's, weighted by the
    left mask, its second half the right foot's. The weight is the attribute ``name`` of
    :class:`~ocp_dance.ocp.problem.Weights`."""

    name: str
    residual: Callable = field(compare=False)
    mask: int | None = None
    per_step: bool = False


COSTS = (
    CostTerm("waist_height", lambda c: c.q[2] - c.wz),
    CostTerm("waist_orientation", lambda c: _rot_err(c.Rw, c.Rb)),
    CostTerm("swing_position", lambda c: ca.vertcat(c.sole_swing[0][0:3], c.sole_swing[1][0:3]), mask=0),
    CostTerm("swing_orientation", lambda c: ca.vertcat(c.sole_swing[0][3:6], c.sole_swing[1][3:6]), mask=0),
    CostTerm("upper_body", lambda c: c.q[c.torso_i] - c.qn[c.torso_i]),
    CostTerm("acceleration", lambda c: c.a),
    CostTerm("velocity", lambda c: c.v),
    CostTerm("force", lambda c: c.fs),
    CostTerm("cop", lambda c: ca.vertcat(c.cop_mom[0], c.cop_mom[1]), mask=2),
    CostTerm("posture", lambda c: c.dq),
    CostTerm("landing", lambda c: ca.vertcat(c.sp[0:2] - c.sref[0:2], c.sp[3:5] - c.sref[3:5]), mask=4,
             per_step=True),
    CostTerm("landing_yaw", lambda c: ca.vertcat(c.sp[2] - c.sref[2], c.sp[5] - c.sref[5]), mask=4, per_step=True),
)
#: Cost terms (order of the per-knot weight parameters).
COST_TERMS = tuple(c.name for c in COSTS)


def cost_rows(c, costs=COSTS):
    """(n_terms,) the knot's weighted cost terms on a knot context."""
    ct = []
    for i, term in enumerate(costs):
        r_ = term.residual(c)
        if term.mask is not None:
            n2 = r_.numel() // 2
            m0 = term.mask
            ct.append(c.wterm[i] * (ca.sumsqr(r_[:n2]) * c.masks[m0] + ca.sumsqr(r_[n2:]) * c.masks[m0 + 1]))
        else:
            ct.append(c.wterm[i] * ca.sumsqr(r_))
    return ca.vertcat(*ct)


#: Every group's meaning (units of its residuals): constraint groups, then bound groups.
GROUPS = {g.name: g.doc for g in CONSTRAINTS + BOUNDS}
