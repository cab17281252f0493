"""The two methods side by side on one problem (``ocp-dance compare``).

:func:`run_compare` recognizes the dance once (:func:`ocp_dance.pipeline.prepare`), generates
it with both methods (:mod:`ocp_dance.runs`, into ``OUT/baseline`` and ``OUT/ocp``), executes
each Motion in MuJoCo in every mode of :data:`SIM_MODES`, and writes into ``OUT``:

* ``compare.json`` (``ocp-dance/compare@1``): per method the run's status, a summary of its
  report, the evaluator's metrics, and per simulation mode the :class:`SimReport`; the wall
  time of every stage;
* ``compare.md``: one table of every evaluator and simulation metric (rows, with units; each
  row names its key in ``compare.json``) for the baseline and the OCP (columns), then the
  robustness table (the survival per condition of the stress suite, :mod:`ocp_dance.sim.stress`,
  with the stabilizer, the same seeds for both methods; ``robustness`` in ``compare.json``), then
  the compute times; it is made from the ``compare.json`` content only (:func:`markdown`);
* ``zmp.png`` (:func:`~ocp_dance.viz.figures.zmp_figure`), ``trajectories.png``
  (:func:`~ocp_dance.viz.figures.trajectories`) and ``timeline.png``
  (:func:`~ocp_dance.viz.figures.timeline`).

A method that fails (the OCP without a solution, exit 3 of ``solve``) is recorded as failed and
the comparison goes on; a robot that falls in MuJoCo is a result (fall time and reason), not
an error.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .runs import METHODS, RunResult, run_method, write_atomic, write_json

__all__ = ["FORMAT", "SIM_MODES", "STRESS_SEED", "Comparison", "Stages", "dancer_paths", "markdown", "motion_paths",
           "reference_paths", "robustness_lines", "run_compare", "run_lane", "simulate_mode", "zmp_bounds"]

FORMAT = "ocp-dance/compare@1"
#: MuJoCo execution modes: open loop, and with the paper's §6.5 ZMP stabilizer
SIM_MODES = ("open_loop", "stabilizer")
#: number of numbered progress stages of :func:`run_compare`
N_STAGES = 5
#: the stress suite's seed, the same for both methods
STRESS_SEED = 0
NAMES = {"baseline": "baseline", "ocp": "OCP"}


def _print(msg: str) -> None:
    print(msg, flush=True)


class Stages:
    """Numbered progress lines ``[i/n] what``; sub-lines indented under them."""

    def __init__(self, total: int, say: Callable[[str], None] | None = _print):
        self.total, self.i, self.say = total, 0, say or (lambda s: None)

    def __call__(self, what: str) -> None:
        self.i += 1
        self.say(f"[{self.i}/{self.total}] {what}")

    def sub(self, msg: str) -> None:
        self.say("      " + msg)


@dataclass
class Comparison:
    """Result of :func:`run_compare`.

    Attributes:
        out: the output folder.
        data: the ``compare.json`` content.
        runs: method -> :class:`~ocp_dance.runs.RunResult`.
        sims: method -> mode -> :class:`~ocp_dance.sim.run.SimReport` (only the modes that ran).
        files: name -> path of every file written at the top of ``out``.
        prep: the shared :class:`~ocp_dance.pipeline.Prepared`.
    """

    out: Path
    data: dict
    runs: dict[str, RunResult]
    sims: dict[str, dict[str, Any]] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)
    prep: Any = None


# ------------------------------------------------------------------------------ simulation
def simulate_mode(motion, robot, mode: str):
    """Execute ``motion`` in MuJoCo in ``mode`` (one of :data:`SIM_MODES`).

    Returns:
        the :class:`~ocp_dance.sim.run.SimReport`.
    """
    from .sim import run

    if mode not in SIM_MODES:
        raise ValueError(f"mode: expected one of {', '.join(SIM_MODES)}, got {mode!r}")
    return run.simulate_once(motion, robot, stabilizer=(mode == "stabilizer"))


# ------------------------------------------------------------------------------ series for figures
def zmp_bounds(polygons: list) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2), (N, 2) [m]: the smallest and largest x and y of each support hull (NaN if empty)."""
    lo = np.full((len(polygons), 2), np.nan)
    hi = np.full((len(polygons), 2), np.nan)
    for k, h in enumerate(polygons):
        h = np.asarray(h, float)
        if h.size:
            lo[k], hi[k] = h.min(axis=0), h.max(axis=0)
    return lo, hi


def motion_paths(motion, evaluation) -> dict:
    """``t`` (N,) [s]; ``left`` / ``right`` (N, 3) [m] sole centres; ``waist`` (N, 3) [m] root position."""
    s = evaluation.series
    soles = {side: np.column_stack([s["sole_xyyaw"][i, :, :2], s["sole_z"][i]]) for i, side in enumerate(("left", "right"))}
    return {"t": np.asarray(motion.t, float), **soles, "waist": np.asarray(motion.q, float)[:, :3]}


def dancer_paths(prep) -> dict:
    """The dancer's feet and waist in the robot's space and time base (as :func:`motion_paths`).

    Horizontal positions are scaled by ``prep.scale`` about the midpoint of the dancer's initial
    feet (where the robot starts, :func:`ocp_dance.scale.robot_sequence`); the feet's z is their
    reference point's height above its resting level (5th percentile), scaled; the waist's z is
    the robot's ``h_w`` plus the scaled change of the dancer's pelvis height from its initial
    value; times are shifted by the lead-in. The robot's own foot spacing is not applied, so
    the dancer's feet run a few cm wider or narrower than the robot's.
    """
    from .mocap.markers import resolve_markers

    rec, sc = prep.recognition, float(prep.scale)
    ini = rec.tasks.initial
    xy = prep.robot_xy
    out = {"t": np.asarray(rec.times, float) + prep.lead_s}
    for side in ("left", "right"):
        r = np.asarray(rec.ref[side], float)
        out[side] = np.column_stack([xy(r), sc * (r[:, 2] - np.nanpercentile(r[:, 2], 5))])
    pel = resolve_markers(prep.capture, prep.problem.markers).points(prep.capture, "pelvis")
    z = prep.robot.execution.h_w + sc * (np.asarray(rec.waist_height, float) - float(ini["waist_height"]))
    out["waist"] = np.column_stack([xy(pel), z])
    return out


def reference_paths(prep, t: np.ndarray) -> tuple[dict, dict]:
    """The task model's reference (the paper's task processors, §5.3, on ``prep.tasks``) on ``t``,
    as :func:`motion_paths`, and the STEPs' landing positions ``{"left": (K, 2), "right": (K, 2)}``."""
    from .tasks.processors import compose, support_phases, task_trajectories

    tr = task_trajectories(prep.tasks, prep.robot.execution, t)
    ref = {"t": t, "left": tr.sole_pos["left"], "right": tr.sole_pos["right"],
           "waist": np.column_stack([tr.waist_xy, tr.waist_z])}
    targets: dict[str, list] = {"left": [], "right": []}
    for ph in support_phases(prep.tasks):
        if ph.is_step:
            st = ph.task
            targets[st.foot].append(compose(ph.feet[("left", "right").index(st.support)], st.r_f)[:2])
    return ref, {k: np.asarray(v, float).reshape(-1, 2) for k, v in targets.items()}


def window_truth(truth, start_s: float | None, end_s: float | None):
    """The ground-truth tasks inside the capture window ``[start_s, end_s]``, re-based to its start
    (as :meth:`Capture.window` re-bases the capture), or ``truth`` itself without a window."""
    import copy

    if truth is None or (start_s is None and end_s is None):
        return truth
    a = start_s or 0.0
    b = math.inf if end_s is None else end_s
    out = copy.deepcopy(truth)
    keep = []
    for task in out.tasks:
        if task.t0 < a - 1e-9 or task.tf > b + 1e-9:
            continue
        task.t0 -= a
        task.tf -= a
        if hasattr(task, "t1") and task.t1 is not None:
            task.t1 -= a
        mid = getattr(task, "mid", None)
        if mid is not None:
            mid.t1 -= a
        keep.append(task)
    out.tasks = keep
    return out


# ------------------------------------------------------------------------------ the comparison
def _summary(run: RunResult) -> dict:
    r = run.report
    if run.method == "baseline":
        return {"success": r.get("success"),
                "faults_before": sum(r.get("faults_before", {}).values()), "faults_after": sum(r.get("faults_after", {}).values()),
                "faults_after_by_kind": r.get("faults_after", {}), "rule_firings": len(r.get("refinement_log", [])),
                "rounds": len(r.get("rounds", []))}
    worst = max((v for v in (r.get("violations") or {}).values() if v is not None), default=None)
    return {"success": r.get("success"), "status": r.get("status"), "iterations": r.get("iterations"),
            "n_knots": r.get("n_knots"), "windows": len(r.get("windows") or []), "violated": ", ".join(r.get("violated") or []) or "none",
            "violation_max": worst, "build_s": r.get("timings_s", {}).get("build_s"),
            "solve_s": r.get("timings_s", {}).get("solve_s")}


def simulate_run(run: RunResult, robot, sub: Callable[[str], None]) -> tuple[dict, dict, dict]:
    """Execute one method's Motion in every mode of :data:`SIM_MODES`: (mode -> SimReport,
    mode -> ``compare.json`` row, mode -> wall time [s])."""
    from .sim.run import was_simulated

    sims, rows, walls = {}, {}, {}
    for mode in SIM_MODES:
        if run.motion is None:
            rows[mode] = {"status": "no motion"}
            continue
        again = was_simulated(run.motion, robot, mode == "stabilizer")  # by the OCP's execution check
        t0 = time.perf_counter()
        rep = simulate_mode(run.motion, robot, mode)
        wall = time.perf_counter() - t0
        walls[mode], sims[mode] = wall, rep
        rows[mode] = {"status": "ok", "wall_s": wall, "report": rep.as_dict()}
        sub(f"{NAMES[run.method]} {mode.replace('_', ' ')}: "
            + ("completed" if rep.completed else f"FELL at {rep.fall_t_s:.2f} s ({rep.fall_reason})")
            + (" (the execution check's run of this motion)" if again else f" in {wall:.1f} s"))
    return sims, rows, walls


def stress_row(run: RunResult, trials: int, sub: Callable[[str], None], jobs: int = 1,
               robot=None) -> tuple[dict, float | None]:
    """The stress suite (:func:`~ocp_dance.sim.stress.run_stress`, with the stabilizer, seed
    :data:`STRESS_SEED`) on one method's Motion: its entry in ``robustness.methods`` and its wall
    time (None without a motion). ``robot``: the Motion's robot, as it executed it (default the
    one the Motion names)."""
    from .sim.stress import run_stress

    if run.motion is None:
        return {"status": "no motion"}, None
    t0 = time.perf_counter()
    rep = run_stress(run.motion, trials=trials, seed=STRESS_SEED, stabilizer=True, jobs=jobs,
                     motion_path=str(run.paths.get("motion", "")) or None, robot=robot)
    wall = time.perf_counter() - t0
    sub(f"{NAMES[run.method]} stress ({trials} trials per condition, stabilizer): "
        + ", ".join(f"{c} {100 * r.survival:.0f} %" for c, r in rep.conditions.items()) + f" in {wall:.1f} s")
    return {"status": "ok", **rep.as_dict()}, wall


def _robustness_head(trials: int) -> dict:
    from .sim.stress import CONDITIONS

    if trials <= 0:
        return {"trials": 0, "status": "not run (--stress-trials 0)", "methods": {}}
    return {"trials": trials, "seed": STRESS_SEED, "stabilizer": True, "conditions": list(CONDITIONS), "methods": {}}


@dataclass
class Lane:
    """One method's part of a comparison: its run, its MuJoCo executions and its stress suite."""

    run: RunResult
    sims: dict = field(default_factory=dict)
    sim_rows: dict = field(default_factory=dict)
    sim_walls: dict = field(default_factory=dict)
    stress: dict | None = None
    stress_wall: float | None = None


def run_lane(method: str, prob, out: Path, prep, sub: Callable[[str], None], stress_trials: int, stress_jobs: int,
             **kw) -> Lane:
    """Generate ``method``'s motion (:func:`~ocp_dance.runs.run_method`), execute it in every mode
    (:func:`simulate_run`), then run its stress suite (:func:`stress_row`, if ``stress_trials``)."""
    run = run_method(method, prob, out / method, prep=prep, progress=sub, **kw)
    if not run.ok:
        sub(f"{NAMES[method]} FAILED: {run.error}; the comparison goes on without its motion")
    lane = Lane(run)
    lane.sims, lane.sim_rows, lane.sim_walls = simulate_run(run, prep.robot, sub)
    if stress_trials > 0:
        lane.stress, lane.stress_wall = stress_row(run, stress_trials, sub, stress_jobs, prep.robot)
    return lane


def _lane_child(conn, method: str, prob, out: Path, prep, stress_trials: int, stress_jobs: int = 1) -> None:
    """A forked process's :func:`run_lane` (its stress trials on ``stress_jobs`` workers): its
    progress lines, then the Lane (or the error)."""
    try:
        lane = run_lane(method, prob, out, prep, lambda m: conn.send(("line", m)), stress_trials, stress_jobs)
        conn.send(("lane", lane))
    except BaseException as e:  # noqa: BLE001 - reported to the parent, which goes on
        conn.send(("error", f"{type(e).__name__}: {e}"))
    finally:
        conn.close()


class LaneProcess:
    """:func:`run_lane` in a forked process while this one works on: its progress lines reach
    ``sub`` as they come (a relay thread), :meth:`join` returns its Lane. A process that dies or
    raises gives a failed Lane (the comparison goes on without that motion)."""

    def __init__(self, method: str, prob, out: Path, prep, sub: Callable[[str], None], stress_trials: int,
                 stress_jobs: int = 1):
        import multiprocessing as mp
        import threading

        ctx = mp.get_context("fork")  # the prepared dance is inherited, not pickled
        self.method, self.out, self.sub = method, out, sub
        self.result: tuple[str, Any] | None = None
        parent, child = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_lane_child, args=(child, method, prob, out, prep, stress_trials, stress_jobs),
                                name=f"ocp-dance {method}")
        self.proc.start()
        child.close()
        self.relay = threading.Thread(target=self._relay, args=(parent,), daemon=True)
        self.relay.start()

    def _relay(self, conn) -> None:
        try:
            while True:
                kind, x = conn.recv()
                if kind == "line":
                    self.sub(x)
                else:
                    self.result = (kind, x)
                    return
        except EOFError:
            self.result = ("error", "its process ended without a result (killed or crashed)")
        finally:
            conn.close()

    def join(self) -> Lane:
        self.relay.join()
        self.proc.join()
        kind, x = self.result or ("error", "no result")
        if kind == "lane":
            return x
        err = f"{NAMES[self.method]} in its own process: {x}"
        self.sub(f"{NAMES[self.method]} FAILED: {err}; the comparison goes on without its motion")
        run = RunResult(self.method, self.out / self.method, 1, {}, error=err)
        return Lane(run, sim_rows={m: {"status": "no motion"} for m in SIM_MODES},
                    stress={"status": "no motion"})


@contextlib.contextmanager
def one_thread_each():
    """While two lanes run at once, unless the user set them: the OCP's per-knot evaluations on
    the CPUs but one (``OCP_DANCE_THREADS``; the baseline's lane is single-threaded), the BLAS /
    OpenMP libraries loaded from now on (the solver's) on one thread. Measured on the 2-core
    machine, the default dance's demo: the lanes with two threads each took 311 s (535 s of CPU),
    with one 246 s (456 s), one lane after the other about 318 s."""
    from .util import cpu_count

    want = {"OCP_DANCE_THREADS": str(max(1, cpu_count() - 1)), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    saved = {n: os.environ.get(n) for n in want}
    for n, v in want.items():
        os.environ.setdefault(n, v)
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def run_compare(prob, out: str | Path, progress: Callable[[str], None] | None = _print, stages: Stages | None = None,
                truth=None, stress_trials: int = 20, stress_jobs: int = 1, jobs: int = 1) -> Comparison:
    """Recognize once, run both methods, simulate each Motion in every mode, write the comparison.

    Args:
        prob: a :class:`~ocp_dance.problem.Problem`.
        out: output folder (``baseline/`` and ``ocp/`` are made in it).
        progress: callable(str) for progress lines, or None.
        stages: numbered stages to continue (the demo numbers its own around these
            :data:`N_STAGES`), default a new one.
        truth: the synthetic dancer's ground truth (whole dance) for the timeline, or None
            (then regenerated for a synthetic capture).
        stress_trials: trials per condition of the robustness suite on each motion (0: skipped).
        stress_jobs: its worker processes (per method, whether or not the lanes run side by side).
        jobs: 2 or more: the baseline's lane (generation, MuJoCo, stress) in a forked process
            while this one runs the OCP's (not when the OCP warm-starts from the baseline's
            motion); the results are the same as one after the other.

    Returns:
        :class:`Comparison`. Input errors raise :class:`~ocp_dance.errors.OcpDanceError`;
        a failed method or a fall does not.
    """
    from .ocp.options import ocp_options
    from .pipeline import prepare

    out = Path(out)
    st = stages or Stages(N_STAGES, progress)
    sub = st.sub
    t_all = time.perf_counter()
    timings: dict[str, Any] = {}

    st(f"recognition: {prob.path} ({prob.capture if prob.capture == 'synthetic' else Path(prob.capture).name}, robot {prob.robot})")
    t0 = time.perf_counter()
    prep = prepare(prob, progress=sub)
    timings["prepare_s"] = time.perf_counter() - t0

    what = "generation, MuJoCo execution (" + ", ".join(m.replace("_", " ") for m in SIM_MODES) + ")" + (
        f", stress suite ({stress_trials} trials per condition, stabilizer)" if stress_trials > 0 else "")
    apart = jobs > 1 and ocp_options(prob.tables.get("ocp"), prob.path).warm_start != "baseline"
    lanes: dict[str, Lane] = {}
    if apart:
        with one_thread_each():
            st(f"baseline, in a process of its own: {what} -> {out / 'baseline'}")
            # its stress trials on as many workers as the OCP's: the lane that ends first leaves
            # its core to the other's trials (on one worker the baseline's trials ran alone at the end)
            other = LaneProcess("baseline", prob, out, prep, lambda m: sub(f"[baseline] {m}"), stress_trials,
                                stress_jobs)
            st(f"OCP, at the same time: {what} -> {out / 'ocp'}")
            lanes["ocp"] = run_lane("ocp", prob, out, prep, lambda m: sub(f"[OCP] {m}"), stress_trials, stress_jobs)
            lanes = {"baseline": other.join(), **lanes}
    else:
        for method in METHODS:
            st(f"{NAMES[method]}: {what} -> {out / method}")
            kw = {"baseline_motion": lanes["baseline"].run.motion} if method == "ocp" and "baseline" in lanes else {}
            lanes[method] = run_lane(method, prob, out, prep, sub, stress_trials, stress_jobs, **kw)
    runs = {m: lanes[m].run for m in METHODS}
    for method, run in runs.items():
        timings[method] = {k: v for k, v in run.timings.items() if k != "prepare_s"}
    sims = {m: ln.sims for m, ln in lanes.items()}
    sim_rows = {m: ln.sim_rows for m, ln in lanes.items()}
    timings["simulation_s"] = {m: ln.sim_walls for m, ln in lanes.items()}
    robustness = _robustness_head(stress_trials)
    timings["stress_s"] = {}
    if stress_trials > 0:
        for m, ln in lanes.items():
            robustness["methods"][m] = ln.stress
            if ln.stress_wall is not None:
                timings["stress_s"][m] = ln.stress_wall
    timings["methods_apart"] = apart

    st("figures: zmp.png, trajectories.png, timeline.png")
    t0 = time.perf_counter()
    if truth is None and prob.capture == "synthetic":
        from .synth import synthesize

        truth = synthesize(seed=prob.seed)[1]
    files = write_figures(out, prep, runs, sims, truth=window_truth(truth, prob.start_s, prob.end_s))
    timings["figures_s"] = time.perf_counter() - t0

    st("tables: compare.json, compare.md")
    files["json"], files["md"] = out / "compare.json", out / "compare.md"
    timings["total_s"] = time.perf_counter() - t_all
    data = {
        "format": FORMAT,
        "problem": {"path": str(prob.path), "name": prob.name, "capture": prob.capture, "seed": prob.seed,
                    "robot": prep.robot.name, "start_s": prob.start_s, "end_s": prob.end_s},
        "recognition": {"counts": prep.recognition.tasks.counts(), "warnings": list(prep.recognition.warnings),
                        "scale": prep.scale, "dancer_leg_m": prep.dancer_leg_m, "lead_s": prep.lead_s,
                        "timings_s": dict(prep.timings)},
        "methods": {m: {"ok": r.ok, "exit_code": r.code, "error": r.error, "folder": m,
                        "files": {k: str(p) for k, p in r.paths.items()}, "summary": _summary(r),
                        "evaluation": r.evaluation.metrics if r.evaluation is not None else None,
                        "simulation": sim_rows[m]}
                    for m, r in runs.items()},
        "sim_modes": list(SIM_MODES),
        "robustness": robustness,
        "timings_s": timings,
        "files": {k: str(p) for k, p in files.items()},
    }
    write_json(files["json"], data)
    write_atomic(files["md"], lambda p: p.write_text(markdown(data)))
    return Comparison(out, data, runs, sims, files, prep)


def write_figures(out: Path, prep, runs: dict[str, RunResult], sims: dict, truth=None) -> dict[str, Path]:
    """``zmp.png``, ``trajectories.png`` and ``timeline.png`` into ``out``; returns name -> path."""
    from .viz import figures

    ok = {m: r for m, r in runs.items() if r.ok}
    label = f"{prep.problem.name} ({prep.robot.name})"
    zr = {}
    for m, r in runs.items():
        if not r.ok:
            zr[m] = {"error": f"no motion ({r.error})"}
            continue
        s = r.evaluation.series
        lo, hi = zmp_bounds(s["polygons"])
        measured = {mode: {"t": rep.series.get("t", []), "zmp": rep.series.get("zmp", np.zeros((0, 2))),
                           "fall_t_s": rep.fall_t_s}
                    for mode, rep in sims.get(m, {}).items() if getattr(rep, "series", None)}
        zr[m] = {"t": s["t"], "zmp": s["zmp"], "lo": lo, "hi": hi, "zmp_ref": s["zmp_ref"], "measured": measured}
    files = {"zmp": out / "zmp.png", "trajectories": out / "trajectories.png", "timeline": out / "timeline.png"}
    write_atomic(files["zmp"], lambda p: figures.zmp_figure(
        zr, p, title=f"{label}: ZMP against the support polygon's x and y extent"))
    paths = {m: motion_paths(r.motion, r.evaluation) for m, r in ok.items()}
    t = next(iter(paths.values()))["t"] if paths else np.arange(0.0, prep.upper_t[-1] + 1e-9, prep.robot.execution.dt)
    ref, targets = reference_paths(prep, t)
    write_atomic(files["trajectories"], lambda p: figures.trajectories(
        paths, p, dancer=dancer_paths(prep), reference=ref, targets=targets,
        title=f"{label}: feet and waist, robot space (dancer scaled by {prep.scale:.3f}, shifted by the {prep.lead_s:g} s lead-in)"))
    write_atomic(files["timeline"], lambda p: figures.timeline(prep.recognition, p, truth=truth))
    return files


def summary_lines(cmp: Comparison) -> list[str]:
    """The closing summary: per method its result, ZMP margin and MuJoCo outcome per mode; the files."""
    lines = []
    for m, r in cmp.runs.items():
        if not r.ok:
            lines.append(f"{NAMES[m]}: FAILED (exit {r.code}): {r.error}")
            continue
        ev = r.evaluation.metrics
        zm = ev.get("zmp_margin_min_m")
        parts = [f"ZMP margin min {zm * 1e3:.1f} mm" if zm is not None else "ZMP margin n/a",
                 f"{ev.get('joint_pos_violations')} joint limit violations"]
        for mode in SIM_MODES:
            row = cmp.data["methods"][m]["simulation"].get(mode, {})
            if row.get("status") != "ok":
                parts.append(f"{mode.replace('_', ' ')}: {row.get('reason') or row.get('status')}")
                continue
            rep = row["report"]
            parts.append(f"{mode.replace('_', ' ')}: " + ("completed" if rep["completed"] else
                                                          f"fell at {rep['fall_t_s']:.2f} s ({rep['fall_reason']})"))
        rob = (cmp.data.get("robustness") or {}).get("methods", {}).get(m, {})
        if rob.get("status") == "ok" and rob.get("survival") is not None:
            parts.append(f"stress survival (combined) {100 * rob['survival']:.0f} %")
        lines.append(f"{NAMES[m]}: ok, " + "; ".join(parts))
    lines.append(f"compare in {cmp.data['timings_s']['total_s']:.1f} s")
    lines.append("files: " + ", ".join(str(p) for p in cmp.files.values()))
    for m, r in cmp.runs.items():
        lines.append(f"       {NAMES[m]}: " + ", ".join(str(p) for p in r.paths.values()))
    return lines


# ------------------------------------------------------------------------------ markdown
#: row labels of known keys (the key itself is shown too)
LABELS = {
    "zmp_margin_min_m": "ZMP margin to the support polygon, min", "zmp_margin_min_t_s": "  at",
    "zmp_undefined_in_contact": "samples in contact with no positive vertical force",
    "zmp_ref_err_max_m": "ZMP vs desired ZMP, max", "zmp_ref_err_rms_m": "ZMP vs desired ZMP, rms",
    "joint_pos_violations": "joint position limit violations (samples x joints)",
    "joint_pos_excess_max_rad": "joint position excess, max", "joint_pos_excess_joint": "  joint",
    "joint_pos_excess_t_s": "  at", "joint_vel_ratio_max": "joint speed / limit, max",
    "joint_vel_ratio_joint": "  joint", "joint_vel_ratio_t_s": "  at",
    "knee_margin_min_rad": "knee angle beyond theta_s, min", "knee_margin_joint": "  joint", "knee_margin_t_s": "  at",
    "self_collision_min_m": "self-collision distance, min", "self_collision_pair": "  pair", "self_collision_t_s": "  at",
    "self_collision_samples": "  samples checked",
    "support_slip_max_m": "support sole slip, max", "support_tilt_max_rad": "support sole tilt, max",
    "support_height_max_m": "support sole height, max",
    "landing_err_max_m": "landing position error vs the dancer, max", "landing_yaw_err_max_rad": "landing yaw error vs the dancer, max",
    "switch_timing_err_max_s": "contact switch timing error, max", "squat_depth_err_max_m": "squat depth error, max",
    "yaw_friction_ratio_max": "yaw moment / friction limit, max (single support)",
    "friction_radius_m": "sole's equivalent friction radius", "mu": "friction coefficient",
    "n_samples": "samples", "dt_s": "output step", "duration_s": "duration",
    "support_slip_foot": "  foot", "support_slip_t_s": "  at", "support_tilt_foot": "  foot", "support_tilt_t_s": "  at",
    "support_height_foot": "  foot", "support_height_t_s": "  at", "landing_err_step": "  STEP (index)",
    "landing_yaw_err_step": "  STEP (index)", "switch_timing_err_t_s": "  at", "switch_timing_err_foot": "  foot",
    "squat_depth_err_squat": "  SQUAT (index)",
    "torque_ratio_max": "joint torque / effort limit, max (inverse dynamics)", "torque_ratio_joint": "  joint",
    "torque_ratio_t_s": "  at", "torque_over_limit_fraction": "samples with a joint torque over its limit", "yaw_friction_foot": "  foot", "yaw_friction_t_s": "  at",
    "landing_steps": "STEPs evaluated", "contact_switches": "contact switches", "squats": "SQUATs evaluated",
    "task_switch_count": "task contact switches", "switch_unmatched": "switches matching no task",
    # simulation (SimReport)
    "completed": "completed the dance", "fall_t_s": "fall time", "fall_reason": "fall reason",
    "slip_max_m": "support slip, max", "spin_max_rad": "support spin, max",
    "zmp_err_max_m": "measured ZMP vs desired, max", "zmp_err_rms_m": "measured ZMP vs desired, rms",
    "tracking_err_max_rad": "joint tracking error, max", "tracking_err_rms_rad": "joint tracking error, rms",
    "saturation_fraction": "steps with an actuator at its force limit", "real_time_factor": "real-time factor",
    "landings": "touch-downs", "contacts": "contact intervals", "saturated_joints": "saturated joints (fraction of steps)",
    # method summaries
    "faults_before": "faults before refinement", "faults_after": "faults after refinement",
    "faults_after_by_kind": "  by kind", "rule_firings": "refinement rule firings", "rounds": "refinement rounds",
    "success": "solved", "status": "solver status", "iterations": "IPOPT iterations", "n_knots": "knots",
    "windows": "windows", "violated": "violated constraint groups", "violation_max": "worst constraint violation",
    "build_s": "build time", "solve_s": "solve time",
}
#: labels of the SimReport keys where they differ from the evaluator's of the same name
SIM_LABELS = {"landing_err_max_m": "touch-down position error vs the plan, max", "duration_s": "duration of the motion",
              "torque_ratio_max": "feed-forward torque / effort limit, max"}
#: evaluator rows in this order (each contract key followed by its details); keys not listed follow as found
FIRST = (
    "zmp_margin_min_m", "zmp_margin_min_t_s", "zmp_undefined_in_contact", "zmp_ref_err_max_m", "zmp_ref_err_rms_m",
    "joint_pos_violations", "joint_pos_excess_max_rad", "joint_pos_excess_joint", "joint_pos_excess_t_s",
    "joint_vel_ratio_max", "joint_vel_ratio_joint", "joint_vel_ratio_t_s",
    "knee_margin_min_rad", "knee_margin_joint", "knee_margin_t_s",
    "self_collision_min_m", "self_collision_pair", "self_collision_t_s", "self_collision_samples",
    "support_slip_max_m", "support_slip_foot", "support_slip_t_s",
    "support_tilt_max_rad", "support_tilt_foot", "support_tilt_t_s",
    "support_height_max_m", "support_height_foot", "support_height_t_s",
    "landing_err_max_m", "landing_err_step", "landing_yaw_err_max_rad", "landing_yaw_err_step", "landing_steps",
    "switch_timing_err_max_s", "switch_timing_err_t_s", "switch_timing_err_foot", "contact_switches",
    "task_switch_count", "switch_unmatched",
    "squat_depth_err_max_m", "squat_depth_err_squat", "squats",
    "yaw_friction_ratio_max", "yaw_friction_foot", "yaw_friction_t_s", "friction_radius_m", "mu",
    "torque_ratio_max", "torque_ratio_joint", "torque_ratio_t_s", "torque_over_limit_fraction",
    "n_samples", "dt_s", "duration_s",
)
SKIP = {"robot", "method", "motion_path", "tasks_path"}


def unit(key: str) -> tuple[str, float, str]:
    """(unit shown, factor from the JSON's SI value, number format) of a metric key, from its suffix."""
    if key.endswith("_m"):
        return "mm", 1e3, ".2f"
    if key.endswith("_rad"):
        return "deg", 180.0 / math.pi, ".2f"
    if key.endswith("_s"):
        return "s", 1.0, ".3f"
    return "", 1.0, ".4g"


def _num(x: float, fmt: str = ".4g") -> str:
    if not math.isfinite(x):
        return str(x)
    return f"{x:{fmt}}"


def cell(key: str, v: Any) -> str:
    """A table cell of value ``v`` of metric ``key`` (converted by :func:`unit`)."""
    _, f, fmt = unit(key)
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _num(v * f, fmt)
    if isinstance(v, str):
        return v.replace("|", "\\|") or "—"
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, str) for x in v):
            return " / ".join(v)
        return str(len(v))
    if isinstance(v, dict):
        if not v:
            return "none"
        items = sorted(v.items(), key=lambda kv: -kv[1] if isinstance(kv[1], (int, float)) else 0)
        shown = ", ".join(f"{k} {_num(x) if isinstance(x, float) else x}" for k, x in items[:3])
        return shown + (f" (+{len(v) - 3})" if len(v) > 3 else "")
    return str(v)


def _label(key: str) -> str:
    return LABELS.get(key, key.replace("_", " "))


def _unit_shown(key: str, values: list) -> str:
    if any(isinstance(v, list) and not (v and all(isinstance(x, str) for x in v)) for v in values):
        return "count"
    if any(isinstance(v, (str, bool, dict)) and v != "—" for v in values):
        return ""
    return unit(key)[0]


def markdown(data: dict) -> str:
    """``compare.md`` from the ``compare.json`` content: one metric table (baseline | OCP), then the
    compute times. Every metric row names its path in ``compare.json`` under ``methods.<method>``."""
    methods = [m for m in METHODS if m in data["methods"]]
    M = data["methods"]
    prob = data["problem"]
    rec = data["recognition"]
    c = rec["counts"]
    win = ""
    if prob.get("start_s") is not None or prob.get("end_s") is not None:
        win = f", window {prob.get('start_s') or 0:g}–{prob['end_s'] if prob.get('end_s') is not None else 'end'} s"
    lines = [f"# {prob['name']}: baseline vs OCP on {prob['robot']}", "",
             f"Problem `{prob['path']}` (capture {prob['capture']}"
             + (f" seed {prob['seed']}" if prob["capture"] == "synthetic" else "") + f"{win}); "
             f"recognized {c['STEP']} STEPs ({c['STEP_mid']} with mid-point), {c['SQUAT']} SQUATs; "
             f"scale {rec['scale']:.3f}, lead-in/out {rec['lead_s']:g} s. "
             "Evaluator metrics on the dense output of each method; MuJoCo figures per execution mode "
             "(a fall is a result: its time and reason are given). Units: SI values of `compare.json` "
             "shown in mm and deg.", ""]
    head = "| metric (`compare.json` key under `methods.<method>`) | unit | " + " | ".join(NAMES[m] for m in methods) + " |"
    lines += [head, "|---|---|" + "---|" * len(methods)]

    def row(label: str, path: str, key: str, values: list) -> None:
        lines.append(f"| {label} (`{path}`) | {_unit_shown(key, values)} | " + " | ".join(cell(key, v) for v in values) + " |")

    def section(title: str) -> None:
        lines.append(f"| **{title}** | | " + " | ".join("" for _ in methods) + " |")

    section("result")
    lines.append("| result (`exit_code`) | | " + " | ".join(
        "ok" if M[m]["ok"] else f"FAILED (exit {M[m]['exit_code']}): {cell('error', M[m]['error'])}" for m in methods) + " |")
    keys: list[str] = []
    for m in methods:
        for k in M[m]["summary"]:
            if k not in keys:
                keys.append(k)
    for k in keys:
        vals = [M[m]["summary"].get(k) if k in M[m]["summary"] else "—" for m in methods]
        row(_label(k), f"summary.{k}", k, vals)

    section("evaluator (dense output)")
    evs = [M[m]["evaluation"] or {} for m in methods]
    keys = [k for k in FIRST if any(k in ev for ev in evs)]
    for ev in evs:
        keys += [k for k in ev if k not in keys and k not in SKIP]
    for k in keys:
        row(_label(k), f"evaluation.{k}", k, [ev.get(k, "—") if k in ev else "—" for ev in evs])

    for mode in data.get("sim_modes", SIM_MODES):
        section(f"MuJoCo, {mode.replace('_', ' ')}")
        runs = [M[m]["simulation"].get(mode, {"status": "not run"}) for m in methods]
        lines.append(f"| status (`simulation.{mode}.status`) | | " + " | ".join(
            r["status"] + (f": {cell('reason', r['reason'])}" if r.get("reason") else "") for r in runs) + " |")
        keys = []
        for r in runs:
            for k in r.get("report", {}):
                if k not in keys:
                    keys.append(k)
        for k in keys:
            vals = [r["report"].get(k) if "report" in r else "—" for r in runs]
            row(SIM_LABELS.get(k) or _label(k), f"simulation.{mode}.report.{k}", k, vals)

    lines += robustness_lines(data, methods)

    T = data["timings_s"]
    lines += ["", "Compute time (wall clock, this machine):", "", "| stage | time [s] |", "|---|---|",
              f"| recognition: capture, tasks, scale, upper body (shared by both methods) | {T['prepare_s']:.1f} |"]
    for m in methods:
        tm = T.get(m, {})
        lines.append(f"| {NAMES[m]}: generation | {tm.get('generation_s', float('nan')):.1f} |")
        if "evaluation_s" in tm:
            lines.append(f"| {NAMES[m]}: evaluation | {tm['evaluation_s']:.1f} |")
    for m in methods:
        for mode, s in T.get("simulation_s", {}).get(m, {}).items():
            lines.append(f"| {NAMES[m]}: MuJoCo {mode.replace('_', ' ')} | {s:.1f} |")
    for m in methods:
        if m in T.get("stress_s", {}):
            lines.append(f"| {NAMES[m]}: stress suite | {T['stress_s'][m]:.1f} |")
    lines += [f"| figures | {T['figures_s']:.1f} |", f"| total | {T['total_s']:.1f} |", ""]
    if T.get("methods_apart"):
        lines += ["The baseline's rows ran in a process of their own at the same time as the OCP's: the total is "
                  "less than the sum.", ""]
    return "\n".join(lines)


def robustness_lines(data: dict, methods: list[str]) -> list[str]:
    """The robustness table of ``compare.md``: per condition of the stress suite (rows) each
    method's survival (columns), from ``compare.json``'s ``robustness``."""
    from .sim.stress import CONDITIONS, StressSettings

    rob = data.get("robustness")
    if not rob or not rob.get("trials"):
        return ["", "Robustness: " + ((rob or {}).get("status") or "not run") + "."]
    R = rob["methods"]
    lines = ["", f"Robustness (`robustness` in `compare.json`; `ocp-dance stress MOTION --stabilizer --trials "
                 f"{rob['trials']} --seed {rob['seed']}`): each perturbation alone and all combined, "
                 f"{rob['trials']} seeded trials per condition (the same draws for both methods), executed with "
                 "the stabilizer; survival = fraction of the trials completed without a fall.", "",
             "| condition | perturbation | " + " | ".join(NAMES[m] for m in methods) + " |",
             "|---|---|" + "---|" * len(methods)]
    first = next((R[m] for m in methods if R.get(m, {}).get("status") == "ok"), {})
    desc = first.get("perturbations") or StressSettings().describe()
    conds = rob.get("conditions") or list(CONDITIONS)

    def surv_cell(m: str, c: str) -> str:
        r = R.get(m, {"status": "not run"})
        if r.get("status") != "ok":
            return r.get("status", "not run")
        cc = r["conditions"].get(c)
        if cc is None:
            return "not run"
        s = f"{100 * cc['survival']:.0f} % ({cc['survived']}/{cc['trials']})"
        if cc["failures"]:
            f = cc["failures"][0]
            s += f"; first fall trial {f['trial']} at {f['time_s']:.2f} s"
        return s

    for c in conds:
        lines.append(f"| {c} | {desc.get(c, '')} | " + " | ".join(surv_cell(m, c) for m in methods) + " |")
    return lines
