"""Robustness suite (``ocp-dance stress``): a Motion executed in MuJoCo under seeded perturbations.

Each condition of :data:`CONDITIONS` is run ``trials`` times, the perturbation drawn anew per
trial, on the MuJoCo model and data (never on the Motion; :func:`perturbed_sim` and the hooks of
:func:`~ocp_dance.sim.run.simulate`):

* ``mass``: every link's mass scaled by U(0.9, 1.1), its rotational inertia with it, and the
  root body's (the base's / waist's) centre of mass shifted by a random horizontal vector of up
  to 2 cm (uniform over the disc);
* ``delay``: a 30 ms actuation delay (every command, servo target and feed-forward, applied
  30 ms late; MuJoCo's servo itself acts on the current joint state);
* ``push``: 5 horizontal pushes of 50 N for 0.1 s on the waist (the root body, at its centre of
  mass) in random directions, at random times outside the Motion's first and last second (the
  window cut in fifths, each push uniformly within its own: they do not overlap);
* ``friction``: the floor's mu at 0.8 times the plan's (the torsional friction ``mu r_yaw``
  scales with it);
* ``gains``: the servos' kp and kd each scaled by U(0.8, 1.2) per joint (the commands are still
  computed with the nominal gains: the velocity lead ``kd / kp qdot`` and the feed-forward
  ``tau / kp`` are then off by as much);
* ``combined``: all of the above at once.

A trial survives when :func:`~ocp_dance.sim.run.simulate` completes it (its own fall rule: the
base below 0.6 of its planned height, or anything but a sole on the floor). Every perturbation's
draws come from ``numpy.random.default_rng`` seeded by (seed, perturbation, trial)
(:func:`perturbation_rng`), so a run is reproducible and trial i of a condition uses the very
draws that trial i of ``combined`` uses for that perturbation. Trials run in a
``ProcessPoolExecutor`` of ``jobs`` workers; the results do not depend on ``jobs``.

>>> rep = run_stress(Motion.load("motion.npz"), trials=20, stabilizer=True)  # doctest: +SKIP
>>> rep.survival, rep.conditions["push"].failures  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import InputError, OcpDanceError

__all__ = ["CONDITIONS", "FORMAT", "PERTURBATIONS", "ConditionResult", "StressReport", "StressSettings",
           "draw_trial", "perturbation_rng", "perturbed_sim", "run_stress", "summary_lines"]

FORMAT = "ocp-dance/stress@1"
#: the single perturbations, in report order
PERTURBATIONS = ("mass", "delay", "push", "friction", "gains")
#: the conditions: each perturbation alone, then all of them at once
CONDITIONS = PERTURBATIONS + ("combined",)


@dataclass(frozen=True)
class StressSettings:
    """Sizes of the perturbations (the defaults are the suite's; see the module docstring).

    Attributes:
        mass_scale: (lo, hi) range of the per-link mass (and inertia) factor.
        com_shift_m: [m] largest horizontal shift of the root body's centre of mass.
        delay_s: [s] actuation delay.
        push_n: [N] magnitude of each push; push_s: [s] its duration; n_pushes: pushes per trial;
        push_margin_s: [s] no push begins within this of the Motion's start or ends within it of
            its end.
        friction_factor: the floor's mu as a fraction of the plan's.
        gain_scale: (lo, hi) range of the per-joint kp and kd factors.
    """

    mass_scale: tuple[float, float] = (0.9, 1.1)
    com_shift_m: float = 0.02
    delay_s: float = 0.03
    push_n: float = 50.0
    push_s: float = 0.1
    n_pushes: int = 5
    push_margin_s: float = 1.0
    friction_factor: float = 0.8
    gain_scale: tuple[float, float] = (0.8, 1.2)

    def describe(self) -> dict[str, str]:
        """One line per perturbation: what it does (for summaries and tables)."""
        lo, hi = self.mass_scale
        glo, ghi = self.gain_scale
        return {
            "mass": f"link masses x U({lo:g}, {hi:g}), torso CoM shifted <= {self.com_shift_m * 100:g} cm",
            "delay": f"{self.delay_s * 1e3:g} ms actuation delay",
            "push": f"{self.n_pushes} pushes of {self.push_n:g} N for {self.push_s:g} s on the waist",
            "friction": f"floor mu x {self.friction_factor:g}",
            "gains": f"servo kp, kd x U({glo:g}, {ghi:g}) per joint",
            "combined": "all of the above at once",
        }


def perturbation_rng(seed: int, perturbation: str, trial: int) -> np.random.Generator:
    """The generator of one perturbation's draws in one trial: seeded by (seed, a stable number of
    the perturbation's name, trial), shared by the condition alone and by ``combined``."""
    return np.random.default_rng([int(seed), zlib.crc32(perturbation.encode()), int(trial)])


def _nominal(robot) -> dict[str, Any]:
    """What the draws need of the nominal model: body and joint names, the floor's mu."""
    from .model import build_model

    sim = build_model(robot)
    m = sim.model
    return {"bodies": [m.body(b).name for b in range(1, m.nbody)], "joints": list(sim.joint_names),
            "mu": float(robot.contact.mu)}


def draw_trial(condition: str, trial: int, seed: int, settings: StressSettings, nominal: dict,
               t0: float, t1: float) -> dict[str, Any]:
    """The parameters of one trial of ``condition`` (JSON-ready): per perturbation involved, its
    draws from :func:`perturbation_rng` (``combined``: those of every perturbation).

    Args:
        nominal: :func:`_nominal` of the robot; t0, t1: [s] the Motion's first and last time.
    """
    S = settings
    out: dict[str, Any] = {}
    for p in (PERTURBATIONS if condition == "combined" else (condition,)):
        rng = perturbation_rng(seed, p, trial)
        if p == "mass":
            f = rng.uniform(*S.mass_scale, size=len(nominal["bodies"]))
            ang, r = rng.uniform(0.0, 2 * math.pi), S.com_shift_m * math.sqrt(rng.uniform())
            out["mass_scale"] = dict(zip(nominal["bodies"], f.tolist()))
            out["com_shift_m"] = [r * math.cos(ang), r * math.sin(ang)]
        elif p == "delay":
            out["delay_s"] = S.delay_s
        elif p == "push":
            # the window split in n_pushes slots, each push within its own (no overlap unless
            # the slots are shorter than a push)
            a, b = t0 + S.push_margin_s, t1 - S.push_margin_s
            w = (b - a) / S.n_pushes
            pushes = []
            for k in range(S.n_pushes):
                tp = a + k * w + rng.uniform() * max(w - S.push_s, 0.0)
                ang = rng.uniform(0.0, 2 * math.pi)
                pushes.append({"t_s": tp, "force_n": [S.push_n * math.cos(ang), S.push_n * math.sin(ang), 0.0],
                               "duration_s": S.push_s})
            out["pushes"] = pushes
        elif p == "friction":
            out["mu"] = S.friction_factor * nominal["mu"]
        elif p == "gains":
            out["kp_scale"] = dict(zip(nominal["joints"], rng.uniform(*S.gain_scale, size=len(nominal["joints"])).tolist()))
            out["kd_scale"] = dict(zip(nominal["joints"], rng.uniform(*S.gain_scale, size=len(nominal["joints"])).tolist()))
        else:
            raise ValueError(f"unknown perturbation {p!r}")
    return out


def perturbed_sim(robot, params: dict[str, Any]):
    """The :class:`~ocp_dance.sim.model.SimModel` of one trial: built on the floor of ``mu`` (if
    given), then its ``MjModel`` arrays altered: masses and inertias (``mass_scale``), the root
    body's centre of mass (``com_shift_m``), the servos' gains (``kp_scale``, ``kd_scale``: the
    position actuator's ``gainprm[0] = kp``, ``biasprm[1:3] = -kp, -kd``). ``sim.kp`` / ``sim.kd``
    stay the nominal gains (the controller's)."""
    import mujoco

    from .model import build_model

    contact = robot.contact.with_mu(params["mu"]) if "mu" in params else None
    sim = build_model(robot, contact=contact)
    m = sim.model
    if "mass_scale" in params:
        for name, f in params["mass_scale"].items():
            b = m.body(name).id
            m.body_mass[b] *= f
            m.body_inertia[b] *= f
        from .run import _root_body

        m.body_ipos[_root_body(m), :2] += params["com_shift_m"]
        mujoco.mj_setConst(m, mujoco.MjData(m))
    if "kp_scale" in params:
        for a, name in enumerate(sim.joint_names):
            kp, kd = sim.kp[a] * params["kp_scale"][name], sim.kd[a] * params["kd_scale"][name]
            m.actuator_gainprm[a, 0] = kp
            m.actuator_biasprm[a, 1] = -kp
            m.actuator_biasprm[a, 2] = -kd
    return sim


# ------------------------------------------------------------------------------ the trials
_WORKER: dict[str, Any] = {}


#: the parent's (Motion, robot) while its pool starts: a forked worker finds the very objects its
#: parent prepared (their MuJoCo references computed once, inherited); a spawned one loads its own
_PARENT: dict = {}


def _init_worker(motion, stabilizer: bool) -> None:
    from ..robots.registry import load_motion_robot

    robot = _PARENT["robot"] if _PARENT.get("motion") is motion else load_motion_robot(motion)
    _WORKER.update(motion=motion, robot=robot, stabilizer=stabilizer)


def _run_trial(task: tuple[str, int, dict]) -> dict[str, Any]:
    """One trial in a worker: its perturbed model, delay and pushes, then ``simulate``."""
    from . import run

    condition, trial, params = task
    motion, robot = _WORKER["motion"], _WORKER["robot"]
    wall = time.perf_counter()
    sim = perturbed_sim(robot, params)
    pushes = [(p["t_s"], p["force_n"], p["duration_s"]) for p in params.get("pushes", [])]
    rep = run.simulate(motion, robot, sim=sim, stabilizer=_WORKER["stabilizer"], delay_s=params.get("delay_s", 0.0),
                       pushes=pushes)
    return {"completed": bool(rep.completed), "time_s": rep.fall_t_s, "cause": rep.fall_reason,
            "slip_m": float(rep.slip_max_m), "spin_rad": float(rep.spin_max_rad), "wall_s": time.perf_counter() - wall}


@dataclass
class ConditionResult:
    """The trials of one condition.

    Attributes:
        name: one of :data:`CONDITIONS`.
        runs: per trial ``{"trial", "completed", "time_s" (fall time or None), "cause" (simulate's
            fall reason), "last_push_s" (start of the last push before the fall, or None),
            "slip_m", "spin_rad" (the worst support slip and spin of the trial, up to the fall),
            "wall_s", "params" (:func:`draw_trial`)}``.
    """

    name: str
    runs: list[dict] = field(default_factory=list)

    @property
    def survival(self) -> float:
        """Fraction (0-1) of the trials completed."""
        return sum(r["completed"] for r in self.runs) / len(self.runs) if self.runs else float("nan")

    @property
    def failures(self) -> list[dict]:
        """``{"trial", "time_s", "cause", "last_push_s"}`` of every trial that fell."""
        return [{k: r[k] for k in ("trial", "time_s", "cause", "last_push_s")} for r in self.runs if not r["completed"]]

    @property
    def slip_median_m(self) -> float | None:
        """[m] median over the completed trials of their worst support slip (None: none completed)."""
        v = [r["slip_m"] for r in self.runs if r["completed"] and r.get("slip_m") is not None]
        return float(np.median(v)) if v else None

    def as_dict(self) -> dict[str, Any]:
        return {"survival": self.survival, "survived": sum(r["completed"] for r in self.runs), "trials": len(self.runs),
                "failures": self.failures, "slip_median_m": self.slip_median_m, "runs": [dict(r) for r in self.runs]}


@dataclass
class StressReport:
    """Result of :func:`run_stress`; :attr:`survival` is the ``combined`` condition's rate."""

    motion_path: str | None
    robot: str
    duration_s: float
    trials: int
    seed: int
    stabilizer: bool
    settings: StressSettings
    contact: dict
    conditions: dict[str, ConditionResult]
    wall_s: float = 0.0

    @property
    def survival(self) -> float | None:
        """The ``combined`` condition's survival rate (None if it was not run)."""
        c = self.conditions.get("combined")
        return c.survival if c is not None else None

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``ocp-dance/stress@1``)."""
        return {"format": FORMAT, "survival": self.survival,
                "conditions": {k: c.as_dict() for k, c in self.conditions.items()},
                "trials": self.trials, "seed": self.seed, "stabilizer": self.stabilizer,
                "motion": self.motion_path, "robot": self.robot, "duration_s": self.duration_s,
                "contact": self.contact, "settings": dataclasses.asdict(self.settings),
                "perturbations": self.settings.describe(), "wall_s": self.wall_s}


def _check(motion, robot, trials: int, seed: int, conditions: Sequence[str], jobs: int, settings: StressSettings,
           source: str) -> None:
    if motion.q.shape[1] != robot.nq:
        raise InputError(source, "q", f"{robot.nq} columns for {robot.name}, got {motion.q.shape[1]}")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise InputError("--trials", "", f"expected a whole number >= 1, got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("--seed", "", f"expected a whole number >= 0, got {seed!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError("--jobs", "", f"expected a whole number >= 1, got {jobs!r}")
    bad = [c for c in conditions if c not in CONDITIONS]
    if bad or not conditions:
        raise InputError("--conditions", "", f"expected some of {', '.join(CONDITIONS)} (comma-separated), "
                                             f"got {','.join(conditions)!r}")
    span = float(motion.t[-1] - motion.t[0]) if len(motion.t) else 0.0
    need = 2 * settings.push_margin_s + settings.push_s
    if {"push", "combined"} & set(conditions) and span <= need:
        raise InputError(source, "t", f"the pushes need a motion longer than {need:g} s (none in its first and "
                                      f"last {settings.push_margin_s:g} s), got {span:g} s")


def run_stress(motion, trials: int = 20, seed: int = 0, stabilizer: bool = False,
               conditions: Sequence[str] = CONDITIONS, jobs: int = 1, settings: StressSettings | None = None,
               motion_path: str | None = None, progress: Callable[[str], None] | None = None,
               robot=None) -> StressReport:
    """Execute ``motion`` under every condition, ``trials`` times each (module docstring).

    Args:
        motion: a :class:`~ocp_dance.motion.Motion`; its robot is
            :func:`~ocp_dance.robots.registry.load_motion_robot`'s.
        trials: per condition; seed: base seed (>= 0) of every draw.
        stabilizer: execute with the §6.5 stabilizer (else open loop).
        conditions: some of :data:`CONDITIONS`, run in that order.
        jobs: worker processes.
        settings: perturbation sizes (default :class:`StressSettings`, e.g. ``push_n=1000``).
        motion_path: recorded in the report.
        progress: callable(str) for one line per finished condition, or None.
        robot: the Motion's robot if the caller holds it (what its executions of this Motion
            computed is reused); default :func:`~ocp_dance.robots.registry.load_motion_robot`'s.

    What every trial's execution computes from the Motion alone (the servo targets, the
    feed-forward, the stabilizer's maps: :func:`~ocp_dance.sim.run.prepare_references`) is
    computed once, here, and inherited by the forked workers.

    Raises:
        InputError: bad trials / seed / jobs / conditions, a motion too short for its pushes or
            not of its robot.
    """
    from concurrent.futures import ProcessPoolExecutor

    from ..robots.registry import load_motion_robot

    from .run import prepare_references

    settings = settings or StressSettings()
    conditions = list(conditions)
    robot = load_motion_robot(motion) if robot is None else robot
    source = motion_path or "<motion>"
    if motion.robot != robot.name:
        raise InputError(source, "robot", f"a motion of {robot.name}, got one of {motion.robot}")
    _check(motion, robot, trials, seed, conditions, jobs, settings, source)
    plan = motion.plan_contact
    if plan is not None:
        plan.check_same(robot.contact, source, "the simulated robot's contact model")
    nominal = _nominal(robot)
    t0, t1 = float(motion.t[0]), float(motion.t[-1])
    tasks = [(c, i, draw_trial(c, i, seed, settings, nominal, t0, t1)) for c in conditions for i in range(trials)]
    results: list[dict | None] = [None] * len(tasks)
    left = {c: trials for c in conditions}
    wall = time.perf_counter()
    prepare_references(motion, robot, stabilizer)
    _PARENT.update(motion=motion, robot=robot)
    try:
        with ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker, initargs=(motion, stabilizer)) as ex:
            _run_all(ex, tasks, results, left, trials, wall, progress)
    finally:
        _PARENT.clear()
    wall = time.perf_counter() - wall

    out: dict[str, ConditionResult] = {c: ConditionResult(c) for c in conditions}
    for (c, i, params), res in zip(tasks, results):
        t_fall = res["time_s"]
        before = [p["t_s"] for p in params.get("pushes", []) if t_fall is not None and p["t_s"] <= t_fall]
        out[c].runs.append({"trial": i, "completed": res["completed"], "time_s": t_fall, "cause": res["cause"],
                            "last_push_s": max(before) if before else None, "slip_m": res.get("slip_m"),
                            "spin_rad": res.get("spin_rad"), "wall_s": res["wall_s"], "params": params})
    return StressReport(motion_path=motion_path, robot=robot.name, duration_s=t1 - t0, trials=trials, seed=seed,
                        stabilizer=stabilizer, settings=settings, contact=robot.contact.as_dict(), conditions=out,
                        wall_s=wall)


def _run_all(ex, tasks, results: list, left: dict, trials: int, wall: float, progress) -> None:
    """Submit every trial to the pool ``ex``, collect the results in ``results`` and report each
    condition when its last trial is in."""
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    futures = {ex.submit(_run_trial, task): k for k, task in enumerate(tasks)}
    for fut in as_completed(futures):
        k = futures[fut]
        try:
            results[k] = fut.result()
        except BrokenProcessPool:
            raise OcpDanceError(f"stress: a worker process died (killed or crashed) running trial {tasks[k][1]} "
                                f"of condition {tasks[k][0]}; no report written") from None
        c = tasks[k][0]
        left[c] -= 1
        if left[c] == 0 and progress:
            ok = sum(results[j]["completed"] for j, t in enumerate(tasks) if t[0] == c)
            progress(f"  {c:<9} {ok}/{trials} survived ({time.perf_counter() - wall:.0f} s)")


def summary_lines(rep: StressReport, max_failures: int = 3) -> list[str]:
    """The human summary: per condition the survival and its first falls (time, cause)."""
    mode = "with the stabilizer" if rep.stabilizer else "open loop"
    lines = [f"stress: {rep.motion_path or 'motion'} ({rep.robot}, {rep.duration_s:.1f} s) {mode}, "
             f"{rep.trials} trials per condition, seed {rep.seed}, in {rep.wall_s:.0f} s"]
    desc = rep.settings.describe()
    for name, c in rep.conditions.items():
        ok = sum(r["completed"] for r in c.runs)
        sm = c.slip_median_m
        slip = f", slip median {1e3 * sm:.1f} mm" if sm is not None else ""
        lines.append(f"  {name:<9} {ok:>3}/{len(c.runs)} survived ({100 * c.survival:.0f} %{slip})  [{desc[name]}]")
        for f in c.failures[:max_failures]:
            push = f" ({f['time_s'] - f['last_push_s']:.2f} s after a push)" if f["last_push_s"] is not None else ""
            lines.append(f"      trial {f['trial']}: fell at {f['time_s']:.3f} s{push}: {f['cause']}")
        if len(c.failures) > max_failures:
            lines.append(f"      ... {len(c.failures) - max_failures} more falls")
    if rep.survival is not None:
        lines.append(f"survival (combined): {100 * rep.survival:.0f} %")
    return lines
