"""Open-loop execution of a Motion in MuJoCo (:func:`simulate`).

The robot starts at the Motion's first pose (and its velocity, by a forward difference of
the first two samples). Its position servos track the Motion's joint angles and velocities
(linearly interpolated to the simulation step; MuJoCo's position actuator damps the joint's
own velocity, so the target is offset by ``kv / kp * qdot_ref``), with the Motion's
feed-forward torques (``feedforward``: inverse dynamics with the contact forces distributed
over the soles, :mod:`ocp_dance.sim.feedforward`) added as a target offset ``tau / kp``. The
actuators' force limits apply to the total. Nothing measured is fed back: this is open loop.
Reported (:class:`SimReport`):

* ``completed``, or ``fall_t_s``: the first time the base is lower than ``fall_height`` times
  its planned height, or anything but a sole touches the floor;
* per foot and contact interval of the Motion (``motion.contact``), the sole's horizontal
  slip and spin (yaw change) from its pose when it first carries load (touch-down may come
  later than planned; a foot descending in the air is not slipping);
* at every touch-down, the landing position error of the sole against the plan (the
  reference pose's sole, by Pinocchio forward kinematics);
* the ZMP measured from the floor contact forces (their centre of pressure) against the
  Motion's ``zmp_ref``;
* joint tracking error, the fraction of steps with an actuator at its force limit (and per
  joint), and the real-time factor.

Perturbation hooks (:mod:`ocp_dance.sim.stress`; neutral by default, the execution then the
same to the bit): ``sim``, a model built or altered beforehand (masses, gains, floor);
``delay_s``, an actuation delay (every command, servo target and feed-forward, applied that
much later through a ring buffer of ``ctrl`` values; MuJoCo's servo still damps and stiffens on
the current joint state); ``pushes``, external forces on the root body (the waist) through
``data.xfrc_applied``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ..util import planar_pose, wrap_angle
from .model import SimModel, build_model, qpos_from_pinocchio

__all__ = ["SimReport", "simulate", "simulate_once", "was_simulated"]

# The fall rule (``fall_height``), the touch-down load (``load_fraction``) and the stabilizer's
# gains below are ``robot.sim`` (:class:`~ocp_dance.simparams.SimParams`, the ``[sim]`` table).

# The stabilizer (``simulate(..., stabilizer=True)``), like HRP-2's in the paper (§6.5): "the
# stabilizer slightly modifies the horizontal waist position in order to correct errors between a
# given reference ZMP and an actual ZMP obtained by force sensors". The waist offset e (x, y) is
# driven by the measured ZMP error and held by the centre-of-mass error (Kajita et al., IROS 2010,
# "Biped walking stabilization based on linear inverted pendulum tracking"):
#
#     de/dt = k_zmp (p - p_ref) - k_com (c - c_ref),   |e| <= max_m,
#
# p the ZMP measured from the floor forces (low-passed, filter_s), c the measured centre of
# mass, refs from the Motion carried onto the measured soles (:func:`_anchor`: a robot executing
# open loop drifts from its plan over a dance, and its balance is about its own soles, not about
# the plan's; compared in the plan's frame, G1's default dance kept the waist at its cap for the
# last 6 s); e is realised by the legs with the soles held
# (:func:`_waist_shift_maps`). On the linear inverted pendulum (w^2 = g / z_c) the error dynamics
# have the characteristic polynomial s^2 + (w^2 / k_zmp) s + w^2 (k_com / k_zmp - 1): stable for
# k_com > k_zmp > 0 (``SimParams.stabilizer_*``, checked when the table is parsed). A ZMP-only
# law (de/dt = -K (p - p_ref), which looks natural) is unstable: the
# ZMP answers the waist's acceleration before its position (tried: the standing robot fell in 2 s).


@dataclass
class SimReport:
    """Figures of one execution (see the module docstring; [m], [rad], [s])."""

    completed: bool
    fall_t_s: float | None
    fall_reason: str
    duration_s: float
    slip_max_m: float
    spin_max_rad: float
    landing_err_max_m: float | None
    zmp_err_max_m: float | None
    zmp_err_rms_m: float | None
    tracking_err_max_rad: float
    tracking_err_rms_rad: float
    saturation_fraction: float
    real_time_factor: float
    landings: list = field(default_factory=list)
    #: per foot and planned contact interval: foot, t0_s (planned start), loaded_t_s (the first
    #: step with the sole carrying ``robot.sim.load_fraction`` of the weight; None if never), t1_s, landing
    #: (the interval follows a swing), slip_m, spin_rad (the worst, from the loaded pose).
    contacts: list = field(default_factory=list)
    #: per actuated joint that ever saturated: the fraction of steps at its force limit.
    saturated_joints: dict = field(default_factory=dict)
    #: the feed-forward's largest |tau| / effort over the Motion and its joint (the torque the
    #: Motion needs by inverse dynamics: above 1, no servo can follow it); None without it.
    torque_ratio_max: float | None = None
    torque_ratio_joint: str = ""
    #: the floor's contact model (:meth:`~ocp_dance.contact.ContactModel.as_dict`: mu, r_yaw_m,
    #: torsional_m, solref, ...)
    contact: dict = field(default_factory=dict)
    #: time series sampled every ``series_dt`` of simulated time: ``t`` (n,), measured ``zmp``
    #: (n, 2; NaN without floor contact), ``zmp_ref`` (n, 2), ``base`` position (n, 3) and the
    #: soles' planar poses ``sole`` (n, 2, 3: x, y, yaw; left, right), the floor's force on each
    #: sole ``sole_force`` (n, 2, 3) [N, world axes], the stabilizer's waist offset
    #: ``waist_offset`` (n, 2) [m] (zero open loop).
    series: dict = field(default_factory=dict, repr=False)

    def as_dict(self, series: bool = False) -> dict:
        d = dict(vars(self))
        if not series:
            d.pop("series")
        return d


def _box_bottom_pose(xmat: np.ndarray, xpos: np.ndarray, half_height: float) -> tuple[float, float, float]:
    """(x, y, yaw) of the bottom-face centre of a box geom of MuJoCo orientation ``xmat`` (9,),
    row-major), centre ``xpos`` (3,) and half height ``half_height`` [m]: the centre minus the
    box's z axis (column 2) times h."""
    return (float(xpos[0] - xmat[2] * half_height), float(xpos[1] - xmat[5] * half_height),
            math.atan2(xmat[3], xmat[0]))


#: a step's ZMP moment before any floor contact is read (never written to)
_ZERO2 = np.zeros(2)
_ZERO2.flags.writeable = False

#: a condim-3 contact's 4 pyramid edges (its rows of ``efc_force`` from ``efc_address``)
_PYRAMID_EDGES = np.arange(4)


def _decode_pyramids(P: np.ndarray, friction: np.ndarray, out: np.ndarray) -> None:
    """``mj_contactForce`` of condim-3 contacts on a pyramidal cone, all at once: ``P`` (n, 4)
    their pyramid edges' forces, ``friction`` (n, >= 2) their friction coefficients; ``out``
    (n, >= 3) gets the contact-frame force (normal, tangent 1, tangent 2) with MuJoCo's
    ``mju_decodePyramid`` arithmetic: the normal the sum of the edges, a tangent the difference
    of its edge pair times its friction."""
    out[:, 0] = ((P[:, 0] + P[:, 1]) + P[:, 2]) + P[:, 3]
    out[:, 1] = (P[:, 0] - P[:, 1]) * friction[:, 0]
    out[:, 2] = (P[:, 2] - P[:, 3]) * friction[:, 1]


_TWO_PI = 2.0 * math.pi


def _anchor(prev: tuple, feet) -> tuple[float, float, float]:
    """The planar transform (yaw, x, y) that carries the plan's floor frame onto the measured one,
    from the soles that carry load where the plan has them in contact: ``feet`` holds (measured
    (x, y, yaw), planned (x, y, yaw), normal force [N]) per such sole; the angle (each sole's
    difference wrapped to [-pi, pi)) and the translation are their force-weighted means. No
    loaded sole: ``prev`` is kept. Scalar arithmetic: it runs at every step of a stabilized
    execution.

    An open-loop robot drifts from the plan over a dance (a few degrees of sole spin per stance
    turn every later landing), so the plan's ZMP and centre of mass, which are placed relative to
    its soles, are compared with the measured ones relative to the measured soles."""
    if not feet:
        return prev
    S = Cs = W = 0.0
    for k, (m, p, f) in enumerate(feet):
        th = (m[2] - p[2] + math.pi) % _TWO_PI - math.pi
        if k:
            S, Cs, W = S + f * math.sin(th), Cs + f * math.cos(th), W + f
        else:
            S, Cs, W = f * math.sin(th), f * math.cos(th), f
    yaw = math.atan2(S, Cs)
    c, s = math.cos(yaw), math.sin(yaw)
    tx = ty = 0.0
    for k, (m, p, f) in enumerate(feet):
        ax, ay = f * (m[0] - (c * p[0] - s * p[1])), f * (m[1] - (s * p[0] + c * p[1]))
        tx, ty = (tx + ax, ty + ay) if k else (ax, ay)
    return (yaw, tx / W, ty / W)


def _apply(anchor: tuple, p) -> tuple[float, float]:
    """A plan's floor point (x, y) in the measured floor frame (:func:`_anchor`)."""
    c, s = math.cos(anchor[0]), math.sin(anchor[0])
    return (c * p[0] - s * p[1] + anchor[1], s * p[0] + c * p[1] + anchor[2])


def _waist_shift_maps(robot, Q: np.ndarray, sim: SimModel) -> np.ndarray:
    """(N, n_act, 2): per reference sample, the change of the actuated joints' targets per
    metre of horizontal waist shift (x, y, world) with both soles held where they are: for each
    leg, ``J_leg^-1 [-e; 0]`` of its sole frame's Jacobian (world-aligned, the leg's 6 columns):
    the base moving by e is the sole moving by -e relative to it."""
    import pinocchio as pin

    pm = robot.model
    data = pm.createData()
    act_of_v = {pm.joints[pm.getJointId(n)].idx_v: c for c, n in enumerate(sim.joint_names)}
    out = np.zeros((len(Q), len(sim.joint_names), 2))
    for k, q in enumerate(Q):
        pin.computeJointJacobians(pm, data, q)
        pin.updateFramePlacements(pm, data)
        for i in range(2):
            J = pin.getFrameJacobian(pm, data, robot.sole_frame_ids[i], pin.LOCAL_WORLD_ALIGNED)
            cols = np.asarray(robot.leg_v[i])
            dq = np.linalg.solve(J[:, cols], -np.eye(6)[:, :2])
            for r, v in enumerate(cols):
                out[k, act_of_v[int(v)]] = dq[r]
    return out


def _root_body(m) -> int:
    """The body of the model's free joint (the base / waist)."""
    import mujoco

    free = np.flatnonzero(np.asarray(m.jnt_type) == mujoco.mjtJoint.mjJNT_FREE)
    if not len(free):
        raise ValueError("the model has no free joint (no floating base to push)")
    return int(m.jnt_bodyid[free[0]])


#: the references of :func:`_references`, by Motion content, robot and controller; a few only
_REFS: dict = {}


def _readonly(ex: SimpleNamespace) -> None:
    for v in vars(ex).values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False  # shared by every execution of the Motion


def _references(motion, robot, sim: SimModel, feedforward: bool, stabilizer: bool) -> SimpleNamespace:
    """What an execution computes from the Motion alone, once per Motion content, robot and
    controller (the step, the gains the controller believes in, the force limits): the servo
    targets at every simulation step (``CTRL``: the reference joints, linearly interpolated, with
    the velocity lead and the feed-forward; ``REF``: the joints alone; ``KN``: the nearest
    reference sample; ``T_s``: the step times), the feed-forward's torque ratio, the plan's planar
    sole poses, and with ``stabilizer`` its waist-shift maps and centre-of-mass reference (added
    when a stabilized execution first asks). A stress suite executes one Motion dozens of times
    with only the plant perturbed, the execution check and the comparison in both modes."""
    import pinocchio as pin

    dt = float(sim.model.opt.timestep)
    key = (id(robot), robot.name, _motion_digest(motion), dt, sim.kp.tobytes(), sim.kd.tobytes(),
           sim.effort.tobytes(), tuple(sim.joint_names), bool(feedforward))
    hit = _REFS.get(key)
    ex = hit[1] if hit is not None else None
    pm = robot.model
    if ex is None:
        t_ref, Q = np.asarray(motion.t, float), np.asarray(motion.q, float)
        jq = np.array([pm.joints[pm.getJointId(n)].idx_q for n in sim.joint_names])
        ref_joints = Q[:, jq]
        # The servo is PD on the position and the velocity error: MuJoCo's position actuator damps
        # the joint's own velocity (-kv qdot), so its target is offset by (kv / kp) qdot_ref.
        ref_vel = np.gradient(ref_joints, t_ref, axis=0) if len(t_ref) > 1 else np.zeros_like(ref_joints)
        lead = sim.kd / sim.kp
        if feedforward and len(t_ref) >= 3:
            from .feedforward import feedforward_torques

            tau_ff, _ = feedforward_torques(motion, robot)
            jv = np.array([pm.joints[pm.getJointId(n)].idx_v - 6 for n in sim.joint_names])
            ff = tau_ff[:, jv] / sim.kp  # the torque as a servo target offset
            ratio = np.abs(tau_ff[:, jv]).max(axis=0) / np.where(sim.effort > 0, sim.effort, np.inf)
            ff_ratio = (float(ratio.max()), sim.joint_names[int(np.argmax(ratio))])
        else:
            ff = np.zeros_like(ref_joints)
            ff_ratio = (None, "")
        # the plan's planar sole poses at the reference samples (util.planar_pose, as the evaluator's)
        data = pm.createData()
        plan_sole = np.array([[planar_pose(robot.sole_placement(q, side, data)) for side in ("left", "right")]
                              for q in Q])
        # the references at every step, computed at once: the same element-wise arithmetic as an
        # interpolation step by step, so the same values to the bit
        n = int(round((t_ref[-1] - t_ref[0]) / dt))
        T_s = t_ref[0] + np.arange(n + 1) * dt
        if len(t_ref) > 1:
            K = np.minimum(np.searchsorted(t_ref, T_s + 1e-12) - 1, len(t_ref) - 2)
            W = np.clip((T_s - t_ref[K]) / (t_ref[K + 1] - t_ref[K]), 0.0, 1.0)[:, None]
            KN = K + (W[:, 0] > 0.5)
            REF = (1 - W) * ref_joints[K] + W * ref_joints[K + 1]
            CTRL = REF + lead * ((1 - W) * ref_vel[K] + W * ref_vel[K + 1]) + ((1 - W) * ff[K] + W * ff[K + 1])
        else:
            KN = np.zeros(n + 1, int)
            REF = np.repeat(ref_joints[:1], n + 1, axis=0)
            CTRL = REF + lead * ref_vel[0] + ff[0]
        ex = SimpleNamespace(t_ref=t_ref, Q=Q, T_s=T_s, KN=KN, REF=REF, CTRL=CTRL, ff_ratio=ff_ratio,
                             plan_sole=plan_sole, shift_maps=None, com_ref=None)
        _readonly(ex)
        if len(_REFS) >= 4:
            _REFS.pop(next(iter(_REFS)))
        _REFS[key] = (robot, ex)  # robot: keeps id() valid
    if stabilizer and ex.shift_maps is None:
        dcom = pm.createData()
        ex.com_ref = np.array([pin.centerOfMass(pm, dcom, q)[:2] for q in ex.Q])
        ex.shift_maps = _waist_shift_maps(robot, ex.Q, sim)
        _readonly(ex)
    return ex


def prepare_references(motion, robot, stabilizer: bool = False) -> None:
    """Compute (and keep, :func:`_references`) what every execution of ``motion`` on ``robot``'s
    nominal model computes from the Motion alone, with the feed-forward (and the stabilizer's
    maps with ``stabilizer``): executions in processes forked after this call inherit it."""
    _references(motion, robot, build_model(robot), True, stabilizer)


def simulate(motion, robot, sim: SimModel | None = None, fall_height: float | None = None,
             series_dt: float = 0.01, feedforward: bool = True, stabilizer: bool = False,
             delay_s: float = 0.0, pushes=()) -> SimReport:
    """Execute ``motion`` (a :class:`~ocp_dance.motion.Motion` of ``robot``): open loop, or with
    ``stabilizer`` the paper's horizontal waist correction from the measured ZMP error (§6.5;
    the gains in ``robot.sim``). ``fall_height``: default ``robot.sim.fall_height``.

    The floor is ``robot``'s contact model, which must be the one the Motion was planned with
    (``motion.plan_contact``); a ``sim`` built with another floor (``build_model(contact=...)``)
    executes it on that floor on purpose.

    Perturbations (all neutral by default):

    * ``sim``: a model built (``build_model(robot, contact=...)``) or altered beforehand (its
      ``MjModel`` arrays: masses, inertias, servo gains); the commands are still computed with
      ``sim.kp`` / ``sim.kd``, the gains the controller believes in;
    * ``delay_s`` [s]: the commands (servo targets with the velocity lead, the feed-forward and
      the stabilizer's correction) reach the actuators ``round(delay_s / dt)`` steps late; until
      then the first command is held;
    * ``pushes``: ``(t_s, force_xyz, duration_s)`` tuples: a force [N] (world axes) on the root
      body's centre of mass (the waist) during ``[t_s, t_s + duration_s)`` of the Motion's time;
      overlapping pushes add up.

    Raises:
        ValueError: the Motion is of another robot.
        ContactMismatch: ``robot.contact`` is not the Motion's plan's.
    """
    import mujoco
    import pinocchio as pin

    if delay_s < 0:
        raise ValueError(f"delay_s: expected >= 0, got {delay_s}")
    if motion.robot != robot.name or motion.q.shape[1] != robot.nq:
        raise ValueError(f"motion is for {motion.robot} (nq {motion.q.shape[1]}), not {robot.name} (nq {robot.nq})")
    plan = motion.plan_contact
    if plan is not None:
        plan.check_same(robot.contact, "<motion>", "the simulated robot's contact model")
    sim = sim or build_model(robot)
    m = sim.model
    d = mujoco.MjData(m)
    dt = float(m.opt.timestep)
    n_delay = int(round(delay_s / dt))
    ring, ring_i = None, 0  # the commands in flight (n_delay steps)
    push_list = [(float(tp), np.asarray(f, float).reshape(3), float(du)) for tp, f, du in pushes]
    root = _root_body(m) if push_list else None
    ex = _references(motion, robot, sim, feedforward, stabilizer)
    t_ref, Q, pm = ex.t_ref, ex.Q, robot.model
    ff_ratio, plan_sole = ex.ff_ratio, ex.plan_sole
    shift_maps = ex.shift_maps if stabilizer else None
    T_s, KN, REF, CTRL = ex.T_s, ex.KN, ex.REF, ex.CTRL
    ewx = ewy = 0.0  # the stabilizer's waist offset (floor axes) [m]
    efx = efy = 0.0  # its filtered ZMP error [m]
    anchor = (0.0, 0.0, 0.0)  # (yaw, x, y): the plan's floor frame -> the measured one (see _anchor)
    ca, sa = 1.0, 0.0  # cos, sin of its yaw
    d.qpos[:] = qpos_from_pinocchio(sim, robot, Q[0])
    if len(t_ref) > 1:
        v0 = pin.difference(pm, Q[0], Q[1]) / (t_ref[1] - t_ref[0])
        R0 = pin.Quaternion(Q[0][3:7]).toRotationMatrix()
        d.qvel[0:3] = R0 @ v0[0:3]  # MuJoCo's free joint: world linear, local angular velocity
        d.qvel[3:6] = v0[3:6]
        jv = np.array([pm.joints[pm.getJointId(n)].idx_v for n in sim.joint_names])
        d.qvel[sim.dof_adr] = v0[jv]
    mujoco.mj_forward(m, d)

    C = np.asarray(motion.contact, bool)
    sole_set = sim.sole_side  # the soles' point contacts: geom id -> side
    n = len(T_s) - 1
    fall_t, reason = None, ""
    zerr = []
    P = robot.sim
    fall_height = P.fall_height if fall_height is None else float(fall_height)
    load = P.load_fraction * float(np.sum(m.body_mass)) * 9.81
    forces = np.zeros((64, 6))  # the floor contacts' forces of a step (grown when needed)
    side_of = np.full(m.ngeom, -1)  # geom id -> sole side (0, 1), -1 for any other geom
    for g, i in sole_set.items():
        side_of[g] = i
    every = max(1, int(round(series_dt / dt)))
    ser = {"t": [], "zmp": [], "zmp_ref": [], "base": [], "sole": [], "sole_force": [], "waist_offset": []}
    # per step, what only the report needs (read after the loop, the same arithmetic): the
    # joints, the actuator forces, the soles' planar poses where the plan has them in contact
    # and their normal forces
    QP = np.empty((n + 1, m.nq))
    AF = np.empty((n + 1, m.nu))
    POSE = np.full((n + 1, 2, 3), np.nan)
    FSZ = np.zeros((n + 1, 2))
    n_done = 0
    floor = sim.floor_geom
    pyramid = int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    sole_g = [int(g) for g in sim.sole_geoms]
    sole_h = [float(m.geom_size[g][2]) for g in sole_g]
    # views of the soles' placements in MjData's fixed buffers (read after every step)
    sole_xmat = [d.geom_xmat[g] for g in sole_g]
    sole_xpos = [d.geom_xpos[g] for g in sole_g]
    f_sole = np.zeros((2, 3))  # the soles' contact forces of a step (world axes)
    effort_sat = 0.999 * sim.effort
    zref_all = motion.zmp_ref
    zref_ok = (np.all(np.isfinite(np.asarray(zref_all, float)), axis=1) if zref_all is not None
               else np.zeros(len(t_ref), bool)).tolist()
    zref_l = np.asarray(zref_all, float).tolist() if zref_all is not None else None
    # per reference sample, as Python values: the loop reads a few of them at every step
    C_l, plan_l, qz_l = C.tolist(), plan_sole.tolist(), Q[:, 2].tolist()
    com_l = ex.com_ref.tolist() if shift_maps is not None else None
    k_f = dt / P.stabilizer_filter_s
    k_zmp, k_com, max_m = P.stabilizer_k_zmp, P.stabilizer_k_com, P.stabilizer_max_m
    nan2 = (math.nan, math.nan)
    wall = time.perf_counter()
    for s in range(n + 1):
        t = float(T_s[s])
        kn = int(KN[s])  # nearest reference sample
        d.ctrl[:] = CTRL[s]
        if shift_maps is not None:  # the waist offset is in the floor's axes, the maps in the plan's
            d.ctrl[:] += shift_maps[kn] @ np.array((ca * ewx + sa * ewy, ca * ewy - sa * ewx))
        if n_delay:
            cmd = d.ctrl.copy()
            if ring is None:
                ring = np.tile(cmd, (n_delay, 1))
            d.ctrl[:] = ring[ring_i]
            ring[ring_i] = cmd
            ring_i = (ring_i + 1) % n_delay
        if push_list:
            f_push = np.zeros(3)
            for tp, f, du in push_list:
                if tp <= t < tp + du:
                    f_push += f
            d.xfrc_applied[root, :3] = f_push
        mujoco.mj_step(m, d)
        QP[s] = d.qpos
        AF[s] = d.actuator_force
        n_done = s + 1
        # contacts: anything but a sole on the floor is a fall; the soles' centre of pressure
        fz, mom = 0.0, _ZERO2
        f_sole[:] = 0.0
        if d.ncon:
            cons = d.contact
            g1, g2 = cons.geom1, cons.geom2
            on = np.flatnonzero((g1 == floor) | (g2 == floor))
            if len(on):
                others = np.where(g1[on] == floor, g2[on], g1[on])
                sides = side_of[others]
                if fall_t is None and (sides < 0).any():
                    other = int(others[np.argmax(sides < 0)])
                    fall_t, reason = t + dt, f"{m.geom(other).name or m.body(m.geom_bodyid[other]).name} touched the floor"
                if len(on) > len(forces):
                    forces = np.zeros((2 * len(on), 6))
                F = forces[:len(on)]
                adr = cons.efc_address[on]
                if pyramid and (cons.dim[on] == 3).all() and (adr >= 0).all():
                    _decode_pyramids(d.efc_force[adr[:, None] + _PYRAMID_EDGES], cons.friction[on], F)
                else:
                    for r, c in enumerate(on.tolist()):
                        mujoco.mj_contactForce(m, d, c, F[r])
                # each contact's force in world axes, summed in contact order (as a loop would)
                fw = np.matmul(cons.frame[on].reshape(-1, 3, 3).transpose(0, 2, 1), F[:, :3, None])[:, :, 0]
                fz = np.add.accumulate(fw[:, 2])[-1]
                mom = np.add.accumulate(cons.pos[on, :2] * fw[:, 2:3], axis=0)[-1]
                for i in (0, 1):
                    mine = sides == i
                    if mine.any():
                        f_sole[i] = np.add.accumulate(fw[mine], axis=0)[-1]
        if fall_t is None and d.qpos[2] < fall_height * qz_l[kn]:
            fall_t, reason = t + dt, f"base at {d.qpos[2]:.3f} m, below {fall_height:g} of the planned {Q[kn][2]:.3f} m"
        zref = zref_l[kn] if zref_l is not None else nan2
        # the soles' planar poses where the plan has them in contact (the anchor, slip and spin)
        c_kn = C_l[kn]
        poses = [_box_bottom_pose(sole_xmat[i], sole_xpos[i], sole_h[i]) if c_kn[i] else None for i in (0, 1)]
        if shift_maps is not None:
            fs = f_sole[:, 2].tolist()
            anchor = _anchor(anchor, [(poses[i], plan_l[kn][i], fs[i]) for i in (0, 1) if c_kn[i] and fs[i] > load])
            ca, sa = math.cos(anchor[0]), math.sin(anchor[0])  # this step's and the next command's
        mx, my = mom.tolist()
        if fz > 1e-6 and zref_ok[kn]:
            ezx, ezy = mx / fz - zref[0], my / fz - zref[1]
            zerr.append(math.sqrt(ezx * ezx + ezy * ezy))
            if shift_maps is not None and fz > load:
                zx, zy = _apply(anchor, zref)
                efx, efy = efx + k_f * (mx / fz - zx - efx), efy + k_f * (my / fz - zy - efy)
        if shift_maps is not None:
            cx, cy = _apply(anchor, com_l[kn])
            ewx = ewx + dt * (k_zmp * efx - k_com * (d.subtree_com[0, 0] - cx))
            ewy = ewy + dt * (k_zmp * efy - k_com * (d.subtree_com[0, 1] - cy))
            nrm = math.sqrt(ewx * ewx + ewy * ewy)
            if nrm > max_m:
                ewx, ewy = ewx * (max_m / nrm), ewy * (max_m / nrm)
        if s % every == 0:
            ser["t"].append(t + dt)
            ser["zmp"].append((mx / fz, my / fz) if fz > 1e-6 else nan2)
            ser["zmp_ref"].append(zref)
            ser["base"].append(d.qpos[0:3].copy())
            ser["sole"].append([_box_bottom_pose(sole_xmat[i], sole_xpos[i], sole_h[i]) for i in (0, 1)])
            ser["sole_force"].append(f_sole.copy())
            ser["waist_offset"].append((ewx, ewy))
        for i in (0, 1):
            if poses[i] is not None:
                POSE[s, i] = poses[i]
        FSZ[s] = f_sole[:, 2]
        if fall_t is not None:
            break
    wall = time.perf_counter() - wall
    T = np.abs(QP[:n_done][:, sim.qpos_adr] - REF[:n_done]) if n_done else np.zeros((1, 1))
    at_limit = np.abs(AF[:n_done]) >= effort_sat
    sat, sat_j = int(at_limit.any(axis=1).sum()), at_limit.sum(axis=0)
    contacts, landings, slip, spin = _support_intervals(C, KN[:n_done], T_s[:n_done], t_ref, POSE[:n_done],
                                                        FSZ[:n_done], load, plan_sole)
    dur = (fall_t if fall_t is not None else t_ref[-1]) - t_ref[0]
    return SimReport(
        completed=fall_t is None, fall_t_s=fall_t, fall_reason=reason, duration_s=float(t_ref[-1] - t_ref[0]),
        slip_max_m=slip, spin_max_rad=spin,
        landing_err_max_m=max((x["err_m"] for x in landings), default=None),
        zmp_err_max_m=max(zerr) if zerr else None, zmp_err_rms_m=float(np.sqrt(np.mean(np.square(zerr)))) if zerr else None,
        tracking_err_max_rad=float(T.max()), tracking_err_rms_rad=float(np.sqrt(np.mean(T ** 2))),
        saturation_fraction=sat / max(n_done, 1), real_time_factor=float(dur / wall) if wall > 0 else float("inf"),
        landings=landings, contacts=contacts, torque_ratio_max=ff_ratio[0], torque_ratio_joint=ff_ratio[1],
        saturated_joints={n: float(c / max(n_done, 1)) for n, c in zip(sim.joint_names, sat_j) if c > 0},
        contact=(sim.contact or robot.contact).as_dict(),
        series={k: np.asarray(v, float) for k, v in ser.items()})


def _support_intervals(C, KN, T_s, t_ref, POSE, FSZ, load: float, plan_sole):
    """Per foot and planned contact interval (the steps s whose nearest reference sample KN[s]
    has the foot in contact, ``C``), the sole's horizontal slip and spin (yaw change) from its
    pose when it first carries ``load`` [N] (touch-down, which may come after the planned contact
    start; a foot descending in the air is not slipping), and at every landing the touch-down
    error against the plan's sole (``plan_sole``). ``POSE`` (n, 2, 3): the soles' planar poses
    at the steps, ``FSZ`` (n, 2): their normal forces [N].

    Returns (contacts, landings, slip max [m], spin max [rad]), the contacts in the order they
    begin (left first at the same step), the landings in the order they touch down."""
    contacts, landings = [], []
    slip, spin = 0.0, 0.0
    on = C[KN]  # (n, 2)
    for i in (0, 1):
        foot = ("left", "right")[i]
        edges = np.flatnonzero(np.diff(np.concatenate([[False], on[:, i], [False]]).astype(np.int8)))
        for s0, s1 in zip(edges[0::2], edges[1::2]):  # the steps [s0, s1) of one interval
            kn0 = int(KN[s0])
            rec = {"foot": foot, "t0_s": float(t_ref[kn0]), "loaded_t_s": None, "t1_s": float(T_s[s1 - 1]),
                   "slip_m": 0.0, "spin_rad": 0.0, "landing": bool(kn0 > 0 and not C[kn0 - 1, i])}
            contacts.append((s0, i, rec))
            loaded = np.flatnonzero(FSZ[s0:s1, i] >= load)
            if not len(loaded):
                continue
            sl_ = s0 + int(loaded[0])
            start = POSE[sl_, i]
            rec["loaded_t_s"] = float(T_s[sl_])
            if rec["landing"]:
                err = float(np.linalg.norm(start[:2] - plan_sole[int(KN[sl_]), i, :2]))
                landings.append((sl_, i, {"foot": foot, "t_s": rec["t0_s"], "touchdown_t_s": float(T_s[sl_]),
                                          "err_m": err}))
            later = POSE[sl_ + 1:s1, i]
            if len(later):
                e = later[:, :2] - start[:2]
                rec["slip_m"] = float(np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1]).max())
                rec["spin_rad"] = float(np.abs(wrap_angle(later[:, 2] - start[2])).max())
                slip, spin = max(slip, rec["slip_m"]), max(spin, rec["spin_rad"])
    contacts = [r for _, _, r in sorted(contacts, key=lambda x: (x[0], x[1]))]
    landings = [r for _, _, r in sorted(landings, key=lambda x: (x[0], x[1]))]
    return contacts, landings, slip, spin


#: reports of :func:`simulate_once`, by (robot, the Motion's content, stabilizer); a few only
_ONCE: dict = {}


def _motion_digest(motion) -> str:
    """sha256 of every field of a Motion but ``stats`` (the run's report, which the simulation
    does not read and which is filled in after the execution check): arrays by their bytes, the
    rest by repr."""
    import dataclasses
    import hashlib

    h = hashlib.sha256()
    for f in dataclasses.fields(motion):
        if f.name == "stats":
            continue
        v = getattr(motion, f.name)
        h.update(f.name.encode())
        if isinstance(v, np.ndarray):
            h.update(str((v.dtype, v.shape)).encode())
            h.update(np.ascontiguousarray(v).tobytes())
        else:
            h.update(repr(v).encode())
    return h.hexdigest()


def _once_key(motion, robot, stabilizer: bool) -> tuple:
    return (id(robot), robot.name, str(robot.urdf), _motion_digest(motion), bool(stabilizer))


def was_simulated(motion, robot, stabilizer: bool = False) -> bool:
    """Whether :func:`simulate_once` holds this Motion's report in that mode."""
    return _once_key(motion, robot, stabilizer) in _ONCE


def simulate_once(motion, robot, stabilizer: bool = False) -> SimReport:
    """:func:`simulate` with its defaults (the robot's own model, no perturbation), run once per
    process for a given Motion content, robot and mode: the simulation is deterministic, and the
    OCP's execution check and the comparison's MuJoCo stage execute the same Motion (13 + 14 s
    on the default dance). The report is shared: do not modify it."""
    key = _once_key(motion, robot, stabilizer)
    if key not in _ONCE:
        if len(_ONCE) >= 8:
            _ONCE.pop(next(iter(_ONCE)))
        _ONCE[key] = (robot, simulate(motion, robot, stabilizer=stabilizer))  # robot: keeps id() valid
    return _ONCE[key][1]
