"""`ocp-dance robot init` and `robot check`: the registry's iCub is exactly what init drafts from
its URDF and check accepts it; Talos and G1 drafted from their URDFs match the hand-written
files where it matters; bad robot files are one line each naming the field (and, for h_w, the
feasible range); `robots` lists a TOML it is given."""

import re
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.resources import erd_path
from ocp_dance.robots import load_robot
from ocp_dance.robots.draft import draft_robot, write_draft
from ocp_dance.robots.registry import CONFIG_DIR, _build

ICUB_URDF = "icub_description/robots/icub_reduced.urdf"


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ocp_dance.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def test_registry_icub_is_the_untouched_draft_and_check_accepts_it(tmp_path):
    out = tmp_path / "icub.toml"
    p = _cli("robot", "init", erd_path(ICUB_URDF), "--out", out)
    assert p.returncode == 0, p.stderr
    assert "undecided" not in p.stdout
    assert out.read_text() == (CONFIG_DIR / "icub.toml").read_text()  # no hand edits in the registry's file
    assert not out.with_suffix(".srdf").exists()
    again = _cli("robot", "init", erd_path(ICUB_URDF), "--out", out)  # nothing overwritten without --force
    assert again.returncode == 2 and "--force" in again.stderr and again.stderr.count("\n") == 1
    p = _cli("robot", "check", out, "--figure", tmp_path / "icub.png", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "is usable" in p.stdout and (tmp_path / "icub.png").stat().st_size > 10_000
    r = load_robot(out)
    assert r.root_yaw == pytest.approx(np.pi)  # its URDF root faces backward
    q = r.standing_q()
    for i, side in enumerate(("left", "right")):  # standing faces +x: each sole's x axis is the world's
        M = r.sole_placement(q, side)
        assert np.allclose(M.rotation, np.eye(3), atol=1e-9) and (M.translation[1] > 0) == (i == 0)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_init_on_talos_and_g1_matches_the_hand_written_files(tmp_path, name):
    hand = load_robot(name)
    out = tmp_path / f"{name}.toml"
    d = draft_robot(hand.urdf_path, out, srdf=hand.srdf_path)
    assert d.undecided == []
    write_draft(d, out)
    r = _build(out)
    assert r.leg_joints == hand.leg_joints and r.knee_joints == hand.knee_joints
    assert r.ankle_joints == hand.ankle_joints and r.torso_yaw_joint == hand.torso_yaw_joint
    assert r.upper_body_joints == hand.upper_body_joints and r.upper_body_hold == hand.upper_body_hold
    assert {j: (v.angle, v.sign) for j, v in r.upper_body_map.items()} == \
        {j: (v.angle, v.sign) for j, v in hand.upper_body_map.items()}
    assert np.max(np.abs(r.sole_size - hand.sole_size)) <= 0.005
    for i in range(2):
        def centre(rb):  # sole centre in the foot body's frame (the frames may differ)
            f = rb.model.frames[rb.sole_frame_ids[i]]
            return (f.placement * pin.SE3(np.eye(3), rb.sole_offsets[i])).translation
        assert np.linalg.norm(centre(r) - centre(hand)) <= 0.005
    assert abs(r.execution.h_w - hand.execution.h_w) <= 0.03
    if name == "talos":  # the SRDF's rotor parameters; G1's hand-written armature is Unitree's motor data, in no file
        assert np.isclose(r.model.armature, hand.model.armature).all()
    else:
        assert any("armature" in n for n in d.notes)


@pytest.fixture(scope="module")
def g1_text():
    return (CONFIG_DIR / "g1.toml").read_text()


@pytest.mark.parametrize("edit, field, extra", [
    (('frame = "left_ankle_roll_link"', 'frame = "left_foot_sole"'), "feet.left.frame", "left_ankle_roll_link"),
    (('knee = "left_knee_joint"', 'knee = "left_knee"'), "joints.left.knee", "left_knee_joint"),
    (("\nh_w = 0.695", "\nh_w = 0.50"), "execution.h_w", r"allow h_w in \[0\.5\d\d, 0\.7\d\d\] m"),
    (("\nh_w = 0.695", "\nh_w = 0.80"), "execution.h_w", r"\[0\.5\d\d, 0\.7\d\d\] m"),
])
def test_bad_robot_files_are_one_line_naming_the_field(tmp_path, g1_text, edit, field, extra):
    assert edit[0] in g1_text
    bad = tmp_path / "g1_bad.toml"
    bad.write_text(g1_text.replace(edit[0], edit[1], 1))
    p = _cli("robot", "check", bad, cwd=tmp_path)
    assert p.returncode == 2, p.stdout
    lines = [ln for ln in p.stderr.splitlines() if ln]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"{bad}: {field}:" in lines[0] and re.search(extra, lines[0]), lines[0]
    assert not list(tmp_path.glob("*.png"))  # nothing written for a bad file


def test_init_on_a_urdf_without_feet_is_one_line(tmp_path):
    urdf = tmp_path / "arms.urdf"
    link = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" ' \
           'iyz="0"/></inertial><collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision></link>'
    joint = '<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/><origin xyz="0 {3} 0"/>' \
            '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>'
    urdf.write_text('<robot name="arms">' + link.format("torso") + link.format("l_arm") + link.format("r_arm")
                    + joint.format("l_j", "torso", "l_arm", 0.2) + joint.format("r_j", "torso", "r_arm", -0.2)
                    + "</robot>")
    out = tmp_path / "arms.toml"
    p = _cli("robot", "init", urdf, "--out", out)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and str(urdf) in p.stderr, p.stderr
    assert not out.exists()


def test_robots_lists_a_toml_it_is_given():
    p = _cli("robots", CONFIG_DIR / "g1.toml")
    assert p.returncode == 0
    assert p.stdout.count("g1 ") >= 2 and "icub" in p.stdout and "talos" in p.stdout


def test_sole_speed_limit_puts_the_limiting_joint_at_its_limit():
    """The vertical sole speed the leg's velocity limits allow (v_v's cap in the draft), checked
    with Pinocchio's forward kinematics of velocity: at those joint rates the sole moves straight
    up at that speed, without turning, and the limiting joint runs at its limit; a joint made 10x
    slower lowers the speed 10x when it is the one that sets it."""
    from ocp_dance.robots.draft import sole_speed_limit

    r = load_robot("g1")
    q = r.standing_q()
    m, d = r.model, r.model.createData()
    v, joint = sole_speed_limit(r, q, "left")
    iv = [m.joints[m.getJointId(j)].idx_v for j in r.leg_joints["left"]]
    J = pin.computeFrameJacobian(m, d, q, r.sole_frame_ids[0], pin.LOCAL_WORLD_ALIGNED)
    qd = np.zeros(m.nv)
    qd[iv] = np.linalg.solve(J[:, iv], [0, 0, v, 0, 0, 0])
    pin.forwardKinematics(m, d, q, qd)
    tw = pin.getFrameVelocity(m, d, r.sole_frame_ids[0], pin.LOCAL_WORLD_ALIGNED)
    assert np.allclose(tw.linear, [0, 0, v], atol=1e-9) and np.allclose(tw.angular, 0, atol=1e-9)
    ratio = np.abs(qd[iv]) / m.velocityLimit[iv]
    assert ratio.max() == pytest.approx(1.0) and r.leg_joints["left"][int(np.argmax(ratio))] == joint
    k = m.joints[m.getJointId(joint)].idx_v
    m.velocityLimit[k] /= 10
    try:
        v2, joint2 = sole_speed_limit(r, q, "left")
    finally:
        m.velocityLimit[k] *= 10
    assert joint2 == joint and v2 == pytest.approx(v / 10)
