"""Long dances as a chain of overlapping OCP windows (receding horizon, solved once each).

A dance of 35 s has about 900 knots; IPOPT's cost per iteration grows linearly with the
horizon while its iteration count hardly does (about 30 per window on the default dance,
whatever the window's length), but memory grows and a failure anywhere loses everything. So
:func:`solve_dance` cuts the horizon at task boundaries into windows of about
``window_s`` seconds that overlap by about ``overlap_s``: window i+1 starts at a knot of
window i (a task boundary, so both grids agree there) inside that overlap, from window i's
state at that knot (q, v, a and the stance poses: the junction is C2) and window i's motion
is kept only up to that knot. The overlap lets window i see what comes after the junction,
so it does not arrive there in a state window i+1 cannot continue from.

The windows are assembled into one :class:`~ocp_dance.ocp.solve.SolveResult` over the whole
dance (knots, states, forces, stance poses concatenated at the junctions) whose violations are
the worst of the windows', so :func:`~ocp_dance.ocp.solve.to_motion` samples it like a single
solve.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..tasks.model import Stand, TaskSequence
from .problem import InitialState, make_problem
from .solve import SolveResult, solve
from .transcription import transcribe

__all__ = ["guess_from_motion", "plan_windows", "solve_dance"]


def _double_support_times(tasks: TaskSequence) -> list[float]:
    """[s] the half times of the STANDs: both feet on the floor on both sides, away from any
    contact switch (a window that starts at a landing or a lift-off inherits a state fixed
    exactly at the switch, which IPOPT handles badly)."""
    return sorted(0.5 * (t.t0 + t.tf) for t in tasks.sequence if isinstance(t, Stand))


def plan_windows(tasks: TaskSequence, t_start: float, t_end: float, window_s: float = 20.0,
                 overlap_s: float = 1.5) -> list[tuple[float, float, float]]:
    """Windows ``(start, junction, end)`` [s] covering [t_start, t_end].

    Window i spans [start_i, end_i]; its motion is kept on [start_i, junction_i] and window
    i+1 starts at ``junction_i`` (the last window's junction is its end). Ends and junctions
    are STAND half times (knots of every grid, both feet down, away from contact switches),
    the end about ``window_s`` after the start, the junction about ``overlap_s`` before the
    end. One window when the dance is shorter than ``window_s + overlap_s``.
    """
    if t_end - t_start <= window_s + overlap_s:
        return [(t_start, t_end, t_end)]
    cands = np.array([b for b in _double_support_times(tasks) if t_start < b < t_end])
    out = []
    a = t_start
    while True:
        if t_end - a <= window_s + overlap_s or not len(cands):
            out.append((a, t_end, t_end))
            return out
        ends = cands[cands > a + overlap_s + 0.5]
        if not len(ends):
            out.append((a, t_end, t_end))
            return out
        end = float(ends[np.argmin(np.abs(ends - (a + window_s)))])
        juncs = cands[(cands > a + 0.5) & (cands < end - 0.25)]
        if not len(juncs):
            out.append((a, end, end))
            a = end
            continue
        j = float(juncs[np.argmin(np.abs(juncs - (end - overlap_s)))])
        out.append((a, j, end))
        a = j


def solve_dance(robot, tasks: TaskSequence, upper=None, dt_ocp: float = 0.04, window_s: float = 20.0,
                overlap_s: float = 1.5, progress=None, codegen: bool = False, guess=None,
                **problem_kw) -> SolveResult:
    """Solve the whole dance window by window (:func:`plan_windows`) and assemble the result.

    Args:
        robot, tasks, upper, dt_ocp: as :func:`~ocp_dance.ocp.problem.make_problem`.
        window_s, overlap_s: [s] window length and overlap.
        progress: callable(str) for one line per window, or None.
        codegen: compile the derivative functions (:func:`~ocp_dance.ocp.transcription.transcribe`).
        guess: a Motion of the same robot over the dance (the baseline's) to start every
            window from (:func:`guess_from_motion`) instead of the IK nominal; the overlap with
            the previous window still starts from that window's solution.
        **problem_kw: passed to ``make_problem`` (weights, margins, landing, solver_options...).

    Returns:
        The assembled :class:`SolveResult` over the dance; on the first failed window, that
        window's result (``success`` False, its window in ``stats["window"]``): nothing after
        it is solved, nothing claims success.
    """
    say = progress or (lambda s_: None)
    seq = tasks.sequence
    t0, t1 = min(t.t0 for t in seq), max(t.tf for t in seq)
    plan = plan_windows(tasks, t0, t1, window_s, overlap_s)
    full = make_problem(robot, tasks, window=(t0, t1), dt_ocp=dt_ocp, upper=upper, **problem_kw)
    driven = full.driven_joints
    parts: list[tuple[SolveResult, int]] = []
    initial = None
    stats = {"windows": [], "n_knots": full.n_knots}
    t_all = time.perf_counter()
    for i, (a, j, b) in enumerate(plan):
        last = i == len(plan) - 1
        p = make_problem(robot, tasks, window=(a, b), dt_ocp=dt_ocp, upper=upper, initial=initial,
                         rest_end=last, driven=driven, **problem_kw)
        nlp = transcribe(p, codegen=codegen, progress=say)
        base = guess_from_motion(nlp, guess) if guess is not None else None
        x0 = _warm_start(nlp, parts[-1][0], base) if parts else base
        r = solve(nlp, x0=x0, progress=say)
        w = {"window_s": [a, b], "junction_s": j, "n_knots": p.n_knots, "iterations": r.iterations,
             "build_s": r.build_time, "solve_s": r.solve_time, "success": r.success, "status": r.status,
             "violated": r.violated, "collision_rounds": r.stats.get("collision_rounds", 0)}
        stats["windows"].append(w)
        say(f"window {i + 1}/{len(plan)} [{a:.2f}, {b:.2f}] s: {r.summary()}")
        if not r.success:
            r.stats = {**r.stats, **stats, "window": [a, b], "failed_window": i}
            return r
        kj = int(np.argmin(np.abs(p.knots - j)))
        parts.append((r, kj))
        if not last:
            nlp = r.nlp
            qf = np.array(r.q[kj])
            vf = np.zeros(robot.nv)
            af = np.zeros(robot.nv)
            vf[nlp.v_idx] = r.v[kj]
            af[nlp.v_idx] = r.a[kj]
            initial = InitialState(qf, vf, af, r.stance[kj].copy())
    return _assemble(full, parts, stats, time.perf_counter() - t_all)


def guess_from_motion(nlp, motion) -> np.ndarray:
    """(n_x,) initial guess of a window from a Motion (e.g. the baseline's): at each knot the
    free joints' offsets from the nominal (the Motion interpolated on the manifold),
    velocities and accelerations (the evaluator's differences on the manifold,
    :func:`~ocp_dance.zmp.finite_difference_derivatives`, at its samples, interpolated);
    forces, stance poses and the root's acceleration increments as in the nominal guess (the
    weight shared by the loaded feet, the plan's stances, zero). Clipped into the bounds.

    Raises:
        ValueError: the Motion is of another robot or does not cover the window.
    """
    import pinocchio as pin

    P = nlp.problem
    robot = P.robot
    if motion.robot != robot.name or motion.q.shape[1] != robot.nq:
        raise ValueError(f"guess motion is for {motion.robot} (nq {motion.q.shape[1]}), not {robot.name}")
    t0, t1 = P.window
    if motion.t[0] > t0 + 1e-9 or motion.t[-1] < t1 - 1e-9:
        raise ValueError(f"guess motion covers [{motion.t[0]:.3f}, {motion.t[-1]:.3f}] s, not the window [{t0:.3f}, {t1:.3f}] s")
    model, fullm = nlp.twin.model, robot.model
    fr = nlp.tv_free
    K = P.n_knots
    nz = len(nlp.x0) // K
    Z = nlp.x0.reshape(K, nz).T.copy()
    tt, Q = np.asarray(motion.t, float), np.asarray(motion.q, float)

    # the Motion's samples over the window (one beyond each end), their velocities and
    # accelerations by the evaluator's differences on the manifold
    from ..zmp import finite_difference_derivatives

    lo = max(int(np.searchsorted(tt, t0)) - 2, 0)
    hi = min(int(np.searchsorted(tt, t1)) + 2, len(tt))
    ts, Qs = tt[lo:hi], Q[lo:hi]
    V, A = finite_difference_derivatives(fullm, Qs, float(ts[1] - ts[0]))
    sl = {n: nlp.x_blocks[n][0] for n in ("dq", "v", "a")}
    for k, t in enumerate(P.knots):
        i = int(np.clip(np.searchsorted(ts, t) - 1, 0, len(ts) - 2))
        w = float(np.clip((t - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0))
        q = pin.interpolate(fullm, Qs[i], Qs[i + 1], w)[nlp.q_idx]
        Z[sl["dq"], k] = pin.difference(model, nlp.q_nom[:, k], q)[fr]
        Z[sl["v"], k] = ((1 - w) * V[i] + w * V[i + 1])[nlp.v_idx][fr]
        Z[sl["a"], k] = ((1 - w) * A[i] + w * A[i + 1])[nlp.v_idx][fr]
    return np.clip(Z.T.reshape(-1), nlp.lbx, nlp.ubx)


def _warm_start(nlp, prev: SolveResult, base: np.ndarray | None = None) -> np.ndarray:
    """Initial guess of a window: the previous window's solution on the knots they share
    (the overlap, same times), ``base`` (default the window's own nominal guess) after it."""
    import pinocchio as pin

    P = nlp.problem
    K = P.n_knots
    nz = len(nlp.x0) // K
    Z = (nlp.x0 if base is None else base).reshape(K, nz).T.copy()
    Zp = prev.x.reshape(len(prev.t), -1).T
    model = nlp.twin.model
    fr = nlp.tv_free
    dq_rows = nlp.x_blocks["dq"][0]
    for k, t in enumerate(P.knots):
        j = int(np.argmin(np.abs(prev.t - t)))
        if abs(prev.t[j] - t) > 1e-9:
            break
        Z[:, k] = Zp[:, j]
        Z[dq_rows, k] = pin.difference(model, nlp.q_nom[:, k], prev.q_reduced[j])[fr]
    return np.clip(Z.T.reshape(-1), nlp.lbx, nlp.ubx)


def _assemble(full, parts, stats, wall: float) -> SolveResult:
    """One SolveResult over the dance from the windows' results kept up to their junctions."""
    keep = [(r, slice(0, kj + (1 if idx == len(parts) - 1 else 0)))
            for idx, (r, kj) in enumerate(parts)]
    cat = {name: np.concatenate([getattr(r, name)[sl] for r, sl in keep])
           for name in ("t", "q", "q_reduced", "v", "a", "forces", "stance", "jerk")}
    if len(cat["t"]) != full.n_knots or np.abs(cat["t"] - full.knots).max() > 1e-9:
        raise RuntimeError("window grids do not match the dance's knot grid")
    first = parts[0][0]
    viol: dict[str, float] = {}
    for r, _ in parts:
        for g, v in r.violations.items():
            viol[g] = max(viol.get(g, 0.0), v)
    costs: dict[str, float] = {}
    for r, _ in parts:
        for g, v in r.cost_terms.items():
            costs[g] = costs.get(g, 0.0) + v
    stats = {**stats, "wall_s": wall, "n_windows": len(parts)}
    res = dataclasses.replace(
        first, problem=full, success=all(r.success for r, _ in parts),
        solver_success=all(r.solver_success for r, _ in parts),
        status=", ".join(sorted({r.status for r, _ in parts})),
        iterations=sum(r.iterations for r, _ in parts), build_time=sum(r.build_time for r, _ in parts),
        solve_time=sum(r.solve_time for r, _ in parts), violations=viol,
        violated=sorted((g for g, v in viol.items() if v > first.tol_check), key=lambda g: -viol[g]),
        cost=sum(r.cost for r, _ in parts), cost_terms=costs, x=np.zeros(0), best_x=None, stats=stats, **cat)
    return res
