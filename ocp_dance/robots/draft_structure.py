"""Draft the structural part of a robot TOML from its URDF alone (for ``ocp-dance robot init``).

:func:`draft_structure` reads a Pinocchio model (free-flyer root) and its collision geometry
and proposes everything structural the robot TOML needs: feet (sole frames, sole offsets and
size), leg chains, knees, ankles, the torso-yaw joint, the upper-body joints, the
``[upper_body_map]`` (driven and held joints) and a standing upper-body pose. It names no joint,
link or frame of any robot: the only name it reads is the substring ``sole`` in frame names.

Frames and conventions (SI units: m, rad, kg):

* Root frame: the URDF's root link at the origin, z up (the URDF convention).
* Body frame B: the root frame turned about z by ``heading`` (a multiple of pi/2) so that x
  points where the robot faces (where its knees flex), y to its left, z up. The anatomical angles of
  :data:`~ocp_dance.robots.registry.ANATOMICAL_ANGLES` are right-hand rotations about B's
  axes in the upright neutral pose. Vectors below are in B unless said otherwise.
* Neutral configuration ``q0 = pin.neutral(model)``: everything structural is read there.
* Anatomical zero ``q*``: every anatomical angle zero. Legs, torso, neck and wrists at their
  URDF zero; each arm hanging straight down: upper-arm and forearm long axes along -z, the
  elbow flexion axis lateral so that the elbow's larger range bends the forearm forward (or, when it
  bends at least MIN_FLEXION forward either way, so that the upper-arm twist stays inside its
  limits), and for a
  z-x-z shoulder the roll axis along x (abduction in the frontal plane). Found by least
  squares from ``q0`` (G1's elbow is straight at q = pi/2). The drive offsets are ``q*``.

How each part is decided:

* feet: the feet spread along the root axis (y, or x for a root turned a quarter turn) nearest
  the line between the lowest body and the lowest body off its chain; each foot is the body
  whose collision geometry reaches lowest on its side of the plane normal to that axis (or, when
  that body is a toe beyond the leg's 6th joint, the 6th joint's body if it reaches within
  TOE_TOL of it); leg: the one-dof joints from the root to it (exactly 6, none shared by the two
  legs, the root link not below the hips); knee: the leg's lateral-axis joint farthest from both
  hip and ankle; ankle: the next lateral-axis joint.
* heading: the knees flex forward, so the ankles move backward when the knees bend.
* sole frame: a frame named ``*sole*`` on the foot aligned with B, else the foot link's frame;
  when neither is aligned but one is turned from B by right angles only, that frame turned by
  :attr:`Structure.sole_rpy` (the loader adds it); sole centre and size:
  :func:`~ocp_dance.robots.soles.measure_sole`.
* arms: per side, the heaviest subtree of non-leg joints lying wholly on that side whose
  parent's does not; the chest: the arms' common parent body; torso: the joints from the root
  to the chest; torso yaw: the vertical-axis torso joint with the heaviest subtree; neck: the
  chest's heaviest other branch. In an arm: the elbow is the joint perpendicular to the arm
  between shoulder and hand (joint origins slid along their axes are read where the axes pass
  the arm, :func:`_arm_roles`); the joints before it make the shoulder, whose first axis at the
  anatomical zero names its decomposition (z: z-x-z with ``{s}_shoulder_azimuth``, y: y-x-z).
* angles: each joint's axis in B at ``q*`` picks the anatomical angle of its segment (torso,
  neck, shoulder, elbow, wrist) within 30 deg, each angle once; the sign is the axis direction.
  Joints left over (grippers, fingers, eyes, toes, SRDF ``<passive_joint>``) are held.
* standing pose: arms abducted 10 deg, elbows flexed 30 deg, the rest at angle 0, every joint
  then kept LIMIT_MARGIN inside its limits.

Every guess adds one line to :attr:`Structure.notes` (the TOML writer puts them in comments);
what needs a person goes to :attr:`Structure.undecided`. A URDF that cannot be used at all
(no collision geometry, no feet, a leg without exactly 6 one-dof joints, legs sharing joints, a
root link at the feet, no knee, no vertical torso joint, joints the loader cannot list: build
the model with :func:`~ocp_dance.robots.registry.urdf_model`, which makes continuous joints
revolute) raises a one-line :class:`ValueError`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from .registry import SIDES, add_turned_frame, anatomical_axis
from .soles import geometry_points, measure_sole
from .stance import knee_straight_angle

#: cos of the largest angle between a joint axis and the anatomical axis it drives (30 deg).
AXIS_MATCH = math.cos(math.radians(30.0))
#: cos of the largest tilt passed without a note (5 deg).
AXIS_EXACT = math.cos(math.radians(5.0))
#: |axis . y| of a knee or ankle-pitch axis at the neutral configuration (lateral within 25 deg).
LATERAL = math.cos(math.radians(25.0))
#: |axis . z| of the torso-yaw joint at the neutral configuration (the loader's check).
VERTICAL = 0.99
#: |axis . d| below which an axis is perpendicular to a limb direction d (60 deg or more apart).
PERPENDICULAR = 0.5
#: |axis . d| above which a joint twists a limb segment of direction d (within 45 deg).
ALONG = math.cos(math.radians(45.0))
#: a knee or elbow origin lies at least this fraction of the limb's length from both ends.
MID_FRACTION = 0.15
#: [m] joint origins closer than this are one point (axes meeting at a shoulder or wrist).
COINCIDENT = 0.01
#: [m] a joint origin farther than this from the sagittal plane (B's xz) is on one side.
SIDE_EPS = 0.01
#: [m] a toe: the lowest body beyond a leg's 6th joint, whose 6th joint's body reaches within this
#: of it (a toe link as low as the sole, or a hair lower)
TOE_TOL = 0.02
#: [rad] forward elbow flexion from straight that is enough when the elbow also bends as far backward
#: (a symmetric elbow range): the upper arm is then not turned half a turn to make the larger range forward
MIN_FLEXION = math.pi / 2
#: a root link lower than this fraction of the hip height above the soles, below the hips, is not a
#: waist (a root link at the floor)
ROOT_BELOW = 0.5
#: [m] tolerance of the feet's mirror symmetry (positions, lowest points, sole sizes).
MIRROR_TOL = 0.005
#: [rad] largest rotation between a sole frame and B at the neutral configuration.
ALIGN_TOL = 0.01
#: [rad] knee flexion used to see which way the ankle moves (heading).
FLEX_PROBE = 0.2
#: [m] smallest ankle displacement over FLEX_PROBE that decides the heading.
FLEX_MIN_DX = 0.005
#: largest ratio between the knee's shorter and longer range from straight that still shows
#: the knee's flexion side (a knee bending both ways equally does not say where forward is).
KNEE_ASYMMETRY = 0.5
#: [rad] standing pose's anatomical angles: arms abducted 10 deg (outward on each side: the
#: left roll is positive, the right one negative), elbows flexed 30 deg.
STANDING_ABDUCTION = math.radians(10.0)
STANDING_ELBOW = math.radians(30.0)
#: [rad] distance of the standing pose from the joint limits (the retargeter's default margin).
LIMIT_MARGIN = 0.02
#: [rad] offsets this close to a multiple of pi/2 are that multiple (see _snap).
OFFSET_SNAP = 1e-3
#: residual norm of the anatomical-zero least squares (unit vectors: ~rad) accepted as solved
#: (about 0.06 deg: URDF axes are written with rounded numbers).
ZERO_TOL = 1e-3

_EX, _EY, _EZ = np.eye(3)


@dataclass
class Structure:
    """What :func:`draft_structure` proposes for a robot TOML.

    Attributes:
        heading: [rad] direction the robot faces, as a yaw of the root frame: 0 when the root
            x axis points forward (the loader's assumption), pi when it points backward, +/- pi/2
            when the root's y axis (-y) does (the TOML's ``root_yaw_deg``).
        legs: side -> the 6 leg joint names, root to foot.
        knees, ankles: side -> knee / ankle-pitch joint name (the ankle's origin is the ankle
            centre).
        feet: side -> sole frame: a frame named ``*sole*`` on the foot body aligned with B,
            else the foot link's own frame.
        sole_offset: side -> [m] sole centre in the sole frame (measure_sole, rounded to 0.1 mm).
        sole_rpy: side -> [rad] roll, pitch, yaw turning the frame of ``feet[side]`` into the sole
            frame, for a foot whose frames are all laid along other axes (the TOML's
            ``feet.<side>.rpy``); sides not listed use the frame as it is.
        sole_size: [m] sole rectangle [length (x), width (y)]: the smaller of the two feet's
            measured sizes, per component, so that the one rectangle the contact model uses for
            both feet never claims support a real sole does not give.
        torso_yaw: the vertical-axis joint carrying the arms with the largest subtree mass.
        upper_body: every non-leg joint, model order.
        drive: upper-body joint -> {"angle": anatomical angle name, "sign": +1 or -1,
            "offset": [rad] joint value at the anatomical zero}; q = sign * angle + offset.
        hold: upper-body joints not driven (model order).
        standing_upper_body: joint -> [rad] standing value, the joints not listed at 0; every
            value lies LIMIT_MARGIN inside the URDF limits (when the range allows).
        notes: one line per guess.
        undecided: one line per thing a person must settle; empty when all is decided.
    """

    heading: float
    legs: dict[str, list[str]]
    knees: dict[str, str]
    ankles: dict[str, str]
    feet: dict[str, str]
    sole_offset: dict[str, list[float]]
    sole_size: list[float]
    torso_yaw: str
    upper_body: list[str]
    drive: dict[str, dict]
    hold: list[str]
    standing_upper_body: dict[str, float]
    notes: list[str]
    undecided: list[str]
    sole_rpy: dict[str, list[float]] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# Kinematics in the body frame
# --------------------------------------------------------------------------------------------


class _Kinematics:
    """Forward kinematics of ``model`` with the root at the origin, read in the body frame B."""

    def __init__(self, model: pin.Model):
        self.model = model
        self.data = model.createData()
        self.R = np.eye(3)  # B's axes in the root frame (set by the heading)
        q0 = pin.neutral(model)
        pin.computeJointJacobians(model, self.data, q0)
        #: joint id -> unit rotation axis in the joint's own frame (None: not revolute)
        self.local: dict[int, np.ndarray | None] = {}
        for j in range(2, model.njoints):
            jm = model.joints[j]
            if jm.nv != 1:
                continue
            w = pin.getJointJacobian(model, self.data, j, pin.LOCAL)[3:, jm.idx_v]
            n = float(np.linalg.norm(w))
            self.local[j] = w / n if n > 0.5 else None
        self.run(q0)

    def run(self, q: np.ndarray) -> None:
        """Forward kinematics and subtree centres of mass at ``q`` (nq,)."""
        pin.centerOfMass(self.model, self.data, q, True)

    def origin(self, j: int) -> np.ndarray:
        """(3,) [m] origin of joint ``j`` in B."""
        return self.R.T @ self.data.oMi[j].translation

    def axis(self, j: int) -> np.ndarray:
        """(3,) rotation axis of revolute joint ``j`` in B."""
        return self.R.T @ self.data.oMi[j].rotation @ self.local[j]

    def com(self, j: int) -> np.ndarray:
        """(3,) [m] centre of mass of the subtree of joint ``j`` in B (its origin if massless)."""
        if self.data.mass[j] <= 0.0:
            return self.origin(j)
        return self.R.T @ self.data.oMi[j].act(self.data.com[j])  # data.com[j] is in joint j's frame

    def mass(self, j: int) -> float:
        """[kg] mass of the subtree of joint ``j``."""
        return float(self.data.mass[j])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v * 0.0


def _deg(cos: float) -> float:
    """Angle [deg] of a cosine."""
    return math.degrees(math.acos(min(1.0, abs(cos))))


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.3f}" for x in v) + "]"


# --------------------------------------------------------------------------------------------
# Legs and feet
# --------------------------------------------------------------------------------------------


def _lowest_points(model: pin.Model, geom_model: pin.GeometryModel, data: pin.Data) -> dict[int, float]:
    """Lowest point [m] (root-frame z) of each body's collision geometry, by joint id (root excluded)."""
    gdata = geom_model.createData()
    pin.updateGeometryPlacements(model, data, geom_model, gdata)
    low: dict[int, float] = {}
    for i, go in enumerate(geom_model.geometryObjects):
        if go.parentJoint < 2:
            continue
        pts = geometry_points(go.geometry, gdata.oMg[i])
        if len(pts):
            low[go.parentJoint] = min(low.get(go.parentJoint, math.inf), float(pts[:, 2].min()))
    return low


class RerootNeeded(ValueError):
    """The legs do not start at the URDF's root link; ``link`` is the link to root it at (the
    robot TOML's ``root_link``: :mod:`ocp_dance.robots.reroot`), ``why`` what was found."""

    def __init__(self, why: str, advice: str, link: str):
        super().__init__(f"{why}: {advice}")
        self.why, self.link = why, link


def _link_name(model: pin.Model, j: int) -> str:
    """Name of the link carried by joint ``j`` (its BODY frame right after the joint frame)."""
    for f in model.frames:
        if (f.type == pin.FrameType.BODY and f.parentJoint == j
                and model.frames[f.parentFrame].type == pin.FrameType.JOINT):
            return f.name
    return model.names[j]


def _leg_chain(model: pin.Model, chain: list[int], foot: int, where: str, z: float) -> None:
    """ValueError unless ``chain`` (the joints from the root to ``foot``) is 6 one-dof joints."""
    bad = [j for j in chain if model.joints[j].nq != 1 or model.joints[j].nv != 1]
    body = _link_name(model, foot)
    if bad or len(chain) != 6:
        kinds = "".join(f" ({model.names[j]} is a {model.joints[j].shortname()})" for j in bad)
        raise ValueError(
            f"no usable foot on the {where}: the lowest body there, {body} (z = {z:.3f} m at the neutral "
            f"configuration), ends a chain of {len(chain)} joints from the root "
            f"({', '.join(model.names[j] for j in chain)}){kinds}; a leg needs exactly 6 one-dof joints "
            f"(the robot loader's rule)")


def _knee_ankle(kin: _Kinematics, chain: list[int], where: str) -> tuple[int, int]:
    """Knee: the lateral-axis joint farthest from both hip and ankle; ankle: the next lateral one."""
    model = kin.model
    hip, end = kin.origin(chain[0]), kin.origin(chain[-1])
    lateral = [j for j in chain if kin.local[j] is not None and abs(kin.axis(j)[1]) >= LATERAL]

    def score(j: int) -> float:
        o = kin.origin(j)
        return min(float(np.linalg.norm(o - hip)), float(np.linalg.norm(end - o)))

    knee = max(lateral, key=score, default=None)
    if knee is None or score(knee) < MID_FRACTION * float(np.linalg.norm(end - hip)):
        raise ValueError(f"no knee on the {where} leg ({', '.join(model.names[j] for j in chain)}): no joint "
                         f"with a lateral axis lies between hip and ankle")
    after = [j for j in lateral if chain.index(j) > chain.index(knee)]
    if not after:
        raise ValueError(f"no ankle pitch on the {where} leg: no lateral-axis joint after the knee {model.names[knee]}")
    return knee, after[0]


def _ankle_dx(model: pin.Model, chain: list[int], knee: int, ankle: int, R: np.ndarray) -> tuple[float, float]:
    """Motion [m] of the ankle along ``R``'s x axis (a root-frame direction) when the knee flexes
    FLEX_PROBE from straight, toward its larger range, and the ratio of its shorter to its longer
    range from straight."""
    q0 = pin.neutral(model)
    straight = knee_straight_angle(model, q0, chain[0], knee, ankle)
    iq = model.joints[knee].idx_q
    up = float(model.upperPositionLimit[iq]) - straight
    down = straight - float(model.lowerPositionLimit[iq])
    bend = 1.0 if up >= down else -1.0
    data = model.createData()
    x = []
    for theta in (straight, straight + bend * FLEX_PROBE):
        q = q0.copy()
        q[iq] = theta
        pin.forwardKinematics(model, data, q)
        x.append(float(R[:, 0] @ data.oMi[ankle].translation))
    return x[1] - x[0], min(up, down) / max(up, down, 1e-9)


def _sole_frame(kin: _Kinematics, foot: int) -> tuple[str, str, bool, list[float] | None]:
    """Sole frame of a foot: (name, why, aligned with B at the neutral configuration, rpy).

    ``rpy`` [rad] is None unless no frame on the foot is aligned with B but one is turned from it
    by right angles only (a URDF whose foot frames are laid along other axes: ARMAR-4's): that
    frame then turned by ``rpy`` is the sole frame (the TOML's ``feet.<side>.rpy``)."""
    model, data = kin.model, kin.data
    pin.updateFramePlacements(model, data)

    def turn(fid: int) -> np.ndarray:  # B's axes in the frame's
        return data.oMf[fid].rotation.T @ kin.R

    def aligned(fid: int) -> bool:
        return float(np.linalg.norm(pin.log3(turn(fid)))) < ALIGN_TOL

    soles = [i for i, f in enumerate(model.frames)
             if f.type == pin.FrameType.BODY and f.parentJoint == foot and "sole" in f.name.lower()]
    good = [i for i in soles if aligned(i)]
    if good:
        best = min(good, key=lambda i: data.oMf[i].translation[2])
        return model.frames[best].name, "a frame named *sole* on the foot, aligned with the body axes", True, None
    link = _link_name(model, foot)
    if model.existFrame(link) and aligned(model.getFrameId(link)):
        why = "the foot link's own frame: " + ("no *sole* frame on the foot is aligned with the body axes"
                                               if soles else "no frame named *sole* on the foot")
        return link, why, True, None
    base = soles[0] if soles else model.getFrameId(link) if model.existFrame(link) else None
    if base is not None:
        R = turn(base)
        snapped = np.round(R)
        if np.max(np.abs(R - snapped)) < ALIGN_TOL and abs(abs(np.linalg.det(snapped)) - 1.0) < 1e-9:
            rpy = [round(float(v), 7) + 0.0 for v in pin.rpy.matrixToRpy(snapped)]
            what = "a frame named *sole* on the foot" if soles else "the foot link's own frame"
            return (model.frames[base].name, f"{what}, laid along other axes: turned by rpy {_vec(rpy)} rad to the "
                    f"body axes (x forward, z up at the neutral configuration)", True, rpy)
    if soles:
        return model.frames[soles[0]].name, "a frame named *sole* on the foot", False, None
    return link, "the foot link's own frame", False, None


# --------------------------------------------------------------------------------------------
# Upper body: arms, torso, neck
# --------------------------------------------------------------------------------------------


@dataclass
class _Arm:
    """One arm's chain (joint ids) and the roles of its joints.

    Attributes:
        side: ``"left"`` or ``"right"`` (the robot's own).
        root: first arm joint (the arm's subtree lies on one side of the sagittal plane).
        main: the chain from the root until the first branching (fingers) or leaf.
        shoulder: main-chain joints before the elbow; elbow: the elbow (None: not found).
        wrist: main-chain joints after the elbow (wrist, then gripper or finger joints).
        twist_ua / twist_fa: the joint turning about the upper arm's / forearm's long axis,
            or None; sign_ua / sign_fa orient its axis from the proximal to the distal end.
    """

    side: str
    root: int
    main: list[int]
    shoulder: list[int]
    elbow: int | None
    wrist: list[int]
    twist_ua: int | None = None
    sign_ua: float = 1.0
    twist_fa: int | None = None
    sign_fa: float = 1.0


def _children(model: pin.Model, joints: set[int]) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in sorted(joints):
        out[model.parents[j]].append(j)
    return out


def _subtree(model: pin.Model, j: int, joints: set[int]) -> list[int]:
    return [k for k in sorted(joints) if j in model.supports[k]]


def _main_chain(j: int, children: dict[int, list[int]]) -> list[int]:
    """``j`` and its descendants while each has exactly one child joint."""
    chain = [j]
    while len(children[chain[-1]]) == 1:
        chain.append(children[chain[-1]][0])
    return chain


def _find_arms(kin: _Kinematics, tree: set[int]) -> dict[str, int]:
    """Arm roots per side: the heaviest subtree lying on one side whose parent's does not."""
    model = kin.model
    y = {j: kin.origin(j)[1] for j in tree}

    def side_of(j: int) -> int:
        ys = [y[k] for k in _subtree(model, j, tree)]
        if all(v > SIDE_EPS for v in ys):
            return 1
        if all(v < -SIDE_EPS for v in ys):
            return -1
        return 0

    sides = {j: side_of(j) for j in tree}
    roots = [j for j in tree if sides[j] and sides.get(model.parents[j], 0) != sides[j]]
    arms = {}
    for side, sgn in zip(SIDES, (1, -1)):
        cands = [j for j in roots if sides[j] == sgn]
        if cands:
            arms[side] = max(cands, key=kin.mass)
    return arms


def _nearest_on_axis(kin: _Kinematics, j: int, p: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(3,) [m] where joint ``j`` sits on a limb running from ``p`` along the unit ``d``: the point
    of its axis line nearest to that line (a URDF may put a joint's origin anywhere on its axis:
    iCub's v2.5 elbow origin lies 3.4 cm along its axis off the forearm), or its origin for a
    joint that is not revolute or whose axis runs within 45 deg of the limb (a twist)."""
    o = kin.origin(j)
    if kin.local[j] is None:
        return o
    a = kin.axis(j)
    c = float(a @ d)
    if abs(c) >= ALONG:
        return o
    w = o - p
    return o + a * (c * float(w @ d) - float(w @ a)) / (1.0 - c * c)


def _axes_meet(kin: _Kinematics, joints: list[int], p: np.ndarray) -> np.ndarray:
    """(3,) [m] the point nearest, in least squares, to the axis lines of the revolute ``joints``
    (where a shoulder's axes meet, wherever the URDF put their origins); of several such points
    (one axis, parallel axes) the one nearest ``p``; ``p`` without a revolute joint."""
    rev = [j for j in joints if kin.local[j] is not None]
    if not rev:
        return p
    P = np.zeros((3, 3))
    b = np.zeros(3)
    for j in rev:
        a = kin.axis(j)
        Pj = np.eye(3) - np.outer(a, a)
        P += Pj
        b += Pj @ (kin.origin(j) - p)
    return p + np.linalg.lstsq(P, b, rcond=1e-6)[0]


def _arm_roles(kin: _Kinematics, side: str, root: int, children: dict[int, list[int]]) -> _Arm:
    """Elbow and twist joints of one arm, from its geometry at the neutral configuration.

    Elbow: the main-chain joint whose axis is perpendicular to the upper arm and to the forearm
    and that lies farthest from both the shoulder and the hand. For a candidate, the shoulder
    centre is where the axes of the joints before it meet (:func:`_axes_meet`), the hand the
    subtree centre of mass of the chain's last joint, and the candidate's point the point of its
    axis nearest the line between them (:func:`_nearest_on_axis`): a URDF may put a joint's
    origin anywhere on its axis (iCub v2.5's elbow origin is 3.4 cm along its axis off the arm;
    a shoulder's first joint may sit 10 cm inside the chest, on an axis reaching out to the arm).
    Twists: the joint whose axis runs along the upper arm (forearm) and passes closest to the
    elbow (hand).
    """
    main = _main_chain(root, children)
    revolute = [j for j in main if kin.local[j] is not None]
    hand = kin.com(main[-1])

    def place(j: int) -> tuple[np.ndarray, np.ndarray]:
        """(shoulder centre, the joint's point) of joint j as the elbow."""
        c = _axes_meet(kin, main[:main.index(j)], kin.origin(main[0]))
        return c, _nearest_on_axis(kin, j, c, _unit(hand - c))

    def score(j: int) -> float:
        c, e = place(j)
        a = kin.axis(j)
        upper, fore = float(np.linalg.norm(e - c)), float(np.linalg.norm(hand - e))
        if min(upper, fore) <= COINCIDENT:
            return 0.0
        if abs(a @ _unit(e - c)) >= PERPENDICULAR or abs(a @ _unit(hand - e)) >= PERPENDICULAR:
            return 0.0
        return min(upper, fore)

    elbow = max((j for j in revolute if j != main[0]), key=score, default=None)
    if elbow is None or score(elbow) < MID_FRACTION * float(np.linalg.norm(hand - place(elbow)[0])):
        return _Arm(side, root, main, [], None, [])
    k = main.index(elbow)
    arm = _Arm(side, root, main, main[:k], elbow, main[k + 1:])
    start, e = place(elbow)

    def twist(joints: list[int], proximal: np.ndarray, distal: np.ndarray) -> tuple[int | None, float]:
        d = _unit(distal - proximal)
        cands = [j for j in joints if kin.local[j] is not None and abs(kin.axis(j) @ d) >= ALONG]

        def miss(j: int) -> float:  # distance [m] of the distal point from the joint's axis line
            a, r = kin.axis(j), distal - kin.origin(j)
            return float(np.linalg.norm(r - a * (a @ r)))

        best = min(cands, key=miss, default=None)
        return best, (1.0 if best is None or kin.axis(best) @ d > 0 else -1.0)

    arm.twist_ua, arm.sign_ua = twist(arm.shoulder, start, e)
    arm.twist_fa, arm.sign_fa = twist(arm.wrist, e, hand)
    return arm


def _arm_zero(kin: _Kinematics, arm: _Arm, q0: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """Shoulder and elbow values [rad] of the anatomical zero, by least squares from ``q0``:
    upper-arm and forearm long axes along -z (the twist joints' axes, else the directions
    shoulder -> elbow -> hand), the elbow axis lateral, for a z-x-z shoulder the roll axis
    along x. When the elbow's larger range from straight would then bend the forearm backward,
    the upper arm is turned half a turn about its long axis (its twist joint, if any).

    Returns (values for ``arm.shoulder + [arm.elbow]``, residual norm, elbow flexes forward).
    """
    model = kin.model
    joints = arm.shoulder + [arm.elbow]
    idx = [model.joints[j].idx_q for j in joints]
    turning = [j for j in arm.shoulder if kin.local[j] is not None]
    roll = turning[1] if len(turning) > 1 and abs(kin.axis(turning[0])[2]) >= AXIS_MATCH else None
    e0 = kin.origin(arm.elbow)
    # shoulder centre (used without an upper-arm twist joint): the last shoulder joint origin not at the elbow
    centre = next((j for j in reversed(arm.shoulder) if np.linalg.norm(kin.origin(j) - e0) > COINCIDENT), arm.root)

    def residual(x: np.ndarray) -> np.ndarray:
        q = q0.copy()
        q[idx] = x
        kin.run(q)
        e = kin.origin(arm.elbow)
        u_ua = arm.sign_ua * kin.axis(arm.twist_ua) if arm.twist_ua is not None else _unit(e - kin.origin(centre))
        u_fa = arm.sign_fa * kin.axis(arm.twist_fa) if arm.twist_fa is not None else _unit(kin.com(arm.main[-1]) - e)
        r = [u_ua + _EZ, u_fa + _EZ, [kin.axis(arm.elbow) @ _EX]]
        if roll is not None:
            r.append([kin.axis(roll) @ _EY])
        return np.concatenate(r)

    def solve(x0: np.ndarray) -> np.ndarray:
        return least_squares(residual, x0, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14).x

    x = solve(q0[idx])
    fwd, back = _flexion_ranges(kin, arm, x, idx, q0)
    if fwd < back and arm.twist_ua is not None:
        k = joints.index(arm.twist_ua)
        lo, hi = model.lowerPositionLimit[idx[k]], model.upperPositionLimit[idx[k]]
        turned = x.copy()
        turned[k] = min((x[k] + math.pi, x[k] - math.pi), key=lambda v: 0.0 if lo <= v <= hi else 1.0)
        x2 = solve(turned)
        fwd2, back2 = _flexion_ranges(kin, arm, x2, idx, q0)
        inside = [lo - 1e-9 <= v[k] <= hi + 1e-9 for v in (x, x2)]
        # the half turn, unless it takes the twist out of its limits while the elbow already flexes
        # forward enough without it (a symmetric elbow range: both ways are the same arm)
        if not (inside[0] and not inside[1] and fwd >= MIN_FLEXION):
            x, fwd, back = x2, fwd2, back2
    res = float(np.linalg.norm(residual(x)))
    kin.run(q0)
    return x, res, fwd >= back or fwd >= MIN_FLEXION


def _flexion_ranges(kin: _Kinematics, arm: _Arm, x: np.ndarray, idx: list[int], q0: np.ndarray) -> tuple[float, float]:
    """[rad] (forward, backward): how far the elbow can bend the forearm forward (anatomical
    flexion > 0) and backward from its straight value ``x[-1]``, with the arm joints
    (configuration indices ``idx``) at ``x``."""
    model = kin.model
    q = q0.copy()
    q[idx] = x
    kin.run(q)
    sign = kin.axis(arm.elbow) @ anatomical_axis(f"{arm.side}_elbow")
    up = float(model.upperPositionLimit[idx[-1]]) - x[-1]
    down = x[-1] - float(model.lowerPositionLimit[idx[-1]])
    kin.run(q0)
    return (up, down) if sign > 0 else (down, up)


# --------------------------------------------------------------------------------------------
# Anatomical angle matching
# --------------------------------------------------------------------------------------------


class _Mapper:
    """Assigns anatomical angles to joints by their axis in B at the anatomical zero."""

    def __init__(self, kin: _Kinematics, notes: list[str], undecided: list[str]):
        self.kin, self.notes, self.undecided = kin, notes, undecided
        self.drive: dict[int, tuple[str, int, float]] = {}  # joint -> (angle, sign, offset)
        self.reason: dict[int, str] = {}  # held joint -> why

    def name(self, j: int) -> str:
        return self.kin.model.names[j]

    def assign(self, j: int, angles: list[str], taken: set[str], structural: bool, offset: float = 0.0) -> str | None:
        """Drive ``j`` by the free angle of ``angles`` its axis matches; else hold it.

        ``structural`` joints (torso, shoulders, elbows) that match no axis go to ``undecided``.
        Returns the angle, or None when held.
        """
        if self.kin.local[j] is None:
            self.reason[j] = "not a revolute joint"
            return None
        a = self.kin.axis(j)
        dots = {n: float(a @ anatomical_axis(n)) for n in angles}
        best = max(dots, key=lambda n: abs(dots[n]))
        if abs(dots[best]) < AXIS_MATCH:
            why = (f"its axis {_vec(a)} at the anatomical zero is more than 30 deg from every axis of "
                   f"{', '.join(angles)}")
            self.reason[j] = why
            if structural:
                self.undecided.append(f"{self.name(j)}: {why}; held")
            return None
        if best in taken:
            self.reason[j] = f"turns about the axis of {best}, already driven"
            return None
        taken.add(best)
        sign = 1 if dots[best] > 0 else -1
        self.drive[j] = (best, sign, offset)
        if abs(dots[best]) < AXIS_EXACT:
            self.notes.append(f"{self.name(j)} -> {best}: its axis {_vec(a)} is {_deg(dots[best]):.0f} deg from "
                              f"the anatomical axis at the anatomical zero (mapped anyway, sign {sign:+d})")
        return best


def _subsequence(letters: str, order: str) -> bool:
    it = iter(order)
    return all(c in it for c in letters)


def _axis_letter(a: np.ndarray) -> str:
    return "xyz"[int(np.argmax(np.abs(a)))]


def _map_arm(mapper: _Mapper, arm: _Arm, offsets: dict[int, float]) -> str:
    """Map one arm's joints; returns a note line describing the arm."""
    kin, s = mapper.kin, arm.side
    name = mapper.name
    taken: set[str] = set()
    if arm.elbow is None:
        mapper.undecided.append(f"{s} arm ({', '.join(name(j) for j in arm.main)}): no elbow found (a joint "
                                f"perpendicular to the arm, between shoulder and hand); its joints are held")
        for j in arm.main:
            mapper.reason[j] = "arm without an elbow"
        return f"{s} arm: {', '.join(name(j) for j in arm.main)} (no elbow)"
    revolute = [j for j in arm.shoulder if kin.local[j] is not None]
    letters = "".join(_axis_letter(kin.axis(j)) for j in revolute)
    pitch, roll, yaw = f"{s}_shoulder_pitch", f"{s}_shoulder_roll", f"{s}_shoulder_yaw"
    # the first axis names the decomposition: z = azimuth (z-x-z), y = pitch (y-x-z)
    order = {"z": "zxz", "y": "yxz"}.get(letters[:1], "")
    if order and _subsequence(letters, order):
        first, rest = [f"{s}_shoulder_azimuth" if order == "zxz" else pitch], [roll, yaw]
    else:
        mapper.undecided.append(
            f"{s} shoulder ({', '.join(name(j) for j in arm.shoulder)}): axes {'-'.join(letters)} at the anatomical "
            f"zero follow neither y-x-z nor z-x-z (the retargeter's decompositions); mapped by axis")
        order, first, rest = letters, [pitch, roll, yaw], [pitch, roll, yaw]
    roles = []
    for j in arm.shoulder:
        got = mapper.assign(j, first if revolute and j == revolute[0] else rest, taken, True, offsets.get(j, 0.0))
        roles.append(f"{name(j)} ({got.split('_', 2)[-1] if got else 'held'})")
    mapper.assign(arm.elbow, [f"{s}_elbow"], taken, True, offsets.get(arm.elbow, 0.0))
    wrist = []
    for j in arm.wrist:
        got = mapper.assign(j, [f"{s}_wrist_yaw", f"{s}_wrist_pitch", f"{s}_wrist_roll"], taken, False)
        wrist.append(f"{name(j)} ({got.split('_', 2)[-1] if got else 'held'})")
    line = (f"{s} arm: shoulder {', '.join(roles)} [{'-'.join(order)}], elbow {name(arm.elbow)}"
            + (f", then {', '.join(wrist)}" if wrist else ""))
    return line


def _map_chain(mapper: _Mapper, joints: list[int], prefix: str, structural: bool) -> None:
    taken: set[str] = set()
    for j in joints:
        mapper.assign(j, [f"{prefix}_yaw", f"{prefix}_pitch", f"{prefix}_roll"], taken, structural)


# --------------------------------------------------------------------------------------------
# The draft
# --------------------------------------------------------------------------------------------


def _wrap(v: float, lo: float, hi: float) -> float:
    """``v`` [rad] shifted by whole turns into [lo, hi] (the one nearest 0), else into [-pi, pi]."""
    inside = [v + 2 * math.pi * k for k in range(-3, 4) if lo <= v + 2 * math.pi * k <= hi]
    return min(inside, key=abs) if inside else math.remainder(v, 2 * math.pi)


def _snap(v: float) -> float:
    """An offset [rad]: the nearest multiple of pi/2 when within OFFSET_SNAP of it (URDF
    rotations are written with rounded numbers around a zero pose designed at right angles),
    else ``v`` rounded to 1e-7 rad."""
    k = round(v / (math.pi / 2))
    if abs(v - k * math.pi / 2) < OFFSET_SNAP:
        return round(k * math.pi / 2, 7) + 0.0
    return round(v, 7)


def _passive_joints(srdf: Path) -> set[str]:
    """Joint names of the SRDF's ``<passive_joint>`` elements."""
    try:
        root = ET.parse(srdf).getroot()
    except (OSError, ET.ParseError) as e:
        raise ValueError(f"cannot read the SRDF {srdf}: {e}") from None
    return {e.get("name") for e in root.iter("passive_joint") if e.get("name")}


def draft_structure(model: pin.Model, geom_model: pin.GeometryModel, srdf: Path | None = None) -> Structure:
    """Propose a robot's structure from its URDF (see the module docstring for the rules).

    Args:
        model: Pinocchio model with a free-flyer root
            (``pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())``).
        geom_model: its collision GeometryModel
            (:func:`~ocp_dance.robots.registry.build_collision_model`).
        srdf: optional SRDF; its ``<passive_joint>`` joints are held, never driven.

    Returns:
        The :class:`Structure`; every guess is explained in ``notes``, what is left to a
        person in ``undecided``.

    Raises:
        ValueError: (one line) the URDF cannot make a robot: no foot on a side, a leg chain
            without exactly 6 one-dof joints, no knee or ankle, a non-leg joint that is not
            one-dof, no vertical-axis joint carrying the arms, an unreadable SRDF.
    """
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        raise ValueError("the model needs a free-flyer root: pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())")
    notes: list[str] = []
    undecided: list[str] = []
    kin = _Kinematics(model)
    low = _lowest_points(model, geom_model, kin.data)
    kin.R = _rotz(_spread_yaw(kin, low))  # y along the feet's spread, x forward or backward
    legs = _find_legs(kin, low, notes)
    flip = _heading(kin, legs, notes, undecided)
    heading = math.remainder(_spread_yaw(kin, low) + flip, 2 * math.pi)
    c = -1 if flip else 1
    kin.R = _rotz(heading)
    sides = {"left": c, "right": -c}  # side sign of each leg in the frame the legs were found in
    lower = _feet(kin, geom_model, legs, sides, notes, undecided)
    torso_yaw, drive, held = _upper_body(kin, set().union(*legs.chain.values()), srdf, notes, undecided)
    names = model.names
    upper = [j for j in range(2, model.njoints) if j in drive or j in held]
    drive_names = {names[j]: {"angle": a, "sign": s, "offset": o} for j, (a, s, o) in sorted(drive.items())}
    return Structure(heading=heading, **lower, torso_yaw=names[torso_yaw], upper_body=[names[j] for j in upper],
                     drive=drive_names, hold=[names[j] for j in upper if j in held],
                     standing_upper_body=_standing(model, upper, drive_names, notes), notes=notes, undecided=undecided)


@dataclass
class _Legs:
    """The two legs by side (+1: y > 0, -1: y < 0 in the frame :func:`_spread_yaw` turns the root
    frame to): foot joint, chain, knee, ankle; ``low``: lowest collision point [m] of every body
    (joint id -> root-frame z)."""

    foot: dict[int, int]
    chain: dict[int, list[int]]
    knee: dict[int, int]
    ankle: dict[int, int]
    low: dict[int, float]


def _rotz(yaw: float) -> np.ndarray:
    """(3, 3) rotation by ``yaw`` [rad] about z (multiples of pi/2 exact)."""
    c, si = round(math.cos(yaw), 12) + 0.0, round(math.sin(yaw), 12) + 0.0
    return np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])


def _axis_name(v: np.ndarray) -> str:
    """The root axis (``+x``, ``-y``, ...) nearest the root-frame direction ``v``."""
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + "xyz"[k]


def _spread_yaw(kin: _Kinematics, low: dict[int, float]) -> float:
    """[rad] 0 when the feet spread along the root's y axis, pi/2 along its x axis (a root frame
    turned a quarter turn): the root axis nearest the horizontal direction between the body that
    reaches lowest (a foot) and the lowest body off its chain (the other foot). URDF root frames
    are laid along the robot's axes."""
    if not low:
        raise ValueError("no feet: the URDF has no collision geometry below its root link (robot init finds the "
                         "feet and measures the soles on the <collision> geometry, or on the <visual> one when the "
                         "URDF has no <collision> element)")
    model = kin.model
    a = min(low, key=low.get)
    off = [j for j in low if j not in model.supports[a] and a not in model.supports[j]]
    h = kin.data.oMi[a].translation - (kin.data.oMi[min(off, key=low.get)].translation if off else 0.0)
    return 0.0 if abs(h[1]) >= abs(h[0]) else math.pi / 2


def _find_legs(kin: _Kinematics, low: dict[int, float], notes: list[str]) -> _Legs:
    """Feet: the body reaching lowest on each side of the xz plane of B (``kin.R``, up to the
    heading); legs: their chains. A lowest body more than 6 joints from the root whose 6th joint's
    body reaches within TOE_TOL of it is a toe: that body is the foot (it carries the toe)."""
    model, names = kin.model, kin.model.names
    foot, chain, knee, ankle = {}, {}, {}, {}
    where = {sgn: f"root's {_axis_name(sgn * kin.R[:, 1])} side" for sgn in (1, -1)}
    for sgn in (1, -1):
        cands = [j for j in low if sgn * kin.origin(j)[1] > SIDE_EPS]
        if not cands:
            raise ValueError(f"no feet: no body with collision geometry on the {where[sgn]}")
        foot[sgn] = min(cands, key=low.get)
        chain[sgn] = [j for j in model.supports[foot[sgn]] if j > 1]
    shared = [j for j in chain[1] if j in chain[-1]]
    if shared:
        below = {sgn: [j for j in chain[sgn] if j not in shared] for sgn in (1, -1)}
        legs = all(len(b) == 6 and all(model.joints[j].nq == 1 for j in b) for b in below.values())
        why = (f"the lowest bodies on the two sides ({_link_name(model, foot[1])}, {_link_name(model, foot[-1])}) "
               f"hang from the root through shared joints ({', '.join(names[j] for j in shared)})")
        if not legs:
            raise ValueError(f"{why}: they are not two legs ({len(below[1])} and {len(below[-1])} joints below them; "
                             "a leg is 6 one-dof joints from the root link)")
        branch = _link_name(model, shared[-1])
        raise RerootNeeded(why, "the robot loader needs each leg's 6 joints to start at the root link; the legs branch "
                                f"at {branch}: make it the URDF's root link", branch)
    for sgn in (1, -1):
        one = [j for j in chain[sgn] if model.joints[j].nq == 1 and model.joints[j].nv == 1]
        if len(chain[sgn]) > 6 and len(one) == len(chain[sgn]):
            f6 = chain[sgn][5]
            if f6 in low and low[f6] <= low[foot[sgn]] + TOE_TOL:
                notes.append(f"the lowest body on the {where[sgn]}, {_link_name(model, foot[sgn])}, is "
                             f"{len(chain[sgn]) - 6} joint(s) beyond the leg's 6th ({names[f6]}); the body there, "
                             f"{_link_name(model, f6)}, reaches within {1e3 * (low[f6] - low[foot[sgn]]):.1f} mm of it: "
                             f"it is the foot, the rest a toe")
                foot[sgn], chain[sgn] = f6, chain[sgn][:6]
        _leg_chain(model, chain[sgn], foot[sgn], where[sgn], low[foot[sgn]])
    hip = min(float(kin.data.oMi[chain[sgn][0]].translation[2]) for sgn in (1, -1))
    sole = min(low[foot[sgn]] for sgn in (1, -1))
    if hip - sole > 0.0 and 0.0 < hip - ROOT_BELOW * (hip - sole):
        near = sorted((abs(f.placement.translation[2] - hip), f.name) for f in model.frames
                      if f.type == pin.FrameType.BODY and f.parentJoint == 1
                      and abs(f.placement.translation[2] - hip) < ROOT_BELOW * (hip - sole))
        pelvis = [n for _, n in near]
        why = f"the URDF's root link {_link_name(model, 1)} lies {hip:.3f} m below the hips, {-sole:.3f} m above the soles"
        advice = ("the robot loader stands the robot by its root link (h_w is its height); make the link the legs hang "
                  "from the URDF's root link")
        if not pelvis:
            raise ValueError(f"{why}: {advice}")
        raise RerootNeeded(why, f"{advice} ({', '.join(pelvis)} is on the root body near the hips)", pelvis[0])
    for sgn in (1, -1):
        knee[sgn], ankle[sgn] = _knee_ankle(kin, chain[sgn], where[sgn])
    return _Legs(foot, chain, knee, ankle, low)


def _heading(kin: _Kinematics, legs: _Legs, notes: list[str], undecided: list[str]) -> float:
    """[rad] 0 or pi: where the knees flex (the ankles move backward as the knees bend), from the x
    axis of ``kin.R`` (the root's, or the root's y for a root turned a quarter turn)."""
    model, names = kin.model, kin.model.names
    fwd = kin.R[:, 0]
    dx, ratio = zip(*(_ankle_dx(model, legs.chain[s], legs.knee[s], legs.ankle[s], kin.R) for s in (1, -1)))
    flip = 0.0
    if max(ratio) > KNEE_ASYMMETRY or np.sign(dx[0]) != np.sign(dx[1]) or min(abs(v) for v in dx) < FLEX_MIN_DX:
        undecided.append(f"forward direction: the knees ({names[legs.knee[1]]}, {names[legs.knee[-1]]}) do not show "
                         f"one flexion side (ankle motion along the root's {_axis_name(fwd)} {dx[0]:+.3f}, "
                         f"{dx[1]:+.3f} m when flexed {FLEX_PROBE} rad toward their larger range); assumed the root "
                         f"{_axis_name(fwd)} axis points forward")
    elif dx[0] > 0:
        flip = math.pi
    face = _axis_name(-fwd if flip else fwd)
    yaw = round(math.degrees(math.remainder(math.atan2(fwd[1], fwd[0]) + flip, 2 * math.pi)))
    if face == "-x":
        notes.append("the root frame faces backward (the knees flex toward the root's -x, so the robot faces -x): "
                     "root_yaw_deg = 180 turns it (the loader turns the root frame so that x points forward); the "
                     "robot's own left, at root y < 0, is 'left'")
    elif face != "+x":
        notes.append(f"the root frame is turned a quarter turn (the feet spread along the root's x axis and the knees "
                     f"flex toward its {face}, so the robot faces {face}): root_yaw_deg = {yaw} turns it (the loader "
                     f"turns the root frame so that x points forward); the robot's own left is at the root's "
                     f"{_axis_name(_rotz(math.radians(yaw))[:, 1])}")
    notes.append(f"forward direction: root {face} (the knees flex toward it: the ankles move "
                 f"{_axis_name(fwd if flip else -fwd)} when the knees bend)")
    return flip


def _feet(kin: _Kinematics, geom_model: pin.GeometryModel, legs: _Legs, sides: dict[str, int], notes: list[str],
          undecided: list[str]) -> dict:
    """Structure fields of the legs and feet (legs, knees, ankles, feet, sole_offset, sole_size)."""
    model, names = kin.model, kin.model.names
    out: dict = {"legs": {}, "knees": {}, "ankles": {}, "feet": {}, "sole_offset": {}, "sole_rpy": {}}
    sizes = []
    for side in SIDES:
        sgn = sides[side]
        foot = legs.foot[sgn]
        out["legs"][side] = [names[j] for j in legs.chain[sgn]]
        out["knees"][side], out["ankles"][side] = names[legs.knee[sgn]], names[legs.ankle[sgn]]
        notes.append(f"{side} foot: {_link_name(model, foot)} (the lowest collision geometry on the robot's {side}, "
                     f"z = {legs.low[foot]:.4f} m at the neutral configuration); leg {', '.join(out['legs'][side])}")
        notes.append(f"knee of the {side} leg: {out['knees'][side]} (the lateral-axis joint farthest from hip and "
                     f"ankle); ankle: {out['ankles'][side]} (the first lateral-axis joint after the knee)")
        frame, why, aligned, rpy = _sole_frame(kin, foot)
        out["feet"][side] = frame
        measured_on = frame
        if rpy is not None:
            out["sole_rpy"][side] = rpy
            turned = model.copy()
            measured_on = add_turned_frame(turned, frame, rpy)
        if not aligned:
            undecided.append(f"{side} sole frame {frame}: no frame on the foot is aligned with the body axes (x "
                             f"forward, z up) at the neutral configuration, and the standing posture puts sole frames "
                             f"parallel to the world axes: the URDF needs such a frame")
        m = measure_sole(turned if rpy is not None else model, geom_model, measured_on)
        out["sole_offset"][side] = [round(float(v), 4) for v in m.centre]
        sizes.append(m.size)
        notes.append(f"{side} sole: {frame} ({why}); measured centre {out['sole_offset'][side]} m, size "
                     f"{m.size[0]:.4f} x {m.size[1]:.4f} m (bottom of {', '.join(m.geometries)})")
        if m.size[0] <= m.size[1]:
            undecided.append(f"{side} sole: the measured rectangle is not longer than wide ({m.size[0]:.4f} m along x, "
                             f"{m.size[1]:.4f} m along y of {frame}): the foot's collision mesh may be loaded turned "
                             f"(e.g. a Collada Y_UP mesh), or the sole frame's x is not forward: measure the sole by "
                             f"hand")
        below = [k for k in range(2, model.njoints) if foot in model.supports[k] and k != foot]
        if below:
            undecided.append(f"the {side} foot carries joints ({', '.join(names[k] for k in below)}): the loader "
                             f"counts them as upper-body joints; held at their standing value")
    out["sole_size"] = [round(float(v), 4) for v in np.minimum(*sizes)]
    notes.append(f"sole size: {out['sole_size'][0]} x {out['sole_size'][1]} m, the smaller of the two feet's measured "
                 f"rectangles (one rectangle serves both feet: it must not claim support a sole lacks)")
    left, right = legs.foot[sides["left"]], legs.foot[sides["right"]]
    pl, pr = kin.origin(left), kin.origin(right)
    gap = max(abs(pl[0] - pr[0]), abs(pl[1] + pr[1]), abs(pl[2] - pr[2]), abs(legs.low[left] - legs.low[right]),
              *np.abs(sizes[0] - sizes[1]))
    if gap > MIRROR_TOL:
        undecided.append(f"the feet are not mirror images (they differ by {1e3 * gap:.1f} mm in position, lowest point "
                         f"or sole size): check the two foot bodies")
    return out


def _upper_body(kin: _Kinematics, leg_ids: set[int], srdf: Path | None, notes: list[str],
                undecided: list[str]) -> tuple[int, dict[int, tuple[str, int, float]], dict[int, str]]:
    """Torso yaw, drive map and held joints of the non-leg joints.

    Returns (torso-yaw joint id, joint -> (angle, sign, offset [rad]), held joint -> why).
    """
    model, names = kin.model, kin.model.names
    upper = [j for j in range(2, model.njoints) if j not in leg_ids]
    bad = [j for j in upper if model.joints[j].nq != 1 or model.joints[j].nv != 1]
    if bad:
        raise ValueError(f"joints the robot loader cannot list (it takes one-dof joints with one configuration "
                         f"variable): {', '.join(f'{names[j]} ({model.joints[j].shortname()})' for j in bad)}")
    tree = {j for j in upper if not leg_ids & set(model.supports[j])}  # not on a foot
    children = _children(model, tree)
    arms = _find_arms(kin, tree)
    for side in SIDES:
        if side not in arms:
            undecided.append(f"no {side} arm: no chain of the upper body lies on the robot's {side}")
    if len(arms) == 2:
        chest = [j for j in model.supports[arms["left"]] if j in model.supports[arms["right"]]][-1]
    else:
        chest = model.parents[next(iter(arms.values()))] if arms else 1
    torso = [j for j in model.supports[chest] if j in tree]

    # torso yaw: the vertical-axis joint carrying the arms with the largest subtree
    carriers = [j for j in (torso if arms else sorted(tree))
                if kin.local[j] is not None and abs(kin.axis(j)[2]) >= VERTICAL]
    if not carriers:
        axes = "; ".join(f"{names[j]} {_vec(kin.axis(j))}" for j in (torso or sorted(tree)) if kin.local[j] is not None)
        raise ValueError(f"no torso yaw joint: no joint carrying the arms turns about the vertical (|axis z| >= "
                         f"{VERTICAL}){f' ({axes})' if axes else ''}; the robot loader needs joints.torso_yaw")
    torso_yaw = max(carriers, key=lambda j: (kin.mass(j), -len(model.supports[j])))
    notes.append(f"torso_yaw: {names[torso_yaw]} (vertical axis, carries the arms: {kin.mass(torso_yaw):.2f} kg, "
                 f"the most among vertical-axis joints)")

    # anatomical zero q*: the arms hanging straight down
    q0 = pin.neutral(model)
    roles = {s: _arm_roles(kin, s, r, children) for s, r in arms.items()}
    q_star, offsets = q0.copy(), {}
    for side, arm in roles.items():
        if arm.elbow is None:
            continue
        x, res, forward = _arm_zero(kin, arm, q0)
        if res > ZERO_TOL:
            undecided.append(f"{side} arm: no configuration hangs it straight down with the elbow axis lateral "
                             f"(residual {res:.2g}); its offsets are left at the URDF zero")
            continue
        if not forward:
            undecided.append(f"{side} arm: with the arm hanging straight, the range of the elbow {names[arm.elbow]} "
                             f"bends the forearm backward")
        for j, v in zip(arm.shoulder + [arm.elbow], x):
            iq = model.joints[j].idx_q
            offsets[j] = q_star[iq] = _snap(_wrap(float(v), model.lowerPositionLimit[iq], model.upperPositionLimit[iq]))
    kin.run(q_star)

    # the anatomical angles, by axis at q*
    mapper = _Mapper(kin, notes, undecided)
    _map_chain(mapper, torso, "torso", True)
    if torso:
        notes.append(f"torso (root to the arms' common body): {', '.join(names[j] for j in torso)}")
    heads = [j for j in children[chest] if j not in arms.values()] if arms else []
    neck = _main_chain(max(heads, key=kin.mass), children) if heads else []
    _map_chain(mapper, neck, "neck", False)
    if neck:
        notes.append(f"neck (the heaviest other branch of the arms' common body): {', '.join(names[j] for j in neck)}")
    for side in SIDES:
        if side in roles:
            notes.append(_map_arm(mapper, roles[side], offsets))
    kin.run(q0)
    passive = _passive_joints(srdf) if srdf is not None else set()
    for j in upper:
        if names[j] in passive:
            mapper.drive.pop(j, None)
            mapper.reason[j] = "passive in the SRDF"
        elif j not in mapper.drive and j not in mapper.reason:
            in_arm = any(a.root in model.supports[j] for a in roles.values())
            mapper.reason[j] = ("on a foot" if j not in tree else "beyond the wrist (hand or fingers)" if in_arm
                                else "not on the torso, neck or arm chains")
    if mapper.drive.get(torso_yaw, ("",))[0] != "torso_yaw":
        undecided.append(f"{names[torso_yaw]} (torso_yaw) is not driven by the dancer's torso_yaw")
    for j, (angle, _, off) in sorted(mapper.drive.items()):
        iq = model.joints[j].idx_q
        if off and not model.lowerPositionLimit[iq] <= off <= model.upperPositionLimit[iq]:
            notes.append(f"{names[j]} -> {angle}: offset {off:.7f} rad (the arm hanging straight) lies outside its "
                         f"limits [{model.lowerPositionLimit[iq]:.4f}, {model.upperPositionLimit[iq]:.4f}]")
        elif off:
            notes.append(f"{names[j]} -> {angle}: offset {off:.7f} rad, the joint value with the arm hanging straight")
    if any(a.split("_")[-2] in ("torso", "neck", "wrist") for a, _, _ in mapper.drive.values()):
        notes.append("torso, neck and wrist offsets are 0: the URDF zero taken as upright, the head level and the hand "
                     "in line with the forearm, palm facing the thigh (not checked)")
    held = {j: mapper.reason[j] for j in upper if j not in mapper.drive}
    for why in dict.fromkeys(held.values()):
        notes.append(f"held ({why}): {', '.join(names[j] for j in held if held[j] == why)}")
    return torso_yaw, mapper.drive, held


def _standing(model: pin.Model, upper: list[int], drive: dict[str, dict], notes: list[str]) -> dict[str, float]:
    """Standing upper-body pose [rad] (joint -> value, zeros left out, rounded to 1e-4 rad).

    Anatomical angles: shoulder roll STANDING_ABDUCTION outward (positive on the left,
    negative on the right: the same rule on both sides), elbow flexion STANDING_ELBOW, the
    others 0 (q = offset); held joints at 0. Every value is then brought LIMIT_MARGIN inside
    the URDF limits (the middle of a range narrower than twice the margin).
    """
    pose, moved = {}, []
    for j in upper:
        n = model.names[j]
        iq = model.joints[j].idx_q
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        v = 0.0
        if n in drive:
            d = drive[n]
            angle = 0.0
            if d["angle"].endswith("_shoulder_roll"):
                angle = STANDING_ABDUCTION if d["angle"].startswith("left") else -STANDING_ABDUCTION
            elif d["angle"].endswith("_elbow"):
                angle = STANDING_ELBOW
            v = d["sign"] * angle + d["offset"]
        m = min(LIMIT_MARGIN, (hi - lo) / 2)
        inside = min(max(v, lo + m), hi - m)
        if abs(inside - v) > 1e-12:
            moved.append(f"{n} {v:.4f} -> {inside:.4f} (limits [{lo:.4f}, {hi:.4f}])")
        r = min(max(round(inside, 4), lo), hi)
        if r != 0.0:
            pose[n] = r
    notes.append(f"standing pose: arms abducted {math.degrees(STANDING_ABDUCTION):.0f} deg, elbows flexed "
                 f"{math.degrees(STANDING_ELBOW):.0f} deg, other angles 0")
    if moved:
        notes.append(f"standing pose brought {LIMIT_MARGIN} rad inside the limits [rad]: {'; '.join(moved)}")
    return pose


__all__ = ["RerootNeeded", "Structure", "draft_structure"]
