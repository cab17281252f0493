"""Whole-body OCP, first slice: one left STEP of 0.25 m on Talos over a 2-s window.

Solves once per module (about 15 s transcription + IPOPT setup, 2 s IPOPT on 2 cores), then
re-checks the solution group by group, with numeric Pinocchio, and with the shared evaluator
on the dense 5 ms Motion; and checks that an unreachable landing fails with the violated
group named.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.evaluate import evaluate
from ocp_dance.ocp.problem import knot_grid, make_problem
from ocp_dance.ocp.solve import NoSolutionFound, solve, to_motion
from ocp_dance.ocp.transcription import GROUPS, transcribe
from ocp_dance.robots import load_robot
from ocp_dance.tasks.model import Stand, Step, TaskSequence


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def one_step(robot, dx: float) -> TaskSequence:
    """Stand 0-0.6 s, left STEP of ``dx`` [m] forward 0.6-1.2 s, stand until 2.0 s."""
    fy = robot.foot_y
    step = Step("left", 0.6, 1.2, [dx, 2 * fy], 0.0, 0.0)
    return TaskSequence("test", 200, [Stand(0.0, 0.6), step, Stand(1.2, 2.0)],
                        {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0], "waist_height": robot.execution.h_w})


@pytest.fixture(scope="module")
def step_problem(talos):
    return make_problem(talos, one_step(talos, 0.25), window=(0.0, 2.0), dt_ocp=0.04)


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
    assert nlp.x_blocks["dq"][1] == (nlp.twin.nv, K) and nlp.twin.nv == 19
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
    for k, h in enumerate(r.nlp.h):
        pred = pin.integrate(model, r.q_reduced[k], r.v[k] * h + r.a[k] * h ** 2 / 2)
        assert np.abs(pin.difference(model, r.q_reduced[k + 1], pred)).max() < 1e-6


def test_one_step_motion_passes_evaluator(step_result, step_problem, talos):
    m = to_motion(step_result, dt=0.005)
    assert m.method == "ocp" and m.q.shape == (401, talos.nq)
    ev = evaluate(m, step_problem.tasks, talos, collision_stride=10).metrics
    print({k: ev[k] for k in ("zmp_margin_min_m", "joint_pos_violations", "joint_vel_ratio_max",
                              "support_slip_max_m", "landing_err_max_m", "knee_margin_min_rad",
                              "self_collision_min_m", "yaw_friction_ratio_max")})
    assert ev["zmp_margin_min_m"] >= 0.01
    assert ev["joint_pos_violations"] == 0
    assert ev["joint_vel_ratio_max"] <= 1.0
    assert ev["support_slip_max_m"] < 1e-3
    assert ev["landing_err_max_m"] < 0.02
    assert ev["knee_margin_min_rad"] >= 0.0


def test_unreachable_landing_fails_with_group_named(talos):
    p = make_problem(talos, one_step(talos, 1.5), window=(0.0, 2.0), dt_ocp=0.04)
    # monotone barrier + caps: the point is a fast, named failure, not convergence
    r = solve(p, max_iter=40, mu_strategy="monotone", max_wall_time=30.0)
    assert not r.success
    assert "landing_pose" in r.violated, r.summary()
    assert "landing_pose" in r.summary()
    with pytest.raises(NoSolutionFound, match="landing_pose"):
        to_motion(r)


def test_structured_derivatives_match_casadi_autodiff(talos):
    """The assembled exact Jacobian / Lagrangian Hessian equal CasADi's own (expanded SX
    AD of the whole NLP) at a random point, on a window containing lift-off and landing."""
    import casadi as ca

    p = make_problem(talos, one_step(talos, 0.25), window=(0.5, 1.3), dt_ocp=0.04)
    nlp = transcribe(p)
    ref = ca.nlpsol("ref", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g},
                    {"expand": True, "print_time": False, "ipopt": {"print_level": 0}})
    rng = np.random.default_rng(0)
    x = nlp.x0 + 0.05 * rng.standard_normal(nlp.x0.shape)
    lam_f = 0.7
    lam_g = rng.standard_normal(nlp.g.numel())
    H_ref = ca.DM(ref.get_function("nlp_hess_l")(x, [], lam_f, lam_g)).full()
    H = ca.DM(nlp.functions["hess_lag"](x, [], lam_f, lam_g)).full()
    assert np.abs(np.triu(H) - np.triu(H_ref)).max() <= 1e-9 * max(1.0, np.abs(H_ref).max())
    g_ref, J_ref = ref.get_function("nlp_jac_g")(x, [])
    g, J = nlp.functions["jac_g"](x, [])
    assert np.abs(ca.DM(g - g_ref).full()).max() < 1e-12
    assert np.abs(ca.DM(J).full() - ca.DM(J_ref).full()).max() <= 1e-10 * max(1.0, np.abs(ca.DM(J_ref).full()).max())
