"""Direct multiple-shooting transcription of a :class:`~ocp_dance.ocp.problem.DanceProblem`.

Reduced model: the root (free-flyer), the 12 leg joints and the torso yaw move (nq_r = 20,
nv_r = 19 on Talos); every other joint is frozen at ``problem.q_upper_ref``.

Decision variables (named blocks, each a (rows, K) matrix stored column-major in ``x``):

* ``dq`` (nv_r, K): tangent offset of the reduced configuration around the nominal,
  ``q_k = integrate(q_nom_k, dq_k)``.
* ``v`` (nv_r, K) [m/s, rad/s], ``a`` (nv_r, K) [m/s^2, rad/s^2]: Pinocchio tangent
  velocity / acceleration at the knots; ``a_k`` is held constant on [t_k, t_k+1].
* ``f`` (24, K) [in m g]: per foot [left, right] 4 corner forces (3 each, world axes) divided
  by the body weight m g, acting at the corners of the sole rectangle shrunk by
  ``margins.cop``.

Integration (group ``integration``), on the manifold, with h_k = t_k+1 - t_k::

    q_k+1 = integrate(q_k, v_k h + a_k h^2 / 2)   (compared by a 19-dim error: position,
                                                    vec(conj(quat) quat'), joints)
    v_k+1 = v_k + a_k h

so the interpolant ``q(t_k + s) = integrate(q_k, v_k s + a_k s^2/2)`` is continuous and is the
one :func:`ocp_dance.ocp.solve.to_motion` samples.

Constraint groups (``Nlp.g_groups``: name -> slice of g; ``Nlp.bound_groups``: name ->
(indices of x, lb, ub)) are listed in :data:`GROUPS`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..tasks.model import FEET
from .problem import DanceProblem
from .twin import CasadiTwin, quat_to_rot

__all__ = ["GROUPS", "Nlp", "transcribe"]

GRAVITY = 9.81

#: Constraint groups and what they mean (units of their residuals).
GROUPS = {
    "integration": "manifold Euler integration gaps of q [m, rad] and v [m/s, rad/s]",
    "centroidal_dynamics": "sum of corner forces and their moments about the CoM minus the momentum rate [in m g, m g m]",
    "support_pose": "support soles at their reference pose while in contact [m, rad]",
    "landing_pose": "swing sole at the landing pose at a STEP's tf [m, rad]",
    "landing_velocity": "swing sole velocity zero at touch-down [m/s, rad/s]",
    "friction_cone": "corner forces in the inscribed friction pyramid (>= 0) [m g]",
    "swing_above_floor": "swing sole corners at z >= 0 [m]",
    "swing_clearance": "swing sole centre at z >= margins.mid_clearance at t1 [m]",
    "normal_force": "corner normal forces >= 0 (bounds) [m g]",
    "no_contact_force": "zero force on a swinging foot (bounds) [m g]",
    "joint_position_limits": "URDF position limits (bounds) [rad]",
    "knee_margin": "knee flexion >= theta_s (bounds) [rad]",
    "joint_velocity_limits": "URDF velocity limits (bounds) [rad/s]",
    "rest_start": "zero velocity at the first knot (bounds)",
    "rest_end": "zero velocity at the last knot (bounds)",
}


@dataclass
class Nlp:
    """A transcribed NLP: CasADi symbols, bounds, named blocks and groups (no solver).

    Attributes:
        problem: the DanceProblem.
        twin: reduced :class:`CasadiTwin`; ``q_idx`` (nq_r,), ``v_idx`` (nv_r,) its indices
            into the full q / v.
        x: MX (n_x,) decision vector; ``lbx``, ``ubx``, ``x0`` (n_x,) numpy.
        f: MX cost; ``cost_terms``: {name: MX} the weighted terms (sum = f).
        g: MX (n_g,) constraints; ``lbg``, ``ubg`` (n_g,).
        x_blocks: {name: (slice of x, (rows, K))}.
        g_groups: {name: slice of g}.
        bound_groups: {name: (indices of x, lb, ub)}.
        q_nom: (nq_r, K) nominal reduced configurations.
        h: (K-1,) [s] interval lengths.
        build_time: [s].
    """

    problem: DanceProblem
    twin: CasadiTwin
    q_idx: np.ndarray
    v_idx: np.ndarray
    x: ca.MX
    lbx: np.ndarray
    ubx: np.ndarray
    x0: np.ndarray
    f: ca.MX
    cost_terms: dict
    g: ca.MX
    lbg: np.ndarray
    ubg: np.ndarray
    x_blocks: dict
    g_groups: dict
    bound_groups: dict
    q_nom: np.ndarray
    h: np.ndarray
    corners: np.ndarray
    build_time: float = 0.0
    functions: dict = field(default_factory=dict)

    def block(self, xval: np.ndarray, name: str) -> np.ndarray:
        """(rows, K) values of the named block in a numeric x (n_x,)."""
        sl, shape = self.x_blocks[name]
        return np.asarray(xval[sl]).reshape(shape, order="F")


def _vee(M):
    return ca.vertcat(M[2, 1], M[0, 2], M[1, 0])


def _rot_err(R_ref, R):
    """(3,) [rad] small-angle orientation error ``vee(R_ref^T R - R^T R_ref) / 2``."""
    E = ca.mtimes(R_ref.T, R)
    return 0.5 * _vee(E - E.T)


def _config_error(twin: CasadiTwin, qa, qb):
    """(nv,) error between two reduced configurations: base position difference (world),
    vec part of conj(quat_a) (x) quat_b, joint differences (zero iff qa == qb)."""
    pa, pb = qa[0:3], qb[0:3]
    xa, xb = qa[3:7], qb[3:7]
    # conj(a) (x) b, vector part: aw*bv - bw*av - av x bv
    av, aw, bv, bw = xa[0:3], xa[3], xb[0:3], xb[3]
    vec = aw * bv - bw * av - ca.cross(av, bv)
    return ca.vertcat(pb - pa, vec, qb[7:] - qa[7:])


def transcribe(problem: DanceProblem) -> Nlp:
    """Build the NLP of a DanceProblem (per-knot SX functions, ``map``-ped over the knots).

    Returns:
        :class:`Nlp`.
    """
    t_build = time.perf_counter()
    robot = problem.robot
    P = problem
    W, M = P.weights, P.margins
    twin, q_idx, v_idx = CasadiTwin.reduced(robot.model, P.free_joints, P.q_upper_ref)
    nq, nv = twin.nq, twin.nv
    K = P.n_knots
    h = np.diff(P.knots)
    mass = twin.mass
    mg = mass * GRAVITY
    refs = P.refs
    q_nom = refs.q_nominal[:, q_idx].T.copy()  # (nq, K)

    # corners of the shrunk sole in the sole-centre frame (4, 3)
    L, Wd = robot.sole_size
    cx, cy = L / 2 - M.cop, Wd / 2 - M.cop
    corners_local = np.array([[cx, cy, 0], [cx, -cy, 0], [-cx, -cy, 0], [-cx, cy, 0]])
    full_x, full_y = L / 2, Wd / 2
    floor_corners = np.array([[full_x, full_y, 0], [full_x, -full_y, 0], [-full_x, -full_y, 0], [-full_x, full_y, 0]])

    # ---------------- per-knot SX function
    dq = ca.SX.sym("dq", nv)
    v = ca.SX.sym("v", nv)
    a = ca.SX.sym("a", nv)
    fs = ca.SX.sym("f", 24)
    qn = ca.SX.sym("q_nom", nq)
    pref = ca.SX.sym("p_ref", 3, 2)   # sole-centre reference positions [left, right]
    Rref = ca.SX.sym("R_ref", 9, 2)   # sole reference rotations (column-major 3x3)
    wz = ca.SX.sym("waist_z")
    wyaw = ca.SX.sym("waist_yaw")
    q = twin.integrate_fn(qn, dq)
    com, hm, hdot = twin.com_h_hdot_fn(q, v, a)
    eps = ca.SX.sym("eps")
    q_eps = twin.integrate_fn(q, eps * v)

    sole_err, sole_vel, corner_z, fric, cop_mom = [], [], [], [], []
    F_tot = ca.SX.zeros(3)
    Mom = ca.SX.zeros(3)
    mu_p = M.mu / math.sqrt(2.0)
    for i, side in enumerate(FEET):
        frame = robot.sole_frames[i]
        place = twin.frame_placement(frame)
        off = ca.DM(robot.sole_offsets[i])
        pf, Rf = place(q)
        pc = pf + ca.mtimes(Rf, off)
        Rr = ca.reshape(Rref[:, i], 3, 3)
        sole_err.append(ca.vertcat(pc - pref[:, i], _rot_err(Rr, Rf)))
        pe, Re = place(q_eps)
        pce = pe + ca.mtimes(Re, off)
        lin = ca.jacobian(pce, eps)
        dR = ca.reshape(ca.jacobian(ca.reshape(Re, 9, 1), eps), 3, 3)
        om = _vee(ca.mtimes(dR, Re.T))
        sole_vel.append(ca.substitute(ca.vertcat(lin, om), eps, 0))
        corner_z.append(ca.vertcat(*[(pc + ca.mtimes(Rf, ca.DM(c)))[2] for c in floor_corners]))
        mom_c = ca.SX.zeros(3)
        for j in range(4):
            fc = fs[12 * i + 3 * j: 12 * i + 3 * j + 3]
            rc = ca.mtimes(Rr, ca.DM(corners_local[j]))  # corner about the reference sole centre
            pcw = pref[:, i] + rc
            F_tot += fc
            Mom += ca.cross(pcw - com, fc)
            mom_c += ca.cross(rc, fc)
            fric.append(ca.vertcat(mu_p * fc[2] - fc[0], mu_p * fc[2] + fc[0],
                                   mu_p * fc[2] - fc[1], mu_p * fc[2] + fc[1]))
        cop_mom.append(mom_c[0:2])
    # dynamics [in m g]: hdot_lin = m g F + m g_vec ; hdot_ang = m g * sum (p - c) x F
    g_vec = ca.DM([0, 0, -GRAVITY])
    dyn = ca.vertcat(hdot[0:3] / mg - F_tot - mass * g_vec / mg, hdot[3:6] / mg - Mom)
    Rb = quat_to_rot(q[3:7])
    cy_, sy_ = ca.cos(wyaw), ca.sin(wyaw)
    Rw = ca.vertcat(ca.horzcat(cy_, -sy_, 0), ca.horzcat(sy_, cy_, 0), ca.horzcat(0, 0, 1))
    tor = list(P.free_joints).index(robot.torso_yaw_joint)
    torso_i = 7 + tor
    knot_in = [dq, v, a, fs, qn, pref, Rref, wz, wyaw]
    knot_out = {
        "q": q, "dyn": dyn,
        "sole_err_l": sole_err[0], "sole_err_r": sole_err[1],
        "sole_vel_l": sole_vel[0], "sole_vel_r": sole_vel[1],
        "corner_z_l": corner_z[0], "corner_z_r": corner_z[1],
        "fric_l": ca.vertcat(*fric[:4]), "fric_r": ca.vertcat(*fric[4:]),
        "cop_l": cop_mom[0], "cop_r": cop_mom[1],
        "waist_h": q[2] - wz, "waist_rot": _rot_err(Rw, Rb),
        "torso": q[torso_i] - qn[torso_i],
    }
    names = list(knot_out)
    F_knot = ca.Function("knot", knot_in, [knot_out[n] for n in names],
                         ["dq", "v", "a", "f", "q_nom", "p_ref", "R_ref", "waist_z", "waist_yaw"], names)
    # ---------------- interval function
    dq1 = ca.SX.sym("dq1", nv)
    v1 = ca.SX.sym("v1", nv)
    qn1 = ca.SX.sym("q_nom1", nq)
    hs = ca.SX.sym("h")
    qa = twin.integrate_fn(qn, dq)
    qb = twin.integrate_fn(qn1, dq1)
    q_pred = twin.integrate_fn(qa, v * hs + a * hs ** 2 / 2)
    gap = ca.vertcat(_config_error(twin, q_pred, qb), v1 - (v + a * hs))
    F_int = ca.Function("interval", [dq, v, a, dq1, v1, qn, qn1, hs], [gap])

    # ---------------- decision variables
    blocks = [("dq", nv), ("v", nv), ("a", nv), ("f", 24)]
    x_parts, x_blocks, off_x = [], {}, 0
    Xs = {}
    for name, rows in blocks:
        X = ca.MX.sym(name, rows, K)
        Xs[name] = X
        x_parts.append(ca.vec(X))
        x_blocks[name] = (slice(off_x, off_x + rows * K), (rows, K))
        off_x += rows * K
    x = ca.vertcat(*x_parts)
    n_x = off_x

    # ---------------- parameters (numeric)
    pref_all = refs.sole_pos  # (2, K, 3)
    Rref_all = refs.sole_rot  # (2, K, 3, 3)
    PREF = ca.DM(np.concatenate([pref_all[0].T, pref_all[1].T], axis=0))  # (6, K)
    RREF = ca.DM(np.concatenate([np.array([R.reshape(-1, order="F") for R in Rref_all[i]]).T
                                 for i in range(2)], axis=0))  # (18, K)
    # casadi map with matrix-valued inputs (3x2) is awkward: flatten p_ref / R_ref into vectors
    pref_v = ca.SX.sym("p_ref_v", 6)
    Rref_v = ca.SX.sym("R_ref_v", 18)
    F_knot_v = ca.Function("knot_v", [dq, v, a, fs, qn, pref_v, Rref_v, wz, wyaw],
                           F_knot(dq, v, a, fs, qn, ca.reshape(pref_v, 3, 2), ca.reshape(Rref_v, 9, 2), wz, wyaw),
                           ["dq", "v", "a", "f", "q_nom", "p_ref", "R_ref", "waist_z", "waist_yaw"], names)
    mapped = F_knot_v.map(K)
    res = mapped(Xs["dq"], Xs["v"], Xs["a"], Xs["f"], ca.DM(q_nom), PREF, RREF,
                 ca.DM(refs.waist_z.reshape(1, -1)), ca.DM(refs.waist_yaw.reshape(1, -1)))
    R = dict(zip(names, res))
    int_map = F_int.map(K - 1)
    gaps = int_map(Xs["dq"][:, :-1], Xs["v"][:, :-1], Xs["a"][:, :-1], Xs["dq"][:, 1:], Xs["v"][:, 1:],
                   ca.DM(q_nom[:, :-1]), ca.DM(q_nom[:, 1:]), ca.DM(h.reshape(1, -1)))

    # ---------------- constraints
    contact = refs.contact  # (K, 2) kinematic contact at the knots (soles fixed)
    # Force contact of knot k: the contact state *inside* [t_k, t_k+1] (a_k acts there), so the
    # knot before a lift-off already balances on the support foot alone, and the landing knot
    # (start of double support) may load both feet. Last knot: its own contact.
    mid_t = np.append(0.5 * (P.knots[:-1] + P.knots[1:]), P.knots[-1])
    fcontact = np.array([[_inside_contact(P, tm, side) for side in FEET] for tm in mid_t])
    g_list, lbg, ubg, g_groups = [], [], [], {}
    n_g = 0

    def add(name, expr, lb, ub):
        nonlocal n_g
        n = expr.numel()
        if n == 0:
            return
        g_list.append(ca.vec(expr))
        lbg.append(np.broadcast_to(lb, (n,)).astype(float))
        ubg.append(np.broadcast_to(ub, (n,)).astype(float))
        if name in g_groups:
            raise AssertionError(name)
        g_groups[name] = slice(n_g, n_g + n)
        n_g += n

    def cols(expr, idx):
        return ca.horzcat(*[expr[:, int(i)] for i in idx]) if len(idx) else ca.MX(0, 1)

    add("integration", gaps, 0.0, 0.0)
    add("centroidal_dynamics", R["dyn"], 0.0, 0.0)
    landing = set(P.landing_knots)
    sup_l = [k for k in range(K) if contact[k, 0] and k not in landing_side(P, k, "left")]
    sup_r = [k for k in range(K) if contact[k, 1] and k not in landing_side(P, k, "right")]
    add("support_pose", ca.vertcat(ca.vec(cols(R["sole_err_l"], sup_l)), ca.vec(cols(R["sole_err_r"], sup_r))), 0.0, 0.0)
    land_exprs, landv_exprs = [], []
    for k, st in sorted(P.landing_knots.items()):
        tag = "l" if st.foot == "left" else "r"
        land_exprs.append(R[f"sole_err_{tag}"][:, k])
        landv_exprs.append(R[f"sole_vel_{tag}"][:, k])
    if land_exprs:
        add("landing_pose", ca.vertcat(*land_exprs), 0.0, 0.0)
        add("landing_velocity", ca.vertcat(*landv_exprs), 0.0, 0.0)
    fr = []
    for i, tag in enumerate("lr"):
        idx = [k for k in range(K) if fcontact[k, i]]
        fr.append(ca.vec(cols(R[f"fric_{tag}"], idx)))
    add("friction_cone", ca.vertcat(*fr), 0.0, np.inf)
    sw = []
    for i, tag in enumerate("lr"):
        idx = [k for k in range(K) if not contact[k, i]]
        sw.append(ca.vec(cols(R[f"corner_z_{tag}"], idx)))
    add("swing_above_floor", ca.vertcat(*sw), 0.0, np.inf)
    cl = []
    for k in P.mid_knots:
        for i, tag in enumerate("lr"):
            if not contact[k, i]:
                cl.append(R[f"sole_err_{tag}"][2, k] + refs.sole_pos[i, k, 2])
    if cl:
        add("swing_clearance", ca.vertcat(*cl), M.mid_clearance, np.inf)
    g = ca.vertcat(*g_list)

    # ---------------- bounds (named groups)
    bound_groups = {}
    lbx = np.full(n_x, -np.inf)
    ubx = np.full(n_x, np.inf)

    def xi(name, rows, knots_):
        sl, (nr, _) = x_blocks[name]
        return np.array([sl.start + k * nr + r for k in knots_ for r in rows], dtype=int)

    def bound(name, idx, lb, ub):
        lb = np.broadcast_to(lb, idx.shape).astype(float)
        ub = np.broadcast_to(ub, idx.shape).astype(float)
        bound_groups[name] = (idx, lb, ub)
        np.maximum.at(lbx, idx, lb)
        np.minimum.at(ubx, idx, ub)

    allk = range(K)
    jq = q_idx[7:] - 7  # indices into robot.q_lower (over q[7:])
    jv = v_idx[6:] - 6
    # joint positions: q_joint = q_nom + dq  ->  dq in [lower - q_nom, upper - q_nom]
    idx = xi("dq", range(6, nv), allk)
    lo = np.concatenate([robot.q_lower[jq] - q_nom[7:, k] for k in allk])
    hi = np.concatenate([robot.q_upper[jq] - q_nom[7:, k] for k in allk])
    bound("joint_position_limits", idx, lo, hi)
    knees = [list(q_idx).index(kq) for kq in robot.knee_q]
    for_k = []
    lo_k, hi_k = [], []
    for k in allk:
        for side, qi_ in enumerate(knees):
            r = qi_ - 1  # q row -> v row for joints (q has one extra entry: the quaternion)
            for_k.append(x_blocks["dq"][0].start + k * nv + r)
            if robot.knee_bend > 0:
                lo_k.append(robot.knee_straight[side] + robot.execution.theta_s - q_nom[qi_, k])
                hi_k.append(np.inf)
            else:
                lo_k.append(-np.inf)
                hi_k.append(robot.knee_straight[side] - robot.execution.theta_s - q_nom[qi_, k])
    bound("knee_margin", np.array(for_k, int), np.array(lo_k), np.array(hi_k))
    idx = xi("v", range(6, nv), allk)
    vm = np.tile(robot.v_max[jv], K)
    bound("joint_velocity_limits", idx, -vm, vm)
    fz = []
    for k in allk:
        for i in range(2):
            if fcontact[k, i]:
                fz += [x_blocks["f"][0].start + k * 24 + 12 * i + 3 * j + 2 for j in range(4)]
    bound("normal_force", np.array(fz, int), 0.0, np.inf)
    nf = []
    for k in allk:
        for i in range(2):
            if not fcontact[k, i]:
                nf += [x_blocks["f"][0].start + k * 24 + 12 * i + r for r in range(12)]
    if nf:
        bound("no_contact_force", np.array(nf, int), 0.0, 0.0)
    if P.rest_start:
        bound("rest_start", xi("v", range(nv), [0]), 0.0, 0.0)
    if P.rest_end:
        bound("rest_end", xi("v", range(nv), [K - 1]), 0.0, 0.0)

    # ---------------- costs (named terms x weights, trapezoid time weights)
    wk = np.zeros(K)
    wk[:-1] += h / 2
    wk[1:] += h / 2

    def term(expr, mask=None):
        w = wk if mask is None else wk * mask
        return ca.mtimes(ca.sum1(expr ** 2), ca.DM(w.reshape(-1, 1)))

    swing_l = (~contact[:, 0]).astype(float)
    swing_r = (~contact[:, 1]).astype(float)
    sup_lm = fcontact[:, 0].astype(float)
    sup_rm = fcontact[:, 1].astype(float)
    cost_terms = {
        "waist_height": W.waist_height * term(R["waist_h"]),
        "waist_orientation": W.waist_orientation * term(R["waist_rot"]),
        "swing_position": W.swing_position * (term(R["sole_err_l"][0:3, :], swing_l) + term(R["sole_err_r"][0:3, :], swing_r)),
        "swing_orientation": W.swing_orientation * (term(R["sole_err_l"][3:6, :], swing_l) + term(R["sole_err_r"][3:6, :], swing_r)),
        "upper_body": W.upper_body * term(R["torso"]),
        "acceleration": W.acceleration * term(Xs["a"]),
        "velocity": W.velocity * term(Xs["v"]),
        "force": W.force * term(Xs["f"]),
        "cop": W.cop * (term(R["cop_l"], sup_lm) + term(R["cop_r"], sup_rm)),
        "posture": W.posture * term(Xs["dq"]),
    }
    fcost = sum(cost_terms.values())

    # ---------------- warm start: nominal (dq = 0), zero v, a; weight shared by the feet
    x0 = np.zeros(n_x)
    F0 = np.zeros((24, K))
    for k in allk:
        nc = int(fcontact[k].sum())
        for i in range(2):
            if fcontact[k, i]:
                F0[12 * i + 2: 12 * i + 12: 3, k] = 1.0 / (4 * nc)
    x0[x_blocks["f"][0]] = F0.reshape(-1, order="F")
    x0 = np.clip(x0, lbx, ubx)

    nlp = Nlp(P, twin, q_idx, v_idx, x, lbx, ubx, x0, fcost, cost_terms, g,
              np.concatenate(lbg), np.concatenate(ubg), x_blocks, g_groups, bound_groups, q_nom, h,
              corners_local, 0.0, {"knot": F_knot_v, "interval": F_int})
    nlp.build_time = time.perf_counter() - t_build
    return nlp


def landing_side(problem: DanceProblem, k: int, side: str) -> set:
    """{k} if knot k is the landing knot of a STEP of ``side`` (its pose is the group
    ``landing_pose`` there, not ``support_pose``), else the empty set."""
    st = problem.landing_knots.get(k)
    return {k} if st is not None and st.foot == side else set()


def _inside_contact(problem: DanceProblem, t: float, side: str) -> bool:
    """Whether ``side`` is in contact at time t [s]: False strictly inside one of its STEPs."""
    return not any(st.foot == side and st.t0 < t < st.tf for st in problem.tasks.steps)
