"""A URDF re-rooted at another link (``root_link``): the same robot, checked against Pinocchio
on the original URDF; robot init re-roots trunk-rooted and floor-rooted humanoids by itself,
the drafts load and stand, and exports give the URDF's own root link."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.robots import load_robot
from ocp_dance.robots.registry import RobotConfigError, _build, package_dirs
from ocp_dance.robots.reroot import URDF_ROOT_FRAME, reroot_urdf, urdf_root_link

from test_draft_structure import _humanoid


def _same_robot(path, link, trials=5, seed=0):
    """Largest difference, over random joint angles, of every collision geometry's placement,
    the CoM and the URDF root link's frame, all seen from ``link``'s frame, between Pinocchio's
    model of the URDF and of its re-rooted text (joints matched by name)."""
    here = path.resolve().parent
    dirs = package_dirs() + [str(d) for d in (here, *here.parents)]
    xml = reroot_urdf(path, link)
    m0 = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    m1 = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    g0 = pin.buildGeomFromUrdf(m0, str(path), pin.COLLISION, package_dirs=dirs)
    g1 = pin.buildGeomFromUrdfString(m1, xml, pin.COLLISION, package_dirs=dirs)
    assert sorted(m0.names) == sorted(n for n in m1.names) and g0.ngeoms == g1.ngeoms > 0
    assert pin.computeTotalMass(m0) == pytest.approx(pin.computeTotalMass(m1), abs=1e-12)
    assert m1.frames[m1.frames[m1.getFrameId(link)].parentFrame].parentJoint == 1  # the new root body
    d0, d1, gd0, gd1 = m0.createData(), m1.createData(), g0.createData(), g1.createData()
    rng = np.random.default_rng(seed)
    root0 = urdf_root_link(path)
    worst = 0.0
    for _ in range(trials):
        q0 = pin.neutral(m0)
        lo, hi = m0.lowerPositionLimit[7:], m0.upperPositionLimit[7:]
        q0[7:] = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3))
        q1 = pin.neutral(m1)
        for j in range(2, m0.njoints):
            q1[m1.joints[m1.getJointId(m0.names[j])].idx_q] = q0[m0.joints[j].idx_q]
        pin.framesForwardKinematics(m0, d0, q0)
        pin.framesForwardKinematics(m1, d1, q1)
        pin.updateGeometryPlacements(m0, d0, g0, gd0)
        pin.updateGeometryPlacements(m1, d1, g1, gd1)
        A0, A1 = d0.oMf[m0.getFrameId(link)].inverse(), d1.oMf[m1.getFrameId(link)].inverse()
        for k, go in enumerate(g1.geometryObjects):
            M0 = A0 * gd0.oMg[g0.getGeometryId(go.name)]
            worst = max(worst, np.abs(M0.homogeneous - (A1 * gd1.oMg[k]).homogeneous).max())
        c0, c1 = A0.act(pin.centerOfMass(m0, d0, q0)), A1.act(pin.centerOfMass(m1, d1, q1))
        R0 = A0 * d0.oMf[m0.getFrameId(root0)]
        R1 = A1 * d1.oMf[m1.getFrameId(URDF_ROOT_FRAME)]
        worst = max(worst, np.abs(c0 - c1).max(), np.abs(R0.homogeneous - R1.homogeneous).max())
    return worst


@pytest.mark.parametrize("robot, link", [("g1", "torso_link"), ("talos", "leg_left_4_link"), ("icub", "l_foot")])
def test_rerooted_urdf_is_the_same_robot(robot, link):
    """Rooted at the torso across G1's waist, at Talos' left shin across hip and knee, at iCub's
    foot across its whole leg: every geometry, the CoM and the old root where they were."""
    assert _same_robot(load_robot(robot).urdf_path, link) < 1e-12


def test_rerooted_prismatic_and_fixed_joints(tmp_path):
    """A prismatic and a fixed joint on the path, origins turned and offset, and links without
    an <origin>: the same robot."""
    path = _humanoid(tmp_path / "h.urdf", chest_root=True, floor_root=False)
    text = path.read_text().replace('<joint name="torso_yaw_joint" type="revolute">',
                                    '<joint name="torso_yaw_joint" type="prismatic">')
    text = text.replace("</robot>", '<link name="tip"/><joint name="tip_fixed" type="fixed"><parent link="l_foot"/>'
                                    '<child link="tip"/><origin xyz="0.1 0.02 -0.03" rpy="0.3 -0.2 0.1"/></joint>'
                                    "</robot>")
    path.write_text(text)
    assert _same_robot(path, "pelvis") < 1e-12
    assert _same_robot(path, "tip") < 1e-12


def test_bad_root_link_is_one_line(tmp_path):
    g1 = load_robot("g1")
    text = g1.config_path.read_text().replace('urdf = "', 'root_link = "nope"\nurdf = "', 1)
    text = text.replace('urdf = "g1_description', f'urdf = "{g1.urdf_path.parent.parent.parent}/g1_description', 1)
    with pytest.raises(RobotConfigError) as e:
        _build(tmp_path / "g1.toml", text)
    msg = str(e.value)
    assert "\n" not in msg and "root_link" in msg and "'nope' is not a link" in msg and "pelvis" in msg


@pytest.mark.parametrize("kwargs, root", [(dict(chest_root=True), "pelvis"), (dict(floor_root=True), "pelvis")])
def test_init_reroots_humanoids_whose_legs_do_not_start_at_the_root(tmp_path, kwargs, root):
    """Booster T1's shape (the trunk the root, the legs below a waist joint) and ARMAR-4's (a root
    link at the floor): robot init roots the draft at the link the legs branch from; it loads,
    stands with flat soles, and its export gives the URDF root link's pose."""
    from ocp_dance.export import _joint_columns, _urdf_root
    from ocp_dance.robots.draft import draft_robot, write_draft

    path = _humanoid(tmp_path / "h.urdf", **kwargs)
    out = tmp_path / "h.toml"
    d = draft_robot(path, out)
    assert f'root_link = "{root}"' in d.toml and d.undecided == []
    write_draft(d, out)
    r = load_robot(out, cache=False)
    assert r.root_link == root and r.model.names[2] != "torso_yaw_joint" or kwargs.get("floor_root")
    q = r.standing_q()
    for side in ("left", "right"):
        M = r.sole_placement(q, side)
        assert np.allclose(M.rotation, np.eye(3), atol=1e-8) and abs(M.translation[2]) < 1e-8
    # the export's root is the URDF's own root link: where Pinocchio puts it on the original URDF
    m0 = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    d0, d1 = m0.createData(), r.model.createData()
    n = 3
    Q = np.repeat(q[None], n, 0)
    Q[:, 0] += np.linspace(0, 0.2, n)
    Q[:, 7:] += np.linspace(0, 0.1, n)[:, None]
    cols = _joint_columns(r)
    res = SimpleNamespace(t=np.arange(n) * 0.01, root_pos=Q[:, :3], root_rot=Q[:, 3:7],
                          dof_pos=np.array([[qq[iq] for _, iq, _, _ in cols] for qq in Q]))
    pos, rot = _urdf_root(r, res)
    for i in range(n):
        q0 = pin.neutral(m0)
        q0[:3], q0[3:7] = pos[i], rot[i]
        for j in range(2, m0.njoints):
            q0[m0.joints[j].idx_q] = Q[i][r.model.joints[r.model.getJointId(m0.names[j])].idx_q]
        pin.framesForwardKinematics(m0, d0, q0)
        pin.framesForwardKinematics(r.model, d1, Q[i])
        for f in ("l_foot", "r_foot", "head"):
            assert np.allclose(d0.oMf[m0.getFrameId(f)].homogeneous, d1.oMf[r.model.getFrameId(f)].homogeneous,
                               atol=1e-9), f


def test_leg_chains_of_a_rerooted_robot_whose_joint_is_named_like_a_link(tmp_path):
    """Booster T1 names a joint and a link ``Waist``; re-rooted, the leg chains and the OCP's
    reduced twin lock that joint, and Pinocchio's reduced model would hold two frames of one name:
    they still build, and each chain's sole centre is the robot's."""
    from ocp_dance.robots.draft import draft_robot, write_draft
    from ocp_dance.robots.leg_ik import _chains

    path = _humanoid(tmp_path / "h.urdf", chest_root=True)
    path.write_text(path.read_text().replace('name="torso_yaw_joint"', 'name="chest"'))
    out = tmp_path / "h.toml"
    d = draft_robot(path, out)
    write_draft(d, out)
    r = load_robot(out, cache=False)
    assert r.root_link == "pelvis" and sum(f.name == "chest" for f in r.model.frames) == 2
    q = r.standing_q()
    q[7:] += 0.05
    for i, c in enumerate(_chains(r)):
        data = c.model.createData()
        pin.framesForwardKinematics(c.model, data, q[c.q_of])
        M = r.sole_placement(q, ("left", "right")[i])
        assert np.allclose(data.oMf[c.fid].homogeneous, M.homogeneous, atol=1e-12)
    from ocp_dance.ocp.twin import CasadiTwin  # the OCP's reduced twin locks it too

    for free in (r.leg_joints["left"] + r.leg_joints["right"],  # the joint named like a link locked, or moving
                 [n for n in r.actuated_joints if n != "neck_yaw_joint"]):
        twin, q_idx, _ = CasadiTwin.reduced(r.model, free, q)
        assert twin.model.nq == 7 + len(free) and len(q_idx) == 7 + len(free)
        assert sorted(f.name for f in twin.model.frames if f.name == "chest") == ["chest", "chest"]
