"""The ``ocp-dance`` command line: one console script, one subcommand per job.

Bad input gives one line on stderr (``ocp-dance: error: FILE: FIELD: what was expected``)
and exit status 2, never a traceback; outputs are written only once all work succeeded.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

from .errors import OcpDanceError
from .motion import json_default
from .runs import write_atomic as _write_atomic

EXIT_INPUT = 2


def _say(msg: str) -> None:
    print(msg, flush=True)


# ------------------------------------------------------------------ captures
def _load_capture_args(args):
    from .mocap import load_capture
    from .synth import synthesize

    if args.capture == "synthetic" or str(args.capture).startswith("synthetic:"):
        seed = int(str(args.capture).split(":")[1]) if ":" in str(args.capture) else 1
        cap, truth = synthesize(seed=seed)
    else:
        cap, truth = load_capture(args.capture, rate_hz=args.rate, units=args.units, skeleton=args.skeleton), None
    if args.start is not None or args.end is not None:
        cap = cap.window(args.start, args.end)
    return cap, truth


def _thresholds(args, base=None):
    from .tasks.recognize import Thresholds

    base = base or Thresholds()
    d = asdict(base)
    for k in d:
        v = getattr(args, k, None)
        if v is not None:
            if v <= 0:
                raise OcpDanceError(f"--{k.replace('_', '-')}: expected a positive value, got {v}")
            d[k] = v
    return Thresholds(**d)


def _summary(rec) -> list[str]:
    seq = rec.tasks
    c = seq.counts()
    lines = [
        f"STEP {c['STEP']} (left {c['STEP_left']}, right {c['STEP_right']}), with mid-point {c['STEP_mid']}, "
        f"STAND {c['STAND']}, SQUAT {c['SQUAT']}",
    ]
    mids = [f"{s.foot[0].upper()}@{s.mid.t1:.2f}s" for s in seq.steps if s.mid]
    if mids:
        lines.append("mid-points: " + ", ".join(mids))
    sq = [f"{q.t1:.2f}s (d1 {q.d1 * 100:.1f} cm)" for q in seq.squats]
    if sq:
        lines.append("squats: " + ", ".join(sq))
    return lines


SWEEPS = {"l_step": [0.01 * k for k in range(1, 31)], "d_step": [0.02 * k for k in range(1, 31)]}


def cmd_recognize(args) -> int:
    from .tasks.recognize import recognize, sweep
    from .viz import figures

    cap, truth = _load_capture_args(args)
    th = _thresholds(args)
    rec = recognize(cap, th, args.markers)
    for n in rec.tasks.extra.get("notes", []):
        _say(f"note: {n}")
    for line in _summary(rec):
        _say(line)
    for w in rec.warnings:
        _say(f"warning: {w}")
    sweeps = {}
    for name in args.sweep or []:
        names = list(SWEEPS) if name == "all" else [name]
        for nm in names:
            sweeps[nm] = sweep(cap, nm, SWEEPS[nm], th, args.markers)
            _say(f"sweep {nm}: " + " ".join(f"{v:.2f}:{n}" + (f"/{m}" if nm == "d_step" else "") for v, n, m in sweeps[nm]))
    out = Path(args.out)
    _write_atomic(out, lambda p: rec.tasks.save(p))
    _say(f"wrote {out}")
    if args.plot:
        _write_atomic(Path(args.plot), lambda p: figures.timeline(rec, p, truth=truth))
        _say(f"wrote {args.plot}")
    if sweeps:
        sp = Path(args.sweep_plot) if args.sweep_plot else out.with_name(out.stem + "_sweep.png")
        _write_atomic(sp, lambda p: figures.sweep_figure(sweeps.get("l_step", []), sweeps.get("d_step", []), p, asdict(th), Path(cap.source).name))
        _say(f"wrote {sp}")
    return 0


def cmd_synth(args) -> int:
    from .synth import write_synthetic

    t = time.perf_counter()
    paths = write_synthetic(args.out, seed=args.seed)
    for k, p in paths.items():
        _say(f"wrote {p}")
    _say(f"synthetic dancer seed {args.seed} in {time.perf_counter() - t:.1f} s")
    return 0


def cmd_solve(args) -> int:
    """`solve PROBLEM --method baseline|ocp` (:mod:`ocp_dance.runs`); exit 3 when the OCP failed."""
    from .problem import load_problem
    from .runs import run_method

    prob = load_problem(args.problem)
    kw = {"csv": args.csv} if args.method == "baseline" else {}
    res = run_method(args.method, prob, Path(args.out), progress=_say, **kw)
    if res.error:
        print(f"ocp-dance: error: {res.error}", file=sys.stderr)
    return res.code


def _default_problem() -> Path:
    p = Path("problems/default.toml")
    if not p.is_file():
        raise OcpDanceError("bench: no problem file given and no problems/default.toml here; pass one")
    return p


def cmd_bench(args) -> int:
    from .bench import dumps, format_bench, run_bench

    path = args.problem or str(_default_problem())
    rep = run_bench(path, excerpt_s=args.excerpt, skip_baseline=args.no_baseline, progress=_say)
    for line in format_bench(rep):
        print(line)
    if args.json:
        _write_atomic(Path(args.json), lambda p: p.write_text(dumps(rep) + "\n"))
        _say(f"wrote {args.json}")
    missed = [n for n, t in rep.get("targets", {}).items() if not t["met"]]
    if args.check and missed:
        import sys

        print(f"ocp-dance: bench: target(s) not met: {', '.join(missed)}", file=sys.stderr)
        return 1
    return 0


def cmd_evaluate(args) -> int:
    from .evaluate import evaluate_file, format_report

    metrics = evaluate_file(args.motion, tasks_path=args.tasks, collision_stride=args.collision_stride)
    if args.json:
        print(json.dumps(metrics, indent=1, default=json_default))
    else:
        for line in format_report(metrics):
            _say(line)
    return 0


def cmd_simulate(args) -> int:
    """`simulate MOTION [--stabilizer]`: execution in MuJoCo (:func:`ocp_dance.sim.run.simulate`)."""
    import numpy as np

    from .motion import Motion
    from .robots.registry import load_motion_robot
    from .sim.run import simulate

    motion = Motion.load(args.motion)
    robot = load_motion_robot(motion)
    if motion.q.shape[1] != robot.nq:
        from .errors import InputError

        raise InputError(args.motion, "q", f"{robot.nq} columns for {robot.name}, got {motion.q.shape[1]}")
    rep = simulate(motion, robot, stabilizer=args.stabilizer)
    d = rep.as_dict()
    if args.json:
        print(json.dumps(d, indent=1, default=json_default))
        return 0
    mode = "with the stabilizer" if args.stabilizer else "open loop"
    _say(f"{args.motion}: {robot.name}, {rep.duration_s:.2f} s {mode} in MuJoCo "
         f"({rep.real_time_factor:.1f}x real time)")
    _say("  completed" if rep.completed else f"  FELL at {rep.fall_t_s:.3f} s: {rep.fall_reason}")
    _say(f"  support slip max   {rep.slip_max_m * 1e3:.1f} mm, spin {np.degrees(rep.spin_max_rad):.2f} deg")
    if rep.landing_err_max_m is not None:
        _say(f"  landing err max    {rep.landing_err_max_m * 1e3:.1f} mm ({len(rep.landings)} touch-downs)")
    if rep.zmp_err_max_m is not None:
        _say(f"  ZMP vs reference   max {rep.zmp_err_max_m * 1e3:.1f} mm, rms {rep.zmp_err_rms_m * 1e3:.1f} mm")
    _say(f"  joint tracking     max {rep.tracking_err_max_rad:.3f} rad, rms {rep.tracking_err_rms_rad:.4f} rad")
    sat = ", ".join(f"{n} {100 * f:.1f} %" for n, f in sorted(rep.saturated_joints.items(), key=lambda x: -x[1])[:3])
    _say(f"  saturation         {100 * rep.saturation_fraction:.1f} % of steps" + (f" ({sat})" if sat else ""))
    if rep.torque_ratio_max is not None:
        _say(f"  torque needed      {rep.torque_ratio_max:.2f} of the effort limit at most ({rep.torque_ratio_joint})")
    return 0


def cmd_stress(args) -> int:
    """`stress MOTION`: the robustness suite (:mod:`ocp_dance.sim.stress`): each perturbation alone
    and all combined, ``--trials`` seeded trials each."""
    from .motion import Motion
    from .sim.stress import run_stress, summary_lines

    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    motion = Motion.load(args.motion)
    rep = run_stress(motion, trials=args.trials, seed=args.seed, stabilizer=args.stabilizer, conditions=conditions,
                     jobs=args.jobs, motion_path=args.motion, progress=_say)
    for line in summary_lines(rep):
        _say(line)
    d = rep.as_dict()
    if args.json:
        _write_atomic(Path(args.json), lambda p: p.write_text(json.dumps(d, indent=1, default=json_default) + "\n"))
        _say(f"wrote {args.json}")
    if args.plot:
        from .viz import figures

        _write_atomic(Path(args.plot), lambda p: figures.stress_figure(d, p))
        _say(f"wrote {args.plot}")
    return 0


def cmd_batch(args) -> int:
    """`batch LIBRARY --out DIR`: every clip on every robot by every method, on Ray
    (:mod:`ocp_dance.batch`)."""
    from .batch import run_batch

    methods = ["baseline", "ocp"] if args.method == "both" else [args.method]
    robots = [r.strip() for r in args.robot.split(",") if r.strip()]
    export = tuple(f.strip() for f in args.export.split(",") if f.strip()) if args.export else ()
    if args.jobs is not None and args.jobs < 1:
        raise OcpDanceError(f"--jobs: expected a whole number >= 1, got {args.jobs}")
    rows = run_batch(args.library, args.out, robots, methods, simulate=args.simulate, address=args.address,
                     jobs=args.jobs, timeout_s=args.timeout_s, force=args.force, export=export,
                     progress=not args.no_progress, say=_say)
    return 0 if rows else 1


def cmd_export(args) -> int:
    """`export MOTION --format F --out FILE [--fps 30]` (:mod:`ocp_dance.export`)."""
    from .export import export
    from .motion import Motion
    from .robots.registry import load_motion_robot

    motion = Motion.load(args.motion)
    robot = load_motion_robot(motion)
    files = export(motion, robot, args.format, args.out, fps=args.fps, motion_path=args.motion)
    _say(f"{args.motion}: {robot.name}, {len(motion.t)} samples -> {args.format} at {args.fps:g} fps: "
         + ", ".join(str(f) for f in files))
    return 0


def cmd_robots(args) -> int:
    """`robots [FILE.toml ...]`: one line per registry robot, then per robot TOML given."""
    from .robots import describe_robots, load_robot

    for line in describe_robots():
        _say(line)
    for f in args.files:
        _say(load_robot(f, cache=False).describe() + f"  ({f})")
    return 0


def cmd_robot_init(args) -> int:
    """`robot init URDF [--srdf FILE] --out robot.toml` (:mod:`ocp_dance.robots.draft`)."""
    from .robots.draft import draft_robot, write_draft

    d = draft_robot(args.urdf, args.out, srdf=args.srdf, name=args.name)
    files = write_draft(d, args.out, force=args.force)
    for n in d.notes:
        _say(f"note: {n}")
    for u in d.undecided:
        _say(f"undecided: {u}")
    _say(f"robot init: wrote {', '.join(str(f) for f in files)}"
         + (f"; {len(d.undecided)} thing(s) undecided: edit them, then" if d.undecided else "; next:")
         + f" ocp-dance robot check {args.out}")
    return 1 if d.undecided else 0


def cmd_robot_check(args) -> int:
    """`robot check robot.toml [--figure FILE]` (:mod:`ocp_dance.robots.check`): one line per
    problem (errors on stderr, exit 2), the robot's summary and its standing figure."""
    from .robots.check import check_robot, summary
    from .viz.figures import standing_pose

    res = check_robot(args.robot)
    for p in res.problems:
        if p.level == "error":
            print(f"ocp-dance: error: {p.line(args.robot)}", file=sys.stderr)
        else:
            _say(f"warning: {p.line(args.robot)}")
    if res.robot is None or not res.ok:
        return EXIT_INPUT
    for line in summary(res):
        _say(line)
    fig = standing_pose(res.robot, args.figure or f"{res.robot.name}_standing.png")
    _say(f"robot check: {args.robot} is usable ({sum(p.level == 'warning' for p in res.problems)} warning(s)); "
         f"standing pose: {fig}")
    return 0


def cmd_compare(args) -> int:
    """`compare PROBLEM`: both methods, both MuJoCo modes, tables and figures (:mod:`ocp_dance.compare`)."""
    from .compare import run_compare, summary_lines
    from .problem import load_problem

    prob = load_problem(args.problem)
    out = Path(args.out) if args.out else Path("results") / prob.name
    if args.stress_trials < 0:
        raise OcpDanceError(f"--stress-trials: expected a whole number >= 0, got {args.stress_trials}")
    if args.jobs < 1:
        raise OcpDanceError(f"--jobs: expected a whole number >= 1, got {args.jobs}")
    cmp = run_compare(prob, out, progress=_say, stress_trials=args.stress_trials, stress_jobs=args.jobs, jobs=args.jobs)
    for line in summary_lines(cmp):
        _say(line)
    return 0


def _demo_problem(args):
    """The demo's problem: ``--problem``, else problems/default.toml here, else the built-in default."""
    from .problem import Problem, load_problem

    if args.problem:
        prob = load_problem(args.problem)
    elif Path("problems/default.toml").is_file():
        prob = load_problem("problems/default.toml")
    else:
        prob = Problem(path=Path("<built-in default>"), name="default", capture="synthetic")
    if prob.capture != "synthetic":
        raise OcpDanceError(f"{prob.path}: capture: the demo runs the synthetic dancer; use 'compare' for a file")
    return prob


def _write_viewer(out: Path, say, prep=None) -> Path | None:
    """The HTML viewer of the OCP's motion beside the baseline's (the baseline's alone if the OCP
    failed), with the dancer's markers of ``prep`` (the comparison's Prepared)."""
    from .viz.view import write_html

    main_, other = out / "ocp" / "motion.npz", out / "baseline"
    if not main_.is_file():
        main_, other = out / "baseline" / "motion.npz", None
    if not main_.is_file():
        say("      no motion to show; skipped")
        return None
    return Path(write_html(main_, out / "viewer.html", compare=other, markers=True, prep=prep))


def cmd_demo(args) -> int:
    """`demo`: synthetic dancer (C3D + truth) -> recognition -> baseline and OCP -> MuJoCo (both
    modes) -> comparison table and figures -> HTML viewer, in ``--out`` (default results/demo)."""
    import dataclasses

    from .compare import N_STAGES, Stages, run_compare, summary_lines, window_truth
    from .synth import write_synthetic
    from .tasks.compare import compare_to_truth
    from .tasks.model import TaskSequence
    from .util import cpu_count

    prob = _demo_problem(args)
    out = Path(args.out)
    t0 = time.perf_counter()
    stages = Stages(N_STAGES + 3, _say)
    stages(f"synthetic dancer (seed {prob.seed}) -> {out}")
    paths = write_synthetic(out, seed=prob.seed)
    truth = TaskSequence.load(paths["truth"])
    stages.sub(f"wrote {paths['c3d']}, {paths['truth']}")
    # the rest reads the C3D just written, as it would a capture of a real dancer
    if args.stress_trials < 0:
        raise OcpDanceError(f"--stress-trials: expected a whole number >= 0, got {args.stress_trials}")
    cmp = run_compare(dataclasses.replace(prob, capture=str(paths["c3d"].resolve())), out, progress=_say,
                      stages=stages, truth=truth, stress_trials=args.stress_trials, stress_jobs=min(2, cpu_count()),
                      jobs=min(2, cpu_count()))
    stages("recognition against the ground truth")
    rec = cmp.prep.recognition
    tasks = out / "tasks.json"
    _write_atomic(tasks, lambda p: rec.tasks.save(p))  # the dancer's tasks as recognized (capture space)
    score = compare_to_truth(rec.tasks, window_truth(truth, prob.start_s, prob.end_s))
    vs = out / "recognition_vs_truth.json"
    _write_atomic(vs, lambda p: p.write_text(json.dumps(score, indent=1) + "\n"))
    stages.sub(f"STEPs {score['n_steps']} (truth {score['n_steps_truth']}), timing error max "
               f"{score['timing_err_max_s'] * 1000:.1f} ms, landing error max {score['landing_err_max_m'] * 100:.2f} cm")
    stages("viewer: viewer.html")
    viewer = _write_viewer(out, _say, cmp.prep)
    for line in summary_lines(cmp)[:-1 - len(cmp.runs)]:  # without the file lines: all files below
        _say(line)
    files = [paths["c3d"], paths["truth"], tasks, vs, *cmp.files.values()] + ([viewer] if viewer else [])
    _say(f"demo done in {time.perf_counter() - t0:.1f} s; files:")
    for f in files:
        _say(f"  {f}")
    for m, r in cmp.runs.items():
        _say(f"  {m}/: " + ", ".join(p.name for p in r.paths.values()))
    return 0


# ------------------------------------------------------------------ parser
def _capture_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rate", type=float, help="frame rate [Hz] for formats that store none (AMC; default 120)")
    p.add_argument("--units", choices=["m", "cm", "mm", "inch"], help="length unit of the capture, overriding the file/detection")
    p.add_argument("--skeleton", help="ASF skeleton for an AMC capture (default: the .asf beside it)")
    p.add_argument("--markers", help="marker-set preset (default: picked from the names present)")
    p.add_argument("--start", type=float, help="start of the window [s]")
    p.add_argument("--end", type=float, help="end of the window [s]")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ocp-dance", description="Make a biped humanoid robot dance what a human danced.")
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("demo", help="the whole job on the embedded synthetic dancer: recognition, both methods, "
                                    "MuJoCo, comparison, figures, viewer")
    p.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    p.add_argument("--problem", help="problem TOML (default: problems/default.toml if present, else the built-in default)")
    p.add_argument("--stress-trials", type=int, default=2,
                   help="trials per condition of the robustness suite on each motion (default 2, a short look: "
                        "compare's default is 20; 0 skips it)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("synth", help="generate the synthetic dancer: C3D + ground-truth task JSON")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("recognize", help="recognize the leg tasks of a capture (paper §4)")
    p.add_argument("capture", help="C3D, BVH, AMC or MoCap Toolbox .mat file, or 'synthetic[:SEED]'")
    p.add_argument("--out", required=True, help="task JSON to write")
    p.add_argument("--plot", help="timeline figure (PNG) to write")
    p.add_argument("--sweep", action="append", choices=["l_step", "d_step", "all"], help="threshold sweep (figure like Fig. 9)")
    p.add_argument("--sweep-plot", help="sweep figure path (default: <out>_sweep.png)")
    p.add_argument("--v-step", dest="v_step", type=float, help="[m/s] (default 0.04)")
    p.add_argument("--l-step", dest="l_step", type=float, help="[m] (default 0.04)")
    p.add_argument("--d-step", dest="d_step", type=float, help="[m] (default 0.30)")
    p.add_argument("--l-squat", dest="l_squat", type=float, help="[m] (default 0.12)")
    _capture_flags(p)
    p.set_defaults(func=cmd_recognize)

    p = sub.add_parser("solve", help="generate the robot motion of a problem file")
    p.add_argument("problem", help="problem TOML (see problems/)")
    p.add_argument("--method", choices=["baseline", "ocp"], default="baseline")
    p.add_argument("--out", required=True, help="output folder: motion.npz, tasks.json, report.json")
    p.add_argument("--csv", action="store_true", help="also write motion.csv (t, q)")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("compare", help="both methods on one problem, executed in MuJoCo: compare.md/json and figures")
    p.add_argument("problem", help="problem TOML (see problems/)")
    p.add_argument("--out", help="output folder (default results/<problem name>)")
    p.add_argument("--stress-trials", type=int, default=20,
                   help="trials per condition of the robustness suite with the stabilizer, per method (default 20; 0: skip)")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes (default 1; 2 or more: the baseline's generation, MuJoCo runs and stress suite in a "
                        "process of their own beside the OCP's, and the stress trials on that many; the results do not "
                        "depend on it)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("evaluate", help="evaluate a motion.npz (the shared evaluator)")
    p.add_argument("motion", help="motion.npz (tasks.json beside it is used for landing/timing metrics)")
    p.add_argument("--tasks", help="task JSON (default: tasks.json beside the motion)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--collision-stride", type=int, default=4, help="self-collision every N samples (default 4)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("simulate", help="execute a motion.npz in MuJoCo (open loop or stabilized) and report falls, slip, tracking")
    p.add_argument("motion", help="motion.npz")
    p.add_argument("--stabilizer", action="store_true",
                   help="correct the horizontal waist from the measured ZMP error (paper §6.5)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=cmd_simulate)

    from .sim.stress import CONDITIONS

    p = sub.add_parser("stress", help="robustness: execute a motion.npz in MuJoCo under seeded perturbations (mass, "
                                      "delay, pushes, friction, gains, all combined) and report the survival")
    p.add_argument("motion", help="motion.npz")
    p.add_argument("--trials", type=int, default=20, help="trials per condition (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of every draw (default 0)")
    p.add_argument("--stabilizer", action="store_true", help="execute with the stabilizer (default open loop)")
    p.add_argument("--conditions", default=",".join(CONDITIONS),
                   help=f"comma-separated subset of {','.join(CONDITIONS)} (default all)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1; results do not depend on it)")
    p.add_argument("--json", help="write the report (survival, per-condition failures, trial parameters) as JSON")
    p.add_argument("--plot", help="write the figure (PNG): survival per condition, fall time per failed trial")
    p.set_defaults(func=cmd_stress)

    p = sub.add_parser("bench", help="time the OCP (9 s excerpt and whole dance) against the baseline in one run")
    p.add_argument("problem", nargs="?", default=None, help="problem TOML (default: the embedded synthetic dance)")
    p.add_argument("--excerpt", type=float, default=9.0, help="[s] length of the excerpt (default 9)")
    p.add_argument("--no-baseline", action="store_true", help="skip the baseline run")
    p.add_argument("--json", default=None, help="also write the report to this JSON file")
    p.add_argument("--check", action="store_true", help="exit 1 when a speed target is not met "
                   "(ocp_dance.bench.TARGETS: OCP / baseline <= 0.2, per iteration <= 5x the limit, doubled / "
                   "whole <= 2.2)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("batch", help="a library of captures on every robot by every method, on Ray (local or a "
                                     "cluster): resumable, one row per job in DIR/index.html/md/json")
    p.add_argument("library", help="a folder of captures, a glob pattern (quoted) or a library.toml")
    p.add_argument("--out", required=True, help="output folder: DIR/<clip>/<robot>/<method>/ and the index")
    p.add_argument("--robot", default="talos", help="comma-separated robots: registry names or robot TOML files "
                                                    "(default talos)")
    p.add_argument("--method", default="ocp", choices=("ocp", "baseline", "both"), help="default ocp")
    p.add_argument("--simulate", action="store_true", help="execute each motion in MuJoCo, open loop and stabilized")
    p.add_argument("--address", help="join this Ray cluster (ray start --head ...); default a local Ray of --jobs CPUs")
    p.add_argument("--jobs", type=int, default=None, help="CPUs of the local Ray (default the machine's)")
    p.add_argument("--timeout-s", type=float, default=None, help="[s] time limit of one job (default none)")
    p.add_argument("--force", action="store_true", help="re-run jobs whose results exist for the same inputs")
    p.add_argument("--export", default="", help="comma-separated export formats for every motion (csv,npz,mjcf)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_batch)

    from .export import FORMATS

    p = sub.add_parser("export", help="write a motion.npz for other tools: csv (root, quaternion xyzw, joints; JSON "
                                      "sidecar), npz (with velocities, contacts and the plan's torques and wrenches), "
                                      "mjcf (the MuJoCo scene and a qpos trajectory)")
    p.add_argument("motion", help="motion.npz")
    p.add_argument("--format", required=True, choices=FORMATS, help="csv, npz or mjcf")
    p.add_argument("--out", required=True, help="output file (csv: FILE and FILE.json; mjcf: FILE and FILE.qpos.npz)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second of the export (default 30)")
    p.set_defaults(func=cmd_export)

    from .viz.view import register as register_view

    register_view(sub)

    p = sub.add_parser("robots", help="list the robots of the registry, and any robot TOML given")
    p.add_argument("files", nargs="*", help="robot TOML files to list too")
    p.set_defaults(func=cmd_robots)

    p = sub.add_parser("robot", help="bring your own robot: draft its TOML from the URDF (init), check it (check)")
    rsub = p.add_subparsers(dest="robot_cmd", required=True)
    q = rsub.add_parser("init", help="draft a robot TOML from a URDF: legs, feet, soles, standing height inside the "
                                     "joint and effort limits, collision pairs, the dancer's map; guesses marked")
    q.add_argument("urdf", help="the robot's URDF")
    q.add_argument("--srdf", help="its SRDF (collision pairs; pairs between the legs are kept checked)")
    q.add_argument("--out", required=True, help="the robot TOML to write (an SRDF beside it when one is needed)")
    q.add_argument("--name", help="the robot's name (default the URDF's robot name)")
    q.add_argument("--force", action="store_true", help="overwrite existing files")
    q.set_defaults(func=cmd_robot_init)
    q = rsub.add_parser("check", help="check a robot TOML field by field against its model; print its summary and "
                                      "draw its standing pose")
    q.add_argument("robot", help="robot TOML")
    q.add_argument("--figure", help="standing-pose picture (PNG; default NAME_standing.png here)")
    q.set_defaults(func=cmd_robot_check)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except OcpDanceError as e:
        print(f"ocp-dance: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:  # output piped into e.g. `head`
        return 0
    except OSError as e:
        print(f"ocp-dance: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("ocp-dance: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
