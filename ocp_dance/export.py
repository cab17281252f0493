"""Motions exported for the tools people use next (``ocp-dance export``).

Three formats, each resampled to ``fps`` frames per second from the Motion's own samples
(:func:`resample`): the root position linearly, the root orientation by spherical linear
interpolation (``scipy.spatial.transform.Slerp``, quaternions kept in one hemisphere along the
motion), the joint angles linearly; frame times ``t0 + i / fps`` up to the Motion's end. At a
Motion sample the frame is that sample (to rounding). Quaternions are ``(x, y, z, w)``; the
root is the URDF's own root link (its frame's origin in the world and the world <- root link
rotation), so the rows replay on the unmodified URDF: for a robot whose TOML turns the root
(``root_yaw_deg``) the turn is undone, for one it re-roots (``root_link``) the URDF root link's
pose is computed by forward kinematics. Joints are in the robot's actuated order
(``robot.actuated_joints``, the Motion's ``joint_names``, which is also the MuJoCo model's
actuator order).

* ``csv``: one row per frame, no header: root position (x y z) [m], root orientation (x y z w),
  then the joint angles [rad]: the layout of the humanoid motion-tracking community's
  retargeted datasets. A JSON sidecar ``FILE.json`` (``ocp-dance/export-csv@1``) names the
  columns, the robot, the frame rate and the source.
* ``npz``: ``fps``, ``root_pos`` (n, 3), ``root_rot`` (n, 4, xyzw), ``dof_pos`` (n, nj),
  ``dof_vel`` (n, nj) [rad/s] (the Motion's central differences on its manifold,
  :func:`~ocp_dance.zmp.finite_difference_derivatives`, resampled), ``joint_names``,
  ``contact`` (n, 2) bool [left, right] (the nearest sample's), ``robot``, ``source``; for a
  Motion that carries its plan's contact wrenches (the OCP's) also ``contact_wrench`` (n, 2, 6)
  (per foot: force, then moment about the sole centre, world axes [N, N m]) and
  ``joint_torque`` (n, nj) [N m]: the plan's inverse dynamics, ``rnea(q, v, a) - sum J^T w``
  with each sole centre's Jacobian (:func:`plan_generalized_forces`), what a tracking controller
  or an RL reward can use.
* ``mjcf``: the MuJoCo scene ``ocp-dance simulate`` executes (the same ``MjSpec``, written with
  ``to_xml``) in ``FILE`` and the motion as MuJoCo ``qpos`` (free joint ``x y z qw qx qy qz``,
  then the joints in the scene's order) in ``FILE`` with the suffix ``.qpos.npz`` (``fps``,
  ``time``, ``qpos``): ``data.qpos[:] = qpos[i]; mujoco.mj_forward(model, data)`` replays frame
  i.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import InputError

__all__ = ["CSV_FORMAT", "FORMATS", "Resampled", "export", "plan_generalized_forces", "plan_joint_torques", "read_csv",
           "resample"]

FORMATS = ("csv", "npz", "mjcf")
CSV_FORMAT = "ocp-dance/export-csv@1"


@dataclass
class Resampled:
    """A Motion at ``fps`` frames per second (:func:`resample`); every array has one row per frame."""

    fps: float
    t: np.ndarray
    root_pos: np.ndarray
    root_rot: np.ndarray
    dof_pos: np.ndarray
    dof_vel: np.ndarray
    contact: np.ndarray
    joint_names: list[str]
    contact_wrench: np.ndarray | None = None
    joint_torque: np.ndarray | None = None


def _joint_columns(robot) -> list[tuple[str, int, int, int]]:
    """Per actuated joint: (name, idx_q, nq, idx_v); nq 1 (an angle) or 2 (cos, sin of one)."""
    pm = robot.model
    out = []
    for n in robot.actuated_joints:
        j = pm.joints[pm.getJointId(n)]
        if j.nv != 1 or j.nq not in (1, 2):
            raise InputError(robot.config_path, n, f"an export column needs a one-degree-of-freedom joint, got {j.shortname()}")
        out.append((n, j.idx_q, j.nq, j.idx_v))
    return out


def _angles(Q: np.ndarray, cols) -> np.ndarray:
    """(N, nj) joint angles: the coordinate, or atan2(sin, cos) unwrapped along the motion."""
    out = np.empty((len(Q), len(cols)))
    for c, (_, iq, nq, _) in enumerate(cols):
        out[:, c] = Q[:, iq] if nq == 1 else np.unwrap(np.arctan2(Q[:, iq + 1], Q[:, iq]))
    return out


def plan_generalized_forces(motion, robot) -> np.ndarray | None:
    """(N, nv) the generalized forces of the Motion's plan: Pinocchio's ``rnea(q, v, a)`` (v, a:
    :func:`~ocp_dance.zmp.finite_difference_derivatives`) minus each sole centre's ``J^T w``, ``J``
    its LOCAL_WORLD_ALIGNED Jacobian (6, nv) and ``w`` the plan's wrench on it
    (``motion.contact_wrench``, its moment carried from the stance point on the floor to the sole
    centre of ``q``, the same point in contact to the plan's tolerance). The root's rows are the
    Newton-Euler residual of the plan (zero for a motion its wrenches carry); the others the
    joint torques [N m]. None for a Motion without planned wrenches."""
    import pinocchio as pin

    from .zmp import finite_difference_derivatives

    W = motion.contact_wrench
    if W is None or len(motion.t) < 3:
        return None
    model = robot.model
    data = model.createData()
    Q = np.asarray(motion.q, float)
    V, A = finite_difference_derivatives(model, Q, motion.dt)
    out = np.empty((len(Q), model.nv))
    for k in range(len(Q)):
        tau = pin.rnea(model, data, Q[k], V[k], A[k]).copy()
        pin.computeJointJacobians(model, data, Q[k])
        pin.updateFramePlacements(model, data)
        for i in (0, 1):
            w = W[k, i]
            if not np.any(w):
                continue
            c = data.oMf[robot.sole_frame_ids[i]].act(np.asarray(robot.sole_offsets[i], float))  # sole centre
            J = np.vstack(robot.sole_point_jacobians(data, i, [[0.0, 0.0, 0.0]]))  # (6, nv) at the sole centre
            f = w[:3]
            tau -= J.T @ np.concatenate([f, w[3:] + np.cross(np.array([c[0], c[1], 0.0]) - c, f)])
        out[k] = tau
    return out


def plan_joint_torques(motion, robot) -> np.ndarray | None:
    """(N, nj) [N m] the plan's joint torques in the actuated order
    (:func:`plan_generalized_forces`' joint rows), or None."""
    G = plan_generalized_forces(motion, robot)
    return None if G is None else G[:, [c[3] for c in _joint_columns(robot)]]


def resample(motion, robot, fps: float) -> Resampled:
    """The Motion at ``fps`` frames per second (module docstring).

    Raises:
        InputError: ``fps`` not positive, or a Motion of fewer than two samples.
    """
    from scipy.spatial.transform import Rotation, Slerp

    from .zmp import finite_difference_derivatives

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise InputError("--fps", "", f"expected a frame rate > 0 [Hz], got {fps!r}")
    t = np.asarray(motion.t, float)
    if len(t) < 2:
        raise InputError("<motion>", "t", f"expected at least 2 samples to resample, got {len(t)}")
    Q = np.asarray(motion.q, float)
    n = int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    tn = t[0] + np.arange(n) / fps
    tn[-1] = min(tn[-1], t[-1])
    pos = np.column_stack([np.interp(tn, t, Q[:, i]) for i in range(3)])
    quat = Q[:, 3:7].copy()
    flip = np.r_[False, np.cumsum(np.einsum("ij,ij->i", quat[1:], quat[:-1]) < 0) % 2 == 1]
    quat[flip] *= -1.0  # one hemisphere along the motion (q and -q are one rotation)
    rot = Slerp(t, Rotation.from_quat(quat))(tn).as_quat()
    k = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 1)
    rot[np.einsum("ij,ij->i", rot, quat[k]) < 0] *= -1.0  # the sign of the bracketing sample
    cols = _joint_columns(robot)
    ang = _angles(Q, cols)
    dof = np.column_stack([np.interp(tn, t, ang[:, c]) for c in range(len(cols))])
    if len(t) >= 3:
        V, _ = finite_difference_derivatives(robot.model, Q, float(t[1] - t[0]))
        vel = np.column_stack([np.interp(tn, t, V[:, c[3]]) for c in cols])
    else:
        vel = np.tile((ang[1] - ang[0]) / (t[1] - t[0]), (n, 1))
    near = np.clip(np.rint((tn - t[0]) / (t[1] - t[0])).astype(int), 0, len(t) - 1)  # uniform samples
    contact = np.asarray(motion.contact, bool)[near]
    res = Resampled(float(fps), tn, pos, rot, dof, vel, contact, [c[0] for c in cols])
    if motion.contact_wrench is not None:
        W = np.asarray(motion.contact_wrench, float)
        res.contact_wrench = np.stack([np.column_stack([np.interp(tn, t, W[:, i, j]) for j in range(6)])
                                       for i in range(2)], axis=1)
        tau = plan_joint_torques(motion, robot)
        if tau is not None:
            res.joint_torque = np.column_stack([np.interp(tn, t, tau[:, c]) for c in range(tau.shape[1])])
    return res


def _source(motion, motion_path) -> dict:
    st = motion.stats or {}
    return {"motion": str(motion_path) if motion_path else None, "method": motion.method,
            "problem": st.get("problem"), "capture": st.get("capture")}


def _urdf_root_rot(rot: np.ndarray, root_yaw: float) -> np.ndarray:
    """(n, 4) xyzw world <- URDF root link of (n, 4) world <- the robot's root frame, which the
    loader turned by ``root_yaw`` [rad] about z (``root_yaw_deg``): R_urdf = R Rz(-root_yaw)."""
    if root_yaw == 0.0:
        return rot
    from scipy.spatial.transform import Rotation

    return (Rotation.from_quat(rot) * Rotation.from_euler("z", -root_yaw)).as_quat()


def _urdf_root(robot, r: "Resampled") -> tuple[np.ndarray, np.ndarray]:
    """((n, 3), (n, 4) xyzw) world <- the URDF's own root link at each frame: the robot's root
    turned back by ``root_yaw``, or, for a robot the loader re-rooted (``root_link``), the
    forward kinematics of the frame it fixed at the URDF's root link
    (:data:`ocp_dance.robots.reroot.URDF_ROOT_FRAME`)."""
    if robot.root_link is None:
        return r.root_pos, _urdf_root_rot(r.root_rot, robot.root_yaw)
    from .robots.reroot import URDF_ROOT_FRAME

    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(URDF_ROOT_FRAME)
    pos, rot = np.empty_like(r.root_pos), np.empty_like(r.root_rot)
    for i, q in enumerate(_configurations(robot, r)):
        pin.forwardKinematics(model, data, q)
        M = pin.updateFramePlacement(model, data, fid)
        pos[i], rot[i] = M.translation, pin.Quaternion(M.rotation).coeffs()
    return pos, rot


def _configurations(robot, r: "Resampled") -> np.ndarray:
    """(n, nq) Pinocchio configurations of the resampled frames."""
    Qn = np.empty((len(r.t), robot.nq))
    cols = _joint_columns(robot)
    for i in range(len(r.t)):
        q = Qn[i]
        q[:3], q[3:7] = r.root_pos[i], r.root_rot[i]
        for c, (_, iq, nq, _) in enumerate(cols):
            if nq == 1:
                q[iq] = r.dof_pos[i, c]
            else:
                q[iq], q[iq + 1] = math.cos(r.dof_pos[i, c]), math.sin(r.dof_pos[i, c])
    return Qn


def export(motion, robot, fmt: str, out: str | Path, fps: float = 30.0, motion_path: str | Path | None = None) -> list[Path]:
    """Write ``motion`` (of ``robot``) in format ``fmt`` (one of :data:`FORMATS`) to ``out``;
    returns the files written (each written to a temporary name, then moved into place).

    Raises:
        InputError: an unknown format, a bad ``fps``, a Motion of another robot.
    """
    from .runs import write_atomic

    if fmt not in FORMATS:
        raise InputError("--format", "", f"expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if motion.robot != robot.name or motion.q.shape[1] != robot.nq:
        raise InputError(motion_path or "<motion>", "q", f"a motion of {robot.name} (nq {robot.nq}), got one of "
                                                          f"{motion.robot} (nq {motion.q.shape[1]})")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    r = resample(motion, robot, fps)
    src = _source(motion, motion_path)
    urdf_pos, urdf_rot = _urdf_root(robot, r)  # the URDF's own root link, for other tools
    if fmt == "csv":
        rows = np.column_stack([urdf_pos, urdf_rot, r.dof_pos])
        side = out.with_name(out.name + ".json")
        meta = {"format": CSV_FORMAT, "robot": robot.name, "urdf": motion.urdf, "fps": r.fps, "n_frames": len(r.t),
                "t0_s": float(r.t[0]),
                "columns": ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *r.joint_names],
                "units": "m for the root position, a unit quaternion (x, y, z, w) world <- the URDF's root link, rad for the joints",
                "source": src}
        write_atomic(out, lambda p: np.savetxt(p, rows, delimiter=",", fmt="%.12g"))
        write_atomic(side, lambda p: p.write_text(json.dumps(meta, indent=1) + "\n"))
        return [out, side]
    if fmt == "npz":
        arrays = dict(fps=np.asarray(r.fps), root_pos=urdf_pos, root_rot=urdf_rot, dof_pos=r.dof_pos,
                      dof_vel=r.dof_vel, joint_names=np.asarray(r.joint_names, dtype=str), contact=r.contact,
                      robot=np.asarray(robot.name), source=np.asarray(json.dumps(src)))
        if r.contact_wrench is not None:
            arrays["contact_wrench"] = r.contact_wrench
        if r.joint_torque is not None:
            arrays["joint_torque"] = r.joint_torque
        write_atomic(out, lambda p: _savez(p, arrays))
        return [out]
    from .sim.model import build_model, qpos_from_pinocchio

    sim = build_model(robot)
    xml = sim.spec.to_xml()
    Qn = _configurations(robot, r)
    qpos = np.array([qpos_from_pinocchio(sim, robot, q) for q in Qn])
    traj = out.with_name(out.name + ".qpos.npz")
    write_atomic(out, lambda p: p.write_text(xml))
    write_atomic(traj, lambda p: _savez(p, dict(fps=np.asarray(r.fps), time=r.t, qpos=qpos,
                                                 robot=np.asarray(robot.name), source=np.asarray(json.dumps(src)))))
    return [out, traj]


def _savez(path: Path, arrays: dict) -> None:
    with open(path, "wb") as fh:  # an open file: numpy adds no ".npz" to the temporary name
        np.savez(fh, **arrays)


def read_csv(path: str | Path) -> tuple[np.ndarray, dict]:
    """``(rows (n, 7 + nj), sidecar)`` of an exported CSV and its JSON sidecar.

    Raises:
        InputError: a missing or malformed file.
    """
    p = Path(path)
    side = p.with_name(p.name + ".json")
    try:
        meta = json.loads(side.read_text())
        rows = np.loadtxt(p, delimiter=",", ndmin=2)
    except FileNotFoundError as e:
        raise InputError(e.filename, "", "no such file") from None
    except (ValueError, json.JSONDecodeError) as e:
        raise InputError(p, "", f"expected an exported CSV and its JSON sidecar ({e})") from None
    if meta.get("format") != CSV_FORMAT or rows.shape[1] != len(meta.get("columns", ())):
        raise InputError(side, "columns", f"expected {CSV_FORMAT} naming the CSV's {rows.shape[1]} columns")
    return rows, meta
