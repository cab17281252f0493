"""The whole-body optimal-control problem as data: :class:`DanceProblem` (no solver state).

A problem fixes the robot, the task sequence (robot space, seconds), a time window, the knot
grid (a knot at every task boundary inside the window: t0, tf and the mid-point t1 of every
STEP), the references sampled at the knots (from the paper's task processors,
:func:`ocp_dance.tasks.processors.task_trajectories`), the named cost weights with their
units, the margins and the solver name/options. :func:`make_problem` builds one;
:func:`ocp_dance.ocp.transcription.transcribe` turns it into an NLP and
:func:`ocp_dance.ocp.solve.solve` solves it.

Conventions: SI units (s, m, rad, N); world z up, floor z = 0; configurations are Pinocchio's
``[x y z qx qy qz qw, joints]`` of the *full* robot model (nq,).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..tasks.processors import task_trajectories
from ..errors import OcpDanceError
from ..tasks.model import FEET, Stand, Step, TaskSequence

__all__ = ["DanceProblem", "EMPHASIS", "InitialState", "emphasis_counts", "Margins", "References", "Weights", "knot_grid", "make_problem",
           "upper_body_spline"]

SOLVERS = ("ipopt",)
LANDING_MODES = ("free", "fixed")


class ProblemError(OcpDanceError):
    """A DanceProblem cannot be built from its inputs (the message says what was expected)."""


@dataclass(frozen=True)
class Weights:
    """Cost weights. Each cost term is ``weight * sum_k dt_k * |r_k|^2`` (dt_k [s] the knot's
    share of the horizon), so a weight has the unit ``1 / ([r]^2 s)`` written below.

    Attributes:
        waist_height: [1/(m^2 s)] root height vs the reference waist height (eq. 5).
        waist_orientation: [1/(rad^2 s)] root orientation vs upright with the reference yaw.
        swing_position: [1/(m^2 s)] swing sole centre vs the reference path (eqs. 6-9).
        swing_orientation: [1/(rad^2 s)] swing sole orientation vs the reference.
        upper_body: [1/(rad^2 s)] torso yaw joint vs the upper-body reference.
        acceleration: [1/((m/s^2)^2 s)] (resp. rad/s^2) regularisation of a.
        velocity: [1/((m/s)^2 s)] (resp. rad/s) regularisation of v.
        force: [1/s] regularisation of the corner forces, in units of the body weight m g.
        cop: [1/(m^2 s)] per-foot moment about the sole centre divided by m g (CoP near the
            sole centres).
        posture: [1/(rad^2 s)] (resp. m^2) deviation dq from the nominal (IK reference).
        landing: [1/m^2] per STEP: solved landing position (x, y) vs the dancer's (scaled).
        landing_yaw: [1/rad^2] per STEP: solved landing yaw vs the dancer's.
    """

    waist_height: float = 2000.0
    waist_orientation: float = 20.0
    swing_position: float = 200.0
    swing_orientation: float = 20.0
    upper_body: float = 1.0
    acceleration: float = 1e-3
    velocity: float = 1e-2
    force: float = 1e-2
    cop: float = 500.0
    posture: float = 1e-2
    landing: float = 2e3
    landing_yaw: float = 2e2


@dataclass(frozen=True)
class Margins:
    """Safety margins.

    Attributes:
        cop: [m] the corner forces act at the sole rectangle shrunk by this on every side, so
            each foot's CoP (and the ZMP) stays this far inside the sole.
        joint: [rad] the optimised joints stay this far inside their URDF position limits at
            the knots (the dense interpolant may bulge slightly between them).
        collision: [m] distance margin between the two legs' proxy spheres
            (:mod:`ocp_dance.robots.proxies`). The spheres cover the meshes' convex hulls
            (about 1 cm fatter than them towards the other leg, more elsewhere), so 0 already
            keeps the meshes apart; Talos' standing posture leaves only 1.8 mm between them.
        collision_screen: [m] a (knot, sphere pair) gets a constraint when the pair is closer
            than this in the IK nominal; after the solve every pair at every knot is re-checked
            and missed ones are added and the problem re-solved.
        mid_clearance: [m] minimum swing sole-centre height at a STEP's mid time t1.
        swing_height: [-] at every swing knot the sole centre stays at least this fraction of
            the reference path's height (the task model's swing path, eqs. 6-9, through the
            dancer's mid-point): a swing foot skimming the floor (the default dance's OCP lifted
            it 2 cm where the reference and the baseline lift it 6 cm) brushes it at a few
            millimetres of tracking error.
        friction: [-] fraction of the contact model's ``mu`` the corner forces may use: they lie
            in the pyramid inscribed in the cone of ``friction mu``
            (:func:`~ocp_dance.ocp.terms.plan_mu`), so a floor up to ``1 - friction``
            less grippy than the one planned for (the robustness suite's friction condition:
            0.8 mu) still holds every planned force. 1 plans on the contact model's own cone.
        yaw_friction: [-] fraction of the torsional friction limit ``mu f_z r_yaw`` (the robot's
            contact model, ``robot.contact``: the corner forces lie in its cone's inscribed
            pyramid ``|f_x|, |f_y| <= mu / sqrt(2) f_z``) the yaw
            moment of each loaded foot may use (the evaluator's ``yaw_friction_ratio_max`` is
            checked on the dense output, between the knots too).
        velocity: [-] fraction of each joint's URDF velocity limit kept free at the knots: the
            interpolant's velocity peaks between them (by 1.2 % over a knot-level bound on the
            hip of a fast mct_dance swing).
        approach_xy: [m] at the last swing knot before a landing, the sole is within this of its
            landing position (horizontally), and within ``approach_yaw`` [rad] of its landing
            yaw: it comes down vertically, as in the paper's horizontal impact reduction (eq. 9).
            A foot that landed still sliding skidded 3-5 mm and turned 3 deg on touch-down in
            MuJoCo. ``inf`` removes the rows.
        approach_yaw: [rad] see ``approach_xy``.
        knee_bend: [-] each knee keeps at least this fraction of its flexion in the robot's
            standing posture (at ``h_w``), or ``theta_s`` if more: straight knees take away the
            servos' and the stabilizer's authority over the waist height and make the leg's
            height a singular function of the knee (the Charleston's plan rose 10 cm onto
            knees 0.5 deg from theta_s within 0.5 s, and its execution fell).
        load_ramp_s: [s] a foot's normal force rises from zero after a landing and falls to
            zero before a lift-off over this time (or the double support, if shorter), at most
            ``load_ramp_max`` [m g] times the elapsed fraction: the weight moves across a double
            support instead of within the knot interval before a lift-off (the default dance's
            plan held the ZMP under the leaving foot to its last double-support knot; executed,
            that foot was still loaded when it lifted and the new support, at 0-0.3 m g, skidded
            10 mm). 0 removes the rows.
        load_ramp_max: [m g] see ``load_ramp_s`` (1.5: the two ramps of a double support leave
            1.5 m g for the whole weight).
        load_min: [m g] in a double support each foot carries at least this (ramped like
            ``load_ramp_max`` near its landing and lift-off): a foot left nearly unloaded on the
            floor skids under the few newtons the other leg's servo pushes on it (G1's plan had
            held 1-4 % of the weight on its left foot for half a second of a squat; executed, that
            foot slid 13.7 mm at 0.12 m g). 0 removes the lower bounds.
        squat_depth: [m] the root drops from each SQUAT's t0 to its t1 by the reference waist's
            drop (the task model's: the dancer's scaled depth d1) within this: as a cost alone
            the squat came out 23 mm short on the Charleston (47 of 66 mm). ``inf`` removes the
            rows.
        torque: [-] fraction of each optimised joint's URDF effort limit kept free at the
            knots (for the servos' corrections: without torque limits the support hip of
            Talos needed up to 1.7 times its 160 N m, and the executed dance saturated it).
    """

    cop: float = 0.025
    joint: float = 0.01
    collision: float = 0.0
    collision_screen: float = 0.03
    mid_clearance: float = 0.02
    swing_height: float = 0.5
    friction: float = 0.8
    yaw_friction: float = 0.6
    velocity: float = 0.03
    knee_bend: float = 0.4
    approach_xy: float = 0.005
    approach_yaw: float = 0.0175
    load_ramp_s: float = 0.2
    load_ramp_max: float = 1.5
    load_min: float = 0.2
    squat_depth: float = 0.005
    torque: float = 0.15


#: what an emphasis span (``DanceProblem.emphasis``) changes at its knots: cost weights
#: multiplied (``cop``: the CoP nearer the sole centres, ``waist_height``: the waist held at its
#: reference), and margins raised (``knee_bend``, ``swing_height``: added to the fractions).
EMPHASIS = {"cop": 4.0, "waist_height": 4.0, "knee_bend": 0.15, "swing_height": 0.15}


def emphasis_counts(problem: "DanceProblem") -> np.ndarray:
    """(K,) how many emphasis spans contain each knot."""
    t = problem.knots
    return np.array([sum(1 for a, b in problem.emphasis if a - 1e-9 <= tk <= b + 1e-9) for tk in t], int)


@dataclass(frozen=True)
class References:
    """Reference trajectories sampled at the K knots.

    Attributes:
        t: (K,) [s] knot times.
        contact: (K, 2) bool [left, right] (True at a STEP's t0 and tf, False strictly inside).
        sole_pos: (2, K, 3) [m] world sole-centre positions [left, right] (the dancer's,
            scaled: stance poses and the swing path of eqs. 6-9).
        sole_rot: (2, K, 3, 3) world sole rotations.
        stance: (K, 2, 3) [m, m, rad] planar pose (x, y, yaw) of each foot's current (or, while
            it swings, next) stance in the dancer's plan; yaw unwrapped per foot.
        waist_z: (K,) [m] root height.
        waist_yaw: (K,) [rad] root yaw.
        waist_xy: (K, 2) [m] horizontal waist reference (eq. 10; warm start only).
        q_nominal: (K, nq) full configurations: leg IK on the references, upper body from the
            retargeted trajectory (nominal of the tangent-space variables and warm start).
        driven_v, driven_a: (K, n_driven) [rad/s, rad/s^2] rates of the driven upper-body joints.
        ik_converged: (K,) bool.
    """

    t: np.ndarray
    contact: np.ndarray
    sole_pos: np.ndarray
    sole_rot: np.ndarray
    stance: np.ndarray
    waist_z: np.ndarray
    waist_yaw: np.ndarray
    waist_xy: np.ndarray
    q_nominal: np.ndarray
    driven_v: np.ndarray
    driven_a: np.ndarray
    ik_converged: np.ndarray


@dataclass(frozen=True)
class InitialState:
    """A fixed initial state (the junction with a previous window).

    Attributes:
        q: (nq,) full configuration; v, a: (nv,) full tangent velocity / acceleration.
        stance: (2, 3) [m, m, rad] planar stance poses [left, right].
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    stance: np.ndarray


@dataclass(frozen=True)
class DanceProblem:
    """A whole-body OCP over one time window (data only).

    Attributes:
        robot: registry :class:`~ocp_dance.robots.registry.Robot`.
        tasks: task sequence in robot space.
        window: (t_start, t_end) [s].
        dt_ocp: [s] target knot spacing (each segment between boundaries is split evenly).
        knots: (K,) [s] knot times (every task boundary inside the window is a knot).
        landing_knots: {knot index: STEP} the knots at a STEP's tf.
        mid_knots: knot indices at a STEP's mid time t1.
        refs: :class:`References` at the knots.
        q_upper_ref: (nq,) full configuration holding the joints that neither are optimised
            nor move in the upper-body trajectory (grippers, a still head...).
        free_joints: names of the optimised joints (legs, then torso yaw).
        driven_joints: upper-body joints following the retargeted trajectory (parameters of
            the problem, their motion enters the momentum).
        upper: (t (M,) [s], q (M, n_ub) [rad]) the retargeted upper body in
            ``robot.upper_body_joints`` order, interpolated by a cubic spline (None: standing).
        landing: ``"free"`` (landing poses are variables with the ``landing`` costs) or
            ``"fixed"`` (the dancer's landing poses are constraints).
        initial: fixed first-knot state (window junction) or None (rest at the reference).
        final: fixed last-knot state (the far end of a seam between two windows solved
            apart, :func:`~ocp_dance.ocp.windows.solve_dance`) or None (then ``rest_end``).
        weights, margins: see :class:`Weights`, :class:`Margins`.
        rest_start, rest_end: zero velocity and acceleration at the first / last knot.
        solver: ``"ipopt"``.
        solver_options: passed to ``casadi.nlpsol`` (``{"ipopt": {...}}`` etc.).
        emphasis: [s] time spans ``(t0, t1)`` where the plan is tightened
            (:data:`EMPHASIS`: there the CoP and waist-height costs are heavier and the knees
            and the swing soles keep more room); the execution check puts them where a solved
            motion failed in MuJoCo (:mod:`ocp_dance.refine`). Overlapping spans compound.
    """

    robot: Any
    tasks: TaskSequence
    window: tuple[float, float]
    dt_ocp: float
    knots: np.ndarray
    landing_knots: dict[int, Step]
    mid_knots: tuple[int, ...]
    refs: References
    q_upper_ref: np.ndarray
    free_joints: tuple[str, ...]
    driven_joints: tuple[str, ...] = ()
    upper: tuple[np.ndarray, np.ndarray] | None = None
    landing: str = "free"
    initial: InitialState | None = None
    final: InitialState | None = None
    weights: Weights = field(default_factory=Weights)
    margins: Margins = field(default_factory=Margins)
    rest_start: bool = True
    rest_end: bool = True
    solver: str = "ipopt"
    solver_options: dict = field(default_factory=dict)
    emphasis: tuple[tuple[float, float], ...] = ()

    @property
    def n_knots(self) -> int:
        """K, the number of knots."""
        return len(self.knots)


def knot_grid(t_start: float, t_end: float, dt: float, boundaries) -> np.ndarray:
    """(K,) [s] knots from t_start to t_end including every boundary inside, each segment
    between consecutive boundaries split into ``ceil(length / dt)`` equal intervals."""
    b = sorted({float(t_start), float(t_end), *[float(x) for x in boundaries if t_start < x < t_end]})
    out = [b[0]]
    for a, c in zip(b, b[1:]):
        if c - a < 1e-9:
            continue
        n = max(1, math.ceil((c - a) / dt - 1e-9))
        out += list(np.linspace(a, c, n + 1)[1:])
    return np.array(out)


def _rpy_to_rot(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def upper_body_spline(upper: tuple[np.ndarray, np.ndarray]):
    """C2 cubic spline (not-a-knot) of the retargeted upper body ``(t (M,), q (M, n_ub))``;
    evaluate with ``spline(t, nu)`` for the nu-th derivative. Outside [t_0, t_M-1] it is held
    (the caller's windows stay inside)."""
    from scipy.interpolate import CubicSpline

    t, q = (np.asarray(x, float) for x in upper)
    return CubicSpline(t, q, axis=0)


def make_problem(robot, tasks: TaskSequence, window: tuple[float, float] | None = None, dt_ocp: float = 0.04,
                 weights: Weights | None = None, margins: Margins | None = None,
                 upper: tuple[np.ndarray, np.ndarray] | None = None, solver: str = "ipopt",
                 solver_options: dict | None = None, rest_start: bool = True, rest_end: bool = True,
                 landing: str = "free", initial: InitialState | None = None,
                 final: InitialState | None = None, driven: tuple[str, ...] | None = None,
                 emphasis: tuple[tuple[float, float], ...] = ()) -> DanceProblem:
    """Build a :class:`DanceProblem`: knot grid, references at the knots and the IK nominal.

    Args:
        robot: registry Robot.
        tasks: task sequence (robot space).
        window: (t_start, t_end) [s]; default the span of ``tasks.sequence``.
        dt_ocp: [s] target knot spacing (about 0.02-0.04).
        weights, margins: defaults :class:`Weights`, :class:`Margins`.
        upper: retargeted upper body ``(t (M,) [s], q (M, n_ub) [rad])`` in
            ``robot.upper_body_joints`` order (``Prepared.upper_t``, ``Prepared.upper_q``);
            None holds the standing upper body.
        solver: one of :data:`SOLVERS`.
        solver_options: passed to ``casadi.nlpsol``.
        rest_start, rest_end: zero velocity and acceleration at the first / last knot.
        landing: one of :data:`LANDING_MODES`.
        initial: fixed first-knot state (then ``rest_start`` is ignored).
        final: fixed last-knot state (then ``rest_end`` is ignored).
        driven: the driven upper-body joints (default: those that move in ``upper`` inside
            the window; windows of one dance pass the dance's set so that they share it).

    Raises:
        ProblemError: empty window, unknown solver or landing mode, a wrong ``upper`` shape.
    """
    if solver not in SOLVERS:
        raise ProblemError(f"solver {solver!r} not supported; available: {', '.join(SOLVERS)}")
    if landing not in LANDING_MODES:
        raise ProblemError(f"landing {landing!r} not supported; available: {', '.join(LANDING_MODES)}")
    seq = tasks.sequence
    if window is None:
        window = (min(t.t0 for t in seq), max(t.tf for t in seq))
    t0, t1 = float(window[0]), float(window[1])
    if not t1 > t0:
        raise ProblemError(f"window must have t_end > t_start, got {window}")
    knots = knot_grid(t0, t1, dt_ocp, task_boundaries(tasks))
    tt = task_trajectories(tasks, robot.execution, knots)
    K = len(knots)
    sole_pos = np.array([tt.sole_pos[s] for s in FEET])
    sole_rot = np.array([[_rpy_to_rot(tt.sole_rpy[s][k]) for k in range(K)] for s in FEET])

    def near(t):
        i = int(np.argmin(abs(knots - t)))
        return i if abs(knots[i] - t) < 1e-9 else None

    landing_knots = {}
    mids = []
    for st in tasks.steps:
        i = near(st.tf)
        if i is not None:
            landing_knots[i] = st
        j = near(st.mid.t1 if st.mid is not None else 0.5 * (st.t0 + st.tf))
        if j is not None:
            mids.append(j)
    stance = _stance_plan(tasks, knots, sole_pos, tt)

    stand = robot.standing_q()
    q_std = stand.copy()
    ubq = np.asarray(robot.upper_body_q, int)
    driven_out: list[str] = []
    dv = np.zeros((K, 0))
    da = np.zeros((K, 0))
    if upper is not None:
        ut, uq = (np.asarray(x, float) for x in upper)
        if uq.ndim != 2 or uq.shape != (len(ut), len(ubq)):
            raise ProblemError(f"upper body must be (t (M,), q (M, {len(ubq)})), got q {uq.shape}")
        spl = upper_body_spline((ut, uq))
        tw = np.linspace(t0, t1, max(2, int(round((t1 - t0) / 0.005)) + 1))
        span = np.ptp(spl(tw), axis=0)
        q_std[ubq] = spl(t0)
        if driven is None:
            cols = [j for j, name in enumerate(robot.upper_body_joints)
                    if name != robot.torso_yaw_joint and span[j] > 1e-6]
        else:
            cols = [list(robot.upper_body_joints).index(j) for j in driven]
        driven_out = [robot.upper_body_joints[j] for j in cols]
        qk, dv, da = spl(knots), spl(knots, 1)[:, cols], spl(knots, 2)[:, cols]
    Q, infos = _leg_nominal(robot, tt, sole_pos, sole_rot, q_std.copy())
    if upper is not None:
        Q[:, ubq] = qk
        Q[:, robot.torso_yaw_q] = qk[:, list(robot.upper_body_joints).index(robot.torso_yaw_joint)]
    refs = References(knots, tt.contact.copy(), sole_pos, sole_rot, stance, tt.waist_z.copy(), tt.waist_yaw.copy(),
                      tt.waist_xy.copy(), Q, dv, da, np.array([bool(i["converged"]) for i in infos]))
    free = tuple(robot.leg_joints["left"]) + tuple(robot.leg_joints["right"]) + (robot.torso_yaw_joint,)
    return DanceProblem(robot, tasks, (t0, t1), float(dt_ocp), knots, landing_knots, tuple(mids), refs, q_std, free,
                        tuple(driven_out), None if upper is None else (np.asarray(upper[0], float), np.asarray(upper[1], float)),
                        landing, initial, final, weights or Weights(), margins or Margins(), rest_start,
                        rest_end and final is None, solver,
                        dict(solver_options or {}), tuple((float(a), float(b)) for a, b in emphasis))


def _leg_nominal(robot, tt, sole_pos: np.ndarray, sole_rot: np.ndarray, q0: np.ndarray):
    """Leg IK of the task processors' trajectories ``tt`` (at its N times): the base at the
    standing root offset (relative to the feet midpoint) rotated by the waist yaw, at the
    reference height; the soles at ``sole_pos`` (2, N, 3), ``sole_rot`` (2, N, 3, 3).
    Returns ``(Q (N, nq), infos)`` of :func:`~ocp_dance.robots.leg_ik.solve_legs_trajectory`."""
    import pinocchio as pin

    from ..robots.leg_ik import solve_legs_trajectory

    off = robot.standing_q()[:2]  # standing root xy relative to the standing soles' midpoint (the origin)
    bases, feet = [], []
    for k in range(sole_pos.shape[1]):
        y = tt.waist_yaw[k]
        c, s = math.cos(y), math.sin(y)
        xy = tt.waist_xy[k] + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]])
        bases.append(pin.SE3(_rpy_to_rot([0.0, 0.0, y]), np.array([xy[0], xy[1], tt.waist_z[k]])))
        feet.append({side: pin.SE3(sole_rot[i, k], sole_pos[i, k]) for i, side in enumerate(FEET)})
    return solve_legs_trajectory(robot, q0, bases, feet)


def nominal_body(robot, tasks: TaskSequence, t: np.ndarray, upper_q: np.ndarray | None = None) -> np.ndarray:
    """(N, nq) configurations of the task sequence's nominal motion at the times ``t`` (N,):
    base and legs from the task processors' waist and sole trajectories by leg IK (the
    OCP's nominal), the upper body at ``upper_q`` (N, n_ub) in ``robot.upper_body_joints``
    order (None: standing). Used to check the arms against the moving legs."""
    t = np.asarray(t, float)
    tt = task_trajectories(tasks, robot.execution, t)
    sole_pos = np.array([tt.sole_pos[s] for s in FEET])
    sole_rot = np.array([[_rpy_to_rot(tt.sole_rpy[s][k]) for k in range(len(t))] for s in FEET])
    q0 = np.tile(robot.standing_q(), (len(t), 1))
    if upper_q is not None:
        q0[:, np.asarray(robot.upper_body_q, int)] = upper_q
    Q, _ = _leg_nominal(robot, tt, sole_pos, sole_rot, q0)
    return Q


def task_boundaries(tasks: TaskSequence) -> list[float]:
    """[s] every task's t0 and tf, every STEP's mid time t1 (the half time without a
    mid-point) and every STAND's half time (where windows may join, see
    :func:`ocp_dance.ocp.windows.plan_windows`): the times that must be knots."""
    out = []
    for task in tasks.sequence:
        out += [task.t0, task.tf]
        if isinstance(task, Step):
            out.append(task.mid.t1 if task.mid is not None else 0.5 * (task.t0 + task.tf))
        elif isinstance(task, Stand):
            out.append(0.5 * (task.t0 + task.tf))
    return out


def _stance_plan(tasks: TaskSequence, knots: np.ndarray, sole_pos: np.ndarray, tt) -> np.ndarray:
    """(K, 2, 3) planar stance pose of each foot at each knot: the current stance while in
    contact, the STEP's landing pose while swinging (yaw unwrapped per foot)."""
    K = len(knots)
    out = np.zeros((K, 2, 3))
    for i, side in enumerate(FEET):
        yaw = np.unwrap(np.array([tt.sole_rpy[side][k][2] for k in range(K)]))
        out[:, i, 0:2] = sole_pos[i, :, 0:2]
        out[:, i, 2] = yaw
        for st in tasks.steps:
            if st.foot != side:
                continue
            inside = (knots > st.t0) & (knots < st.tf)
            if not inside.any():
                continue
            land = np.where(knots >= st.tf)[0]
            if len(land):
                out[inside, i] = out[land[0], i]
            else:  # the window ends inside the swing: target the dancer's landing
                k0 = int(np.argmax(inside))
                prev = out[max(k0 - 1, 0), i, 2]
                out[inside, i, 0:2] = np.asarray(st.r_f, float)[:2]
                out[inside, i, 2] = prev + math.remainder(float(st.yaw_f) - prev, 2 * math.pi)
    return out
