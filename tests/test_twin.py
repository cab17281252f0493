"""The CasADi twin against Pinocchio's numeric algorithms on seeded random states."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.ocp.twin import CasadiTwin, UnsupportedJoint
from ocp_dance.robots.registry import load_robot

ROBOTS = ("talos", "g1")
N_STATES = 5
SQRT_EPS = np.sqrt(np.finfo(float).eps)


@pytest.fixture(scope="module", params=ROBOTS)
def setup(request):
    robot = load_robot(request.param)
    return robot, CasadiTwin(robot.model)


def random_state(model: pin.Model, seed: int):
    """Random q within finite limits (base: translation in [-1, 1]^3 m, random unit quaternion), v, a."""
    rng = np.random.default_rng(seed)
    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    lo[:3], hi[:3] = -1.0, 1.0
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    np.random.seed(seed)  # pin.randomConfiguration draws from C rand; seed it for reproducibility
    pin.seed(seed)
    q = pin.randomConfiguration(model, lo, hi)
    quat = rng.standard_normal(4)
    q[3:7] = quat / np.linalg.norm(quat)
    return q, rng.standard_normal(model.nv), rng.standard_normal(model.nv)


def hand_frame(robot) -> int:
    """The deepest frame outside the legs (a hand / gripper frame), found without naming one."""
    model = robot.model
    leg_joints = {model.getJointId(j) for s in ("left", "right") for j in robot.leg_joints[s]}
    best, depth = None, -1
    for fid, fr in enumerate(model.frames):
        jid = fr.parentJoint
        if jid in leg_joints or jid == 0:
            continue
        d = len(model.supports[jid])
        if d > depth:
            best, depth = fid, d
    return best


def test_frame_placements(setup):
    robot, twin = setup
    model = robot.model
    data = model.createData()
    frames = [*robot.sole_frame_ids, hand_frame(robot)]
    for seed in range(N_STATES):
        q, _, _ = random_state(model, seed)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        for fid in frames:
            p, R = twin.frame_placement(fid)(q)
            np.testing.assert_allclose(np.array(p).ravel(), data.oMf[fid].translation, rtol=0, atol=1e-10)
            np.testing.assert_allclose(np.array(R), data.oMf[fid].rotation, rtol=0, atol=1e-10)
            np.testing.assert_allclose(np.array(twin.frame_position(fid)(q)).ravel(),
                                       data.oMf[fid].translation, rtol=0, atol=1e-10)
        # a sole centre, as the OCP uses it
        off = robot.sole_offsets[0]
        fid = robot.sole_frame_ids[0]
        np.testing.assert_allclose(np.array(twin.frame_position(fid, off)(q)).ravel(),
                                   data.oMf[fid].act(off), rtol=0, atol=1e-10)
        for jid in range(1, model.njoints):
            R, p = twin.joint_placement_expr(jid, q)
            np.testing.assert_allclose(np.array(p).ravel(), data.oMi[jid].translation, rtol=0, atol=1e-10)


def test_com_and_mass(setup):
    robot, twin = setup
    model = robot.model
    data = model.createData()
    assert twin.mass == pytest.approx(pin.computeTotalMass(model), abs=1e-12)
    for seed in range(N_STATES):
        q, _, _ = random_state(model, seed)
        np.testing.assert_allclose(twin.com(q), pin.centerOfMass(model, data, q), rtol=0, atol=1e-10)


def test_centroidal_momentum(setup):
    robot, twin = setup
    model = robot.model
    data = model.createData()
    for seed in range(N_STATES):
        q, v, _ = random_state(model, seed)
        pin.computeCentroidalMomentum(model, data, q, v)
        np.testing.assert_allclose(twin.h(q, v), data.hg.vector, rtol=0, atol=1e-10)
        # linear momentum is mass * CoM velocity
        pin.centerOfMass(model, data, q, v)
        np.testing.assert_allclose(twin.h(q, v)[:3], twin.mass * data.vcom[0], rtol=0, atol=1e-10)


def test_centroidal_momentum_rate(setup):
    robot, twin = setup
    model = robot.model
    data = model.createData()
    qs, vs, as_ = twin.symbols()
    # independent check: forward-mode AD of h along (q_dot(q, v), a)
    hdot_ad = ca.Function("hdot_ad", [qs, vs, as_],
                          [ca.jtimes(twin.h_fn(qs, vs), ca.vertcat(qs, vs), ca.vertcat(twin.qdot_fn(qs, vs), as_))])
    for seed in range(N_STATES):
        q, v, a = random_state(model, seed)
        pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
        scale = max(1.0, np.abs(data.dhg.vector).max())
        np.testing.assert_allclose(twin.hdot(q, v, a), data.dhg.vector, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(np.array(hdot_ad(q, v, a)).ravel(), data.dhg.vector, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(twin.h(q, v), data.hg.vector, rtol=0, atol=1e-10)


def test_joint_torques_are_pinocchios_rnea(setup):
    """The twin's joint torques equal Pinocchio's rnea(q, v, a)[6:] (the root's wrench supplied
    from outside), at random states, on the full model and on a reduced one (legs free, the
    rest frozen)."""
    robot, twin = setup
    assert np.all(robot.model.armature[6:] > 0)  # the rotors' term is exercised
    for model, tw in ((robot.model, twin),
                      (None, None)):
        if model is None:
            legs = tuple(robot.leg_joints["left"]) + tuple(robot.leg_joints["right"])
            tw, _, _ = CasadiTwin.reduced(robot.model, legs, robot.standing_q())
            model = tw.model
        data = model.createData()
        fn = tw.joint_torques_fn()
        for seed in range(N_STATES):
            q, v, a = random_state(model, seed)
            ref = pin.rnea(model, data, q, v, a)[6:]
            np.testing.assert_allclose(np.array(fn(q, v, a)).ravel(), ref, rtol=0,
                                       atol=1e-9 * max(1.0, np.abs(ref).max()))


def test_integrate(setup):
    robot, twin = setup
    model = robot.model
    for seed in range(N_STATES):
        q, v, _ = random_state(model, seed)
        for s in (0.0, 1e-9, 1e-4, 0.05, 0.3, 1.0):
            dq = s * v
            np.testing.assert_allclose(twin.integrate(q, dq), pin.integrate(model, q, dq), rtol=0, atol=1e-10)
        # a large base rotation (close to, but below, pi)
        dq = np.zeros(model.nv)
        w = np.random.default_rng(seed).standard_normal(3)
        dq[3:6] = 3.0 * w / np.linalg.norm(w)
        dq[0:3] = [0.3, -0.2, 0.5]
        np.testing.assert_allclose(twin.integrate(q, dq), pin.integrate(model, q, dq), rtol=0, atol=1e-10)


def test_qdot_matches_integrate(setup):
    robot, twin = setup
    model = robot.model
    q, v, _ = random_state(model, 7)
    h = 1e-6
    fd = (pin.integrate(model, q, h * v) - pin.integrate(model, q, -h * v)) / (2 * h)
    np.testing.assert_allclose(np.array(twin.qdot_fn(q, v)).ravel(), fd, rtol=0, atol=1e-8)


def test_frame_position_jacobian_vs_manifold_fd(setup):
    robot, twin = setup
    model = robot.model
    data = model.createData()
    frames = [*robot.sole_frame_ids, hand_frame(robot)]
    for seed in range(2):
        q, _, _ = random_state(model, seed)
        for fid in frames:
            J = np.array(twin.frame_position_jacobian(fid)(q))
            pin.framesForwardKinematics(model, data, q)
            p0 = data.oMf[fid].translation.copy()
            eps = SQRT_EPS
            Jfd = np.zeros((3, model.nv))
            for i in range(model.nv):
                e = np.zeros(model.nv)
                e[i] = eps
                pin.framesForwardKinematics(model, data, pin.integrate(model, q, e))
                Jfd[:, i] = (data.oMf[fid].translation - p0) / eps
            scale = max(1.0, np.abs(p0).max(), np.abs(J).max())
            np.testing.assert_allclose(J, Jfd, rtol=0, atol=2 * SQRT_EPS * scale)
            # and exactly Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian (linear rows)
            Jpin = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            np.testing.assert_allclose(J, Jpin, rtol=0, atol=1e-10)


def test_frame_by_name(setup):
    robot, twin = setup
    q, _, _ = random_state(robot.model, 3)
    a = np.array(twin.frame_position(robot.sole_frames[0])(q))
    b = np.array(twin.frame_position(robot.sole_frame_ids[0])(q))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(KeyError):
        twin.frame_placement("no_such_frame")


def test_symbolic_use_and_size_and_speed(setup, capsys):
    """The functions compose symbolically; report graph sizes and evaluation times."""
    robot, twin = setup
    model = robot.model
    q, v, a = random_state(model, 11)
    x = ca.SX.sym("x", model.nq)
    expr = twin.com_fn(x)  # symbolic call
    assert isinstance(expr, ca.SX) and expr.shape == (3, 1)
    nodes = {f.name(): f.n_nodes() for f in (twin.com_fn, twin.h_fn, twin.hdot_fn, twin.com_h_hdot_fn)}
    times = {}
    for f, args in ((twin.h_fn, (q, v)), (twin.hdot_fn, (q, v, a))):
        n = 200
        f(*args)
        t0 = time.perf_counter()
        for _ in range(n):
            f(*args)
        per_call = (time.perf_counter() - t0) / n
        fm = f.map(200)
        big = [np.tile(np.asarray(z)[:, None], (1, 200)) for z in args]
        fm(*big)
        t0 = time.perf_counter()
        fm(*big)
        times[f.name()] = (per_call * 1e6, (time.perf_counter() - t0) / 200 * 1e6)
    with capsys.disabled():
        print(f"\n[{robot.name}] nq={model.nq} nv={model.nv} SX nodes: {nodes}; "
              + "; ".join(f"{k}: {c:.1f} us/call (Python), {m:.1f} us/eval (map)" for k, (c, m) in times.items()))
    # guard against accidental blow-up of the expression graphs
    assert nodes["h"] < 300 * model.nv
    assert nodes["hdot"] < 600 * model.nv


# --------------------------------------------------------------------------------------------
# Generic joint types on a small hand-built model
# --------------------------------------------------------------------------------------------

def _toy_model() -> pin.Model:
    rng = np.random.default_rng(5)
    m = pin.Model()

    def body(jid, seed):
        r = np.random.default_rng(seed)
        A = r.standard_normal((3, 3))
        m.appendBodyToJoint(jid, pin.Inertia(1.0 + r.random(), r.standard_normal(3) * 0.1, A @ A.T * 0.01 + np.eye(3) * 0.01),
                            pin.SE3.Identity())

    def place(seed):
        r = np.random.default_rng(seed)
        return pin.SE3(pin.exp3(r.standard_normal(3)), r.standard_normal(3) * 0.2)

    ff = m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    body(ff, 1)
    ax = rng.standard_normal(3)
    j1 = m.addJoint(ff, pin.JointModelRevoluteUnaligned(ax / np.linalg.norm(ax)), place(2), "ru")
    body(j1, 3)
    ax = rng.standard_normal(3)
    j2 = m.addJoint(j1, pin.JointModelPrismaticUnaligned(ax / np.linalg.norm(ax)), place(4), "pu")
    body(j2, 5)
    j3 = m.addJoint(j2, pin.JointModelPX(), place(6), "px")
    body(j3, 7)
    j4 = m.addJoint(ff, pin.JointModelRUBZ(), place(8), "rubz")
    body(j4, 9)
    j5 = m.addJoint(j4, pin.JointModelRY(), place(10), "ry")
    body(j5, 11)
    m.addFrame(pin.Frame("tip", j5, place(12), pin.FrameType.OP_FRAME))
    return m


def test_generic_joint_types():
    model = _toy_model()
    twin = CasadiTwin(model)
    data = model.createData()
    fid = model.getFrameId("tip")
    rng = np.random.default_rng(0)
    for seed in range(5):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        quat = rng.standard_normal(4)
        q[3:7] = quat / np.linalg.norm(quat)
        v, a = rng.standard_normal(model.nv), rng.standard_normal(model.nv)
        pin.framesForwardKinematics(model, data, q)
        p, R = twin.frame_placement(fid)(q)
        np.testing.assert_allclose(np.array(p).ravel(), data.oMf[fid].translation, atol=1e-12)
        np.testing.assert_allclose(np.array(R), data.oMf[fid].rotation, atol=1e-12)
        np.testing.assert_allclose(twin.com(q), pin.centerOfMass(model, data, q), atol=1e-12)
        pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
        np.testing.assert_allclose(twin.h(q, v), data.hg.vector, atol=1e-12)
        np.testing.assert_allclose(twin.hdot(q, v, a), data.dhg.vector, atol=1e-11)
        dq = 0.7 * v
        np.testing.assert_allclose(twin.integrate(q, dq), pin.integrate(model, q, dq), atol=1e-12)


def test_unsupported_joint_is_a_clear_error():
    m = pin.Model()
    m.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(UnsupportedJoint, match="ball.*JointModelSpherical"):
        CasadiTwin(m)


def test_reduced_twin(setup):
    """Only the legs move; the upper body is frozen at q_ref via pin.buildReducedModel."""
    robot, _ = setup
    model = robot.model
    data = model.createData()
    q_ref, v_full, a_full = random_state(model, 21)
    free = [*robot.leg_joints["left"], *robot.leg_joints["right"], robot.torso_yaw_joint]
    twin, q_idx, v_idx = CasadiTwin.reduced(model, free, q_ref)
    assert twin.nv == 6 + len(free) and len(v_idx) == twin.nv and len(q_idx) == twin.nq
    frozen_v = np.setdiff1d(np.arange(model.nv), v_idx)
    v_full[frozen_v] = 0.0
    a_full[frozen_v] = 0.0
    q_red, v_red, a_red = q_ref[q_idx], v_full[v_idx], a_full[v_idx]
    np.testing.assert_allclose(twin.com(q_red), pin.centerOfMass(model, data, q_ref), atol=1e-10)
    pin.computeCentroidalMomentumTimeVariation(model, data, q_ref, v_full, a_full)
    np.testing.assert_allclose(twin.h(q_red, v_red), data.hg.vector, atol=1e-10)
    np.testing.assert_allclose(twin.hdot(q_red, v_red, a_red), data.dhg.vector,
                               atol=1e-9 * max(1.0, np.abs(data.dhg.vector).max()))
    pin.framesForwardKinematics(model, data, q_ref)
    name = robot.sole_frames[1]
    np.testing.assert_allclose(np.array(twin.frame_position(name)(q_red)).ravel(),
                               data.oMf[model.getFrameId(name)].translation, atol=1e-10)
    assert twin.h_fn.n_nodes() < CasadiTwin(model).h_fn.n_nodes()
