"""draft_structure: a robot's structure from its URDF alone.

Checked against the hand-written TOMLs (Talos, G1; Romeo's example where it is wrong), on iCub
(whose root frame faces backward) and on small synthetic URDFs (T-pose arms, toes, no feet,
five-joint legs). The forward-kinematics checks here are independent of the module: they
turn each driven joint and measure how its body rotates.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.resources import erd_path
from ocp_dance.robots import anatomical_axis, load_robot
from ocp_dance.robots.draft_structure import LIMIT_MARGIN, Structure, draft_structure
from ocp_dance.robots.registry import CONFIG_DIR, build_collision_model
from ocp_dance.robots.soles import geometry_points

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
URDFS = {
    "icub": "icub_description/robots/icub_reduced.urdf",
    "romeo": "romeo_description/urdf/romeo_small.urdf",
}


def _model(path: Path) -> tuple[pin.Model, pin.GeometryModel]:
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    return model, build_collision_model(model, path)


@pytest.fixture(scope="module")
def drafts() -> dict[str, tuple[pin.Model, Structure]]:
    """name -> (model from the URDF alone, its draft)."""
    out = {}
    for name in ("talos", "g1"):
        model, geom = _model(load_robot(name).urdf_path)
        out[name] = (model, draft_structure(model, geom))
    for name, rel in URDFS.items():
        model, geom = _model(erd_path(rel))
        out[name] = (model, draft_structure(model, geom))
    return out


def _q(model: pin.Model, values: dict[str, float]) -> np.ndarray:
    q = pin.neutral(model)
    for n, v in values.items():
        q[model.joints[model.getJointId(n)].idx_q] = v
    return q


def _anatomical_zero(model: pin.Model, s: Structure) -> np.ndarray:
    return _q(model, {j: d["offset"] for j, d in s.drive.items()})


def _body_axes(s: Structure) -> np.ndarray:
    """Columns: the body frame's forward, left, up in the root frame."""
    c, si = math.cos(s.heading), math.sin(s.heading)
    return np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# Talos and G1 against their hand-written TOMLs


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_matches_hand_written_toml(drafts, name):
    """Legs, knees, ankles, torso yaw, upper body, hold and the drive map equal the TOML's
    (offsets within 1e-3 rad); sole centres within 5 mm in the foot body, sizes within 5 mm."""
    model, s = drafts[name]
    robot = load_robot(name)
    assert s.heading == 0.0 and s.undecided == []
    for i, side in enumerate(("left", "right")):
        assert s.legs[side] == list(robot.leg_joints[side])
        assert s.knees[side] == robot.knee_joints[i] and s.ankles[side] == robot.ankle_joints[i]
        mine = model.frames[model.getFrameId(s.feet[side])]
        theirs = model.frames[model.getFrameId(robot.sole_frames[i])]
        assert mine.parentJoint == theirs.parentJoint
        centre = mine.placement.act(np.array(s.sole_offset[side]))
        assert np.allclose(centre, theirs.placement.act(robot.sole_offsets[i]), atol=5e-3)
    assert np.allclose(s.sole_size, robot.sole_size, atol=5e-3)
    assert s.torso_yaw == robot.torso_yaw_joint
    assert s.upper_body == list(robot.upper_body_joints)
    assert s.hold == list(robot.upper_body_hold)
    assert set(s.drive) == set(robot.upper_body_map)
    for j, d in robot.upper_body_map.items():
        assert (s.drive[j]["angle"], s.drive[j]["sign"]) == (d.angle, d.sign), j
        assert s.drive[j]["offset"] == pytest.approx(d.offset, abs=1e-3), j


def test_g1_elbow_is_straight_at_half_pi(drafts):
    """G1's elbow is at 90 deg at q = 0 and straight at q = pi/2: offset pi/2, sign -1 (the
    forearm swings forward as q decreases); the standing elbows are 30 deg flexed."""
    _, s = drafts["g1"]
    for side in ("left", "right"):
        d = s.drive[f"{side}_elbow_joint"]
        assert d["sign"] == -1 and d["offset"] == pytest.approx(math.pi / 2, abs=1e-7)
        assert s.standing_upper_body[f"{side}_elbow_joint"] == pytest.approx(math.pi / 2 - math.radians(30), abs=1e-4)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_standing_pose_makes_a_loadable_robot(drafts, name, tmp_path):
    """The hand-written TOML with the draft's standing pose loads and stands (the loader checks
    the limits and solves the standing posture)."""
    _, s = drafts[name]
    text = (CONFIG_DIR / f"{name}.toml").read_text()  # its URDF path resolves from anywhere
    head, rest = text.split("[standing.upper_body]\n", 1)
    pose = "".join(f"{j} = {v}\n" for j, v in s.standing_upper_body.items())
    p = tmp_path / f"{name}.toml"
    p.write_text(head + "[standing.upper_body]\n" + pose + "\n" + rest[rest.index("\n[") + 1:])
    drafted = load_robot(p)
    assert drafted.standing_upper_body == s.standing_upper_body
    q = drafted.standing_q()
    assert np.all(q[7:] >= drafted.q_lower - 1e-9) and np.all(q[7:] <= drafted.q_upper + 1e-9)


# --------------------------------------------------------------------------------------------
# Independent forward-kinematics checks (every robot)


def _check_drive_axes(model: pin.Model, s: Structure) -> None:
    """At the anatomical zero (every drive at its offset), turning a driven joint by +angle
    (q += sign * 0.1) rotates its body by 0.1 rad about the angle's anatomical axis in the
    robot's body frame (heading), within 30 deg."""
    data = model.createData()
    B = _body_axes(s)
    q0 = _anatomical_zero(model, s)
    pin.forwardKinematics(model, data, q0)
    R0 = {j: data.oMi[model.getJointId(j)].rotation.copy() for j in s.drive}
    for j, d in s.drive.items():
        q = q0.copy()
        q[model.joints[model.getJointId(j)].idx_q] += d["sign"] * 0.1
        pin.forwardKinematics(model, data, q)
        w = pin.log3(data.oMi[model.getJointId(j)].rotation @ R0[j].T) / 0.1  # world rotation vector
        assert np.linalg.norm(w) == pytest.approx(1.0, abs=1e-9)
        assert w @ (B @ anatomical_axis(d["angle"])) > math.cos(math.radians(30)), (j, d, w)


def _check_arms_hang(model: pin.Model, s: Structure) -> None:
    """At the anatomical zero each arm hangs straight down (shoulder roll joint -> elbow -> last
    driven arm joint, each within 15 deg of the downward vertical) and the elbow's larger range
    is a flexion that moves the hand forward (toward the body frame's x)."""
    data = model.createData()
    q0 = _anatomical_zero(model, s)
    B = _body_axes(s)
    for side in ("left", "right"):
        role = {d["angle"]: j for j, d in s.drive.items() if d["angle"].startswith(side + "_")}
        shoulder, elbow, hand = role[f"{side}_shoulder_roll"], role[f"{side}_elbow"], list(role.values())[-1]
        pin.forwardKinematics(model, data, q0)
        o = {j: data.oMi[model.getJointId(j)].translation.copy() for j in (shoulder, elbow, hand)}
        for a, b in ((shoulder, elbow), (elbow, hand)):
            u = (o[b] - o[a]) / np.linalg.norm(o[b] - o[a])
            assert u @ [0, 0, -1] > math.cos(math.radians(15)), (a, b, u)
        iq = model.joints[model.getJointId(elbow)].idx_q
        off = s.drive[elbow]["offset"]
        up, down = model.upperPositionLimit[iq] - off, off - model.lowerPositionLimit[iq]
        step = 0.5 if up >= down else -0.5
        assert max(up, down) > 1.0 and step * s.drive[elbow]["sign"] > 0  # its larger range is a flexion
        q = q0.copy()
        q[iq] += step
        pin.forwardKinematics(model, data, q)
        moved = data.oMi[model.getJointId(hand)].translation - o[hand]
        assert moved @ B[:, 0] > 0.02, (side, moved)


@pytest.mark.parametrize("name", ["talos", "g1", "icub", "romeo"])
def test_drives_turn_about_their_anatomical_axes(drafts, name):
    """Every drive's +angle turns its body about the anatomical axis (G1's and iCub's shoulder
    pitch axes are tilted 15-16 deg, Romeo's 26 deg: within the 30 deg match)."""
    _check_drive_axes(*drafts[name])


@pytest.mark.parametrize("name", ["talos", "g1", "icub", "romeo"])
def test_arms_hang_straight_at_the_anatomical_zero(drafts, name):
    """The drive offsets hang the arms straight down, elbows flexing forward."""
    _check_arms_hang(*drafts[name])


# --------------------------------------------------------------------------------------------
# iCub: complete, but its root frame faces backward and its collision meshes load turned


def test_icub_is_complete(drafts):
    """iCub: every joint placed, every upper-body joint driven, the torso yaw is the last
    torso joint (pitch -> roll -> yaw), the standing pose is inside the limits with the margin
    (its elbow range [0.096, 1.85] and shoulder roll range [0, 2.81] exclude or bound q = 0)."""
    model, s = drafts["icub"]
    assert s.legs["left"] == ["l_hip_pitch", "l_hip_roll", "l_hip_yaw", "l_knee", "l_ankle_pitch", "l_ankle_roll"]
    assert s.knees == {"left": "l_knee", "right": "r_knee"}
    assert s.ankles == {"left": "l_ankle_pitch", "right": "r_ankle_pitch"}
    assert s.feet == {"left": "l_sole", "right": "r_sole"}
    assert s.torso_yaw == "torso_yaw" and s.upper_body[:3] == ["torso_pitch", "torso_roll", "torso_yaw"]
    assert s.hold == [] and set(s.drive) == set(s.upper_body) and len(s.upper_body) == model.njoints - 2 - 12
    assert {d["angle"] for d in s.drive.values()} >= {"left_shoulder_pitch", "left_elbow", "right_wrist_yaw"}
    for j in s.upper_body:
        iq = model.joints[model.getJointId(j)].idx_q
        lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        v = s.standing_upper_body.get(j, 0.0)
        assert lo + LIMIT_MARGIN - 1e-4 <= v <= hi - LIMIT_MARGIN + 1e-4, (j, v, lo, hi)
    assert s.standing_upper_body["l_elbow"] == pytest.approx(math.radians(30), abs=1e-4)
    assert s.standing_upper_body["l_shoulder_roll"] == s.standing_upper_body["r_shoulder_roll"] == pytest.approx(
        math.radians(10), abs=1e-4)


def test_icub_faces_backward(drafts):
    """iCub's root frame has x backward and y to the robot's right (its l_* leg is at y < 0):
    its knees (used by the draft) and, independently, its elbows flex toward the root's -x.
    The draft keeps the robot's own left as 'left' and notes the root turn (root_yaw_deg)."""
    model, s = drafts["icub"]
    data = model.createData()
    assert s.heading == pytest.approx(math.pi)
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    assert data.oMf[model.getFrameId(s.feet["left"])].translation[1] < -0.05
    for elbow, hand in (("l_elbow", "l_wrist_yaw"), ("r_elbow", "r_wrist_yaw")):
        iq = model.joints[model.getJointId(elbow)].idx_q
        x = []
        for v in (model.lowerPositionLimit[iq], model.lowerPositionLimit[iq] + 1.0):
            pin.forwardKinematics(model, data, _q(model, {elbow: v}))
            x.append(data.oMi[model.getJointId(hand)].translation[0])
        assert x[1] < x[0] - 0.05  # flexing the elbow moves the hand to the root's -x
    assert any("faces backward" in n and "root_yaw_deg = 180" in n for n in s.notes)


def test_icub_collada_meshes_are_read_z_up(drafts):
    """iCub's Collada collision meshes declare Y_UP; Pinocchio's loader keeps the file's raw
    coordinates, so build_collision_model turns them z-up (the ROS reading): the thigh mesh then
    spans hip to knee along z, and the measured sole is longer than wide, both feet alike. A
    mesh read raw fails the first check (the thigh lies along a horizontal axis)."""
    model, s = drafts["icub"]
    geom = build_collision_model(model, erd_path(URDFS["icub"]))
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    gdata = geom.createData()
    pin.updateGeometryPlacements(model, data, geom, gdata)
    k = [i for i, g in enumerate(geom.geometryObjects) if g.parentJoint == model.getJointId("l_hip_yaw")][0]
    pts = geometry_points(geom.geometryObjects[k].geometry, gdata.oMg[k])
    z = {n: data.oMi[model.getJointId(n)].translation[2] for n in ("l_hip_yaw", "l_knee")}
    hip_to_knee = z["l_hip_yaw"] - z["l_knee"]
    assert np.ptp(pts[:, 2]) > 0.8 * hip_to_knee > np.ptp(pts[:, 0])
    raw = geometry_points(geom.geometryObjects[k].geometry,
                          gdata.oMg[k] * pin.SE3(pin.rpy.rpyToMatrix(-np.pi / 2, 0, 0), np.zeros(3)))
    assert np.ptp(raw[:, 2]) < 0.6 * hip_to_knee
    assert s.sole_size[0] > 2 * s.sole_size[1]
    assert s.undecided == []


# --------------------------------------------------------------------------------------------
# Romeo: its example TOML's arm offsets do not hang the arm


def test_romeo_example_offsets_do_not_hang_the_arm(drafts):
    """examples/romeo.toml sets the shoulder pitch to pi/2 and the elbow roll to -pi/2 for the
    arm hanging; Romeo's URDF turns the shoulder pitch frame by 25 deg about z (rpy -0.159,
    -0.073, -0.425), so there the upper arm is 16 deg from the vertical and the elbow axis 37
    deg from the lateral. The draft's offsets hang it straight (the elbow roll's then lies
    beyond its +-2.094 rad limit: Romeo cannot reach the exact anatomical zero)."""
    model, s = drafts["romeo"]
    robot = load_robot(EXAMPLES / "romeo.toml")
    data = model.createData()

    def arm(q):
        pin.forwardKinematics(model, data, q)
        o = {n: data.oMi[model.getJointId(n)] for n in ("LShoulderPitch", "LElbowYaw")}
        u = o["LElbowYaw"].translation - o["LShoulderPitch"].translation
        return u / np.linalg.norm(u), o["LElbowYaw"].rotation[:, 2]

    u, elbow = arm(_q(model, {j: d.offset for j, d in robot.upper_body_map.items()}))
    assert math.degrees(math.acos(-u[2])) > 10 and abs(elbow[1]) < math.cos(math.radians(30))
    u, elbow = arm(_anatomical_zero(model, s))
    assert math.degrees(math.acos(-u[2])) < 1 and abs(elbow[1]) > math.cos(math.radians(1))
    twist = model.joints[model.getJointId("LElbowRoll")].idx_q
    assert abs(s.drive["LElbowRoll"]["offset"]) > model.upperPositionLimit[twist]


# --------------------------------------------------------------------------------------------
# Synthetic URDFs


def _link(name: str, mass: float = 1.0, box: tuple | None = None, at: tuple = (0, 0, 0)) -> str:
    geo = ""
    if box:
        geo = (f'<collision><origin xyz="{at[0]} {at[1]} {at[2]}"/><geometry><box size="{box[0]} {box[1]} {box[2]}"/>'
               f'</geometry></collision>')
    return (f'<link name="{name}"><inertial><origin xyz="{at[0]} {at[1]} {at[2]}"/><mass value="{mass}"/>'
            f'<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>{geo}</link>')


def _joint(name: str, parent: str, child: str, axis: str, xyz=(0, 0, 0), rpy=(0, 0, 0), limits=(-2.0, 2.0)) -> str:
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/><axis xyz="{axis}"/>'
            f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="100" velocity="5"/></joint>')


def _humanoid(path: Path, legs: int | None = 6, t_pose: bool = False, toe: bool = False, torso: bool = True,
              toe_drop: float = 0.0, slid: bool = False, foot_turned: bool = False, asym: float = 0.0,
              chest_root: bool = False, floor_root: bool = False, quarter_turn: bool = False,
              continuous: tuple = (), elbow_limits: tuple = (-2.5, 0.0)) -> Path:
    """A box humanoid: pelvis root, legs (hip yaw, roll, pitch, knee, ankle pitch, roll; ``legs=5``
    drops the hip yaw; None: no legs), a torso yaw, two arms (shoulder pitch, roll, yaw, elbow,
    wrist yaw; ``t_pose``: horizontal at q = 0, elbow axis vertical), a neck yaw.

    Variants: ``toe`` a toe joint on each foot, its box ``toe_drop`` [m] below the sole; ``slid``
    joint origins slid along their own axes off the limb lines (iCub v2.5's elbow 4 cm, a shoulder
    pitch 10 cm inside the chest); ``foot_turned`` the foot link frames turned a quarter turn
    about y (z forward); ``asym`` [m] the right hip yaw origin that much forward of the left's
    mirror; ``chest_root`` the chest is the URDF's root, the pelvis hangs from it by the torso yaw
    (the legs share it); ``floor_root`` a root link at the floor, the pelvis fixed to it;
    ``quarter_turn`` a root link turned a quarter turn about z (the robot faces its +y), the
    pelvis fixed to it; ``continuous`` joints made continuous."""
    parts = [_link("pelvis", 5.0, (0.2, 0.25, 0.1))]
    for s, y in (("l", 0.1), ("r", -0.1)):
        if legs is not None:
            hips = [("hip_yaw", "0 0 1"), ("hip_roll", "1 0 0"), ("hip_pitch", "0 1 0")][6 - legs:]
            parent = "pelvis"
            for k, (n, ax) in enumerate(hips):
                child = f"{s}_thigh" if k == len(hips) - 1 else f"{s}_{n}_link"
                at = (asym if s == "r" else 0.0, y, -0.05) if k == 0 else (0, 0, 0)
                parts += [_joint(f"{s}_{n}", parent, child, ax, at)]
                if child != f"{s}_thigh":
                    parts.append(_link(child, 0.5))
                parent = child
            parts += [_link(f"{s}_thigh", 3.0, (0.08, 0.08, 0.3), (0, 0, -0.2)),
                      _link(f"{s}_shank", 2.0, (0.07, 0.07, 0.3), (0, 0, -0.2)),
                      _joint(f"{s}_knee", f"{s}_thigh", f"{s}_shank", "0 1 0", (0, 0, -0.4), limits=(0.0, 2.5)),
                      _link(f"{s}_ankle", 0.3),
                      _joint(f"{s}_ankle_pitch", f"{s}_shank", f"{s}_ankle", "0 1 0", (0, 0, -0.4))]
            if foot_turned:  # the foot frame's z forward, x down: Ry(pi/2)
                parts += [_link(f"{s}_foot", 1.0, (0.04, 0.1, 0.22), (0.05, 0, 0.03)),
                          _joint(f"{s}_ankle_roll", f"{s}_ankle", f"{s}_foot", "0 0 1", rpy=(0, math.pi / 2, 0))]
            else:
                parts += [_link(f"{s}_foot", 1.0, (0.22, 0.1, 0.04), (0.03, 0, -0.05)),
                          _joint(f"{s}_ankle_roll", f"{s}_ankle", f"{s}_foot", "1 0 0")]
            if toe:
                parts += [_link(f"{s}_toe", 0.1, (0.06, 0.1, 0.02), (0.03, 0, 0.005 - toe_drop)),
                          _joint(f"{s}_toe_joint", f"{s}_foot", f"{s}_toe", "0 1 0", (0.14, 0, -0.06))]
    chest = "chest" if torso else "pelvis"
    if torso:
        parts.append(_link("chest", 10.0, (0.2, 0.3, 0.35), (0, 0, 0.2)))
        parts.append(_joint("torso_yaw_joint", "chest", "pelvis", "0 0 1", (0, 0, -0.1)) if chest_root else
                     _joint("torso_yaw_joint", "pelvis", "chest", "0 0 1", (0, 0, 0.1)))
    parts += [_link("head", 2.0, (0.15, 0.15, 0.15), (0, 0, 0.1)),
              _joint("neck_yaw_joint", chest, "head", "0 0 1", (0, 0, 0.45))]
    for s, sg in (("l", 1), ("r", -1)):
        roll_rpy = (sg * math.pi / 2, 0, 0) if t_pose else (0, 0, 0)
        roll_lim = (-1.8, 1.6) if sg > 0 else (-1.6, 1.8)
        if not t_pose:
            roll_lim = (-0.3, 2.8) if sg > 0 else (-2.8, 0.3)
        inner, slide = (0.1, 0.04) if slid else (0.0, 0.0)  # shoulder pitch origin inside the chest; elbow slid out
        parts += [_link(f"{s}_sp", 0.3),
                  _joint(f"{s}_shoulder_pitch", chest, f"{s}_sp", "0 1 0", (0, sg * (0.2 - inner), 0.35)),
                  _link(f"{s}_sr", 0.3),
                  _joint(f"{s}_shoulder_roll", f"{s}_sp", f"{s}_sr", "1 0 0", (0, sg * inner, 0), rpy=roll_rpy,
                         limits=roll_lim),
                  _link(f"{s}_upper_arm", 1.5, (0.06, 0.06, 0.2), (0, 0, -0.12)),
                  _joint(f"{s}_shoulder_yaw", f"{s}_sr", f"{s}_upper_arm", "0 0 1"),
                  _link(f"{s}_forearm", 1.0, (0.05, 0.05, 0.2), (0, -slide, -0.1)),
                  _joint(f"{s}_elbow", f"{s}_upper_arm", f"{s}_forearm", "0 1 0", (0, slide, -0.25), limits=elbow_limits),
                  _link(f"{s}_hand", 0.4, (0.04, 0.08, 0.1), (0, 0, -0.06)),
                  _joint(f"{s}_wrist_yaw", f"{s}_forearm", f"{s}_hand", "0 0 1", (0, -slide, -0.22))]
    if floor_root or quarter_turn:
        parts.append(_link("base", 0.0))
        parts.append(f'<joint name="base_fixed" type="fixed"><parent link="base"/><child link="pelvis"/>'
                     f'<origin xyz="0 0 {0.87 if floor_root else 0.0}" rpy="0 0 {math.pi / 2 if quarter_turn else 0.0}"/>'
                     f'</joint>')
    text = "".join(parts)
    for n in continuous:
        text = text.replace(f'<joint name="{n}" type="revolute">', f'<joint name="{n}" type="continuous">')
    path.write_text('<?xml version="1.0"?><robot name="box">' + text + "</robot>")
    return path


def _draft(path: Path, srdf: Path | None = None) -> tuple[pin.Model, Structure]:
    model, geom = _model(path)
    return model, draft_structure(model, geom, srdf)


def test_box_humanoid(tmp_path):
    """The box humanoid: everything found, nothing undecided; its sole is the foot box."""
    model, s = _draft(_humanoid(tmp_path / "box.urdf"))
    assert s.undecided == [] and s.heading == 0.0
    assert s.legs["left"] == ["l_hip_yaw", "l_hip_roll", "l_hip_pitch", "l_knee", "l_ankle_pitch", "l_ankle_roll"]
    assert s.knees["right"] == "r_knee" and s.ankles["right"] == "r_ankle_pitch" and s.torso_yaw == "torso_yaw_joint"
    assert s.feet == {"left": "l_foot", "right": "r_foot"}
    assert s.sole_offset["left"] == pytest.approx([0.03, 0.0, -0.07]) and s.sole_size == pytest.approx([0.22, 0.1])
    assert s.drive["neck_yaw_joint"] == {"angle": "neck_yaw", "sign": 1, "offset": 0.0}
    assert s.drive["l_elbow"] == {"angle": "left_elbow", "sign": -1, "offset": 0.0}
    assert s.drive["r_shoulder_pitch"]["angle"] == "right_shoulder_pitch" and s.hold == []
    assert s.standing_upper_body == {"l_shoulder_roll": 0.1745, "l_elbow": -0.5236,
                                     "r_shoulder_roll": -0.1745, "r_elbow": -0.5236}


def test_t_pose_arms_get_their_hanging_offsets(tmp_path):
    """Arms horizontal at q = 0 (elbow axis vertical there): the anatomical zero is found by
    forward kinematics, shoulder roll -pi/2 on the left and +pi/2 on the right; the drives turn
    about their anatomical axes from there and the arms hang."""
    model, s = _draft(_humanoid(tmp_path / "t.urdf", t_pose=True))
    assert s.undecided == []
    for side, offset in (("l", -math.pi / 2), ("r", math.pi / 2)):
        d = s.drive[f"{side}_shoulder_roll"]
        assert d["angle"].endswith("_shoulder_roll") and d["sign"] == 1
        assert d["offset"] == pytest.approx(offset, abs=1e-7)
    assert s.drive["l_elbow"]["angle"] == "left_elbow"
    assert s.standing_upper_body["l_shoulder_roll"] == pytest.approx(math.radians(10) - math.pi / 2, abs=1e-4)
    _check_drive_axes(model, s)
    _check_arms_hang(model, s)


def test_toes_are_reported(tmp_path):
    """A toe joint on each foot: the legs stay the six joints to the foot, the toes are upper-body
    joints (the loader's rule), held, and said undecided."""
    _, s = _draft(_humanoid(tmp_path / "toes.urdf", toe=True))
    assert s.legs["left"][-1] == "l_ankle_roll" and {"l_toe_joint", "r_toe_joint"} <= set(s.hold)
    assert "l_toe_joint" in s.upper_body
    assert sum("foot carries joints" in u for u in s.undecided) == 2 and len(s.undecided) == 2


def test_srdf_passive_joints_are_held(tmp_path):
    """A joint the SRDF calls passive is held, not driven."""
    srdf = tmp_path / "box.srdf"
    srdf.write_text('<?xml version="1.0"?><robot name="box"><passive_joint name="l_wrist_yaw"/></robot>')
    _, s = _draft(_humanoid(tmp_path / "box.urdf"), srdf)
    assert "l_wrist_yaw" in s.hold and "l_wrist_yaw" not in s.drive and "r_wrist_yaw" in s.drive
    assert any("passive in the SRDF" in n for n in s.notes)


@pytest.mark.parametrize("kwargs, words", [
    (dict(legs=None), "through shared joints (torso_yaw_joint)"),  # the hands are lowest, below the torso yaw
    (dict(legs=None, torso=False), "ends a chain of 5 joints"),
    (dict(legs=5), "ends a chain of 5 joints from the root (l_hip_roll, l_hip_pitch, l_knee"),
])
def test_unusable_urdf_raises_one_line(tmp_path, kwargs, words):
    """No feet (a torso with two arms, with or without a torso joint) or five-joint legs: one
    ValueError line saying why (the joints of the chain it found)."""
    path = _humanoid(tmp_path / "bad.urdf", **kwargs)
    with pytest.raises(ValueError) as e:
        _draft(path)
    msg = str(e.value)
    assert "\n" not in msg and words in msg, msg


# --------------------------------------------------------------------------------------------
# URDFs of other robots' shapes (each a general cause met on a real humanoid URDF)


def _loaded(path: Path, tmp_path: Path):
    """(draft, robot loaded from the draft's TOML): the model by the loader's own reading
    (urdf_model), the TOML rendered as robot init renders it with a provisional h_w."""
    from ocp_dance.robots.draft import HRP2, _render
    from ocp_dance.robots.registry import _build, urdf_model

    model, _ = urdf_model(path)
    s = draft_structure(model, build_collision_model(model, path))
    text = _render("box", str(path), None, s, dict(HRP2, h_w=0.01), {k: k for k in HRP2} | {"h_w": "h_w"}, [])
    return s, _build(tmp_path / "box.toml", text)


def _stands(robot) -> np.ndarray:
    """The robot stands 5 cm below its extended legs with both soles flat on the floor, the left
    one at y > 0, each sole's x forward (the world's)."""
    q = robot.standing_q(robot.extended_waist_height - 0.05)
    for i, side in enumerate(("left", "right")):
        M = robot.sole_placement(q, side)
        assert np.allclose(M.rotation, np.eye(3), atol=1e-8) and abs(M.translation[2]) < 1e-8
        assert (M.translation[1] > 0) == (i == 0)
    return q


def test_joint_origins_slid_along_their_axes(tmp_path):
    """Joint origins placed elsewhere on their axes (iCub v2.5's elbow 3.4 cm off the forearm,
    Gene01's shoulder pitch 10 cm inside the chest): the elbow is still the elbow, the shoulder
    y-x-z, the arms hang at the anatomical zero and every drive turns about its axis."""
    model, s = _draft(_humanoid(tmp_path / "slid.urdf", slid=True))
    assert s.undecided == [] and s.hold == []
    for side, sd in (("l", "left"), ("r", "right")):
        assert s.drive[f"{side}_elbow"]["angle"] == f"{sd}_elbow"
        assert [s.drive[f"{side}_shoulder_{a}"]["angle"] for a in ("pitch", "roll", "yaw")] == \
            [f"{sd}_shoulder_pitch", f"{sd}_shoulder_roll", f"{sd}_shoulder_yaw"]
    _check_drive_axes(model, s)
    _check_arms_hang(model, s)


def test_root_turned_a_quarter_turn(tmp_path):
    """A root link turned 90 deg about z (the robot faces the root's +y; ARMAR-4's root faces
    -y): heading +pi/2, the legs found along the root's x, the same draft as the straight one, and
    the loader (root_yaw_deg = 90) stands it facing +x."""
    model, s = _draft(_humanoid(tmp_path / "turned.urdf", quarter_turn=True))
    _, plain = _draft(_humanoid(tmp_path / "plain.urdf"))
    assert s.heading == pytest.approx(math.pi / 2) and s.undecided == []
    assert (s.legs, s.knees, s.feet, s.drive, s.hold) == (plain.legs, plain.knees, plain.feet, plain.drive, plain.hold)
    assert s.sole_size == pytest.approx(plain.sole_size) and any("quarter turn" in n for n in s.notes)
    _check_drive_axes(model, s)
    s2, robot = _loaded(tmp_path / "turned.urdf", tmp_path)
    assert robot.root_yaw == pytest.approx(math.pi / 2)
    _stands(robot)


def test_lowest_toe_makes_the_body_before_it_the_foot(tmp_path):
    """A toe link 11 mm below the sole (the lowest body, 7 joints from the root): the foot is the
    body of the leg's 6th joint, the toe a held joint it carries."""
    _, s = _draft(_humanoid(tmp_path / "toes.urdf", toe=True, toe_drop=0.016))
    assert s.legs["left"][-1] == "l_ankle_roll" and s.feet == {"left": "l_foot", "right": "r_foot"}
    assert {"l_toe_joint", "r_toe_joint"} <= set(s.hold)
    assert sum("is the foot, the rest a toe" in n for n in s.notes) == 2
    assert sum("foot carries joints" in u for u in s.undecided) == 2 and len(s.undecided) == 2


def test_turned_foot_frames_get_a_turned_sole_frame(tmp_path):
    """Foot link frames laid along other axes (z forward, ARMAR-4's): the sole is that frame
    turned by right angles (feet.<side>.rpy), measured in the turned frame (the foot box's 0.22 x
    0.1 m bottom); the loader adds the turned frame and stands the robot on flat soles."""
    _, s = _draft(_humanoid(tmp_path / "turned_feet.urdf", foot_turned=True))
    assert s.undecided == [] and s.feet == {"left": "l_foot", "right": "r_foot"}
    assert s.sole_rpy["left"] == s.sole_rpy["right"] and len(s.sole_rpy["left"]) == 3
    assert s.sole_size == pytest.approx([0.22, 0.1]) and s.sole_offset["left"] == pytest.approx([0.03, 0.0, -0.07])
    _, robot = _loaded(tmp_path / "turned_feet.urdf", tmp_path)
    assert robot.sole_frames == ("l_foot#sole", "r_foot#sole")
    _stands(robot)


def test_legs_that_differ_by_a_tenth_of_a_millimetre_stand(tmp_path):
    """The right hip 0.1 mm forward of the left's mirror (iCub's URDFs): both knees straight is one
    equation too many; the loader's extended-leg stance keeps one knee at its value (the other a
    hair more bent) and the robot stands."""
    s, robot = _loaded(_humanoid(tmp_path / "asym.urdf", asym=1e-4), tmp_path)
    assert robot.extended_waist_height > 0.8 and min(robot.knee_margin(_stands(robot))) > 0.1


def test_continuous_joints_become_revolute(tmp_path):
    """Continuous joints (Pinocchio: two configuration values) in the neck and a wrist: the
    loader's reading makes them revolute about the same axis within +/- pi, effort and velocity
    kept; the draft drives them and the robot loads, noting the change."""
    from ocp_dance.robots.registry import CONTINUOUS_LIMIT, urdf_model

    path = _humanoid(tmp_path / "cont.urdf", continuous=("neck_yaw_joint", "l_wrist_yaw"))
    raw = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    model, notes = urdf_model(path)
    assert raw.nq == model.nq + 2 and raw.nv == model.nv and len(notes) == 1 and "l_wrist_yaw" in notes[0]
    for n in ("neck_yaw_joint", "l_wrist_yaw"):
        jm = model.joints[model.getJointId(n)]
        assert jm.nq == 1 and model.upperPositionLimit[jm.idx_q] == CONTINUOUS_LIMIT
        assert model.effortLimit[jm.idx_v] == 100.0
    assert [f.name for f in model.frames] == [f.name for f in raw.frames]
    assert pin.computeTotalMass(model) == pytest.approx(pin.computeTotalMass(raw))
    with pytest.raises(ValueError, match="joints the robot loader cannot list"):
        draft_structure(raw, build_collision_model(raw, path))
    s, robot = _loaded(path, tmp_path)
    assert s.drive["neck_yaw_joint"]["angle"] == "neck_yaw" and s.drive["l_wrist_yaw"]["angle"] == "left_wrist_yaw"
    assert any("continuous" in n for n in robot.model_notes)
    _stands(robot)


def _ascii_stl(path: Path, size: tuple) -> None:
    """A box mesh of ``size`` [m] centred on the origin (ASCII STL)."""
    h = np.asarray(size) / 2
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6),
             (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    out = ["solid box"]
    for f in faces:
        out += ["facet normal 0 0 0", "outer loop"] + [f"vertex {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v[list(f)]]
        out += ["endloop", "endfacet"]
    path.write_text("\n".join(out + ["endsolid box"]) + "\n")


def test_meshes_resolve_beside_the_urdf_and_missing_ones_are_one_line(tmp_path):
    """Foot meshes as package://box_description/meshes/foot.stl with the package unpacked
    anywhere (the URDF in its urdf/ folder) and as a path relative to the URDF: found in the
    folders above the URDF; a missing mesh is one line naming it."""
    from ocp_dance.robots.registry import RobotConfigError

    pkg = tmp_path / "unpacked" / "box_description"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    _ascii_stl(pkg / "meshes" / "foot.stl", (0.22, 0.1, 0.04))
    text = _humanoid(tmp_path / "box.urdf").read_text()
    box = '<box size="0.22 0.1 0.04"/>'
    assert text.count(box) == 2
    for rel, name in (("package://box_description/meshes/foot.stl", "pkg.urdf"), ("../meshes/foot.stl", "rel.urdf")):
        urdf = pkg / "urdf" / name
        urdf.write_text(text.replace(box, f'<mesh filename="{rel}"/>'))
        model, s = _draft(urdf)
        assert s.sole_size == pytest.approx([0.22, 0.1], abs=1e-6), rel
    bad = pkg / "urdf" / "bad.urdf"
    bad.write_text(text.replace(box, '<mesh filename="package://box_description/meshes/gone.stl"/>', 1))
    model = pin.buildModelFromUrdf(str(bad), pin.JointModelFreeFlyer())
    with pytest.raises(ValueError) as e:
        build_collision_model(model, bad)
    assert "\n" not in str(e.value) and "gone.stl" in str(e.value) and "collision geometry" in str(e.value)
    _, robot = _loaded(pkg / "urdf" / "pkg.urdf", tmp_path)
    (pkg / "meshes" / "foot.stl").unlink()
    with pytest.raises(RobotConfigError) as e:  # the loader reads meshes when first asked: one line too
        robot.geometry_model
    assert "\n" not in str(e.value) and "foot.stl" in str(e.value) and "urdf" in str(e.value)


@pytest.mark.parametrize("kwargs, strip, words", [
    (dict(chest_root=True), False, "shared joints (torso_yaw_joint)"),  # Booster T1: the trunk is the root
    (dict(floor_root=True), False, "root link base lies 0.820 m below the hips"),  # ARMAR-4: a root at the floor
    ({}, True, "no collision geometry below its root link"),  # visual meshes only (example-robot-data's human)
])
def test_roots_and_geometry_the_loader_cannot_use_are_one_line(tmp_path, kwargs, strip, words):
    """The legs hanging from a waist joint below the root, a root link at the floor, no collision
    geometry: one ValueError line saying what the URDF needs."""
    import re

    path = _humanoid(tmp_path / "bad.urdf", **kwargs)
    if strip:
        path.write_text(re.sub(r"<collision>.*?</collision>", "", path.read_text()))
    with pytest.raises(ValueError) as e:
        _draft(path)
    msg = str(e.value)
    assert "\n" not in msg and words in msg, msg


def test_h_w_where_single_support_needs_the_least(tmp_path):
    """No height inside the joint limits keeps single support within the effort fraction (Romeo's
    38 N m knees): h_w goes where it needs the least, inside the limits; within the effort limits
    there that is a note (decided, with less margin), beyond them it is undecided."""
    from ocp_dance.robots.draft import _execution
    from ocp_dance.robots.feasible import height_ranges

    _, robot = _loaded(_humanoid(tmp_path / "box.urdf"), tmp_path)
    least = min(s.effort_ratio for s in height_ranges(robot, effort_fraction=0.01).samples if s.effort_ratio is not None)
    for scale in (1.0, 0.9 * least):  # then effort limits lowered until single support exceeds them everywhere
        robot.model.effortLimit[:] *= scale
        hr = height_ranges(robot, effort_fraction=0.01)
        assert hr.limits is not None and hr.effort is None
        notes, undecided = [], []
        ex, _ = _execution(robot, hr, notes, undecided)
        lo, hi = hr.limits
        at = hr.at(ex["h_w"])
        said = undecided if at.effort_ratio > 1.0 else [n for n in notes if n.startswith("execution.h_w")]
        assert lo < ex["h_w"] < hi and len(said) == 1 and "where it needs the least" in said[0]
        assert (len(undecided) == 1) == (scale != 1.0), (scale, at.effort_ratio)
        inside = [s for s in hr.samples if lo + 0.01 <= s.h <= hi - 0.01]
        assert at.effort_ratio <= min(s.effort_ratio for s in inside) + 0.01


def test_a_urdf_pinocchio_cannot_read_is_one_line(tmp_path):
    """A spherical joint (pybullet's humanoid): urdfdom's own several lines on standard error are
    caught and the error is one line with the parser's last complaints."""
    from ocp_dance.robots.registry import urdf_model

    text = _humanoid(tmp_path / "box.urdf").read_text()
    bad = tmp_path / "spherical.urdf"
    bad.write_text(text.replace('<joint name="neck_yaw_joint" type="revolute">',
                                '<joint name="neck_yaw_joint" type="spherical">'))
    with pytest.raises(ValueError) as e:
        urdf_model(bad)
    msg = str(e.value)
    assert "\n" not in msg and "no known type [spherical]" in msg, msg


def test_visual_meshes_serve_when_a_urdf_has_no_collision_geometry(tmp_path):
    """The box humanoid with every <collision> made a <visual> (URDFs exported with visual meshes
    only): the loader and the draft take the visual geometry, with the same feet and soles."""
    from ocp_dance.robots.registry import has_collision_geometry

    path = _humanoid(tmp_path / "box.urdf")
    vis = tmp_path / "vis.urdf"
    vis.write_text(path.read_text().replace("<collision>", "<visual>").replace("</collision>", "</visual>"))
    assert has_collision_geometry(path) and not has_collision_geometry(vis)
    _, s0 = _draft(path)
    model, s1 = _draft(vis)
    assert s1.feet == s0.feet and s1.legs == s0.legs and s1.undecided == []
    assert s1.sole_size == pytest.approx(s0.sole_size) and s1.sole_offset == s0.sole_offset
    from ocp_dance.robots.draft import draft_robot

    d = draft_robot(vis, tmp_path / "vis.toml")
    assert any("no <collision> element" in n for n in d.notes)


def test_symmetric_elbow_keeps_the_upper_arm_twist_inside_its_limits(tmp_path):
    """Arms horizontal at q = 0 and an elbow bending as far either way (Booster T1's +-2.27 rad):
    the arm hangs with its upper-arm twist at 0, inside its +-2 rad limits, not half a turn
    (out of them); the elbow's flexion is then its negative range, and it bends the hand forward."""
    model, s = _draft(_humanoid(tmp_path / "t.urdf", t_pose=True, elbow_limits=(-2.5, 2.5)))
    assert s.undecided == []
    data = model.createData()
    q0 = _anatomical_zero(model, s)
    for side in ("l", "r"):
        twist = s.drive[f"{side}_shoulder_yaw"]
        assert twist["angle"].endswith("_shoulder_yaw") and twist["offset"] == pytest.approx(0.0, abs=1e-7)
        elbow = s.drive[f"{side}_elbow"]
        assert elbow["angle"].endswith("_elbow") and elbow["offset"] == pytest.approx(0.0, abs=1e-7)
        iq = model.joints[model.getJointId(f"{side}_elbow")].idx_q
        hand = model.getJointId(f"{side}_wrist_yaw")
        pin.forwardKinematics(model, data, q0)
        x0 = data.oMi[hand].translation[0]
        q = q0.copy()
        q[iq] += elbow["sign"] * 0.5  # anatomical flexion +0.5 rad
        pin.forwardKinematics(model, data, q)
        assert data.oMi[hand].translation[0] > x0 + 0.05
    _check_drive_axes(model, s)
