"""One generation run of a problem, by either method, written to a folder.

``run_baseline`` and ``run_ocp`` are the bodies of ``ocp-dance solve --method baseline|ocp``:
recognition (:func:`ocp_dance.pipeline.prepare`, skipped when a :class:`Prepared` is passed,
so that a comparison recognizes the dance once), generation, evaluation, and the files
``motion.npz``, ``tasks.json`` (the dancer's tasks, robot space), ``tasks_refined.json`` and
``report.json``. Each returns a :class:`RunResult`; the command line maps it to the exit status
(0, or :data:`EXIT_SOLVER` when the method failed, with ``RunResult.error`` as the message).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .motion import json_default

__all__ = ["EXIT_SOLVER", "METHODS", "RunResult", "run_baseline", "run_method", "run_ocp", "write_atomic"]

#: exit status of a generation failure (the OCP's solver or the baseline's filters; no Motion written)
EXIT_SOLVER = 3
METHODS = ("baseline", "ocp")


def _print(msg: str) -> None:
    print(msg, flush=True)


def write_atomic(path: Path, write: Callable[[Path], Any]) -> None:
    """Write through a temporary file in the same folder, then rename (nothing half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON (numpy values converted), atomically."""
    write_atomic(Path(path), lambda p: p.write_text(json.dumps(obj, indent=1, default=json_default) + "\n"))


@dataclass
class RunResult:
    """What one run produced.

    Attributes:
        method: ``"baseline"`` or ``"ocp"``.
        out: the output folder.
        code: 0 on success, :data:`EXIT_SOLVER` when the method failed (then no ``motion``).
        report: the ``report.json`` content.
        motion: the generated :class:`~ocp_dance.motion.Motion`, or None on failure.
        evaluation: the evaluator's :class:`~ocp_dance.evaluate.Evaluation` (metrics and the
            time series for figures), or None on failure.
        paths: name -> file written by this run (``motion``, ``tasks``, ``tasks_refined``,
            ``report``; on failure the OCP's ``failed_iterate``, ``best_iterate``, the
            baseline's ``failed_motion``, ``best_motion``).
        error: one line saying what failed (``code != 0``), else None.
        timings: [s] ``prepare_s`` (0 when a Prepared was passed in), ``generation_s``
            (OCP: build, solve and warm start), ``evaluation_s``, ``total_s`` (of this call).
    """

    method: str
    out: Path
    code: int
    report: dict
    motion: Any = None
    evaluation: Any = None
    paths: dict[str, Path] = field(default_factory=dict)
    error: str | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.code == 0


def _prepared(prob, prep, say):
    from .pipeline import prepare

    if prep is not None:
        return prep, 0.0
    t0 = time.perf_counter()
    prep = prepare(prob, progress=say)
    return prep, time.perf_counter() - t0


def run_method(method: str, prob, out: str | Path, prep=None, progress: Callable[[str], None] | None = _print,
               **kw) -> RunResult:
    """:func:`run_baseline` or :func:`run_ocp` by name."""
    if method == "baseline":
        return run_baseline(prob, out, prep=prep, progress=progress, **kw)
    if method == "ocp":
        return run_ocp(prob, out, prep=prep, progress=progress, **kw)
    raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")


def run_baseline(prob, out: str | Path, prep=None, progress: Callable[[str], None] | None = _print,
                 csv: bool = False) -> RunResult:
    """The paper's generation system (``solve --method baseline``).

    On success writes ``motion.npz`` (and ``motion.csv`` with ``csv``), ``tasks.json``,
    ``tasks_refined.json`` and ``report.json`` (``success`` true). On failure nothing claims
    success, as for the OCP: the ZMP filter diverged or ended above ``[baseline] zmp_fail_m``
    in the final round, or the evaluator finds the ZMP outside the support polygon by more
    than ``zmp_margin_tol_m`` or undefined in contact (:func:`~ocp_dance.baseline.generate.baseline_failure`).
    Then no ``motion.npz`` is written (an existing one is left untouched, with a warning that
    it is from an earlier run), the last round's motion goes to ``failed_motion.npz`` and the
    best round's to ``best_motion.npz``, ``report.json`` has ``success`` false and ``failure``
    (the reason; ``evaluation`` is that of the failed motion), the tasks files are written as
    on success, and the result has code :data:`EXIT_SOLVER`, no motion and a one-line ``error``.

    Args:
        prob: a :class:`~ocp_dance.problem.Problem`.
        out: output folder (created).
        prep: the problem's :class:`~ocp_dance.pipeline.Prepared`, or None to prepare here.
        progress: callable(str) for progress lines, or None.
        csv: also write ``motion.csv`` (t, q) (success only).
    """
    from .baseline.generate import baseline_failure, generate, options_from_table
    from .evaluate import evaluate, format_report

    say = progress or (lambda s: None)
    opts = options_from_table(prob.tables.get("baseline", {}), prob.path)
    out = Path(out)
    t_all = time.perf_counter()
    prep, t_prep = _prepared(prob, prep, say)
    t0 = time.perf_counter()
    res = generate(prep.robot, prep.tasks, prep.upper_t, prep.upper_q, opts, progress=say)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    ev = evaluate(res.motion, prep.tasks, prep.robot)
    t_eval = time.perf_counter() - t0
    report = dict(res.report)
    failure = baseline_failure(report, ev.metrics, opts)
    report.update({
        "success": failure is None, "failure": failure,
        "problem": str(prob.path), "robot": prep.robot.name, "scale": prep.scale, "dancer_leg_m": prep.dancer_leg_m,
        "lead_s": prep.lead_s, "recognition": prep.recognition.tasks.counts(),
        "recognition_warnings": prep.recognition.warnings, "upper_body": {k: v for k, v in prep.upper_report.items() if k != "joints"},
        "timings_s": {**prep.timings, "generation_s": t_gen, "evaluation_s": t_eval, "total_s": time.perf_counter() - t_all},
        "evaluation": ev.metrics,
    })
    res.motion.stats = report
    out.mkdir(parents=True, exist_ok=True)
    paths = {"tasks": out / "tasks.json", "tasks_refined": out / "tasks_refined.json", "report": out / "report.json"}
    write_atomic(paths["tasks"], lambda p: prep.tasks.save(p))  # the dancer's, robot space
    write_atomic(paths["tasks_refined"], lambda p: res.tasks.save(p))  # after skill refinement
    fb, fa = report["faults_before"], report["faults_after"]
    timings = {"prepare_s": t_prep, "generation_s": t_gen, "evaluation_s": t_eval}
    if failure is not None:
        report["evaluation_of"] = "failed_motion.npz"
        paths["failed_motion"] = out / "failed_motion.npz"
        paths["best_motion"] = out / "best_motion.npz"
        write_atomic(paths["failed_motion"], lambda p: res.motion.save(p))
        best = res.best_motion if res.best_motion is not None else res.motion
        best.stats = report  # report["best_round"] says which round it is
        write_atomic(paths["best_motion"], lambda p: best.save(p))
        write_json(paths["report"], report)
        say(f"faults before refinement: {sum(fb.values())} {fb}")
        say(f"faults after refinement:  {sum(fa.values())} {fa} ({len(report['refinement_log'])} rule firings)")
        for line in format_report(ev.metrics):
            say("  " + line)
        if (out / "motion.npz").exists():
            say(f"warning: {out / 'motion.npz'} is from an earlier run, not this one (left untouched)")
        error = (f"baseline failed: {failure}; best round {res.best_round} in {paths['best_motion']}, "
                 f"last in {paths['failed_motion']}")
        timings["total_s"] = time.perf_counter() - t_all
        return RunResult("baseline", out, EXIT_SOLVER, report, None, None, paths, error, timings)
    paths["motion"] = out / "motion.npz"
    write_atomic(paths["motion"], lambda p: res.motion.save(p))
    write_json(paths["report"], report)
    if csv:
        paths["csv"] = out / "motion.csv"
        write_atomic(paths["csv"], lambda p: res.motion.save_csv(p))
    say(f"faults before refinement: {sum(fb.values())} {fb}")
    say(f"faults after refinement:  {sum(fa.values())} {fa} ({len(report['refinement_log'])} rule firings)")
    for line in format_report(ev.metrics):
        say("  " + line)
    say(f"wrote {paths['motion']}, {paths['tasks']} (dancer's tasks, robot space), {paths['tasks_refined']}, "
        f"{paths['report']} in {report['timings_s']['total_s']:.1f} s")
    timings["total_s"] = time.perf_counter() - t_all
    return RunResult("baseline", out, 0, report, res.motion, ev, paths, timings=timings)


def run_ocp(prob, out: str | Path, prep=None, progress: Callable[[str], None] | None = _print,
            baseline_motion=None) -> RunResult:
    """The whole-body OCP, window by window for long dances (``solve --method ocp``).

    Writes ``motion.npz``, ``tasks.json`` (the dancer's tasks, robot space),
    ``tasks_refined.json`` (with the solved landing poses) and ``report.json`` (iterations,
    timings per phase and per window, the worst violation per constraint group, the
    evaluator's metrics and the landing deviation per STEP). On failure nothing claims
    success: no motion.npz; the solver's last iterate goes to ``failed_iterate.npz`` and
    the iterate of smallest constraint violation to ``best_iterate.npz``, the violated groups
    to ``report.json``; the result has code :data:`EXIT_SOLVER` and ``error`` says so.

    Args:
        prob, out, prep, progress: as :func:`run_baseline`.
        baseline_motion: with ``[ocp] warm_start = "baseline"``, the baseline's Motion of
            the same Prepared if already generated (else it is generated here).
    """
    import numpy as np

    from .evaluate import evaluate, format_report
    from .ocp.options import ocp_options
    from .ocp.solve import to_motion
    from .ocp.windows import plan_windows, solve_dance

    say = progress or (lambda s: None)
    out = Path(out)
    t_all = time.perf_counter()
    opts = ocp_options(prob.tables.get("ocp"), prob.path)
    prep, t_prep = _prepared(prob, prep, say)
    seq = prep.tasks.sequence
    plan = plan_windows(prep.tasks, seq[0].t0, seq[-1].tf, opts.window_s, opts.overlap_s)
    say(f"OCP: {seq[-1].tf - seq[0].t0:.1f} s in {len(plan)} window(s) of about {opts.window_s:g} s, "
        f"knots every {opts.dt_ocp:g} s; IPOPT{' with compiled derivatives' if opts.codegen else ''}")
    guess, t_guess = None, 0.0
    if opts.warm_start == "baseline":
        if baseline_motion is not None:
            say("OCP warm start: the baseline's motion")
            guess = baseline_motion
        else:
            from .baseline.generate import generate, options_from_table

            t0 = time.perf_counter()
            say("OCP warm start: generating the baseline's motion")
            guess = generate(prep.robot, prep.tasks, prep.upper_t, prep.upper_q,
                             options_from_table(prob.tables.get("baseline", {}), prob.path)).motion
            t_guess = time.perf_counter() - t0
    def solve_with(emphasis=()):
        return solve_dance(prep.robot, prep.tasks, upper=(prep.upper_t, prep.upper_q), dt_ocp=opts.dt_ocp,
                           window_s=opts.window_s, overlap_s=opts.overlap_s, progress=say, codegen=opts.codegen,
                           guess=guess, weights=opts.weights, margins=opts.margins, landing=opts.landing,
                           solver_options={"ipopt": {"max_iter": opts.max_iter}}, emphasis=emphasis,
                           workers=opts.workers or None)

    t0 = time.perf_counter()
    res = solve_with()
    t_ocp = time.perf_counter() - t0
    say(res.summary())
    execution_log, t_exec = [], 0.0
    if res.success and opts.execution_check:
        from .refine import refine_by_execution

        def resolve(emphasis):
            r2 = solve_with(emphasis)
            say(r2.summary())
            return r2, (to_motion(r2) if r2.success else None)

        t0 = time.perf_counter()
        res, motion, execution_log = refine_by_execution(res, to_motion(res), prep.robot, resolve,
                                                         rounds=opts.execution_rounds, progress=say)
        t_exec = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    report = {
        "method": "ocp", "problem": str(prob.path), "robot": prep.robot.name, "scale": prep.scale,
        "success": res.success, "status": res.status, "iterations": res.iterations,
        "n_knots": int(res.stats.get("n_knots", len(res.t))), "windows": res.stats.get("windows", []),
        "violations": res.violations, "violated": res.violated, "cost_terms": res.cost_terms,
        "options": {"dt_ocp": opts.dt_ocp, "window_s": opts.window_s, "overlap_s": opts.overlap_s,
                    "landing": opts.landing, "codegen": opts.codegen, "max_iter": opts.max_iter,
                    "warm_start": opts.warm_start, "execution_check": opts.execution_check,
                    "execution_rounds": opts.execution_rounds, "workers": opts.workers,
                    "weights": vars(opts.weights), "margins": vars(opts.margins)},
        "execution_check": execution_log,
        "executes": (any(e.get("ok") and e.get("kept") for e in execution_log) if execution_log else None),
        "timings_s": {**prep.timings, "warm_start_s": t_guess, "build_s": res.build_time, "solve_s": res.solve_time,
                      "ocp_total_s": t_ocp, "execution_check_s": t_exec,
                      "per_iteration_s": res.solve_time / max(res.iterations, 1)},
    }
    timings = {"prepare_s": t_prep, "generation_s": t_guess + t_ocp + t_exec}
    paths: dict[str, Path] = {"report": out / "report.json"}
    if not res.success:
        paths["failed_iterate"] = out / "failed_iterate.npz"
        write_atomic(paths["failed_iterate"], lambda p: np.savez(p, t=res.t, q=res.q, x=res.x))
        if res.best_x is not None:
            paths["best_iterate"] = out / "best_iterate.npz"
            write_atomic(paths["best_iterate"], lambda p: np.savez(p, x=res.best_x, max_violation=res.best_violation))
        report["best_iterate_violation"] = res.best_violation
        report["timings_s"]["total_s"] = time.perf_counter() - t_all
        write_json(paths["report"], report)
        if (out / "motion.npz").exists():
            say(f"warning: {out / 'motion.npz'} is from an earlier run, not this one (left untouched)")
        where = f" in window {res.stats['window']}" if "window" in res.stats else ""
        error = (f"OCP failed{where} ({res.status}); violated: {', '.join(res.violated) or 'none re-checked'}; "
                 f"last iterate in {out / 'failed_iterate.npz'}, best in {out / 'best_iterate.npz'}")
        timings["total_s"] = time.perf_counter() - t_all
        return RunResult("ocp", out, EXIT_SOLVER, report, None, None, paths, error, timings)
    if not execution_log:
        motion = to_motion(res)
    elif not report["executes"]:
        say("warning: the motion does not execute in MuJoCo within the criteria after "
            f"{len(execution_log) - 1} re-solve(s) (report.json: execution_check); writing the round that executes best")
    t0 = time.perf_counter()
    ev = evaluate(motion, prep.tasks, prep.robot)
    timings["evaluation_s"] = report["timings_s"]["evaluate_s"] = time.perf_counter() - t0
    report["evaluation"] = ev.metrics
    report["landing_deviation"] = landing_deviation(prep, ev.metrics.get("landing_steps") or [], opts.margins)
    report["timings_s"]["total_s"] = time.perf_counter() - t_all
    motion.stats = report
    refined = refined_tasks(prep.tasks, res)
    paths.update({"motion": out / "motion.npz", "tasks": out / "tasks.json", "tasks_refined": out / "tasks_refined.json"})
    write_atomic(paths["tasks"], lambda p: prep.tasks.save(p))
    write_atomic(paths["tasks_refined"], lambda p: refined.save(p))
    write_atomic(paths["motion"], lambda p: motion.save(p))
    write_json(paths["report"], report)
    for line in format_report(ev.metrics):
        say("  " + line)
    say(f"wrote {paths['motion']}, {paths['tasks']}, {paths['tasks_refined']}, {paths['report']} "
        f"in {report['timings_s']['total_s']:.1f} s")
    timings["total_s"] = time.perf_counter() - t_all
    return RunResult("ocp", out, 0, report, motion, ev, paths, None, timings)


def landing_deviation(prep, steps: list[dict], margins) -> list[dict]:
    """Per STEP: the landing error, and whether the dancer's own step is reachable by the legs:
    ``nominal_leg_clearance_m``, the smallest distance between the two legs' proxy spheres (the
    OCP's self-collision model) along the task motion's nominal (leg IK of the dancer's step,
    landing included) from the STEP's t0 to tf. Below ``margins.collision`` the dancer's step
    cannot be taken as is, and the OCP must move the landing (``reachable`` False)."""
    import numpy as np

    from .ocp.problem import nominal_body
    from .ocp.transcription import default_proxies
    from .robots.proxies import sphere_distances
    from .scale import step_check_times

    robot = prep.robot
    proxies = default_proxies(robot)
    data = robot.model.createData()
    by_tf = {round(st.tf, 9): st for st in prep.tasks.steps}
    out, times = [], []
    for s_ in steps:
        out.append({k: s_[k] for k in ("step", "foot", "tf_s", "err_m", "yaw_err_rad")})
        st = by_tf.get(round(s_["tf_s"], 9)) or min(prep.tasks.steps, key=lambda x: abs(x.tf - s_["tf_s"]))
        times.append(step_check_times(st))
    if not len(proxies.pairs) or not out:
        return out
    # one nominal for every STEP's samples (the task processors run once, not once per STEP)
    Q = nominal_body(robot, prep.tasks, np.concatenate(times))
    ends = np.cumsum([len(t) for t in times])
    for row, Qs in zip(out, np.split(Q, ends[:-1])):
        d = min(float(np.min(sphere_distances(robot, proxies, q, data))) for q in Qs)
        row["nominal_leg_clearance_m"] = d
        row["reachable"] = bool(d >= margins.collision)
    return out


def refined_tasks(tasks, res):
    """The task sequence with each STEP's landing pose (on its support sole's frame Sigma_s)
    replaced by the solved one."""
    import copy

    import numpy as np

    from .tasks.processors import relative

    out = copy.deepcopy(tasks)
    knots = res.t
    for st in out.steps:
        k = int(np.argmin(np.abs(knots - st.tf)))
        if abs(knots[k] - st.tf) > 1e-9:
            continue
        i = 0 if st.foot == "left" else 1
        r = relative(res.stance[k, 1 - i], res.stance[k, i])  # landing on the support sole's frame
        st.r_f = [float(r[0]), float(r[1])]
        st.yaw_f = float(r[2])
    return out
