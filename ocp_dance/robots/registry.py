"""Robot registry: one TOML file per humanoid, loaded into a checked :class:`Robot`.

Adding a humanoid means adding one TOML file beside this module (or passing the path of a
TOML file anywhere else): the code names no joint or frame of any robot. See ``talos.toml``
for the documented format. Every key is checked when the robot is loaded; a wrong key,
type, frame or joint raises a one-line :class:`RobotConfigError` (or
:class:`~ocp_dance.errors.FrameNotFound`) naming the TOML file and the key.

Conventions: SI units (m, s, rad, kg); world z up, floor z = 0; configurations are
Pinocchio's ``[x y z qx qy qz qw, joints in model order]`` with a free-flyer root.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from ..contact import ContactModel
from ..errors import FrameNotFound, InputError, RobotNotFound
from ..simparams import SimParams
from ..resources import erd_path, erd_robots_dir
from .stance import StanceError, StanceSolver, StanceSpec, joint_axis, knee_straight_angle

CONFIG_DIR = Path(__file__).resolve().parent
SIDES = ("left", "right")

#: The dancer's anatomical angles that can drive an upper-body joint: name -> (axis, meaning).
#: Angles are right-hand rotations [rad] about the parent segment's axes in the upright
#: neutral pose (x forward, y left, z up; arms hanging, palms facing the thighs), the same
#: rule on both sides (not mirrored). The elbow is the exception: flexion >= 0, about -y.
#: ``{s}`` is ``left`` or ``right``.
ANATOMICAL_ANGLES: dict[str, tuple[tuple[float, float, float], str]] = {
    "torso_yaw": ((0, 0, 1), "chest about the vertical, relative to the pelvis"),
    "torso_pitch": ((0, 1, 0), "chest about the lateral axis (forward bend > 0)"),
    "torso_roll": ((1, 0, 0), "chest about the forward axis"),
    "neck_yaw": ((0, 0, 1), "head about the vertical, relative to the chest"),
    "neck_pitch": ((0, 1, 0), "head about the lateral axis (nod down > 0)"),
    "neck_roll": ((1, 0, 0), "head about the forward axis"),
    "{s}_shoulder_pitch": ((0, 1, 0), "upper arm about the chest's lateral axis (backward swing > 0)"),
    "{s}_shoulder_roll": ((1, 0, 0), "upper arm about the chest's forward axis"),
    "{s}_shoulder_azimuth": ((0, 0, 1), "arm about the chest's vertical axis, before roll (z-x-z shoulders)"),
    "{s}_shoulder_yaw": ((0, 0, 1), "upper arm about its own long axis (humeral rotation)"),
    "{s}_elbow": ((0, -1, 0), "elbow flexion (>= 0 bends the forearm forward)"),
    "{s}_wrist_yaw": ((0, 0, 1), "hand about the forearm's long axis (pronation/supination)"),
    "{s}_wrist_pitch": ((0, 1, 0), "hand about the forearm's lateral axis"),
    "{s}_wrist_roll": ((1, 0, 0), "hand about the forearm's forward axis"),
}


def anatomical_axis(angle: str) -> np.ndarray:
    """(3,) axis of an anatomical angle in the upright neutral pose (see ANATOMICAL_ANGLES)."""
    for side in SIDES:
        if angle.startswith(side + "_"):
            angle = "{s}" + angle[len(side) :]
    return np.asarray(ANATOMICAL_ANGLES[angle][0], float)


def _angle_names() -> set[str]:
    names = set()
    for k in ANATOMICAL_ANGLES:
        names |= {k.format(s=s) for s in SIDES} if "{s}" in k else {k}
    return names


class RobotConfigError(InputError):
    """A robot TOML file is invalid (one line: file, key, what was expected)."""


# --------------------------------------------------------------------------------------------
# Dataclasses
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExecutionParams:
    """The paper's execution parameters (Nakaoka et al. 2007, Table 2) for one robot.

    Attributes:
        h_h: [m] reference sole height for the horizontal impact reduction (eq. 9).
        h_v: [m] reference sole height for the vertical impact reduction (eqs. 7-8).
        v_v: [m/s] velocity threshold for the vertical impact reduction (eqs. 7-8).
        h_w: [m] default waist (root) height; also the standing posture's root height.
        h_s: [m] default stepping height (eq. 6).
        t_z: [s] time margin of the ZMP transition (eq. 11).
        t_p: [s] time threshold of centering the ZMP (eq. 12).
        theta_s: [rad] angle margin of the knee joints from the extended (singular) knee.
        dt: [s] discrete time step of the generation loop.
    """

    h_h: float
    h_v: float
    v_v: float
    h_w: float
    h_s: float
    t_z: float
    t_p: float
    theta_s: float
    dt: float

    #: TOML key of each field (theta_s is written in degrees).
    TOML_KEYS = {"theta_s": "theta_s_deg"}

    @classmethod
    def from_table(cls, table: Mapping[str, Any], source: object, where: str = "execution",
                   base: ExecutionParams | None = None) -> ExecutionParams:
        """Parse an ``[execution]`` table; with ``base``, keys are optional overrides.

        Args:
            table: the TOML table (keys ``h_h h_v v_v h_w h_s t_z t_p theta_s_deg dt``).
            source: file named in errors.
            where: dotted key of the table, named in errors.
            base: defaults for missing keys (a problem file overriding a robot's values).

        Raises:
            RobotConfigError: unknown, missing, non-numeric or non-positive value.
        """
        keys = {cls.TOML_KEYS.get(f.name, f.name): f.name for f in fields(cls)}
        _no_unknown(table, keys, source, where)
        values = {}
        for key, name in keys.items():
            if key not in table:
                if base is None:
                    raise RobotConfigError(source, f"{where}.{key}", "missing (a positive number)")
                values[name] = getattr(base, name)
                continue
            v = _number(table[key], source, f"{where}.{key}")
            if v <= 0:
                raise RobotConfigError(source, f"{where}.{key}", f"must be > 0, got {v}")
            values[name] = math.radians(v) if name == "theta_s" else v
        return cls(**values)


@dataclass(frozen=True)
class JointDrive:
    """How the dancer drives one upper-body joint: ``q = sign * angle + offset``.

    Attributes:
        angle: anatomical angle name (see ANATOMICAL_ANGLES).
        sign: +1 or -1.
        offset: [rad] joint value when the anatomical angle is zero.
    """

    angle: str
    sign: float
    offset: float


@dataclass
class Robot:
    """A humanoid of the registry: Pinocchio model plus everything the generators need.

    Index arrays index Pinocchio's configuration ``q`` (``*_q``, shape (nq,)) or velocity
    ``v`` (``*_v``, shape (nv,)); per-side arrays are ordered [left, right]. Legs list joints
    in chain order from the root to the foot.

    Attributes:
        name: registry name.
        config_path: the robot TOML file.
        urdf_path: absolute URDF path; ``urdf`` is the path as written in the TOML
            (relative to example-robot-data's ``robots/`` folder, or absolute).
        srdf_path: absolute SRDF path (collision pairs), or None.
        model: Pinocchio model with a free-flyer root.
        sole_frames: (left, right) sole frame names; sole_frame_ids their ids.
        sole_offsets: (2, 3) [m] sole centre in each sole frame.
        sole_size: (2,) [m] sole rectangle [length (x), width (y)] (``contact.sole_size``).
        contact: the floor-sole :class:`~ocp_dance.contact.ContactModel` (``[contact]``).
        sim: how MuJoCo executes it (:class:`~ocp_dance.simparams.SimParams`, ``[sim]``).
        leg_joints: {side: 6 joint names}; leg_q (2, 6), leg_v (2, 6) indices.
        knee_joints / ankle_joints: (left, right) names; knee_q, knee_v, ankle_q, ankle_v (2,).
        torso_yaw_joint: name; torso_yaw_q, torso_yaw_v indices.
        upper_body_joints: non-leg actuated joints (model order); upper_body_q, upper_body_v.
        upper_body_map: {joint: JointDrive} for joints driven by the dancer.
        upper_body_hold: joints held at their standing value.
        standing_upper_body: {joint: [rad]} standing pose of the upper body (others 0).
        execution: Table 2 parameters.
        actuated_joints: all non-root joints in model order; q_lower, q_upper (nq - 7,) [rad]
            and v_max (nv - 6,) [rad/s] are their URDF limits.
        mass: [kg] total mass.
        knee_straight: (2,) [rad] knee angles of the extended legs; knee_bend: +1 or -1, the
            knee's flexion direction (knee margin = knee_bend * (q_knee - knee_straight)).
        extended_waist_height: [m] root height standing on extended legs (same foot rules).
        leg_length: [m] hip joint centre (origin of the first leg joint) to sole centre, legs
            extended.
        foot_y: [m] lateral position of the left sole centre in the standing posture.
        feet_x: [m] sole x in the root frame when standing, or None (CoM above the soles).
    """

    name: str
    config_path: Path
    urdf: str
    urdf_path: Path
    srdf_path: Path | None
    model: pin.Model
    sole_frames: tuple[str, str]
    sole_frame_ids: tuple[int, int]
    sole_offsets: np.ndarray
    contact: ContactModel
    leg_joints: dict[str, tuple[str, ...]]
    leg_q: np.ndarray
    leg_v: np.ndarray
    knee_joints: tuple[str, str]
    knee_q: np.ndarray
    knee_v: np.ndarray
    ankle_joints: tuple[str, str]
    ankle_q: np.ndarray
    ankle_v: np.ndarray
    torso_yaw_joint: str
    torso_yaw_q: int
    torso_yaw_v: int
    upper_body_joints: tuple[str, ...]
    upper_body_q: np.ndarray
    upper_body_v: np.ndarray
    upper_body_map: dict[str, JointDrive]
    upper_body_hold: tuple[str, ...]
    standing_upper_body: dict[str, float]
    execution: ExecutionParams
    actuated_joints: tuple[str, ...]
    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    mass: float
    knee_straight: np.ndarray
    knee_bend: float
    extended_waist_height: float
    leg_length: float
    foot_y: float
    feet_x: float | None
    sim: SimParams = field(default_factory=SimParams)
    #: [rad] the URDF root frame's turn about z that makes x point where the robot faces
    #: (``root_yaw_deg``; :func:`turn_root` applied it to ``model``)
    root_yaw: float = 0.0
    #: the URDF link the loader made the root (``root_link``; :mod:`ocp_dance.robots.reroot`), or
    #: None for the URDF's own root
    root_link: str | None = None
    #: the re-rooted URDF text ``model`` was built from (:func:`rerooted_urdf`), None for the file
    urdf_xml: str | None = field(default=None, repr=False)
    #: the robot TOML's text as loaded (what a Motion carries, :func:`robot_spec`)
    toml_text: str = field(default="", repr=False)
    #: what the loader changed in the URDF's model (one line each: :func:`balance_inertias`)
    model_notes: tuple[str, ...] = ()
    _geometry: pin.GeometryModel | None = field(default=None, repr=False)
    _standing: dict[float, np.ndarray] = field(default_factory=dict, repr=False)
    _data: pin.Data | None = field(default=None, repr=False)

    # ---------------------------------------------------------------------------------------
    @property
    def sole_size(self) -> np.ndarray:
        """(2,) [m] sole rectangle [length (x), width (y)]: the contact model's."""
        return np.array(self.contact.sole_size)

    @property
    def geometry_model(self) -> pin.GeometryModel:
        """Collision GeometryModel (built on first use: loading the meshes takes ~0.1-1 s)."""
        if self._geometry is None:
            try:
                self._geometry = build_collision_model(self.model, self.urdf_path, self.root_yaw,
                                                       xml=self.urdf_xml)
            except ValueError as e:
                raise RobotConfigError(self.config_path, "urdf", f"{self.urdf_path}: {e}") from None
        return self._geometry

    @property
    def nq(self) -> int:
        """Configuration size."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Velocity size."""
        return self.model.nv

    def base_configuration(self) -> np.ndarray:
        """(nq,) neutral configuration with the standing upper-body pose, root at the origin."""
        q = pin.neutral(self.model)
        for j, v in self.standing_upper_body.items():
            q[self.model.joints[self.model.getJointId(j)].idx_q] = v
        return q

    def stance_solver(self) -> StanceSolver:
        """The robot's double-support stance solver (:mod:`ocp_dance.robots.stance`)."""
        spec = StanceSpec(self.model, self.sole_frame_ids, self.sole_offsets, self.leg_q, self.knee_q,
                          self.base_configuration(), self.foot_y, self.feet_x)
        return StanceSolver(spec)

    def standing_q(self, h_w: float | None = None) -> np.ndarray:
        """Standing posture (nq,), cached per height.

        Both sole centres on z = 0, soles flat and parallel to the world x axis at
        y = +/- ``foot_y``, root upright with zero yaw at height ``h_w`` (default
        ``execution.h_w``) above the floor in the sagittal plane y = 0, the CoM above the
        sole centres (or the soles at ``feet_x`` in the root frame), knees bent to reach the
        height, upper body at its standing pose. Solved by IK to a residual below 1e-10.

        Args:
            h_w: [m] root height; must be below ``extended_waist_height``.

        Raises:
            RobotConfigError: the height cannot be reached or violates joint limits.
        """
        h = float(self.execution.h_w if h_w is None else h_w)
        if h >= self.extended_waist_height:
            raise RobotConfigError(self.config_path, "execution.h_w",
                                   f"{h} m is not below the extended-leg waist height {self.extended_waist_height:.4f} m; "
                                   + self.height_advice())
        if h not in self._standing:
            solver = self.stance_solver()
            try:
                x, _ = solver.height_stance(h, self.knee_straight, self.knee_bend)
            except StanceError as e:
                raise RobotConfigError(self.config_path, "execution.h_w",
                                       f"no standing posture at {h} m: {e}; {self.height_advice()}") from None
            q = solver.configuration(x)
            bad = [n for n, lo, v, hi in zip(self.actuated_joints, self.q_lower, q[7:], self.q_upper)
                   if not lo - 1e-9 <= v <= hi + 1e-9]
            if bad:
                raise RobotConfigError(self.config_path, "execution.h_w",
                                       f"standing posture at {h} m violates the limits of {', '.join(bad)}; "
                                       + self.height_advice())
            self._standing[h] = q
        return self._standing[h].copy()

    def height_advice(self) -> str:
        """The standing heights this robot can hold, in words (:mod:`ocp_dance.robots.feasible`)."""
        from .feasible import describe_ranges, height_ranges

        return describe_ranges(height_ranges(self))

    def sole_placement(self, q: np.ndarray, side: str, data: pin.Data | None = None) -> pin.SE3:
        """World placement of a sole centre (sole frame placement times the sole offset).

        Args:
            q: (nq,) configuration.
            side: ``"left"`` or ``"right"``.
            data: Pinocchio data to use (default: one kept by the robot; not thread-safe).
        """
        i = SIDES.index(side)
        if data is None:
            if self._data is None:
                self._data = self.model.createData()
            data = self._data
        pin.forwardKinematics(self.model, data, q)
        return pin.updateFramePlacement(self.model, data, self.sole_frame_ids[i]) * pin.SE3(
            np.eye(3), self.sole_offsets[i])

    def sole_point_jacobians(self, data: pin.Data, side: int, points) -> tuple[np.ndarray, np.ndarray]:
        """World-axes Jacobians at points of sole ``side`` (0 left, 1 right): ``points`` (k, 3) [m]
        in the sole frame from the sole centre (the sole offset added). ``data`` must hold the
        configuration's joint Jacobians and frame placements (``pin.computeJointJacobians``,
        ``pin.updateFramePlacements``). Returns ``(Jp (3 k, nv), Jw (3, nv))``: the points' linear
        velocity rows and the sole's angular velocity rows."""
        fid = self.sole_frame_ids[side]
        J6 = pin.getFrameJacobian(self.model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        R = data.oMf[fid].rotation
        off = np.asarray(self.sole_offsets[side], float)
        Jp = np.vstack([J6[:3] - pin.skew(R @ (off + np.asarray(p, float))) @ J6[3:] for p in points])
        return Jp, J6[3:].copy()

    def leg_sides(self) -> dict[int, str]:
        """Joint id -> ``"left"`` / ``"right"`` for every joint of a leg (its chain and what hangs
        below its first joint)."""
        out = {}
        for s in SIDES:
            first = self.model.getJointId(self.leg_joints[s][0])
            out.update({j: s for j in range(1, self.model.njoints) if first in self.model.supports[j]})
        return out

    def knee_margin(self, q: np.ndarray) -> np.ndarray:
        """(2,) [rad] knee flexion from the extended knee [left, right] (fault if < theta_s)."""
        return self.knee_bend * (np.asarray(q)[self.knee_q] - self.knee_straight)

    def describe(self) -> str:
        """One summary line (``ocp-dance robots``)."""
        sx, sy = self.sole_size
        return (f"{self.name:<8} {self.urdf}  nq={self.nq} nv={self.nv}  mass={self.mass:.1f} kg  "
                f"leg={self.leg_length:.3f} m  extended waist={self.extended_waist_height:.3f} m  "
                f"h_w={self.execution.h_w:.3f} m  sole={sx:.3f}x{sy:.3f} m")


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def list_robots() -> list[str]:
    """Names of the registry's robots (the TOML files beside this module), sorted."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))


def package_dirs() -> list[str]:
    """Folders that resolve ``package://`` mesh URIs of example-robot-data URDFs."""
    r = erd_robots_dir()
    return [str(r.parent.parent), str(r.parent), str(r)]


#: how a Collada file's declared up axis turns its vertices into the URDF's z-up link frame
#: (the ROS convention, as RViz and Gazebo read them; Pinocchio's mesh loader keeps the file's raw
#: coordinates whatever the file declares)
_COLLADA_UP = {"Z_UP": np.eye(3), "Y_UP": pin.rpy.rpyToMatrix(np.pi / 2, 0.0, 0.0),
               "X_UP": pin.rpy.rpyToMatrix(0.0, -np.pi / 2, 0.0)}


def collada_up(mesh_path: str) -> np.ndarray:
    """(3, 3) rotation from a mesh file's own axes to its link's, by the Collada ``<up_axis>`` it
    declares (identity for Z_UP, for other formats and for files that cannot be read)."""
    if not str(mesh_path).lower().endswith(".dae"):
        return np.eye(3)
    try:
        with open(mesh_path, "rb") as fh:
            head = fh.read(65536).decode("utf-8", "replace")
    except OSError:
        return np.eye(3)
    i = head.find("<up_axis>")
    up = head[i + 9:head.find("</up_axis>", i)].strip() if i >= 0 else "Y_UP"  # Collada's default: Y_UP
    return _COLLADA_UP.get(up, np.eye(3))


def add_turned_frame(model: pin.Model, frame: str, rpy) -> str:
    """Add to ``model`` a frame turned by ``rpy`` [rad] (roll, pitch, yaw: URDF's convention) from
    ``frame``, at its origin on the same body, named ``frame + SOLE_SUFFIX``; returns the name. A
    sole frame whose URDF frame is not laid along the foot (``feet.<side>.rpy``).

    Raises:
        ValueError: ``frame`` is not in the model, or the new name is taken.
    """
    if not model.existFrame(frame):
        raise ValueError(f"frame {frame!r} not in the URDF")
    name = frame + SOLE_SUFFIX
    if model.existFrame(name):
        raise ValueError(f"frame {name!r} is already in the URDF")
    fid = model.getFrameId(frame)
    f = model.frames[fid]
    R = pin.rpy.rpyToMatrix(*[float(v) for v in rpy])
    model.addFrame(pin.Frame(name, f.parentJoint, fid, f.placement * pin.SE3(R, np.zeros(3)), pin.FrameType.OP_FRAME),
                   False)
    return name


#: the name of a turned sole frame: its URDF frame's name followed by this (:func:`add_turned_frame`)
SOLE_SUFFIX = "#sole"


#: [rad] the position limits a continuous (unbounded) URDF joint gets (:func:`urdf_model`)
CONTINUOUS_LIMIT = math.pi


def _quiet_urdf_parse(build):
    """``build()`` with the process's standard error caught: urdfdom, under Pinocchio, prints its
    complaints there itself, several lines each. Returns what ``build`` returns (what was printed
    printed again); on failure raises one ValueError line: Pinocchio's message and the parser's
    last complaints (without their source-file locations)."""
    import os
    import sys
    import tempfile

    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            out, err = build(), None
        except Exception as e:  # noqa: BLE001 - Pinocchio raises bare RuntimeError/ValueError
            out, err = None, e
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        said = tmp.read().decode("utf-8", "replace")
    if err is None:
        if said:
            sys.stderr.write(said)
        return out
    lines = [" ".join(x.split()[1:]) for x in said.splitlines() if x.strip().startswith("Error:")]
    why = (str(err).strip().splitlines() or [type(err).__name__])[0]
    lines = list(dict.fromkeys(lines))
    if lines:  # the last ones: where the parser gave up
        why += " (" + (f"{len(lines) - 3} more, then: " if len(lines) > 3 else "") + "; ".join(lines[-3:]) + ")"
    raise ValueError(why) from None


def rerooted_urdf(urdf_path: str | Path, root_link: str | None) -> str | None:
    """The URDF's text re-rooted at ``root_link`` (:func:`ocp_dance.robots.reroot.reroot_urdf`),
    or None to read the file as it is (``root_link`` None or already the root): what
    :func:`urdf_model` and :func:`build_collision_model` take as ``xml``.

    Raises:
        ValueError: (one line) ``root_link`` is not a link of the URDF, or cannot be the root.
    """
    if root_link is None:
        return None
    from .reroot import reroot_urdf, urdf_root_link

    return None if urdf_root_link(urdf_path) == root_link else reroot_urdf(urdf_path, root_link)


def urdf_model(urdf_path: str | Path, xml: str | None = None) -> tuple[pin.Model, list[str]]:
    """The Pinocchio model of a URDF with a free-flyer root, each continuous joint made revolute;
    with ``xml``, of that text of the URDF (its re-rooted text, :func:`rerooted_urdf`).

    Pinocchio gives a continuous joint two configuration variables (cos, sin) and one velocity;
    the robot's configuration layout (one value per joint after the root) takes one each, so such
    a joint becomes a revolute joint about the same axis with limits +/- CONTINUOUS_LIMIT, its
    effort and velocity limits, inertia, frames and ids unchanged (a continuous wrist or head turns
    at most half a turn either way: enough to dance). Returns (model, one note per joint changed).

    Raises:
        ValueError: (one line) a URDF Pinocchio cannot read, with what its URDF parser said.
    """
    if xml is None:
        model = _quiet_urdf_parse(lambda: pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer()))
    else:
        model = _quiet_urdf_parse(lambda: pin.buildModelFromXML(xml, pin.JointModelFreeFlyer()))
    kinds = {"JointModelRUBX": pin.JointModelRX, "JointModelRUBY": pin.JointModelRY, "JointModelRUBZ": pin.JointModelRZ}
    unbounded = [j for j in range(2, model.njoints) if model.joints[j].nq == 2 and model.joints[j].nv == 1
                 and (model.joints[j].shortname() in kinds or "RevoluteUnbounded" in model.joints[j].shortname())]
    if not unbounded:
        return model, []
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    new = pin.Model()
    new.name = model.name
    for j in range(1, model.njoints):
        jm = model.joints[j]
        iq, iv = slice(jm.idx_q, jm.idx_q + jm.nq), slice(jm.idx_v, jm.idx_v + jm.nv)
        lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        if j in unbounded:
            name = jm.shortname()
            if name in kinds:
                jm = kinds[name]()
            else:  # the axis in the joint frame: its local Jacobian's angular part
                jm = pin.JointModelRevoluteUnaligned(pin.getJointJacobian(model, data, j, pin.LOCAL)[3:, jm.idx_v])
            lo, hi = np.array([-CONTINUOUS_LIMIT]), np.array([CONTINUOUS_LIMIT])
        jid = new.addJoint(model.parents[j], jm, model.jointPlacements[j], model.names[j], model.effortLimit[iv],
                           model.velocityLimit[iv], lo, hi)
        new.appendBodyToJoint(jid, model.inertias[j], pin.SE3.Identity())
        nv = slice(new.joints[jid].idx_v, new.joints[jid].idx_v + new.joints[jid].nv)
        for attr in ("armature", "friction", "damping", "rotorInertia", "rotorGearRatio"):
            getattr(new, attr)[nv] = getattr(model, attr)[iv]
    for f in list(model.frames)[1:]:
        new.addFrame(pin.Frame(f), False)
    new.gravity = model.gravity
    names = ", ".join(model.names[j] for j in unbounded)
    return new, [f"{urdf_path}: continuous joint(s) {names} made revolute with limits +/- {CONTINUOUS_LIMIT:.4f} rad "
                 "(one configuration value per joint)"]


def reduced_model(model: pin.Model, lock: list[int], q_ref: np.ndarray) -> pin.Model:
    """``pin.buildReducedModel(model, lock, q_ref)``, also for models in which two frames share a
    name (a URDF joint named like a link, Booster T1's ``Waist``): the reduction looks frames up by
    name and refuses such a name, so the non-joint frames of a shared name are renamed in a copy of
    the model for the reduction and get their names back in the reduced model."""
    count: dict[str, int] = {}
    for f in model.frames:
        count[f.name] = count.get(f.name, 0) + 1
    shared = {n for n, c in count.items() if c > 1}
    if not shared:
        return pin.buildReducedModel(model, lock, np.asarray(q_ref, dtype=float))
    model = model.copy()
    back = {}
    for k, f in enumerate(model.frames):
        if f.name in shared and f.type != pin.FrameType.JOINT:
            back[f"{f.name}#frame{k}"] = f.name
            f.name = f"{f.name}#frame{k}"
    red = pin.buildReducedModel(model, lock, np.asarray(q_ref, dtype=float))
    for f in red.frames:
        if f.name in back:
            f.name = back[f.name]
    return red


def turn_root(model: pin.Model, yaw: float) -> None:
    """Turn the free-flyer root's frame by ``yaw`` [rad] about its z axis, in place: the root's
    children, its body's inertia and its frames are re-expressed in the turned frame, so every
    body stays where it was and only the root's own axes change (a URDF whose root frame faces
    backward: ``yaw = pi`` makes x point where the robot faces)."""
    if yaw == 0.0:
        return
    Zi = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), np.zeros(3)).inverse()
    for j in range(2, model.njoints):
        if model.parents[j] == 1:
            model.jointPlacements[j] = Zi * model.jointPlacements[j]
    model.inertias[1] = model.inertias[1].se3Action(Zi)
    for f in model.frames:
        if f.parentJoint == 1:
            f.placement = Zi * f.placement


def _adapt_geometry(geom: pin.GeometryModel, root_yaw: float) -> pin.GeometryModel:
    Zi = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, root_yaw), np.zeros(3)).inverse()
    for go in geom.geometryObjects:
        C = collada_up(go.meshPath)
        if not np.array_equal(C, np.eye(3)):
            go.placement = go.placement * pin.SE3(C, np.zeros(3))
        if root_yaw != 0.0 and go.parentJoint == 1:
            go.placement = Zi * go.placement
    return geom


def has_collision_geometry(urdf_path: str | Path) -> bool:
    """Whether any link of the URDF has a ``<collision>`` element."""
    import xml.etree.ElementTree as ET

    return any(link.find("collision") is not None for link in ET.parse(urdf_path).getroot().findall("link"))


def build_collision_model(model: pin.Model, urdf_path: Path, root_yaw: float = 0.0,
                          kind: pin.GeometryType = pin.GeometryType.COLLISION,
                          xml: str | None = None) -> pin.GeometryModel:
    """Collision (or ``kind``) GeometryModel of ``urdf_path`` for ``model`` (meshes become coal
    BVHs), with each Collada mesh turned by its declared up axis (:func:`collada_up`) and, for a
    model whose root was turned by ``root_yaw`` [rad] (:func:`turn_root`), the root's geometry
    turned with it. Mesh paths resolve in example-robot-data's folders, then in the URDF's own
    folder and each folder above it, nearest first (a relative ``meshes/x.stl`` beside the URDF;
    ``package://NAME/...`` in the folder holding NAME, wherever the package was unpacked), then
    in ``ROS_PACKAGE_PATH`` (Pinocchio's own rule). ``xml``: the text ``model`` was built from
    (the re-rooted URDF, :func:`rerooted_urdf`). A URDF without any ``<collision>`` element gets its
    ``<visual>`` geometry as collision geometry (:func:`has_collision_geometry` tells).

    Raises:
        ValueError: (one line) a mesh that is not found or cannot be read.
    """
    here = Path(urdf_path).resolve().parent
    dirs = package_dirs() + [str(d) for d in (here, *here.parents)]
    try:
        if kind == pin.GeometryType.COLLISION and not has_collision_geometry(urdf_path):
            kind = pin.GeometryType.VISUAL
        if xml is None:
            geom = pin.buildGeomFromUrdf(model, str(urdf_path), kind, package_dirs=dirs)
        else:
            geom = pin.buildGeomFromUrdfString(model, xml, kind, package_dirs=dirs)
    except Exception as e:  # noqa: BLE001 - Pinocchio raises bare ValueError/RuntimeError
        lines = str(e).strip().splitlines() or [type(e).__name__]
        raise ValueError(f"its {str(kind).rsplit('.', 1)[-1].lower()} geometry cannot be loaded: {lines[0].rstrip('.')} (mesh "
                         "paths are searched beside the URDF and in every folder above it, in example-robot-data "
                         "and in ROS_PACKAGE_PATH)") from None
    return _adapt_geometry(geom, root_yaw)


_CACHE: dict[tuple[str, float], Robot] = {}


def load_robot(name_or_path: str | Path, cache: bool = True) -> Robot:
    """Load a robot by registry name or from a robot TOML file.

    Args:
        name_or_path: a name of :func:`list_robots`, or the path of a ``.toml`` file.
        cache: reuse a robot already loaded from the same unchanged file.

    Raises:
        RobotNotFound: the name is not in the registry (the message lists the known ones).
        RobotConfigError, FrameNotFound: the TOML file is invalid.
    """
    s = str(name_or_path)
    if s.endswith(".toml") or Path(s).is_file():
        path = Path(s).expanduser().resolve()
        if not path.is_file():
            raise RobotConfigError(path, "", "file not found")
    else:
        path = CONFIG_DIR / f"{s}.toml"
        if not path.is_file():
            raise RobotNotFound(s, list_robots())
    key = (str(path), path.stat().st_mtime)
    if cache and key in _CACHE:
        return _CACHE[key]
    robot = _build(path)
    if cache:
        _CACHE[key] = robot
    return robot


def robot_spec(robot: Robot) -> dict[str, Any]:
    """What a Motion carries to find ``robot`` again anywhere (:func:`robot_from_spec`): the
    registry name, the robot TOML's path and text, and the parameters a problem may have
    overridden (``execution``, with theta_s in radians, and the ``contact`` model)."""
    return {"name": robot.name, "config_path": str(robot.config_path), "toml": robot.toml_text,
            "execution": dict(vars(robot.execution)), "contact": robot.contact.as_dict(), "sim": dict(vars(robot.sim))}


def robot_from_spec(spec: Mapping[str, Any], source: object = "motion") -> Robot:
    """The robot of a Motion's ``robot_json`` (:func:`robot_spec`): the registry robot or the
    TOML file it was loaded from if its text is unchanged, else the stored text itself (its
    relative URDF/SRDF paths resolved against the original folder); then the stored execution
    parameters and contact model.

    Raises:
        RobotConfigError: the spec is incomplete or its TOML no longer loads.
    """
    import dataclasses
    import hashlib

    for key in ("name", "config_path", "toml", "execution", "contact"):
        if key not in spec:
            raise RobotConfigError(source, f"robot_json.{key}", "missing")
    name, text, cfg = str(spec["name"]), str(spec["toml"]), Path(str(spec["config_path"]))
    reg = CONFIG_DIR / f"{name}.toml"
    if reg.is_file() and reg.read_text() == text:
        robot = load_robot(reg)
    elif cfg.is_file() and cfg.read_text() == text:
        robot = load_robot(cfg)
    else:
        digest = hashlib.sha256(text.encode()).hexdigest()[:16]
        key = (f"<{digest}>", 0.0)
        if key not in _CACHE:
            _CACHE[key] = _build(cfg, text=text)
        robot = _CACHE[key]
    try:
        execution = ExecutionParams(**{f.name: float(spec["execution"][f.name]) for f in fields(ExecutionParams)})
        contact = ContactModel.from_dict(spec["contact"], source, "robot_json.contact")
        sim = SimParams.from_table(spec.get("sim", {}), source, "robot_json.sim")
    except (KeyError, TypeError, ValueError) as e:
        raise RobotConfigError(source, "robot_json", f"expected execution parameters and a contact model ({e})") from None
    except InputError as e:
        raise RobotConfigError(source, e.field, e.expected) from None
    if execution == robot.execution and contact == robot.contact and sim == robot.sim:
        return robot
    return dataclasses.replace(robot, execution=execution, contact=contact, sim=sim, _standing={}, _data=None)


def load_motion_robot(motion) -> Robot:
    """The robot a Motion was planned for: from its ``robot_spec`` (the TOML it carries, its
    execution parameters and contact model), or by its registry name for older files."""
    if getattr(motion, "robot_spec", None):
        return robot_from_spec(motion.robot_spec, f"motion of robot {motion.robot!r}")
    return load_robot(motion.robot)


def describe_robots() -> list[str]:
    """One summary line per registry robot: name, URDF, nq/nv, mass, leg length, h_w, sole."""
    return [load_robot(n).describe() for n in list_robots()]


# --------------------------------------------------------------------------------------------
# TOML checking helpers
# --------------------------------------------------------------------------------------------


def _no_unknown(table: Mapping[str, Any], allowed: Any, source: object, where: str) -> None:
    for k in table:
        if k not in allowed:
            raise RobotConfigError(source, f"{where}.{k}" if where else k,
                                   f"unknown key; expected one of: {', '.join(sorted(allowed))}")


def _get(table: Mapping[str, Any], key: str, source: object, where: str, required: bool = True) -> Any:
    if key not in table:
        if required:
            raise RobotConfigError(source, f"{where}.{key}" if where else key, "missing")
        return None
    return table[key]


def _number(v: Any, source: object, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RobotConfigError(source, key, f"expected a number, got {v!r}")
    return float(v)


def _string(v: Any, source: object, key: str) -> str:
    if not isinstance(v, str) or not v:
        raise RobotConfigError(source, key, f"expected a non-empty string, got {v!r}")
    return v


def _table(v: Any, source: object, key: str) -> Mapping[str, Any]:
    if not isinstance(v, dict):
        raise RobotConfigError(source, key, f"expected a table, got {v!r}")
    return v


def _strings(v: Any, source: object, key: str, n: int | None = None) -> list[str]:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v) or (n is not None and len(v) != n):
        what = f"a list of {n} strings" if n is not None else "a list of strings"
        raise RobotConfigError(source, key, f"expected {what}, got {v!r}")
    return list(v)


def _vector(v: Any, source: object, key: str, n: int) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise RobotConfigError(source, key, f"expected a list of {n} numbers, got {v!r}")
    return np.array([_number(x, source, key) for x in v])


# --------------------------------------------------------------------------------------------
# Building a Robot from its TOML
# --------------------------------------------------------------------------------------------

TOP_KEYS = {"name", "urdf", "srdf", "root_link", "root_yaw_deg", "feet", "joints", "standing", "execution", "upper_body_map", "contact", "sim",
            "actuators"}

#: [kg m^2] reflected rotor inertia of a joint the robot TOML gives no data for
#: (``[actuators].armature_default``): the order of a small geared servo's, and the constant the
#: simulator used for every joint before the robot TOML carried it.
DEFAULT_ARMATURE = 0.01
#: [m] the radius of the ball whose inertia a body of zero inertia gets (:func:`balance_inertias`)
POINT_BODY_RADIUS_M = 0.01


def _build(path: Path, text: str | None = None) -> Robot:
    """The Robot of the TOML file ``path`` (or of ``text``, read as if it were that file)."""
    text = path.read_text() if text is None else text
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RobotConfigError(path, "", f"not valid TOML: {e}") from None
    src = path
    _no_unknown(raw, TOP_KEYS, src, "")
    name = _string(raw.get("name", path.stem), src, "name")

    urdf = _string(_get(raw, "urdf", src, ""), src, "urdf")
    urdf_path = _resolve(urdf, path)
    if not urdf_path.is_file():
        raise RobotConfigError(src, "urdf", f"file not found: {urdf_path}")
    srdf_path = None
    if "srdf" in raw:
        srdf_path = _resolve(_string(raw["srdf"], src, "srdf"), path)
        if not srdf_path.is_file():
            raise RobotConfigError(src, "srdf", f"file not found: {srdf_path}")
    root_link = _string(raw["root_link"], src, "root_link") if "root_link" in raw else None
    try:
        xml = rerooted_urdf(urdf_path, root_link)
    except Exception as e:  # noqa: BLE001 - ValueError, or the XML parser's own error
        raise RobotConfigError(src, "root_link", str(e).splitlines()[0]) from None
    try:
        model, continuous = urdf_model(urdf_path, xml)
    except Exception as e:  # noqa: BLE001 - Pinocchio raises bare RuntimeError/ValueError
        raise RobotConfigError(src, "urdf", f"Pinocchio cannot load it: {str(e).splitlines()[0]}") from None

    root_yaw = math.radians(_number(raw.get("root_yaw_deg", 0.0), src, "root_yaw_deg"))
    turn_root(model, root_yaw)
    joint_names = list(model.names)[2:]
    frame_names = [f.name for f in model.frames]
    model.armature[:] = _armature(raw, model, joint_names, srdf_path, src)
    model_notes = continuous + balance_inertias(model, f"{src}: urdf")

    def joint_id(jname: str, key: str) -> int:
        if not model.existJointName(jname) or jname not in joint_names:
            raise RobotConfigError(src, key, f"joint {jname!r} not in the URDF; joints: {_shown(joint_names)}")
        jid = model.getJointId(jname)
        if model.joints[jid].nq != 1 or model.joints[jid].nv != 1:
            raise RobotConfigError(src, key, f"joint {jname!r} is not a one-dof joint")
        return jid

    # --- [feet]
    feet = _table(_get(raw, "feet", src, ""), src, "feet")
    _no_unknown(feet, {"left", "right", "sole_size"}, src, "feet")
    sole_size = _vector(_get(feet, "sole_size", src, "feet"), src, "feet.sole_size", 2)
    if np.any(sole_size <= 0):
        raise RobotConfigError(src, "feet.sole_size", f"must be positive, got {sole_size.tolist()}")
    sole_frames, sole_ids, offsets = [], [], []
    for side in SIDES:
        t = _table(_get(feet, side, src, "feet"), src, f"feet.{side}")
        _no_unknown(t, {"frame", "sole_offset", "rpy"}, src, f"feet.{side}")
        fr = _string(_get(t, "frame", src, f"feet.{side}"), src, f"feet.{side}.frame")
        if not model.existFrame(fr):
            raise FrameNotFound(f"{src}: feet.{side}.frame", fr, frame_names)
        if "rpy" in t:  # the sole's axes turned from the frame's: a frame of their own
            try:
                fr = add_turned_frame(model, fr, _vector(t["rpy"], src, f"feet.{side}.rpy", 3))
            except ValueError as e:
                raise RobotConfigError(src, f"feet.{side}.rpy", str(e)) from None
        sole_frames.append(fr)
        sole_ids.append(model.getFrameId(fr))
        offsets.append(_vector(_get(t, "sole_offset", src, f"feet.{side}"), src, f"feet.{side}.sole_offset", 3))
    try:
        contact = ContactModel.from_table(_table(raw.get("contact", {}), src, "contact"), src, "contact",
                                          base=ContactModel(sole_size=tuple(sole_size)))
        sim = SimParams.from_table(_table(raw.get("sim", {}), src, "sim"), src, "sim")
        contact.check_timestep(sim.timestep_s, src)
    except InputError as e:
        raise RobotConfigError(src, e.field, e.expected) from None

    # --- [joints]
    jt = _table(_get(raw, "joints", src, ""), src, "joints")
    _no_unknown(jt, {"left", "right", "torso_yaw", "upper_body"}, src, "joints")
    legs: dict[str, tuple[str, ...]] = {}
    knees, ankles = [], []
    for i, side in enumerate(SIDES):
        t = _table(_get(jt, side, src, "joints"), src, f"joints.{side}")
        _no_unknown(t, {"leg", "knee", "ankle"}, src, f"joints.{side}")
        leg = _strings(_get(t, "leg", src, f"joints.{side}"), src, f"joints.{side}.leg", 6)
        ids = [joint_id(j, f"joints.{side}.leg") for j in leg]
        chain = [j for j in model.supports[model.frames[sole_ids[i]].parentJoint] if j > 1]
        if ids != chain:
            raise RobotConfigError(src, f"joints.{side}.leg",
                                   f"must be the chain from the root to {sole_frames[i]!r} in order: "
                                   f"{', '.join(model.names[j] for j in chain)}")
        legs[side] = tuple(leg)
        for key, store in (("knee", knees), ("ankle", ankles)):
            jn = _string(_get(t, key, src, f"joints.{side}"), src, f"joints.{side}.{key}")
            joint_id(jn, f"joints.{side}.{key}")
            if jn not in leg:
                raise RobotConfigError(src, f"joints.{side}.{key}", f"{jn!r} is not in joints.{side}.leg")
            store.append(jn)
        if leg.index(ankles[-1]) <= leg.index(knees[-1]):
            raise RobotConfigError(src, f"joints.{side}.ankle", "must come after the knee in the leg chain")
    torso_yaw = _string(_get(jt, "torso_yaw", src, "joints"), src, "joints.torso_yaw")
    tid = joint_id(torso_yaw, "joints.torso_yaw")
    upper = _strings(_get(jt, "upper_body", src, "joints"), src, "joints.upper_body")
    for j in upper:
        joint_id(j, "joints.upper_body")
    leg_set = set(legs["left"]) | set(legs["right"])
    if leg_set & set(upper):
        raise RobotConfigError(src, "joints.upper_body", f"lists leg joints: {', '.join(sorted(leg_set & set(upper)))}")
    missing = [j for j in joint_names if j not in leg_set and j not in upper]
    if missing:
        raise RobotConfigError(src, "joints.upper_body", f"must list every non-leg joint; missing: {', '.join(missing)}")
    if len(set(upper)) != len(upper):
        raise RobotConfigError(src, "joints.upper_body", "lists a joint twice")
    if torso_yaw not in upper:
        raise RobotConfigError(src, "joints.torso_yaw", f"{torso_yaw!r} is not in joints.upper_body")
    q0 = pin.neutral(model)
    axis = joint_axis(model, tid, q0, world=True)
    if abs(axis[2]) < 0.99:
        raise RobotConfigError(src, "joints.torso_yaw", f"{torso_yaw!r} axis {np.round(axis, 3).tolist()} is not vertical")
    upper = [j for j in joint_names if j in upper]  # model order

    # --- [execution]
    execution = ExecutionParams.from_table(_table(_get(raw, "execution", src, ""), src, "execution"), src)

    # --- [standing]
    st = _table(_get(raw, "standing", src, ""), src, "standing")
    _no_unknown(st, {"foot_y", "feet_x", "upper_body"}, src, "standing")
    pose_raw = _table(st.get("upper_body", {}), src, "standing.upper_body")
    pose = {}
    for j, v in pose_raw.items():
        joint_id(j, f"standing.upper_body.{j}")
        if j not in upper:
            raise RobotConfigError(src, f"standing.upper_body.{j}", "not an upper-body joint")
        pose[j] = _number(v, src, f"standing.upper_body.{j}")
    foot_y_raw = st.get("foot_y", "neutral")
    feet_x_raw = st.get("feet_x", "com")
    if feet_x_raw == "com":
        feet_x = None
    else:
        if isinstance(feet_x_raw, str):
            raise RobotConfigError(src, "standing.feet_x", f"expected \"com\" or a number [m], got {feet_x_raw!r}")
        feet_x = _number(feet_x_raw, src, "standing.feet_x")

    # --- [upper_body_map]
    um = _table(_get(raw, "upper_body_map", src, ""), src, "upper_body_map")
    _no_unknown(um, {"drive", "hold"}, src, "upper_body_map")
    hold = _strings(um.get("hold", []), src, "upper_body_map.hold")
    drive_raw = _table(um.get("drive", {}), src, "upper_body_map.drive")
    names_ok = _angle_names()
    drive: dict[str, JointDrive] = {}
    for j, spec in drive_raw.items():
        key = f"upper_body_map.drive.{j}"
        joint_id(j, key)
        if j not in upper:
            raise RobotConfigError(src, key, "not an upper-body joint")
        spec = _table(spec, src, key)
        _no_unknown(spec, {"angle", "sign", "offset"}, src, key)
        angle = _string(_get(spec, "angle", src, key), src, f"{key}.angle")
        if angle not in names_ok:
            raise RobotConfigError(src, f"{key}.angle", f"unknown anatomical angle {angle!r}; known: {', '.join(sorted(names_ok))}")
        sign = _number(spec.get("sign", 1), src, f"{key}.sign")
        if sign not in (1.0, -1.0):
            raise RobotConfigError(src, f"{key}.sign", f"expected 1 or -1, got {sign}")
        drive[j] = JointDrive(angle, sign, _number(spec.get("offset", 0.0), src, f"{key}.offset"))
    for j in hold:
        joint_id(j, "upper_body_map.hold")
        if j in drive:
            raise RobotConfigError(src, "upper_body_map.hold", f"{j!r} is also in upper_body_map.drive")
    unmapped = [j for j in upper if j not in drive and j not in hold]
    if unmapped:
        raise RobotConfigError(src, "upper_body_map", f"every upper-body joint must be driven or held; missing: {', '.join(unmapped)}")
    extra = [j for j in hold if j not in upper]
    if extra:
        raise RobotConfigError(src, "upper_body_map.hold", f"not upper-body joints: {', '.join(extra)}")

    # --- indices, limits
    def qi(j: str) -> int:
        return model.joints[model.getJointId(j)].idx_q

    def vi(j: str) -> int:
        return model.joints[model.getJointId(j)].idx_v

    leg_q = np.array([[qi(j) for j in legs[s]] for s in SIDES])
    leg_v = np.array([[vi(j) for j in legs[s]] for s in SIDES])
    lower, upper_lim, vmax = (np.array(model.lowerPositionLimit[7:]), np.array(model.upperPositionLimit[7:]),
                              np.array(model.velocityLimit[6:]))

    # standing pose inside the limits
    for j, v in pose.items():
        k = qi(j) - 7
        if not lower[k] <= v <= upper_lim[k]:
            raise RobotConfigError(src, f"standing.upper_body.{j}", f"{v} outside the URDF limits [{lower[k]}, {upper_lim[k]}]")

    # --- geometry of the legs: extended knee, bend direction, lateral foot position
    q_base = pin.neutral(model)
    for j, v in pose.items():
        q_base[qi(j)] = v
    knee_ids = [model.getJointId(k) for k in knees]
    knee_straight = np.array([
        knee_straight_angle(model, q_base, model.getJointId(legs[s][0]), knee_ids[i], model.getJointId(ankles[i]))
        for i, s in enumerate(SIDES)])
    kq = [qi(k) - 7 for k in knees]
    room_up = upper_lim[kq[0]] - knee_straight[0]
    room_down = knee_straight[0] - lower[kq[0]]
    knee_bend = 1.0 if room_up >= room_down else -1.0

    data = model.createData()
    pin.framesForwardKinematics(model, data, q_base)
    if foot_y_raw == "neutral":
        ys = [(data.oMf[f] * pin.SE3(np.eye(3), o)).translation[1] for f, o in zip(sole_ids, offsets)]
        foot_y = float((ys[0] - ys[1]) / 2)
    else:
        if isinstance(foot_y_raw, str):
            raise RobotConfigError(src, "standing.foot_y", f"expected \"neutral\" or a number [m], got {foot_y_raw!r}")
        foot_y = _number(foot_y_raw, src, "standing.foot_y")
    if foot_y <= 0:
        raise RobotConfigError(src, "standing.foot_y", f"left sole must be at y > 0, got {foot_y:.4f} m")

    offsets_arr = np.array(offsets)
    solver = StanceSolver(StanceSpec(model, tuple(sole_ids), offsets_arr, leg_q, np.array([qi(k) for k in knees]),
                                     q_base, foot_y, feet_x))
    try:
        x_ext = solver.knee_stance(knee_straight)
    except StanceError as e:
        raise RobotConfigError(src, "joints", f"no extended-leg stance: {e}") from None
    q_ext = solver.configuration(x_ext)
    pin.framesForwardKinematics(model, data, q_ext)
    hip = data.oMi[model.getJointId(legs["left"][0])].translation
    sole = (data.oMf[sole_ids[0]] * pin.SE3(np.eye(3), offsets_arr[0])).translation
    leg_length = float(np.linalg.norm(hip - sole))
    z_ext = float(x_ext[1])  # h_w is checked against it by standing_q, which says the feasible range

    robot = Robot(
        name=name, config_path=path, toml_text=text, sim=sim, urdf=urdf, urdf_path=urdf_path, srdf_path=srdf_path, model=model,
        sole_frames=(sole_frames[0], sole_frames[1]), sole_frame_ids=(sole_ids[0], sole_ids[1]),
        sole_offsets=offsets_arr, contact=contact,
        leg_joints=legs, leg_q=leg_q, leg_v=leg_v,
        knee_joints=(knees[0], knees[1]), knee_q=np.array([qi(k) for k in knees]), knee_v=np.array([vi(k) for k in knees]),
        ankle_joints=(ankles[0], ankles[1]), ankle_q=np.array([qi(a) for a in ankles]), ankle_v=np.array([vi(a) for a in ankles]),
        torso_yaw_joint=torso_yaw, torso_yaw_q=qi(torso_yaw), torso_yaw_v=vi(torso_yaw),
        upper_body_joints=tuple(upper), upper_body_q=np.array([qi(j) for j in upper]),
        upper_body_v=np.array([vi(j) for j in upper]),
        upper_body_map=drive, upper_body_hold=tuple(hold), standing_upper_body=pose,
        execution=execution, actuated_joints=tuple(joint_names), q_lower=lower, q_upper=upper_lim, v_max=vmax,
        mass=float(pin.computeTotalMass(model)), knee_straight=knee_straight, knee_bend=knee_bend,
        extended_waist_height=z_ext, leg_length=leg_length, foot_y=foot_y, feet_x=feet_x,
        model_notes=tuple(model_notes), root_yaw=root_yaw, root_link=root_link, urdf_xml=xml,
    )
    if execution.h_w >= z_ext:
        raise RobotConfigError(src, "execution.h_w", f"{execution.h_w} m is not below the extended-leg waist height "
                                                     f"{z_ext:.4f} m; {robot.height_advice()}")
    return robot


def balance_inertias(model: pin.Model, where: str = "urdf") -> list[str]:
    """Make every body's rotational inertia physical, in place; one note per body changed.

    A rigid body's principal moments are positive and satisfy ``A + B >= C`` (every
    permutation); iCub's reduced URDF gives several leg bodies no inertia at all. A URDF that
    violates it (example-robot-data's Romeo: RShoulderYaw 0.66, 0.68, 6.57 g m^2, its mirror
    LShoulderYaw is physical) cannot be simulated (MuJoCo refuses to compile it) and gives
    the OCP a body no rigid body has. Such a body's three moments are set to their mean about
    its centre of mass, the rule of MuJoCo's ``balanceinertia``, here in the Pinocchio model
    so that the OCP, the inverse dynamics and MuJoCo keep one inertia. Mass and centre of
    mass are kept.
    """
    notes = []
    for j in range(1, model.njoints):
        I = model.inertias[j]
        if I.mass <= 0.0:
            continue
        ev = np.sort(np.linalg.eigvalsh(np.asarray(I.inertia, float)))
        if ev[0] > 0.0 and ev[0] + ev[1] >= ev[2] * (1.0 - 1e-9):
            continue  # physical (a zero moment is not: MuJoCo wants them positive)
        mean = float(ev.mean())
        floor = 0.4 * I.mass * POINT_BODY_RADIUS_M ** 2  # a zero (or negative) inertia: a small ball's
        how = f"set to their mean {1e3 * mean:.3g} g m^2 (as MuJoCo's balanceinertia)"
        if mean < floor:
            mean, how = floor, (f"set to a {1e3 * POINT_BODY_RADIUS_M:.0f} mm ball's of its mass, {1e3 * floor:.3g} "
                                "g m^2 (their mean is not positive)")
        model.inertias[j] = pin.Inertia(I.mass, I.lever, mean * np.eye(3))
        notes.append(f"{where}: the body on joint {model.names[j]} has a non-physical inertia (principal moments "
                     f"{', '.join(f'{1e3 * x:.3g}' for x in ev)} g m^2: not all positive, or A + B < C); {how}")
    return notes


def _armature(raw: Mapping[str, Any], model: pin.Model, joint_names: list[str], srdf_path: Path | None,
              src: object) -> np.ndarray:
    """(nv,) [kg m^2] the joints' armature (reflected rotor inertia, ``rotor inertia x gear
    ratio^2``) from the ``[actuators]`` table, for ``model.armature``: Pinocchio's inverse and
    forward dynamics, the OCP's twin and the simulator's joints all read it from there.

    ``armature`` (table joint -> value) overrides ``armature_from_srdf = true`` (the SRDF's
    ``<rotor_params>``, read by :func:`pinocchio.loadRotorParameters`), which overrides
    ``armature_default`` (default :data:`DEFAULT_ARMATURE`). The root has none.
    """
    t = _table(raw.get("actuators", {}), src, "actuators")
    _no_unknown(t, {"armature", "armature_from_srdf", "armature_default"}, src, "actuators")
    default = _inertia(t.get("armature_default", DEFAULT_ARMATURE), src, "actuators.armature_default")
    arm = np.zeros(model.nv)
    idx = {n: model.joints[model.getJointId(n)].idx_v for n in joint_names}
    for n in joint_names:
        arm[idx[n]] = default
    from_srdf = t.get("armature_from_srdf", False)
    if not isinstance(from_srdf, bool):
        raise RobotConfigError(src, "actuators.armature_from_srdf", f"expected true or false, got {from_srdf!r}")
    if from_srdf:
        if srdf_path is None:
            raise RobotConfigError(src, "actuators.armature_from_srdf", "needs an srdf file (key srdf)")
        rot = model.copy()
        rot.rotorInertia[:] = 0.0
        try:
            pin.loadRotorParameters(rot, str(srdf_path), False)
        except Exception as e:  # noqa: BLE001 - Pinocchio raises bare RuntimeError
            raise RobotConfigError(src, "actuators.armature_from_srdf",
                                   f"cannot read <rotor_params> of {srdf_path}: {str(e).splitlines()[0]}") from None
        reflected = np.asarray(rot.rotorInertia) * np.asarray(rot.rotorGearRatio) ** 2
        listed = [n for n in joint_names if rot.rotorInertia[idx[n]] > 0.0]
        if not listed:
            raise RobotConfigError(src, "actuators.armature_from_srdf", f"{srdf_path} has no <rotor_params> joint")
        for n in listed:
            arm[idx[n]] = reflected[idx[n]]
    per = _table(t.get("armature", {}), src, "actuators.armature")
    for n, v in per.items():
        if n not in idx:
            raise RobotConfigError(src, f"actuators.armature.{n}", f"not a joint of the URDF; joints: {_shown(joint_names)}")
        arm[idx[n]] = _inertia(v, src, f"actuators.armature.{n}")
    return arm


def _inertia(v: Any, source: object, key: str) -> float:
    """A finite inertia >= 0 [kg m^2] of the TOML, else a one-line error naming ``key``."""
    x = _number(v, source, key)
    if not (x >= 0.0 and math.isfinite(x)):
        raise RobotConfigError(source, key, f"expected a finite value >= 0 [kg m^2], got {x}")
    return x


def _shown(joint_names: list[str]) -> str:
    """The URDF's joints for an error message (the first 40)."""
    return ", ".join(joint_names[:40]) + (" ..." if len(joint_names) > 40 else "")


def _resolve(p: str, config: Path) -> Path:
    """A URDF/SRDF path: absolute, relative to example-robot-data's robots/, or to the TOML."""
    path = Path(p).expanduser()
    if path.is_absolute():
        return path
    erd = erd_path(p)
    return erd if erd.is_file() else (config.parent / path).resolve()


__all__ = [
    "ANATOMICAL_ANGLES", "ExecutionParams", "JointDrive", "Robot", "RobotConfigError", "anatomical_axis",
    "build_collision_model", "describe_robots", "list_robots", "load_motion_robot", "load_robot", "package_dirs",
    "robot_from_spec",
    "robot_spec",
]
