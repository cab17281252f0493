"""``ocp-dance bench``: speed of the OCP against the baseline, measured in one run.

For one problem file (default: the embedded synthetic dance on Talos) it times, in the same
process and one after the other (so the machine's load is shared alike):

1. preparation (capture, recognition, retargeting), once;
2. the baseline (paper §5) over the whole dance;
3. the OCP on an excerpt (the first ``excerpt_s`` seconds of the motion, one window);
4. the OCP over the whole dance (windows as in the problem's ``[ocp]`` table);

5. the OCP over the whole dance doubled (:func:`doubled`: the task sequence and the arms'
   motion repeated once, the second copy continuing from where the first one ends);
6. the limit: the Pinocchio work one IPOPT iteration stands for, measured in the same process
   (:func:`pinocchio_limit`: per knot, the analytic centroidal-dynamics derivatives, the RNEA
   derivatives, the two soles' frame Jacobians and the frame placements, on the OCP's own
   model, times the whole dance's knots);
7. the linear algebra of a structure-exploiting solver against IPOPT's (:func:`kkt_probe`):
   FATROP (casadi's, a Riccati recursion over the stages) and IPOPT with MUMPS on one
   synthetic multiple-shooting OCP with the stage dimensions the transcription would have in
   FATROP's stage form (state: dq, v, a, stance poses; control: corner-ray weights, the
   acceleration increment of every free direction, stance jumps; the excerpt's own rows per
   knot and the density of its Jacobian), beside the excerpt's own IPOPT + MUMPS time per
   knot-iteration (its wall time less the derivative evaluations);

and reports, for each OCP run: knots, windows, build time (transcription + solver set-up,
including any C compilation; ``compile_cache_hit`` tells), solve time, iterations, time per
iteration, per-knot time per iteration, and the ratios full / excerpt, OCP / baseline,
doubled / full and OCP / baseline (on the wall clock of the whole-dance solves: windows solved
apart on several processes (``[ocp] workers``) overlap in time, so the windows' build + solve
sums, also reported, exceed it) and the whole dance's time per iteration over the limit
(``full_per_iteration_over_limit``, as the issue defines it: the windows' iterations each
cover about one window's knots, so ``full_per_knot_iteration_over_limit`` divides the solve
time by the knot-iterations instead).
The compiled derivative functions are warmed up first (one throw-away 1-s transcription), so
the timed builds measure the transcription, not the one-off C compilation, which is reported
on its own.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

__all__ = ["TARGETS", "run_bench", "doubled", "kkt_probe", "pinocchio_limit", "target_verdicts"]


def doubled(seq, upper_t, upper_q):
    """The task sequence danced twice in a row, with the arms' motion: every task of the second
    copy shifted by the dance's duration T (its STEPs land on their own support feet, so it
    continues from where the first copy ends); the first copy's closing STAND and the second's
    opening one become one. Returns (sequence, upper_t, upper_q)."""
    import copy

    import numpy as np

    from .tasks.model import MidPoint, Squat, Stand, Step

    T = max(t.tf for t in seq.tasks)
    first = copy.deepcopy(seq.tasks)
    second = []
    for t in copy.deepcopy(seq.tasks):
        t.t0 += T
        t.tf += T
        if isinstance(t, Squat):
            t.t1 += T
        if isinstance(t, Step) and t.mid is not None:
            t.mid = MidPoint(t.mid.t1 + T, list(t.mid.r1), list(t.mid.rpy1))
        second.append(t)
    last = max((t for t in first if not isinstance(t, Squat)), key=lambda x: x.tf)
    opening = min((t for t in second if not isinstance(t, Squat)), key=lambda x: x.t0)
    if isinstance(last, Stand) and isinstance(opening, Stand):
        last.tf = opening.tf
        second.remove(opening)
    out = copy.copy(seq)
    out.tasks = sorted(first + second, key=lambda x: x.t0)
    out.extra = dict(seq.extra)
    t = np.asarray(upper_t, float)
    q = np.asarray(upper_q, float)
    keep = t + T > t[-1] + 1e-9
    return out, np.concatenate([t, t[keep] + T]), np.concatenate([q, q[keep]])


def pinocchio_limit(model, sole_frames, n_samples: int = 200, seed: int = 0) -> dict:
    """Per knot [s], median over ``n_samples`` random states near the neutral configuration:
    ``computeCentroidalDynamicsDerivatives``, ``computeRNEADerivatives``, the two soles'
    ``getFrameJacobian`` (after ``computeJointJacobians``) and ``framesForwardKinematics``,
    on ``model`` (Pinocchio's analytic algorithms, what one iteration of the OCP needs per knot
    at least)."""
    import numpy as np
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    data = model.createData()
    fids = [model.getFrameId(f) for f in sole_frames]
    q0 = pin.neutral(model)
    algos = {
        "centroidal_dynamics_derivatives": lambda q, v, a: pin.computeCentroidalDynamicsDerivatives(model, data, q, v, a),
        "rnea_derivatives": lambda q, v, a: pin.computeRNEADerivatives(model, data, q, v, a),
        "sole_jacobians": lambda q, v, a: (pin.computeJointJacobians(model, data, q),
                                           [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in fids]),
        "frame_placements": lambda q, v, a: pin.framesForwardKinematics(model, data, q),
    }
    times = {k: [] for k in algos}
    for _ in range(n_samples):
        q = pin.integrate(model, q0, 0.1 * rng.standard_normal(model.nv))
        v, a = rng.standard_normal(model.nv), rng.standard_normal(model.nv)
        for k, f in algos.items():
            t0 = time.perf_counter()
            f(q, v, a)
            times[k].append(time.perf_counter() - t0)
    per = {k: float(np.median(x)) for k, x in times.items()}
    return {"per_knot_s": float(sum(per.values())), "per_knot_by_algorithm_s": per, "nv": int(model.nv),
            "n_samples": n_samples}


def kkt_probe(nx: int, nu: int, n_eq: int, n_ineq: int, n_stages: int = 60, density: float = 0.25,
              max_iter: int = 15, seed: int = 0) -> dict:
    """Per stage and iteration [s], the search-direction time of FATROP and of IPOPT with MUMPS
    on one synthetic OCP: ``n_stages`` stages of ``nx`` states and ``nu`` controls, dynamics
    ``x_k+1 = A x_k + B u_k + 0.01 sin(x_k)``, per stage ``n_eq`` equality and ``n_ineq``
    two-sided inequality rows linear in (x_k, u_k) with a small quadratic term, the blocks
    random with ``density`` of nonzeros, a quadratic cost with a cosine term, a fixed initial
    state; ``max_iter`` iterations of each solver from the same start (iterations, not
    convergence: the linear algebra per iteration is what is compared).

    FATROP's figure is its own ``compute_sd_time`` (factorisations and solves of the Riccati
    recursion, regularisation retries included); IPOPT's is its wall time less casadi's
    function evaluations (MUMPS, IPOPT's own vector work). Returned with the dimensions and
    the blasfeo kernels FATROP runs on (casadi's wheel: ``generic`` 4x4 C kernels unless it
    ships an optimised target)."""
    import casadi as ca
    import numpy as np

    rng = np.random.default_rng(seed)

    def sparse_block(r, c):
        return rng.standard_normal((r, c)) * (rng.random((r, c)) < density)

    A = np.eye(nx) + 0.1 * sparse_block(nx, nx) / np.sqrt(nx)
    B = 0.1 * sparse_block(nx, nu)
    C, D = sparse_block(n_eq, nx + nu), sparse_block(n_ineq, nx + nu)
    xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    xu = ca.vertcat(xs, us)
    dyn = ca.Function("F", [xs, us], [ca.mtimes(ca.DM(A), xs) + ca.mtimes(ca.DM(B), us) + 0.01 * ca.sin(xs)])
    path = ca.Function("G", [xs, us], [ca.vertcat(ca.mtimes(ca.DM(C), xu) + 0.01 * ca.sumsqr(xs), ca.mtimes(ca.DM(D), xu))])
    cost = ca.Function("L", [xs, us], [ca.sumsqr(xu) + 0.1 * ca.sum1(ca.cos(xs))])
    N = n_stages - 1
    X = [ca.SX.sym(f"x{k}", nx) for k in range(n_stages)]
    U = [ca.SX.sym(f"u{k}", nu) for k in range(n_stages)]
    w, g, lbg, ubg, f = [], [], [], [], 0
    for k in range(n_stages):
        w += [X[k], U[k]]
        if k < N:  # FATROP's gap-closing form: x_k+1 - F(x_k, u_k)
            g.append(X[k + 1] - dyn(X[k], U[k]))
            lbg += [0.0] * nx
            ubg += [0.0] * nx
        g.append(path(X[k], U[k]))
        lbg += [0.0] * n_eq + [-1.0] * n_ineq
        ubg += [0.0] * n_eq + [1.0] * n_ineq
        f += cost(X[k], U[k])
    nlp = {"x": ca.vertcat(*w), "f": f, "g": ca.vertcat(*g)}
    n = nlp["x"].numel()
    lbx, ubx = np.full(n, -10.0), np.full(n, 10.0)
    lbx[:nx] = ubx[:nx] = 0.5
    args = dict(x0=0.0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    out = {"nx": nx, "nu": nu, "n_eq": n_eq, "n_ineq": n_ineq, "n_stages": n_stages, "density": density,
           "max_iter": max_iter, "blasfeo_kernels": _blasfeo_kernels()}
    fat = ca.nlpsol("probe_fatrop", "fatrop", nlp, {
        "structure_detection": "manual", "N": N, "nx": [nx] * n_stages, "nu": [nu] * n_stages,
        "ng": [n_eq + n_ineq] * n_stages, "print_time": False,
        "fatrop": {"max_iter": max_iter, "print_level": 0, "tol": 1e-8}})
    fat(**args)
    st = fat.stats()
    its = max(int(st["iter_count"]), 1)
    out["fatrop_iterations"] = its
    out["fatrop_sd_per_stage_iteration_s"] = float(st["fatrop"]["compute_sd_time"]) / its / n_stages
    from .ocp.solve import IPOPT_DEFAULTS

    # IPOPT as the OCP runs it (MUMPS and its settings), for the same iterations
    ip = ca.nlpsol("probe_ipopt", "ipopt", nlp, {"print_time": False, "ipopt": {
        **IPOPT_DEFAULTS, "max_iter": max_iter, "print_level": 0, "tol": 1e-8}})
    t0 = time.perf_counter()
    ip(**args)
    wall = time.perf_counter() - t0
    st = ip.stats()
    its = max(int(st["iter_count"]), 1)
    out["ipopt_iterations"] = its
    out["ipopt_sd_per_stage_iteration_s"] = max(wall - _wall_of(st, "t_wall_nlp"), 0.0) / its / n_stages
    out["fatrop_over_ipopt"] = out["fatrop_sd_per_stage_iteration_s"] / max(out["ipopt_sd_per_stage_iteration_s"], 1e-12)
    return out


def _wall_of(stats: dict, prefix: str) -> float:
    """[s] the sum of a casadi solver's ``t_wall_*`` stats whose names start with ``prefix``
    (``"t_wall_nlp"``: its function evaluations)."""
    return sum(float(v) for k, v in stats.items() if k.startswith(prefix))


def _blasfeo_kernels() -> str:
    """Which blasfeo target casadi's FATROP links: "optimised" when the library has the wide
    AVX kernels (``kernel_dgemm_nt_8x4`` or wider), else "generic" (4x4 C kernels)."""
    import ctypes

    import casadi

    lib = next(iter(sorted(Path(casadi.__file__).parent.glob("libblasfeo.so*"))), None)
    if lib is None:
        return "unknown"
    try:
        h = ctypes.CDLL(str(lib))
    except OSError:
        return "unknown"
    wide = any(hasattr(h, f"kernel_dgemm_nt_{m}x4_lib4") for m in (8, 12))
    return "optimised" if wide else "generic"


def _stage_dims(nlp) -> dict:
    """The stage dimensions the Nlp would have in FATROP's stage form (see :func:`kkt_probe`)
    and the density of its Jacobian's stage blocks."""
    import numpy as np

    K = nlp.problem.n_knots
    nv = len(nlp.tv_free)
    nz = len(nlp.lbx) // K
    size = {name: rows for name, (_sl, (rows, _k)) in nlp.x_blocks.items()}
    nx = size["dq"] + size["v"] + size["a"] + size["s"]  # the state: dq, v, a, stance poses
    nu = size["f"] + nv + size["s"]  # corner-ray weights, every free direction's acceleration increment, stance jumps
    eq = nlp.lbg == nlp.ubg
    gap = sum(sl.stop - sl.start for name, sl in nlp.g_groups.items() if name in ("integration", "stance_hold"))
    n_eq = max(int(round((int(eq.sum()) - gap) / K)), 0)
    n_ineq = int(round(int((~eq).sum()) / K))
    nnz = nlp.functions["jac_g"].sparsity_out(1).nnz()
    density = min(1.0, nnz / K / max((n_eq + n_ineq + nx) * (nz + nx), 1))
    return {"nx": nx, "nu": nu, "n_eq": n_eq, "n_ineq": n_ineq, "density": float(density)}


def run_bench(problem_path: str | Path, excerpt_s: float = 9.0, skip_baseline: bool = False, progress=None) -> dict:
    """Run the benchmark; returns the report dict (see the module docstring)."""
    from .baseline.generate import generate, options_from_table
    from .ocp.options import ocp_options
    from .ocp.problem import make_problem
    from .ocp.solve import solve
    from .ocp.transcription import transcribe
    from .ocp.windows import plan_windows, solve_dance
    from .pipeline import prepare
    from .problem import load_problem

    say = progress or (lambda s: None)
    prob = load_problem(problem_path)
    opts = ocp_options(prob.tables.get("ocp"), prob.path)
    rep: dict = {"problem": str(prob.path), "excerpt_s": excerpt_s}
    t0 = time.perf_counter()
    prep = prepare(prob, progress=say)
    rep["prepare_s"] = time.perf_counter() - t0
    seq = prep.tasks.sequence
    t_a, t_b = seq[0].t0, seq[-1].tf
    rep["robot"] = prep.robot.name
    rep["dance_s"] = t_b - t_a
    upper = (prep.upper_t, prep.upper_q)
    kw = dict(weights=opts.weights, margins=opts.margins, landing=opts.landing,
              solver_options={"ipopt": {"max_iter": opts.max_iter}})

    if opts.codegen:
        say("bench: compiling (or loading) the derivative functions")
        t0 = time.perf_counter()
        full = make_problem(prep.robot, prep.tasks, window=(t_a, t_b), dt_ocp=opts.dt_ocp, upper=upper, **kw)
        warm = make_problem(prep.robot, prep.tasks, window=(t_a, t_a + 1.0), dt_ocp=opts.dt_ocp, upper=upper,
                            driven=full.driven_joints, **kw)
        transcribe(warm, codegen=True)
        from .ocp.codegen import compile_stats

        cs = compile_stats()
        rep["codegen_warmup_s"] = time.perf_counter() - t0
        rep["compile_cache_hit"] = all(v.get("cache_hit", False) for v in cs.values())
        rep["compile_s"] = sum(float(v.get("compile_s") or 0.0) for v in cs.values())

    if not skip_baseline:
        say("bench: baseline over the whole dance")
        bopts = options_from_table(prob.tables.get("baseline", {}), prob.path)
        t0 = time.perf_counter()
        generate(prep.robot, prep.tasks, prep.upper_t, prep.upper_q, bopts)
        rep["baseline_s"] = time.perf_counter() - t0

    say(f"bench: OCP on the first {excerpt_s:g} s")
    t0 = time.perf_counter()
    p = make_problem(prep.robot, prep.tasks, window=(t_a, min(t_b, t_a + excerpt_s)), dt_ocp=opts.dt_ocp,
                     upper=upper, rest_end=False, **kw)
    r = solve(p, codegen=opts.codegen)
    rep["excerpt"] = _ocp_figures(r, time.perf_counter() - t0, p.n_knots, 1)
    tw = r.stats.get("t_wall", {})
    evals = _wall_of(tw, "t_wall_nlp")
    callback = _wall_of(tw, "t_wall_callback")  # the best-iterate record
    rep["excerpt"]["solver_per_knot_iteration_s"] = (max(float(r.solve_time) - evals - callback, 0.0)
                                                    / max(r.iterations, 1) / p.n_knots)
    rep["excerpt"]["evaluations_per_knot_iteration_s"] = evals / max(r.iterations, 1) / p.n_knots
    stage_dims = _stage_dims(r.nlp)
    twin_model = r.nlp.twin.model  # the model the OCP's dynamics use (free + driven joints)

    say("bench: OCP over the whole dance")
    t0 = time.perf_counter()
    workers = opts.workers or None
    r = solve_dance(prep.robot, prep.tasks, upper=upper, dt_ocp=opts.dt_ocp, window_s=opts.window_s,
                    overlap_s=opts.overlap_s, codegen=opts.codegen, progress=say, workers=workers, **kw)
    n_win = len(plan_windows(prep.tasks, t_a, t_b, opts.window_s, opts.overlap_s))
    rep["full"] = _ocp_figures(r, time.perf_counter() - t0, int(r.stats.get("n_knots", len(r.t))), n_win)
    rep["full"]["windows"] = r.stats.get("windows", [])
    rep["full"]["workers"] = r.stats.get("workers", 1)
    say("bench: OCP over the whole dance, doubled")
    seq2, ut2, uq2 = doubled(prep.tasks, prep.upper_t, prep.upper_q)
    s2 = seq2.sequence
    t0 = time.perf_counter()
    r2 = solve_dance(prep.robot, seq2, upper=(ut2, uq2), dt_ocp=opts.dt_ocp, window_s=opts.window_s,
                     overlap_s=opts.overlap_s, codegen=opts.codegen, progress=say, workers=workers, **kw)
    n_win2 = len(plan_windows(seq2, s2[0].t0, s2[-1].tf, opts.window_s, opts.overlap_s))
    rep["double"] = _ocp_figures(r2, time.perf_counter() - t0, int(r2.stats.get("n_knots", len(r2.t))), n_win2)
    rep["double"]["dance_s"] = s2[-1].tf - s2[0].t0
    rep["double"]["workers"] = r2.stats.get("workers", 1)

    lim = pinocchio_limit(twin_model, prep.robot.sole_frames)
    lim["model"] = "the OCP's twin model"
    lim["n_knots"] = rep["full"]["n_knots"]
    lim["per_iteration_s"] = lim["per_knot_s"] * lim["n_knots"]
    rep["limit"] = lim
    rep["solver"] = "ipopt"
    say("bench: FATROP and IPOPT linear algebra at the OCP's stage dimensions")
    rep["kkt_probe"] = kkt_probe(**stage_dims)
    e, f = rep["excerpt"], rep["full"]
    rep["ratios"] = {
        "full_over_excerpt_knots": f["n_knots"] / e["n_knots"],
        "full_over_excerpt_build_solve": f["build_solve_s"] / e["build_solve_s"],
        "full_over_excerpt_iterations": f["iterations"] / max(e["iterations"], 1),
        "full_over_excerpt_per_iteration": f["per_iteration_s"] / e["per_iteration_s"],
    }
    # the whole-dance ratios on the wall clock (what a user waits: with windows solved apart on
    # several processes the windows' build + solve sums exceed it); the sums' ratios beside them
    rep["ratios"]["double_over_full"] = rep["double"]["wall_s"] / f["wall_s"]
    rep["ratios"]["double_over_full_sums"] = rep["double"]["build_solve_s"] / f["build_solve_s"]
    rep["ratios"]["full_per_iteration_over_limit"] = f["per_iteration_s"] / lim["per_iteration_s"]
    rep["ratios"]["full_per_knot_iteration_over_limit"] = 1e-3 * f["per_iteration_per_knot_ms"] / lim["per_knot_s"]
    if "baseline_s" in rep:
        rep["ratios"]["full_ocp_over_baseline"] = f["wall_s"] / rep["baseline_s"]
        rep["ratios"]["full_sums_over_baseline"] = f["build_solve_s"] / rep["baseline_s"]
    rep["target_build_solve_s"] = 60.0
    rep["targets"] = target_verdicts(rep["ratios"])
    return rep


#: The speed targets of the OCP (each an upper bound on a ratio of ``rep["ratios"]``).
TARGETS = {"full_ocp_over_baseline": 0.2, "full_per_iteration_over_limit": 5.0, "double_over_full": 2.2}


def target_verdicts(ratios: dict) -> dict:
    """{ratio: {"value", "target", "met"}} of the :data:`TARGETS` among ``ratios`` (a ratio the
    run did not measure, e.g. without the baseline, is left out)."""
    return {name: {"value": float(ratios[name]), "target": limit, "met": bool(ratios[name] <= limit)}
            for name, limit in TARGETS.items() if name in ratios}


def _ocp_figures(r, wall: float, n_knots: int, n_windows: int) -> dict:
    """Figures of a solve; for a chain of windows the sums over the windows solved (a failed
    chain's result is its failed window's, so the sums come from ``stats["windows"]``)."""
    wins = r.stats.get("windows") or []
    if wins:
        build = sum(w["build_s"] for w in wins)
        solve = sum(w["solve_s"] for w in wins)
        iters = sum(w["iterations"] for w in wins)
        knot_its = sum(w["iterations"] * w["n_knots"] for w in wins)
    else:
        build, solve, iters = r.build_time, r.solve_time, r.iterations
        knot_its = iters * n_knots
    return {"success": r.success, "status": r.status, "violated": r.violated, "n_knots": n_knots,
            "n_windows": n_windows, "n_windows_solved": len(wins) or 1, "build_s": build, "solve_s": solve,
            "build_solve_s": build + solve, "wall_s": wall, "iterations": iters,
            "per_iteration_s": solve / max(iters, 1),
            "per_iteration_per_knot_ms": 1e3 * solve / max(knot_its, 1)}


def format_bench(rep: dict) -> list[str]:
    """Human-readable lines of a bench report."""
    out = [f"bench {rep['problem']} ({rep['robot']}, {rep['dance_s']:.1f} s dance); prepare {rep['prepare_s']:.1f} s"]
    if "compile_s" in rep:
        out.append(f"  compiled derivatives: {'cache hit' if rep['compile_cache_hit'] else 'compiled'} "
                   f"({rep['compile_s']:.1f} s compiling, warm-up {rep['codegen_warmup_s']:.1f} s)")
    if "baseline_s" in rep:
        out.append(f"  baseline (whole dance): {rep['baseline_s']:.1f} s")
    for key, label in (("excerpt", f"OCP first {rep['excerpt_s']:g} s"), ("full", "OCP whole dance"),
                       ("double", "OCP whole dance doubled")):
        if key not in rep:
            continue
        f = rep[key]
        state = "ok" if f["success"] else f"FAILED ({f['status']}; violated: {f['violated'] or 'none'})"
        out.append(f"  {label}: {state}, {f['n_knots']} knots in {f['n_windows_solved']}/{f['n_windows']} window(s), build {f['build_s']:.1f} s + solve {f['solve_s']:.1f} s = "
                   f"{f['build_solve_s']:.1f} s, {f['iterations']} it, {f['per_iteration_s']:.3f} s/it "
                   f"({f['per_iteration_per_knot_ms']:.2f} ms/it/knot); wall {f['wall_s']:.1f} s"
                   + (f" on {f['workers']} processes" if f.get("workers", 1) > 1 else ""))
    r = rep["ratios"]
    out.append("  ratios: full/excerpt knots {:.2f}, build+solve {:.2f}, iterations {:.2f}, per iteration {:.2f}".format(
        r["full_over_excerpt_knots"], r["full_over_excerpt_build_solve"], r["full_over_excerpt_iterations"],
        r["full_over_excerpt_per_iteration"]))
    if "limit" in rep:
        lim = rep["limit"]
        by = ", ".join(f"{k} {1e6 * v:.1f}" for k, v in lim["per_knot_by_algorithm_s"].items())
        out.append(f"  limit ({lim['model']}, nv {lim['nv']}): {1e6 * lim['per_knot_s']:.1f} us per knot ({by} us) x "
                   f"{lim['n_knots']} knots = {lim['per_iteration_s'] * 1e3:.1f} ms per iteration; whole dance per "
                   f"iteration / limit {r['full_per_iteration_over_limit']:.0f}, per knot-iteration / limit "
                   f"{r['full_per_knot_iteration_over_limit']:.0f}")
        out.append(f"  doubled / whole dance (wall): {r['double_over_full']:.2f} (build + solve sums "
                   f"{r['double_over_full_sums']:.2f})")
    if "kkt_probe" in rep:
        kp, e = rep["kkt_probe"], rep["excerpt"]
        out.append(f"  search direction per stage-iteration at the OCP's stage dimensions (nx {kp['nx']}, nu {kp['nu']}, "
                   f"{kp['n_eq']} equality and {kp['n_ineq']} inequality rows, density {kp['density']:.2f}): FATROP "
                   f"{1e3 * kp['fatrop_sd_per_stage_iteration_s']:.2f} ms (blasfeo {kp['blasfeo_kernels']} kernels), "
                   f"IPOPT/MUMPS {1e3 * kp['ipopt_sd_per_stage_iteration_s']:.2f} ms on the same synthetic OCP; the "
                   f"excerpt's own IPOPT/MUMPS {1e3 * e['solver_per_knot_iteration_s']:.2f} ms and derivative "
                   f"evaluations {1e3 * e['evaluations_per_knot_iteration_s']:.2f} ms per knot-iteration")
    if "full_ocp_over_baseline" in r:
        out.append(f"  OCP (whole dance, wall) / baseline: {r['full_ocp_over_baseline']:.2f} (build + solve sums "
                   f"{r['full_sums_over_baseline']:.2f}); interim target {rep['target_build_solve_s']:.0f} s: "
                   f"{'met' if rep['full']['wall_s'] <= rep['target_build_solve_s'] else 'NOT met'}")
    for name, t in rep.get("targets", {}).items():
        out.append(f"  target {name} <= {t['target']:g}: {t['value']:.2f}, {'met' if t['met'] else 'NOT met'}")
    return out


def dumps(rep: dict) -> str:
    from .motion import json_default

    return json.dumps(rep, indent=1, default=json_default)
