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

from ..tasks.model import FEET, Stand, TaskSequence
from .problem import InitialState, make_problem
from .solve import SolveResult, solve
from .transcription import transcribe

__all__ = ["default_workers", "guess_from_motion", "plan_seams", "plan_windows", "solve_dance", "window_job"]


def _double_support_times(tasks: TaskSequence) -> list[float]:
    """[s] the half times of the STANDs: both feet on the floor on both sides, away from any
    contact switch (a window that starts at a landing or a lift-off inherits a state fixed
    exactly at the switch, which IPOPT handles badly)."""
    return sorted(0.5 * (t.t0 + t.tf) for t in tasks.sequence if isinstance(t, Stand))


#: a last window may be up to this many times ``window_s`` long rather than leave a short one
LAST_WINDOW_STRETCH = 1.25


def plan_windows(tasks: TaskSequence, t_start: float, t_end: float, window_s: float = 20.0,
                 overlap_s: float = 1.5) -> list[tuple[float, float, float]]:
    """Windows ``(start, junction, end)`` [s] covering [t_start, t_end].

    Window i spans [start_i, end_i]; its motion is kept on [start_i, junction_i] and window
    i+1 starts at ``junction_i`` (the last window's junction is its end). Ends and junctions
    are STAND half times (knots of every grid, both feet down, away from contact switches),
    the end about ``window_s`` after the start, the junction about ``overlap_s`` before the
    end. The rest of the dance is one last window when it is at most ``window_s + overlap_s``
    long, or at most :data:`LAST_WINDOW_STRETCH` x ``window_s``: IPOPT takes about 30
    iterations per window whatever its length, and a short remainder window paid them too (the
    76-s doubled default dance: four windows of about 20 s and one of 6 s with 29 iterations;
    now four, 167 -> 136 iterations, but those iterations were cheap: 2 % fewer
    knot-iterations).
    """
    last = max(window_s + overlap_s, LAST_WINDOW_STRETCH * window_s)
    if t_end - t_start <= last:
        return [(t_start, t_end, t_end)]
    cands = np.array([b for b in _double_support_times(tasks) if t_start < b < t_end])
    out = []
    a = t_start
    while True:
        if t_end - a <= last or not len(cands):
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


def plan_seams(tasks: TaskSequence, plan: list[tuple[float, float, float]],
               overlap_s: float = 1.5) -> list[tuple[float, float, float]] | None:
    """For windows solved apart (:func:`solve_dance` with ``workers`` > 1): per junction j of
    ``plan`` (:func:`plan_windows`), ``(start, c1, c2)`` [s]; None if some junction has none.

    The seam [c1, c2] (STAND half times, c1 <= j <= c2) is re-solved from window i's state at
    c1 to window i+1's at c2: window i is kept up to c1, the seam from c1 to c2, window i+1
    from c2. Each foot must lift off inside the seam (the two windows place the feet apart,
    free landing poses, and a foot that stood through the seam would have to stand at both
    places); of those, the shortest seam nearest the junction. Window i+1 starts from a free
    state at ``start``, a STAND half time about ``overlap_s / 2`` before c1 (at least c1), so
    its state at c2 is not its free start's; c1 is inside window i, c2 before the next seam.
    """
    cands = np.array(_double_support_times(tasks))
    lifts = {side: np.array(sorted(st.t0 for st in tasks.steps if st.foot == side)) for side in FEET}
    out = []
    lo_bound = plan[0][0] + 0.5  # c1 > the previous part's start (window i's own start or the last c2)
    for i, (a, j, b) in enumerate(plan[:-1]):
        hi_bound = plan[i + 1][1] - 0.5 if i + 2 < len(plan) else plan[i + 1][2]
        c1s = cands[(cands > lo_bound - 1e-9) & (cands <= j + 1e-9)]
        c2s = cands[(cands >= j - 1e-9) & (cands <= hi_bound + 1e-9)]
        best = None
        for c1 in c1s:
            for c2 in c2s[c2s > c1 + 1e-9]:
                if not all(((L > c1) & (L < c2)).any() for L in lifts.values()):
                    continue
                score = (c2 - c1) + abs(0.5 * (c1 + c2) - j)
                if best is None or score < best[0]:
                    best = (score, float(c1), float(c2))
        if best is None:
            return None
        _, c1, c2 = best
        starts = cands[(cands > lo_bound - 1e-9) & (cands <= c1 + 1e-9)]
        start = float(starts[np.argmin(np.abs(starts - (c1 - overlap_s / 2)))]) if len(starts) else c1
        out.append((start, c1, c2))
        lo_bound = c2
    return out


#: What the windows of one dance share (set before the worker processes fork, so they inherit
#: it, the compiled functions included, instead of receiving it).
_CTX: dict = {}


def _window(spec: dict, ctx: dict | None = None) -> SolveResult:
    """Solve one window or seam of the dance in ``ctx`` (default ``_CTX``). ``spec``: ``window``
    (a, b) [s], ``initial`` / ``final`` (InitialState or None), ``rest_end``, ``warm``
    [(SolveResult, t_lo, t_hi)] to start from on their knots."""
    c = _CTX if ctx is None else ctx
    p = make_problem(c["robot"], c["tasks"], window=spec["window"], dt_ocp=c["dt_ocp"], upper=c["upper"],
                     initial=spec.get("initial"), final=spec.get("final"), rest_start=spec.get("rest_start", True),
                     rest_end=spec.get("rest_end", False), driven=c["driven"], **c["problem_kw"])
    nlp = transcribe(p, codegen=c["codegen"], progress=c["say"])
    base = guess_from_motion(nlp, c["guess"]) if c["guess"] is not None else None
    x0 = _warm_start(nlp, spec["warm"], base) if spec.get("warm") else base
    return solve(nlp, x0=x0, progress=c["say"])


def _window_stripped(spec: dict, ctx: dict) -> SolveResult:
    """:func:`_window` in a worker process: the per-knot evaluations on the process's share of
    the CPUs (``ctx["threads"]``), the result without its transcription (CasADi graphs do not
    cross processes; the arrays do)."""
    import os

    os.environ["OCP_DANCE_THREADS"] = str(ctx["threads"])
    r = _window(spec, ctx)
    return dataclasses.replace(r, nlp=None, problem=None)


def _window_apart(spec: dict) -> SolveResult:
    """One window or seam in a process forked from the one that set ``_CTX`` (inherited, the
    compiled functions with it)."""
    return _window_stripped(spec, _CTX)


#: the parts of ``_CTX`` a window needs, all picklable (a process that did not fork from the
#: one that set them receives them with each job)
_JOB_KEYS = ("robot", "tasks", "upper", "dt_ocp", "driven", "codegen", "guess", "problem_kw", "threads")


def window_job(job) -> SolveResult:
    """One window or seam of a dance, solved in any process: ``job`` is ``(context, spec)`` as
    :func:`solve_dance` hands them to its ``executor`` (the robot, the tasks, the arms' motion,
    the options and the window's spec, all picklable: nothing is inherited, so a spawned
    process or another machine's worker can solve it; the compiled derivatives come from the
    disk cache there, or are compiled once). No progress lines; the result without its
    transcription."""
    ctx, spec = job
    return _window_stripped(spec, {**ctx, "say": None})


def _state_at(r: SolveResult, k: int, v_idx: np.ndarray, nv: int) -> InitialState:
    """The full state of a window's result at its knot k (a junction or a seam end); v_idx:
    the twin's velocity indices into the full v."""
    vf = np.zeros(nv)
    af = np.zeros(nv)
    vf[v_idx] = r.v[k]
    af[v_idx] = r.a[k]
    return InitialState(np.array(r.q[k]), vf, af, r.stance[k].copy())


def _knot(r: SolveResult, t: float) -> int:
    k = int(np.argmin(np.abs(r.t - t)))
    if abs(r.t[k] - t) > 1e-9:
        raise RuntimeError(f"{t:.3f} s is not a knot of the window [{r.t[0]:.3f}, {r.t[-1]:.3f}] s")
    return k


def default_workers() -> int:
    """Processes for windows solved apart: ``OCP_DANCE_WORKERS`` if set, else 1 (the windows
    one after the other, each from the previous one's junction state). Solving apart pays
    only where the windows are long against their seams: measured on 2 cores, the default
    dance 75.5 -> 66.0 s, a 7-s walk in 4-s windows 21.7 -> 24.8 s."""
    from ..util import env_count

    return env_count("OCP_DANCE_WORKERS") or 1


def solve_dance(robot, tasks: TaskSequence, upper=None, dt_ocp: float = 0.04, window_s: float = 20.0,
                overlap_s: float = 1.5, progress=None, codegen: bool = False, guess=None,
                workers: int | None = None, executor=None, **problem_kw) -> SolveResult:
    """Solve the whole dance window by window (:func:`plan_windows`) and assemble the result.

    With one worker the windows form a chain: window i+1 starts at window i's junction from
    window i's state there. With more, the windows are independent (window i+1 starts earlier,
    from a free state, :func:`plan_seams`) and are solved at once on ``workers`` processes;
    then each seam is re-solved between the two windows' states (also at once) and the dance
    is joined from windows and seams (C2 at every join: the seams' end states are fixed).

    Args:
        robot, tasks, upper, dt_ocp: as :func:`~ocp_dance.ocp.problem.make_problem`.
        window_s, overlap_s: [s] window length and overlap.
        progress: callable(str) for one line per window, or None.
        codegen: compile the derivative functions (:func:`~ocp_dance.ocp.transcription.transcribe`).
        guess: a Motion of the same robot over the dance (the baseline's) to start every
            window from (:func:`guess_from_motion`) instead of the IK nominal; the overlap with
            the previous window still starts from that window's solution.
        workers: processes (default :func:`default_workers`; at most one per window).
        executor: with more than one worker, what solves the windows and seams: anything with
            ``concurrent.futures``' ``map(fn, iterable)`` (a spawn pool, a distributed engine's
            pool), given :func:`window_job` and self-contained ``(context, spec)`` jobs; default
            a pool of ``workers`` processes forked from this one (they inherit the compiled
            functions).
        **problem_kw: passed to ``make_problem`` (weights, margins, landing, solver_options...).

    Returns:
        The assembled :class:`SolveResult` over the dance; on a failed window (or seam), that
        window's result (``success`` False, its window in ``stats["window"]``): nothing claims
        success.
    """
    say = progress or (lambda s_: None)
    seq = tasks.sequence
    t0, t1 = min(t.t0 for t in seq), max(t.tf for t in seq)
    plan = plan_windows(tasks, t0, t1, window_s, overlap_s)
    full = make_problem(robot, tasks, window=(t0, t1), dt_ocp=dt_ocp, upper=upper, **problem_kw)
    _CTX.clear()
    _CTX.update(robot=robot, tasks=tasks, upper=upper, dt_ocp=dt_ocp, driven=full.driven_joints, codegen=codegen,
                guess=guess, problem_kw=problem_kw, say=say)
    n_work = min(default_workers() if workers is None else int(workers), len(plan))
    stats = {"windows": [], "n_knots": full.n_knots, "workers": n_work}
    t_all = time.perf_counter()
    if n_work <= 1:
        return _chain(full, plan, stats, t_all)
    return _apart(full, plan, overlap_s, n_work, stats, t_all, executor)


def _window_stats(r: SolveResult, a: float, b: float, kind: str, **extra) -> dict:
    return {"kind": kind, "window_s": [a, b], **extra, "n_knots": len(r.t), "iterations": r.iterations,
            "build_s": r.build_time, "solve_s": r.solve_time, "success": r.success, "status": r.status,
            "violated": r.violated, "collision_rounds": r.stats.get("collision_rounds", 0)}


def _failed(r: SolveResult, stats: dict, a: float, b: float, i: int) -> SolveResult:
    r.stats = {**r.stats, **stats, "window": [a, b], "failed_window": i}
    return r


def _chain(full, plan, stats, t_all) -> SolveResult:
    """The windows one after the other, each from the previous one's junction state."""
    say = _CTX["say"]
    parts: list[tuple[SolveResult, int, int]] = []
    initial = None
    for i, (a, j, b) in enumerate(plan):
        last = i == len(plan) - 1
        warm = [(parts[-1][0], a - 1e-9, b + 1e-9)] if parts else None
        r = _window({"window": (a, b), "initial": initial, "rest_end": last, "warm": warm})
        stats["windows"].append(_window_stats(r, a, b, "window", junction_s=j))
        say(f"window {i + 1}/{len(plan)} [{a:.2f}, {b:.2f}] s: {r.summary()}")
        if not r.success:
            return _failed(r, stats, a, b, i)
        kj = _knot(r, j)
        parts.append((r, 0, kj if not last else len(r.t)))
        if not last:
            initial = _state_at(r, kj, r.nlp.v_idx, full.robot.nv)
    return _assemble(full, parts, stats, time.perf_counter() - t_all)


def _apart(full, plan, overlap_s, n_work, stats, t_all, executor=None) -> SolveResult:
    """The windows at once on ``n_work`` processes (or ``executor``), then the seams between them
    at once."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    say = _CTX["say"]
    seams = plan_seams(full.tasks, plan, overlap_s)
    if seams is None:
        say("windows solved one after the other: some junction has no seam in which both feet step")
        stats["workers"] = 1
        return _chain(full, plan, stats, t_all)
    # window i from its start (its seam's, plan_seams) to its planned end
    spans = [(plan[0][0], plan[0][2])] + [(s[0], w[2]) for s, w in zip(seams, plan[1:])]
    n = len(plan)
    say(f"{n} windows solved apart on {n_work} processes, then {len(seams)} seam(s) between them")
    # the functions built (compiled) once, here, by a 1-s transcription: the workers inherit
    # them, and the joined result keeps it (to_motion samples the interpolant with its twin and
    # sole corners, the same for every window of the dance)
    probe = transcribe(make_problem(full.robot, full.tasks, window=(spans[0][0], min(spans[0][1], spans[0][0] + 1.0)),
                                    dt_ocp=full.dt_ocp, upper=_CTX["upper"], driven=full.driven_joints,
                                    **_CTX["problem_kw"]), codegen=_CTX["codegen"], progress=say)
    v_idx = probe.v_idx
    from .transcription import threads

    _CTX["threads"] = max(1, threads() // n_work)
    specs = [{"window": (a, b), "initial": None, "rest_start": i == 0, "rest_end": i == n - 1}
             for i, (a, b) in enumerate(spans)]
    pool = ProcessPoolExecutor(max_workers=n_work, mp_context=mp.get_context("fork")) if executor is None else None
    ctx = {k: _CTX[k] for k in _JOB_KEYS}

    def run(ss):
        if pool is not None:  # forked: the workers inherit _CTX and the compiled functions
            return list(pool.map(_window_apart, ss))
        return list(executor.map(window_job, [(ctx, s_) for s_ in ss]))

    try:
        wins = run(specs)
        for i, ((a, b), r) in enumerate(zip(spans, wins)):
            stats["windows"].append(_window_stats(r, a, b, "window"))
            say(f"window {i + 1}/{n} [{a:.2f}, {b:.2f}] s: {r.summary()}")
            if not r.success:
                r.problem = full
                return _failed(r, stats, a, b, i)
        sspecs = []
        for i, (start, c1, c2) in enumerate(seams):
            wa, wb = wins[i], wins[i + 1]
            j = plan[i][1]
            sspecs.append({"window": (c1, c2), "initial": _state_at(wa, _knot(wa, c1), v_idx, full.robot.nv),
                           "final": _state_at(wb, _knot(wb, c2), v_idx, full.robot.nv), "rest_end": False,
                           "warm": [(wa, c1 - 1e-9, j - 1e-9), (wb, j - 1e-9, c2 + 1e-9)]})
        sres = run(sspecs)
    finally:
        if pool is not None:
            pool.shutdown()
    for i, ((_s, c1, c2), r) in enumerate(zip(seams, sres)):
        stats["windows"].append(_window_stats(r, c1, c2, "seam"))
        say(f"seam {i + 1}/{len(seams)} [{c1:.2f}, {c2:.2f}] s: {r.summary()}")
        if not r.success:
            r.problem = full
            return _failed(r, stats, c1, c2, n + i)
    parts = []
    k_from = 0
    for i, r in enumerate(wins):
        k_to = _knot(r, seams[i][1]) if i < len(seams) else len(r.t)
        parts.append((r, k_from, k_to))
        if i < len(seams):
            parts.append((sres[i], 0, len(sres[i].t) - 1))
            k_from = _knot(wins[i + 1], seams[i][2])
    res = _assemble(full, parts, stats, time.perf_counter() - t_all)
    res.nlp = probe
    return res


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


def _warm_start(nlp, warm, base: np.ndarray | None = None) -> np.ndarray:
    """Initial guess of a window: ``warm`` [(SolveResult, t_lo, t_hi)], each result on its
    knots in (t_lo, t_hi] that the window shares (same times), ``base`` (default the window's
    own nominal guess) elsewhere."""
    import pinocchio as pin

    P = nlp.problem
    K = P.n_knots
    nz = len(nlp.x0) // K
    Z = (nlp.x0 if base is None else base).reshape(K, nz).T.copy()
    model = nlp.twin.model
    fr = nlp.tv_free
    dq_rows = nlp.x_blocks["dq"][0]
    for prev, t_lo, t_hi in warm:
        Zp = prev.x.reshape(len(prev.t), -1).T
        for k, t in enumerate(P.knots):
            if not t_lo < t <= t_hi:
                continue
            j = int(np.argmin(np.abs(prev.t - t)))
            if abs(prev.t[j] - t) > 1e-9:
                continue
            Z[:, k] = Zp[:, j]
            Z[dq_rows, k] = pin.difference(model, nlp.q_nom[:, k], prev.q_reduced[j])[fr]
    return np.clip(Z.T.reshape(-1), nlp.lbx, nlp.ubx)


def _assemble(full, parts, stats, wall: float) -> SolveResult:
    """One SolveResult over the dance from the parts ``(result, k_from, k_to)``: each result's
    knots k_from..k_to-1, in order."""
    keep = [(r, slice(ka, kb)) for r, ka, kb in parts]
    cat = {name: np.concatenate([getattr(r, name)[sl] for r, sl in keep])
           for name in ("t", "q", "q_reduced", "v", "a", "forces", "stance", "jerk")}
    if len(cat["t"]) != full.n_knots or np.abs(cat["t"] - full.knots).max() > 1e-9:
        raise RuntimeError("window grids do not match the dance's knot grid")
    first = parts[0][0]
    viol: dict[str, float] = {}
    for r, _, _ in parts:
        for g, v in r.violations.items():
            viol[g] = max(viol.get(g, 0.0), v)
    costs: dict[str, float] = {}
    for r, _, _ in parts:
        for g, v in r.cost_terms.items():
            costs[g] = costs.get(g, 0.0) + v
    stats = {**stats, "wall_s": wall, "n_windows": len(parts)}
    rs = [r for r, _, _ in parts]
    res = dataclasses.replace(
        first, problem=full, success=all(r.success for r in rs),
        solver_success=all(r.solver_success for r in rs),
        status=", ".join(sorted({r.status for r in rs})),
        iterations=sum(r.iterations for r in rs), build_time=sum(r.build_time for r in rs),
        solve_time=sum(r.solve_time for r in rs), violations=viol,
        violated=sorted((g for g, v in viol.items() if v > first.tol_check), key=lambda g: -viol[g]),
        cost=sum(r.cost for r in rs), cost_terms=costs, x=np.zeros(0), best_x=None, stats=stats, **cat)
    return res
