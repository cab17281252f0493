"""The MuJoCo model built from the Pinocchio model: same kinematics and inertia as Pinocchio,
soles the only floor contacts, and the standing posture stands."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
import pinocchio as pin  # noqa: E402

from ocp_dance.robots import load_robot  # noqa: E402
from ocp_dance.sim.model import SOLE_THICKNESS, build_model, qpos_from_pinocchio  # noqa: E402


@pytest.fixture(scope="module", params=["talos", "g1"])
def robot_sim(request):
    robot = load_robot(request.param)
    return robot, build_model(robot)


def test_kinematics_and_inertia_match_pinocchio(robot_sim):
    robot, sim = robot_sim
    m, pm = sim.model, robot.model
    d, data = mujoco.MjData(m), pm.createData()
    rng = np.random.default_rng(5)
    assert abs(m.body_subtreemass[1] - sum(I.mass for I in pm.inertias)) < 1e-9
    for _ in range(3):
        q = pin.randomConfiguration(pm)
        q[:3] = rng.standard_normal(3)
        d.qpos[:] = qpos_from_pinocchio(sim, robot, q)
        mujoco.mj_forward(m, d)
        pin.forwardKinematics(pm, data, q)
        pin.updateFramePlacements(pm, data)
        for j in range(1, pm.njoints):
            b = m.body(pm.names[j] + "_body").id
            np.testing.assert_allclose(d.xpos[b], data.oMi[j].translation, atol=1e-9)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), data.oMi[j].rotation, atol=1e-9)
        np.testing.assert_allclose(d.subtree_com[1], pin.centerOfMass(pm, data, q), atol=1e-9)
        for i, frame in enumerate(robot.sole_frames):
            M = data.oMf[pm.getFrameId(frame)]
            centre = M.translation + M.rotation @ np.asarray(robot.sole_offsets[i])
            g = sim.sole_geoms[i]
            bottom = d.geom_xpos[g] - d.geom_xmat[g].reshape(3, 3)[:, 2] * SOLE_THICKNESS / 2
            np.testing.assert_allclose(bottom, centre, atol=1e-9)
            np.testing.assert_allclose(2 * m.geom_size[g][:2], robot.sole_size, atol=1e-12)
            # the point contacts: their lowest points are the contact model's grid on the sole plane
            pts = sorted(gid for gid, side in sim.sole_side.items() if side == i)
            grid = np.array([centre + M.rotation @ [x, y, 0.0] for x, y in robot.contact.sole_points()])
            low = np.array([d.geom_xpos[p] - M.rotation[:, 2] * m.geom_size[p][0] for p in pts])
            np.testing.assert_allclose(low, grid, atol=1e-9)
    # effort limits from the URDF, one servo per actuated joint
    assert m.nu == len(robot.actuated_joints) and np.all(sim.effort > 0)
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], sim.effort)


def test_standing_posture_stands_for_5_s(robot_sim):
    robot, sim = robot_sim
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos_from_pinocchio(sim, robot, robot.standing_q())
    d.qpos[2] += 1e-4
    d.ctrl[:] = d.qpos[sim.qpos_adr]
    mujoco.mj_forward(m, d)
    z0 = float(d.qpos[2])
    xy0 = d.qpos[:2].copy()
    for _ in range(int(5.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        assert d.qpos[2] > z0 - 0.05  # no fall at any step
    pairs = {tuple(sorted((int(c.geom1), int(c.geom2)))) for c in d.contact[:d.ncon]}
    # both soles' point contacts on the floor, nothing else
    assert all(sim.floor_geom in p for p in pairs)
    touching = {g for p in pairs for g in p if g != sim.floor_geom}
    assert touching <= set(sim.sole_side) and {sim.sole_side[g] for g in touching} == {0, 1}
    assert abs(d.qpos[2] - z0) < 0.01
    assert np.linalg.norm(d.qpos[:2] - xy0) < 0.03
    up = d.xmat[1].reshape(3, 3)[:, 2]
    assert np.degrees(np.arccos(np.clip(up[2], -1, 1))) < 2.0
    assert np.abs(d.qpos[sim.qpos_adr] - d.ctrl).max() < 0.03


def test_joint_space_inertia_and_armature_match_pinocchio(robot_sim):
    """MuJoCo's joint-space inertia (``mj_fullM``) equals Pinocchio's ``crba``, which adds the
    robot TOML's armature (reflected rotor inertia) on the joints' diagonal: the simulated
    robot has the rotors the OCP and the feed-forward plan with."""
    robot, sim = robot_sim
    m, pm = sim.model, robot.model
    assert np.all(pm.armature[6:] > 0)
    np.testing.assert_allclose(m.dof_armature[6:], pm.armature[6:], rtol=0, atol=1e-15)
    d, data = mujoco.MjData(m), pm.createData()
    for seed in range(2):
        pin.seed(seed)
        q = pin.randomConfiguration(pm)
        q[:3] = [0.1, -0.2, 0.9]
        d.qpos[:] = qpos_from_pinocchio(sim, robot, q)
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(pm, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        np.testing.assert_allclose(M[6:, 6:], Mp[6:, 6:], rtol=0, atol=1e-9 * np.abs(Mp).max())
