"""Direct multiple-shooting transcription of a :class:`~ocp_dance.ocp.problem.DanceProblem`.

Reduced model: the root (free-flyer), the 12 leg joints and the torso yaw move (nq_r = 20,
nv_r = 19 on Talos); every other joint is frozen at ``problem.q_upper_ref``.

Decision variables (named blocks of rows of ``Z`` (n_z, K), ``x = vec(Z)`` knot-major):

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

Dynamics (group ``centroidal_dynamics``) are enforced at the knots with the twin's
``com_h_hdot_fn(q_k, v_k, a_k)``; the forces of knot k may load the feet in contact *inside*
[t_k, t_k+1] (where a_k acts), so the knot at a lift-off already balances on the support foot.
Forces act at the corners of the *reference* sole (the support pose constraints hold the
soles there). Costs are named terms (:data:`COST_TERMS`) weighted per knot by
``weight * dt_k`` (trapezoid), computed inside the per-knot function.

Constraint groups (``Nlp.g_groups``: name -> slice of g; ``Nlp.bound_groups``: name ->
(indices of x, lb, ub)) are listed in :data:`GROUPS`. Not in this slice: self-collision
(``margins.collision`` unused), optimised landing poses, a time-varying upper body.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..contact import equivalent_friction_radius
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
    "yaw_friction": "per loaded foot |yaw moment about the sole centre| <= yaw_friction mu f_z r_eq (>= 0) [m g m]",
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
        x_blocks: {name: (slice of the rows of one knot's z, (rows, K))}; x is knot-major.
        g_groups: {name: slice of g}.
        bound_groups: {name: (indices of x, lb, ub)}.
        q_nom: (nq_r, K) nominal reduced configurations.
        h: (K-1,) [s] interval lengths.
        corners: (4, 3) [m] force application points in the sole-centre frame (the sole
            rectangle shrunk by ``margins.cop``).
        functions: per-knot ``knot`` (z, par) and per-interval ``interval`` SX functions, and the
            assembled ``hess_lag`` / ``jac_g`` (casadi.nlpsol signatures).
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
        """(rows, K) values of the named block in a numeric x (n_x,) (x is knot-major)."""
        sl, (_, K) = self.x_blocks[name]
        return np.asarray(xval).reshape(K, -1).T[sl]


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


#: Cost terms (order of the per-knot weight parameters).
COST_TERMS = ("waist_height", "waist_orientation", "swing_position", "swing_orientation", "upper_body",
              "acceleration", "velocity", "force", "cop", "posture")
#: Knot residuals stacked (in this order) into the constraint residual r(z_k) (n_r,).
_CON_OUTPUTS = ("dyn", "sole_err_l", "sole_err_r", "sole_vel_l", "sole_vel_r", "corner_z_l", "corner_z_r",
                "fric_l", "fric_r", "yaw_l", "yaw_r")


def transcribe(problem: DanceProblem) -> Nlp:
    """Build the NLP of a DanceProblem (per-knot SX functions, ``map``-ped over the knots).

    The decision vector is knot-major: ``x = vec(Z)``, ``Z`` (n_z, K) with rows
    ``[dq; v; a; f]`` (n_z = 3 nv_r + 24). Besides ``f`` and ``g`` (MX graphs of the mapped
    functions), the Nlp holds the exact constraint Jacobian and Lagrangian Hessian assembled
    from per-knot / per-interval SX derivatives (``functions["jac_g"]``,
    ``functions["hess_lag"]``, in ``casadi.nlpsol``'s signatures), which avoids expanding
    the whole NLP.

    Returns:
        :class:`Nlp`.
    """
    t_build = time.perf_counter()
    robot = problem.robot
    P = problem
    W, M = P.weights, P.margins
    twin, q_idx, v_idx = CasadiTwin.reduced(robot.model, P.free_joints, P.q_upper_ref)
    nq, nv = twin.nq, twin.nv
    nz = 3 * nv + 24
    K = P.n_knots
    h = np.diff(P.knots)
    mass = twin.mass
    mg = mass * GRAVITY
    refs = P.refs
    q_nom = refs.q_nominal[:, q_idx].T.copy()  # (nq, K)
    nterm = len(COST_TERMS)

    # corners of the shrunk sole in the sole-centre frame (4, 3)
    L, Wd = robot.sole_size
    cx, cy = L / 2 - M.cop, Wd / 2 - M.cop
    corners_local = np.array([[cx, cy, 0], [cx, -cy, 0], [-cx, -cy, 0], [-cx, cy, 0]])
    full_x, full_y = L / 2, Wd / 2
    floor_corners = np.array([[full_x, full_y, 0], [full_x, -full_y, 0], [-full_x, -full_y, 0], [-full_x, full_y, 0]])

    # ---------------- per-knot SX function  F_knot(z (nz,), par (npar,))
    z = ca.SX.sym("z", nz)
    dq, v, a, fs = z[0:nv], z[nv:2 * nv], z[2 * nv:3 * nv], z[3 * nv:]
    npar = nq + 6 + 18 + 2 + nterm + 4
    par = ca.SX.sym("par", npar)
    qn = par[0:nq]
    pref = ca.reshape(par[nq:nq + 6], 3, 2)        # sole-centre reference positions [left, right]
    Rref = ca.reshape(par[nq + 6:nq + 24], 9, 2)   # sole reference rotations (column-major 3x3)
    wz, wyaw = par[nq + 24], par[nq + 25]
    wterm = par[nq + 26:nq + 26 + nterm]      # per-term weight x time weight [see Weights]
    masks = par[nq + 26 + nterm:]             # swing left/right, force-contact left/right (0/1)
    q = twin.integrate_fn(qn, dq)
    com, _hm, hdot = twin.com_h_hdot_fn(q, v, a)
    eps = ca.SX.sym("eps")
    q_eps = twin.integrate_fn(q, eps * v)

    sole_err, sole_vel, corner_z, fric, cop_mom, yawf = [], [], [], [], [], []
    # largest torsional friction moment of the sole under uniform pressure: mu f_z r_eq
    r_eq = equivalent_friction_radius(float(robot.sole_size[0]), float(robot.sole_size[1]))
    F_tot = ca.SX.zeros(3)
    Mom = ca.SX.zeros(3)
    mu_p = M.mu / math.sqrt(2.0)
    for i, side in enumerate(FEET):
        place = twin.frame_placement(robot.sole_frames[i])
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
        fz_foot = 0
        for j in range(4):
            fc = fs[12 * i + 3 * j: 12 * i + 3 * j + 3]
            rc = ca.mtimes(Rr, ca.DM(corners_local[j]))  # corner about the reference sole centre
            F_tot += fc
            Mom += ca.cross(pref[:, i] + rc - com, fc)
            mom_c += ca.cross(rc, fc)
            fz_foot += fc[2]
            fric.append(ca.vertcat(mu_p * fc[2] - fc[0], mu_p * fc[2] + fc[0],
                                   mu_p * fc[2] - fc[1], mu_p * fc[2] + fc[1]))
        cop_mom.append(mom_c[0:2])
        # yaw moment about the vertical through the sole centre (world z; soles flat in contact)
        lim = M.yaw_friction * M.mu * r_eq * fz_foot
        yawf.append(ca.vertcat(lim - mom_c[2], lim + mom_c[2]))
    # dynamics [in m g]: hdot_lin = m g F + m g_vec ; hdot_ang = m g * sum (p - c) x F
    dyn = ca.vertcat(hdot[0:3] / mg - F_tot - ca.DM([0, 0, -1.0]), hdot[3:6] / mg - Mom)
    Rb = quat_to_rot(q[3:7])
    cy_, sy_ = ca.cos(wyaw), ca.sin(wyaw)
    Rw = ca.vertcat(ca.horzcat(cy_, -sy_, 0), ca.horzcat(sy_, cy_, 0), ca.horzcat(0, 0, 1))
    torso_i = 7 + list(P.free_joints).index(robot.torso_yaw_joint)
    term_res = {
        "waist_height": q[2] - wz,
        "waist_orientation": _rot_err(Rw, Rb),
        "swing_position": ca.vertcat(sole_err[0][0:3], sole_err[1][0:3]),
        "swing_orientation": ca.vertcat(sole_err[0][3:6], sole_err[1][3:6]),
        "upper_body": q[torso_i] - qn[torso_i],
        "acceleration": a, "velocity": v, "force": fs,
        "cop": ca.vertcat(cop_mom[0], cop_mom[1]),
        "posture": dq,
    }
    # swing terms only on a swinging side, cop terms only on a loaded side
    ct = []
    for i, name in enumerate(COST_TERMS):
        r_ = term_res[name]
        if name in ("swing_position", "swing_orientation", "cop"):
            n2 = r_.numel() // 2
            m0 = 2 if name == "cop" else 0
            ct.append(wterm[i] * (ca.sumsqr(r_[:n2]) * masks[m0] + ca.sumsqr(r_[n2:]) * masks[m0 + 1]))
        else:
            ct.append(wterm[i] * ca.sumsqr(r_))
    ct = ca.vertcat(*ct)
    knot_out = {
        "q": q, "dyn": dyn,
        "sole_err_l": sole_err[0], "sole_err_r": sole_err[1],
        "sole_vel_l": sole_vel[0], "sole_vel_r": sole_vel[1],
        "corner_z_l": corner_z[0], "corner_z_r": corner_z[1],
        "fric_l": ca.vertcat(*fric[:4]), "fric_r": ca.vertcat(*fric[4:]),
        "yaw_l": yawf[0], "yaw_r": yawf[1],
        "cost_terms": ct,
    }
    names = list(knot_out)
    F_knot = ca.Function("knot", [z, par], [knot_out[n] for n in names], ["z", "par"], names)
    r_stack = ca.vertcat(*[knot_out[n] for n in _CON_OUTPUTS])
    n_r = r_stack.numel()
    row0 = {}
    o = 0
    for n in _CON_OUTPUTS:
        row0[n] = o
        o += knot_out[n].numel()
    sigma = ca.SX.sym("sigma")
    mu = ca.SX.sym("mu", n_r)
    lag_k = sigma * ca.sum1(ct) + ca.dot(mu, r_stack)
    H_knot = ca.Function("H_knot", [z, par, sigma, mu], [ca.hessian(lag_k, z)[0]])
    J_knot = ca.Function("J_knot", [z, par], [ca.jacobian(r_stack, z)])

    # ---------------- interval function  F_int(z_k, z_k+1, q_nom_k, q_nom_k+1, h)
    z1 = ca.SX.sym("z1", nz)
    qn0 = ca.SX.sym("q_nom0", nq)
    qn1 = ca.SX.sym("q_nom1", nq)
    hs = ca.SX.sym("h")
    qa = twin.integrate_fn(qn0, z[0:nv])
    qb = twin.integrate_fn(qn1, z1[0:nv])
    v0, a0, v1 = z[nv:2 * nv], z[2 * nv:3 * nv], z1[nv:2 * nv]
    q_pred = twin.integrate_fn(qa, v0 * hs + a0 * hs ** 2 / 2)
    gap = ca.vertcat(_config_error(twin, q_pred, qb), v1 - (v0 + a0 * hs))
    n_gap = gap.numel()
    F_int = ca.Function("interval", [z, z1, qn0, qn1, hs], [gap])
    zz = ca.vertcat(z, z1)
    nu = ca.SX.sym("nu", n_gap)
    H_int = ca.Function("H_int", [z, z1, qn0, qn1, hs, nu], [ca.hessian(ca.dot(nu, gap), zz)[0]])
    J_int = ca.Function("J_int", [z, z1, qn0, qn1, hs], [ca.jacobian(gap, zz)])

    # ---------------- decision variables (knot-major)
    x = ca.MX.sym("x", nz * K)
    Z = ca.reshape(x, nz, K)
    rows = {"dq": (0, nv), "v": (nv, 2 * nv), "a": (2 * nv, 3 * nv), "f": (3 * nv, nz)}
    x_blocks = {n: (slice(r0, r1), (r1 - r0, K)) for n, (r0, r1) in rows.items()}
    n_x = nz * K

    # ---------------- contact masks
    contact = refs.contact  # (K, 2) kinematic contact at the knots (soles fixed)
    # Force contact of knot k: the contact state *inside* [t_k, t_k+1] (a_k acts there), so the
    # knot before a lift-off already balances on the support foot alone, and the landing knot
    # (start of double support) may load both feet. Last knot: its own contact.
    mid_t = np.append(0.5 * (P.knots[:-1] + P.knots[1:]), P.knots[-1])
    fcontact = np.array([[_inside_contact(P, tm, side) for side in FEET] for tm in mid_t])

    # ---------------- parameters (numeric, per knot)
    wk = np.zeros(K)  # trapezoid time weights [s]
    wk[:-1] += h / 2
    wk[1:] += h / 2
    PAR = np.zeros((npar, K))
    PAR[0:nq] = q_nom
    PAR[nq:nq + 3] = refs.sole_pos[0].T
    PAR[nq + 3:nq + 6] = refs.sole_pos[1].T
    for i in range(2):
        PAR[nq + 6 + 9 * i:nq + 15 + 9 * i] = np.array([R.reshape(-1, order="F") for R in refs.sole_rot[i]]).T
    PAR[nq + 24] = refs.waist_z
    PAR[nq + 25] = refs.waist_yaw
    for i, name in enumerate(COST_TERMS):
        PAR[nq + 26 + i] = getattr(W, name) * wk
    PAR[-4] = ~contact[:, 0]
    PAR[-3] = ~contact[:, 1]
    PAR[-2] = fcontact[:, 0]
    PAR[-1] = fcontact[:, 1]
    PAR_DM = ca.DM(PAR)
    QN0, QN1, HH = ca.DM(q_nom[:, :-1]), ca.DM(q_nom[:, 1:]), ca.DM(h.reshape(1, -1))

    res = F_knot.map(K)(Z, PAR_DM)
    R = dict(zip(names, res))
    gaps = F_int.map(K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH)

    # ---------------- constraints, built on placeholders of the residuals (affine in them)
    Rs = ca.MX.sym("r", n_r, K)
    Gs = ca.MX.sym("gap", n_gap, K - 1)

    def out(name):
        return Rs[row0[name]:row0[name] + knot_out[name].numel(), :]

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
        g_groups[name] = slice(n_g, n_g + n)
        n_g += n

    def cols(expr, idx):
        return ca.horzcat(*[expr[:, int(i)] for i in idx]) if len(idx) else ca.MX(0, 1)

    add("integration", Gs, 0.0, 0.0)
    add("centroidal_dynamics", out("dyn"), 0.0, 0.0)
    sup_l = [k for k in range(K) if contact[k, 0] and k not in landing_side(P, k, "left")]
    sup_r = [k for k in range(K) if contact[k, 1] and k not in landing_side(P, k, "right")]
    add("support_pose", ca.vertcat(ca.vec(cols(out("sole_err_l"), sup_l)), ca.vec(cols(out("sole_err_r"), sup_r))),
        0.0, 0.0)
    land_exprs, landv_exprs = [], []
    for k, st in sorted(P.landing_knots.items()):
        tag = "l" if st.foot == "left" else "r"
        land_exprs.append(out(f"sole_err_{tag}")[:, k])
        landv_exprs.append(out(f"sole_vel_{tag}")[:, k])
    if land_exprs:
        add("landing_pose", ca.vertcat(*land_exprs), 0.0, 0.0)
        add("landing_velocity", ca.vertcat(*landv_exprs), 0.0, 0.0)
    add("friction_cone", ca.vertcat(*[ca.vec(cols(out(f"fric_{tag}"), [k for k in range(K) if fcontact[k, i]]))
                                      for i, tag in enumerate("lr")]), 0.0, np.inf)
    add("yaw_friction", ca.vertcat(*[ca.vec(cols(out(f"yaw_{tag}"), [k for k in range(K) if fcontact[k, i]]))
                                     for i, tag in enumerate("lr")]), 0.0, np.inf)
    add("swing_above_floor", ca.vertcat(*[ca.vec(cols(out(f"corner_z_{tag}"), [k for k in range(K) if not contact[k, i]]))
                                          for i, tag in enumerate("lr")]), 0.0, np.inf)
    cl = []
    for k in P.mid_knots:
        for i, tag in enumerate("lr"):
            if not contact[k, i]:
                cl.append(out(f"sole_err_{tag}")[2, k] + refs.sole_pos[i, k, 2])
    if cl:
        add("swing_clearance", ca.vertcat(*cl), M.mid_clearance, np.inf)
    g_ph = ca.vertcat(*g_list)
    vr, vg = ca.vec(Rs), ca.vec(Gs)
    S_R = ca.sparsify(ca.evalf(ca.jacobian(g_ph, vr)))
    S_G = ca.sparsify(ca.evalf(ca.jacobian(g_ph, vg)))
    g_const = np.asarray(ca.evalf(ca.substitute(g_ph, ca.vertcat(vr, vg), ca.DM.zeros(vr.numel() + vg.numel()))))
    g_const = ca.DM(g_const.reshape(-1))
    R_all = ca.vertcat(*[R[n] for n in _CON_OUTPUTS])
    g = ca.mtimes(S_R, ca.vec(R_all)) + ca.mtimes(S_G, ca.vec(gaps)) + g_const

    # ---------------- exact derivatives assembled from the per-knot / per-interval SX ones
    p_empty = ca.MX.sym("p", 0)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_g)
    MU = ca.reshape(ca.mtimes(S_R.T, lam_g), n_r, K)
    NU = ca.reshape(ca.mtimes(S_G.T, lam_g), n_gap, K - 1)
    Hk = ca.horzsplit(H_knot.map(K)(Z, PAR_DM, lam_f, MU), nz)
    Hi = ca.horzsplit(H_int.map(K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, NU), 2 * nz)
    O = ca.MX(nz, nz)
    H = ca.diagcat(*Hk)
    H += ca.diagcat(*[b[:nz, :nz] for b in Hi], O) + ca.diagcat(O, *[b[nz:, nz:] for b in Hi])
    upper = ca.diagcat(*[b[:nz, nz:] for b in Hi])  # block (k, k+1)
    n_up = nz * (K - 1)
    H += ca.vertcat(ca.horzcat(ca.MX(n_up, nz), upper), ca.MX(nz, n_x))
    hess_lag = ca.Function("nlp_hess_l", [x, p_empty, lam_f, lam_g], [ca.triu(H)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    Jk = ca.horzsplit(J_knot.map(K)(Z, PAR_DM), nz)
    Ji = ca.horzsplit(J_int.map(K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH), 2 * nz)
    n_gr = n_gap * (K - 1)
    J_gap = (ca.horzcat(ca.diagcat(*[b[:, :nz] for b in Ji]), ca.MX(n_gr, nz)) +
             ca.horzcat(ca.MX(n_gr, nz), ca.diagcat(*[b[:, nz:] for b in Ji])))
    Jg = ca.mtimes(S_R, ca.diagcat(*Jk)) + ca.mtimes(S_G, J_gap)
    jac_g = ca.Function("nlp_jac_g", [x, p_empty], [g, Jg], ["x", "p"], ["g", "jac_g_x"])

    # ---------------- bounds (named groups)
    bound_groups = {}
    lbx = np.full(n_x, -np.inf)
    ubx = np.full(n_x, np.inf)

    def xi(name, rows_, knots_):
        r0 = x_blocks[name][0].start
        return np.array([k * nz + r0 + r for k in knots_ for r in rows_], dtype=int)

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
    bound("joint_position_limits", xi("dq", range(6, nv), allk),
          np.concatenate([robot.q_lower[jq] - q_nom[7:, k] for k in allk]),
          np.concatenate([robot.q_upper[jq] - q_nom[7:, k] for k in allk]))
    knees = [list(q_idx).index(kq) for kq in robot.knee_q]
    for_k, lo_k, hi_k = [], [], []
    for k in allk:
        for side, qi_ in enumerate(knees):
            for_k.append(k * nz + qi_ - 1)  # q row -> dq row for joints (the quaternion has 4 q, 3 v)
            if robot.knee_bend > 0:
                lo_k.append(robot.knee_straight[side] + robot.execution.theta_s - q_nom[qi_, k])
                hi_k.append(np.inf)
            else:
                lo_k.append(-np.inf)
                hi_k.append(robot.knee_straight[side] - robot.execution.theta_s - q_nom[qi_, k])
    bound("knee_margin", np.array(for_k, int), np.array(lo_k), np.array(hi_k))
    vm = np.tile(robot.v_max[jv], K)
    bound("joint_velocity_limits", xi("v", range(6, nv), allk), -vm, vm)
    f0 = x_blocks["f"][0].start
    fz = [k * nz + f0 + 12 * i + 3 * j + 2 for k in allk for i in range(2) if fcontact[k, i] for j in range(4)]
    bound("normal_force", np.array(fz, int), 0.0, np.inf)
    nf = [k * nz + f0 + 12 * i + r for k in allk for i in range(2) if not fcontact[k, i] for r in range(12)]
    if nf:
        bound("no_contact_force", np.array(nf, int), 0.0, 0.0)
    if P.rest_start:
        bound("rest_start", xi("v", range(nv), [0]), 0.0, 0.0)
    if P.rest_end:
        bound("rest_end", xi("v", range(nv), [K - 1]), 0.0, 0.0)

    # ---------------- costs (named terms x weights, trapezoid time weights in the parameters)
    CT = R["cost_terms"]  # (nterm, K)
    cost_terms = {name: ca.sum2(CT[i, :]) for i, name in enumerate(COST_TERMS)}
    fcost = ca.sum1(ca.sum2(CT))

    # ---------------- warm start: nominal (dq = 0), zero v, a; weight shared by the feet
    x0 = np.zeros((nz, K))
    for k in allk:
        nc = int(fcontact[k].sum())
        for i in range(2):
            if fcontact[k, i]:
                x0[f0 + 12 * i + 2: f0 + 12 * i + 12: 3, k] = 1.0 / (4 * nc)
    x0 = np.clip(x0.reshape(-1, order="F"), lbx, ubx)

    nlp = Nlp(P, twin, q_idx, v_idx, x, lbx, ubx, x0, fcost, cost_terms, g,
              np.concatenate(lbg), np.concatenate(ubg), x_blocks, g_groups, bound_groups, q_nom, h,
              corners_local, 0.0, {"knot": F_knot, "interval": F_int, "hess_lag": hess_lag, "jac_g": jac_g})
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
