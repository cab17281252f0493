"""Open-loop execution of a Motion in MuJoCo (:func:`simulate`).

The robot starts at the Motion's first pose (and its velocity, by a forward difference of
the first two samples) and its position servos track the Motion's joint angles, linearly
interpolated to the simulation step. Reported (:class:`SimReport`):

* ``completed``, or ``fall_t_s``: the first time the base is lower than ``fall_height`` times
  its planned height, or anything but a sole touches the floor;
* per foot and contact interval of the Motion (``motion.contact``), the sole's horizontal
  slip and spin (yaw change) from its pose at the interval start;
* at every touch-down, the landing position error of the sole against the plan (the
  reference pose's sole, by Pinocchio forward kinematics);
* the ZMP measured from the floor contact forces (their centre of pressure) against the
  Motion's ``zmp_ref``;
* joint tracking error, the fraction of steps with an actuator at its force limit, and the
  real-time factor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .model import SimModel, build_model, qpos_from_pinocchio

__all__ = ["SimReport", "simulate"]

#: the base is fallen below this fraction of its planned height.
FALL_HEIGHT = 0.6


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
    #: time series sampled every ``series_dt`` of simulated time: ``t`` (n,), measured ``zmp``
    #: (n, 2; NaN without floor contact), ``zmp_ref`` (n, 2), ``base`` position (n, 3) and the
    #: soles' planar poses ``sole`` (n, 2, 3: x, y, yaw; left, right).
    series: dict = field(default_factory=dict, repr=False)

    def as_dict(self, series: bool = False) -> dict:
        d = dict(vars(self))
        if not series:
            d.pop("series")
        return d


def _sole_pose(d, sim: SimModel, i: int) -> np.ndarray:
    """(x, y, yaw) of sole box i's bottom-face centre."""
    g = sim.sole_geoms[i]
    R = d.geom_xmat[g].reshape(3, 3)
    p = d.geom_xpos[g] - R[:, 2] * float(sim.model.geom_size[g][2])
    return np.array([p[0], p[1], np.arctan2(R[1, 0], R[0, 0])])


def simulate(motion, robot, sim: SimModel | None = None, fall_height: float = FALL_HEIGHT,
             series_dt: float = 0.01) -> SimReport:
    """Execute ``motion`` (a :class:`~ocp_dance.motion.Motion` of ``robot``) open loop.

    Raises:
        ValueError: the Motion is of another robot.
    """
    import mujoco
    import pinocchio as pin

    if motion.robot != robot.name or motion.q.shape[1] != robot.nq:
        raise ValueError(f"motion is for {motion.robot} (nq {motion.q.shape[1]}), not {robot.name} (nq {robot.nq})")
    sim = sim or build_model(robot)
    m = sim.model
    d = mujoco.MjData(m)
    dt = float(m.opt.timestep)
    t_ref, Q = np.asarray(motion.t, float), np.asarray(motion.q, float)
    pm = robot.model
    jq = np.array([pm.joints[pm.getJointId(n)].idx_q for n in sim.joint_names])
    ref_joints = Q[:, jq]
    d.qpos[:] = qpos_from_pinocchio(sim, robot, Q[0])
    if len(t_ref) > 1:
        v0 = pin.difference(pm, Q[0], Q[1]) / (t_ref[1] - t_ref[0])
        R0 = pin.Quaternion(Q[0][3:7]).toRotationMatrix()
        d.qvel[0:3] = R0 @ v0[0:3]  # MuJoCo's free joint: world linear, local angular velocity
        d.qvel[3:6] = v0[3:6]
        jv = np.array([pm.joints[pm.getJointId(n)].idx_v for n in sim.joint_names])
        d.qvel[sim.dof_adr] = v0[jv]
    mujoco.mj_forward(m, d)

    # the plan's planar sole poses at the reference samples (the evaluator's definitions)
    from ..evaluate import planar_pose

    data = pm.createData()
    plan_sole = np.array([[planar_pose(robot.sole_placement(q, side, data)) for side in ("left", "right")] for q in Q])
    C = np.asarray(motion.contact, bool)
    sole_set = {int(g) for g in sim.sole_geoms}
    n = int(round((t_ref[-1] - t_ref[0]) / dt))
    fall_t, reason = None, ""
    slip, spin = 0.0, 0.0
    start = [None, None]
    landings = []
    zerr, terr, sat = [], [], 0
    force6 = np.zeros(6)
    every = max(1, int(round(series_dt / dt)))
    ser = {"t": [], "zmp": [], "zmp_ref": [], "base": [], "sole": []}
    wall = time.perf_counter()
    for s in range(n + 1):
        t = t_ref[0] + s * dt
        k = min(int(np.searchsorted(t_ref, t + 1e-12) - 1), len(t_ref) - 2) if len(t_ref) > 1 else 0
        w = (t - t_ref[k]) / (t_ref[k + 1] - t_ref[k]) if len(t_ref) > 1 else 0.0
        w = min(max(w, 0.0), 1.0)
        ref = (1 - w) * ref_joints[k] + w * ref_joints[k + 1] if len(t_ref) > 1 else ref_joints[0]
        kn = k + (1 if w > 0.5 else 0)  # nearest reference sample
        d.ctrl[:] = ref
        mujoco.mj_step(m, d)
        terr.append(np.abs(d.qpos[sim.qpos_adr] - ref))
        if np.any(np.abs(d.actuator_force) >= 0.999 * sim.effort):
            sat += 1
        # contacts: anything but a sole on the floor is a fall; the soles' centre of pressure
        fz, mom = 0.0, np.zeros(2)
        for c in range(d.ncon):
            con = d.contact[c]
            g1, g2 = int(con.geom1), int(con.geom2)
            if sim.floor_geom not in (g1, g2):
                continue
            other = g2 if g1 == sim.floor_geom else g1
            if other not in sole_set and fall_t is None:
                fall_t, reason = t + dt, f"{m.geom(other).name or m.body(m.geom_bodyid[other]).name} touched the floor"
            mujoco.mj_contactForce(m, d, c, force6)
            f_world = con.frame.reshape(3, 3).T @ force6[:3]
            fz += f_world[2]
            mom += con.pos[:2] * f_world[2]
        if fall_t is None and d.qpos[2] < fall_height * Q[kn][2]:
            fall_t, reason = t + dt, f"base at {d.qpos[2]:.3f} m, below {fall_height:g} of the planned {Q[kn][2]:.3f} m"
        zref = motion.zmp_ref[kn] if motion.zmp_ref is not None else np.full(2, np.nan)
        if fz > 1e-6 and np.all(np.isfinite(zref)):
            zerr.append(float(np.linalg.norm(mom / fz - zref)))
        if s % every == 0:
            ser["t"].append(t + dt)
            ser["zmp"].append(mom / fz if fz > 1e-6 else np.full(2, np.nan))
            ser["zmp_ref"].append(np.asarray(zref, float))
            ser["base"].append(d.qpos[0:3].copy())
            ser["sole"].append([_sole_pose(d, sim, 0), _sole_pose(d, sim, 1)])
        # slip and spin per contact interval; landing error at touch-down
        for i in range(2):
            if C[kn, i]:
                pose = _sole_pose(d, sim, i)
                if start[i] is None:
                    start[i] = pose
                    if kn > 0 and not C[kn - 1, i]:
                        err = float(np.linalg.norm(pose[:2] - plan_sole[kn, i, :2]))
                        landings.append({"foot": ("left", "right")[i], "t_s": float(t_ref[kn]), "err_m": err})
                else:
                    slip = max(slip, float(np.linalg.norm(pose[:2] - start[i][:2])))
                    spin = max(spin, abs(float(np.angle(np.exp(1j * (pose[2] - start[i][2]))))))
            else:
                start[i] = None
        if fall_t is not None:
            break
    wall = time.perf_counter() - wall
    T = np.array(terr) if terr else np.zeros((1, 1))
    dur = (fall_t if fall_t is not None else t_ref[-1]) - t_ref[0]
    return SimReport(
        completed=fall_t is None, fall_t_s=fall_t, fall_reason=reason, duration_s=float(t_ref[-1] - t_ref[0]),
        slip_max_m=slip, spin_max_rad=spin,
        landing_err_max_m=max((x["err_m"] for x in landings), default=None),
        zmp_err_max_m=max(zerr) if zerr else None, zmp_err_rms_m=float(np.sqrt(np.mean(np.square(zerr)))) if zerr else None,
        tracking_err_max_rad=float(T.max()), tracking_err_rms_rad=float(np.sqrt(np.mean(T ** 2))),
        saturation_fraction=sat / max(len(terr), 1), real_time_factor=float(dur / wall) if wall > 0 else float("inf"),
        landings=landings, series={k: np.asarray(v, float) for k, v in ser.items()})
