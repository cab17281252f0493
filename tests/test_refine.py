"""Execution in the loop: failures located in time, the plan tightened exactly there
(emphasis spans: heavier CoP and waist costs, bent knees, higher swing), the best round kept."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from ocp_dance.ocp.problem import EMPHASIS, Margins, make_problem
from ocp_dance.ocp.terms import COST_TERMS, knee_flexion_min
from ocp_dance.ocp.transcription import transcribe
from ocp_dance.refine import ExecutionCriteria, check_execution, refine_by_execution
from ocp_dance.robots import load_robot
from ocp_dance.tasks.model import Stand, Step, TaskSequence

NO_PROXIES = types.SimpleNamespace(spheres=(), pairs=np.zeros((0, 2), int))


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def one_step(robot):
    fy = robot.foot_y
    return TaskSequence("test", 200, [Stand(0.0, 0.6), Step("left", 0.6, 1.2, [0.1, 2 * fy], 0.0, 0.0), Stand(1.2, 2.0)],
                        {"left_sole": [0.0, fy, 0.0], "right_sole": [0.0, -fy, 0.0], "waist_height": robot.execution.h_w})


def test_emphasis_tightens_only_its_knots(talos):
    span = (0.5, 1.0)
    M = Margins(knee_bend=0.3, swing_height=0.4)
    P0 = make_problem(talos, one_step(talos), window=(0.0, 2.0), dt_ocp=0.04, margins=M)
    P1 = make_problem(talos, one_step(talos), window=(0.0, 2.0), dt_ocp=0.04, margins=M, emphasis=(span,))
    n0, n1 = transcribe(P0, coll_pairs=(), proxies=NO_PROXIES), transcribe(P1, coll_pairs=(), proxies=NO_PROXIES)
    inside = (P1.knots >= span[0]) & (P1.knots <= span[1])
    # cost weights: exactly the emphasised terms, multiplied by their factor, at the span's knots
    diff = ~np.isclose(n0.par, n1.par, rtol=1e-12, atol=0)
    rows, ks = np.nonzero(diff)
    assert len(rows) and np.all(inside[ks])
    ratios = set(np.round(n1.par[diff] / n0.par[diff], 9))
    assert ratios == {EMPHASIS["cop"], EMPHASIS["waist_height"]} - {1.0} or ratios == {EMPHASIS["cop"]}
    assert len(set(rows)) == sum(1 for n in COST_TERMS if EMPHASIS.get(n, 1.0) != 1.0)
    # knees: the lower bound raised inside the span only, by the standing flexion's fraction
    idx0, lb0, _ = n0.bound_groups["knee_margin"]
    idx1, lb1, _ = n1.bound_groups["knee_margin"]
    assert np.array_equal(idx0, idx1)
    k_of = np.repeat(np.arange(P0.n_knots), 2)
    raised = lb1 - lb0
    assert np.all(raised[~inside[k_of]] == 0) and np.all(raised[inside[k_of]] > 0)
    q0 = talos.standing_q()
    flex = talos.knee_bend * (q0[talos.knee_q] - talos.knee_straight)
    np.testing.assert_allclose(knee_flexion_min(talos, M, EMPHASIS["knee_bend"]) - knee_flexion_min(talos, M),
                               EMPHASIS["knee_bend"] * flex)
    # swing clearance: higher lower bounds inside the span
    g0, g1 = n0.g_groups["swing_clearance"], n1.g_groups["swing_clearance"]
    assert g0 == g1
    assert np.all(n1.lbg[g1] >= n0.lbg[g0]) and np.any(n1.lbg[g1] > n0.lbg[g0])


def test_check_locates_a_fall_and_the_loop_keeps_the_round_that_executes(talos):
    pytest.importorskip("mujoco")
    from test_sim_run import base_shift, motion_of

    t = np.arange(0.0, 2.5, 0.005)
    standing = motion_of(talos, t, np.tile(talos.standing_q(), (len(t), 1)))
    Q, _com, toe = base_shift(talos, t, 0.35 * np.clip((t - 0.5) / 1.0, 0.0, 1.0))  # past the toes
    falling = motion_of(talos, t, Q)
    crit = ExecutionCriteria(slip_m=0.005, spin_rad=math.radians(2.0), modes=("open_loop",))
    ok = check_execution(standing, talos, crit)
    assert ok.ok and ok.spans == [] and ok.modes["open_loop"]["completed"]
    bad = check_execution(falling, talos, crit)
    fall = bad.modes["open_loop"]["fall_t_s"]
    assert not bad.ok and fall is not None
    assert bad.spans[0][1] >= fall - 1e-9 and bad.spans[0][0] <= fall - 0.99
    calls = []

    def resolve(emphasis):
        calls.append(emphasis)
        return types.SimpleNamespace(iterations=7, status="Solve_Succeeded"), standing

    res0 = types.SimpleNamespace(iterations=3, status="Solve_Succeeded")
    res, m, log = refine_by_execution(res0, falling, talos, resolve, rounds=2, criteria=crit)
    assert m is standing and res.iterations == 7 and len(calls) == 1
    assert calls[0][0][1] >= fall - 1e-9
    assert [e["ok"] for e in log] == [False, True] and [e["kept"] for e in log] == [False, True]
    # nothing executes: the best round is kept and every round logged
    res, m, log = refine_by_execution(res0, falling, talos, lambda e: (res0, falling), rounds=1, criteria=crit)
    assert m is falling and len(log) == 2 and not any(e["ok"] for e in log) and sum(e["kept"] for e in log) == 1


def test_a_motion_is_executed_once_per_mode(talos):
    """The execution check and the comparison execute the same Motion: the second run is the
    first one's report (the simulation is deterministic), keyed on the Motion's content."""
    pytest.importorskip("mujoco")
    import copy
    import json

    from test_sim_run import motion_of

    from ocp_dance.sim.run import simulate, simulate_once, was_simulated

    t = np.arange(0.0, 0.6, 0.005)
    m = motion_of(talos, t, np.tile(talos.standing_q(), (len(t), 1)))
    assert not was_simulated(m, talos)
    r1 = simulate_once(m, talos)
    assert was_simulated(m, talos) and not was_simulated(m, talos, stabilizer=True)
    m2 = copy.deepcopy(m)
    m2.stats = {"report": "filled in after the check"}
    assert simulate_once(m2, talos) is r1  # the same content (stats are not read)
    m2.q[50, 2] += 1e-3
    assert not was_simulated(m2, talos)
    def dump(r):  # every figure but the wall clock's
        return json.dumps({k: v for k, v in r.as_dict().items() if k != "real_time_factor"}, sort_keys=True,
                          default=str)

    assert dump(simulate(m, talos)) == dump(r1)  # what a fresh execution gives
