"""Robot registry: loading, standing posture, URDF limits, sole measurement, TOML checking."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.errors import FrameNotFound, RobotNotFound
from ocp_dance.robots import (
    Robot,
    RobotConfigError,
    anatomical_axis,
    describe_robots,
    list_robots,
    load_robot,
    measure_sole,
)
from ocp_dance.robots.registry import CONFIG_DIR, DEFAULT_ARMATURE
from ocp_dance.robots.stance import joint_axis

ROBOTS = ["talos", "g1"]


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request) -> Robot:
    return load_robot(request.param)


def _sole(robot: Robot, q: np.ndarray, i: int) -> pin.SE3:
    """Sole centre placement computed independently of Robot.sole_placement."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    fid = robot.model.getFrameId(robot.sole_frames[i])
    return data.oMf[fid] * pin.SE3(np.eye(3), robot.sole_offsets[i])


def test_list_robots():
    """The registry lists the two shipped robots, and describes each on one line."""
    assert {"talos", "g1"} <= set(list_robots())
    lines = describe_robots()
    assert len(lines) == len(list_robots())
    assert all("\n" not in line and "nq=" in line and "h_w=" in line for line in lines)


def test_loads_with_free_flyer(robot: Robot):
    """The model has a free-flyer root; index arrays point at the named joints."""
    m = robot.model
    assert m.joints[1].shortname() == "JointModelFreeFlyer"
    assert robot.nq == m.nq and robot.nv == m.nv == m.nq - 1
    for i, side in enumerate(("left", "right")):
        names = robot.leg_joints[side]
        assert [m.joints[m.getJointId(n)].idx_q for n in names] == list(robot.leg_q[i])
        assert m.joints[m.getJointId(robot.knee_joints[i])].idx_q == robot.knee_q[i]
    assert len(robot.upper_body_joints) + 12 == m.njoints - 2
    assert robot.mass > 20 and 0.5 < robot.leg_length < 1.0
    assert robot.execution.theta_s == pytest.approx(math.radians(6.0))


def test_standing_posture(robot: Robot):
    """Standing: soles on z = 0 and flat, symmetric, parallel, knees bent, root at h_w."""
    q = robot.standing_q()
    left, right = _sole(robot, q, 0), _sole(robot, q, 1)
    for s in (left, right):
        assert abs(s.translation[2]) < 1e-6
        assert np.allclose(s.rotation[:, 2], [0, 0, 1], atol=1e-6)  # flat
        assert np.allclose(s.rotation[:, 0], [1, 0, 0], atol=1e-6)  # parallel, forward
    assert left.translation[1] == pytest.approx(-right.translation[1], abs=1e-6)
    assert left.translation[0] == pytest.approx(right.translation[0], abs=1e-6)
    assert left.translation[1] == pytest.approx(robot.foot_y, abs=1e-6) and robot.foot_y > 0.05
    assert q[2] == pytest.approx(robot.execution.h_w, abs=1e-6)
    assert q[1] == pytest.approx(0.0, abs=1e-9) and np.allclose(q[3:7], [0, 0, 0, 1])
    assert np.all(robot.knee_margin(q) > robot.execution.theta_s)
    assert np.all(q[7:] >= robot.q_lower - 1e-9) and np.all(q[7:] <= robot.q_upper + 1e-9)
    # Robot.sole_placement agrees with the independent computation
    assert np.allclose(robot.sole_placement(q, "left").homogeneous, left.homogeneous, atol=1e-12)
    # CoM above the sole centres (feet_x = "com")
    com = pin.centerOfMass(robot.model, robot.model.createData(), q)
    assert com[0] == pytest.approx(left.translation[0], abs=1e-6)


def test_extended_legs_above_h_w(robot: Robot):
    """The standing height is below the extended-leg height, which has straight knees."""
    assert robot.execution.h_w < robot.extended_waist_height
    q = robot.standing_q(robot.extended_waist_height - 1e-4)
    assert np.all(robot.knee_margin(q) < robot.execution.theta_s)


def test_limits_match_urdf(robot: Robot):
    """Position and velocity limits equal the URDF's (parsed here with xml.etree)."""
    root = ET.parse(robot.urdf_path).getroot()
    limits = {}
    for j in root.iter("joint"):
        if j.get("type") in ("revolute", "prismatic"):
            lim = j.find("limit")
            limits[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")), float(lim.get("velocity")))
    assert set(limits) == set(robot.actuated_joints)
    for k, name in enumerate(robot.actuated_joints):
        lo, hi, vel = limits[name]
        assert robot.q_lower[k] == pytest.approx(lo, abs=1e-12), name
        assert robot.q_upper[k] == pytest.approx(hi, abs=1e-12), name
        assert robot.v_max[k] == pytest.approx(vel, abs=1e-12), name


def test_sole_size_matches_collision_geometry(robot: Robot):
    """The TOML's sole size and offsets match measure_sole on the collision model (5 mm)."""
    for i in range(2):
        m = measure_sole(robot.model, robot.geometry_model, robot.sole_frames[i])
        assert np.allclose(m.size, robot.sole_size, atol=5e-3), (m.size, robot.sole_size)
        assert np.allclose(m.centre, robot.sole_offsets[i], atol=5e-3), (m.centre, robot.sole_offsets[i])


def test_measure_sole_box():
    """Known answer: a box foot 0.2 x 0.1 x 0.04 m centred 0.03 m above the frame origin."""
    import coal

    model = pin.Model()
    model.addFrame(pin.Frame("sole", 0, 0, pin.SE3(np.eye(3), np.array([0.01, 0, -0.05])), pin.FrameType.OP_FRAME))
    geom = pin.GeometryModel()
    geom.addGeometryObject(pin.GeometryObject("foot", 0, 0, pin.SE3(np.eye(3), np.array([0.02, 0, -0.03])),
                                              coal.Box(0.2, 0.1, 0.04)))
    m = measure_sole(model, geom, "sole")
    assert np.allclose(m.size, [0.2, 0.1]) and np.allclose(m.centre, [0.01, 0.0, 0.0])


def test_upper_body_map_axes(robot: Robot):
    """Each driven joint turns about its anatomical angle's axis (times sign) at angle 0."""
    m = robot.model
    q = robot.base_configuration()
    for j, d in robot.upper_body_map.items():
        q[m.joints[m.getJointId(j)].idx_q] = d.offset
    for j, d in robot.upper_body_map.items():
        a = joint_axis(m, m.getJointId(j), q, world=True)
        assert a @ (d.sign * anatomical_axis(d.angle)) > 0.95, (j, d, a)
    assert set(robot.upper_body_map) | set(robot.upper_body_hold) == set(robot.upper_body_joints)


def test_torso_yaw_is_vertical(robot: Robot):
    """The torso-yaw joint turns about the vertical."""
    a = joint_axis(robot.model, robot.model.getJointId(robot.torso_yaw_joint), pin.neutral(robot.model), world=True)
    assert abs(a[2]) > 0.999


def test_unknown_robot_lists_known():
    """An unknown name raises RobotNotFound naming the known robots."""
    with pytest.raises(RobotNotFound) as e:
        load_robot("asimo")
    assert "talos" in str(e.value) and "g1" in str(e.value)


def _variant(tmp_path, old: str, new: str, name: str = "variant.toml"):
    text = (CONFIG_DIR / "talos.toml").read_text()
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


def test_unknown_key_is_one_line(tmp_path):
    """An unknown key gives one line naming the file and the key."""
    p = _variant(tmp_path, "h_w = 0.97", "h_w = 0.97\nh_x = 1.0")
    with pytest.raises(RobotConfigError) as e:
        load_robot(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and "execution.h_x" in msg


def test_missing_frame_lists_frames(tmp_path):
    """A sole frame missing from the URDF raises FrameNotFound with file, key and frames."""
    p = _variant(tmp_path, 'frame = "left_sole_link"', 'frame = "left_foot_plate"')
    with pytest.raises(FrameNotFound) as e:
        load_robot(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and "feet.left.frame" in msg and "right_sole_link" in msg


@pytest.mark.parametrize(
    "old,new,key",
    [
        ("h_w = 0.97\n", "\n", "execution.h_w"),  # missing key
        ("dt = 0.005", 'dt = "fast"', "execution.dt"),  # wrong type
        ('knee = "leg_left_4_joint"', 'knee = "leg_left_knee"', "joints.left.knee"),  # unknown joint
        ('"head_1_joint", "head_2_joint",\n]', '"head_1_joint",\n]', "joints.upper_body"),  # incomplete
        ("sole_size = [0.2043, 0.1241]", "sole_size = [0.2043]", "feet.sole_size"),
        ("h_w = 0.97", "h_w = 1.2", "execution.h_w"),  # above the extended legs
        ("armature_from_srdf = true", "armature_from_srdf = true\narmature = { leg_left_9_joint = 0.1 }",
         "actuators.armature.leg_left_9_joint"),  # not a joint
        ("armature_from_srdf = true", "armature_from_srdf = true\narmature_default = -0.01",
         "actuators.armature_default"),  # negative
        ("armature_from_srdf = true", 'armature_from_srdf = "yes"', "actuators.armature_from_srdf"),
        ("armature_from_srdf = true", "armature_from_srdf = true\nrotor = 1", "actuators.rotor"),
        ("[feet.left]", "[contact]\nsolref = [0.0015, 1.0]\n\n[feet.left]", "contact.solref"),  # < 2 sim steps
    ],
)
def test_bad_toml_names_key(tmp_path, old, new, key):
    """Missing keys, wrong types, unknown joints: one line naming the file and the key."""
    p = _variant(tmp_path, old, new)
    with pytest.raises(RobotConfigError) as e:
        load_robot(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and key in msg, msg


def test_third_robot_is_one_toml(tmp_path):
    """A robot defined by one TOML file elsewhere (absolute URDF, other h_w) loads and stands."""
    talos = load_robot("talos")
    text = (CONFIG_DIR / "talos.toml").read_text()
    text = text.replace('urdf = "talos_data/robots/talos_reduced.urdf"', f'urdf = "{talos.urdf_path}"')
    text = text.replace('srdf = "talos_data/srdf/talos.srdf"\n', "").replace("h_w = 0.97", "h_w = 1.0")
    text = text.replace("armature_from_srdf = true", "armature = { leg_left_4_joint = 0.2 }")
    p = tmp_path / "tall_talos.toml"
    p.write_text('name = "tall_talos"\n' + text)
    r = load_robot(str(p))
    assert r.name == "tall_talos" and r.srdf_path is None and r.nq == talos.nq
    q = r.standing_q()
    assert q[2] == pytest.approx(1.0, abs=1e-6)
    assert abs(_sole(r, q, 0).translation[2]) < 1e-6
    assert np.all(r.knee_margin(q) < talos.knee_margin(talos.standing_q()))
    # no rotor data but one joint's: armature_default elsewhere
    arm = {r.model.names[j]: r.model.armature[r.model.joints[j].idx_v] for j in range(2, r.model.njoints)}
    assert arm.pop("leg_left_4_joint") == 0.2 and set(arm.values()) == {DEFAULT_ARMATURE}


def test_armature_is_the_robots_rotor_data():
    """Talos' armature is its SRDF's ``<rotor_params>`` (read here with the standard XML
    parser: rotor inertia x gear ratio^2); joints it does not list get the default. G1's is
    the TOML's table (Unitree's motors: knee 7520-22, 0.0251 kg m^2)."""
    talos = load_robot("talos")
    m = talos.model
    listed = {e.get("name"): float(e.get("mass")) * float(e.get("gear_ratio")) ** 2
              for e in ET.parse(talos.srdf_path).getroot().find("rotor_params")}
    for j in range(2, m.njoints):
        expect = listed.get(m.names[j], DEFAULT_ARMATURE)
        assert m.armature[m.joints[j].idx_v] == pytest.approx(expect, rel=1e-12), m.names[j]
    assert listed["leg_left_4_joint"] == pytest.approx(0.1) and "gripper_left_joint" not in listed
    assert np.all(m.armature[:6] == 0)
    g1 = load_robot("g1").model
    assert g1.armature[g1.joints[g1.getJointId("left_knee_joint")].idx_v] == pytest.approx(0.025102)
    assert g1.armature[g1.joints[g1.getJointId("left_wrist_yaw_joint")].idx_v] == pytest.approx(0.00425)


def test_non_physical_inertia_is_balanced_as_mujoco_does():
    """A body whose principal moments violate A + B >= C (example-robot-data's Romeo has two)
    is given their mean, the value MuJoCo's own balanceinertia compiles (checked against
    MuJoCo); mass and centre of mass are kept, physical bodies are not touched."""
    import mujoco
    import numpy as np
    import pinocchio as pin

    from ocp_dance.robots.registry import balance_inertias

    model = pin.Model(load_robot("talos").model)
    j = model.getJointId("arm_right_4_joint")
    bad = np.diag([0.66e-3, 0.68e-3, 6.57e-3])
    model.inertias[j] = pin.Inertia(0.57, np.array([0.01, 0.0, -0.02]), bad)
    before = [model.inertias[i].copy() for i in range(model.njoints)]
    notes = balance_inertias(model)
    assert len(notes) == 1 and "arm_right_4_joint" in notes[0] and "A + B < C" in notes[0]
    ev = np.linalg.eigvalsh(model.inertias[j].inertia)
    spec = mujoco.MjSpec()
    spec.compiler.balanceinertia = True
    b = spec.worldbody.add_body(name="b", mass=0.57, explicitinertial=True, inertia=np.diag(bad).tolist())
    b.add_geom(size=[0.01, 0, 0])
    assert np.allclose(ev, mujoco.MjSpec.compile(spec).body_inertia[1], rtol=1e-9)
    assert model.inertias[j].mass == 0.57 and np.allclose(model.inertias[j].lever, [0.01, 0.0, -0.02])
    assert all(model.inertias[i] == before[i] for i in range(model.njoints) if i != j)


def test_zero_inertia_gets_a_small_balls_and_mujoco_compiles_it():
    """A body with mass and no inertia (iCub's reduced URDF has several) gets a 10 mm ball's of
    its mass; MuJoCo compiles the robot (it refuses zero moments)."""
    import numpy as np
    import pinocchio as pin

    from ocp_dance.robots.registry import POINT_BODY_RADIUS_M, balance_inertias

    model = pin.Model(load_robot("talos").model)
    j = model.getJointId("arm_right_4_joint")
    model.inertias[j] = pin.Inertia(0.5, np.zeros(3), np.zeros((3, 3)))
    notes = balance_inertias(model)
    assert len(notes) == 1 and "ball" in notes[0]
    assert np.allclose(model.inertias[j].inertia, 0.4 * 0.5 * POINT_BODY_RADIUS_M ** 2 * np.eye(3))
    icub = load_robot("icub")
    assert sum("no inertia" in n or "ball" in n for n in icub.model_notes) >= 3
    from ocp_dance.sim.model import build_model

    assert build_model(icub).model.nbody == icub.model.njoints


def test_example_robot_outside_the_registry_loads_and_simulates():
    """examples/romeo.toml (Romeo, written from the README, not in the registry): it loads, its
    two non-physical bodies are balanced and said, its hip yaws (+-15 deg, 0.32 rad/s) are
    found for the turn limits, and MuJoCo builds its model with Pinocchio's masses."""
    from pathlib import Path

    import mujoco

    from ocp_dance.scale import hip_yaws
    from ocp_dance.sim.model import build_model

    robot = load_robot(Path(__file__).resolve().parent.parent / "examples" / "romeo.toml")
    assert robot.name == "romeo" and len(robot.model_notes) == 2
    h = hip_yaws(robot)
    assert h["left"]["joint"] == "LHipYaw" and h["right"]["joint"] == "RHipYaw"
    assert h["left"]["range"] == pytest.approx((-0.2618, 0.2618), abs=1e-4) and h["left"]["speed"] == pytest.approx(0.32)
    sim = build_model(robot)
    mass = float(sum(sim.model.body_mass))
    assert mass == pytest.approx(robot.mass, rel=1e-9)
    assert isinstance(sim.model, mujoco.MjModel)
