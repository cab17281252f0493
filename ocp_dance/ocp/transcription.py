"""Direct multiple-shooting transcription of a :class:`~ocp_dance.ocp.problem.DanceProblem`: the assembly.

The transcription is three parts:

* the **layout** (:mod:`ocp_dance.ocp.layout`): the named blocks of one knot's decision values
  and parameters;
* the **terms** (:mod:`ocp_dance.ocp.terms`): the stage contexts (the symbolic quantities of a
  knot and of an interval), the cost terms, the constraint groups (name, residual on a stage
  context, where they apply, bounds with units) and the bound groups;
* the **assembly** (this module): the per-knot / per-interval functions stacked from the terms
  (compiled to C, cached), the groups' rows turned into sparse selections of the stages'
  residuals, g, the exact Jacobian and Lagrangian Hessian, the bounds and the warm start.

A new constraint group is one :class:`~ocp_dance.ocp.terms.Group` (see ``tests/test_terms.py``).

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
  the edge rays of the inscribed friction pyramid (:func:`~ocp_dance.ocp.terms.pyramid_rays`), so a corner force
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
h = t_k+1 - t_k, ``d(s) = v_k s + a_k s^2/2 + j_k s^3/6`` (:func:`~ocp_dance.ocp.terms.c2_displacement`), with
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
screened (knot, pair) set. Costs are named terms (:data:`~ocp_dance.ocp.terms.COSTS`) weighted per knot by
``weight * dt_k`` (trapezoid), computed inside the per-knot function.

Constraint groups (``Nlp.g_groups``: name -> slice of g; ``Nlp.bound_groups``: name ->
(indices of x, lb, ub)) are listed in :data:`~ocp_dance.ocp.terms.GROUPS`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..tasks.model import FEET
from .layout import FEET_RAYS, knot_layout, param_layout
from .problem import EMPHASIS, DanceProblem, emphasis_counts
from .terms import (BOUNDS, CONSTRAINTS, COST_TERMS, COSTS, INTERVAL_RESIDUALS, KNOT_RESIDUALS, Residual, Rows,
                    Schedule, Static, collision_distances, cost_rows, inside_contact, interval_context, knot_context)
from .twin import CasadiTwin

__all__ = ["Nlp", "screen_collision_pairs", "transcribe"]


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
        groups: the constraint groups transcribed (:data:`~ocp_dance.ocp.terms.CONSTRAINTS`
            unless others were given), kept for a re-transcription.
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
    groups: tuple = CONSTRAINTS

    def block(self, xval: np.ndarray, name: str) -> np.ndarray:
        """(rows, K) values of the named block in a numeric x (n_x,) (x is knot-major)."""
        sl, (_, K) = self.x_blocks[name]
        return np.asarray(xval).reshape(K, -1).T[sl]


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


def transcribe(problem: DanceProblem, coll_pairs=None, proxies=None, codegen: bool = False, progress=None,
               groups=CONSTRAINTS) -> Nlp:
    """Build the NLP of a DanceProblem (per-knot SX functions, ``map``-ped over the knots).

    The decision vector is knot-major: ``x = vec(Z)``, ``Z`` (n_z, K) with the rows of
    :func:`~ocp_dance.ocp.layout.knot_layout` (``[dq; v; a; f; s; j]``, n_z = 3 nv_f + 44).
    Besides ``f`` and ``g`` (MX graphs of the mapped functions), the Nlp holds the exact
    constraint Jacobian and Lagrangian Hessian assembled from per-knot / per-interval SX
    derivatives (``functions["jac_g"]``, ``functions["hess_lag"]``, in ``casadi.nlpsol``'s
    signatures), which avoids expanding the whole NLP.

    Args:
        problem: the DanceProblem.
        coll_pairs: (knot, pair) indices constrained by ``self_collision``; default: screened
            on the IK nominal (:func:`screen_collision_pairs`).
        proxies: leg proxies; default :func:`ocp_dance.robots.proxies.fit_leg_proxies`.
        codegen: compile the per-knot / per-interval derivative functions to C
            (:func:`ocp_dance.ocp.codegen.compiled`, cached on disk; about 5x faster
            evaluations after a one-off compile of about a minute per robot and margins).
        groups: the constraint groups (:data:`~ocp_dance.ocp.terms.CONSTRAINTS`, in the order
            of their rows in g); a new :class:`~ocp_dance.ocp.terms.Group` passed here is
            transcribed like the others.

    Returns:
        :class:`Nlp`.
    """
    t_build = time.perf_counter()
    P = problem
    if proxies is None:
        proxies = default_proxies(P.robot)
    kit = _kit(P, proxies, codegen, progress, groups)
    L, fns, nv, nd = kit.layout, kit.fns, kit.nv, kit.nd
    nz = L.size
    K = P.n_knots
    h = np.diff(P.knots)
    refs = P.refs
    q_nom = refs.q_nominal[:, kit.q_idx].T.copy()  # (nq_t, K)
    if coll_pairs is None:
        coll_pairs = screen_collision_pairs(P, proxies, refs.q_nominal)
    if P.final is not None:  # a fixed last knot: its distances are constants
        coll_pairs = [(k, p_) for k, p_ in coll_pairs if k != K - 1]

    # ---------------- decision variables (knot-major)
    x = ca.MX.sym("x", nz * K)
    Z = ca.reshape(x, nz, K)
    x_blocks = L.x_blocks(K)
    n_x = nz * K

    # ---------------- contact schedule
    contact = refs.contact  # (K, 2) kinematic contact at the knots (soles fixed)
    # force contact of a knot: the feet in contact on both adjacent intervals, so the ZMP
    # (continuous with a C2 interpolant) is in the support foot at a lift-off and at a landing
    mid_t = 0.5 * (P.knots[:-1] + P.knots[1:])
    inside = np.array([[inside_contact(P, tm, side) for side in FEET] for tm in mid_t])
    fcontact = np.vstack([inside[:1], inside]) & np.vstack([inside, inside[-1:]])
    land_mask = np.zeros((K, 2))
    for k, st in P.landing_knots.items():
        land_mask[k, FEET.index(st.foot)] = 1.0
    emph = emphasis_counts(P)
    S = Schedule(P, P.knots, h, mid_t, contact, inside, fcontact,
                 [(k, i) for k in range(K - 1) for i in range(2) if inside[k, i] and not inside[k, 1 - i]],
                 emph, L, nv, tuple(coll_pairs), kit.twin, kit.q_idx, kit.v_idx, kit.tq_free, kit.tv_free, q_nom,
                 dict(kit.sizes))

    # ---------------- parameters (numeric, per knot)
    wk = np.zeros(K)  # trapezoid time weights [s]
    wk[:-1] += h / 2
    wk[1:] += h / 2
    PAR = np.zeros((kit.params.size, K))
    W = P.weights

    def setp(name, val):
        PAR[kit.params.sl(name)] = val

    setp("qn", q_nom)
    setp("pref", np.vstack([refs.sole_pos[0].T, refs.sole_pos[1].T]))
    setp("Rref", np.vstack([np.array([R.reshape(-1, order="F") for R in refs.sole_rot[i]]).T for i in range(2)]))
    setp("wz", refs.waist_z)
    setp("wyaw", refs.waist_yaw)
    setp("wterm", np.array([getattr(W, c.name) * (np.ones(K) if c.per_step else wk)
                            * EMPHASIS.get(c.name, 1.0) ** emph for c in COSTS]))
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
        cols = [list(P.robot.upper_body_joints).index(j) for j in P.driven_joints]
        PAR_INT = np.vstack([spl(mid_t, nu_)[:, cols].T for nu_ in range(3)])
    PM = ca.DM(PAR_INT)

    res = _map(fns["knot"], K)(Z, PAR_DM)
    R = dict(zip(kit.names, res))
    gaps = _map(fns["interval"], K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, PM)

    # ---------------- constraint groups -> g = S_R r + S_G gaps + S_C c + S_X x + const
    kc = sorted({k for k, _ in coll_pairs})
    Kc = len(kc)
    col_of = {k: c for c, k in enumerate(kc)}
    n_r, n_gap, n_c = kit.n_r, kit.n_gap, kit.n_c
    trip = {src: ([], [], []) for src in ("knot", "interval", "collision", "x")}
    lbg, ubg, const, g_groups = [], [], [], {}
    n_g = 0
    for grp in groups:
        rows = Rows()
        grp.where(S, rows)
        if not len(rows):
            continue
        for i_row, terms_ in enumerate(rows.terms):
            for src, k, r, coef in terms_:
                s_ = grp.sources[src]
                if isinstance(s_, Residual):
                    stage, col = s_.stage, k * (n_r if s_.stage == "knot" else n_gap) + kit.row0[s_.name] + r
                elif s_ == "x":
                    stage, col = "x", k * nz + r
                else:
                    stage, col = "collision", col_of[k] * n_c + r
                t_ = trip[stage]
                t_[0].append(n_g + i_row)
                t_[1].append(col)
                t_[2].append(coef)
        g_groups[grp.name] = slice(n_g, n_g + len(rows))
        n_g += len(rows)
        lbg += rows.lb
        ubg += rows.ub
        const += rows.const
    n_col = {"knot": n_r * K, "interval": n_gap * (K - 1), "collision": n_c * max(Kc, 1), "x": n_x}
    S_R, S_G, S_C, S_X = (_sparse(n_g, n_col[s_], *trip[s_]) for s_ in ("knot", "interval", "collision", "x"))
    g_const = ca.DM(np.asarray(const, float))
    R_all = ca.vertcat(*[R[r.name] for r in kit.knot_residuals])
    g = ca.mtimes(S_R, ca.vec(R_all)) + ca.mtimes(S_G, ca.vec(gaps)) + ca.mtimes(S_X, x) + g_const
    PAR_C = ca.DM(PAR[:, kc]) if Kc else None
    ZC = ca.horzcat(*[Z[:, k] for k in kc]) if Kc else None
    if Kc:
        g = g + ca.mtimes(S_C, ca.vec(_map(fns["C_coll"], Kc)(ZC, PAR_C)))

    # ---------------- exact derivatives assembled from the per-knot / per-interval SX ones
    # Their nonzeros are a constant linear map of the mapped functions' nonzeros (sums of
    # blocks, the groups' selections and coefficients): a few gathers per evaluation
    # (block splits, diagonal concatenations and sparse sums cost about 0.3 ms per knot
    # of MX work per Hessian and 0.2 ms per Jacobian, more than the compiled blocks).
    p_empty = ca.MX.sym("p", 0)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_g)
    MU = ca.reshape(ca.mtimes(S_R.T, lam_g), n_r, K)
    NU = ca.reshape(ca.mtimes(S_G.T, lam_g), n_gap, K - 1)
    kn, ki = np.arange(K), np.arange(K - 1)
    h_parts = [(fns["H_knot"], kn, kn), (fns["H_int"], ki, ki)]
    h_vals = [_map(fns["H_knot"], K)(Z, PAR_DM, lam_f, MU),
              _map(fns["H_int"], K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, PM, NU)]
    j_parts = [(fns["J_knot"], kn, trip["knot"], n_r), (fns["J_int"], ki, trip["interval"], n_gap)]
    j_vals = [_map(fns["J_knot"], K)(Z, PAR_DM), _map(fns["J_int"], K - 1)(Z[:, :-1], Z[:, 1:], QN0, QN1, HH, PM)]
    if Kc:
        MUC = ca.reshape(ca.mtimes(S_C.T, lam_g), n_c, Kc)
        kc_ = np.asarray(kc, int)
        h_parts.append((fns["H_coll"], np.arange(Kc), kc_))
        h_vals.append(_map(fns["H_coll"], Kc)(ZC, PAR_C, MUC))
        j_parts.append((fns["J_coll"], kc_, trip["collision"], n_c))
        j_vals.append(_map(fns["J_coll"], Kc)(ZC, PAR_C))
    H = _hessian_assembly(n_x, nz, h_parts, [_nonzeros(v) for v in h_vals])
    hess_lag = ca.Function("nlp_hess_l", [x, p_empty, lam_f, lam_g], [H],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    Jg = _jacobian_assembly(n_g, n_x, nz, j_parts, trip["x"], [_nonzeros(v) for v in j_vals] + [ca.DM(1.0)])
    jac_g = ca.Function("nlp_jac_g", [x, p_empty], [g, Jg], ["x", "p"], ["g", "jac_g_x"])

    # ---------------- bounds (named groups)
    bound_groups = {}
    lbx = np.full(n_x, -np.inf)
    ubx = np.full(n_x, np.inf)
    for bg in BOUNDS:
        got = bg.where(S)
        if got is None:
            continue
        idx, lb, ub = got
        idx = np.asarray(idx, int)
        lb = np.broadcast_to(lb, idx.shape).astype(float)
        ub = np.broadcast_to(ub, idx.shape).astype(float)
        bound_groups[bg.name] = (idx, lb, ub)
        np.maximum.at(lbx, idx, lb)
        np.minimum.at(ubx, idx, ub)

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
    f0, s0 = L.start("f"), L.start("s")
    for k in range(K):
        nc = int(fcontact[k].sum())
        for i in range(2):
            if fcontact[k, i]:
                x0[f0 + FEET_RAYS * i: f0 + FEET_RAYS * (i + 1), k] = 1.0 / (FEET_RAYS * nc)
    x0[s0:s0 + 6] = refs.stance.reshape(K, 6).T
    x0 = np.clip(x0.reshape(-1, order="F"), lbx, ubx)

    vd = np.zeros((kit.twin.nv, K))
    ad = np.zeros((kit.twin.nv, K))
    vd[kit.tv_drv] = refs.driven_v.T
    ad[kit.tv_drv] = refs.driven_a.T
    nlp = Nlp(P, kit.twin, kit.q_idx, kit.v_idx, kit.tq_free, kit.tv_free, kit.tq_drv, kit.tv_drv, x, lbx, ubx, x0,
              fcost, cost_terms, g, np.asarray(lbg, float), np.asarray(ubg, float), x_blocks, g_groups, bound_groups,
              q_nom, vd, ad, h, kit.static.corners, proxies, tuple(coll_pairs), 0.0, bool(codegen),
              {"knot": kit.F_knot, "interval": kit.F_int, "hess_lag": hess_lag, "jac_g": jac_g, "grad_f": grad_f,
               "collision": kit.C_fun}, PAR, PAR_INT, tuple(groups))
    nlp.build_time = time.perf_counter() - t_build
    return nlp


def _sparse(nrow: int, ncol: int, rows, cols, vals) -> ca.DM:
    """A sparse DM from triplets (no duplicates)."""
    from scipy.sparse import csc_matrix

    m = csc_matrix((np.asarray(vals, float), (np.asarray(rows, int), np.asarray(cols, int))), shape=(nrow, ncol))
    m.sort_indices()
    return ca.DM(ca.Sparsity(nrow, ncol, m.indptr.tolist(), m.indices.tolist()), m.data.tolist())


def _assemble(n_rows: int, n_cols: int, rows, cols, src, coef, parts: list) -> ca.MX:
    """The sparse matrix whose (rows[i], cols[i]) entry is the sum of ``coef[i] * v[src[i]]``
    over i (``coef`` None: ones), ``v`` the column stacking ``parts`` (MX or DM columns), as
    gathers of ``v``'s entries: one per contribution rank (most entries have one or two
    contributions), each a copy of nonzeros at evaluation."""
    rows, cols, src = (np.asarray(a, np.int64) for a in (rows, cols, src))
    coef = None if coef is None else np.asarray(coef, float)
    lin = cols * n_rows + rows  # column-major: CasADi's nonzero order
    uniq, at = np.unique(lin, return_inverse=True)  # sorted: compressed columns directly
    colind = np.searchsorted(uniq // n_rows, np.arange(n_cols + 1))
    sp = ca.Sparsity(n_rows, n_cols, colind.tolist(), (uniq % n_rows).tolist())
    order = np.argsort(at, kind="stable")
    first = np.searchsorted(at[order], np.arange(len(uniq)))
    rank = np.empty(len(at), np.int64)
    rank[order] = np.arange(len(at)) - first[at[order]]
    zero = sum(int(a.numel()) for a in parts)
    ve = ca.vertcat(*parts, ca.DM(0.0))  # an explicit (dense) zero where an entry has fewer contributions
    total = None
    for m in range(int(rank.max()) + 1 if len(rank) else 0):
        sel = rank == m
        idx = np.full(len(uniq), zero, np.int64)
        idx[at[sel]] = src[sel]
        term = ve[idx.tolist()]
        if coef is not None and not np.all(coef[sel] == 1.0):
            c = np.zeros(len(uniq))
            c[at[sel]] = coef[sel]
            term = ca.DM(c) * term
        total = term if total is None else total + term
    return ca.MX(sp, total if total is not None else ca.MX(0, 1))


def _nonzeros(a: ca.MX) -> ca.MX:
    """The nonzeros of ``a`` as a column (a cast of its sparsity, no copy)."""
    return ca.sparsity_cast(a, ca.Sparsity.dense(a.nnz(), 1))


def _block_entries(f: ca.Function) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the nonzeros of ``f``'s first output, in CasADi's order (that of each
    block in the output of ``f.map``)."""
    r, c = f.sparsity_out(0).get_triplet()
    return np.asarray(r, np.int64), np.asarray(c, np.int64)


def _hessian_assembly(n_x: int, nz: int, parts, v: list) -> ca.MX:
    """The upper triangle of the Lagrangian Hessian from the mapped blocks' nonzeros ``v`` (a
    list of columns): ``parts`` lists (block function, block index of each map column, knot of
    its first z) in the order of ``v``; a block of an interval spans two knots' z."""
    rows, cols, src = [], [], []
    off = 0
    for f, blocks, knots in parts:
        r, c = _block_entries(f)
        nb = len(r)
        rows.append((knots[:, None] * nz + r[None, :]).ravel())
        cols.append((knots[:, None] * nz + c[None, :]).ravel())
        src.append((off + blocks[:, None] * nb + np.arange(nb)[None, :]).ravel())
        off += len(blocks) * nb
    rows, cols, src = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
    up = rows <= cols
    return _assemble(n_x, n_x, rows[up], cols[up], src[up], None, v)


def _jacobian_assembly(n_g: int, n_x: int, nz: int, parts, x_trip, v: list) -> ca.MX:
    """The constraint Jacobian from the mapped blocks' nonzeros ``v`` (a list of columns):
    ``parts`` lists (block function, knot of the first z of each map column, the groups' (row
    of g, column of the stacked residuals, coefficient) triplets of that stage, residual rows
    per column) in the order of ``v``; ``x_trip`` the triplets of the rows linear in x (their coefficients are the
    Jacobian's, on the constant 1 that ends ``v``)."""
    rows, cols, src, coef = [], [], [], []
    off = 0
    for f, knots, (g_rows, r_cols, r_coef), n_res in parts:
        r, c = _block_entries(f)
        nb = len(r)
        order = np.argsort(r, kind="stable")  # the block's nonzeros residual row by residual row
        start = np.searchsorted(r[order], np.arange(n_res + 1))
        g_rows, r_cols = np.asarray(g_rows, np.int64), np.asarray(r_cols, np.int64)
        blk, res = r_cols // n_res, r_cols % n_res  # map column and residual row of each selection
        cnt = start[res + 1] - start[res]
        e = np.repeat(np.arange(len(g_rows)), cnt)
        j = order[start[res[e]] + np.arange(len(e)) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
        rows.append(g_rows[e])
        cols.append(knots[blk[e]] * nz + c[j])
        src.append(off + blk[e] * nb + j)
        coef.append(np.asarray(r_coef, float)[e])
        off += len(knots) * nb
    xr, xc, xv = (np.asarray(a) for a in x_trip)
    rows.append(xr.astype(np.int64))
    cols.append(xc.astype(np.int64))
    src.append(np.full(len(xr), off, np.int64))
    coef.append(xv.astype(float))
    return _assemble(n_g, n_x, np.concatenate(rows), np.concatenate(cols), np.concatenate(src),
                     np.concatenate(coef), v)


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
    from ..util import cpu_count, env_count

    n = env_count("OCP_DANCE_THREADS")
    return n if n is not None else min(8, cpu_count())


def _map(f: ca.Function, n: int) -> ca.Function:
    """``f`` mapped over n knots / intervals, on :func:`threads` threads (the evaluations are
    independent; on 2 cores they took half of an iteration's time on one)."""
    nt = min(threads(), n)
    return f.map(n, "thread", nt) if nt > 1 else f.map(n)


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


#: Per-knot functions of a (robot, joint sets, frozen joints, margins, proxies, residuals,
#: codegen): built (and compiled) once, shared by the windows of a dance and the collision rounds.
_KITS: dict = {}


def _residuals(groups, stage: str, listed: tuple) -> tuple:
    """The residuals of one stage the functions stack: the listed ones in their order, then any
    other a group brings (first appearance); those without curvature last."""
    out = list(listed)
    for grp in groups:
        for s_ in grp.sources:
            if isinstance(s_, Residual) and s_.stage == stage and s_.name not in {r.name for r in out}:
                out.append(s_)
    return tuple(sorted(out, key=lambda r: not r.curvature))


def _kit(P: DanceProblem, proxies, codegen: bool, progress=None, groups=CONSTRAINTS) -> SimpleNamespace:
    """The per-knot and per-interval SX functions and their layout (cached, see _KITS)."""
    robot = P.robot
    knot_res = _residuals(groups, "knot", KNOT_RESIDUALS)
    int_res = _residuals(groups, "interval", INTERVAL_RESIDUALS)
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
           P.margins, robot.contact, tuple(map(float, robot.sole_size)), id(proxies), bool(codegen),
           tuple((r.name, id(r.fn)) for r in knot_res + int_res))
    if key in _KITS:
        return _KITS[key]
    twin, q_idx, v_idx, tq_free, tv_free, tq_drv, tv_drv = _twin_split(P)
    nv, nd = len(tv_free), len(tv_drv)
    layout = knot_layout(nv)
    params = param_layout(twin.nq, len(COSTS), nd)
    st = Static(twin, robot, P.margins, layout, params, tv_free, tq_drv, tv_drv, tuple(P.free_joints), proxies)
    nz = layout.size
    all_names = [r.name for r in knot_res + int_res]
    if len(set(all_names)) != len(all_names):
        raise ValueError(f"residual names must be unique across stages: {all_names}")

    # ---------------- per-knot SX functions of (z (nz,), par (npar,))
    z = ca.SX.sym("z", nz)
    par = ca.SX.sym("par", params.size)
    c = knot_context(st, z, par)
    outs = {r.name: r.fn(c) for r in knot_res}
    ct = cost_rows(c)
    knot_out = {"q": c.q, **outs, "cost_terms": ct}
    names = list(knot_out)
    F_knot = ca.Function("knot", [z, par], [knot_out[n] for n in names], ["z", "par"], names)
    r_stack = ca.vertcat(*outs.values())
    n_r = r_stack.numel()
    row0, sizes = {}, {}
    o = 0
    for r in knot_res:
        row0[r.name], sizes[r.name] = o, outs[r.name].numel()
        o += sizes[r.name]
    n_h = sum(sizes[r.name] for r in knot_res if r.curvature)
    sigma = ca.SX.sym("sigma")
    mu = ca.SX.sym("mu", n_r)
    lag_k = sigma * ca.sum1(ct) + ca.dot(mu[:n_h], r_stack[:n_h])
    H_knot = ca.Function("H_knot", [z, par, sigma, mu], [ca.hessian(lag_k, z)[0]])
    # the Jacobian stacked residual by residual: CasADi's colouring of the whole stack took 198k
    # instructions on Talos, the residuals' own 115k (same values to 5e-14)
    J_knot = ca.Function("J_knot", [z, par], [ca.vertcat(*[ca.jacobian(e, z) for e in outs.values()])])
    G_knot = ca.Function("G_knot", [z, par], [ca.gradient(ca.sum1(ct), z)])
    # self-collision between the legs' proxy spheres: a function of its own over every pair
    # (independent of the screening, so compiled once per robot), applied only at the knots
    # that have screened pairs
    coll = collision_distances(st, c.q)
    n_c = coll.numel()
    C_fun = ca.Function("C_coll", [z, par], [coll])
    muc = ca.SX.sym("muc", n_c)
    H_coll = ca.Function("H_coll", [z, par, muc], [ca.hessian(ca.dot(muc, coll), z)[0]])
    J_coll = ca.Function("J_coll", [z, par], [ca.jacobian(coll, z)])

    # ---------------- interval functions of (z_k, z_k+1, q_nom_k, q_nom_k+1, h, pm)
    z1 = ca.SX.sym("z1", nz)
    qn0 = ca.SX.sym("q_nom0", twin.nq)
    qn1 = ca.SX.sym("q_nom1", twin.nq)
    hs = ca.SX.sym("h")
    pm = ca.SX.sym("pm", 3 * nd)
    ci = interval_context(st, z, z1, qn0, qn1, hs, pm)
    gouts = {r.name: r.fn(ci) for r in int_res}
    o = 0
    for r in int_res:
        row0[r.name], sizes[r.name] = o, gouts[r.name].numel()
        o += sizes[r.name]
    gap = ca.vertcat(*gouts.values())
    core = ca.vertcat(*[gouts[r.name] for r in int_res if r.curvature])
    n_gap = gap.numel()
    F_int = ca.Function("interval", [z, z1, qn0, qn1, hs, pm], [gap])
    zz = ca.vertcat(z, z1)
    nu = ca.SX.sym("nu", n_gap)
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
    kit = SimpleNamespace(twin=twin, q_idx=q_idx, v_idx=v_idx, tq_free=tq_free, tv_free=tv_free, tq_drv=tq_drv,
                          tv_drv=tv_drv, nv=nv, nd=nd, layout=layout, params=params, static=st, names=names,
                          knot_residuals=knot_res, interval_residuals=int_res, row0=row0, sizes=sizes, n_r=n_r,
                          n_gap=n_gap, n_c=n_c, fns=fns, F_knot=F_knot, F_int=F_int, C_fun=C_fun,
                          proxies_ref=proxies)  # keeps id(proxies) alive while cached
    if len(_KITS) > 8:
        _KITS.clear()
    _KITS[key] = kit
    return kit
