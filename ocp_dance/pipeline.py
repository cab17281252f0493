"""From a problem file to the inputs of the generators, shared by every method.

``prepare(problem)`` loads the capture, recognizes the tasks, loads the robot, scales and
shifts the task sequence into the robot's space and time base, and retargets the upper body
(blended from and back to the standing posture over the lead-in and lead-out). Both methods
start from the same :class:`Prepared`, so the comparison is fair.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ProblemDefinitionError
from .mocap.capture import Capture
from .problem import Problem
from .tasks.model import TaskSequence


#: [Hz] zero-phase low-pass of the retargeted upper-body joint angles (``[execution]
#: upper_body_cutoff_hz``). Angles computed from markers spike where a rotation is nearly
#: unobservable (a straight elbow hides the upper-arm twist): up to 175 rad/s^2 over one
#: capture sample on the synthetic dancer, which no arm actuator produces and which no
#: balance controller sampled at 25-50 Hz can see. 6 Hz (4th-order Butterworth, filtfilt)
#: keeps the dance (deviation <= 0.03 rad there) and brings the peak to 46 rad/s^2.
UPPER_BODY_CUTOFF_HZ = 6.0
#: [m] clearance kept between the retargeted arms and the nominal legs (see prepare).
ARM_LEG_MARGIN = 0.04
#: fraction of each upper-body effort limit left for the base's accelerations (the retargeted
#: upper body's own inverse-dynamics torques stay below 70 % of the limits).
UPPER_BODY_TORQUE_MARGIN = 0.3


def lowpass_joint_angles(q: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """(N, n) joint angles low-passed at ``cutoff_hz`` (4th-order Butterworth, zero phase)."""
    from scipy.signal import butter, filtfilt

    fc = min(cutoff_hz, 0.4 * rate_hz)
    b, a = butter(4, fc / (0.5 * rate_hz))
    if len(q) <= 3 * max(len(a), len(b)):
        return q
    return filtfilt(b, a, q, axis=0)


@dataclass
class Prepared:
    """Everything a generator needs, plus what it came from."""

    problem: Problem
    capture: Capture
    recognition: Any  # tasks.recognize.Recognition
    robot: Any
    scale: float
    dancer_leg_m: float
    lead_s: float
    tasks: TaskSequence  # robot space, motion time base
    upper_t: np.ndarray  # (M,) [s] motion time base
    upper_q: np.ndarray  # (M, n_upper) [rad] in robot.upper_body_joints order
    upper_report: dict = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: the lateral placement's mapping (``[execution] stance_width``): ``mode`` ("robot" or
    #: "scaled") and, for "robot", the widths and the per-STEP shifts
    #: (:func:`ocp_dance.scale.adapt_stance_width`); also in ``tasks.extra["robot_space"]``
    stance_width: dict = field(default_factory=dict)

    def robot_xy(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) capture-frame horizontal positions in the robot's space: scaled by ``scale``
        about the midpoint of the dancer's initial feet, where :func:`ocp_dance.scale.robot_sequence`
        puts the robot's (the capture's own heading is kept)."""
        ini = self.recognition.tasks.initial
        mid = 0.5 * (np.asarray(ini["left_sole"], float)[:2] + np.asarray(ini["right_sole"], float)[:2])
        return mid + self.scale * (np.asarray(xy, float)[..., :2] - mid)


def load_problem_capture(problem: Problem) -> tuple[Capture, TaskSequence | None]:
    """The problem's capture (synthetic or file), windowed to start_s/end_s."""
    from .mocap import load_capture
    from .synth import synthesize

    truth = None
    if problem.capture == "synthetic":
        cap, truth = synthesize(seed=problem.seed)
    else:
        cap = load_capture(problem.capture, rate_hz=problem.rate_hz, units=problem.units, skeleton=problem.skeleton)
    if problem.start_s is not None or problem.end_s is not None:
        cap = cap.window(problem.start_s, problem.end_s)
    return cap, truth


def prepare(problem: Problem, progress=None) -> Prepared:
    """Capture -> recognition -> robot-space task sequence and retargeted upper body."""
    from .mocap.markers import resolve_markers
    from .retarget.limits import limit_velocity
    from .retarget.upper_body import retarget_upper_body
    from .robots import load_robot
    from .robots.registry import ExecutionParams, RobotConfigError
    from .ocp.options import ocp_options
    from .scale import STANCE_WIDTH_MODES, dancer_leg_length, robot_sequence, stance_summary, turns_summary
    from .tasks.recognize import recognize

    say = progress or (lambda s: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    robot = load_robot(problem.robot)
    for note in robot.model_notes:
        say(f"note: {note}")
    ex = dict(problem.tables.get("execution", {}))
    scale_override = ex.pop("scale", None)
    lead_s = ex.pop("lead_s", 1.5)
    cutoff = ex.pop("upper_body_cutoff_hz", UPPER_BODY_CUTOFF_HZ)
    stance_width = ex.pop("stance_width", "robot")
    for key, v in (("scale", scale_override), ("lead_s", lead_s), ("upper_body_cutoff_hz", cutoff)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0):
            raise ProblemDefinitionError(problem.path, f"execution.{key}", f"expected a positive number, got {v!r}")
    if not isinstance(stance_width, str) or stance_width not in STANCE_WIDTH_MODES:
        modes = ", ".join(repr(m) for m in STANCE_WIDTH_MODES)
        raise ProblemDefinitionError(problem.path, "execution.stance_width", f"expected one of {modes}, got {stance_width!r}")
    # a crossing step keeps the legs as far apart as the OCP does (its margins.collision)
    margin = ocp_options(problem.tables.get("ocp"), problem.path).margins.collision
    if ex:
        try:
            params = ExecutionParams.from_table(ex, problem.path, "execution", base=robot.execution)
        except RobotConfigError as e:
            raise ProblemDefinitionError(problem.path, e.field, e.expected) from None
        import dataclasses

        robot = dataclasses.replace(robot, execution=params, _standing={}, _data=None)
    if problem.tables.get("contact"):
        import dataclasses

        from .contact import ContactModel

        contact = ContactModel.from_table(problem.tables["contact"], problem.path, "contact", base=robot.contact)
        robot = dataclasses.replace(robot, contact=contact, _standing={}, _data=None)
    if problem.tables.get("sim"):
        import dataclasses

        from .simparams import SimParams

        robot = dataclasses.replace(robot, sim=SimParams.from_table(problem.tables["sim"], problem.path, "sim",
                                                                    base=robot.sim))
    if problem.tables.get("contact") or problem.tables.get("sim"):
        robot.contact.check_timestep(robot.sim.timestep_s, problem.path)
    timings["robot_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cap, _ = load_problem_capture(problem)
    timings["capture_s"] = time.perf_counter() - t0
    say(f"capture: {cap.source} ({cap.duration:.1f} s at {cap.rate_hz:g} Hz)")
    t0 = time.perf_counter()
    rec = recognize(cap, problem.thresholds, problem.markers)
    timings["recognition_s"] = time.perf_counter() - t0
    c = rec.tasks.counts()
    say(f"recognition: {c['STEP']} STEPs ({c['STEP_mid']} with mid-point), {c['SQUAT']} SQUATs")
    mm = resolve_markers(cap, problem.markers)
    leg = dancer_leg_length(cap, mm, rec.floor_z)
    scale = float(scale_override) if scale_override is not None else robot.leg_length / leg
    t0 = time.perf_counter()
    seq = robot_sequence(rec.tasks, robot, scale, float(lead_s), stance_width=stance_width, collision_margin=margin)
    stance = seq.extra["robot_space"]["stance_width"]
    timings["stance_width_s"] = time.perf_counter() - t0
    say(f"robot {robot.name}: scale {scale:.3f} (robot leg {robot.leg_length:.3f} m / dancer leg {leg:.3f} m); "
        + stance_summary(stance))
    say(turns_summary(seq.extra["robot_space"]["turns"]))

    t0 = time.perf_counter()
    ub = retarget_upper_body(cap, robot, problem.markers)
    ub_q = lowpass_joint_angles(ub.q, cap.rate_hz, float(cutoff))
    ut, uq = _blend_lead(robot, ub.t + float(lead_s), ub_q, float(lead_s), max(x.tf for x in seq.tasks), robot.execution.dt)
    # inside the joints' torque limits (a servo asked for more sags, and a sagging arm upsets
    # the balance: Talos's shoulders cannot hold a dancer's raised arms)
    from .retarget.torque import limit_upper_body_torque

    uq, torque_rep = limit_upper_body_torque(robot, ut, uq, margin=UPPER_BODY_TORQUE_MARGIN)
    # the blends must also respect the speed limits
    vmax = robot.v_max[np.asarray(robot.upper_body_v) - 6] * 0.9
    lo = robot.q_lower[np.asarray(robot.upper_body_q) - 7]
    hi = robot.q_upper[np.asarray(robot.upper_body_q) - 7]
    for j in range(uq.shape[1]):
        uq[:, j] = limit_velocity(uq[:, j], robot.execution.dt, float(vmax[j]), float(lo[j]), float(hi[j]))
    # the limiter clips velocities (acceleration kinks): smooth again, then clip into the range
    uq = np.clip(lowpass_joint_angles(uq, 1.0 / robot.execution.dt, float(cutoff)), lo, hi)
    # arms kept clear of the body (the paper's upper-body adaptation has no collision step;
    # without it the baseline's leg rules cannot remove arm-body collisions), checked
    # against the legs' nominal motion of the task sequence, with 4 cm of room to the legs
    # for the generated motions' departures from that nominal (against the standing legs, a
    # hand on mct_dance passed 35 mm into the thigh of the swaying dancer; with 1 cm of
    # room against the nominal, the OCP's legs still met it by 9 mm)
    from .ocp.problem import nominal_body
    from .retarget.avoid import avoid_arm_collisions

    uq, avoid = avoid_arm_collisions(robot, ut, uq, leg_margin=ARM_LEG_MARGIN,
                                     body_q=nominal_body(robot, seq, ut, uq))
    report = dict(ub.report)
    report["arm_collision_avoidance"] = {side: vars(r) for side, r in avoid.sides.items()}
    report["torque_limit"] = vars(torque_rep)
    say(f"upper body: torque ratio {torque_rep.ratio_before:.2f} -> {torque_rep.ratio_after:.2f} of the effort limits; "
        + "; ".join(f"{side} arm collisions at {len(r.frames_before)} -> {len(r.frames_after)} checked frames, "
                                     f"abduction up to {r.max_abduction:.2f} rad" for side, r in avoid.sides.items()))
    timings["retarget_s"] = time.perf_counter() - t0
    return Prepared(problem, cap, rec, robot, scale, leg, float(lead_s), seq, ut, uq, report, timings,
                    stance_width=stance)


def _blend_lead(robot, t: np.ndarray, q: np.ndarray, lead: float, end: float, dt: float):
    """Resample onto the motion grid [0, end] (C2 cubic spline of the capture-rate samples)
    and blend from/to the standing upper body: standing still until the dance starts, then
    a quintic smootherstep (C2: no acceleration jump) from the standing pose into the
    dancer's over the first ``blend`` seconds of the dance, and out of it over its last."""
    from scipy.interpolate import CubicSpline

    stand = robot.standing_q()[np.asarray(robot.upper_body_q)]
    tm = np.arange(0.0, end + 0.5 * dt, dt)
    tc = np.clip(tm, t[0], t[-1])
    out = CubicSpline(t, q, axis=0)(tc)
    blend = max(0.3, min(0.5, lead - 1.0))
    duration = t[-1] - t[0]
    blend = min(blend, duration / 2)

    def smoother(x):
        x = np.clip(x, 0.0, 1.0)
        return x**3 * (10 - 15 * x + 6 * x**2)

    w = smoother((tm - t[0]) / blend) * smoother((t[-1] - tm) / blend)
    return tm, stand + (out - stand) * w[:, None]
