"""Direct multiple-shooting transcription of a :class:`~ocp_dance.ocp.problem.DanceProblem`.

Model: the root (free-flyer), the 12 leg joints and the torso yaw are optimised ("free",
nv_f = 19 on Talos); the upper-body joints that move in the retargeted trajectory are
"driven": their q, v, a at the knots are parameters from a C2 spline of that trajectory and
their motion enters the centroidal momentum; every other joint is frozen at
``problem.q_upper_ref``. The CasADi twin is built on the free + driven sub-model.

Decision variables (named blocks of rows of ``Z`` (n_z, K), ``x = vec(Z)`` knot-major):

* ``dq`` (nv_f, K): tangent offset of the free configuration around the nominal,
  ``q_k = integrate(q_nom_k, dq_k)``.
* ``v`` (nv_f, K) [m/s, rad/s], ``a`` (nv_f, K) [m/s^2, rad/s^2]: Pinocchio tangent
  velocity / acceleration at the knots.
* ``f`` (32, K) [in m g]: per foot [left, right] and sole corner, 4 non-negative weights of
  the edge rays of the inscribed friction pyramid (:func:`pyramid_rays`), so a corner force
  is ``rays @ lam`` (world axes, divided by the body weight m g) acting at the corner of the
  sole rectangle shrunk by ``margins.cop`` placed at the foot's stance pose ``s``. The
  friction cone and the positive normal force are then simple bounds ``lam >= 0``: unlike
  the 4 facet inequalities per corner, they stay linearly independent when a corner
  unloads (the apex of the pyramid), which keeps IPOPT's end game short.
* ``s`` (6, K) [m, m, rad]: planar stance pose (x, y, yaw) [left; right] of each foot: where
  it stands, or, while it swings, where it will land. ``s`` is held from knot to knot
  (group ``stance_hold``) except across a lift-off, so each STEP's landing pose is one
  variable with the ``landing`` costs to the dancer's (with ``problem.landing == "fixed"`` it is
  bounded to the dancer's): this is the paper's landing-position refinement, inside the NLP.

* ``j`` (6, K) [m/s^2, rad/s^2]: the root's acceleration increment ``h jerk`` on the interval
  that starts at the knot (scaled like ``a``).

Interpolant (group ``integration``), C2 in time on the manifold: on [t_k, t_k+1] with
h = t_k+1 - t_k, ``d(s) = v_k s + a_k s^2/2 + j_k s^3/6`` (:func:`c2_displacement`), with
``j_k = (a_k+1 - a_k) / h`` on the 1-dof joints (their acceleration is linear) and
``j_k = (block j) / h`` on the free-flyer::

    q(t_k + s) = integrate(q_k, d(s)),   q_k+1 = q(t_k + h),
    v_k+1 = dq/dt(t_k + h),   a_k+1 = d^2q/dt^2(t_k + h)

(q compared by a 19-dim error: position, vec(conj(quat) quat'), joints; on the free-flyer
dq/dt is the local twist of the interpolant and d^2q/dt^2 its time derivative, which are not
d'(h), d''(h) on SE(3); on the joints they are). Accelerations, hence the momentum rate and
the ZMP, are continuous, so the dynamics enforced at the knots hold between them up to the
interpolant's curvature; :func:`ocp_dance.ocp.solve.to_motion` samples this same interpolant
and the evaluator re-checks the dense output.

Dynamics (group ``centroidal_dynamics``) at every knot with the twin's
``com_h_hdot_fn(q_k, v_k, a_k)``. A knot's forces may load only the feet in contact on both
adjacent intervals: the ZMP is continuous, so at a lift-off and at a landing it must be in
the support foot; the weight moves between the feet inside double support. Support feet: pose and velocity at the first knot of each
contact, and at every contact knot the sole acceleration with a Baumgarte drift term
(``support_acceleration``): pose + velocity at every knot would be redundant with the cubic
interpolant (LICQ fails and IPOPT stalls), this set is not and holds the sole to < 0.1 mm. Self-collision between the legs: distances between the proxy
spheres of :func:`ocp_dance.robots.proxies.fit_leg_proxies` >= ``margins.collision`` on the
screened (knot, pair) set. Costs are named terms (:data:`COST_TERMS`) weighted per knot by
``weight * dt_k`` (trapezoid), computed inside the per-knot function.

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
from .problem import EMPHASIS, DanceProblem, emphasis_counts
from .twin import CasadiTwin, quat_to_rot

__all__ = ["COST_TERMS", "GROUPS", "Nlp", "screen_collision_pairs", "transcribe"]

GRAVITY = 9.81
#: [rad/s] natural frequency of the contact drift stabilisation of ``support_acceleration``.
BAUMGARTE_W = 10.0

#: Constraint groups and what they mean (units of their residuals).
GROUPS = {
    "integration": "C2 manifold integration gaps of q [m, rad], v [m/s, rad/s] and the root's a [m/s^2, rad/s^2]",
    "stance_hold": "stance pose s held from knot to knot except across a lift-off [m, rad]",
    "yaw_friction_midpoint": "yaw moment of the interpolant's state at each single-support interval's midpoint "
                             "about the support sole centre within yaw_friction mu f_z r_eq (>= 0) [m g m]",
    "zmp_midpoint": "ZMP of the interpolant at each single-support interval's midpoint inside the support sole "
                    "shrunk by margins.cop: f_z (c_x, c_y) - |R^T f_z (zmp - sole centre)| >= 0 [m g m]",
    "centroidal_dynamics": "sum of corner forces and their moments about the CoM minus the momentum rate [in m g, m g m]",
    "support_pose": "support soles at their stance pose s at the first knot of a contact [m, rad]",
    "support_velocity": "support soles at rest at the first knot of a contact [m/s, rad/s]",
    "support_acceleration": "support soles' acceleration + 2 w velocity + w^2 pose error = 0 at every contact "
                            "knot (w = BAUMGARTE_W) [m/s^2, rad/s^2]",
    "landing_pose": "swing sole at its landing pose s at a STEP's tf [m, rad]",
    "landing_velocity": "swing sole velocity zero at touch-down [m/s, rad/s]",
    "friction_cone": "corner forces in the inscribed friction pyramid: ray weights >= 0 (bounds) [m g]",
    "yaw_friction": "per loaded foot |yaw moment about the sole centre| <= yaw_friction mu f_z r_eq (>= 0) [m g m]",
    "swing_above_floor": "swing sole corners at z >= 0 [m]",
    "load_ramp": "a foot's normal force at most load_ramp_max m g, and in double support at least load_min m g, "
                 "times the fraction of min(load_ramp_s, the double support) elapsed since its force-free landing "
                 "knot / left until its force-free lift-off knot (capped at 1) [m g]",
    "squat_depth": "root drop from each SQUAT's t0 to its t1 (nearest knots) within margins.squat_depth of the "
                   "reference waist's drop there [m]",
    "landing_approach": "at the last swing knot before a landing, the sole within margins.approach_xy [m] and "
                        "approach_yaw [rad] of its landing pose (horizontal impact reduction, eq. 9)",
    "swing_clearance": "swing sole centre at z >= margins.swing_height x the reference path's height, and >= "
                       "margins.mid_clearance at t1 [m]",
    "self_collision": "leg proxy sphere distances >= margins.collision on the screened (knot, pair) set [m]",
    "no_contact_force": "zero force on a swinging foot (bounds) [m g]",
    "joint_torque_limits": "free joints' torques (inverse dynamics minus the corner forces' torques) within "
                           "1 - margins.torque of the URDF effort limits, at every knot: tau / ((1 - margin) effort) "
                           "in [-1, 1] [-]",
    "joint_position_limits": "URDF position limits (bounds) [rad]",
    "knee_margin": "knee flexion >= max(theta_s, margins.knee_bend x standing flexion) + margins.joint (bounds; "
                   "the margin covers the interpolant between knots) [rad]",
    "joint_velocity_limits": "URDF velocity limits times 1 - margins.velocity (bounds) [rad/s]",
    "initial_stance": "first knot's stance poses at the plan's (bounds) [m, rad]",
    "landing_fixed": "landing poses at the dancer's when problem.landing == 'fixed' (bounds) [m, rad]",
    "initial_state": "first knot's q, v, a at the previous window's (bounds)",
    "final_state": "last knot's q, v, a and stance poses at the next window's (bounds; a seam between windows "
                   "solved apart)",
    "last_jerk": "root acceleration increment (block j) of the last knot, which no interval uses, at zero (bounds)",
    "rest_start": "zero velocity and acceleration at the first knot (bounds: a C2 start from a held pose)",
    "rest_end": "zero root and torso velocity and acceleration at the last knot (bounds: a C2 stop into a held pose; the held soles stop the legs)",
}

#: Cost terms (order of the per-knot weight parameters).
COST_TERMS = ("waist_height", "waist_orientation", "swing_position", "swing_orientation", "upper_body",
              "acceleration", "velocity", "force", "cop", "posture", "landing", "landing_yaw")
#: Knot residuals stacked (in this order) into the constraint residual r(z_k) (n_r,).
_CON_OUTPUTS = ("dyn", "sole_err_l", "sole_err_r", "sole_vel_l", "sole_vel_r", "sole_acc_l", "sole_acc_r",
                "corner_z_l", "corner_z_r",
                "sole_z", "root_z", "yaw_l", "yaw_r", "tau")
#: Knot residuals whose curvature the Lagrangian's Hessian leaves out (the last of _CON_OUTPUTS).
_NO_CURVATURE = ("tau",)


@dataclass
class Nlp:
    """A transcribed NLP: CasADi symbols, bounds, named blocks and groups (no solver).

    Attributes:
        problem: the DanceProblem.
        twin: :class:`CasadiTwin` of the free + driven sub-model; ``q_idx`` (nq_t,),
            ``v_idx`` (nv_t,) its indices into the full q / v; ``tq_free``, ``tv_free`` the
            free entries and ``tq_drv``, ``tv_drv`` the driven ones (indices into the twin's
            q / v).
        x: MX (n_x,) decision vector; ``lbx``, ``ubx``, ``x0`` (n_x,) numpy.
        f: MX cost; ``cost_terms``: {name: MX} the weighted terms (sum = f).
        g: MX (n_g,) constraints; ``lbg``, ``ubg`` (n_g,).
        x_blocks: {name: (slice of the rows of one knot's z, (rows, K))}; x is knot-major.
        g_groups: {name: slice of g}; bound_groups: {name: (indices of x, lb, ub)}.
        q_nom: (nq_t, K) nominal twin configurations (driven entries: the spline's).
        vd, ad: (nv_t, K) driven parts of v and a (zero on the free rows).
        h: (K-1,) [s] interval lengths.
        corners: (4, 3) [m] force application points in the sole-centre frame (the sole
            rectangle shrunk by ``margins.cop``).
        proxies: the legs' :class:`~ocp_dance.robots.proxies.LegProxies` (or None);
            coll_pairs: (knot, pair) indices constrained by ``self_collision``.
        functions: per-knot ``knot`` (z, par) and per-interval ``interval`` SX functions, and
            the assembled ``hess_lag`` / ``jac_g`` (casadi.nlpsol signatures).
        par: (n_par, K) the per-knot parameters of ``functions["knot"]``; par_int
            (3 n_driven, K-1) the per-interval ones of ``functions["interval"]`` (the driven
            joints' q, v, a at the midpoints).
        build_time: [s].
    """

    problem: DanceProblem
    twin: CasadiTwin
    q_idx: np.ndarray
    v_idx: np.ndarray
    tq_free: np.ndarray
    tv_free: np.ndarray
    tq_drv: np.ndarray
    tv_drv: np.ndarray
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
    vd: np.ndarray
    ad: np.ndarray
    h: np.ndarray
    corners: np.ndarray
    proxies: object = None
    coll_pairs: tuple = ()
    build_time: float = 0.0
    codegen: bool = False
    functions: dict = field(default_factory=dict)
    par: np.ndarray | None = None
    par_int: np.ndarray | None = None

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


def _twin_split(problem: DanceProblem):
    """The free + driven twin and its index maps."""
    robot = problem.robot
    twin, q_idx, v_idx = CasadiTwin.reduced(robot.model, tuple(problem.free_joints) + tuple(problem.driven_joints),
                                            problem.q_upper_ref)
    model = twin.model
    tq_free, tv_free, tq_drv, tv_drv = list(range(7)), list(range(6)), [], []
    for j in range(2, model.njoints):
        jm = model.joints[j]
        qs, vs = list(range(jm.idx_q, jm.idx_q + jm.nq)), list(range(jm.idx_v, jm.idx_v + jm.nv))
        if model.names[j] in problem.free_joints:
            tq_free += qs
            tv_free += vs
        else:
            tq_drv += qs
            tv_drv += vs
    return twin, q_idx, v_idx, *(np.array(x, dtype=int) for x in (tq_free, tv_free, tq_drv, tv_drv))


def screen_collision_pairs(problem: DanceProblem, proxies, q_full: np.ndarray, screen: float | None = None,
                           per_link_pair: int = 2):
    """(knot, pair) indices to constrain: at each knot of the configurations q_full (K, nq),
    the ``per_link_pair`` closest sphere pairs of every (left link, right link) whose
    distance is below ``screen`` [m] (default ``problem.margins.collision_screen``).

    Neighbouring spheres of one link give nearly parallel constraint gradients; keeping them
    all makes the KKT matrix nearly singular (IPOPT then spends seconds per iteration in
    MUMPS). The pairs left out are re-checked after the solve (see
    :func:`ocp_dance.ocp.solve.solve`)."""
    import pinocchio as pin

    from ..robots.proxies import sphere_distances

    screen = problem.margins.collision_screen if screen is None else screen
    pairs = np.asarray(proxies.pairs, dtype=int).reshape(-1, 2)
    links = [(proxies.spheres[i].link, proxies.spheres[j].link) for i, j in pairs]
    groups: dict = {}
    for p_, lk in enumerate(links):
        groups.setdefault(lk, []).append(p_)
    groups = [np.array(v) for v in groups.values()]
    data = pin.Data(problem.robot.model)
    out = []
    for k in range(len(q_full)):
        d = sphere_distances(problem.robot, proxies, q_full[k], data=data)
        for g in groups:
            close = g[d[g] < screen]
            if len(close):
                out += [(k, int(p_)) for p_ in close[np.argsort(d[close])[:per_link_pair]]]
    return tuple(sorted(out))


def transcribe(problem: DanceProblem, coll_pairs=None, proxies=None, codegen: bool = False, progress=None) -> Nlp:
    """Build the NLP of a DanceProblem (per-knot SX functions, ``map``-ped over the knots).

    The decision vector is knot-major: ``x = vec(Z)``, ``Z`` (n_z, K) with rows
    ``[dq; v; a; f; s; j]`` (n_z = 3 nv_f + 44). Besides ``f`` and ``g`` (MX graphs of the mapped
    functions), the Nlp holds the exact constraint Jacobian and Lagrangian Hessian assembled
    from per-knot / per-interval SX derivatives (``functions["jac_g"]``,
    ``functions["hess_lag"]``, in ``casadi.nlpsol``'s signatures), which avoids expanding
    the whole NLP.

    Args:
        problem: the DanceProblem.
        coll_pairs: (knot, pair) indices constrained by ``self_collision``; default: screened
            on the IK nominal (:func:`screen_collision_pairs`).
        proxies: leg proxies; default :func:`ocp_dance.robots.proxies.fit_leg_proxies`.
        codegen: compile the per-knot / per-interval derivative functions to C
            (:func:`ocp_dance.ocp.codegen.compiled`, cached on disk; about 5x faster
            evaluations after a one-off compile of about a minute per robot and margins).

    Returns:
        :class:`Nlp`.
    """
    t_build = time.perf_counter()
    robot = problem.robot
    P = problem
    W, M = P.weights, P.margins
    if proxies is None:
        proxies = default_proxies(robot)
    kit = _kit(P, proxies, codegen, progress)
    (twin, q_idx, v_idx, tq_free, tv_free, tq_drv, tv_drv, nq_t, nv_t, nv, nd, nz, mass, mg, nterm, corners_local,
     o_par, npar, F_knot, names, knot_sizes, row0, n_r, F_int, n_gap, n_int, n_c, fns) = (
        kit[k] for k in ("twin", "q_idx", "v_idx", "tq_free", "tv_free", "tq_drv", "tv_drv", "nq_t", "nv_t", "nv",
                         "nd", "nz", "mass", "mg", "nterm", "corners_local", "o_par", "npar", "F_knot", "names",
                         "knot_sizes", "row0", "n_r", "F_int", "n_gap", "n_int", "n_c", "fns"))
    K = P.n_knots
    h = np.diff(P.knots)
    refs = P.refs
    q_nom = refs.q_nominal[:, q_idx].T.copy()  # (nq_t, K)
    if coll_pairs is None:
        coll_pairs = screen_collision_pairs(P, proxies, refs.q_nominal)
    if P.final is not None:  # a fixed last knot: its distances are constants
        coll_pairs = [(k, p_) for k, p_ in coll_pairs if k != K - 1]

    # ---------------- decision variables (knot-major)
    x = ca.MX.sym("x", nz * K)
    Z = ca.reshape(x, nz, K)
    rows = {"dq": (0, nv), "v": (nv, 2 * nv), "a": (2 * nv, 3 * nv), "f": (3 * nv, 3 * nv + 32),
            "s": (3 * nv + 32, 3 * nv + 38), "j": (3 * nv + 38, nz)}
    x_blocks = {n: (slice(r0, r1), (r1 - r0, K)) for n, (r0, r1) in rows.items()}
    n_x = nz * K

    # ---------------- contact masks
    contact = refs.contact  # (K, 2) kinematic contact at the knots (soles fixed)
    # force contact of a knot: the feet in contact on both adjacent intervals, so the ZMP
    # (continuous with a C2 interpolant) is in the support foot at a lift-off and at a landing
    mid_t = 0.5 * (P.knots[:-1] + P.knots[1:])
    inside = np.array([[_inside_contact(P, tm, side) for side in FEET] for tm in mid_t])
    fcontact = np.vstack([inside[:1], inside]) & np.vstack([inside, inside[-1:]])
    land_mask = np.zeros((K, 2))
    for k, st in P.landing_knots.items():
        land_mask[k, FEET.index(st.foot)] = 1.0

    # ---------------- parameters (numeric, per knot)
    wk = np.zeros(K)  # trapezoid time weights [s]
    wk[:-1] += h / 2
    wk[1:] += h / 2
    PAR = np.zeros((npar, K))

    def setp(name, val):
        a_, b_ = o_par[name]
        PAR[a_:b_] = val

    setp("qn", q_nom)
    setp("pref", np.vstack([refs.sole_pos[0].T, refs.sole_pos[1].T]))
    setp("Rref", np.vstack([np.array([R.reshape(-1, order="F") for R in refs.sole_rot[i]]).T for i in range(2)]))
    setp("wz", refs.waist_z)
    setp("wyaw", refs.waist_yaw)
    per_step = {"landing", "landing_yaw"}  # per STEP, not per second
    emph = emphasis_counts(P)
    setp("wterm", np.array([getattr(W, name) * (np.ones(K) if name in per_step else wk)
                            * EMPHASIS.get(name, 1.0) ** emph for name in COST_TERMS]))
    setp("masks", np.vstack([~contact[:, 0], ~contact[:, 1], fcontact[:, 0], fcontact[:, 1],
                             land_mask[:, 0], land_mask[:, 1]]).astype(float))
    setp("sref", refs.stance.reshape(K, 6).T)
    setp("vd", refs.driven_v.T)
    setp("ad", refs.driven_a.T)
    PAR_DM = ca.DM(PAR)
    QN0, QN1, HH = ca.DM(q_nom[:, :-1]), ca.DM(q_nom[:, 1:]), ca.DM(h.reshape(1, -1))
    PAR_INT = np.zeros((3 * nd, K - 1))  # the driven joints' q, v, a at the intervals' midpoints
    if nd:
        from .problem import upper_body_spline

        spl = upper_body_spline(P.upper)
        cols = [list(robot.upper_body_joints).index(j) for j in P.driven_joints]
        PAR_INT = np.vstack([spl(mid_t, nu_)[:, cols].T for nu_ in range(3)])
    PM = ca.DM(PAR_INT)

    res = _map(fns["knot"], K)(Z, PAR_DM)
    R = dict(zip(names, res))
    gaps = _map(fns["interval"], K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, PM)

    # ---------------- constraints, built on placeholders of the residuals (affine in them)
    Rs_ = ca.MX.sym("r", n_r, K)
    Gs = ca.MX.sym("gap", n_gap, K - 1)
    Xs = ca.MX.sym("xs", nz, K)  # placeholder of Z itself, for the rows linear in x

    def out(name):
        return Rs_[row0[name]:row0[name] + knot_sizes[name], :]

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

    add("integration", Gs[0:n_int, :], 0.0, 0.0)
    # stance hold: every interval and foot, except into the first knot strictly inside a swing
    hold_rows = []
    for k in range(K - 1):
        for i, side in enumerate(FEET):
            if contact[k, i] and not contact[k + 1, i]:
                continue  # lift-off: s jumps to the landing pose
            hold_rows.append(Gs[n_int + 3 * i:n_int + 3 * i + 3, k])
    if hold_rows:
        add("stance_hold", ca.vertcat(*hold_rows), 0.0, 0.0)
    single = [(k, i) for k in range(K - 1) for i in range(2) if inside[k, i] and not inside[k, 1 - i]]
    if single:
        add("zmp_midpoint", ca.vertcat(*[Gs[n_int + 6 + 4 * i:n_int + 10 + 4 * i, k] for k, i in single]), 0.0, np.inf)
        add("yaw_friction_midpoint", ca.vertcat(*[Gs[n_int + 14 + 2 * i:n_int + 16 + 2 * i, k] for k, i in single]),
            0.0, np.inf)
    add("centroidal_dynamics", out("dyn"), 0.0, 0.0)
    # contact: pose and velocity at the first knot of each contact run (at a landing knot the
    # groups landing_*), the stabilised sole acceleration at every contact knot; nothing that
    # the first knot's bounds already fix (a fixed initial state, a rest start)
    first_pose, first_vel, acc_k = ([], []), ([], []), ([], [])
    for i, side in enumerate(FEET):
        for k in range(K):
            if not contact[k, i]:
                continue
            if (k > 0 or (P.initial is None and not P.rest_start)) and not (k == K - 1 and P.final is not None):
                # (at a rest start, v = a = 0 and the first knot's support_pose already give
                # e = e' = e'' = 0: the Baumgarte row would repeat them; at a fixed last knot
                # the row is a constant)
                acc_k[i].append(k)
            if k > 0 and contact[k - 1, i]:
                continue
            if k in landing_side(P, k, side):
                continue  # landing_pose / landing_velocity below
            if P.initial is None:
                first_pose[i].append(k)
                if not (k == 0 and P.rest_start):
                    first_vel[i].append(k)
    add("support_pose", ca.vertcat(ca.vec(cols(out("sole_err_l"), first_pose[0])),
                                   ca.vec(cols(out("sole_err_r"), first_pose[1]))), 0.0, 0.0)
    add("support_velocity", ca.vertcat(ca.vec(cols(out("sole_vel_l"), first_vel[0])),
                                       ca.vec(cols(out("sole_vel_r"), first_vel[1]))), 0.0, 0.0)
    add("support_acceleration", ca.vertcat(ca.vec(cols(out("sole_acc_l"), acc_k[0])),
                                           ca.vec(cols(out("sole_acc_r"), acc_k[1]))), 0.0, 0.0)
    land_exprs, landv_exprs = [], []
    for k, st in sorted(P.landing_knots.items()):
        if (k == 0 and P.initial is not None) or (k == K - 1 and P.final is not None):
            continue  # fixed by the initial / final state
        tag = "l" if st.foot == "left" else "r"
        land_exprs.append(out(f"sole_err_{tag}")[:, k])
        landv_exprs.append(out(f"sole_vel_{tag}")[:, k])
    if land_exprs:
        add("landing_pose", ca.vertcat(*land_exprs), 0.0, 0.0)
        add("landing_velocity", ca.vertcat(*landv_exprs), 0.0, 0.0)
    # the paper's horizontal impact reduction (eq. 9) as rows: at the last swing knot before a
    # landing the sole is already above its landing spot, at its landing yaw; it comes down
    # vertically (a foot that lands while it still slides or turns skids on the floor)
    appr = []
    if math.isfinite(M.approach_xy) or math.isfinite(M.approach_yaw):
        for k, st in sorted(P.landing_knots.items()):
            i = FEET.index(st.foot)
            kb = k - 1
            if kb < 0 or contact[kb, i] or (kb == 0 and P.initial is not None):
                continue
            e = out(f"sole_err_{'lr'[i]}")[:, kb]
            appr.append(ca.vertcat(e[0], e[1], e[5]))
    if appr:
        tol = np.tile([M.approach_xy, M.approach_xy, M.approach_yaw], len(appr))
        add("landing_approach", ca.vertcat(*appr), -tol, tol)
    # load ramps: a foot's normal force rises from zero after its landing and falls to zero
    # before its lift-off over a time, not within one knot interval (a plan that keeps the ZMP
    # under the leaving foot to the last knot of a double support and then moves it across
    # leaves execution a load step it cannot follow: the leaving foot is still loaded when it
    # lifts and the new support, barely loaded, skids)
    # (a foot's normal force [m g] is the sum of its 16 ray weights: every ray's z is 1)
    fr0 = x_blocks["f"][0].start
    ramp_rows, ramp_lb, ramp_ub = [], [], []
    for i in range(2):
        for k, lo_, hi_ in load_ramp_bounds(P, fcontact, i):
            ramp_rows.append(ca.sum1(Xs[fr0 + 16 * i:fr0 + 16 * i + 16, k]))
            ramp_lb.append(lo_)
            ramp_ub.append(hi_)
    if ramp_rows:
        add("load_ramp", ca.vertcat(*ramp_rows), np.array(ramp_lb), np.array(ramp_ub))
    # squat depth: the root drops from a SQUAT's t0 to its t1 by the reference's drop (the task
    # model's, eq. 5: the dancer's scaled d1), within margins.squat_depth, at the nearest knots
    # (the waist is at rest there in the reference, so a knot 20 ms off changes the drop by
    # well under a millimetre)
    sq_rows = []
    if math.isfinite(M.squat_depth):
        tk = P.knots
        for sqt in P.tasks.squats:
            if sqt.t0 < tk[0] - 1e-9 or sqt.t1 > tk[-1] + 1e-9:
                continue
            k0, k1 = int(np.argmin(abs(tk - sqt.t0))), int(np.argmin(abs(tk - sqt.t1)))
            if k1 <= k0:
                continue
            drop_ref = float(refs.waist_z[k0] - refs.waist_z[k1])
            sq_rows.append(out("root_z")[0, k0] - out("root_z")[0, k1] - drop_ref)
    if sq_rows:
        add("squat_depth", ca.vertcat(*sq_rows), -M.squat_depth, M.squat_depth)
    add("yaw_friction", ca.vertcat(*[ca.vec(cols(out(f"yaw_{tag}"), [k for k in range(K) if fcontact[k, i]]))
                                     for i, tag in enumerate("lr")]), 0.0, np.inf)
    add("joint_torque_limits", out("tau"), -1.0, 1.0)
    add("swing_above_floor", ca.vertcat(*[ca.vec(cols(out(f"corner_z_{tag}"), [k for k in range(K) if not contact[k, i]]))
                                          for i, tag in enumerate("lr")]), 0.0, np.inf)
    cl, cl_lb = [], []
    mids = set(P.mid_knots)
    for k in range(K):
        for i in range(2):
            if contact[k, i]:
                continue
            lo = min(M.swing_height + EMPHASIS["swing_height"] * emph[k], 0.9) * float(refs.sole_pos[i][k, 2])
            if k in mids:
                lo = max(lo, M.mid_clearance)
            if lo > 0:
                cl.append(out("sole_z")[i, k])
                cl_lb.append(lo)
    if cl:
        add("swing_clearance", ca.vertcat(*cl), np.array(cl_lb), np.inf)
    kc = sorted({k for k, _ in coll_pairs})
    Kc = len(kc)
    Cs = ca.MX.sym("coll", n_c, max(Kc, 1))
    if coll_pairs:
        col_of = {k: c for c, k in enumerate(kc)}
        add("self_collision", ca.vertcat(*[Cs[p_, col_of[k]] for k, p_ in coll_pairs]), M.collision, np.inf)
    g_ph = ca.vertcat(*g_list)
    vr, vg, vc = ca.vec(Rs_), ca.vec(Gs), ca.vec(Cs)
    S_R = ca.sparsify(ca.evalf(ca.jacobian(g_ph, vr)))
    S_G = ca.sparsify(ca.evalf(ca.jacobian(g_ph, vg)))
    S_C = ca.sparsify(ca.evalf(ca.jacobian(g_ph, vc)))
    vx = ca.vec(Xs)
    S_X = ca.sparsify(ca.evalf(ca.jacobian(g_ph, vx)))
    allv = ca.vertcat(vr, vg, vc, vx)
    g_const = np.asarray(ca.Function("g_const", [allv], [g_ph])(ca.DM.zeros(allv.numel())))
    g_const = ca.DM(g_const.reshape(-1))
    R_all = ca.vertcat(*[R[n] for n in _CON_OUTPUTS])
    g = ca.mtimes(S_R, ca.vec(R_all)) + ca.mtimes(S_G, ca.vec(gaps)) + ca.mtimes(S_X, x) + g_const
    PAR_C = ca.DM(PAR[:, kc]) if Kc else None
    ZC = ca.horzcat(*[Z[:, k] for k in kc]) if Kc else None
    E = None  # knot-block selection (nz Kc, n_x) of the collision knots
    if Kc:
        rr = np.arange(nz * Kc)
        cc = np.concatenate([np.arange(k * nz, (k + 1) * nz) for k in kc])
        E = ca.DM(ca.Sparsity.triplet(nz * Kc, n_x, rr.tolist(), cc.tolist()), 1.0)
    if Kc:
        g = g + ca.mtimes(S_C, ca.vec(_map(fns["C_coll"], Kc)(ZC, PAR_C)))

    # ---------------- exact derivatives assembled from the per-knot / per-interval SX ones
    p_empty = ca.MX.sym("p", 0)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_g)
    MU = ca.reshape(ca.mtimes(S_R.T, lam_g), n_r, K)
    NU = ca.reshape(ca.mtimes(S_G.T, lam_g), n_gap, K - 1)
    Hk = ca.horzsplit(_map(fns["H_knot"], K)(Z, PAR_DM, lam_f, MU), nz)
    if Kc:
        MUC = ca.reshape(ca.mtimes(S_C.T, lam_g), n_c, Kc)
        Hc = ca.horzsplit(_map(fns["H_coll"], Kc)(ZC, PAR_C, MUC), nz)
        for c, k in enumerate(kc):
            Hk[k] = Hk[k] + Hc[c]
    Hi = ca.horzsplit(_map(fns["H_int"], K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, PM, NU), 2 * nz)
    O = ca.MX(nz, nz)
    H = ca.diagcat(*Hk)
    H += ca.diagcat(*[b[:nz, :nz] for b in Hi], O) + ca.diagcat(O, *[b[nz:, nz:] for b in Hi])
    upper = ca.diagcat(*[b[:nz, nz:] for b in Hi])  # block (k, k+1)
    n_up = nz * (K - 1)
    H += ca.vertcat(ca.horzcat(ca.MX(n_up, nz), upper), ca.MX(nz, n_x))
    hess_lag = ca.Function("nlp_hess_l", [x, p_empty, lam_f, lam_g], [ca.triu(H)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    Jk = ca.horzsplit(_map(fns["J_knot"], K)(Z, PAR_DM), nz)
    Ji = ca.horzsplit(_map(fns["J_int"], K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, PM), 2 * nz)
    n_gr = n_gap * (K - 1)
    J_gap = (ca.horzcat(ca.diagcat(*[b[:, :nz] for b in Ji]), ca.MX(n_gr, nz)) +
             ca.horzcat(ca.MX(n_gr, nz), ca.diagcat(*[b[:, nz:] for b in Ji])))
    Jg = ca.mtimes(S_R, ca.diagcat(*Jk)) + ca.mtimes(S_G, J_gap) + S_X
    if Kc:
        Jc = ca.horzsplit(_map(fns["J_coll"], Kc)(ZC, PAR_C), nz)
        Jg = Jg + ca.mtimes(S_C, ca.mtimes(ca.diagcat(*Jc), E))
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
    fq = q_idx[tq_free[7:]] - 7  # indices into robot.q_lower (over q[7:]) of the free joints
    fv = v_idx[tv_free[6:]] - 6
    qn_free = q_nom[tq_free[7:]]  # (nj, K)
    bound("joint_position_limits", xi("dq", range(6, nv), allk),
          np.concatenate([robot.q_lower[fq] + M.joint - qn_free[:, k] for k in allk]),
          np.concatenate([robot.q_upper[fq] - M.joint - qn_free[:, k] for k in allk]))
    free_q_full = list(q_idx[tq_free])
    for_k, lo_k, hi_k = [], [], []
    for k in allk:
        flex_min = knee_flexion_min(robot, M, EMPHASIS["knee_bend"] * emph[k])
        for side, kq in enumerate(robot.knee_q):
            r_ = free_q_full.index(kq) - 1  # q row -> dq row (the quaternion has 4 q, 3 v)
            for_k.append(k * nz + r_)
            qnk = q_nom[tq_free[r_ + 1], k]
            if robot.knee_bend > 0:
                lo_k.append(robot.knee_straight[side] + flex_min[side] - qnk)
                hi_k.append(np.inf)
            else:
                lo_k.append(-np.inf)
                hi_k.append(robot.knee_straight[side] - flex_min[side] - qnk)
    bound("knee_margin", np.array(for_k, int), np.array(lo_k), np.array(hi_k))
    vm = np.tile(robot.v_max[fv] * (1.0 - M.velocity), K)
    bound("joint_velocity_limits", xi("v", range(6, nv), allk), -vm, vm)
    f0 = x_blocks["f"][0].start
    fz = [k * nz + f0 + 16 * i + r for k in allk for i in range(2) if fcontact[k, i] for r in range(16)]
    bound("friction_cone", np.array(fz, int), 0.0, np.inf)
    nf = [k * nz + f0 + 16 * i + r for k in allk for i in range(2) if not fcontact[k, i] for r in range(16)]
    if nf:
        bound("no_contact_force", np.array(nf, int), 0.0, 0.0)
    s0 = x_blocks["s"][0].start
    if P.initial is not None:
        import pinocchio as pin

        qi = P.initial.q[q_idx]
        dq0 = pin.difference(twin.model, q_nom[:, 0], qi)[tv_free]
        vi = P.initial.v[v_idx][tv_free]
        ai = P.initial.a[v_idx][tv_free]
        bound("initial_state", np.concatenate([xi("dq", range(nv), [0]), xi("v", range(nv), [0]), xi("a", range(nv), [0]),
                                               xi("s", range(6), [0])]),
              np.concatenate([dq0, vi, ai, np.asarray(P.initial.stance, float).reshape(-1)]),
              np.concatenate([dq0, vi, ai, np.asarray(P.initial.stance, float).reshape(-1)]))
    else:
        bound("initial_stance", xi("s", range(6), [0]), refs.stance[0].reshape(-1), refs.stance[0].reshape(-1))
        if P.rest_start:
            bound("rest_start", np.concatenate([xi("v", range(nv), [0]), xi("a", range(nv), [0])]), 0.0, 0.0)
    bound("last_jerk", xi("j", range(6), [K - 1]), 0.0, 0.0)
    if P.final is not None:
        import pinocchio as pin

        qf = P.final.q[q_idx]
        xf = np.concatenate([pin.difference(twin.model, q_nom[:, K - 1], qf)[tv_free], P.final.v[v_idx][tv_free],
                             P.final.a[v_idx][tv_free], np.asarray(P.final.stance, float).reshape(-1)])
        bound("final_state", np.concatenate([xi("dq", range(nv), [K - 1]), xi("v", range(nv), [K - 1]),
                                             xi("a", range(nv), [K - 1]), xi("s", range(6), [K - 1])]), xf, xf)
    if P.landing == "fixed" and P.landing_knots:
        idx, val = [], []
        for k, st in P.landing_knots.items():
            i = FEET.index(st.foot)
            idx += [k * nz + s0 + 3 * i + r for r in range(3)]
            val += list(refs.stance[k, i])
        bound("landing_fixed", np.array(idx, int), np.array(val), np.array(val))
    if P.rest_end:
        # root and torso only: with both soles held (the Baumgarte rows up to the last knot)
        # the legs come to rest with them, and bounding the leg rows too would repeat, in the
        # soles' 12 directions, what the contact rows already fix (IPOPT then stalls, its
        # multipliers unbounded: measured on the one-step problem and the dance's last window)
        legs = set(robot.leg_joints[FEET[0]]) | set(robot.leg_joints[FEET[1]])
        tm = twin.model
        body = [r for r, tv in enumerate(tv_free)
                if not any(tm.names[j] in legs and tm.joints[j].idx_v <= tv < tm.joints[j].idx_v + tm.joints[j].nv
                           for j in range(1, tm.njoints))]
        bound("rest_end", np.concatenate([xi("v", body, [K - 1]), xi("a", body, [K - 1])]), 0.0, 0.0)

    # ---------------- costs (named terms x weights, trapezoid time weights in the parameters)
    CT = R["cost_terms"]  # (nterm, K)
    cost_terms = {name: ca.sum2(CT[i, :]) for i, name in enumerate(COST_TERMS)}
    fcost = ca.sum1(ca.sum2(CT))
    grad_f = ca.Function("nlp_grad_f", [x, p_empty], [fcost, ca.vec(_map(fns["G_knot"], K)(Z, PAR_DM))],
                         ["x", "p"], ["f", "grad_f_x"])

    # ---------------- warm start: nominal (dq = 0), zero v and a (finite differences of the
    # nominal were tried: a worse start, its accelerations are not balanced), the weight
    # shared by the loaded feet, the plan's stances
    x0 = np.zeros((nz, K))
    for k in allk:
        nc = int(fcontact[k].sum())
        for i in range(2):
            if fcontact[k, i]:
                x0[f0 + 16 * i: f0 + 16 * i + 16, k] = 1.0 / (16 * nc)
    x0[s0:s0 + 6] = refs.stance.reshape(K, 6).T
    x0 = np.clip(x0.reshape(-1, order="F"), lbx, ubx)

    vd = np.zeros((nv_t, K))
    ad = np.zeros((nv_t, K))
    vd[tv_drv] = refs.driven_v.T
    ad[tv_drv] = refs.driven_a.T
    nlp = Nlp(P, twin, q_idx, v_idx, tq_free, tv_free, tq_drv, tv_drv, x, lbx, ubx, x0, fcost, cost_terms, g,
              np.concatenate(lbg), np.concatenate(ubg), x_blocks, g_groups, bound_groups, q_nom, vd, ad, h,
              corners_local, proxies, tuple(coll_pairs), 0.0, bool(codegen),
              {"knot": F_knot, "interval": F_int, "hess_lag": hess_lag, "jac_g": jac_g, "grad_f": grad_f,
               "collision": kit["C_fun"]}, PAR, PAR_INT)
    nlp.build_time = time.perf_counter() - t_build
    return nlp


def _free_joint_torques(twin, robot, P, q, v_t, a_t, corner_forces, mg):
    """(n_free_joints,) torques of the free non-root joints over ``(1 - margins.torque)`` times
    their URDF effort limits: the twin's inverse dynamics (Pinocchio's ``rnea(q, v, a)[6:]``)
    minus the torques of the corner forces on the joints that support each foot,
    ``z_j . ((p_c - o_j) x f_c)`` (joint world axis z_j, origin o_j)."""
    tm = twin.model
    tau_all = twin._joint_torques(q, v_t, a_t)
    oR, op = twin._forward_kinematics(q)
    foot_joint = [tm.frames[tm.getFrameId(f)].parentJoint for f in robot.sole_frames]
    rows = []
    for j in range(2, tm.njoints):
        name = tm.names[j]
        if name not in P.free_joints:
            continue
        zj = ca.mtimes(oR[j], ca.DM(twin._joints[j].axis))
        tj = tau_all[j - 2]
        for i in range(2):
            if j in tm.supports[foot_joint[i]]:
                for pc, fc in corner_forces[i]:
                    tj = tj - mg * ca.dot(zj, ca.cross(pc - op[j], fc))
        eff = float(robot.model.effortLimit[robot.model.joints[robot.model.getJointId(name)].idx_v])
        rows.append(tj / ((1.0 - P.margins.torque) * eff))
    return ca.vertcat(*rows)


def _compile_all(fns: dict, progress=None) -> dict:
    """The derivative functions compiled to C (:func:`ocp_dance.ocp.codegen.compiled`), on
    :func:`threads` threads at once: the compilers run outside the GIL, so a first compile
    for a robot costs about its largest function's time instead of their sum. ``progress``
    (callable(str) or None) hears one line per function actually compiled and a summary."""
    from concurrent.futures import ThreadPoolExecutor

    from .codegen import compile_stats, compiled, kill_running

    say = progress or (lambda s_: None)
    t0 = time.perf_counter()

    def size(f) -> int:  # the largest first: the last compile to start is a small one
        try:
            return int(f.n_instructions())
        except Exception:  # noqa: BLE001 - not an SXFunction
            return 0

    order = sorted(fns, key=lambda n: -size(fns[n]))
    pool = ThreadPoolExecutor(max_workers=max(1, threads()))
    try:
        futures = {n: pool.submit(compiled, fns[n], progress=say) for n in order}
        out = {n: futures[n].result() for n in fns}
    except BaseException:  # Ctrl-C: the compilers run in their own sessions, stop them too
        pool.shutdown(wait=False, cancel_futures=True)
        kill_running()
        raise
    pool.shutdown()
    st = compile_stats()
    built = [n for n in fns if st.get(n, {}).get("compile_s")]
    if built:
        say(f"derivatives: {len(built)} of {len(fns)} functions compiled to C in {time.perf_counter() - t0:.0f} s "
            f"on {max(1, threads())} thread(s) (cached for the next runs)")
    return out


def threads() -> int:
    """Threads of the per-knot evaluations: ``OCP_DANCE_THREADS`` if set, else the CPUs this
    process may use (at most 8)."""
    import os

    from ..util import env_count

    n = env_count("OCP_DANCE_THREADS")
    if n is not None:
        return n
    try:
        return max(1, min(8, len(os.sched_getaffinity(0))))
    except AttributeError:  # not on Linux
        return max(1, min(8, os.cpu_count() or 1))


def _map(f: ca.Function, n: int) -> ca.Function:
    """``f`` mapped over n knots / intervals, on :func:`threads` threads (the evaluations are
    independent; on 2 cores they took half of an iteration's time on one)."""
    nt = min(threads(), n)
    return f.map(n, "thread", nt) if nt > 1 else f.map(n)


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


def _inside_contact(problem: DanceProblem, t: float, side: str) -> bool:
    """Whether ``side`` is in contact at time t [s]: False strictly inside one of its STEPs."""
    return not any(st.foot == side and st.t0 < t < st.tf for st in problem.tasks.steps)


_PROXIES: dict = {}


def default_proxies(robot):
    """:func:`~ocp_dance.robots.proxies.fit_leg_proxies` of a robot, fitted once per process
    (about 1 s each; the windows of a dance and the collision rounds share them, and with
    them the cached per-knot functions of :func:`_kit`, whose key holds the proxies' id)."""
    from ..robots.proxies import fit_leg_proxies

    key = (robot.name, str(robot.urdf))
    if key not in _PROXIES:
        _PROXIES[key] = fit_leg_proxies(robot)
    return _PROXIES[key]


#: Per-knot functions of a (robot, joint sets, frozen joints, margins, proxies, codegen):
#: built (and compiled) once, shared by the windows of a dance and the collision rounds.
_KITS: dict = {}


def _kit(P: DanceProblem, proxies, codegen: bool, progress=None) -> dict:
    """The per-knot and per-interval SX functions and their layout (cached, see _KITS)."""
    robot = P.robot
    # the frozen joints' values only: the free and driven entries of q_upper_ref (the window's
    # first upper-body pose) do not enter the functions, and keying on them rebuilt (and
    # re-hashed) every function for every window, 3-4 s each on the default dance
    moving = np.zeros(robot.nq, bool)
    moving[:7] = True
    for name in tuple(P.free_joints) + tuple(P.driven_joints):
        jm = robot.model.joints[robot.model.getJointId(name)]
        moving[jm.idx_q:jm.idx_q + jm.nq] = True
    frozen = np.where(moving, 0.0, P.q_upper_ref)
    key = (robot.name, str(robot.urdf), tuple(P.free_joints), tuple(P.driven_joints), frozen.tobytes(),
           P.margins, robot.contact, tuple(map(float, robot.sole_size)), id(proxies), bool(codegen))
    if key in _KITS:
        return _KITS[key]
    M = P.margins
    twin, q_idx, v_idx, tq_free, tv_free, tq_drv, tv_drv = _twin_split(P)
    nq_t, nv_t = twin.nq, twin.nv
    nv = len(tv_free)
    nd = len(tv_drv)
    nz = 3 * nv + 44
    mass = twin.mass
    mg = mass * GRAVITY
    nterm = len(COST_TERMS)
    Pv = np.zeros((nv_t, nv))
    Pv[tv_free, np.arange(nv)] = 1.0
    Pd = np.zeros((nv_t, nd))
    Pd[tv_drv, np.arange(nd)] = 1.0
    Pv, Pd = ca.DM(Pv), ca.DM(Pd)
    # corners of the shrunk sole in the sole-centre frame (4, 3)
    L, Wd = robot.sole_size
    cx, cy = L / 2 - M.cop, Wd / 2 - M.cop
    corners_local = np.array([[cx, cy, 0], [cx, -cy, 0], [-cx, -cy, 0], [-cx, cy, 0]])
    full_x, full_y = L / 2, Wd / 2
    floor_corners = np.array([[full_x, full_y, 0], [full_x, -full_y, 0], [-full_x, -full_y, 0], [-full_x, full_y, 0]])

    # ---------------- per-knot SX function  F_knot(z (nz,), par (npar,))
    z = ca.SX.sym("z", nz)
    dq, v, a, fs, sp = z[0:nv], z[nv:2 * nv], z[2 * nv:3 * nv], z[3 * nv:3 * nv + 32], z[3 * nv + 32:]
    o_par = {}
    sizes = (("qn", nq_t), ("pref", 6), ("Rref", 18), ("wz", 1), ("wyaw", 1), ("wterm", nterm), ("masks", 6),
             ("sref", 6), ("vd", nd), ("ad", nd))
    o = 0
    for name, n in sizes:
        o_par[name] = (o, o + n)
        o += n
    npar = o
    par = ca.SX.sym("par", npar)

    def pp(name):
        a_, b_ = o_par[name]
        return par[a_:b_]

    qn = pp("qn")
    pref = ca.reshape(pp("pref"), 3, 2)        # swing sole-centre reference positions [left, right]
    Rref = ca.reshape(pp("Rref"), 9, 2)        # swing sole reference rotations (column-major 3x3)
    wz, wyaw = pp("wz")[0], pp("wyaw")[0]
    wterm = pp("wterm")                        # per-term weight x time weight [see Weights]
    masks = pp("masks")                        # swing l/r, force-contact l/r, landing l/r (0/1)
    sref = pp("sref")
    v_t = ca.mtimes(Pv, v) + ca.mtimes(Pd, pp("vd"))
    a_t = ca.mtimes(Pv, a) + ca.mtimes(Pd, pp("ad"))
    q = twin.integrate_fn(qn, ca.mtimes(Pv, dq))
    com, _hm, hdot = twin.com_h_hdot_fn(q, v_t, a_t)
    eps = ca.SX.sym("eps")
    q_eps = twin.integrate_fn(q, eps * v_t + eps ** 2 / 2 * a_t)  # the motion through q_k

    sole_sup, sole_swing, sole_vel, sole_acc, corner_z, sole_z, cop_mom, yawf = [], [], [], [], [], [], [], []
    corner_forces: tuple[list, list] = ([], [])  # per foot: (world point, force [in m g]) of each corner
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
        sole_sup.append(ca.vertcat(pc - ps, _rot_err(Rs, Rf)))
        Rr = ca.reshape(Rref[:, i], 3, 3)
        sole_swing.append(ca.vertcat(pc - pref[:, i], _rot_err(Rr, Rf)))
        sole_z.append(pc[2])
        pe, Re = place(q_eps)
        pce = pe + ca.mtimes(Re, off)
        lin = ca.jacobian(pce, eps)
        dR = ca.reshape(ca.jacobian(ca.reshape(Re, 9, 1), eps), 3, 3)
        om = _vee(ca.mtimes(dR, Re.T))
        vel_i = ca.substitute(ca.vertcat(lin, om), eps, 0)
        sole_vel.append(vel_i)
        wb = BAUMGARTE_W
        # Baumgarte on e = sole_sup itself (position in world axes, orientation error in the
        # stance frame; Rs constant in contact): e'' + 2 w e' + w^2 e with e', e'' the exact
        # time derivatives of e along the knot's motion. (World-axis angular rates against the
        # stance-frame error would turn the roll/pitch damping negative for a stance yaw
        # beyond ±90 deg: the soles of a dancer facing backwards tilted exponentially.)
        e_eps = ca.vertcat(pce - ps, _rot_err(Rs, Re))
        de = ca.jacobian(e_eps, eps)
        dde = ca.jacobian(de, eps)
        sole_acc.append(ca.substitute(dde + 2 * wb * de, eps, 0) + wb ** 2 * sole_sup[-1])
        corner_z.append(ca.vertcat(*[(pc + ca.mtimes(Rf, ca.DM(c)))[2] for c in floor_corners]))
        mom_c = ca.SX.zeros(3)
        fz_foot = 0
        for j in range(4):
            fc = ca.mtimes(rays, fs[16 * i + 4 * j: 16 * i + 4 * j + 4])
            rc = ca.mtimes(Rs, ca.DM(corners_local[j]))  # corner about the stance sole centre
            corner_forces[i].append((ps + rc, fc))
            F_tot += fc
            Mom += ca.cross(ps + rc - com, fc)
            mom_c += ca.cross(rc, fc)
            fz_foot += fc[2]
        cop_mom.append(mom_c[0:2])
        # yaw moment about the vertical through the sole centre (world z; soles flat in contact)
        lim = M.yaw_friction * mu_f * r_eq * fz_foot
        yawf.append(ca.vertcat(lim - mom_c[2], lim + mom_c[2]))
    # dynamics [in m g]: hdot_lin = m g F + m g_vec ; hdot_ang = m g * sum (p - c) x F
    dyn = ca.vertcat(hdot[0:3] / mg - F_tot - ca.DM([0, 0, -1.0]), hdot[3:6] / mg - Mom)
    tau_rows = _free_joint_torques(twin, robot, P, q, v_t, a_t, corner_forces, mg)
    # self-collision between the legs' proxy spheres: a function of its own over every pair
    # (independent of the screening, so compiled once per robot), applied only at the knots
    # that have screened pairs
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
    coll = ca.vertcat(*coll) if coll else ca.SX(0, 1)
    Rb = quat_to_rot(q[3:7])
    Rw = _rz(wyaw)
    torso_i = 7 + [twin.model.names[j] for j in range(2, twin.model.njoints)].index(robot.torso_yaw_joint)
    term_res = {
        "waist_height": q[2] - wz,
        "waist_orientation": _rot_err(Rw, Rb),
        "swing_position": ca.vertcat(sole_swing[0][0:3], sole_swing[1][0:3]),
        "swing_orientation": ca.vertcat(sole_swing[0][3:6], sole_swing[1][3:6]),
        "upper_body": q[torso_i] - qn[torso_i],
        "acceleration": a, "velocity": v, "force": fs,
        "cop": ca.vertcat(cop_mom[0], cop_mom[1]),
        "posture": dq,
        "landing": ca.vertcat(sp[0:2] - sref[0:2], sp[3:5] - sref[3:5]),
        "landing_yaw": ca.vertcat(sp[2] - sref[2], sp[5] - sref[5]),
    }
    # swing terms only on a swinging side, cop terms only on a loaded side, landing terms
    # only at a landing knot of that side
    mask_of = {"swing_position": 0, "swing_orientation": 0, "cop": 2, "landing": 4, "landing_yaw": 4}
    ct = []
    for i, name in enumerate(COST_TERMS):
        r_ = term_res[name]
        if name in mask_of:
            n2 = r_.numel() // 2
            m0 = mask_of[name]
            ct.append(wterm[i] * (ca.sumsqr(r_[:n2]) * masks[m0] + ca.sumsqr(r_[n2:]) * masks[m0 + 1]))
        else:
            ct.append(wterm[i] * ca.sumsqr(r_))
    ct = ca.vertcat(*ct)
    knot_out = {
        "q": q, "dyn": dyn,
        "sole_err_l": sole_sup[0], "sole_err_r": sole_sup[1],
        "sole_vel_l": sole_vel[0], "sole_vel_r": sole_vel[1],
        "sole_acc_l": sole_acc[0], "sole_acc_r": sole_acc[1],
        "corner_z_l": corner_z[0], "corner_z_r": corner_z[1],
        "sole_z": ca.vertcat(*sole_z),
        "root_z": q[2],
        "yaw_l": yawf[0], "yaw_r": yawf[1],
        "tau": tau_rows,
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
    # the Hessian leaves out the joint_torque_limits rows' curvature: inequalities that bind only
    # on the heaviest moments of a dance (their multipliers are zero elsewhere), and the second
    # derivatives of whole-body inverse dynamics would dominate the per-knot Hessian
    n_h = row0[_NO_CURVATURE[0]]
    lag_k = sigma * ca.sum1(ct) + ca.dot(mu[:n_h], r_stack[:n_h])
    H_knot = ca.Function("H_knot", [z, par, sigma, mu], [ca.hessian(lag_k, z)[0]])
    J_knot = ca.Function("J_knot", [z, par], [ca.jacobian(r_stack, z)])
    G_knot = ca.Function("G_knot", [z, par], [ca.gradient(ca.sum1(ct), z)])
    n_c = coll.numel()
    C_fun = ca.Function("C_coll", [z, par], [coll])
    muc = ca.SX.sym("muc", n_c)
    H_coll = ca.Function("H_coll", [z, par, muc], [ca.hessian(ca.dot(muc, coll), z)[0]])
    J_coll = ca.Function("J_coll", [z, par], [ca.jacobian(coll, z)])

    # ---------------- interval function  F_int(z_k, z_k+1, q_nom_k, q_nom_k+1, h)
    z1 = ca.SX.sym("z1", nz)
    qn0 = ca.SX.sym("q_nom0", nq_t)
    qn1 = ca.SX.sym("q_nom1", nq_t)
    hs = ca.SX.sym("h")
    qa = twin.integrate_fn(qn0, ca.mtimes(Pv, z[0:nv]))
    qb = twin.integrate_fn(qn1, ca.mtimes(Pv, z1[0:nv]))
    v0, a0, v1, a1 = z[nv:2 * nv], z[2 * nv:3 * nv], z1[nv:2 * nv], z1[2 * nv:3 * nv]
    jr = z[3 * nv + 38:3 * nv + 44]  # the root's acceleration increment h jerk on this interval
    q_pred = twin.integrate_fn(qa, ca.mtimes(Pv, c2_displacement(v0, a0, a1, hs, hs, jr)))
    ce = _config_error(q_pred, qb)
    err = ca.vertcat(*[ce[int(r)] for r in tv_free])
    hold = z1[3 * nv + 32:3 * nv + 38] - z[3 * nv + 32:3 * nv + 38]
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
    acc_end = ca.substitute(ca.jacobian(tw_s, s_in), s_in, hs)
    vel_end = ca.vertcat(tw_end, (v0 + hs * (a0 + a1) / 2)[6:])
    # the ZMP at the interval's midpoint, from the interpolant's own state there (driven joints:
    # the spline's q, v, a, parameters ``pm``), in the support sole shrunk by margins.cop (rows
    # used on single-support intervals): the dynamics hold at the knots only, and between them
    # the ZMP of a fast dance drifts from the knots' CoP by up to 2 cm (measured on mct_dance)
    pm = ca.SX.sym("pm", 3 * nd)
    sm = hs / 2
    jj = (a1 - a0) / hs
    Pqd = np.zeros((nq_t, nd))
    Pqd[tq_drv, np.arange(nd)] = 1.0
    Pqd = ca.DM(Pqd)
    q_m = twin.integrate_fn(qa, ca.mtimes(Pv, c2_displacement(v0, a0, a1, hs, sm, jr)))
    q_m = q_m + ca.mtimes(Pqd, pm[0:nd] - ca.mtimes(Pqd.T, q_m))
    v_m = (ca.mtimes(Pv, ca.vertcat(ca.substitute(tw_s, s_in, sm), (v0 + a0 * sm + jj * sm ** 2 / 2)[6:])) +
           ca.mtimes(Pd, pm[nd:2 * nd]))
    a_m = (ca.mtimes(Pv, ca.vertcat(ca.substitute(ca.jacobian(tw_s, s_in), s_in, sm), (a0 + jj * sm)[6:])) +
           ca.mtimes(Pd, pm[2 * nd:3 * nd]))
    com_m, _hm_m, hd_m = twin.com_h_hdot_fn(q_m, v_m, a_m)
    f_m = hd_m[0:3] / mg + ca.DM([0, 0, 1.0])  # contact force [in m g]
    zmp_mid, yaw_mid = [], []
    for i in range(2):
        sxy, syaw = z[3 * nv + 32 + 3 * i:3 * nv + 34 + 3 * i], z[3 * nv + 34 + 3 * i]
        n_s = hd_m[3:6] / mg + ca.cross(com_m - ca.vertcat(sxy, 0), f_m)  # moment about the sole centre
        rx, ry = -n_s[1], n_s[0]  # f_z (zmp - sole centre), world axes
        cs, sn = ca.cos(syaw), ca.sin(syaw)
        u, w = cs * rx + sn * ry, -sn * rx + cs * ry
        zmp_mid.append(ca.vertcat(cx * f_m[2] - u, cx * f_m[2] + u, cy * f_m[2] - w, cy * f_m[2] + w))
        lim_m = M.yaw_friction * mu_f * r_eq * f_m[2]
        yaw_mid.append(ca.vertcat(lim_m - n_s[2], lim_m + n_s[2]))
    core = ca.vertcat(err, v1 - vel_end, a1[0:6] - acc_end, hold)
    gap = ca.vertcat(core, *zmp_mid, *yaw_mid)
    n_gap = gap.numel()
    n_int = 2 * nv + 6
    F_int = ca.Function("interval", [z, z1, qn0, qn1, hs, pm], [gap])
    zz = ca.vertcat(z, z1)
    nu = ca.SX.sym("nu", n_gap)
    # the Lagrangian's Hessian leaves out the zmp_midpoint rows' curvature: inequalities that
    # bind only where the ZMP nears a sole edge between the knots (their multipliers are
    # zero elsewhere), and their second derivatives (whole-body dynamics over two knots)
    # made an iteration 4.6x dearer and the compile 3x longer, measured on a 1.5-s window
    H_int = ca.Function("H_int", [z, z1, qn0, qn1, hs, pm, nu],
                        [ca.hessian(ca.dot(nu[0:core.numel()], core), zz)[0]])
    J_int = ca.Function("J_int", [z, z1, qn0, qn1, hs, pm], [ca.jacobian(gap, zz)])

    # the derivative functions, compiled to C when asked (cached on disk; values identical)
    fns = {"H_knot": H_knot, "J_knot": J_knot, "G_knot": G_knot, "H_int": H_int, "J_int": J_int,
           "C_coll": C_fun, "H_coll": H_coll, "J_coll": J_coll,
           # the value functions too: IPOPT evaluates them for g and f, and again inside
           # jac_g and grad_f (whose first outputs are g and f); interpreted, they were about
           # 45 % of the evaluation time. Their derivatives are never taken (the NLP's are
           # the functions above), so an external, which has none, serves.
           "knot": F_knot, "interval": F_int}
    if codegen:
        fns = _compile_all(fns, progress)
    knot_sizes = {n: knot_out[n].numel() for n in names}
    kit = dict(locals())
    kit["proxies_ref"] = proxies  # keeps id(proxies) alive while cached
    if len(_KITS) > 8:
        _KITS.clear()
    _KITS[key] = kit
    return kit
