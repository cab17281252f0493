"""The paper's task processors (Nakaoka et al. 2007, §5.3, eqs. 5-10), pure numpy.

:func:`task_trajectories` turns a :class:`~ocp_dance.tasks.model.TaskSequence` and the robot's
:class:`~ocp_dance.robots.registry.ExecutionParams` into sampled reference trajectories: per
foot the world sole pose, the contact state, the waist height (eq. 5), the waist yaw, the
initial horizontal waist trajectory (eq. 10) and the support-state sequence. The swing foot of
one STEP is built by :func:`swing_profile` (eqs. 6-9 and the orientation interpolation) on the
support-foot frame Sigma_s.

Conventions (units: s, m, rad):

* A foot pose ``[x, y, yaw]`` is the foot's reference point on the floor and its heading in
  the world (``TaskSequence.initial``). The reference point is taken as the robot's sole
  centre: the task model is retargeted point for point (no offset is added here).
* ``rpy`` is ``[roll, pitch, yaw]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``. Because Sigma_s has
  its z axis vertical, a Sigma_s orientation ``(r, p, y)`` is the world orientation
  ``(r, p, y + yaw_s)``; world yaws are kept continuous (not wrapped).
* Composition of planar poses: ``S ∘ (r, psi) = (S.xy + Rz(S.yaw) r, S.yaw + psi)``.

Decisions where the paper is silent (each documented at its use):

* Yaw knots are unwrapped to within pi of the previous knot before interpolation.
* (7) is tested on the eq. 6 trajectory (with (t1, r1z) when the STEP has a mid-point).
  If t_v' = t_f - 2 h_v / v_v <= t_1 the eq. 8 trajectory cannot be built: eq. 6 is kept
  and the fallback is recorded (``SwingProfile.notes``).
* t_h is the last downward crossing of h_h by p_z on (t_1, t_f). If p_z never exceeds h_h
  after t_1 there is no t_h: the point (t_h, r_f) is dropped from eq. 9 and from the
  orientation interpolation (recorded in ``notes``).
* Without a mid-point the orientation passes (t0, R0), (t_h, R_f), (t_f, R_f), with R0 the
  swing foot's starting orientation on Sigma_s (roll = pitch = 0).
* The initial waist yaw is the circular mean of the initial feet yaws; the waist yaw is
  f_2 from its current value to psi_f + yaw_s over each STEP and held otherwise.
* Overlapping SQUATs add their eq. 5 offsets from h_w.
* Gaps between STEP/STAND tasks are double support (implicit STANDs in the support-state
  sequence); before the first and after the last task every trajectory holds its end value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..interp import fn
from .model import FEET, Stand, Step, TaskSequence

_N_SEARCH = 2001  # samples of the crossing searches on (t1, tf)
#: [s] tolerance of the task boundaries in the contact state (grid times are a few ulp off)
CONTACT_EPS = 1e-9


def wrap(a):
    """Angle(s) wrapped to (-pi, pi] [rad]."""
    return -((-np.asarray(a, float) + math.pi) % (2 * math.pi) - math.pi)


def compose(s, r, psi: float = 0.0) -> np.ndarray:
    """Planar pose composition ``S ∘ (r, psi)``.

    Args:
        s: (3,) [x, y, yaw] of Sigma_s in the world [m, m, rad].
        r: (2,) position on Sigma_s [m].
        psi: yaw on Sigma_s [rad].

    Returns:
        (3,) world [x, y, yaw].
    """
    c, si = math.cos(s[2]), math.sin(s[2])
    return np.array([s[0] + c * r[0] - si * r[1], s[1] + si * r[0] + c * r[1], s[2] + psi])


def relative(s, p) -> np.ndarray:
    """Pose ``p`` (3,) world [x, y, yaw] expressed on Sigma_s = ``s`` (3,): (3,) [x, y, yaw]."""
    c, si = math.cos(s[2]), math.sin(s[2])
    dx, dy = p[0] - s[0], p[1] - s[1]
    return np.array([c * dx + si * dy, -si * dx + c * dy, float(wrap(p[2] - s[2]))])


# --------------------------------------------------------------------------------------------
# Swing foot of one STEP (eqs. 6-9, orientation)
# --------------------------------------------------------------------------------------------


class _Vertical:
    """p_sw,z(t) [m] of eq. 6, or eq. 8 when ``t_vp`` is set; callable with derivative."""

    def __init__(self, f3, t_vp: float | None, tf: float, h_v: float, v_v: float):
        self.f3, self.t_vp, self.tf, self.a = f3, t_vp, tf, (v_v**2 / (4 * h_v) if t_vp is not None else 0.0)

    def __call__(self, t, derivative: int = 0):
        tt = np.atleast_1d(np.asarray(t, float))
        out = np.asarray(self.f3(tt, derivative), float).copy()
        if self.t_vp is not None:
            m = (tt > self.t_vp) & (tt <= self.tf)
            d = tt[m] - self.tf
            out[m] = (self.a * d**2, 2 * self.a * d, 2 * self.a + 0 * d)[derivative]
            after = tt > self.tf
            out[after] = 0.0
        return out if np.ndim(t) else float(out[0])


def _crossings_down(f, lo: float, hi: float, level: float) -> list[float]:
    """Times in (lo, hi) where f goes from >= level to < level, refined by bisection."""
    ts = np.linspace(lo, hi, _N_SEARCH)
    g = f(ts) - level
    out = []
    for i in np.nonzero((g[:-1] >= 0) & (g[1:] < 0))[0]:
        a, b = ts[i], ts[i + 1]
        for _ in range(60):
            m = 0.5 * (a + b)
            a, b = (m, b) if f(m) - level >= 0 else (a, m)
        out.append(0.5 * (a + b))
    return [x for x in out if lo < x < hi]


@dataclass
class SwingProfile:
    """The swing foot of one STEP on Sigma_s (support-foot frame).

    Attributes:
        step: the STEP.
        start: (3,) swing foot [x, y, yaw] on Sigma_s at t0 [m, m, rad].
        t1: [s] mid time ((t0 + tf) / 2 without a mid-point).
        t_v: [s] time where eq. 6 crosses h_v going down, or None.
        t_vp: [s] t_v' of eq. 8 when the impact reduction is used, else None.
        t_h: [s] landing-margin time of eq. 9 (p_z(t_h) = h_h descending), or None.
        impact_reduction: whether eq. 8 is used.
        z: callable ``z(t, derivative=0|1|2)`` -> p_sw,z [m] (shape of t).
        xy: the f_n of eq. 9: ``xy(t, derivative)`` -> (..., 2) [m] on Sigma_s.
        rpy: the f_n of the orientation: ``rpy(t, derivative)`` -> (..., 3) [rad] on Sigma_s.
        landing: (3,) [x, y, yaw] on Sigma_s at tf (r_f, yaw_f unwrapped near the start yaw).
        notes: fallbacks taken (empty in the regular case).
    """

    step: Step
    start: np.ndarray
    t1: float
    t_v: float | None
    t_vp: float | None
    t_h: float | None
    impact_reduction: bool
    z: object
    xy: object
    rpy: object
    landing: np.ndarray
    notes: list[str] = field(default_factory=list)

    def position(self, t) -> np.ndarray:
        """(N, 3) [m] swing sole position on Sigma_s at times t (N,) [s]."""
        t = np.atleast_1d(np.asarray(t, float))
        return np.column_stack([self.xy(t), self.z(t)])


def swing_profile(step: Step, start, params) -> SwingProfile:
    """Build the swing-foot trajectory of a STEP (paper eqs. 6-9 and §5.3 orientation).

    Args:
        step: the STEP (t0, tf, r_f, yaw_f, optional mid-point; all on Sigma_s).
        start: (3,) [x, y, yaw] of the swing foot on Sigma_s at t0 [m, m, rad]; its height
            is 0 (the foot is on the floor).
        params: :class:`ExecutionParams` (h_s, h_v, v_v, h_h used).

    Returns:
        :class:`SwingProfile`.
    """
    start = np.asarray(start, float)
    t0, tf = float(step.t0), float(step.tf)
    mid = step.mid
    t1 = float(mid.t1) if mid is not None else 0.5 * (t0 + tf)
    z1 = float(mid.r1[2]) if mid is not None else float(params.h_s)
    notes: list[str] = []

    # eq. 6 (with (t1, r1z) for a mid-point) and test (7)
    f6 = fn((t0, 0.0), (t1, z1), (tf, 0.0))
    t_v = None
    cv = _crossings_down(f6, t1, tf, params.h_v)
    if cv:
        t_v = cv[0]  # eq. 6's descent from t1 is monotone: at most one crossing
    impact = t_v is not None and float(f6(t_v, 1)) < -params.v_v
    t_vp = None
    if impact:
        t_vp = tf - 2 * params.h_v / params.v_v
        if t_vp <= t1:
            notes.append(f"t_v' = {t_vp:.4f} s <= t1 = {t1:.4f} s: eq. 8 impossible, eq. 6 kept")
            impact, t_vp = False, None
    if impact:
        z = _Vertical(fn((t0, 0.0), (t1, z1), (t_vp, params.h_v, -params.v_v)), t_vp, tf, params.h_v, params.v_v)
    else:
        z = _Vertical(f6, None, tf, params.h_v, params.v_v)

    # t_h: last downward crossing of h_h after t1
    ch = _crossings_down(z, t1, tf, params.h_h)
    t_h = ch[-1] if ch else None
    if t_h is None:
        notes.append(f"p_z never above h_h = {params.h_h} m after t1: no landing margin point (t_h, r_f)")

    # eq. 9 horizontal (plus (t1, r1xy) with a mid-point)
    r_f = np.asarray(step.r_f, float)
    kx = [(t0, start[:2])]
    if mid is not None:
        kx.append((t1, np.asarray(mid.r1[:2], float)))
    if t_h is not None:
        kx.append((t_h, r_f))
    kx.append((tf, r_f))
    xy = fn(*kx)

    # orientation in roll-pitch-yaw through (t1, R1), (t_h, R_f), (t_f, R_f); R_f roll = pitch = 0
    y0 = float(start[2])
    kr = [(t0, np.array([0.0, 0.0, y0]))]
    y_prev = y0
    if mid is not None:
        r1 = np.asarray(mid.rpy1, float).copy()
        r1[2] = y_prev + float(wrap(r1[2] - y_prev))
        y_prev = r1[2]
        kr.append((t1, r1))
    yf = y_prev + float(wrap(step.yaw_f - y_prev))
    rf = np.array([0.0, 0.0, yf])
    if t_h is not None:
        kr.append((t_h, rf))
    kr.append((tf, rf))
    rpy = fn(*kr)

    return SwingProfile(step, start, t1, t_v, t_vp, t_h, impact, z, xy, rpy,
                        np.array([r_f[0], r_f[1], yf]), notes)


# --------------------------------------------------------------------------------------------
# Whole sequence
# --------------------------------------------------------------------------------------------


@dataclass
class SupportPhase:
    """One interval of the support-state sequence.

    Attributes:
        t0, tf: [s] interval.
        support: ``"both"``, ``"left"`` or ``"right"`` (the support foot of a STEP).
        task: the STEP or STAND (None for an implicit STAND filling a gap).
        feet: (2, 3) [left, right] world [x, y, yaw] of the feet at t0 [m, m, rad] (constant
            over a STAND; the support foot's row is constant over a STEP).
    """

    t0: float
    tf: float
    support: str
    task: Step | Stand | None
    feet: np.ndarray

    @property
    def is_step(self) -> bool:
        return isinstance(self.task, Step)


@dataclass
class TaskTrajectories:
    """Task-processor trajectories sampled on a time grid (N samples).

    Attributes:
        t: (N,) [s].
        sole_pos: {"left"/"right": (N, 3)} [m] world sole position (z = height above floor).
        sole_rpy: {"left"/"right": (N, 3)} [rad] world sole roll, pitch, yaw (yaw continuous).
        contact: (N, 2) bool [left, right]; False only strictly inside a STEP of that foot.
        waist_z: (N,) [m] p_wt,z (eq. 5; h_w outside SQUATs).
        waist_yaw: (N,) [rad] psi_wt.
        waist_xy: (N, 2) [m] initial horizontal waist trajectory (eq. 10 in the world: f_2
            from the feet midpoint at a STEP's t0 to that at its tf; held otherwise).
        phases: support-state sequence (:class:`SupportPhase`, time order).
        swings: one :class:`SwingProfile` per STEP (time order).
    """

    t: np.ndarray
    sole_pos: dict[str, np.ndarray]
    sole_rpy: dict[str, np.ndarray]
    contact: np.ndarray
    waist_z: np.ndarray
    waist_yaw: np.ndarray
    waist_xy: np.ndarray
    phases: list[SupportPhase]
    swings: list[SwingProfile]


def support_phases(seq: TaskSequence) -> list[SupportPhase]:
    """The support-state sequence with the feet poses at each phase start.

    STEPs give single support on their support foot, STANDs double support; a gap between
    two tasks becomes an implicit STAND (``task=None``). Feet poses follow the STEPs'
    landing poses (support pose ∘ (r_f, yaw_f)) from ``seq.initial``.
    """
    feet = {s: np.asarray(seq.initial[f"{s}_sole"], float).copy() for s in FEET}
    out: list[SupportPhase] = []
    prev_tf = None
    for task in seq.sequence:
        if prev_tf is not None and task.t0 > prev_tf + 1e-9:
            out.append(SupportPhase(prev_tf, task.t0, "both", None, np.array([feet["left"], feet["right"]])))
        snap = np.array([feet["left"], feet["right"]])
        if isinstance(task, Step):
            out.append(SupportPhase(task.t0, task.tf, task.support, task, snap))
            s = feet[task.support]
            y_start = relative(s, feet[task.foot])[2]
            y_prev = y_start  # same unwrapping as swing_profile (via the mid-point yaw)
            if task.mid is not None:
                y_prev = y_start + float(wrap(task.mid.rpy1[2] - y_start))
            yf = y_prev + float(wrap(task.yaw_f - y_prev))
            feet[task.foot] = compose(s, task.r_f, yf)
        else:
            out.append(SupportPhase(task.t0, task.tf, "both", task, snap))
        prev_tf = task.tf
    return out


def task_trajectories(seq: TaskSequence, params, t: np.ndarray) -> TaskTrajectories:
    """Evaluate the paper's task processors (§5.3) on a time grid.

    Args:
        seq: the task sequence (``initial`` gives the feet at the start).
        params: :class:`ExecutionParams` (h_w, h_s, h_v, v_v, h_h used).
        t: (N,) [s] increasing sample times.

    Returns:
        :class:`TaskTrajectories`.
    """
    t = np.asarray(t, float)
    n = len(t)
    phases = support_phases(seq)
    feet0 = {s: np.asarray(seq.initial[f"{s}_sole"], float) for s in FEET}
    pos = {s: np.zeros((n, 3)) for s in FEET}
    rpy = {s: np.zeros((n, 3)) for s in FEET}
    contact = np.ones((n, 2), bool)
    for s in FEET:
        pos[s][:, :2] = feet0[s][:2]
        rpy[s][:, 2] = feet0[s][2]
    yaw_w = math.atan2(sum(math.sin(feet0[s][2]) for s in FEET), sum(math.cos(feet0[s][2]) for s in FEET))
    waist_yaw = np.full(n, yaw_w)
    waist_xy = np.tile(0.5 * (feet0["left"][:2] + feet0["right"][:2]), (n, 1))
    swings: list[SwingProfile] = []

    for ph in phases:
        if not ph.is_step:
            continue
        after = t > ph.tf
        st: Step = ph.task
        sw, sp = st.foot, st.support
        k_sw, k_sp = FEET.index(sw), FEET.index(sp)
        S = ph.feet[k_sp]
        prof = swing_profile(st, relative(S, ph.feet[k_sw]), params)
        swings.append(prof)
        m = (t >= st.t0) & (t <= st.tf)
        tm = t[m]
        c, si = math.cos(S[2]), math.sin(S[2])
        rot = np.array([[c, -si], [si, c]])
        land = compose(S, prof.landing[:2], prof.landing[2])
        # swing foot
        local = prof.position(tm)
        pos[sw][m, :2] = S[:2] + local[:, :2] @ rot.T
        pos[sw][m, 2] = local[:, 2]
        r = np.atleast_2d(prof.rpy(tm))
        rpy[sw][m] = np.column_stack([r[:, 0], r[:, 1], r[:, 2] + S[2]])
        pos[sw][after] = [land[0], land[1], 0.0]
        rpy[sw][after] = [0.0, 0.0, land[2]]
        # strictly inside, up to rounding: a grid time t0 + i dt that lands on a task boundary
        # is often a few ulp past it (0.005 * 1420 = 7.1000000000000005), which read a foot
        # still on the floor at its lift-off sample as swinging
        contact[(t > st.t0 + CONTACT_EPS) & (t < st.tf - CONTACT_EPS), k_sw] = False
        # waist yaw: f_2 to psi_f + yaw_s; waist xy: eq. 10 (feet midpoint at t0 -> at tf)
        i0 = np.searchsorted(t, st.t0, side="left")
        psi0 = waist_yaw[i0] if i0 < n else waist_yaw[-1]
        psi0 = float(psi0)
        psif = psi0 + float(wrap(st.psi_f + S[2] - psi0))
        waist_yaw[m] = fn((st.t0, psi0), (st.tf, psif))(tm)
        waist_yaw[after] = psif
        c0 = 0.5 * (ph.feet[0][:2] + ph.feet[1][:2])
        c1 = 0.5 * (S[:2] + land[:2])
        waist_xy[m] = fn((st.t0, c0), (st.tf, c1))(tm)
        waist_xy[after] = c1

    waist_z = waist_height(seq, params, t)
    return TaskTrajectories(t, pos, rpy, contact, waist_z, waist_yaw, waist_xy, phases, swings)


def waist_height(seq: TaskSequence, params, t: np.ndarray) -> np.ndarray:
    """(N,) [m] p_wt,z(t): h_w, and eq. 5 f_3<(t0,h_w),(t1,h_w-d1),(tf,h_w)> in each SQUAT.

    Overlapping SQUATs add their offsets from h_w (the paper is silent).
    """
    t = np.asarray(t, float)
    z = np.full(len(t), float(params.h_w))
    for sq in seq.squats:
        f = fn((sq.t0, params.h_w), (sq.t1, params.h_w - sq.d1), (sq.tf, params.h_w))
        m = (t >= sq.t0) & (t <= sq.tf)
        z[m] += f(t[m]) - params.h_w
    return z


__all__ = [
    "SupportPhase", "SwingProfile", "TaskTrajectories", "compose", "relative", "support_phases",
    "swing_profile", "task_trajectories", "waist_height", "wrap",
]
