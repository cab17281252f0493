"""Exports (``ocp-dance export``): round trips, the quaternion convention, the joint order, the
MuJoCo scene replayed against Pinocchio's kinematics, bad input."""

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.errors import InputError
from ocp_dance.export import export, read_csv, resample
from ocp_dance.motion import Motion


def moving_motion(robot, duration: float = 1.0, dt: float = 0.005) -> Motion:
    """A Motion of ``robot`` that turns its root about a tilted axis by 1.2 rad, moves it and
    swings every joint inside its limits (not a dance: a test signal)."""
    t = np.arange(0.0, duration + 1e-9, dt)
    q0 = robot.standing_q()
    Q = np.tile(q0, (len(t), 1))
    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    R0 = pin.Quaternion(q0[3:7]).toRotationMatrix()
    lo, hi = robot.q_lower, robot.q_upper
    room = 0.3 * np.minimum(q0[7:] - lo, hi - q0[7:])
    for k, tk in enumerate(t):
        s = tk / duration
        Q[k, :3] = q0[:3] + [0.2 * s, -0.1 * np.sin(3 * s), 0.02 * s]
        Q[k, 3:7] = pin.Quaternion(pin.exp3(1.2 * s * axis) @ R0).coeffs()
        Q[k, 7:] = q0[7:] + room * np.sin(2 * np.pi * (1 + np.arange(robot.nq - 7) % 3) * s)
    C = np.zeros((len(t), 2), bool)
    C[: len(t) // 2, 0] = True
    C[len(t) // 3:, 1] = True
    return Motion(t=t, q=Q, joint_names=list(robot.actuated_joints), robot=robot.name, contact=C,
                  zmp_ref=np.zeros((len(t), 2)), urdf=robot.urdf, sole_frames=list(robot.sole_frames),
                  sole_offsets=np.asarray(robot.sole_offsets), sole_size=np.asarray(robot.sole_size),
                  method="baseline", stats={"problem": "test.toml"})


@pytest.fixture(scope="module")
def talos_motion(talos):
    return moving_motion(talos)


def _q_of_rows(rows, robot):
    Q = np.empty((len(rows), robot.nq))
    Q[:, :7] = rows[:, :7]
    Q[:, 7:] = rows[:, 7:]  # one-degree-of-freedom joints in model order (the actuated order)
    return Q


def test_csv_round_trip_at_the_motion_rate_gives_back_q(talos, talos_motion, tmp_path):
    files = export(talos_motion, talos, "csv", tmp_path / "m.csv", fps=200.0, motion_path="m.npz")
    rows, meta = read_csv(files[0])
    assert files[1].name == "m.csv.json" and meta["robot"] == "talos" and meta["fps"] == 200.0
    assert meta["columns"][:7] == ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw"]
    assert meta["columns"][7:] == list(talos.actuated_joints) and meta["source"]["motion"] == "m.npz"
    assert rows.shape == (len(talos_motion.t), 7 + len(talos.actuated_joints))
    assert np.abs(_q_of_rows(rows, talos) - talos_motion.q).max() < 1e-9


def test_csv_at_a_divisor_rate_hits_every_fifth_sample(talos, talos_motion, tmp_path):
    rows, _ = read_csv(export(talos_motion, talos, "csv", tmp_path / "m.csv", fps=40.0)[0])
    assert len(rows) == 41
    assert np.abs(_q_of_rows(rows, talos) - talos_motion.q[::5]).max() < 1e-9


def test_root_quaternion_is_xyzw_and_slerped(talos, talos_motion):
    r = resample(talos_motion, talos, 7.0)  # between samples
    for i in range(len(r.t)):
        x, y, z, w = r.root_rot[i]
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()  # Pinocchio's (w, x, y, z) constructor
        k = int(np.floor(r.t[i] / 0.005 + 1e-9))
        k1 = min(k + 1, len(talos_motion.t) - 1)
        Ra = pin.Quaternion(talos_motion.q[k, 3:7]).toRotationMatrix()
        Rb = pin.Quaternion(talos_motion.q[k1, 3:7]).toRotationMatrix()
        u = (r.t[i] - talos_motion.t[k]) / 0.005
        # slerp: the geodesic from Ra to Rb at the fraction u
        expect = Ra @ pin.exp3(u * pin.log3(Ra.T @ Rb))
        assert np.abs(R - expect).max() < 1e-9
        assert abs(np.linalg.norm(r.root_rot[i]) - 1.0) < 1e-12


def test_g1_csv_has_its_29_actuated_joints_in_order(g1, tmp_path):
    m = moving_motion(g1, duration=0.5)
    rows, meta = read_csv(export(m, g1, "csv", tmp_path / "g1.csv")[0])
    assert len(g1.actuated_joints) == 29 and rows.shape[1] == 7 + 29
    assert meta["columns"][7:] == list(g1.actuated_joints)
    pm = g1.model
    for c, name in enumerate(g1.actuated_joints):  # each column is that joint's coordinate
        iq = pm.joints[pm.getJointId(name)].idx_q
        assert np.abs(rows[:, 7 + c] - np.interp(np.arange(len(rows)) / 30.0, m.t, m.q[:, iq])).max() < 1e-9


def test_npz_carries_velocities_and_contacts(talos, talos_motion, tmp_path):
    f = export(talos_motion, talos, "npz", tmp_path / "m.npz", fps=200.0)[0]
    z = np.load(f)
    assert set(z.files) >= {"fps", "root_pos", "root_rot", "dof_pos", "dof_vel", "joint_names", "contact"}
    assert "joint_torque" not in z.files  # a Motion without planned wrenches
    assert [str(n) for n in z["joint_names"]] == list(talos.actuated_joints)
    assert np.array_equal(z["contact"], talos_motion.contact)
    # the velocities against central differences of the joint angles
    fd = np.gradient(talos_motion.q[:, 7:], talos_motion.t, axis=0)
    assert np.abs(z["dof_vel"][1:-1] - fd[1:-1]).max() < 1e-6 * max(1.0, np.abs(fd).max())


def test_mjcf_scene_replays_the_motion_as_pinocchio_places_the_soles(talos, talos_motion, tmp_path):
    import mujoco

    xml, traj = export(talos_motion, talos, "mjcf", tmp_path / "scene.xml", fps=20.0)
    model = mujoco.MjModel.from_xml_path(str(xml))
    data = mujoco.MjData(model)
    z = np.load(traj)
    assert z["qpos"].shape == (21, model.nq) and float(z["fps"]) == 20.0
    for i in (0, 7, 20):
        data.qpos[:] = z["qpos"][i]
        mujoco.mj_forward(model, data)
        q = talos_motion.q[10 * i]
        for s, side in enumerate(("left", "right")):
            box = model.geom(f"{side}_sole").id
            R = data.geom_xmat[box].reshape(3, 3)
            bottom = data.geom_xpos[box] - R[:, 2] * model.geom_size[box][2]
            assert np.abs(bottom - talos.sole_placement(q, side).translation).max() < 1e-9


def test_bad_requests_are_one_line_errors(talos, talos_motion, tmp_path, g1):
    with pytest.raises(InputError, match="--format"):
        export(talos_motion, talos, "bvh", tmp_path / "x")
    with pytest.raises(InputError, match="--fps"):
        export(talos_motion, talos, "csv", tmp_path / "x.csv", fps=-1.0)
    with pytest.raises(InputError, match="a motion of g1"):
        export(talos_motion, g1, "csv", tmp_path / "x.csv")
    talos_motion.save(tmp_path / "m.npz")
    p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "export", str(tmp_path / "m.npz"), "--format", "csv",
                        "--out", str(tmp_path / "o.csv"), "--fps", "0"], capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--fps" in p.stderr and not (tmp_path / "o.csv").exists()
    p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "export", str(tmp_path / "m.npz"), "--format", "csv",
                        "--out", str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "o.csv.json").read_text())["n_frames"] == 31


def test_motion_file_keeps_its_contact_wrench(talos, talos_motion, tmp_path):
    from ocp_dance.motion import MotionFormatError

    m = moving_motion(talos, duration=0.2)
    m.contact_wrench = np.random.default_rng(0).standard_normal((len(m.t), 2, 6))
    m.save(tmp_path / "w.npz")
    back = Motion.load(tmp_path / "w.npz")
    assert np.array_equal(back.contact_wrench, m.contact_wrench)
    assert Motion.load(_saved(talos_motion, tmp_path / "n.npz")).contact_wrench is None
    m.contact_wrench = m.contact_wrench[:, :, :3]
    m.save(tmp_path / "bad.npz")
    with pytest.raises(MotionFormatError, match="contact_wrench"):
        Motion.load(tmp_path / "bad.npz")


def _saved(m, path):
    m.save(path)
    return path
