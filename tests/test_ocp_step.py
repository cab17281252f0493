"""Whole-body OCP: one left STEP of 0.25 m on Talos over a 2-s window, with the arms moving.

Solves once per module (a few seconds), then re-checks the solution group by group, with
numeric Pinocchio, and with the shared evaluator on the dense 5 ms Motion; checks that an
unreachable landing (landing fixed) fails with the violated group named, that a landing
the legs cannot take without colliding is moved (and the meshes stay apart), and that a
dance cut into overlapping windows joins them C2 and meets every constraint.
"""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.evaluate import evaluate
from ocp_dance.ocp.problem import Margins, knot_grid, make_problem
from ocp_dance.ocp.solve import NoSolutionFound, solve, to_motion
from ocp_dance.ocp.terms import GROUPS, c2_displacement
from ocp_dance.ocp.transcription import transcribe
from ocp_dance.ocp.windows import plan_seams, plan_windows, solve_dance
from ocp_dance.robots import load_robot
from ocp_dance.tasks.model import Stand, Step, TaskSequence


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def one_step(robot, dx: float, yaw: float = 0.0) -> TaskSequence:
    """Stand 0-0.6 s, left STEP of ``dx`` [m] forward 0.6-1.2 s, stand until 2.0 s; the dancer
    starts facing ``yaw`` [rad] (the STEP is in the support sole's frame)."""
    fy = robot.foot_y
    c, s_ = np.cos(yaw), np.sin(yaw)
    step = Step("left", 0.6, 1.2, [dx, 2 * fy], 0.0, 0.0)
    return TaskSequence("test", 200, [Stand(0.0, 0.6), step, Stand(1.2, 2.0)],
                        {"left_sole": [-s_ * fy, c * fy, yaw], "right_sole": [s_ * fy, -c * fy, yaw],
                         "waist_height": robot.execution.h_w})


#: no leg proxies: a transcription without the self-collision group (derivative tests)
NO_PROXIES = types.SimpleNamespace(spheres=(), pairs=np.zeros((0, 2), int))


def interpolant_end(model, q_k, rows, v0, a0, a1, h, jerk, eps=1e-6, eps_a=1e-4):
    """(q(h), dq/dt(h), d^2q/dt^2(h)) of q(s) = integrate(q_k, c2_displacement(...)) on the
    tangent ``rows`` (the root's jerk ``jerk``), the derivatives by central differences of
    Pinocchio's integrate / difference."""
    def q_at(s_):
        d = np.zeros(model.nv)
        d[rows] = c2_displacement(v0, a0, a1, h, s_, jerk * h)
        return pin.integrate(model, q_k, d)

    q_h = q_at(h)
    v_h = 0.5 * (pin.difference(model, q_at(h - eps), q_h) + pin.difference(model, q_h, q_at(h + eps))) / eps
    a_h = (pin.difference(model, q_h, q_at(h + eps_a)) + pin.difference(model, q_h, q_at(h - eps_a))) / eps_a ** 2
    return q_h, v_h, a_h


def waving_arms(robot, t_end: float = 2.0):
    """Upper body (t, q): the standing pose with both shoulders swinging up to 0.4 rad at
    1 Hz (ramped in and out smoothly, inside the joint limits), elbows bending with them."""
    t = np.arange(0.0, t_end + 1e-9, 0.005)
    q = np.tile(robot.standing_q()[np.asarray(robot.upper_body_q)], (len(t), 1))
    ramp = np.sin(np.pi * t / t_end) ** 2
    names = list(robot.upper_body_joints)
    qi = np.asarray(robot.upper_body_q) - 7
    for j, name in enumerate(names):
        if name.startswith("arm_") and name.endswith(("_1_joint", "_4_joint")):
            room = min(q[0, j] - robot.q_lower[qi[j]], robot.q_upper[qi[j]] - q[0, j])
            sign = 1.0 if "left" in name else -1.0
            q[:, j] += sign * min(0.4, 0.8 * room) * ramp * np.sin(2 * np.pi * t)
    return t, q


@pytest.fixture(scope="module")
def step_problem(talos):
    return make_problem(talos, one_step(talos, 0.25), window=(0.0, 2.0), dt_ocp=0.04, upper=waving_arms(talos))


@pytest.fixture(scope="module")
def step_result(step_problem):
    return solve(step_problem)


def test_knot_grid_keeps_task_boundaries():
    t = knot_grid(0.0, 2.0, 0.04, [0.6, 0.9, 1.2])
    for b in (0.0, 0.6, 0.9, 1.2, 2.0):
        assert np.min(np.abs(t - b)) < 1e-12
    assert np.all(np.diff(t) <= 0.04 + 1e-12) and np.all(np.diff(t) > 0)


def test_transcription_names_every_group(step_problem):
    nlp = transcribe(step_problem)
    assert set(nlp.g_groups) | set(nlp.bound_groups) <= set(GROUPS)
    n_g = nlp.g.numel()
    covered = np.zeros(n_g, bool)
    for sl in nlp.g_groups.values():
        assert not covered[sl].any()
        covered[sl] = True
    assert covered.all()
    K = step_problem.n_knots
    assert nlp.x_blocks["dq"][1] == (19, K) and len(nlp.tv_free) == 19
    assert len(step_problem.driven_joints) == 4 and nlp.twin.nv == 19 + 4  # the arms enter the momentum
    assert {"landing_pose", "support_pose", "centroidal_dynamics", "integration"} <= set(nlp.g_groups)


def test_one_step_solves_and_rechecks(step_result):
    r = step_result
    print(r.summary())
    assert r.solver_success, r.summary()
    assert r.success, r.summary()
    for group, worst in r.violations.items():
        assert worst < 1e-6, (group, worst)
    # tangent-space consistency of the knots with numeric pinocchio on the reduced model
    model = r.nlp.twin.model
    fr = r.nlp.tv_free
    for k, h in enumerate(r.nlp.h):
        pred, v_end, a_end = interpolant_end(model, r.q_reduced[k], fr, r.v[k, fr], r.a[k, fr], r.a[k + 1, fr], h,
                                             r.jerk[k])
        assert np.abs(pin.difference(model, r.q_reduced[k + 1], pred)[fr]).max() < 1e-6
        assert np.abs(r.v[k + 1, fr] - v_end[fr]).max() < 1e-5
        assert np.abs(r.a[k + 1, fr] - a_end[fr]).max() < 1e-3  # C2 on the manifold
    # the landing pose is a variable: without an obstacle it stays at the dancer's
    k_land = max(r.problem.landing_knots)
    assert np.abs(r.stance[k_land, 0] - r.problem.refs.stance[k_land, 0]).max() < 5e-3


def test_one_step_motion_passes_evaluator(step_result, step_problem, talos):
    m = to_motion(step_result, dt=0.005)
    assert m.method == "ocp" and m.q.shape == (401, talos.nq)
    ev = evaluate(m, step_problem.tasks, talos, collision_stride=10).metrics
    print({k: ev[k] for k in ("zmp_margin_min_m", "joint_pos_violations", "joint_vel_ratio_max",
                              "support_slip_max_m", "landing_err_max_m", "knee_margin_min_rad",
                              "self_collision_min_m", "yaw_friction_ratio_max")})
    assert ev["zmp_margin_min_m"] >= 0.01  # dense output, arms moving
    assert ev["yaw_friction_ratio_max"] <= 1.0
    assert ev["self_collision_min_m"] >= 0.0
    assert ev["switch_timing_err_max_s"] <= 0.005 + 1e-9
    assert ev["joint_pos_violations"] == 0
    assert ev["joint_vel_ratio_max"] <= 1.0
    assert ev["support_slip_max_m"] < 1e-3
    assert ev["landing_err_max_m"] < 0.02
    assert ev["knee_margin_min_rad"] >= 0.0


def test_unreachable_landing_fails_with_group_named(talos):
    p = make_problem(talos, one_step(talos, 1.5), window=(0.0, 2.0), dt_ocp=0.04, landing="fixed")
    # monotone barrier + caps: the point is a fast, named failure, not convergence
    r = solve(p, max_iter=40, mu_strategy="monotone", max_wall_time=30.0)
    assert not r.success
    assert "landing_pose" in r.violated, r.summary()
    assert "landing_pose" in r.summary()
    with pytest.raises(NoSolutionFound, match="landing_pose"):
        to_motion(r)


def test_structured_derivatives_match_casadi_autodiff(talos):
    """The assembled exact Jacobian / Lagrangian Hessian equal CasADi's own (expanded SX
    AD of the whole NLP) at a random point, on a window containing lift-off and landing. The
    Hessian leaves out, by design, the curvature of the zmp_midpoint, yaw_friction_midpoint
    and joint_torque_limits rows: with their multipliers zero it is exact, with any of them
    nonzero it differs."""
    import casadi as ca

    p = make_problem(talos, one_step(talos, 0.25), window=(0.5, 1.3), dt_ocp=0.04)
    nlp = transcribe(p)
    assert len(nlp.coll_pairs) > 0  # the self-collision blocks are assembled too
    ref = ca.nlpsol("ref", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g},
                    {"expand": True, "print_time": False, "ipopt": {"print_level": 0}})
    rng = np.random.default_rng(0)
    x = nlp.x0 + 0.05 * rng.standard_normal(nlp.x0.shape)
    lam_f = 0.7
    lam_g = rng.standard_normal(nlp.g.numel())
    mid, yaw, tau = (nlp.g_groups[n] for n in ("zmp_midpoint", "yaw_friction_midpoint", "joint_torque_limits"))
    assert mid.stop > mid.start and yaw.stop > yaw.start and tau.stop > tau.start
    lam_all = lam_g.copy()
    for group in (mid, yaw, tau):
        lam_g[group] = 0.0
    H_ref = ca.DM(ref.get_function("nlp_hess_l")(x, [], lam_f, lam_g)).full()
    H = ca.DM(nlp.functions["hess_lag"](x, [], lam_f, lam_g)).full()
    assert np.abs(np.triu(H) - np.triu(H_ref)).max() <= 1e-9 * max(1.0, np.abs(H_ref).max())
    for group in (mid, yaw, tau):
        lam_one = lam_g.copy()
        lam_one[group] = lam_all[group]
        H_with = ca.DM(ref.get_function("nlp_hess_l")(x, [], lam_f, lam_one)).full()
        assert np.abs(np.triu(H_with) - np.triu(H_ref)).max() > 1e-6 * max(1.0, np.abs(H_ref).max())
    g_ref, J_ref = ref.get_function("nlp_jac_g")(x, [])
    g, J = nlp.functions["jac_g"](x, [])
    f_ref, gf_ref = ref.get_function("nlp_grad_f")(x, [])
    f_, gf = nlp.functions["grad_f"](x, [])
    assert abs(float(f_ - f_ref)) < 1e-12 and np.abs(ca.DM(gf - gf_ref).full()).max() < 1e-10
    assert np.abs(ca.DM(g - g_ref).full()).max() < 1e-12
    assert np.abs(ca.DM(J).full() - ca.DM(J_ref).full()).max() <= 1e-10 * max(1.0, np.abs(ca.DM(J_ref).full()).max())


def test_colliding_landing_is_moved_and_meshes_stay_apart(talos):
    """The dancer's left foot lands 5 mm beside the right foot: closer than the legs' proxy
    spheres allow. The landing is a variable: the solve moves it out (the meshes stay apart)
    and the evaluator reports by how much."""
    fy = talos.foot_y
    step = Step("left", 0.6, 1.2, [0.05, talos.sole_size[1] + 0.005], 0.0, 0.0)  # on the right sole's frame
    seq = TaskSequence("test", 200, [Stand(0.0, 0.6), step, Stand(1.2, 2.0)],
                       {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0], "waist_height": talos.execution.h_w})
    p = make_problem(talos, seq, window=(0.0, 2.0), dt_ocp=0.04)
    r = solve(p)
    assert r.success, r.summary()
    assert r.stats["n_collision_pairs"] > 0
    m = to_motion(r)
    ev = evaluate(m, p.tasks, talos, collision_stride=2).metrics
    print(ev["self_collision_min_m"], ev["landing_err_max_m"])
    assert ev["self_collision_min_m"] >= 0.0
    assert 0.005 < ev["landing_err_max_m"] < 0.06  # moved out, and reported per step
    assert ev["zmp_margin_min_m"] >= 0.01


def test_plan_windows_leaves_no_short_last_window(talos):
    """A rest of the dance up to 1.25 window_s is one last window, not a window and a
    1.5-s remainder that would cost a whole window's iterations."""
    seq = alternating_steps(talos, 7)  # 7.9 s
    plan = plan_windows(seq, 0.0, 7.9, window_s=3.0, overlap_s=0.5)
    assert plan == [(0.0, 2.35, 3.35), (2.35, 4.35, 5.35), (4.35, 7.9, 7.9)]
    assert max(b - a for a, _, b in plan) <= 1.25 * 3.0 + 1e-9


def test_plan_windows_cuts_at_double_support(talos):
    seq = three_steps(talos)
    plan = plan_windows(seq, 0.0, 4.0, window_s=2.5, overlap_s=1.2)
    assert plan == [(0.0, 1.35, 2.35), (1.35, 4.0, 4.0)]  # STAND half times; 1 s of overlap
    for (a, j, b), nxt in zip(plan, plan[1:] + [None]):
        assert a < j <= b
        assert not any(st.t0 <= j <= st.tf for st in seq.steps) or j == 4.0
        if nxt is not None:
            assert nxt[0] == j


def three_steps(robot) -> TaskSequence:
    """Three 15 cm steps forward with half-second stands between them, 4 s in all."""
    fy = robot.foot_y
    return TaskSequence("test", 200, [Stand(0.0, 0.6), Step("left", 0.6, 1.1, [0.15, 2 * fy], 0.0, 0.0),
                                      Stand(1.1, 1.6), Step("right", 1.6, 2.1, [0.15, -2 * fy], 0.0, 0.0),
                                      Stand(2.1, 2.6), Step("left", 2.6, 3.1, [0.15, 2 * fy], 0.0, 0.0),
                                      Stand(3.1, 4.0)],
                        {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0], "waist_height": robot.execution.h_w})


def alternating_steps(robot, n: int = 5) -> TaskSequence:
    """n steps, left and right in turn, each landing 6 cm ahead of the other foot (landings are
    on the support sole's frame), with half-second stands between them."""
    fy = robot.foot_y
    tasks, t = [Stand(0.0, 0.6)], 0.6
    for i in range(n):
        foot = "left" if i % 2 == 0 else "right"
        tasks += [Step(foot, t, t + 0.5, [0.06, 2 * fy if foot == "left" else -2 * fy], 0.0, 0.0),
                  Stand(t + 0.5, t + 1.0)]
        t += 1.0
    tasks[-1] = Stand(tasks[-1].t0, tasks[-1].t0 + 0.8)
    return TaskSequence("test", 200, tasks, {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0],
                                             "waist_height": robot.execution.h_w})


def test_plan_seams_need_a_step_of_each_foot(talos):
    seq = alternating_steps(talos, 6)
    t1 = seq.sequence[-1].tf
    plan = plan_windows(seq, 0.0, t1, window_s=2.5, overlap_s=1.2)
    assert plan_seams(seq, plan, 1.2) is None  # each foot steps every 2 s: no room in 2.5-s windows
    plan = plan_windows(seq, 0.0, t1, window_s=4.0, overlap_s=2.0)
    seams = plan_seams(seq, plan, 2.0)
    assert seams is not None and len(seams) == len(plan) - 1
    for (start, c1, c2), (a, j, b), nxt in zip(seams, plan, plan[1:]):
        assert a < start <= c1 <= j <= c2 < nxt[2]  # c1 in window i, c2 in window i+1, around the junction
        for foot in ("left", "right"):
            assert any(c1 < st.t0 < c2 for st in seq.steps if st.foot == foot)


def test_windows_solved_apart_join_c2_through_their_seams(talos):
    # the default pool, whose workers fork from here and inherit the dance, then an executor
    # whose workers inherit nothing (as a distributed engine's on another machine), handed
    # self-contained jobs (windows.window_job): the same windows, seams and motion
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    seq = alternating_steps(talos, 6)
    r = solve_dance(talos, seq, window_s=4.0, overlap_s=2.0, workers=2)
    kinds = [w["kind"] for w in r.stats["windows"]]
    assert r.stats["workers"] == 2 and kinds.count("seam") == kinds.count("window") - 1 >= 1
    assert r.success, r.summary()
    _joins_are_c2_and_the_motion_passes(r, seq, talos)
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as ex:
        r2 = solve_dance(talos, seq, window_s=4.0, overlap_s=2.0, workers=2, executor=ex)
    assert r2.success and [w["kind"] for w in r2.stats["windows"]] == kinds
    assert np.array_equal(r2.t, r.t) and np.array_equal(r2.q, r.q) and np.array_equal(r2.forces, r.forces)


def test_windows_join_c2_and_meet_every_constraint(talos):
    seq = three_steps(talos)
    r = solve_dance(talos, seq, window_s=2.5, overlap_s=1.2, workers=1)  # one window after the other
    assert r.stats["n_windows"] >= 2
    assert r.success, r.summary()
    _joins_are_c2_and_the_motion_passes(r, seq, talos)


def _joins_are_c2_and_the_motion_passes(r, seq, talos):
    # one knot grid, and the C2 interpolant's gaps are closed across the junctions too
    model = r.nlp.twin.model
    fr = r.nlp.tv_free
    for k in range(len(r.t) - 1):
        h = r.t[k + 1] - r.t[k]
        pred, v_end, a_end = interpolant_end(model, r.q_reduced[k], fr, r.v[k, fr], r.a[k, fr], r.a[k + 1, fr], h,
                                             r.jerk[k])
        assert np.abs(pin.difference(model, r.q_reduced[k + 1], pred)[fr]).max() < 1e-6
        assert np.abs(r.v[k + 1, fr] - v_end[fr]).max() < 1e-5  # C1 across knots and junctions
        assert np.abs(r.a[k + 1, fr] - a_end[fr]).max() < 1e-3  # C2
    ev = evaluate(to_motion(r), seq, talos, collision_stride=10).metrics
    assert ev["zmp_margin_min_m"] >= 0.01
    assert ev["support_slip_max_m"] < 1e-3
    assert ev["landing_err_max_m"] < 0.02


def knot_state(nlp, z, k: int):
    """(q, v, a) of the twin model at knot k for the knot's decision values z (free joints from
    z, driven joints from the Nlp's parameters)."""
    model = nlp.twin.model
    d = np.zeros(model.nv)
    d[nlp.tv_free] = z[nlp.x_blocks["dq"][0]]
    q = pin.integrate(model, nlp.q_nom[:, k], d)
    v, a = nlp.vd[:, k].copy(), nlp.ad[:, k].copy()
    v[nlp.tv_free] = z[nlp.x_blocks["v"][0]]
    a[nlp.tv_free] = z[nlp.x_blocks["a"][0]]
    return q, v, a


def test_support_acceleration_is_the_baumgarte_of_the_sole_error(talos):
    """The ``support_acceleration`` residual is e'' + 2 w e' + w^2 e of the sole error e (position
    in world axes, orientation in the stance frame) along the knot's motion, with e', e''
    from central differences of numeric Pinocchio placements. The dancer facing backwards
    (stance yaw 3 rad) is the case that mixing world-axis angular rates with the
    stance-frame orientation error gets wrong (it makes the roll/pitch damping negative)."""
    from ocp_dance.ocp.terms import BAUMGARTE_W

    P = make_problem(talos, one_step(talos, 0.2, yaw=3.0), window=(0.0, 2.0), dt_ocp=0.04, upper=waving_arms(talos))
    nlp = transcribe(P, coll_pairs=(), proxies=NO_PROXIES)
    rng = np.random.default_rng(3)
    k = 5  # double support
    z = nlp.x0.reshape(P.n_knots, -1)[k].copy()
    for name, scale in (("dq", 0.02), ("v", 0.5), ("a", 2.0)):
        sl = nlp.x_blocks[name][0]
        z[sl] += scale * rng.standard_normal(sl.stop - sl.start)
    z[nlp.x_blocks["s"][0]] += 0.01 * rng.standard_normal(6)  # the feet off their stance poses
    out = nlp.functions["knot"](z=z, par=nlp.par[:, k])
    model, data = nlp.twin.model, nlp.twin.model.createData()
    q, v, a = knot_state(nlp, z, k)
    stance = z[nlp.x_blocks["s"][0]].reshape(2, 3)
    for i, tag in enumerate("lr"):
        fid = model.getFrameId(talos.sole_frames[i])
        Rs = pin.utils.rotate("z", stance[i, 2])

        def err(tau):
            pin.framesForwardKinematics(model, data, pin.integrate(model, q, tau * v + tau ** 2 / 2 * a))
            M = data.oMf[fid]
            pc = M.translation + M.rotation @ np.asarray(talos.sole_offsets[i])
            E = Rs.T @ M.rotation
            return np.concatenate([pc - [stance[i, 0], stance[i, 1], 0.0],
                                   0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])])

        eps = 1e-4
        e0, ep, em = err(0.0), err(eps), err(-eps)
        de, dde = (ep - em) / (2 * eps), (ep - 2 * e0 + em) / eps ** 2
        np.testing.assert_allclose(np.asarray(out[f"sole_err_{tag}"]).ravel(), e0, atol=1e-10)
        ref = dde + 2 * BAUMGARTE_W * de + BAUMGARTE_W ** 2 * e0
        np.testing.assert_allclose(np.asarray(out[f"sole_acc_{tag}"]).ravel(), ref, atol=2e-5 * (1 + np.abs(ref).max()))


def knot_pair(P, k: int):
    """A transcription of P without the collision group, and copies of its nominal guess at
    knots k and k+1: ``(nlp, z0, z1, h)``."""
    nlp = transcribe(P, coll_pairs=(), proxies=NO_PROXIES)
    Z = nlp.x0.reshape(P.n_knots, -1)
    return nlp, Z[k].copy(), Z[k + 1].copy(), float(nlp.h[k])


def test_interval_gaps_are_the_interpolants_true_end_velocity_and_acceleration(step_problem):
    """The integration group's velocity and root-acceleration rows vanish exactly when v_k+1
    and a_k+1 are the velocity and acceleration of the interpolant q(s) = integrate(q_k, d(s))
    at s = h, by central differences of Pinocchio's integrate/difference (for the free-flyer
    the local twist and its rate, not d'(h), d''(h), which on SE(3) would leave a velocity kink
    and an acceleration jump at every knot while the waist turns)."""
    P = step_problem
    k = 10
    nlp, z0, z1, h = knot_pair(P, k)
    model = nlp.twin.model
    fr = nlp.tv_free
    nvf = len(fr)
    rng = np.random.default_rng(7)
    sl_dq, sl_v, sl_a, sl_j = (nlp.x_blocks[n][0] for n in ("dq", "v", "a", "j"))
    z0[sl_v] = rng.standard_normal(nvf)
    z0[sl_v][3:6] *= 3.0  # a fast waist turn
    z0[sl_a] = 5 * rng.standard_normal(nvf)
    z1[sl_a] = 5 * rng.standard_normal(nvf)
    z0[sl_j] = 2 * rng.standard_normal(6)

    d0 = np.zeros(model.nv)
    d0[fr] = z0[sl_dq]
    qa = pin.integrate(model, nlp.q_nom[:, k], d0)
    q_h, v_end, a_end = interpolant_end(model, qa, fr, z0[sl_v], z0[sl_a], z1[sl_a], h, z0[sl_j] / h)
    z1[sl_dq] = pin.difference(model, nlp.q_nom[:, k + 1], q_h)[fr]
    z1[sl_v] = v_end[fr]
    naive_a = z0[sl_a][:6] + z0[sl_j]  # d''(h) of the root
    z1[sl_a][:6] = a_end[fr][:6]
    gap = np.asarray(nlp.functions["interval"](z0, z1, nlp.q_nom[:, k], nlp.q_nom[:, k + 1], h, nlp.par_int[:, k])).ravel()
    np.testing.assert_allclose(gap[:nvf], 0.0, atol=1e-9)                       # configuration rows
    np.testing.assert_allclose(gap[nvf:2 * nvf], 0.0, atol=1e-6)                # velocity rows
    np.testing.assert_allclose(gap[2 * nvf:2 * nvf + 6], 0.0, atol=1e-4)        # root acceleration rows
    np.testing.assert_allclose(a_end[fr][6:], z1[sl_a][6:], atol=1e-4)          # joints: d''(h) = a_k+1
    # the naive d'(h), d''(h) differ on the free-flyer by far more than that
    naive = z0[sl_v] + h * (z0[sl_a] + z1[sl_a]) / 2
    assert np.abs(naive[:6] - v_end[fr][:6]).max() > 1e-3
    assert np.abs(naive_a - a_end[fr][:6]).max() > 1e-2


def test_midpoint_zmp_rows_are_the_interpolants_zmp(step_problem):
    """The interval's ``zmp_midpoint`` rows are f_z (c - |R^T (zmp - sole centre)|) of the ZMP
    (and its ``yaw_friction_midpoint`` rows lim -+ n_z, the yaw moment about the sole centre)
    of the interpolant's state at s = h/2 (free joints: integrate(q_k, d(h/2)); driven joints:
    the upper-body spline's), checked against numeric Pinocchio inverse dynamics with the
    velocity and acceleration from central differences of the interpolant."""
    from ocp_dance.contact import contact_wrench
    from ocp_dance.ocp.problem import upper_body_spline
    from ocp_dance.zmp import zmp_from_accelerations

    P = step_problem
    k = 20
    nlp, z0, z1, h = knot_pair(P, k)
    model = nlp.twin.model
    data = model.createData()
    fr = nlp.tv_free
    nvf = len(fr)
    rng = np.random.default_rng(3)
    sl_dq, sl_v, sl_a, sl_j, sl_s = (nlp.x_blocks[n][0] for n in ("dq", "v", "a", "j", "s"))
    z0[sl_dq] = 0.05 * rng.standard_normal(nvf)
    z0[sl_v] = 0.5 * rng.standard_normal(nvf)
    z0[sl_a] = 3 * rng.standard_normal(nvf)
    z1[sl_a] = 3 * rng.standard_normal(nvf)
    z0[sl_j] = rng.standard_normal(6)
    z0[sl_s] += 0.02 * rng.standard_normal(6)
    z0[sl_s][2] += 2.5  # a stance yaw beyond 90 degrees
    gap = np.asarray(nlp.functions["interval"](z0, z1, nlp.q_nom[:, k], nlp.q_nom[:, k + 1], h,
                                               nlp.par_int[:, k])).ravel()
    rows = gap[-12:-4].reshape(2, 4)
    yaw_rows = gap[-4:].reshape(2, 2)

    spl = upper_body_spline(P.upper)
    cols = [list(P.robot.upper_body_joints).index(j) for j in P.driven_joints]
    drv_q = [model.idx_qs[model.getJointId(j)] for j in P.driven_joints]
    d0 = np.zeros(model.nv)
    d0[fr] = z0[sl_dq]
    qa = pin.integrate(model, nlp.q_nom[:, k], d0)

    def q_at(s_):
        d = np.zeros(model.nv)
        d[fr] = c2_displacement(z0[sl_v], z0[sl_a], z1[sl_a], h, s_, z0[sl_j])
        q = pin.integrate(model, qa, d)
        q[drv_q] = spl(P.knots[k] + s_)[cols]
        return q

    e = 1e-4
    qm, qp, qn = q_at(h / 2), q_at(h / 2 + e), q_at(h / 2 - e)
    vm = pin.difference(model, qn, qp) / (2 * e)
    am = (pin.difference(model, qm, qp) + pin.difference(model, qm, qn)) / e ** 2
    zmp = zmp_from_accelerations(model, qm, vm, am, data)
    f_world, n_origin = contact_wrench(model, data, qm, vm, am)
    mg = nlp.twin.mass * 9.81
    from ocp_dance.contact import equivalent_friction_radius

    mu = P.robot.contact.mu
    lim = P.margins.yaw_friction * mu * equivalent_friction_radius(P.robot.sole_size) * f_world[2] / mg
    L, W = P.robot.sole_size
    cx, cy = L / 2 - P.margins.cop, W / 2 - P.margins.cop
    for i in range(2):
        s = z0[sl_s][3 * i:3 * i + 3]
        c_, s_ = np.cos(s[2]), np.sin(s[2])
        local = np.array([[c_, s_], [-s_, c_]]) @ (zmp - s[:2])
        r = rows[i]
        fz_rows = (r[0] + r[1]) / (2 * cx)
        np.testing.assert_allclose(fz_rows * mg, f_world[2], rtol=1e-6)  # the vertical contact force
        np.testing.assert_allclose((r[2] + r[3]) / (2 * cy), fz_rows, rtol=1e-9)
        np.testing.assert_allclose([(r[1] - r[0]) / 2 / fz_rows, (r[3] - r[2]) / 2 / fz_rows], local, atol=2e-6)
        # yaw_friction_midpoint: the contact moment about the vertical through the sole centre
        p_s = np.array([s[0], s[1], 0.0])
        n_z = (n_origin - np.cross(p_s, f_world))[2] / mg
        np.testing.assert_allclose(yaw_rows[i], [lim - n_z, lim + n_z], atol=1e-6 * max(1.0, abs(lim)))


def test_guess_from_a_motion_recovers_its_knot_states(step_result):
    """guess_from_motion (the baseline warm start) read on the OCP's own dense Motion gives
    back the solution's knot offsets, velocities and accelerations (central differences of
    the 5 ms samples), and refuses a Motion that does not cover the window."""
    from ocp_dance.ocp.windows import guess_from_motion

    r = step_result
    nlp = r.nlp
    m = to_motion(r)
    x = guess_from_motion(nlp, m)
    K = r.problem.n_knots
    # knots fall between the 5 ms samples; the 5 ms differences smooth the jerk steps at knots
    # (8 % of the largest acceleration: the landing-approach rows make the swing's last knot
    # sharper, 7.6 % off there, where 6 % held before them)
    for name, tol in (("dq", 1e-4), ("v", 5e-3), ("a", 0.08 * np.abs(nlp.block(r.x, "a")).max())):
        got, want = nlp.block(x, name), nlp.block(r.x, name)
        inner = slice(1, K - 1)  # the ends are clamped to the Motion's span
        np.testing.assert_allclose(got[:, inner], want[:, inner], atol=tol, err_msg=name)
    short = dataclasses.replace(m, t=m.t[:100], q=m.q[:100], contact=m.contact[:100], zmp_ref=m.zmp_ref[:100])
    with pytest.raises(ValueError, match="does not cover|not the window"):
        guess_from_motion(nlp, short)


def test_joint_torque_rows_are_pinocchio_inverse_dynamics_minus_the_corner_forces(talos):
    """The ``joint_torque_limits`` residual of a knot is, per free joint, Pinocchio's
    ``rnea(q, v, a)`` minus ``J_c^T f_c`` of the corner forces (the corners at the stance poses,
    the forces from the ray weights), over ``(1 - margins.torque) effort``; at a random point in
    double support and in single support (the swing foot's forces are then bounded to zero by
    no_contact_force and do not enter the check)."""
    from ocp_dance.ocp.terms import plan_mu, pyramid_rays

    P = make_problem(talos, one_step(talos, 0.2), window=(0.0, 2.0), dt_ocp=0.04, upper=waving_arms(talos))
    nlp = transcribe(P, coll_pairs=(), proxies=NO_PROXIES)
    model, data = nlp.twin.model, nlp.twin.model.createData()
    # the plan's pyramid: margins.friction of the contact model's mu
    assert plan_mu(P.robot, P.margins) == pytest.approx(P.margins.friction * P.robot.contact.mu)
    assert P.margins.friction < 1.0
    rays = pyramid_rays(plan_mu(P.robot, P.margins))
    L, W = talos.sole_size
    cx, cy = L / 2 - P.margins.cop, W / 2 - P.margins.cop
    corners = np.array([[cx, cy, 0], [cx, -cy, 0], [-cx, -cy, 0], [-cx, cy, 0]])
    mg = pin.computeTotalMass(model) * 9.81
    rng = np.random.default_rng(7)
    k_single = int(np.argmin(np.abs(P.knots - 0.9)))
    for k, loaded in ((5, (0, 1)), (k_single, (1,))):
        z = nlp.x0.reshape(P.n_knots, -1)[k].copy()
        for name, scale in (("dq", 0.02), ("v", 0.5), ("a", 2.0), ("f", 0.05)):
            sl = nlp.x_blocks[name][0]
            z[sl] += scale * np.abs(rng.standard_normal(sl.stop - sl.start)) if name == "f" else \
                scale * rng.standard_normal(sl.stop - sl.start)
        fsl = nlp.x_blocks["f"][0]
        for i in {0, 1} - set(loaded):
            z[fsl.start + 16 * i: fsl.start + 16 * i + 16] = 0.0
        out = nlp.functions["knot"](z=z, par=nlp.par[:, k])
        q, v, a = knot_state(nlp, z, k)
        tau = pin.rnea(model, data, q, v, a)
        pin.computeJointJacobians(model, data, q)
        stance = z[nlp.x_blocks["s"][0]].reshape(2, 3)
        lam = z[fsl]
        for i in loaded:
            Rs = pin.utils.rotate("z", stance[i, 2])
            ps = np.array([stance[i, 0], stance[i, 1], 0.0])
            jid = model.frames[model.getFrameId(talos.sole_frames[i])].parentJoint
            J6 = pin.getJointJacobian(model, data, jid, pin.LOCAL_WORLD_ALIGNED)
            o = data.oMi[jid].translation
            for c in range(4):
                f = mg * rays @ lam[16 * i + 4 * c: 16 * i + 4 * c + 4]
                r = ps + Rs @ corners[c] - o
                Jp = J6[:3] - pin.skew(r) @ J6[3:]
                tau -= Jp.T @ f
        names = [model.names[j] for j in range(2, model.njoints)]
        rows = [model.joints[model.getJointId(n)].idx_v for n in names if n in P.free_joints]
        eff = np.array([talos.model.effortLimit[talos.model.joints[talos.model.getJointId(n)].idx_v]
                        for n in names if n in P.free_joints])
        ref = tau[rows] / ((1 - P.margins.torque) * eff)
        np.testing.assert_allclose(np.asarray(out["tau"]).ravel(), ref, atol=1e-9 * (1 + np.abs(ref).max()))
        assert np.abs(ref).max() > 0.05  # not a vacuous comparison


def test_load_moves_across_the_double_support_not_at_the_lift_off(step_result, talos):
    """The leaving foot's normal force falls to zero over the double support before its lift-off
    and the landing foot's rises from zero after its landing, and in double support neither foot
    carries less than ``load_min`` (ramped alike) (group ``load_ramp``): the solved
    corner forces, summed per foot, stay under ``load_ramp_max m g`` times the fraction of
    ``min(load_ramp_s, double support)`` elapsed since the landing / left until the lift-off,
    the times taken from the tasks (the STEP's t0 and tf), not from the transcription."""
    r = step_result
    M = r.problem.margins
    mg = pin.computeTotalMass(talos.model) * 9.81
    fz = r.forces[..., 2].sum(axis=2) / mg  # (K, 2) [m g]
    t = r.t
    step = r.problem.tasks.steps[0]
    left, right = 0, 1
    T = M.load_ramp_s  # both double supports (0-0.6 s, 1.2-2.0 s) are longer than the ramp
    assert "load_ramp" in r.nlp.g_groups and r.violations["load_ramp"] < 1e-6
    before = (t < step.t0) & (t > step.t0 - T)
    after = (t > step.tf) & (t < step.tf + T)
    assert before.sum() >= 3 and after.sum() >= 3
    tol = 1e-6
    assert np.all(fz[before, left] <= M.load_ramp_max * (step.t0 - t[before]) / T + tol)
    assert np.all(fz[after, left] <= M.load_ramp_max * (t[after] - step.tf) / T + tol)
    # the weight is on the right foot at the lift-off and moves back over the second support
    k_lo = int(np.argmin(abs(t - (step.t0 - 0.04))))
    assert fz[k_lo, left] <= M.load_ramp_max * 0.04 / T + tol and fz[k_lo, right] > 0.7
    # in double support each foot keeps at least load_min m g, ramped the same way
    ds = (t < step.t0 - 1e-9) | (t > step.tf + 1e-9)
    r_left = np.ones_like(t)
    r_left[before] = (step.t0 - t[before]) / T
    r_left[after] = (t[after] - step.tf) / T
    assert M.load_min > 0
    assert np.all(fz[ds, left] >= M.load_min * r_left[ds] - tol)
    assert np.all(fz[ds, right] >= M.load_min - tol)


def test_squat_reaches_the_dancers_depth(talos):
    """A 7 cm SQUAT while standing: the reference waist drops d1 from t0 to t1 (the task model),
    and the solved root drops the same within ``margins.squat_depth`` (group ``squat_depth``),
    measured by the shared evaluator on the dense Motion (its ``squat_depth_err_max_m``). The
    margin is set to 1 mm here: the cost alone leaves this squat 3.6 mm short."""
    from ocp_dance.tasks.model import Squat

    fy = talos.foot_y
    d1 = 0.07
    tasks = TaskSequence("squat", 200, [Stand(0.0, 2.0), Squat(0.5, 1.0, 1.5, d1)],
                         {"left_sole": [0.0, fy, 0.0], "right_sole": [0.0, -fy, 0.0],
                          "waist_height": talos.execution.h_w})
    p = make_problem(talos, tasks, window=(0.0, 2.0), dt_ocp=0.04, margins=Margins(squat_depth=0.001))
    k0, k1 = (int(np.argmin(abs(p.knots - x))) for x in (0.5, 1.0))
    assert abs((p.refs.waist_z[k0] - p.refs.waist_z[k1]) - d1) < 1e-3
    r = solve(p)
    assert r.success, r.summary()
    assert "squat_depth" in r.nlp.g_groups
    m = to_motion(r, dt=0.005)
    ev = evaluate(m, tasks, talos, collision_stride=20).metrics
    assert ev["squat_depth_err_max_m"] <= 0.002, ev["squats"]


def test_a_fixed_final_state_is_met_and_its_redundant_rows_dropped(step_result, talos):
    """A seam's far end: the last knot bounded to a given state (group final_state), its
    support-acceleration rows (constants there) left out, and the problem still solves."""
    from ocp_dance.ocp.problem import InitialState

    r = step_result
    K = len(r.t)
    k_mid = int(np.argmin(np.abs(r.t - 1.5)))  # in the last double support
    vf = np.zeros(talos.nv)
    af = np.zeros(talos.nv)
    vf[r.nlp.v_idx] = r.v[k_mid]
    af[r.nlp.v_idx] = r.a[k_mid]
    fin = InitialState(np.array(r.q[k_mid]), vf, af, r.stance[k_mid].copy())
    p = make_problem(talos, one_step(talos, 0.25), window=(0.0, float(r.t[k_mid])), dt_ocp=0.04,
                     upper=waving_arms(talos), final=fin)
    assert not p.rest_end
    nlp = transcribe(p)
    assert "final_state" in nlp.bound_groups and "rest_end" not in nlp.bound_groups
    n_acc = nlp.g_groups["support_acceleration"]
    n_ref = transcribe(dataclasses.replace(p, final=None)).g_groups["support_acceleration"]
    assert (n_ref.stop - n_ref.start) - (n_acc.stop - n_acc.start) == 12  # both soles' rows at the last knot
    res = solve(nlp, x0=np.concatenate([r.x.reshape(K, -1)[:k_mid + 1].reshape(-1)]))
    assert res.success, res.summary()
    fr = nlp.tv_free
    assert np.abs(pin.difference(nlp.twin.model, res.q_reduced[-1], r.q_reduced[k_mid])[fr]).max() < 1e-7
    assert np.abs(res.v[-1, fr] - r.v[k_mid, fr]).max() < 1e-7
    assert np.abs(res.stance[-1] - r.stance[k_mid]).max() < 1e-9


def test_motion_carries_the_plan_wrenches_and_export_their_torques(step_result, talos, tmp_path):
    """to_motion's contact_wrench: per sole the corner forces' sum (its normal part the Motion's
    foot_force) and moment; none on a foot in the air. The export's joint torques are the plan's
    inverse dynamics: with those wrenches, the root's rows of rnea - J^T w vanish where the
    dense motion meets its knots (Newton-Euler of the plan, checked by Pinocchio)."""
    from ocp_dance.export import export, plan_generalized_forces, plan_joint_torques

    m = to_motion(step_result, dt=0.005)
    W = m.contact_wrench
    assert W.shape == (len(m.t), 2, 6)
    assert np.array_equal(W[:, :, 2], m.foot_force)
    air = ~m.contact
    assert np.abs(W[air]).max() < 1e-6
    # the root's rows: the plan's Newton-Euler residual, at the knots inside the motion
    G = plan_generalized_forces(m, talos)
    ks = [int(round((tk - m.t[0]) / m.dt)) for tk in step_result.problem.knots[2:-2]]
    mg = sum(I.mass for I in talos.model.inertias) * 9.81
    worst_f, worst_m = float(np.abs(G[ks, :3]).max()) / mg, float(np.abs(G[ks, 3:6]).max()) / (mg * talos.leg_length)
    print("root residual at the knots: force / mg", worst_f, "moment / (mg leg)", worst_m)
    assert worst_f < 0.02 and worst_m < 0.02
    tau_j = plan_joint_torques(m, talos)
    assert tau_j.shape == (len(m.t), talos.nv - 6) and np.array_equal(tau_j, G[:, 6:])
    z = np.load(export(m, talos, "npz", tmp_path / "m.npz", fps=200.0)[0])
    assert np.abs(z["joint_torque"] - tau_j).max() < 1e-9 and np.abs(z["contact_wrench"] - W).max() < 1e-9
