"""The whole-body optimal-control problem as data: :class:`DanceProblem` (no solver state).

A problem fixes the robot, the task sequence (robot space, seconds), a time window, the knot
grid (a knot at every task boundary inside the window: t0, tf and the mid-point t1 of every
STEP), the references sampled at the knots (from the paper's task processors,
:func:`ocp_dance.baseline.processors.task_trajectories`), the named cost weights with their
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

from ..baseline.processors import task_trajectories
from ..errors import OcpDanceError
from ..tasks.model import FEET, Step, TaskSequence

__all__ = ["DanceProblem", "Margins", "References", "Weights", "knot_grid", "make_problem"]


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
    """

    waist_height: float = 200.0
    waist_orientation: float = 20.0
    swing_position: float = 200.0
    swing_orientation: float = 20.0
    upper_body: float = 1.0
    acceleration: float = 1e-3
    velocity: float = 1e-2
    force: float = 1e-2
    cop: float = 50.0
    posture: float = 1e-2


@dataclass(frozen=True)
class Margins:
    """Safety margins.

    Attributes:
        cop: [m] the corner forces act at the sole rectangle shrunk by this on every side, so
            each foot's CoP (and the ZMP) stays this far inside the sole.
        collision: [m] self-collision distance margin (not used by this slice's transcription).
        mid_clearance: [m] minimum swing sole-centre height at a STEP's mid time t1.
        mu: [-] Coulomb friction coefficient; the corner forces lie in the inscribed pyramid
            ``|f_x|, |f_y| <= mu / sqrt(2) f_z``.
        yaw_friction: [-] fraction of the torsional friction limit ``mu f_z r_eq`` the yaw
            moment of each loaded foot may use (the evaluator's ``yaw_friction_ratio_max`` is
            checked on the dense output, between the knots too).
    """

    cop: float = 0.025
    collision: float = 0.01
    mid_clearance: float = 0.02
    mu: float = 0.5
    yaw_friction: float = 0.9


@dataclass(frozen=True)
class References:
    """Reference trajectories sampled at the K knots.

    Attributes:
        t: (K,) [s] knot times.
        contact: (K, 2) bool [left, right] (True at a STEP's t0 and tf, False strictly inside).
        sole_pos: (2, K, 3) [m] world sole-centre positions [left, right].
        sole_rot: (2, K, 3, 3) world sole rotations.
        waist_z: (K,) [m] root height.
        waist_yaw: (K,) [rad] root yaw.
        waist_xy: (K, 2) [m] horizontal waist reference (eq. 10; warm start only).
        q_nominal: (K, nq) full configurations by leg IK on the references (nominal of the
            tangent-space variables and warm start).
        ik_converged: (K,) bool.
    """

    t: np.ndarray
    contact: np.ndarray
    sole_pos: np.ndarray
    sole_rot: np.ndarray
    waist_z: np.ndarray
    waist_yaw: np.ndarray
    waist_xy: np.ndarray
    q_nominal: np.ndarray
    ik_converged: np.ndarray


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
        q_upper_ref: (nq,) full configuration whose non-optimised joints (everything but the
            root, the 12 leg joints and the torso yaw) are held (this slice: constant).
        free_joints: names of the optimised joints (legs, then torso yaw).
        weights, margins: see :class:`Weights`, :class:`Margins`.
        rest_start, rest_end: zero velocity at the first / last knot.
        solver: ``"ipopt"``.
        solver_options: passed to ``casadi.nlpsol`` (``{"ipopt": {...}}`` etc.).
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
    weights: Weights = field(default_factory=Weights)
    margins: Margins = field(default_factory=Margins)
    rest_start: bool = True
    rest_end: bool = True
    solver: str = "ipopt"
    solver_options: dict = field(default_factory=dict)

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


def make_problem(robot, tasks: TaskSequence, window: tuple[float, float] | None = None, dt_ocp: float = 0.04,
                 weights: Weights | None = None, margins: Margins | None = None,
                 q_upper_ref: np.ndarray | None = None, solver: str = "ipopt",
                 solver_options: dict | None = None, rest_start: bool = True, rest_end: bool = True) -> DanceProblem:
    """Build a :class:`DanceProblem`: knot grid, references at the knots and the IK nominal.

    Args:
        robot: registry Robot.
        tasks: task sequence (robot space).
        window: (t_start, t_end) [s]; default the span of ``tasks.sequence``.
        dt_ocp: [s] target knot spacing (about 0.02-0.04).
        weights, margins: defaults :class:`Weights`, :class:`Margins`.
        q_upper_ref: (nq,) upper-body reference (default ``robot.standing_q()``).
        solver: ``"ipopt"`` (the only one of this slice).
        solver_options: passed to ``casadi.nlpsol``.
        rest_start, rest_end: zero velocity at the first / last knot.

    Raises:
        ProblemError: empty window, unknown solver, or a wrong ``q_upper_ref`` shape.
    """
    import pinocchio as pin

    from ..robots.leg_ik import solve_legs_trajectory

    if solver != "ipopt":
        raise ProblemError(f"solver {solver!r} not supported; available: ipopt")
    seq = tasks.sequence
    if window is None:
        window = (min(t.t0 for t in seq), max(t.tf for t in seq))
    t0, t1 = float(window[0]), float(window[1])
    if not t1 > t0:
        raise ProblemError(f"window must have t_end > t_start, got {window}")
    bounds = []
    for task in seq:
        bounds += [task.t0, task.tf]
        if isinstance(task, Step):
            bounds.append(task.mid.t1 if task.mid is not None else 0.5 * (task.t0 + task.tf))
    knots = knot_grid(t0, t1, dt_ocp, bounds)
    tt = task_trajectories(tasks, robot.execution, knots)
    K = len(knots)
    sole_pos = np.array([tt.sole_pos[s] for s in FEET])
    sole_rot = np.array([[_rpy_to_rot(tt.sole_rpy[s][k]) for k in range(K)] for s in FEET])

    def near(t):
        i = int(np.argmin(abs(knots - t)))
        return i if abs(knots[i] - t) < 1e-9 else None

    landing = {}
    mids = []
    for st in tasks.steps:
        i = near(st.tf)
        if i is not None:
            landing[i] = st
        j = near(st.mid.t1 if st.mid is not None else 0.5 * (st.t0 + st.tf))
        if j is not None:
            mids.append(j)

    q_std = robot.standing_q() if q_upper_ref is None else np.asarray(q_upper_ref, float)
    if q_std.shape != (robot.nq,):
        raise ProblemError(f"q_upper_ref must have shape ({robot.nq},), got {q_std.shape}")
    # nominal base: the standing root offset (relative to the feet midpoint) rotated by the
    # waist yaw, at the reference height
    stand = robot.standing_q()
    off = stand[:2]  # standing root xy relative to the standing soles' midpoint (the origin)
    bases, feet = [], []
    for k in range(K):
        y = tt.waist_yaw[k]
        c, s = math.cos(y), math.sin(y)
        xy = tt.waist_xy[k] + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]])
        bases.append(pin.SE3(_rpy_to_rot([0.0, 0.0, y]), np.array([xy[0], xy[1], tt.waist_z[k]])))
        feet.append({side: pin.SE3(sole_rot[i, k], sole_pos[i, k]) for i, side in enumerate(FEET)})
    q0 = q_std.copy()
    q0[robot.leg_q.reshape(-1)] = stand[robot.leg_q.reshape(-1)]
    Q, infos = solve_legs_trajectory(robot, q0, bases, feet)
    refs = References(knots, tt.contact.copy(), sole_pos, sole_rot, tt.waist_z.copy(), tt.waist_yaw.copy(),
                      tt.waist_xy.copy(), Q, np.array([bool(i["converged"]) for i in infos]))
    free = tuple(robot.leg_joints["left"]) + tuple(robot.leg_joints["right"]) + (robot.torso_yaw_joint,)
    return DanceProblem(robot, tasks, (t0, t1), float(dt_ocp), knots, landing, tuple(mids), refs, q_std, free,
                        weights or Weights(), margins or Margins(), rest_start, rest_end, solver,
                        dict(solver_options or {}))
