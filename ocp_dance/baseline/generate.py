"""The paper's task generation system (Nakaoka et al. 2007, §5, Fig. 6) on a robot model.

One generation pass: task processors (eqs. 5-10) -> desired ZMP (eqs. 11-14) -> leg IK
between waist and feet -> ZMP compensation filter (horizontal waist, iterated with re-IK) ->
yaw-moment compensation filter (torso yaw, single support) -> fault checks (Fig. 6e: joint
range, joint velocity, knee angle below theta_s, leg reach, self-collision).

Skill refinement (§5.7, §6.4): each fault is attributed to a STEP and changes one skill
parameter of it by one rule; the motion is then regenerated from that STEP's time ("run time
back and regenerate"). Because the ZMP filter works on the whole motion at once, every
regeneration here re-runs the filters over the whole motion; the processors and the IK
before the modified STEP give the same result as before. Rules (each firing is logged with
time, task, fault kind, parameter, old -> new):

(a) hip-yaw joint range: psi_f of the STEP moves toward the feet's mean heading; (a') (our
    addition, same spirit) when psi_f is already there, or on hip-yaw over-speed, the STEP
    turns the foot less (yaw_f toward the swing foot's start yaw).
(b) reach (knee below theta_s, IK cannot reach, other leg-joint range) and (e) knee velocity:
    r_f moves toward the swing foot's start position; before a mid-point's t1, r1 moves
    toward the midpoint of the start and finish positions.
(c) leg-leg self-collision while both feet are down: the landing yaw of the last STEP turns
    outward (toe-out).
(d) leg-leg self-collision during a STEP: r_f rotates about the swing foot's start position,
    away from the support foot (r1 and R1 when the collision comes before the mid-point; when
    the rotation gains less than 5 mm sideways, r_f moves 1.5 cm sideways), and R_f turns
    toward the support foot's heading, so that the swing foot's inner toe or heel moves away.

Failure (nothing claims success): the ZMP filter stops a pass as soon as it diverges (see
:mod:`.zmp_filter`: in practice the balance asks for a waist the legs cannot reach, which the
fault checks then report as reach / knee faults, and refinement acts on them); a diverged
pass skips the yaw filter. Every round's motion is ranked (a round whose filter ended below
``zmp_fail_m`` without diverging beats one that did not; then fewer faults; then the smaller
final ZMP error max) and the best one is kept apart. The generation has failed when the final
round's filter diverged or ended above ``zmp_fail_m``: :class:`GenerationResult` then has
``success`` False, ``failure`` says why in one line, and ``best_motion`` is the best round's
motion (``motion`` stays the last round's). :func:`baseline_failure` adds the evaluator's
test (ZMP margin) that :func:`ocp_dance.runs.run_baseline` applies.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ..motion import Motion
from ..robots.registry import robot_spec
from ..robots.leg_ik import solve_legs_trajectory
from ..robots.stance import joint_axis
from ..tasks.model import MidPoint, Step, TaskSequence
from ..util import true_runs
from ..zmp import multibody_zmp
from .desired_zmp import desired_zmp
from ..tasks.processors import relative, task_trajectories, wrap
from .zmp_filter import DIVERGE_FACTOR, DIVERGE_MIN, compensate

SIDES = ("left", "right")


@dataclass(frozen=True)
class BaselineOptions:
    """Options of the baseline generator ([baseline] table of a problem file)."""

    zmp_max_iter: int = 8  # ZMP filter iterations per pass
    zmp_tol: float = 0.002  # [m] stop when the ZMP error max is below this
    zmp_boundary: str = "zero"  # tridiagonal boundary of the ZMP filter
    # ZMP filter divergence guard: a pass stops when its error max exceeds zmp_diverge_factor
    # times the best so far and zmp_diverge_m [m] (or is non-finite); 0 disables the factor test
    zmp_diverge_factor: float = DIVERGE_FACTOR
    zmp_diverge_m: float = DIVERGE_MIN
    zmp_fail_m: float = 0.05  # [m] the final ZMP filter error max above this is a failure
    zmp_margin_tol_m: float = 0.01  # [m] an evaluator ZMP margin below minus this is a failure
    yaw_filter: bool = True  # yaw-moment compensation on the torso yaw (single support)
    yaw_smooth: float = 5.0  # yaw filter: weight of torso-yaw acceleration changes between frames
    refine: bool = True  # skill refinement rules
    max_rounds: int = 20  # regenerations at most
    max_firings_per_task: int = 20  # rule firings per task at most
    collision_stride: int = 4  # self-collision checked every N output samples
    collision_margin: float = 0.0  # [m] distances below this are faults
    reach_tol: float = 1e-4  # [m] IK residual above which a foot is unreachable
    step_fraction: float = 0.1  # rule (b): fraction of the distance to the start moved per firing
    yaw_step: float = math.radians(5.0)  # rules (a), (c), (d): rotation per firing [rad]


@dataclass
class Fault:
    """One fault found by the checks: kind, first sample, side, joint or pair."""

    kind: str  # joint_range | joint_velocity | knee_singular | reach | self_collision | upper_body
    k: int
    t: float
    side: str | None = None
    joint: str | None = None
    value: float = 0.0
    detail: str = ""


@dataclass
class GenerationResult:
    """Output of :func:`generate`."""

    motion: Motion  # the last round's
    tasks: TaskSequence  # the refined sequence (robot space)
    report: dict[str, Any]
    success: bool = True  # False: the ZMP filter diverged or did not converge in the final round
    failure: str | None = None  # one line saying what failed
    best_motion: Motion | None = None  # the best round's motion (see the module docstring)
    best_round: int = 0


# ---------------------------------------------------------------------------------------------
def _rot(rpy) -> np.ndarray:
    return pin.rpy.rpyToMatrix(float(rpy[0]), float(rpy[1]), float(rpy[2]))


class _Pass:
    """One generation pass on a fixed task sequence."""

    def __init__(self, robot, seq: TaskSequence, t: np.ndarray, upper_q: np.ndarray | None, opts: BaselineOptions):
        self.robot, self.seq, self.t, self.opts = robot, seq, t, opts
        self.params = robot.execution
        self.dt = float(t[1] - t[0])
        self.traj = task_trajectories(seq, self.params, t)
        self.zmp_ref = desired_zmp(seq, self.traj, self.params, t)
        n = len(t)
        q0 = robot.standing_q()
        self.Q0 = np.tile(q0, (n, 1))
        if upper_q is not None:
            self.Q0[:, robot.upper_body_q] = upper_q
        self.feet = []
        for k in range(n):
            self.feet.append({s: pin.SE3(_rot(self.traj.sole_rpy[s][k]), self.traj.sole_pos[s][k]) for s in SIDES})
        # Initial waist trajectory (eq. 10) for the root: the paper's waist point is where the
        # CoM should be; shift by the standing posture's root-to-CoM offset so the lead-in
        # starts balanced and the ZMP filter leaves it still.
        off = self._com_offset()
        c, s_ = np.cos(self.traj.waist_yaw), np.sin(self.traj.waist_yaw)
        self.waist0 = self.traj.waist_xy - np.column_stack([c * off[0] - s_ * off[1], s_ * off[0] + c * off[1]])
        self.last = None

    def _com_offset(self) -> np.ndarray:
        """(2,) [m] CoM minus root, horizontal, in the root frame, in the standing posture."""
        q = self.robot.standing_q()
        data = self.robot.model.createData()
        com = pin.centerOfMass(self.robot.model, data, q)
        return (com - q[:3])[:2]

    def bases(self, waist_xy: np.ndarray) -> list[pin.SE3]:
        out = []
        for k in range(len(self.t)):
            R = pin.rpy.rpyToMatrix(0.0, 0.0, float(self.traj.waist_yaw[k]))
            p = np.array([waist_xy[k, 0], waist_xy[k, 1], self.traj.waist_z[k]])
            out.append(pin.SE3(R, p))
        return out

    def solve(self, waist_xy: np.ndarray):
        Q, infos = solve_legs_trajectory(self.robot, self.Q0, self.bases(waist_xy), self.feet)
        self.last = (waist_xy.copy(), Q, infos)
        return Q, infos

    def compute_zmp(self, waist_xy: np.ndarray):
        Q, _ = self.solve(waist_xy)
        return multibody_zmp(self.robot.model, Q, self.dt, undefined="nan")

    def compensate(self, waist0: np.ndarray, status: dict):
        """The ZMP filter from ``waist0``; returns (waist, Q, infos, history), ``status`` filled."""
        o = self.opts
        waist, hist = compensate(
            self.zmp_ref, self.compute_zmp, waist0, self.dt, max_iter=o.zmp_max_iter, tol=o.zmp_tol,
            boundary=o.zmp_boundary, diverge_factor=o.zmp_diverge_factor, diverge_min=o.zmp_diverge_m,
            status=status,
        )
        if self.last is None or not np.array_equal(self.last[0], waist):
            self.solve(waist)
        _, Q, infos = self.last
        return waist, Q, infos, hist

    def run(self, status: dict):
        return self.compensate(self.waist0, status)


# ---------------------------------------------------------------------------------------------
class FaultChecker:
    """The fault checks of Fig. 6(e) on a configuration trajectory."""

    def __init__(self, robot, opts: BaselineOptions):
        self.robot, self.opts = robot, opts
        m = robot.model
        q0 = robot.standing_q()
        self.hip_yaw = {}
        self.leg_joint_side = {}
        for s in SIDES:
            for name in robot.leg_joints[s]:
                self.leg_joint_side[name] = s
            # the hip-yaw joint: among the first three leg joints, the one turning about the vertical
            best = max(robot.leg_joints[s][:3], key=lambda n: abs(joint_axis(m, m.getJointId(n), q0, world=True)[2]))
            self.hip_yaw[s] = best
        self._sc = None
        self.leg_of_joint = {}
        for s in SIDES:
            for name in robot.leg_joints[s]:
                self.leg_of_joint[m.getJointId(name)] = s

    @property
    def self_collision(self):
        if self._sc is None:
            from ..robots.collision import SelfCollision

            self._sc = SelfCollision(self.robot)
        return self._sc

    def check(self, Q: np.ndarray, infos: list[dict], dt: float, t: np.ndarray) -> list[Fault]:
        r, m = self.robot, self.robot.model
        faults: list[Fault] = []
        names = r.actuated_joints
        # joint range
        qa = Q[:, 7:]
        lo, hi = r.q_lower - 1e-9, r.q_upper + 1e-9
        bad = (qa < lo) | (qa > hi)
        for j in np.flatnonzero(bad.any(axis=0)):
            for k0, k1 in _runs(bad[:, j]):
                name = names[j]
                exc = float(np.max(np.maximum(lo[j] - qa[k0 : k1 + 1, j], qa[k0 : k1 + 1, j] - hi[j])))
                faults.append(Fault("joint_range", k0, float(t[k0]), self.leg_joint_side.get(name), name, exc))
        # joint velocity (finite differences on the manifold)
        V = np.array([pin.difference(m, Q[k], Q[k + 1]) / dt for k in range(len(Q) - 1)])
        ratio = np.abs(V[:, 6:]) / r.v_max
        badv = ratio > 1.0 + 1e-9
        for j in np.flatnonzero(badv.any(axis=0)):
            for k0, k1 in _runs(badv[:, j]):
                faults.append(Fault("joint_velocity", k0, float(t[k0]), self.leg_joint_side.get(names[j]), names[j],
                                    float(ratio[k0 : k1 + 1, j].max())))
        # knee margin and reach
        km = np.array([r.knee_margin(q) for q in Q])
        for i, s in enumerate(SIDES):
            for k0, k1 in _runs(km[:, i] < r.execution.theta_s):
                faults.append(Fault("knee_singular", k0, float(t[k0]), s, r.knee_joints[i], float(km[k0 : k1 + 1, i].min())))
            err = np.array([info["pos_error"].get(s, 0.0) + info["rot_error"].get(s, 0.0) for info in infos])
            for k0, k1 in _runs(err > self.opts.reach_tol):
                faults.append(Fault("reach", k0, float(t[k0]), s, None, float(err[k0 : k1 + 1].max())))
        # self-collision (every stride samples)
        sc = self.self_collision
        ks = np.arange(0, len(Q), max(1, self.opts.collision_stride))
        colliding = []
        pair_names = sc.pairs()
        for k in ks:
            d, j = sc.at(Q[k]).min()
            if j >= 0 and d <= self.opts.collision_margin:
                cp = sc.geom.collisionPairs[j]
                ja = sc.geom.geometryObjects[cp.first].parentJoint
                jb = sc.geom.geometryObjects[cp.second].parentJoint
                colliding.append((k, d, pair_names[j], self._leg(ja), self._leg(jb)))
        # group consecutive samples of the same pair into one fault
        prev = None
        for k, d, pair, la, lb in colliding:
            if prev is not None and prev[2] == pair and k - prev[0] <= self.opts.collision_stride:
                prev = (k, d, pair)
                continue
            prev = (k, d, pair)
            legs = {la, lb} - {None}
            kind = "self_collision" if legs == set(SIDES) else ("self_collision_leg_body" if legs else "upper_body")
            faults.append(Fault(kind, k, float(t[k]), None, None, d, f"{pair[0]} - {pair[1]}"))
        return sorted(faults, key=lambda f: f.k)

    def _leg(self, joint_id: int) -> str | None:
        m = self.robot.model
        j = joint_id
        while j > 0:
            if j in self.leg_of_joint:
                return self.leg_of_joint[j]
            j = m.parents[j]
        return None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    return true_runs(mask, inclusive=True)


# ---------------------------------------------------------------------------------------------
class Refiner:
    """Skill refinement rules (a)-(e): one change of one skill parameter per fault."""

    def __init__(self, opts: BaselineOptions, checker: FaultChecker):
        self.opts, self.checker = opts, checker
        self.log: list[dict[str, Any]] = []
        self.firings: dict[int, int] = {}

    @staticmethod
    def _step_at(seq: TaskSequence, t: float, side: str | None = None) -> tuple[int, Step] | None:
        """The STEP running at t, else the last STEP that ended before t (its landing made the stance)."""
        steps = [(i, x) for i, x in enumerate(seq.tasks) if isinstance(x, Step)]
        for i, s in steps:
            if s.t0 <= t <= s.tf:
                return i, s
        before = [(i, s) for i, s in steps if s.tf < t]
        if side is not None:
            own = [(i, s) for i, s in before if s.foot == side]
            if own:
                return own[-1]
        return before[-1] if before else None

    def apply(self, seq: TaskSequence, faults: list[Fault], phases_start: dict[int, np.ndarray]) -> tuple[TaskSequence, bool]:
        """Fire one rule per faulty STEP (the earliest fault of that STEP); returns (seq, changed)."""
        seq = copy.deepcopy(seq)
        done: set[int] = set()
        changed = False
        # per STEP the earliest fault decides the rule, a speed fault only when nothing else is wrong
        # (an over-stretched leg also moves fast: the reach rule is the one to apply)
        for f in sorted(faults, key=lambda f: (f.kind == "joint_velocity", f.k)):
            if f.kind in ("upper_body", "self_collision_leg_body"):  # no leg-task rule applies
                continue
            hit = self._step_at(seq, f.t, f.side)
            if hit is None:
                continue
            i, st = hit
            if i in done or self.firings.get(i, 0) >= self.opts.max_firings_per_task:
                continue
            start = phases_start.get(i)  # swing foot start on Sigma_s (x, y, yaw)
            if start is None:
                continue
            entry = self._fire(st, f, start)
            if entry is None:
                continue
            done.add(i)
            self.firings[i] = self.firings.get(i, 0) + 1
            entry.update({"time_s": round(f.t, 4), "task_index": i, "task": f"{st.foot} STEP {st.t0:.3f}-{st.tf:.3f} s",
                          "fault": f.kind, "joint": f.joint, "detail": f.detail})
            self.log.append(entry)
            changed = True
        return seq, changed

    def _fire(self, st: Step, f: Fault, start: np.ndarray) -> dict | None:
        o = self.opts
        kind = f.kind
        hip_yaw = f.joint is not None and f.joint == self.checker.hip_yaw.get(f.side or "", None)
        if kind == "joint_velocity" and hip_yaw:
            # (a') hip-yaw over-speed: the foot turns less during this STEP (yaw_f toward the start yaw)
            old = st.yaw_f
            d = float(wrap(start[2] - old))
            if abs(d) < 1e-6:
                return None
            st.yaw_f = old + math.copysign(min(abs(d), o.yaw_step), d)
            return {"rule": "a'", "parameter": "yaw_f", "old": old, "new": st.yaw_f}
        if kind == "joint_range" and hip_yaw:
            # (a) psi_f toward the feet's mean heading on Sigma_s (the support foot is at yaw 0)
            target = 0.5 * st.yaw_f
            old = st.psi_f
            d = float(wrap(target - old))
            st.psi_f = old + math.copysign(min(abs(d), o.yaw_step), d) if abs(d) > 1e-6 else old
            if st.psi_f != old:
                return {"rule": "a", "parameter": "psi_f", "old": old, "new": st.psi_f}
            # psi_f is already midway between the feet: the feet are turned too far apart for
            # the hip-yaw range; the landing turns back toward the swing foot's start yaw
            old = st.yaw_f
            d = float(wrap(start[2] - old))
            if abs(d) < 1e-6:
                return None
            st.yaw_f = old + math.copysign(min(abs(d), o.yaw_step), d)
            st.psi_f = 0.5 * st.yaw_f
            return {"rule": "a'", "parameter": "yaw_f, psi_f", "old": old, "new": st.yaw_f}
        if kind in ("knee_singular", "reach", "joint_range", "joint_velocity"):
            # (b) / (e): shorten the step (or the mid-point) toward the start
            if st.mid is not None and f.t < st.mid.t1:
                old = list(st.mid.r1)
                goal = 0.5 * (np.asarray(start[:2]) + np.asarray(st.r_f))
                new_xy = np.asarray(old[:2]) + o.step_fraction * (goal - np.asarray(old[:2]))
                st.mid = MidPoint(st.mid.t1, [float(new_xy[0]), float(new_xy[1]), old[2] * (1 - o.step_fraction)], st.mid.rpy1)
                return {"rule": "e" if kind == "joint_velocity" else "b", "parameter": "r1", "old": old, "new": list(st.mid.r1)}
            old = list(st.r_f)
            new = np.asarray(old) + o.step_fraction * (np.asarray(start[:2]) - np.asarray(old))
            st.r_f = [float(new[0]), float(new[1])]
            return {"rule": "e" if kind == "joint_velocity" else "b", "parameter": "r_f", "old": old, "new": st.r_f}
        if kind == "self_collision":
            away = 1.0 if st.foot == "left" else -1.0  # +y of Sigma_s is to the left of the support foot
            if f.t > st.tf or f.t < st.t0:
                # (c) knees collide while both feet are down: turn the landing toe-out
                old = st.yaw_f
                st.yaw_f = old + away * o.yaw_step
                return {"rule": "c", "parameter": "yaw_f", "old": old, "new": st.yaw_f}
            c, s = math.cos(away * o.yaw_step), math.sin(away * o.yaw_step)
            if st.mid is not None and f.t < st.mid.t1:
                # (d) on the way to the mid-point: rotate r1 and R1 about the start instead
                d = np.asarray(st.mid.r1[:2]) - np.asarray(start[:2])
                old = list(st.mid.r1)
                xy = np.asarray(start[:2]) + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
                rpy = list(st.mid.rpy1)
                rpy[2] += away * o.yaw_step
                st.mid = MidPoint(st.mid.t1, [float(xy[0]), float(xy[1]), old[2]], rpy)
                return {"rule": "d", "parameter": "r1, R1", "old": old, "new": list(st.mid.r1)}
            # (d) during the step: rotate r_f about the start so that it moves away from the
            # support foot (the direction of rotation that increases away * y on Sigma_s); when
            # that gains less than 5 mm sideways (short or sideways steps), shift 1.5 cm sideways.
            d = np.asarray(st.r_f) - np.asarray(start[:2])
            old = list(st.r_f)
            best = None
            for sign in (1.0, -1.0):
                cc, ss = math.cos(sign * o.yaw_step), math.sin(sign * o.yaw_step)
                cand = np.asarray(start[:2]) + np.array([cc * d[0] - ss * d[1], ss * d[0] + cc * d[1]])
                gain = away * (cand[1] - old[1])
                if best is None or gain > best[0]:
                    best = (gain, cand)
            if best[0] < 0.005:
                st.r_f = [old[0], old[1] + away * 0.015]
            else:
                st.r_f = best[1].tolist()
            # ... and R_f turns toward the support foot's heading (the swing foot's inner toe or
            # heel moves away from the support foot)
            old_yaw = st.yaw_f
            if abs(old_yaw) > 1e-6:
                st.yaw_f = old_yaw - math.copysign(min(abs(old_yaw), o.yaw_step), old_yaw)
            return {"rule": "d", "parameter": "r_f, yaw_f", "old": (old, old_yaw), "new": (st.r_f, st.yaw_f)}
        return None


def _starts(seq: TaskSequence) -> dict[int, np.ndarray]:
    """Swing foot start pose on Sigma_s (x, y, yaw) of every STEP, by task index."""
    from ..tasks.processors import support_phases

    phases = support_phases(seq)
    out = {}
    idx = {id(x): i for i, x in enumerate(seq.tasks)}
    for ph in phases:
        if isinstance(ph.task, Step):
            st = ph.task
            S = ph.feet[SIDES.index(st.support)]
            out[idx[id(st)]] = relative(S, ph.feet[SIDES.index(st.foot)])
    return out


# ---------------------------------------------------------------------------------------------
def generate(robot, seq: TaskSequence, upper_t: np.ndarray | None = None, upper_q: np.ndarray | None = None,
             opts: BaselineOptions = BaselineOptions(), progress=None) -> GenerationResult:
    """Generate the baseline Motion of a robot-space task sequence.

    Args:
        robot: registry robot.
        seq: task sequence in the robot's space and time base (:func:`ocp_dance.scale.robot_sequence`).
        upper_t, upper_q: retargeted upper body: times (M,) [s] in the same time base and
            joint values (M, n_upper) in ``robot.upper_body_joints`` order; None = standing.
        opts: options.
        progress: callable(str) for progress lines, or None.
    """
    say = progress or (lambda s: None)
    dt = robot.execution.dt
    end = max(x.tf for x in seq.tasks)
    t = np.arange(0.0, end + 0.5 * dt, dt)
    uq = None
    if upper_q is not None:
        uq = np.column_stack([np.interp(t, upper_t, upper_q[:, j]) for j in range(upper_q.shape[1])])
    checker = FaultChecker(robot, opts)
    refiner = Refiner(opts, checker)
    rounds = []
    first_faults = None
    best = None  # (rank, round, Q, contact, zmp_ref) of the best round so far
    cur = copy.deepcopy(seq)
    for rnd in range(opts.max_rounds + 1):
        t0 = time.perf_counter()
        gp = _Pass(robot, cur, t, uq, opts)
        st1: dict = {}
        waist, Q, infos, hist = gp.run(st1)
        statuses = [st1]
        t1 = time.perf_counter()
        yaw_report = None
        if opts.yaw_filter and st1["diverged"]:
            say(f"round {rnd}: yaw filter skipped (the ZMP filter diverged)")
        elif opts.yaw_filter:
            try:
                from .yaw_filter import yaw_compensation
            except ImportError:  # pragma: no cover
                yaw_compensation = None
            if yaw_compensation is not None:
                Qy, yaw_report = yaw_compensation(robot, Q, dt, gp.traj.contact,
                                                  weight_smooth=opts.yaw_smooth)
                if not np.array_equal(Qy, Q):
                    # the torso-yaw change moves the ZMP too: one more ZMP filter pass on the
                    # compensated torso (both filters are in the paper's generation loop)
                    j = robot.torso_yaw_q
                    gp.Q0[:, j] = Qy[:, j]
                    st2: dict = {}
                    _, Q, infos, hist2 = gp.compensate(waist, st2)
                    statuses.append(st2)
                    hist = hist + [(h[0] + len(hist), h[1], h[2]) for h in hist2]
        t2 = time.perf_counter()
        faults = checker.check(Q, infos, dt, t)
        t3 = time.perf_counter()
        counts = _count(faults)
        diverged = next((s for s in statuses if s["diverged"]), None)
        final_err = float(hist[-1][1])
        zmp_ok = diverged is None and final_err <= opts.zmp_fail_m  # NaN compares False
        rounds.append({"round": rnd, "zmp_filter": [list(h) for h in hist], "faults": counts,
                       "zmp_filter_status": statuses, "zmp_error_final_m": final_err,
                       "zmp_diverged": diverged is not None,
                       "time_filter_s": t1 - t0, "time_yaw_s": t2 - t1, "time_check_s": t3 - t2})
        say(f"round {rnd}: ZMP error {hist[0][1] * 1000:.1f} -> {final_err * 1000:.2f} mm in {len(hist) - 1} iterations"
            + (f" (DIVERGED: {diverged['reason']}; stopped)" if diverged else "")
            + f"; faults {sum(counts.values())} {counts}")
        rank = (not zmp_ok, sum(counts.values()) if zmp_ok else 0, final_err if math.isfinite(final_err) else math.inf)
        if best is None or rank < best[0]:
            best = (rank, rnd, Q.copy(), gp.traj.contact, gp.zmp_ref)
        if first_faults is None:
            first_faults = counts
        if not opts.refine or not faults:
            break
        nxt, changed = refiner.apply(cur, faults, _starts(cur))
        arm_faults = [f for f in faults if f.kind in ("upper_body", "self_collision_leg_body")]
        if arm_faults and uq is not None:
            # our addition (the paper has no rule for the arms): abduct the arm where it meets
            # the body in the generated motion, as the retargeting does for the standing legs
            from ..retarget.avoid import avoid_arm_collisions

            uq_new, arep = avoid_arm_collisions(robot, t, uq, checker=checker.self_collision, body_q=Q)
            if not np.array_equal(uq_new, uq):
                uq = uq_new
                changed = True
                refiner.log.append({"rule": "arm", "parameter": "shoulder roll", "time_s": round(arm_faults[0].t, 4),
                                    "fault": arm_faults[0].kind, "detail": arm_faults[0].detail,
                                    "new": {s_: float(r.max_abduction) for s_, r in arep.sides.items()}})
        if not changed or rnd == opts.max_rounds:
            break
        cur = nxt
    feet_moved = _feet_moved(robot, Q, gp)
    last = rounds[-1]
    failure = None
    err = last["zmp_error_final_m"]
    if last["zmp_diverged"]:
        failure = (f"ZMP filter diverged in round {rnd} (error {err:.3g} m "
                   f"{'>' if not err <= opts.zmp_fail_m else '<='} {opts.zmp_fail_m:g} m)")
    elif not err <= opts.zmp_fail_m:
        failure = (f"ZMP filter did not converge in round {rnd} (error {err:.3g} m > "
                   f"{opts.zmp_fail_m:g} m after {len(hist) - 1} iterations)")
    best_round = best[1]
    if failure is not None:
        say(f"baseline failed: {failure}; best round {best_round} "
            f"(ZMP error {rounds[best_round]['zmp_error_final_m'] * 1000:.1f} mm)")
    report = {
        "method": "baseline",
        "success": failure is None,
        "failure": failure,
        "best_round": best_round,
        "rounds": rounds,
        "faults_before": first_faults,
        "faults_after": counts,
        "faults_after_list": [f.__dict__ for f in faults][:200],
        "refinement_log": refiner.log,
        "zmp_filter_final": [list(h) for h in hist],
        "yaw_filter": yaw_report,
        "feet_moved_by_ik_max_m": feet_moved,
        "n_samples": len(t),
        "dt_s": dt,
        "contact": robot.contact.as_dict(),
    }
    def make(Q_, contact, zmp_ref):
        return Motion(
            t=t, q=Q_, joint_names=list(robot.actuated_joints), robot=robot.name, contact=contact,
            zmp_ref=zmp_ref, urdf=robot.urdf, sole_frames=list(robot.sole_frames), sole_offsets=robot.sole_offsets,
            sole_size=robot.sole_size, method="baseline", stats=report, robot_spec=robot_spec(robot),
        )

    motion = make(Q, gp.traj.contact, gp.zmp_ref)
    best_motion = motion if best_round == rnd else make(*best[2:])
    return GenerationResult(motion, cur, report, failure is None, failure, best_motion, best_round)


def baseline_failure(report: dict, metrics: dict, opts: BaselineOptions) -> str | None:
    """Why a generated baseline Motion must not be written as a success, or None.

    ``report`` is :func:`generate`'s (its ``failure``: the ZMP filter diverged or did not get
    below ``opts.zmp_fail_m`` in the final round); ``metrics`` the evaluator's
    (:func:`ocp_dance.evaluate.evaluate`): the ZMP leaves the support polygon by more than
    ``opts.zmp_margin_tol_m`` [m], or is undefined (no positive vertical contact force) at a
    sample with a foot in contact.
    """
    if report.get("failure"):
        return report["failure"]
    m = metrics.get("zmp_margin_min_m")
    if m is not None and m < -opts.zmp_margin_tol_m:
        return (f"ZMP {-m:.3g} m outside the support polygon at t = {metrics.get('zmp_margin_min_t_s', float('nan')):.3f} s "
                f"(tolerance {opts.zmp_margin_tol_m:g} m)")
    if metrics.get("zmp_undefined_in_contact"):
        return f"ZMP undefined (no positive vertical contact force) at {metrics['zmp_undefined_in_contact']} samples in contact"
    return None


def _count(faults: list[Fault]) -> dict[str, int]:
    out: dict[str, int] = {}
    for f in faults:
        key = f.kind if f.kind not in ("joint_range", "joint_velocity") else f"{f.kind}:{f.joint}"
        out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items()))


def _feet_moved(robot, Q, gp) -> float:
    """Largest distance [m] between a sole centre and its target (IK could not reach)."""
    worst = 0.0
    data = robot.model.createData()
    for k in range(0, len(Q), 10):
        for s in SIDES:
            p = robot.sole_placement(Q[k], s, data).translation
            worst = max(worst, float(np.linalg.norm(p - gp.feet[k][s].translation)))
    return worst


def options_from_table(table: dict, source) -> BaselineOptions:
    """Parse a problem's ``[baseline]`` table into :class:`BaselineOptions` (one-line errors)."""
    from dataclasses import fields

    from ..errors import ProblemDefinitionError

    known = {f.name: f for f in fields(BaselineOptions)}
    if "mu" in table:
        raise ProblemDefinitionError(source, "baseline.mu", "the friction coefficient is the contact model's: [contact] mu")
    bad = sorted(set(table) - set(known))
    if bad:
        raise ProblemDefinitionError(source, "baseline." + ", ".join(bad), f"unknown key(s); known: {', '.join(sorted(known))}")
    values = {}
    defaults = BaselineOptions()
    for k, v in table.items():
        ref = getattr(defaults, k)
        if isinstance(ref, bool):
            ok = isinstance(v, bool)
        elif isinstance(ref, int):
            ok = isinstance(v, int) and not isinstance(v, bool) and v >= 0
        elif isinstance(ref, float):
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0
        else:
            ok = isinstance(v, str)
        if not ok:
            raise ProblemDefinitionError(source, f"baseline.{k}", f"expected a {type(ref).__name__} like {ref!r}, got {v!r}")
        values[k] = float(v) if isinstance(ref, float) else v
    return BaselineOptions(**values)
