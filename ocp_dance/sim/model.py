"""The MuJoCo model of a registry robot, built with ``mujoco.MjSpec`` from the Pinocchio model.

Pinocchio parsed the robot's URDF (the project's single source of model truth), so the
kinematic tree, joint axes and limits and the link inertias (fixed links merged into their
joint's body, as Pinocchio does) are taken from ``robot.model``, not re-parsed:

* one body per Pinocchio joint at its ``jointPlacements`` in the parent body, with the
  joint's inertia (mass, centre of mass, rotational inertia about it);
* the root is a free joint; every other joint is a hinge about its axis (Pinocchio's RX, RY,
  RZ or unaligned revolute joints), its range the URDF position limits;
* a floor plane and one box per sole of the robot TOML's sole size (``robot.sole_size``),
  its bottom face on the sole plane: the soles are the only geometries that collide, and only
  with the floor;
* one position servo per actuated joint (``kp``, ``kd`` per joint: default proportional to the
  mass the joint carries, ``robot.sim`` (:class:`~ocp_dance.simparams.SimParams`)), its force
  limited to the URDF effort limit;
* the floor is the robot's contact model (``robot.contact``,
  :class:`~ocp_dance.contact.ContactModel`), the one the Motion was planned on: sliding
  friction ``mu``, torsional friction ``mu r_yaw`` [m] (MuJoCo's torsional moment per newton
  of normal force, the plan's yaw limit), its rolling friction, solref/solimp and cone, on the
  floor and on the soles alike;
* MuJoCo's friction is soft: a loaded sole creeps a few millimetres per support phase under
  tangential load. The no-slip post-processing (``NOSLIP_ITERATIONS``) removes that numerical
  creep, so the slip reported is the friction cone's, not the solver's (measured on the G1
  default dance: the worst support phase slipped 6.3 mm without it, 3.7 mm with it).

>>> from ocp_dance.robots import load_robot
>>> sim = build_model(load_robot("talos"))  # doctest: +SKIP
>>> sim.model.nu == len(sim.joint_names)  # doctest: +SKIP
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SimModel", "SOLE_THICKNESS", "build_model", "floor_and_sole_geoms", "qpos_from_pinocchio"]

#: MuJoCo's no-slip solver iterations (see the module docstring).
NOSLIP_ITERATIONS = 20

#: [m] thickness of the sole boxes (their bottom face is the sole plane).
SOLE_THICKNESS = 0.01
#: [m] radius of the soles' point contacts (spheres whose lowest point is on the sole plane).
POINT_RADIUS = 0.004
#: [s] default simulation step.
TIMESTEP = 0.001


@dataclass
class SimModel:
    """A compiled MuJoCo model of a robot.

    Attributes:
        model: ``mujoco.MjModel``.
        joint_names: actuated joints, in actuator order (the Motion's / Pinocchio's order of
            ``robot.actuated_joints``).
        qpos_adr, dof_adr: (n,) addresses of those joints in ``qpos`` / ``qvel``.
        sole_geoms: (2,) geom ids of the [left, right] sole boxes (their poses; they do not
            collide); sole_side: {geom id: 0 | 1} of every point contact of the soles;
            floor_geom: the floor's.
        kp, kd: (n,) servo gains [N m/rad, N m s/rad]; effort: (n,) force limits [N m].
        contact: the floor's :class:`~ocp_dance.contact.ContactModel`.
        spec: the ``mujoco.MjSpec`` it was compiled from (``spec.to_xml()``: the scene as MJCF).
    """

    model: object
    joint_names: list[str]
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    sole_geoms: np.ndarray
    floor_geom: int
    kp: np.ndarray
    kd: np.ndarray
    effort: np.ndarray
    contact: object = None
    sole_side: dict = None
    spec: object = None


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    q = pin.Quaternion(R)
    return np.array([q.w, q.x, q.y, q.z])


def _hinge_axis(jm) -> np.ndarray:
    name = jm.shortname()
    axes = {"JointModelRX": [1.0, 0, 0], "JointModelRY": [0, 1.0, 0], "JointModelRZ": [0, 0, 1.0]}
    if name in axes:
        return np.array(axes[name])
    if name == "JointModelRevoluteUnaligned":
        return np.asarray(jm.extract().axis, float)
    raise ValueError(f"joint type {name} is not supported by the MuJoCo model (revolute joints only)")


def floor_and_sole_geoms(spec, worldbody, soles, contact) -> tuple[object, list[tuple[str, list[str]]]]:
    """Add the floor plane and, per sole, its box and grid of point contacts to ``spec``.

    Args:
        spec: ``mujoco.MjSpec`` (its friction cone is set from ``contact``).
        worldbody: the spec's world body.
        soles: per sole, (body, centre (3,) [m], rotation (3, 3)): the sole centre and frame in
            that body (the sole plane through the centre, its z axis out of the foot).
        contact: the :class:`~ocp_dance.contact.ContactModel`.

    Returns:
        the floor geom, and per sole (box name, point names).
    """
    import mujoco

    spec.option.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if contact.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL)
    floor = worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    floor.contype, floor.conaffinity = 1, 2
    floor.friction, floor.solref, floor.solimp = [contact.mu, 0.0, 0.0], list(contact.solref), list(contact.solimp)
    floor.condim = 3
    L, W = contact.sole_size
    out = []
    for i, (body, centre, R) in enumerate(soles):
        side = ("left", "right")[i]
        centre, R = np.asarray(centre, float), np.asarray(R, float)
        box = body.add_geom(name=f"{side}_sole", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[L / 2, W / 2, SOLE_THICKNESS / 2], pos=(centre + R[:, 2] * SOLE_THICKNESS / 2).tolist(),
                            quat=_quat_wxyz(R).tolist(), mass=0.0)
        box.contype, box.conaffinity = 0, 0
        names = []
        for j, (x, y) in enumerate(contact.sole_points()):
            g = body.add_geom(name=f"{side}_sole_point{j}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[POINT_RADIUS, 0, 0],
                              pos=(centre + R @ [x, y, POINT_RADIUS]).tolist(), mass=0.0)
            g.contype, g.conaffinity = 2, 1
            g.friction, g.solref, g.solimp = [contact.mu, 0.0, 0.0], list(contact.solref), list(contact.solimp)
            g.condim = 3
            names.append(g.name)
        out.append((box.name, names))
    return floor, out


def build_model(robot, timestep: float | None = None, kp: np.ndarray | None = None,
                kd: np.ndarray | None = None, contact=None) -> SimModel:
    """Build and compile the MuJoCo model of ``robot`` (see the module docstring).

    Args:
        robot: registry robot.
        timestep: [s] simulation step (default ``robot.sim.timestep_s``).
        kp, kd: (n,) servo gains per actuated joint; default ``robot.sim.servo_gains(m)``:
            ``kp = servo_kp_per_kg * m`` [N m/rad] (m: the mass of the joint's subtree plus, for
            leg joints, the whole robot's, which they carry), ``kd = 2 sqrt(kp *
            servo_kd_inertia)`` (critically damped on that inertia).
        contact: the floor's :class:`~ocp_dance.contact.ContactModel` (default
            ``robot.contact``; another one only on purpose, e.g. a slipperier floor).

    Raises:
        ValueError: a joint type the model cannot express.
        InputError: MuJoCo's compiler refuses the model (one line: the robot file, its message).
    """
    import mujoco

    pm = robot.model
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # joint ranges in radians (MJCF's default is degrees)
    params = robot.sim
    spec.option.timestep = float(params.timestep_s if timestep is None else timestep)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.noslip_iterations = int(params.noslip_iterations)
    cm = robot.contact if contact is None else contact
    cm.check_timestep(spec.option.timestep, robot.config_path)

    bodies = {0: spec.worldbody}
    total = float(sum(pm.inertias[j].mass for j in range(pm.njoints)))
    subtree = np.zeros(pm.njoints)
    for j in range(pm.njoints - 1, 0, -1):
        subtree[j] += pm.inertias[j].mass
        subtree[pm.parents[j]] += subtree[j]
    legs = set()
    for side in ("left", "right"):
        legs |= set(robot.leg_joints[side])
    names, qadr, dadr, gains = [], [], [], []
    for j in range(1, pm.njoints):
        M = pm.jointPlacements[j]
        parent = bodies[pm.parents[j]]
        body = parent.add_body(name=pm.names[j] + "_body", pos=M.translation.tolist(), quat=_quat_wxyz(M.rotation).tolist())
        I = pm.inertias[j]
        if I.mass > 0:
            body.mass = float(I.mass)
            body.ipos = np.asarray(I.lever, float).tolist()
            Ic = np.asarray(I.inertia, float)
            body.fullinertia = [Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]]
            body.explicitinertial = True
        jm = pm.joints[j]
        if jm.shortname() == "JointModelFreeFlyer":
            body.add_freejoint(name=pm.names[j])
        else:
            lo, hi = float(pm.lowerPositionLimit[jm.idx_q]), float(pm.upperPositionLimit[jm.idx_q])
            body.add_joint(name=pm.names[j], type=mujoco.mjtJoint.mjJNT_HINGE, axis=_hinge_axis(jm).tolist(),
                           range=[lo, hi], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                           armature=float(pm.armature[jm.idx_v]), damping=0.1)
            names.append(pm.names[j])
            carried = subtree[j] + (total if pm.names[j] in legs else 0.0)
            gains.append(params.servo_gains(carried))
        bodies[j] = body

    # the floor, and per sole its box (pose) and point contacts on the sole plane
    soles = []
    for i, frame in enumerate(robot.sole_frames):
        fr = pm.frames[pm.getFrameId(frame)]
        P = fr.placement
        soles.append((bodies[fr.parentJoint], P.translation + P.rotation @ np.asarray(robot.sole_offsets[i], float),
                      P.rotation))
    _floor, sole_names = floor_and_sole_geoms(spec, spec.worldbody, soles, cm)

    # actuated joints in the robot's (Motion's) order
    order = list(robot.actuated_joints)
    by_name = dict(zip(names, gains))
    kp_v = np.array([by_name[n][0] for n in order]) if kp is None else np.asarray(kp, float)
    kd_v = np.array([by_name[n][1] for n in order]) if kd is None else np.asarray(kd, float)
    effort = np.array([float(pm.effortLimit[pm.joints[pm.getJointId(n)].idx_v]) for n in order])
    for n, p_, d_, e in zip(order, kp_v, kd_v, effort):
        a = spec.add_actuator(name=n, target=n, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=float(p_), kv=float(d_))
        if e > 0:
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = [-e, e]
    try:
        model = spec.compile()
    except ValueError as e:  # MuJoCo's compiler: one line naming the robot file and the element
        from ..errors import InputError

        raise InputError(robot.config_path, "urdf", "MuJoCo cannot build the simulation model: "
                         + " ".join(str(e).split())) from None
    qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in order])
    dadr = np.array([model.jnt_dofadr[model.joint(n).id] for n in order])
    boxes = np.array([model.geom(b).id for b, _ in sole_names])
    side_of = {model.geom(n).id: i for i, (_, pts) in enumerate(sole_names) for n in pts}
    return SimModel(model, order, qadr, dadr, boxes, model.geom("floor").id, kp_v, kd_v, effort, cm, side_of, spec)


def qpos_from_pinocchio(sim: SimModel, robot, q: np.ndarray) -> np.ndarray:
    """MuJoCo ``qpos`` of a Pinocchio configuration q (nq,): the free joint's position and
    quaternion (Pinocchio x, y, z, w -> MuJoCo w, x, y, z), then the actuated joints."""
    m = sim.model
    qpos = np.zeros(m.nq)
    qpos[0:3] = q[0:3]
    qpos[3:7] = [q[6], q[3], q[4], q[5]]
    pm = robot.model
    for n, a in zip(sim.joint_names, sim.qpos_adr):
        qpos[a] = q[pm.joints[pm.getJointId(n)].idx_q]
    return qpos
