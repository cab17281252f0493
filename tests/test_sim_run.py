"""simulate: open-loop MuJoCo execution of a Motion; standing completes, a motion that pushes
the centre of mass past the toes is reported as a fall at the right time."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
import pinocchio as pin  # noqa: E402

from ocp_dance.motion import Motion  # noqa: E402
from ocp_dance.robots import load_robot  # noqa: E402
from ocp_dance.robots.leg_ik import solve_legs_trajectory  # noqa: E402
from ocp_dance.sim.run import simulate  # noqa: E402


def motion_of(robot, t, Q):
    return Motion(t=t, q=Q, joint_names=list(robot.actuated_joints), robot=robot.name,
                  contact=np.ones((len(t), 2), bool), zmp_ref=np.zeros((len(t), 2)), urdf=robot.urdf,
                  sole_frames=list(robot.sole_frames), sole_offsets=np.asarray(robot.sole_offsets),
                  sole_size=np.asarray(robot.sole_size), method="test", stats={})


def base_shift(robot, t, shift):
    """Leg IK of the standing posture with the base moved forward by ``shift`` (N,) [m], the
    soles held: (N, nq) configurations and the CoM (N, 3)."""
    q0 = robot.standing_q()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    feet = {}
    for i, (side, f) in enumerate(zip(("left", "right"), robot.sole_frames)):
        M = data.oMf[robot.model.getFrameId(f)]
        feet[side] = pin.SE3(M.rotation, M.translation + M.rotation @ np.asarray(robot.sole_offsets[i]))
    R0 = pin.Quaternion(q0[3:7]).toRotationMatrix()
    bases = [pin.SE3(R0, q0[:3] + np.array([dx, 0.0, 0.0])) for dx in shift]
    Q, infos = solve_legs_trajectory(robot, q0, bases, [feet] * len(t))
    assert all(i["converged"] for i in infos)
    com = np.array([pin.centerOfMass(robot.model, data, q) for q in Q])
    toe = max(M.translation[0] for M in feet.values()) + robot.sole_size[0] / 2
    return Q, com, toe


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_standing_completes_without_slip(name):
    robot = load_robot(name)
    t = np.arange(0.0, 2.0 + 1e-9, 0.005)
    rep = simulate(motion_of(robot, t, np.tile(robot.standing_q(), (len(t), 1))), robot)
    assert rep.completed and rep.fall_t_s is None
    assert rep.slip_max_m < 1e-3 and rep.spin_max_rad < 1e-2
    assert rep.tracking_err_max_rad < 0.03 and rep.saturation_fraction == 0.0
    # the series: every 10 ms; the measured ZMP (contact forces' CoP) between the two soles,
    # which do not move
    ser = rep.series
    assert len(ser["t"]) == 201 and np.allclose(np.diff(ser["t"]), 0.01)
    assert ser["zmp"].shape == (201, 2) and ser["sole"].shape == (201, 2, 3) and ser["base"].shape == (201, 3)
    lo = ser["sole"][0, :, :2].min(axis=0) - robot.sole_size / 2
    hi = ser["sole"][0, :, :2].max(axis=0) + robot.sole_size / 2
    assert np.all(ser["zmp"][1:] > lo) and np.all(ser["zmp"][1:] < hi)  # (no contact force yet at the first step)
    assert np.ptp(ser["sole"], axis=0).max() < 1e-3
    assert "series" not in rep.as_dict() and "series" in rep.as_dict(series=True)
    assert 0.0 < rep.torque_ratio_max < 1.0 and rep.torque_ratio_joint in rep_joints(robot)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_com_past_the_toes_is_a_fall_at_the_right_time(name):
    robot = load_robot(name)
    t = np.arange(0.0, 3.0 + 1e-9, 0.005)
    Q, com, toe = base_shift(robot, t, 0.35 * np.clip((t - 1.0) / 1.0, 0.0, 1.0))
    t_out = t[int(np.argmax(com[:, 0] > toe))]
    assert com[-1, 0] > toe + 0.1  # far outside the feet
    rep = simulate(motion_of(robot, t, Q), robot)
    assert not rep.completed
    assert t_out < rep.fall_t_s < t_out + 1.2, (t_out, rep.fall_t_s, rep.fall_reason)
    # the same shift kept inside the feet is no fall
    Q_in, com_in, _ = base_shift(robot, t, 0.04 * np.clip((t - 1.0) / 1.0, 0.0, 1.0))
    assert com_in[:, 0].max() < toe - 0.03
    assert simulate(motion_of(robot, t, Q_in), robot).completed


def test_wrong_robot_is_refused():
    talos, g1 = load_robot("talos"), load_robot("g1")
    t = np.arange(0.0, 0.1, 0.005)
    with pytest.raises(ValueError, match="not g1"):
        simulate(motion_of(talos, t, np.tile(talos.standing_q(), (len(t), 1))), g1)


def test_stabilizer_removes_the_zmp_error_of_a_model_error():
    """A 10 kg payload 20 cm in front of the chest, which the Motion does not know, moves the
    measured ZMP forward of the reference; the stabilizer's waist correction brings it back
    (open loop it stays)."""
    import mujoco

    from ocp_dance.sim.model import build_model

    robot = load_robot("talos")
    t = np.arange(0.0, 4.0 + 1e-9, 0.005)
    motion = motion_of(robot, t, np.tile(robot.standing_q(), (len(t), 1)))
    # the reference ZMP of the standing posture: the CoM's ground projection
    data = robot.model.createData()
    motion.zmp_ref[:] = pin.centerOfMass(robot.model, data, robot.standing_q())[:2]

    def loaded():
        sim = build_model(robot)
        b = sim.model.body("torso_2_joint_body").id
        m0, c0 = sim.model.body_mass[b], sim.model.body_ipos[b].copy()
        m1, p1 = 10.0, np.array([0.2, 0.0, 0.1])
        sim.model.body_ipos[b] = (m0 * c0 + m1 * p1) / (m0 + m1)
        sim.model.body_mass[b] = m0 + m1
        mujoco.mj_setConst(sim.model, mujoco.MjData(sim.model))
        return sim

    def late_error(rep):
        s = rep.series
        late = s["t"] > 3.0
        return np.nanmean(s["zmp"][late, 0] - s["zmp_ref"][late, 0])

    open_loop = simulate(motion, robot, loaded())
    stab = simulate(motion, robot, loaded(), stabilizer=True)
    assert open_loop.completed and stab.completed
    assert late_error(open_loop) > 0.01  # the payload pulls the ZMP forward
    assert abs(late_error(stab)) < 0.3 * late_error(open_loop), (late_error(open_loop), late_error(stab))
    # the correction moved the waist back, by less than its 3 cm cap
    base_dx = stab.series["base"][-1, 0] - open_loop.series["base"][-1, 0]
    assert -0.03 - 1e-3 < base_dx < -0.005


def rep_joints(robot):
    return set(robot.actuated_joints)


def test_anchor_recovers_the_planar_transform_of_the_soles():
    """_anchor: the plan's floor frame -> the measured one, from the loaded soles (a rigid planar
    transform applied to planned sole poses is recovered; pinocchio's SE3 is the reference)."""
    from ocp_dance.sim.run import _anchor, _apply

    rng = np.random.default_rng(3)
    yaw, tr = 0.17, np.array([0.05, -0.03])
    M = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), np.r_[tr, 0.0])
    plan = [np.r_[rng.uniform(-1, 1, 2), rng.uniform(-3, 3)] for _ in range(2)]
    meas = [np.r_[(M.act(np.r_[p[:2], 0.0]))[:2], p[2] + yaw] for p in plan]
    a = _anchor(np.zeros(3), [(meas[0], plan[0], 300.0), (meas[1], plan[1], 100.0)])
    assert np.allclose(a, [yaw, *tr], atol=1e-12)
    x = rng.uniform(-1, 1, 2)
    assert np.allclose(_apply(a, x), M.act(np.r_[x, 0.0])[:2], atol=1e-12)
    assert np.array_equal(_anchor(a, []), a)  # no loaded sole: the last anchor is kept


def test_stabilizer_references_follow_the_measured_soles():
    """A robot that has drifted from its plan (here the plan's third sample onwards places the
    whole standing robot 6 cm aside and 10 deg turned, where it cannot go) keeps its balance about
    its own soles: the stabilizer compares the measured ZMP and CoM with the plan's carried onto
    the measured soles, so its waist offset is the one of the same plan without the drift
    (compared in the plan's frame it would chase 6 cm and saturate at its 3 cm cap). No
    feed-forward: its inverse dynamics would see the plan's jump as a kick."""
    robot = load_robot("talos")
    t = np.arange(0.0, 3.0 + 1e-9, 0.005)
    q0 = robot.standing_q()
    data = robot.model.createData()

    def waist(M):
        q1 = q0.copy()
        q1[:7] = pin.SE3ToXYZQUAT(M * pin.XYZQUATToSE3(q0[:7]))
        Q = np.tile(q1, (len(t), 1))
        Q[:2] = q0  # starts at rest where it stands
        motion = motion_of(robot, t, Q)
        motion.zmp_ref[:] = [pin.centerOfMass(robot.model, data, q)[:2] for q in Q]
        rep = simulate(motion, robot, stabilizer=True, feedforward=False)
        assert rep.completed
        return rep.series["waist_offset"]

    plain = waist(pin.SE3.Identity())
    drift = waist(pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, np.radians(10.0)), np.array([0.0, 0.06, 0.0])))
    assert np.abs(drift - plain).max() < 0.002, np.abs(drift - plain).max()


def test_step_references_are_the_interpolated_motion_and_shared_by_repeated_executions():
    """_references: the servo targets at every simulation step are the Motion's joints linearly
    interpolated (numpy.interp per joint is the reference) plus the velocity lead; the nearest
    reference sample is the nearer one; a second execution of the same Motion on a perturbed
    plant reuses them, another Motion does not."""
    from ocp_dance.sim import run
    from ocp_dance.sim.model import build_model

    robot = load_robot("talos")
    t = np.arange(0.0, 0.6 + 1e-9, 0.005)
    Q, _, _ = base_shift(robot, t, 0.03 * np.sin(2 * np.pi * t / 0.6))
    motion = motion_of(robot, t, Q)
    sim = build_model(robot)
    ex = run._references(motion, robot, sim, feedforward=False, stabilizer=False)
    dt = float(sim.model.opt.timestep)
    assert len(ex.T_s) == int(round(0.6 / dt)) + 1 and np.allclose(ex.T_s, np.arange(len(ex.T_s)) * dt)
    pm = robot.model
    jq = [pm.joints[pm.getJointId(n)].idx_q for n in sim.joint_names]
    ref = np.stack([np.interp(ex.T_s, t, Q[:, j]) for j in jq], axis=1)
    assert np.abs(ex.REF - ref).max() < 1e-12
    vel = np.gradient(Q[:, jq], t, axis=0)
    lead = np.stack([np.interp(ex.T_s, t, vel[:, c]) for c in range(len(jq))], axis=1) * (sim.kd / sim.kp)
    assert np.abs(ex.CTRL - (ref + lead)).max() < 1e-12
    near = np.abs(ex.T_s[:, None] - t[None, :]).argmin(axis=1)
    tie = np.isclose(np.abs(ex.T_s - t[near]), 0.0025)  # half-way: either sample is the nearest
    assert np.array_equal(ex.KN[~tie], near[~tie])
    with pytest.raises(ValueError):
        ex.CTRL[0, 0] = 1.0  # shared between executions: read-only
    heavy = build_model(robot)
    heavy.model.body_mass[1] *= 1.1  # the plant perturbed, the controller not
    assert run._references(motion, robot, heavy, feedforward=False, stabilizer=False) is ex
    other = motion_of(robot, t, Q[::-1].copy())
    assert run._references(other, robot, sim, feedforward=False, stabilizer=False) is not ex


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_pyramid_decoding_is_mujocos_contact_force(name):
    """The floor contacts' forces decoded all at once from the pyramid edges are
    ``mj_contactForce``'s to the bit (normal and both tangents), on a walk's worth of contacts:
    the standing robot pushed sideways and forwards, its soles tilting onto edges."""
    import mujoco

    from ocp_dance.sim.model import build_model, qpos_from_pinocchio
    from ocp_dance.sim.run import _PYRAMID_EDGES, _decode_pyramids

    robot = load_robot(name)
    sim = build_model(robot)
    m, d = sim.model, mujoco.MjData(sim.model)
    assert int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    d.qpos[:] = qpos_from_pinocchio(sim, robot, robot.standing_q())
    d.ctrl[:] = d.qpos[sim.qpos_adr]
    mujoco.mj_forward(m, d)
    root = int(m.jnt_bodyid[0])
    checked = 0
    for k in range(600):
        d.xfrc_applied[root, :3] = (40.0 * np.sin(k / 50.0), 60.0 * np.cos(k / 70.0), 0.0)
        mujoco.mj_step(m, d)
        on = np.flatnonzero((d.contact.geom1 == sim.floor_geom) | (d.contact.geom2 == sim.floor_geom))
        if not len(on):
            continue
        assert (d.contact.dim[on] == 3).all() and (d.contact.efc_address[on] >= 0).all()
        F = np.zeros((len(on), 6))
        _decode_pyramids(d.efc_force[d.contact.efc_address[on][:, None] + _PYRAMID_EDGES], d.contact.friction[on], F)
        for r, c in enumerate(on):
            ref = np.zeros(6)
            mujoco.mj_contactForce(m, d, int(c), ref)
            assert np.array_equal(F[r, :3], ref[:3]), (k, c, F[r, :3], ref[:3])
            checked += 1
    assert checked > 600 * 4


def test_support_intervals_measure_slip_from_the_first_loaded_step():
    # 10 steps on reference samples 0..9; the left foot planned in contact on samples 0-3 and
    # 6-9 (a landing at 6), the right on 2-9
    from ocp_dance.sim.run import _support_intervals

    n = 10
    C = np.zeros((n, 2), bool)
    C[0:4, 0] = C[6:10, 0] = True
    C[2:10, 1] = True
    KN, T_s, t_ref = np.arange(n), 0.1 * np.arange(n), 0.1 * np.arange(n)
    POSE = np.full((n, 2, 3), np.nan)
    POSE[C] = 0.0
    POSE[6:10, 0] = [[1.0, 2.0, 0.0], [1.0, 2.0, 0.0], [1.003, 2.004, 0.01], [1.0, 2.001, -0.02]]  # loaded from 7
    POSE[2:10, 1] = [[0.0, -0.2, 3.1]] * 3 + [[0.0, -0.2, -3.13]] + [[0.0, -0.2, 3.1]] * 4  # a spin across +-pi
    FSZ = np.zeros((n, 2))
    FSZ[0:4, 0] = FSZ[7:10, 0] = 100.0
    FSZ[2:10, 1] = 100.0
    plan_sole = np.zeros((n, 2, 3))
    plan_sole[:, 0, :2] = [1.0, 1.99]
    contacts, landings, slip, spin = _support_intervals(C, KN, T_s, t_ref, POSE, FSZ, 50.0, plan_sole)
    assert [(c["foot"], c["t0_s"], c["t1_s"], c["landing"]) for c in contacts] == [
        ("left", 0.0, 0.30000000000000004, False), ("right", 0.2, 0.9, True), ("left", 0.6000000000000001, 0.9, True)]
    left2 = contacts[2]
    assert left2["loaded_t_s"] == pytest.approx(0.7)  # touch-down after the planned contact start
    assert left2["slip_m"] == pytest.approx(0.005) and left2["spin_rad"] == pytest.approx(0.02)  # from step 7's pose
    assert contacts[1]["spin_rad"] == pytest.approx(2 * np.pi - 6.23)  # wrapped, not 6.23
    assert landings == [  # in the order they touch down
        {"foot": "right", "t_s": pytest.approx(0.2), "touchdown_t_s": pytest.approx(0.2), "err_m": pytest.approx(0.2)},
        {"foot": "left", "t_s": pytest.approx(0.6), "touchdown_t_s": pytest.approx(0.7), "err_m": pytest.approx(0.01)}]
    assert slip == pytest.approx(0.005) and spin == pytest.approx(2 * np.pi - 6.23)
