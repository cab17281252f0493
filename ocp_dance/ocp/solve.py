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

from ..baseline.processors import task_trajectories
from ..errors import OcpDanceError
from ..motion import Motion
from .problem import DanceProblem
from .transcription import GRAVITY, Nlp, transcribe

__all__ = ["NoSolutionFound", "SolveResult", "solve", "to_motion"]

#: Default IPOPT options (exact Hessian, MUMPS).
IPOPT_DEFAULTS = {"linear_solver": "mumps", "hessian_approximation": "exact", "tol": 1e-6,
                  "constr_viol_tol": 1e-8, "acceptable_iter": 0, "max_iter": 300, "print_level": 0,
                  "mu_strategy": "adaptive", "bound_relax_factor": 0.0}


class NoSolutionFound(OcpDanceError):
    """The solver did not converge; carries the :class:`SolveResult` (violated groups named)."""

    def __init__(self, result: "SolveResult"):
        self.result = result
        super().__init__(result.summary())


@dataclass
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes:
        problem, nlp: the inputs.
        success: the solver converged AND every re-checked group is below ``tol_check``.
        solver_success: IPOPT's own flag; status: its return status string.
        iterations: IPOPT iterations.
        build_time, solve_time: [s] transcription (+ solver construction) and IPOPT times.
        violations: {group: worst violation} re-computed from x (units of GROUPS).
        violated: names of groups whose worst violation exceeds ``tol_check``, worst first.
        cost: final cost; cost_terms: {term: value}.
        t: (K,) [s] knots; q (K, nq) full configurations; v, a (K, nv_r) reduced tangent
            velocity / acceleration; forces (K, 2, 4, 3) [N] corner forces (world axes).
        x: (n_x,) the returned iterate (IPOPT's last iterate on failure).
        tol_check: [units of the groups] threshold of ``violated``.
        stats: IPOPT wall times per evaluation kind [s].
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
    x: np.ndarray
    tol_check: float = 1e-6
    stats: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        """One line: status, iterations, times and the violated groups by name."""
        s = (f"{'solved' if self.success else 'FAILED'}: {self.status}, {self.iterations} it, "
             f"build {self.build_time:.2f} s, solve {self.solve_time:.2f} s")
        if self.violated:
            s += "; violated: " + ", ".join(f"{g} ({self.violations[g]:.3g})" for g in self.violated)
        return s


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


def _pinocchio_checks(nlp: Nlp, qr: np.ndarray, v: np.ndarray, a: np.ndarray, F: np.ndarray) -> dict[str, float]:
    """Integration gaps and centroidal dynamics residual re-computed with numeric Pinocchio
    on the reduced model: max |difference(q_k+1, integrate(q_k, v h + a h^2/2))| [m, rad] and
    max |sum f - (dh_lin + m g)|, |sum (p - c) x f - dh_ang| divided by m g [-, m]."""
    model = nlp.twin.model
    data = model.createData()
    gap = 0.0
    for k, hk in enumerate(nlp.h):
        pred = pin.integrate(model, qr[k], v[k] * hk + a[k] * hk ** 2 / 2)
        gap = max(gap, float(np.max(np.abs(pin.difference(model, qr[k + 1], pred)))))
        gap = max(gap, float(np.max(np.abs(v[k + 1] - v[k] - a[k] * hk))))
    mg = nlp.twin.mass * GRAVITY
    refs = nlp.problem.refs
    dyn = 0.0
    for k in range(len(qr)):
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, qr[k], v[k], a[k])
        c = data.com[0]
        ftot = np.zeros(3)
        mom = np.zeros(3)
        for i in range(2):
            for j in range(4):
                p = refs.sole_pos[i, k] + refs.sole_rot[i, k] @ nlp.corners[j]
                ftot += F[k, i, j]
                mom += np.cross(p - c, F[k, i, j])
        r_lin = ftot - (dh.linear + np.array([0, 0, mg]))
        r_ang = mom - dh.angular
        dyn = max(dyn, float(np.max(np.abs(np.concatenate([r_lin, r_ang])))) / mg)
    return {"pinocchio_integration_gap": gap, "pinocchio_dynamics": dyn}


def solve(problem_or_nlp: DanceProblem | Nlp, tol_check: float = 1e-6, derivatives: str = "structured",
          **options) -> SolveResult:
    """Solve with IPOPT (exact Hessian, MUMPS).

    Args:
        problem_or_nlp: a DanceProblem (transcribed here) or an Nlp.
        tol_check: a group is reported violated above this worst violation.
        derivatives: ``"structured"`` (default): the Nlp's exact Jacobian and Lagrangian
            Hessian assembled from per-knot SX derivatives; ``"expand"``: CasADi expands the
            whole NLP to SX and differentiates it (same values, much slower to build).
        **options: IPOPT options overriding :data:`IPOPT_DEFAULTS` and the problem's.

    Returns:
        :class:`SolveResult` (check ``success``; never raises on non-convergence).
    """
    t0 = time.perf_counter()
    nlp = transcribe(problem_or_nlp) if isinstance(problem_or_nlp, DanceProblem) else problem_or_nlp
    P = nlp.problem
    ipopt = dict(IPOPT_DEFAULTS)
    ipopt.update(P.solver_options.get("ipopt", {}))
    ipopt.update(options)
    if derivatives == "structured":
        opts = {"ipopt": ipopt, "print_time": False, "expand": False,
                "hess_lag": nlp.functions["hess_lag"], "jac_g": nlp.functions["jac_g"]}
    elif derivatives == "expand":
        opts = {"ipopt": ipopt, "print_time": False, "expand": True}
    else:
        raise ValueError(f"derivatives must be 'structured' or 'expand', got {derivatives!r}")
    solver = ca.nlpsol("ocp", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g}, opts)
    build = (nlp.build_time if not isinstance(problem_or_nlp, DanceProblem) else 0.0) + time.perf_counter() - t0
    t1 = time.perf_counter()
    sol = solver(x0=nlp.x0, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    solve_time = time.perf_counter() - t1
    st = solver.stats()
    xval = np.asarray(sol["x"]).reshape(-1)

    viol = check_violations(nlp, xval)
    K = P.n_knots
    dq = nlp.block(xval, "dq")
    v = nlp.block(xval, "v").T
    a = nlp.block(xval, "a").T
    fsc = nlp.block(xval, "f").T
    mg = nlp.twin.mass * GRAVITY
    F = fsc.reshape(K, 2, 4, 3) * mg
    qr = np.array([pin.integrate(nlp.twin.model, nlp.q_nom[:, k], dq[:, k]) for k in range(K)])
    viol.update(_pinocchio_checks(nlp, qr, v, a, F))
    qfull = np.tile(P.q_upper_ref, (K, 1))
    qfull[:, nlp.q_idx] = qr
    terms = {n: float(ca.Function("c", [nlp.x], [e])(xval)) for n, e in nlp.cost_terms.items()}
    violated = sorted((g for g, val in viol.items() if val > tol_check), key=lambda g: -viol[g])
    solver_ok = bool(st.get("success", False))
    return SolveResult(P, nlp, solver_ok and not violated, solver_ok, str(st.get("return_status")),
                       int(st.get("iter_count", -1)), build, solve_time, viol, violated,
                       float(sol["f"]), terms, P.knots.copy(), qfull, qr, v, a, F, xval, tol_check,
                       {"t_wall_total": {k: float(v_) for k, v_ in st.items() if k.startswith("t_wall")}})


def to_motion(result: SolveResult, dt: float = 0.005, allow_failed: bool = False) -> Motion:
    """Sample the transcription's interpolant every ``dt`` [s] into a Motion (method "ocp").

    On [t_k, t_k+1], ``q(t_k + s) = integrate(q_k, v_k s + a_k s^2 / 2)`` (reduced model),
    the other joints held at ``problem.q_upper_ref``. ``contact`` comes from the task
    processors on the dense grid; ``zmp_ref`` is the CoP of the solved corner forces,
    linearly interpolated between knots.

    Raises:
        NoSolutionFound: the result is not a success (unless ``allow_failed``).
    """
    if not result.success and not allow_failed:
        raise NoSolutionFound(result)
    P, nlp = result.problem, result.nlp
    robot = P.robot
    model = nlp.twin.model
    t0, t1 = P.window
    n = int(round((t1 - t0) / dt)) + 1
    t = t0 + dt * np.arange(n)
    knots = P.knots
    Q = np.tile(P.q_upper_ref, (n, 1))
    for i, tt in enumerate(t):
        k = int(np.clip(np.searchsorted(knots, tt, side="right") - 1, 0, len(knots) - 2))
        s = min(max(tt - knots[k], 0.0), knots[k + 1] - knots[k])
        qr = pin.integrate(model, result.q_reduced[k], result.v[k] * s + result.a[k] * s ** 2 / 2)
        Q[i, nlp.q_idx] = qr
    tt = task_trajectories(P.tasks, robot.execution, t)
    # CoP of the knot forces (floor ZMP of the contact wrench), interpolated
    cop_k = np.zeros((len(knots), 2))
    for k in range(len(knots)):
        fz, m = 0.0, np.zeros(2)
        for i in range(2):
            for j in range(4):
                p = P.refs.sole_pos[i, k] + P.refs.sole_rot[i, k] @ nlp.corners[j]
                f = result.forces[k, i, j]
                fz += f[2]
                m += p[:2] * f[2]
        cop_k[k] = m / fz if fz > 1e-9 else np.nan
    zmp = np.column_stack([np.interp(t, knots, cop_k[:, 0]), np.interp(t, knots, cop_k[:, 1])])
    stats = {"success": result.success, "status": result.status, "iterations": result.iterations,
             "build_time_s": result.build_time, "solve_time_s": result.solve_time,
             "violations": result.violations, "cost_terms": result.cost_terms}
    return Motion(t=t, q=Q, joint_names=list(robot.actuated_joints), robot=robot.name, contact=tt.contact,
                  zmp_ref=zmp, urdf=robot.urdf, sole_frames=list(robot.sole_frames),
                  sole_offsets=np.asarray(robot.sole_offsets), sole_size=np.asarray(robot.sole_size),
                  method="ocp", stats=stats)
