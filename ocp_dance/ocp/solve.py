"""Solve a transcribed OCP with IPOPT and turn the solution into a dense :class:`Motion`.

:func:`solve` returns a :class:`SolveResult` carrying the problem, the NLP, the solver status,
timings, the worst violation of every named constraint group re-computed from the returned
``x`` (never the solver's own report) plus independent re-checks with numeric Pinocchio
(``pinocchio_integration_gap``, ``pinocchio_dynamics``), and the knot trajectories.
:func:`to_motion` samples the transcription's own interpolant
``q(t_k + s) = integrate(q_k, v_k s + a_k s^2 / 2)`` every ``dt`` into a Motion.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..tasks.processors import task_trajectories
from ..errors import OcpDanceError
from ..motion import Motion
from .problem import DanceProblem, _rpy_to_rot
from .terms import GRAVITY, c2_displacement, plan_mu, pyramid_rays
from .transcription import Nlp, transcribe

__all__ = ["NoSolutionFound", "SolveResult", "solve", "to_motion"]

#: Default IPOPT options (exact Hessian, MUMPS). The "acceptable" stop (10 iterations in a
#: row with optimality error <= 1e-4 and constraint violation <= 1e-8) cuts IPOPT's long end
#: game of tiny steps on the cost; success is decided by the re-checked violations anyway.
#: IPOPT options. MUMPS without its scalings (the MC64 permuting scaling and the automatic
#: row/column scaling): on the default dance's 9 s excerpt (226 knots) the linear solves took
#: 26 s of a 46-s, 56-iteration solve with them and 4 s of a 12.7-s, 29-iteration solve
#: without them (same run; METIS, AMD or QAMD orderings changed that by under 10 %). An
#: optimality tolerance of 1e-5 (the constraints keep 1e-8) saves the last barrier phase:
#: 35 -> 29 iterations on that excerpt with its collision pairs. MUMPS's QAMD ordering
#: (``mumps_pivot_order`` 6) against its automatic choice, the 9 s excerpt of 246 knots, three
#: pairs of whole processes run in turn: 0.93 of the wall time (about 2 s less of a 16-s solve, the
#: same 33 iterations); on the six shared problems the same iterations and the same evaluator
#: figures to the reported digits.
IPOPT_DEFAULTS = {"linear_solver": "mumps", "hessian_approximation": "exact", "tol": 1e-5,
                  "constr_viol_tol": 1e-8, "acceptable_iter": 10, "acceptable_tol": 1e-4,
                  "acceptable_constr_viol_tol": 1e-8, "acceptable_dual_inf_tol": 1e-2,
                  "acceptable_compl_inf_tol": 1e-6, "max_iter": 300, "print_level": 0,
                  "mu_strategy": "monotone", "bound_relax_factor": 0.0,
                  "mumps_permuting_scaling": 0, "mumps_scaling": 0, "mumps_pivot_order": 6}


#: IPOPT options of a collision round's re-solve: start from the previous solution and its
#: multipliers, barrier 1e-2 (measured on the CMU Charleston, 544 pairs added: 0.1 wanders
#: off for 90+ iterations, 1e-5 crawls at step sizes of 1e-3, 1e-2 converges in 17).
WARM_RESTART = {"warm_start_init_point": "yes", "mu_init": 1e-2, "warm_start_bound_push": 1e-8,
                "warm_start_bound_frac": 1e-8, "warm_start_slack_bound_push": 1e-8,
                "warm_start_slack_bound_frac": 1e-8, "warm_start_mult_bound_push": 1e-8}


class NoSolutionFound(OcpDanceError):
    """The solver did not converge; carries the :class:`SolveResult` (violated groups named)."""

    def __init__(self, result: "SolveResult"):
        self.result = result
        super().__init__(result.summary())


@dataclass
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes:
        problem, nlp: the inputs (``nlp``: the last transcription, after collision rounds).
        success: the solver converged AND every re-checked group is below ``tol_check``.
        solver_success: the solver's own flag; status: its return status string.
        iterations: solver iterations (all collision rounds).
        build_time, solve_time: [s] transcription (+ solver construction) and solver times.
        violations: {group: worst violation} re-computed from x (units of GROUPS), plus the
            numeric-Pinocchio re-checks and ``self_collision_all`` (every pair, every knot).
        violated: names of groups whose worst violation exceeds ``tol_check``, worst first.
        cost: final cost; cost_terms: {term: value}.
        t: (K,) [s] knots; q (K, nq) full configurations; q_reduced (K, nq_t) twin
            configurations; v, a (K, nv_t) twin tangent velocity / acceleration (driven rows
            from the spline); forces (K, 2, 4, 3) [N] corner forces (world axes);
            stance (K, 2, 3) [m, m, rad] solved stance poses; jerk (K, 6) [m/s^3, rad/s^3] the
            root's jerk on the interval from each knot (:func:`~ocp_dance.ocp.terms.c2_displacement`).
        x: (n_x,) the returned iterate (the solver's last iterate on failure).
        best_x, best_violation: the iterate of smallest constraint violation met during the
            solve and that violation (max over g and bounds).
        tol_check: [units of the groups] threshold of ``violated``.
        stats: timings per evaluation kind [s], collision rounds, sizes.
    """

    problem: DanceProblem
    nlp: Nlp
    success: bool
    solver_success: bool
    status: str
    iterations: int
    build_time: float
    solve_time: float
    violations: dict[str, float]
    violated: list[str]
    cost: float
    cost_terms: dict[str, float]
    t: np.ndarray
    q: np.ndarray
    q_reduced: np.ndarray
    v: np.ndarray
    a: np.ndarray
    forces: np.ndarray
    stance: np.ndarray
    x: np.ndarray
    jerk: np.ndarray | None = None
    best_x: np.ndarray | None = None
    best_violation: float = float("inf")
    tol_check: float = 1e-6
    stats: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        """One line: status, iterations, times and the violated groups by name."""
        s = (f"{'solved' if self.success else 'FAILED'}: {self.status}, {self.iterations} it, "
             f"build {self.build_time:.2f} s, solve {self.solve_time:.2f} s")
        if self.violated:
            s += "; violated: " + ", ".join(f"{g} ({self.violations[g]:.3g})" for g in self.violated)
        return s


class _BestIterate(ca.Callback):
    """IPOPT iteration callback keeping the iterate of smallest constraint violation."""

    def __init__(self, nx: int, ng: int, lbx, ubx, lbg, ubg):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.bounds = (np.asarray(lbx), np.asarray(ubx), np.asarray(lbg), np.asarray(ubg))
        self.best_x, self.best = None, float("inf")
        self.construct("best_iterate", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.dense(1)
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        x = np.asarray(arg[0]).reshape(-1)
        g = np.asarray(arg[2]).reshape(-1)
        lbx, ubx, lbg, ubg = self.bounds
        viol = max(0.0, float(np.max(lbx - x, initial=0)), float(np.max(x - ubx, initial=0)),
                   float(np.max(lbg - g, initial=0)), float(np.max(g - ubg, initial=0)))
        if viol <= self.best:
            self.best, self.best_x = viol, x.copy()
        return [0]


def check_violations(nlp: Nlp, xval: np.ndarray) -> dict[str, float]:
    """{group: worst violation} of every constraint and bound group at x (n_x,)."""
    gfun = ca.Function("g", [nlp.x], [nlp.g])
    gv = np.asarray(gfun(xval)).reshape(-1)
    out = {}
    for name, sl in nlp.g_groups.items():
        val, lo, hi = gv[sl], nlp.lbg[sl], nlp.ubg[sl]
        out[name] = float(np.max(np.concatenate([[0.0], lo - val, val - hi])))
    for name, (idx, lo, hi) in nlp.bound_groups.items():
        val = xval[idx]
        out[name] = float(np.max(np.concatenate([[0.0], lo - val, val - hi])))
    return out


def _pinocchio_checks(nlp: Nlp, qr: np.ndarray, v: np.ndarray, a: np.ndarray, jerk: np.ndarray, F: np.ndarray,
                      stance: np.ndarray) -> dict[str, float]:
    """Integration gaps and centroidal dynamics residual re-computed with numeric Pinocchio
    on the twin's model (free + driven joints; tangent v, a (K, nv_t) with the driven rows):
    max |difference(q_k+1, integrate(q_k, d(h)))|, max |v_k+1 - dq/dt(h)| and
    max |a_k+1 - d^2q/dt^2(h)| over the free rows [m, rad, m/s, rad/s, m/s^2, rad/s^2]
    (dq/dt(h), d^2q/dt^2(h): the interpolant's velocity and acceleration at the interval's end
    by central differences of Pinocchio's integrate / difference) and
    max |sum f - (dh_lin + m g)|, |sum (p - c) x f - dh_ang| divided by m g [-, m]."""
    model = nlp.twin.model
    data = model.createData()
    fr = nlp.tv_free
    gap = 0.0
    eps, eps_a = 1e-6, 2e-4
    agap = 0.0
    for k, hk in enumerate(nlp.h):
        def q_at(s_):
            d = np.zeros(model.nv)
            d[fr] = c2_displacement(v[k, fr], a[k, fr], a[k + 1, fr], hk, s_, jerk[k] * hk)
            return pin.integrate(model, qr[k], d)

        pred, before, after = q_at(hk), q_at(hk - eps), q_at(hk + eps)
        gap = max(gap, float(np.max(np.abs(pin.difference(model, qr[k + 1], pred)[fr]))))
        v_end = 0.5 * (pin.difference(model, before, pred) + pin.difference(model, pred, after)) / eps
        gap = max(gap, float(np.max(np.abs(v[k + 1, fr] - v_end[fr]))))
        a_end = (pin.difference(model, pred, q_at(hk + eps_a)) + pin.difference(model, pred, q_at(hk - eps_a))) / eps_a ** 2
        agap = max(agap, float(np.max(np.abs(a[k + 1, fr] - a_end[fr]))))
    mg = nlp.twin.mass * GRAVITY
    dyn = 0.0
    for k in range(len(qr)):
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, qr[k], v[k], a[k])
        c = data.com[0]
        ftot = np.zeros(3)
        mom = np.zeros(3)
        for i in range(2):
            pts = corner_points(nlp, stance[k, i])
            for j in range(4):
                p = pts[j]
                ftot += F[k, i, j]
                mom += np.cross(p - c, F[k, i, j])
        r_lin = ftot - (dh.linear + np.array([0, 0, mg]))
        r_ang = mom - dh.angular
        dyn = max(dyn, float(np.max(np.abs(np.concatenate([r_lin, r_ang])))) / mg)
    return {"pinocchio_integration_gap": gap, "pinocchio_acceleration_gap": agap, "pinocchio_dynamics": dyn}


def corner_points(nlp: Nlp, stance: np.ndarray) -> np.ndarray:
    """(4, 3) [m] world points where a foot's corner forces act: the shrunk sole corners
    ``nlp.corners`` placed at the planar stance pose ``stance`` (x, y, yaw) on the floor."""
    R = _rpy_to_rot([0.0, 0.0, float(stance[2])])
    return np.array([stance[0], stance[1], 0.0]) + nlp.corners @ R.T


def solve(problem_or_nlp: DanceProblem | Nlp, tol_check: float = 1e-6, derivatives: str = "structured",
          x0: np.ndarray | None = None, collision_rounds: int = 3, progress=None, codegen: bool = False,
          **options) -> SolveResult:
    """Solve with IPOPT (exact Hessian, MUMPS), then re-check every pair of leg proxies at
    every knot; pairs that came closer than the margin without being constrained are added
    and the problem is re-solved from the solution (at most ``collision_rounds`` times).

    Args:
        problem_or_nlp: a DanceProblem (transcribed here) or an Nlp.
        tol_check: a group is reported violated above this worst violation.
        derivatives: ``"structured"`` (default): the Nlp's exact Jacobian and Lagrangian
            Hessian assembled from per-knot SX derivatives; ``"expand"``: CasADi expands the
            whole NLP to SX and differentiates it (same values, much slower to build).
        x0: (n_x,) initial guess (default the Nlp's: the nominal).
        collision_rounds: re-solves allowed for missed collision pairs.
        progress: callable(str) for one line per round, or None.
        codegen: compile the derivative functions when transcribing a DanceProblem here.
        **options: IPOPT options overriding :data:`IPOPT_DEFAULTS` and the problem's.

    Returns:
        :class:`SolveResult` (check ``success``; never raises on non-convergence).
    """
    from .transcription import screen_collision_pairs

    say = progress or (lambda s_: None)
    t0 = time.perf_counter()
    nlp = (transcribe(problem_or_nlp, codegen=codegen) if isinstance(problem_or_nlp, DanceProblem)
           else problem_or_nlp)
    build = nlp.build_time
    P = nlp.problem
    ipopt = dict(IPOPT_DEFAULTS)
    ipopt.update(P.solver_options.get("ipopt", {}))
    ipopt.update(options)
    iters, solve_time, rounds = 0, 0.0, 0
    timing: dict[str, float] = {}
    xstart = nlp.x0 if x0 is None else np.clip(np.asarray(x0, float), nlp.lbx, nlp.ubx)
    warm = None
    while True:
        t_b = time.perf_counter()
        best = _BestIterate(len(nlp.lbx), len(nlp.lbg), nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg)
        if derivatives == "structured":
            opts = {"ipopt": ipopt, "print_time": False, "expand": False, "iteration_callback": best,
                    "hess_lag": nlp.functions["hess_lag"], "jac_g": nlp.functions["jac_g"],
                    "grad_f": nlp.functions["grad_f"], "no_nlp_grad": True}
        elif derivatives == "expand":
            opts = {"ipopt": ipopt, "print_time": False, "expand": True, "iteration_callback": best}
        else:
            raise ValueError(f"derivatives must be 'structured' or 'expand', got {derivatives!r}")
        if warm is not None:  # a collision round: the previous solution with its multipliers
            opts["ipopt"] = {**ipopt, **WARM_RESTART}
        solver = ca.nlpsol("ocp", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g}, opts)
        build += time.perf_counter() - t_b
        t1 = time.perf_counter()
        args = dict(x0=xstart, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        if warm is not None:
            args.update(lam_x0=warm[0], lam_g0=warm[1])
        sol = solver(**args)
        solve_time += time.perf_counter() - t1
        st = solver.stats()
        iters += int(st.get("iter_count", 0))
        for k_, v_ in st.items():
            if k_.startswith("t_wall"):
                timing[k_] = timing.get(k_, 0.0) + float(v_)
        xval = np.asarray(sol["x"]).reshape(-1)
        res = _result(nlp, xval, sol, st, tol_check)
        if not res.solver_success or rounds >= collision_rounds or nlp.proxies is None or not len(nlp.proxies.pairs):
            break
        miss = [kp for kp in screen_collision_pairs(P, nlp.proxies, res.q, P.margins.collision - 0.5 * tol_check)
                if kp not in set(nlp.coll_pairs) and not (P.final is not None and kp[0] == P.n_knots - 1)]
        if not miss:
            break
        rounds += 1
        say(f"self-collision: {len(miss)} (knot, pair) below the margin were not constrained; re-solving "
            f"with them (round {rounds})")
        t_b = time.perf_counter()
        prev = nlp
        nlp = transcribe(P, coll_pairs=tuple(nlp.coll_pairs) + tuple(miss), proxies=nlp.proxies, codegen=nlp.codegen,
                         groups=nlp.groups)
        build += time.perf_counter() - t_b
        xstart = xval
        warm = (np.asarray(sol["lam_x"]).reshape(-1), _carry_multipliers(prev, nlp, np.asarray(sol["lam_g"]).reshape(-1)))
    res.iterations, res.build_time, res.solve_time = iters, build, solve_time
    res.best_x, res.best_violation = best.best_x, best.best
    res.stats = {"t_wall": timing, "collision_rounds": rounds, "n_collision_pairs": len(nlp.coll_pairs),
                 "n_x": int(len(nlp.lbx)), "n_g": int(len(nlp.lbg)), "n_knots": P.n_knots,
                 "total_s": time.perf_counter() - t0}
    return res


def _carry_multipliers(old: Nlp, new: Nlp, lam_g: np.ndarray) -> np.ndarray:
    """The constraint multipliers of ``old`` laid out for ``new`` (the same problem with more
    self-collision rows appended to its (knot, pair) list): groups copied by name, the new
    pairs' multipliers zero."""
    out = np.zeros(len(new.lbg))
    for g, sl in new.g_groups.items():
        if g not in old.g_groups:
            continue
        o = old.g_groups[g]
        n = min(sl.stop - sl.start, o.stop - o.start)
        out[sl.start:sl.start + n] = lam_g[o.start:o.start + n]
    return out


def _result(nlp: Nlp, xval: np.ndarray, sol, st, tol_check: float) -> SolveResult:
    """The SolveResult of x (violations re-computed, Pinocchio re-checks, trajectories)."""
    P = nlp.problem
    viol = check_violations(nlp, xval)
    K = P.n_knots
    dq = nlp.block(xval, "dq")
    nv_t = nlp.twin.nv
    v = nlp.vd.T.copy()
    a = nlp.ad.T.copy()
    v[:, nlp.tv_free] = nlp.block(xval, "v").T
    a[:, nlp.tv_free] = nlp.block(xval, "a").T
    lam = nlp.block(xval, "f").T.reshape(K, 2, 4, 4)
    fsc = np.einsum("ce,kije->kijc", pyramid_rays(plan_mu(P.robot, P.margins)), lam)
    stance = nlp.block(xval, "s").T.reshape(K, 2, 3)
    jerk = nlp.block(xval, "j").T / np.append(nlp.h, 1.0)[:, None]  # (last knot: zero)
    mg = nlp.twin.mass * GRAVITY
    F = fsc * mg
    qr = np.zeros((K, nlp.twin.nq))
    for k in range(K):
        d = np.zeros(nv_t)
        d[nlp.tv_free] = dq[:, k]
        qr[k] = pin.integrate(nlp.twin.model, nlp.q_nom[:, k], d)
    viol.update(_pinocchio_checks(nlp, qr, v, a, jerk, F, stance))
    qfull = np.tile(P.q_upper_ref, (K, 1))
    qfull[:, nlp.q_idx] = qr
    if nlp.proxies is not None and len(nlp.proxies.pairs):
        from ..robots.proxies import sphere_distances

        dmin = min(float(np.min(sphere_distances(P.robot, nlp.proxies, qq))) for qq in qfull)
        viol["self_collision_all"] = max(0.0, P.margins.collision - dmin)
    terms = {n: float(ca.Function("c", [nlp.x], [e])(xval)) for n, e in nlp.cost_terms.items()}
    violated = sorted((g for g, val in viol.items() if val > tol_check), key=lambda g: -viol[g])
    solver_ok = bool(st.get("success", False))
    return SolveResult(P, nlp, solver_ok and not violated, solver_ok, str(st.get("return_status")),
                       int(st.get("iter_count", -1)), nlp.build_time, 0.0, viol, violated,
                       float(sol["f"]), terms, P.knots.copy(), qfull, qr, v, a, F, stance, xval, jerk=jerk,
                       tol_check=tol_check)


def to_motion(result: SolveResult, dt: float = 0.005, allow_failed: bool = False) -> Motion:
    """Sample the transcription's interpolant every ``dt`` [s] into a Motion (method "ocp").

    On [t_k, t_k+1] the free joints follow ``integrate(q_k, d(s))`` with the C2 displacement
    :func:`~ocp_dance.ocp.terms.c2_displacement`; the driven upper-body joints follow
    their spline; the others are held at ``problem.q_upper_ref``. ``contact`` comes from the
    task processors on the dense grid; ``zmp_ref`` is the CoP of the solved corner forces,
    ``foot_force`` each sole's normal force and ``contact_wrench`` each sole's wrench (the
    corner forces' sum and moment about the sole centre, world axes), all linearly
    interpolated between knots.

    Raises:
        NoSolutionFound: the result is not a success (unless ``allow_failed``).
    """
    from .problem import upper_body_spline

    if not result.success and not allow_failed:
        raise NoSolutionFound(result)
    P, nlp = result.problem, result.nlp
    robot = P.robot
    model = nlp.twin.model
    t0, t1 = P.window
    n = int(round((t1 - t0) / dt)) + 1
    t = t0 + dt * np.arange(n)
    knots = P.knots
    fr = nlp.tv_free
    Q = np.tile(P.q_upper_ref, (n, 1))
    for i, tt in enumerate(t):
        k = int(np.clip(np.searchsorted(knots, tt, side="right") - 1, 0, len(knots) - 2))
        hk = knots[k + 1] - knots[k]
        s = min(max(tt - knots[k], 0.0), hk)
        d = np.zeros(model.nv)
        d[fr] = c2_displacement(result.v[k, fr], result.a[k, fr], result.a[k + 1, fr], hk, s, result.jerk[k] * hk)
        Q[i, nlp.q_idx] = pin.integrate(model, result.q_reduced[k], d)
    if P.upper is not None and len(P.driven_joints):
        spl = upper_body_spline(P.upper)
        ub = list(robot.upper_body_joints)
        cols = [ub.index(j) for j in P.driven_joints]
        qs = robot.model.idx_qs
        Q[:, [qs[robot.model.getJointId(j)] for j in P.driven_joints]] = spl(t)[:, cols]
    tt = task_trajectories(P.tasks, robot.execution, t)
    # each sole's normal force and the CoP of the knot forces (floor ZMP of the contact
    # wrench), interpolated
    fz_k = result.forces[..., 2].sum(axis=2)  # (K, 2) [N]
    cop_k = np.full((len(knots), 2), np.nan)
    for k in range(len(knots)):
        m = sum(corner_points(nlp, result.stance[k, i])[:, :2].T @ result.forces[k, i, :, 2] for i in range(2))
        if fz_k[k].sum() > 1e-9:
            cop_k[k] = m / fz_k[k].sum()
    zmp = np.column_stack([np.interp(t, knots, cop_k[:, 0]), np.interp(t, knots, cop_k[:, 1])])
    # (the ray weights are >= 0 within the solver's tolerance: clipped, the forces stay >= 0)
    foot_force = np.column_stack([np.interp(t, knots, np.maximum(fz_k[:, i], 0.0)) for i in range(2)])
    # each sole's contact wrench: the corner forces' sum and their moment about the sole centre
    # (the stance pose's point on the floor), world axes, interpolated like the forces
    W_k = np.zeros((len(knots), 2, 6))
    for k in range(len(knots)):
        for i in range(2):
            f = result.forces[k, i]
            centre = np.array([result.stance[k, i, 0], result.stance[k, i, 1], 0.0])
            W_k[k, i, :3] = f.sum(axis=0)
            W_k[k, i, 3:] = np.cross(corner_points(nlp, result.stance[k, i]) - centre, f).sum(axis=0)
    wrench = np.stack([np.column_stack([np.interp(t, knots, W_k[:, i, j]) for j in range(6)]) for i in range(2)], axis=1)
    stats = {"success": result.success, "status": result.status, "iterations": result.iterations,
             "build_time_s": result.build_time, "solve_time_s": result.solve_time,
             "violations": result.violations, "cost_terms": result.cost_terms, "contact": robot.contact.as_dict()}
    from ..robots.registry import robot_spec

    return Motion(t=t, q=Q, joint_names=list(robot.actuated_joints), robot=robot.name, contact=tt.contact,
                  zmp_ref=zmp, urdf=robot.urdf, sole_frames=list(robot.sole_frames),
                  sole_offsets=np.asarray(robot.sole_offsets), sole_size=np.asarray(robot.sole_size),
                  method="ocp", stats=stats, robot_spec=robot_spec(robot), foot_force=foot_force,
                  contact_wrench=wrench)
